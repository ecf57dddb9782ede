"""Synthetic truth for estimator studies: objects that do not fly the database model.

The estimator's model is the database's obstacle (``identification/obstacle.json``:
speed lag 10 s, heading second order at 0.4 rad/s with damping 0.9). The truths here
differ from it (:data:`TRUTH_MODELS`): a first-order heading lag, a faster and a
slower second-order one, other speed lags; all are simulated in continuous time at
0.1 s with trapezoidal position integration
(:class:`~flightsim.mission.objects.ModelObject`), not the model's Euler step of eq. 11.

A run (:func:`synthetic_run`) flies straight for 25-45 samples, then takes a new
heading setpoint (a turn of 20-90 deg, either side) every 25-45 samples (50-90 s at
ts = 2 s), with a speed setpoint change of 1-4 m/s (kept within 8-30 m/s) at half of
them; every change is a *manoeuvre start*, on average one every 35 samples (70 s: the
IMM's default ``manoeuvre_interval_s``). :data:`HOLDOUT_MODELS` are truths kept out of the
tuning. Measurements are the
true position plus white Gaussian noise of ``sigma_m`` per axis, optionally plus a
constant bias per sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from flightsim.mission.objects import ModelObject


@dataclass(frozen=True, slots=True)
class TruthModel:
    """A closed loop the truth flies: continuous-time speed, heading and altitude channels."""

    name: str
    speed: control.TransferFunction
    heading: control.TransferFunction
    altitude: control.TransferFunction

    @property
    def channels(self) -> tuple:
        return (self.speed, self.heading, self.altitude)


def _second(wn: float, zeta: float) -> control.TransferFunction:
    return control.tf([1.0], [1.0 / wn**2, 2.0 * zeta / wn, 1.0])


#: Truths unlike the database model (speed 10 s, heading 0.4 rad/s / 0.9, altitude 20 s).
TRUTH_MODELS = (
    TruthModel("heading-lag1", control.tf([1.0], [6.0, 1.0]), control.tf([1.0], [5.0, 1.0]),
               control.tf([1.0], [20.0, 1.0])),
    TruthModel("heading-lag2-fast", control.tf([1.0], [8.0, 1.0]), _second(0.5, 0.7), control.tf([1.0], [25.0, 1.0])),
    TruthModel("heading-lag2-slow", control.tf([1.0], [14.0, 1.0]), _second(0.28, 1.0),
               control.tf([1.0], [15.0, 1.0])),
)


#: Truths kept out of the tuning of the IMM's defaults (``benchmarks/estimation_coverage.py --holdout``):
#: a faster and a slower first-order heading, an under-damped and a fast second-order one.
HOLDOUT_MODELS = (
    TruthModel("holdout-lag1-3s", control.tf([1.0], [5.0, 1.0]), control.tf([1.0], [3.0, 1.0]),
               control.tf([1.0], [20.0, 1.0])),
    TruthModel("holdout-lag1-8s", control.tf([1.0], [20.0, 1.0]), control.tf([1.0], [8.0, 1.0]),
               control.tf([1.0], [20.0, 1.0])),
    TruthModel("holdout-lag2-underdamped", control.tf([1.0], [10.0, 1.0]), _second(0.35, 0.6),
               control.tf([1.0], [20.0, 1.0])),
    TruthModel("holdout-lag2-fast", control.tf([1.0], [4.0, 1.0]), _second(0.7, 0.8), control.tf([1.0], [20.0, 1.0])),
)


@dataclass(frozen=True, slots=True)
class TruthRun:
    """Truth and measurements at each TCU sample ``k`` (``t = k ts``).

    Attributes
    ----------
    truth_m : ndarray, shape (N, 3)
        True NED position [m].
    setpoints : ndarray, shape (N, 3)
        True setpoints [m/s, rad (unwrapped), m] in force over sample ``k``.
    meas_m : ndarray, shape (S, N, 3)
        Measurements of each of ``S`` sensors [m] (noise and bias included).
    starts : tuple of int
        Samples at which a manoeuvre starts (a new setpoint is applied right after sample ``k``).
    model : str
    sigma_m : float
    bias_m : ndarray, shape (S, 3)
        Each sensor's constant bias [m].
    """

    truth_m: np.ndarray
    setpoints: np.ndarray
    meas_m: np.ndarray
    starts: tuple[int, ...]
    model: str
    sigma_m: float
    bias_m: np.ndarray


def synthetic_run(seed: int, truth: TruthModel, sigma_m: float, n: int = 150, ts_s: float = 2.0,
                  speed_mps: float = 60.0 / 3.6, z_m: float = -400.0, sensors: int = 1,
                  bias_m: np.ndarray | None = None, interval: tuple[int, int] = (25, 45)) -> TruthRun:
    """Fly ``truth`` for ``n`` samples of ``ts_s`` with seeded manoeuvres and measure it.

    Parameters
    ----------
    seed : int
        Seeds the manoeuvres, the initial heading and the measurement noise.
    sensors : int
        Number of sensors measuring every sample (independent noises).
    bias_m : ndarray, shape (sensors, 3), optional
        Constant bias of each sensor [m]; zero by default.
    interval : (int, int)
        Range of samples between manoeuvre starts (uniform, inclusive).
    """
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-math.pi, math.pi)
    r = np.array([speed_mps, heading, z_m])
    obj = ModelObject(truth.channels, [0.0, 0.0, z_m], r)
    starts = []
    k_next = int(rng.integers(interval[0], interval[1] + 1))
    truth_m, sp = np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        truth_m[k] = obj.state().position_m
        sp[k] = obj.r
        if k == k_next:
            r = obj.r.copy()
            r[1] += rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(20.0, 90.0))
            if rng.random() < 0.5:
                r[0] = float(np.clip(r[0] + rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 4.0), 8.0, 30.0))
            obj.set_setpoints(r)
            starts.append(k)
            k_next = k + int(rng.integers(interval[0], interval[1] + 1))
        obj.advance(ts_s)
    bias = np.zeros((sensors, 3)) if bias_m is None else np.asarray(bias_m, dtype=float).reshape(sensors, 3)
    meas = truth_m[None] + bias[:, None, :] + rng.standard_normal((sensors, n, 3)) * sigma_m
    return TruthRun(truth_m, sp, meas, tuple(starts), truth.name, float(sigma_m), bias)


# --- running a track over a run, and scoring it -------------------------------------

def track_run(run: TruthRun, motion, h_p: int = 10, n: int | None = None, **track_options) -> dict:
    """Run a :class:`~flightsim.estimation.track.Track` over ``run``'s measurements (all sensors each sample).

    Sensor ``i``'s measurements have ``source = f"uav{i + 1}"``. ``track_options`` go to
    the Track (``estimator``, ``imm``, ``start``, ``bias``). Returns the estimate of each
    sample by index (samples without one are absent).
    """
    from flightsim.estimation.ekf import Measurement
    from flightsim.estimation.track import Track

    tr = Track(motion, "object", **track_options)
    cov = np.eye(3) * run.sigma_m**2
    ts = motion.ts_s
    est = {}
    for k in range(n if n is not None else run.truth_m.shape[0]):
        ms = [Measurement(k * ts, run.meas_m[i, k], cov, f"uav{i + 1}") for i in range(run.meas_m.shape[0])]
        e = tr.step(k * ts, ms, h_p)
        if e is not None:
            est[k] = e
    return est


#: Prediction categories of :func:`classify`.
CATEGORIES = ("straight", "turn", "straight, turn in horizon")


def classify(run: TruthRun, k: int, tau: int, after_s: float = 20.0, ts_s: float = 2.0) -> str:
    """Category of the prediction made at sample ``k`` for ``k + tau``.

    ``"turn"``: made within ``after_s`` after a manoeuvre start (``0 < (k - k_m) ts <= after_s``);
    otherwise straight flight at ``k``, split into ``"straight"`` (no start in the
    horizon) and ``"straight, turn in horizon"`` (a start ``k <= k_m < k + tau``: the
    object changes its setpoints during the horizon).
    """
    for km in run.starts:
        if 0 < (k - km) * ts_s <= after_s + 1e-9:
            return "turn"
    if any(k <= km < k + tau for km in run.starts):
        return "straight, turn in horizon"
    return "straight"


def score(run: TruthRun, est: dict, taus=(1, 5, 10), warm_up: int = 10) -> list[tuple]:
    """Per estimate and ``tau``: ``(category, tau, inside_xy (2,) bool, inside_z bool)``, 2-sigma per axis.

    The first ``warm_up`` samples of the run are left out (the track's start).
    """
    out = []
    N = run.truth_m.shape[0]
    for k, e in est.items():
        if k < warm_up:
            continue
        for tau in taus:
            if k + tau >= N or tau > e.prediction.position_m.shape[0]:
                continue
            err = run.truth_m[k + tau] - e.prediction.position_m[tau - 1]
            sd = np.sqrt(np.diag(e.prediction.cov_m2[tau - 1]))
            inside = np.abs(err) <= 2.0 * sd
            out.append((classify(run, k, tau), tau, inside[:2], bool(inside[2])))
    return out
