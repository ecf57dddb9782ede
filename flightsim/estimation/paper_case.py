"""The paper's obstacle (section 5) as an estimation study, with a truth that is not the model.

The obstacle flies at 60 km/h and 400 m altitude on heading -110 deg, switching to
-70 deg at ``k = 40`` (``t_s = 2 s``). The database model is
``identification/obstacle.json``; the truth differs from it (:data:`TRUE_OBSTACLE`):

* heading loop 20 % faster and less damped (0.48 rad/s, damping 0.8, against
  0.4 rad/s, 0.9),
* speed time constant 8 s against 10 s, altitude 25 s against 20 s,
* simulated in continuous time at 0.1 s with trapezoidal position integration
  (:class:`~flightsim.mission.objects.ModelObject`) instead of the model's Euler
  step over 2 s (eq. 11).

Measurements are the true position plus white noise of :data:`SIGMA_M` per axis; a
fraction may be replaced by outliers 20 sigma away in a random direction (a faulty
sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from flightsim.mission.objects import ModelObject

TS_S = 2.0
SPEED_MPS = 60.0 / 3.6
Z_M = -400.0
HEADING_BEFORE_DEG, HEADING_AFTER_DEG, SWITCH_K = -110.0, -70.0, 40
SIGMA_M = 2.0
TRUE_OBSTACLE = (
    control.tf([1.0], [8.0, 1.0]),
    control.tf([1.0], [1 / 0.48**2, 2 * 0.8 / 0.48, 1.0]),
    control.tf([1.0], [25.0, 1.0]),
)


@dataclass(frozen=True, slots=True)
class ObstacleRun:
    """Truth and measurements at each TCU sample.

    Attributes
    ----------
    truth_m : ndarray, shape (N, 3)
    meas_m : ndarray, shape (N, 3)
    outlier : ndarray of bool, shape (N,)
    """

    truth_m: np.ndarray
    meas_m: np.ndarray
    outlier: np.ndarray


def fly_obstacle(seed: int, n: int = 110, outliers: float = 0.0, sigma_m: float = SIGMA_M) -> ObstacleRun:
    """Fly the true obstacle ``n`` samples and measure it (seeded)."""
    rng = np.random.default_rng(seed)
    obj = ModelObject(TRUE_OBSTACLE, [0.0, 0.0, Z_M], [SPEED_MPS, math.radians(HEADING_BEFORE_DEG), Z_M])
    truth, zs, bad = [], [], []
    for k in range(n):
        if k == SWITCH_K:
            obj.set_setpoints([SPEED_MPS, math.radians(HEADING_AFTER_DEG), Z_M])
        p = obj.state().position_m
        z = p + rng.standard_normal(3) * sigma_m
        is_bad = bool(rng.random() < outliers)
        if is_bad:
            d = rng.standard_normal(3)
            z = p + 20.0 * sigma_m * d / np.linalg.norm(d)
        truth.append(p)
        zs.append(z)
        bad.append(is_bad)
        obj.advance(TS_S)
    return ObstacleRun(np.array(truth), np.array(zs), np.array(bad))


def track_obstacle(run: ObstacleRun, motion, h_p: int = 10, sigma_m: float = SIGMA_M, n: int | None = None,
                   **track_options):
    """Run a :class:`~flightsim.estimation.track.Track` over ``run``'s measurements.

    ``track_options`` go to the Track (``estimator``, ``imm``, ``start``, ``bias``).
    Returns ``(estimates, track)``: the estimate of each sample by index (samples
    before the track starts are absent) and the track itself.
    """
    from flightsim.estimation.ekf import Measurement
    from flightsim.estimation.track import Track

    tr = Track(motion, "obstacle", **track_options)
    cov = np.eye(3) * sigma_m**2
    est = {}
    for k in range(n if n is not None else len(run.meas_m)):
        e = tr.step(k * TS_S, [Measurement(k * TS_S, run.meas_m[k], cov, "sensor")], h_p)
        if e is not None:
            est[k] = e
    return est, tr


def coverage(run: ObstacleRun, est: dict, tau: int = 10) -> np.ndarray:
    """Per estimate, whether each axis of the ``tau``-step-ahead error is within 2 sigma; shape (M, 3)."""
    inside = []
    for k, e in est.items():
        if k + tau < len(run.truth_m):
            err = run.truth_m[k + tau] - e.prediction.position_m[tau - 1]
            inside.append(np.abs(err) <= 2.0 * np.sqrt(np.diag(e.prediction.cov_m2[tau - 1])))
    return np.array(inside)
