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

Options beyond the paper; the defaults are the IMM and the first-detection start. Over 100
seeded runs per noise level (``benchmarks/estimation_coverage.py``) the IMM's 2-sigma
coverage in the 20 s after a turn begins is 81-93 % against the detector's 58-76 %, the same
in straight flight, and its heading setpoint is quieter in straight flight (2.5 against 2.9
deg RMS at 5 m noise); the detector follows the paper obstacle's switch within 5 samples
more often at 2 m noise (92 % against 84 %), the IMM at 5 m (62 % against 25 %). The
first-detection start gives the planner an obstacle at the sample it is first seen:
* ``estimator``: ``"imm"`` (default: :mod:`flightsim.estimation.imm`, settings in ``imm``),
  ``"detector"`` (the EKF with the manoeuvre detector of :mod:`flightsim.estimation.ekf`) or
  ``"ekf"`` (the paper's EKF, one setpoint random walk throughout);
* ``start="first"`` (default; ``"three"`` waits for the three agreeing samples above):
  **a track from the first detection.** The first measurement gives
  at once an estimate whose prediction is the measured position with the spread of
  every velocity of the class's envelope (:class:`StartPrior`: speed uniform on
  ``speed_range_mps``, heading uniform, climb rate ``climb_rate_mps``); the second
  initializes the filter from the two (as above, from the first and last of two);
  the third must agree with the line through the first two (the three-sample test
  above, the guard against starting on an outlier), and the filter is then restarted
  from the three as above. Until then the track is unconfirmed
  (:attr:`Estimate.confirmed` false); if the third does not agree, the oldest sample is
  discarded (:attr:`Track.discarded`) and the filter restarted from the last two, so a
  start on an outlier lasts at most two samples;
* ``bias``: sensor biases estimated from simultaneous measurements by several sources
  and removed (:mod:`flightsim.estimation.bias`); the estimates are on
  :attr:`Estimate.bias`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from flightsim.estimation.bias import BiasConfig, BiasState, SensorBiasFilter
from flightsim.estimation.ekf import (
    Measurement,
    ObjectEKF,
    UpdateReport,
    chi2_quantile,
    deepcopy_sharing,
    fuse,
    straight_line_nis,
)
from flightsim.estimation.imm import IMMConfig, ObjectIMM
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import Prediction

#: The IMM of a track given none (frozen: shared, and its checks run once, not per track).
_DEFAULT_IMM = IMMConfig()

#: The estimators a track may run (module docstring); the first is the default.
ESTIMATORS = ("imm", "detector", "ekf")
#: How a track starts: from the first detection (the default) or from three agreeing samples.
STARTS = ("first", "three")

#: Initial setpoint uncertainty (1 sigma) of a new track: speed [m/s], heading [rad], z [m].
#: Three samples agreed with steady straight flight, so the setpoints are most likely
#: the outputs; this is the spread of a manoeuvre that may already have begun. Wider
#: makes a young track's position prior balloon after one missed update, so that a
#: gross outlier can pass the gate.
INITIAL_SETPOINT_SIGMA = (2.0, math.radians(10.0), 5.0)


