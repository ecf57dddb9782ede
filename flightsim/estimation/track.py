"""The life of a track: started from its first measurements, coasted through gaps, dropped.

* A new object's track is **tentative** until three samples of its (fused)
  measurements agree with straight, steady motion: the third is within the gate of
  the line through the first two, allowing ``accel_allowance_mps2`` of manoeuvre. A
  triple that does not agree (an outlier among them, which no filter could gate
  yet) slides on by one sample, and the measurement it drops is recorded in
  :attr:`Track.discarded`.
* Three agreeing samples **initialize** the EKF: position from the latest, velocity
  from the first and last (speed and heading from it), setpoints equal to the
  outputs (a steady object), ``x_G`` at the matching steady state. The covariance is
  that of these differences, plus a wide setpoint uncertainty: the object's intent
  is not known yet.
* A sample without an accepted measurement is a prediction step.
* A track not updated for more than ``max_gap_s`` is **dropped**.

Times are on the TCU grid: each :meth:`Track.step` is one period after the last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from flightsim.estimation.ekf import Measurement, ObjectEKF, UpdateReport, fuse, straight_line_nis
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import Prediction, predict_trajectory

#: Initial setpoint uncertainty (1 sigma) of a new track: speed [m/s], heading [rad], z [m].
#: Three samples agreed with steady straight flight, so the setpoints are most likely
#: the outputs; this is the spread of a manoeuvre that may already have begun. Wider
#: makes a young track's position prior balloon after one missed update, so that a
#: gross outlier can pass the gate.
INITIAL_SETPOINT_SIGMA = (2.0, math.radians(10.0), 5.0)


@dataclass(frozen=True, slots=True)
class Estimate:
    """One sample of a track's output.

    Attributes
    ----------
    t_s : float
    x_filt, P_filt : ndarray
        ``x(k|k)``, shape (n,), and its covariance (n, n).
    prediction : Prediction
        ``n(k+1|k) .. n(k+h_p|k)`` and their variances (eqs. 17, 20).
    report : UpdateReport
    """

    t_s: float
    x_filt: np.ndarray
    P_filt: np.ndarray
    prediction: Prediction
    report: UpdateReport


class Track:
    """One object's track.

    Parameters
    ----------
    motion : MotionModel
        Dynamics of the object's class (from the model database).
    object_id : str
    """

    def __init__(self, motion: MotionModel, object_id: str = "") -> None:
        self.motion = motion
        self.object_id = object_id
        self.ekf: ObjectEKF | None = None
        self.t_s: float | None = None  # last sample stepped
        self.t_update_s: float | None = None  # last sample with an accepted measurement
        self._window: list[tuple[float, np.ndarray, np.ndarray]] = []
        #: Times of tentative measurements dropped because they broke a straight-line triple.
        self.discarded: list[float] = []
        self.dropped = False
        self._init_gate = float(chi2.ppf(min(motion.noise.gate_probability, 1 - 1e-12), 3))

    @property
    def initialized(self) -> bool:
        return self.ekf is not None

    def _triple_agrees(self) -> bool:
        return straight_line_nis(*self._window, self.motion.noise.accel_allowance_mps2) <= self._init_gate

    def _initialize(self) -> None:
        m = self.motion
        (t0, p0, c0), _, (t2, pos, cov) = self._window
        dt = t2 - t0
        v = (pos[:2] - p0[:2]) / dt
        speed = float(np.hypot(*v))
        heading = float(math.atan2(v[1], v[0]))
        y = np.array([speed, heading, pos[2]])
        x = m.state(y, y, pos[:2])
        J = m.initial_map()
        # Covariance of speed and heading from the position difference (first order),
        # plus the speed change a manoeuvre could hide in the triple.
        cv = (c0[:2, :2] + cov[:2, :2]) / dt**2 + np.eye(2) * (self.motion.noise.accel_allowance_mps2 * dt / 2) ** 2
        c, s = math.cos(heading), math.sin(heading)
        Jv = np.array([[c, s], [-s / max(speed, 0.5), c / max(speed, 0.5)]])
        Sp = np.zeros((8, 8))
        Sp[0:3, 0:3] = np.diag(np.square(INITIAL_SETPOINT_SIGMA))
        Sp[3:5, 3:5] = Jv @ cv @ Jv.T
        Sp[5, 5] = cov[2, 2]
        Sp[6:8, 6:8] = cov[:2, :2]
        # The position and the velocity share the last measurement: cov(p2, v) = cov(p2) / dt.
        cross = Jv @ (cov[:2, :2] / dt)
        Sp[3:5, 6:8] = cross
        Sp[6:8, 3:5] = cross.T
        P = J @ Sp @ J.T + np.eye(m.n) * 1e-9
        self.ekf = ObjectEKF(m, x, P)

    def step(self, t_s: float, measurements: list[Measurement], h_p: int = 1) -> Estimate | None:
        """Advance the track to sample ``t_s`` with its measurements (possibly none).

        Returns the estimate and prediction at ``t_s`` once the track is initialized,
        ``None`` while it is tentative or after it is dropped.
        """
        if self.dropped:
            return None
        ts = self.motion.ts_s
        if self.ekf is None:
            if not measurements:
                if self._window and t_s - self._window[-1][0] > self.motion.noise.max_gap_s:
                    self._window.clear()
                return None
            pos, cov = fuse(measurements)
            self._window.append((t_s, pos, cov))
            self.t_s = t_s
            if len(self._window) < 3:
                return None
            if not self._triple_agrees():
                self.discarded.append(self._window.pop(0)[0])
                return None
            self._initialize()
            self.t_update_s = t_s
            report = UpdateReport((math.nan,) * len(measurements), (False,) * len(measurements))
            self.ekf.x_filt, self.ekf.P_filt = self.ekf.x_prior.copy(), self.ekf.P_prior.copy()
        else:
            # Coast over missed samples, if any, to the prior of t_s.
            n_steps = round((t_s - self.t_s) / ts)
            if n_steps < 1 or abs(t_s - self.t_s - n_steps * ts) > 1e-6 * ts:
                raise ValueError(f"track {self.object_id}: t = {t_s} s is not a TCU sample after {self.t_s} s")
            for _ in range(n_steps - 1):
                self.ekf.predict()
            self.t_s = t_s
            report = self.ekf.update(measurements)
            if report.used:
                self.t_update_s = t_s
            elif t_s - self.t_update_s > self.motion.noise.max_gap_s:
                self.dropped = True
                return None
        x_filt, P_filt = self.ekf.x_filt, self.ekf.P_filt
        self.ekf.predict()
        pred = predict_trajectory(self.motion, self.ekf.x_prior, self.ekf.P_prior, h_p, t0_s=t_s)
        return Estimate(t_s, x_filt, P_filt, pred, report)