@dataclass(frozen=True, slots=True)
class StartPrior:
    """What is known of an object's velocity at its first detection: its class's envelope.

    Attributes
    ----------
    speed_range_mps : (float, float)
        Planar speeds the class may fly [m/s], taken as uniform: (0, 35) by default, the
        envelope of the shipped model database's objects (target 5.6 m/s, obstacle 16.7
        m/s, UAVs 17-32 m/s). A faster class (``identification/c172p.json``, about 55 m/s)
        needs its own.
    climb_rate_mps : float
        Standard deviation of the vertical speed [m/s]: 5 m/s.

    The heading is uniform on the circle, so the mean velocity is zero and each
    horizontal axis has variance ``E[s^2] / 2`` with ``E[s^2] = (a^2 + a b + b^2) / 3``.
    """

    speed_range_mps: tuple[float, float] = (0.0, 35.0)
    climb_rate_mps: float = 5.0

    @property
    def speed_ms2(self) -> float:
        """``E[s^2]`` [m^2/s^2] of the uniform speed."""
        a, b = self.speed_range_mps
        return (a * a + a * b + b * b) / 3.0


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
    mode_probabilities : tuple of float
        ``P(mode j at k | Z^k)`` of the IMM's modes (``mode_names``); ``(1.0,)`` for a single EKF.
    mode_names : tuple of str
    confirmed : bool
        False while a track started from its first detection has not passed the
        three-sample test yet.
    bias : BiasState or None
        Sensor-bias estimates, when the track estimates them.
    """

    t_s: float
    x_filt: np.ndarray
    P_filt: np.ndarray
    prediction: Prediction
    report: UpdateReport
    mode_probabilities: tuple[float, ...] = (1.0,)
    mode_names: tuple[str, ...] = ("single",)
    confirmed: bool = True
    bias: BiasState | None = None


class Track:
    """One object's track.

    Parameters
    ----------
    motion : MotionModel
        Dynamics of the object's class (from the model database).
    object_id : str
    estimator : {"imm", "detector", "ekf"}
        The filter (module docstring); ``"imm"`` by default.
    imm : IMMConfig, optional
        The IMM's modes and switching matrix (``estimator="imm"``); default :class:`IMMConfig`.
    start : {"first", "three"}
        Start from the first detection (default; the three-sample test still guards the
        track against an outlier start) or only from three agreeing samples.
    start_prior : StartPrior, optional
        The velocity envelope of a first-detection start.
    bias : BiasConfig or SensorBiasFilter, optional
        Estimate and remove sensor biases (a filter passed in may be shared between tracks).
    """

    #: What a copy shares with the original (:func:`~flightsim.estimation.ekf.deepcopy_sharing`):
    #: the motion model and the frozen configurations.
    _SHARED = frozenset(("motion", "imm_config", "start_prior"))

    def __init__(self, motion: MotionModel, object_id: str = "", estimator: str = "imm",
                 imm: IMMConfig | None = None, start: str = "first", start_prior: StartPrior | None = None,
                 bias: BiasConfig | SensorBiasFilter | None = None) -> None:
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, not {estimator!r}")
        if start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, not {start!r}")
        self.motion = motion
        self.object_id = object_id
        self.estimator = estimator
        self.imm_config = imm or _DEFAULT_IMM
        self._mode_names = tuple(md.name for md in self.imm_config.modes)
        self.start = start
        self.start_prior = start_prior or StartPrior()
        self.bias = bias if isinstance(bias, SensorBiasFilter) or bias is None else SensorBiasFilter(bias)
        self.ekf: ObjectEKF | ObjectIMM | None = None
        self.confirmed = False
        self.t_s: float | None = None  # last sample stepped
        self.t_update_s: float | None = None  # last sample with an accepted measurement
        self._window: list[tuple[float, np.ndarray, np.ndarray]] = []
        #: Times of tentative measurements dropped because they broke a straight-line triple.
        self.discarded: list[float] = []
        self.dropped = False
        self._init_gate = chi2_quantile(min(motion.noise.gate_probability, 1 - 1e-12), 3)

    def __deepcopy__(self, memo: dict) -> Track:
        return deepcopy_sharing(self, memo, self._SHARED)

    def fork(self) -> Track:
        """A copy that steps on its own: what the track pool steps when two TCUs' histories part.

        It shares the original's arrays, which a step replaces rather than writes
        (:meth:`~flightsim.estimation.ekf.ObjectEKF.fork`), and copies what a step changes in
        place: the start window, the discarded times and the bias filter (deep-copied). The two
        then step bit for bit as two deep copies would, for the cost of a few objects (a deep
        copy goes through ``copy.deepcopy`` for every array: ~40 us a track, on every sample
        of a track shared by several TCUs, as the first of them to step copies it).
        """
        new = Track.__new__(Track)
        new.__dict__.update(self.__dict__)
        if self.ekf is not None:
            new.ekf = self.ekf.fork()
        new._window = list(self._window)
        new.discarded = list(self.discarded)
        if self.bias is not None:
            new.bias = copy.deepcopy(self.bias)
        return new

    @property
    def initialized(self) -> bool:
        return self.ekf is not None

    def _triple_agrees(self) -> bool:
        return straight_line_nis(*self._window, self.motion.noise.accel_allowance_mps2) <= self._init_gate

    def _make_filter(self, x: np.ndarray, P: np.ndarray) -> ObjectEKF | ObjectIMM:
        if self.estimator == "imm":
            return ObjectIMM.from_config(self.motion, self.imm_config, x, P)
        return ObjectEKF(self.motion, x, P, detector=self.estimator == "detector")

    def _initialize(self) -> None:
        """The filter at the window's last sample, from its first and last samples."""
        m = self.motion
        (t0, p0, c0), (t2, pos, cov) = self._window[0], self._window[-1]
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
        self.ekf = self._make_filter(x, P)

    def _first_estimate(self, t_s: float, h_p: int, n_meas: int) -> Estimate:
        """The estimate from the first detection alone (:class:`StartPrior`).

        The state holds the measured position, the envelope's mean speed and heading 0 with
        a heading variance of the uniform circle (pi^2 / 3); the predicted positions stay at
        the measurement (the mean velocity of a uniform heading is zero) with the variance
        of every velocity of the envelope, ``E[s^2] / 2 (t - t_detect)^2`` per horizontal axis.
        """
        m, sp = self.motion, self.start_prior
        t1, pos, cov = self._window[-1]
        a, b = sp.speed_range_mps
        y = np.array([0.5 * (a + b), 0.0, pos[2]])
        x = m.state(y, y, pos[:2])
        J = m.initial_map()
        Sp = np.zeros((8, 8))
        Sp[0:3, 0:3] = np.diag(np.square(INITIAL_SETPOINT_SIGMA))
        Sp[3, 3] = (b - a) ** 2 / 12.0
        Sp[4, 4] = math.pi**2 / 3.0  # uniform heading
        Sp[5, 5] = cov[2, 2]
        Sp[6:8, 6:8] = cov[:2, :2]
        P = J @ Sp @ J.T
        ts = m.ts_s
        dt = (t_s - t1) + ts * np.arange(0, h_p + 1)  # since the measurement: now, then tau = 1 .. h_p
        grow = np.zeros((h_p + 1, 3, 3))
        grow[:, 0, 0] = grow[:, 1, 1] = sp.speed_ms2 / 2.0 * dt**2
        grow[:, 2, 2] = sp.climb_rate_mps**2 * dt**2
        covs = cov[None] + grow
        P[np.ix_([m.i_x, m.i_yy, m.i_z], [m.i_x, m.i_yy, m.i_z])] = covs[0]
        pred = Prediction(t_s, np.repeat(pos[None], h_p, axis=0), covs[1:], np.repeat(x[None], h_p, axis=0))
        report = UpdateReport((math.nan,) * n_meas, (False,) * n_meas)
        probs, names = self._modes()
        return Estimate(t_s, x, P, pred, report, probs, names, False, self._bias_state())

    def _modes(self) -> tuple[tuple[float, ...], tuple[str, ...]]:
        if self.estimator == "imm":
            names = self._mode_names
            if isinstance(self.ekf, ObjectIMM):
                return self.ekf.mode_probabilities, names
            return tuple(float(v) for v in self.imm_config.initial_probabilities), names
        return (1.0,), ("single",)

    def _bias_state(self) -> BiasState | None:
        return None if self.bias is None else self.bias.state()

    def _corrected(self, measurements: list[Measurement]) -> tuple[list[Measurement], np.ndarray | None]:
        if self.bias is None or not measurements:
            return list(measurements), None
        return self.bias.correct(measurements)

    def _output(self, t_s: float, report: UpdateReport, h_p: int) -> Estimate:
        x_filt, P_filt = self.ekf.x_filt, self.ekf.P_filt
        probs, names = self._modes()
        self.ekf.predict()
        pred = self.ekf.predict_horizon(h_p, t0_s=t_s)
        return Estimate(t_s, x_filt, P_filt, pred, report, probs, names, self.confirmed, self._bias_state())

    def _update(self, t_s: float, measurements: list[Measurement], corrected: list[Measurement],
                R_extra: np.ndarray | None, h_p: int) -> Estimate | None:
        """A sample of a filter that exists: coast over missed samples, update, predict."""
        ts = self.motion.ts_s
        n_steps = round((t_s - self.t_s) / ts)
        if n_steps < 1 or abs(t_s - self.t_s - n_steps * ts) > 1e-6 * ts:
            raise ValueError(f"track {self.object_id}: t = {t_s} s is not a TCU sample after {self.t_s} s")
        for _ in range(n_steps - 1):
            self.ekf.predict()
        self.t_s = t_s
        report = self.ekf.update(corrected, R_extra)
        if report.used:
            self.t_update_s = t_s
            if self.bias is not None:
                self.bias.update([m for m, r in zip(measurements, report.rejected) if not r])
        elif t_s - self.t_update_s > self.motion.noise.max_gap_s:
            self.dropped = True
            return None
        return self._output(t_s, report, h_p)

    def _started(self, t_s: float, n_meas: int, h_p: int) -> Estimate:
        """The filter just initialized at ``t_s`` from the window: its estimate, no update."""
        self.t_s = self.t_update_s = t_s
        report = UpdateReport((math.nan,) * n_meas, (False,) * n_meas)
        self.ekf.x_filt, self.ekf.P_filt = self.ekf.x_prior.copy(), self.ekf.P_prior.copy()
        return self._output(t_s, report, h_p)

    def step(self, t_s: float, measurements: list[Measurement], h_p: int = 1) -> Estimate | None:
        """Advance the track to sample ``t_s`` with its measurements (possibly none).

        Returns the estimate and prediction at ``t_s`` once the track is initialized
        (from the first detection with ``start="first"``), ``None`` while it is tentative
        or after it is dropped.
        """
        if self.dropped:
            return None
        corrected, R_extra = self._corrected(measurements)
        if self.confirmed or (self.ekf is not None and not measurements):
            # A confirmed track, or an unconfirmed filter coasting through a missed sample.
            return self._update(t_s, measurements, corrected, R_extra, h_p)
        first = self.start == "first"
        if not measurements:
            if self._window and t_s - self._window[-1][0] > self.motion.noise.max_gap_s:
                self._window.clear()
            return self._first_estimate(t_s, h_p, 0) if first and self._window else None
        if self.bias is not None:
            self.bias.update(measurements)
        pos, cov = fuse(corrected)
        self._window.append((t_s, pos, cov))
        if self.ekf is None:
            self.t_s = t_s
        if first and len(self._window) == 1:
            return self._first_estimate(t_s, h_p, len(measurements))
        if first and len(self._window) == 2:
            self._initialize()
            return self._started(t_s, len(measurements), h_p)
        if len(self._window) < 3:
            return None
        if not self._triple_agrees():
            self.discarded.append(self._window.pop(0)[0])
            if not first:
                return None
            self._initialize()  # restart from the last two
            return self._started(t_s, len(measurements), h_p)
        # Confirmed: the filter restarts from the agreeing triple (first and last sample, twice
        # the baseline of the provisional two-sample start: half its velocity error; at 10 m
        # of noise a two-sample heading can be off by 90 deg and the EKF would not recover).
        self.confirmed = True
        self._initialize()
        self._window.clear()
        return self._started(t_s, len(measurements), h_p)
