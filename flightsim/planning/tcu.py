"""The trajectory control unit of one UAV (paper Fig. 3).

Each sample the TCU takes the UAV's measured position and what it knows of the
target and of the obstacles (measurements, shapes), updates its estimators
(section 2, one track per object), predicts its own trajectory (section 4.3),
solves the predictive-control problem (section 4.4) and returns the autopilot
setpoints with a record of the plan.

Collision-criterion enlargement (eq. 29 and the remark after eq. 31): ``M`` is the
predicted variance of the obstacle's centre plus the shape matrix of an ellipsoid
holding the Minkowski sum of the obstacle's ellipsoid and the UAV's safety
ellipsoid, the latter turned with the UAV's heading at each step of the horizon (the
headings of the warm-start plan, last sample's plan shifted). Of the family of outer
bounds ``(1 + 1/p) Q1 + (1 + p) Q2`` the member tangent to the Minkowski sum in the
direction from the obstacle to the UAV's warm-start position is taken
(:func:`enlarged`): with no uncertainty, ``chi^T M^-1 chi = 1`` is then contact of the
two ellipsoids exactly along that line (for spheres in every direction), and outside
it elsewhere; uncertainty widens the potential further. The same holds for other
UAVs' plans (``peers``, :mod:`flightsim.planning.peers`), their safety ellipsoid in
place of the obstacle's, widened by the relative motion over one sample
(:func:`flightsim.planning.peers.swept`).

At scale (issue 13) every object of a sample is handled at once: the obstacles' and the
peers' plans are stacked ((K, h_p, 3) centres, (K, h_p, 3, 3) variances), those whose
potential cannot be felt anywhere the UAV can reach are dropped by the bound of
:meth:`TCU._may_matter` with an upper bound of ``tr M`` that needs no enlargement
(:meth:`TCU._trace_bound`), and the rest are enlarged, swept and tested exactly, with the
same numbers as one object at a time (:meth:`TCU._term`).

``k1`` and ``k2`` (eq. 27): the potential of obstacle ``i`` is
``k1_i / sqrt|M| exp(-chi^T (k2 M)^-1 chi / 2)`` with ``k1_i = k1 r_i sqrt|E_i|``,
``E_i`` the enlarged ellipsoid and ``r_i = |E_i|^(1/6)`` its mean radius. That makes
``k1`` dimensionless and the same for an obstacle of any size: with no uncertainty,
at ``d`` radii from the centre the potential's slope is
``k1 (d / k2) exp(-d^2 / (2 k2))`` cost per metre, against at most 1 per step for the
target criterion (a distance).

* ``k2 = 1``: the Gaussian's 1-sigma ellipsoid is the enlarged obstacle itself, so
  the field hugs it: the slope falls from 0.61 k1 at contact to 0.27 k1 at 2 radii
  and 0.03 k1 at 3 radii (the paper asks that the field surround the obstacle, not
  reach across the sky);
* ``k1 = 10``: slope 6 at contact and 2.7 at 2 radii, so avoidance dominates
  tracking near the obstacle, and falls below it beyond about 2.5 radii (a larger
  ``k1`` makes a UAV that only just sensed the obstacle swerve from afar, then swing
  back when it leaves the sensor range).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import Prediction
from flightsim.estimation.track import Track
from flightsim.estimation.trackpool import TrackPool, make_key
from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer
from flightsim.identification.model import ObjectModel
from flightsim.planning import _kernels
from flightsim.planning._linalg import det as _det
from flightsim.planning._linalg import inv as _inv
from flightsim.planning.mpc import Planner, PlannerConfig, PlanResult
from flightsim.planning.peers import PeerPlan, quarter_square, swept
from flightsim.planning.problem import ObstacleStack, ObstacleTerm, PlanningProblem
from flightsim.planning.uav_model import (
    DISTURBANCES,
    POSITION_UPDATES,
    DisturbanceEstimate,
    DisturbanceObserver,
    InternalModel,
    MixtureObserver,
    WindObserver,
    motion_positions,
    track_regressor,
)

__all__ = ["TCU", "ObjectReport", "PeerPlan", "PlanRecord", "ReplayPoint", "TCUConfig", "enlarged", "wrap"]

G_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class TCUConfig:
    """Horizons, weights and limits of one UAV's TCU (SI units, radians).

    New with issues 11 and 14 (the others as in the paper, eqs. 26-35):

    position_update : {"trapezoid", "euler"}
        The internal model's and the plan's planar position update
        (:mod:`flightsim.planning.uav_model`; ``"euler"`` is the paper's eq. 11).
    bank_limit_rad : float or None
        When given, the heading increment bound of eq. 32 is
        ``min(dr_max[1], g tan(bank_limit) / v ts)`` with ``v`` the top of
        ``speed_range_mps`` (the slowest turn rate over the speeds the plan may choose);
        None: ``dr_max[1]``.
    disturbance : {"mixture", "wind", "gust", "ramp", "offset"}
        The disturbance model of eq. 24 (:mod:`flightsim.planning.uav_model`); ``"mixture"``
        weights the models of ``mixture_of`` by their recent prediction errors
        (:class:`~flightsim.planning.uav_model.MixtureObserver`).
    mixture_of : tuple of str
        The mixture's hypotheses. The first is the nominal one, the others its challengers
        (by default the paper's offset first; any model may be put first).
    mixture_challenger_prior : float
        Prior weight of the mixture's other hypotheses against the first, in (0, 1].
    offset_noise_m, wind_noise_mps : float
        Random walks per sample of the offset (``"offset"``, ``"wind"``) and of the
        along-track coefficients (``"wind"``).
    track_options : dict
        Keyword arguments of every :class:`~flightsim.estimation.track.Track` the TCU makes.
    mismatch_floor_m : float
        Floor of the standard deviation per axis of the variances :meth:`TCU.broadcast` sends.
    mismatch_memory : float
        Forgetting factor per sample of the measured mismatch statistics.
    """

    h_c: int = 5
    h_p: int = 10
    lam: tuple[float, float, float] = (2.0, 50.0, 0.2)  # eq. 26, cost per (m/s)^2, rad^2, m^2
    k1: float = 10.0
    k2: float = 1.0
    dr_max: tuple[float, float, float] = (2.0, math.radians(30.0), 10.0)  # eq. 32, per sample
    speed_range_mps: tuple[float, float] = (17.0, 32.0)  # eq. 33 on r_s and eq. 35 on the 3-D speed
    z_range_m: tuple[float, float] = (-4000.0, -30.0)  # eq. 33 on r_z
    heading_span_rad: float = math.radians(170.0)  # eq. 33: r_theta within this of the current heading
    safety: Ellipsoid = field(default_factory=lambda: Ellipsoid.sphere(10.0))
    sensor: Ellipsoid | None = field(default_factory=lambda: Ellipsoid.sphere(550.0))  # eq. 34
    disturbance_rate_noise_mps: float = 0.3
    position_noise_m: float = 2.0
    forget_unreported_obstacles: bool = True  # the paper: knowledge is lost outside all sensor ranges
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    position_update: str = "trapezoid"
    bank_limit_rad: float | None = None
    disturbance: str = "mixture"
    mixture_of: tuple[str, ...] = ("offset", "ramp", "wind", "gust")
    mixture_challenger_prior: float = 0.05
    offset_noise_m: float = 1.0
    wind_noise_mps: float = 0.05
    track_options: dict = field(default_factory=dict)
    mismatch_floor_m: float = 3.0
    mismatch_memory: float = 0.98

    def __post_init__(self) -> None:
        if self.position_update not in POSITION_UPDATES:
            raise ValueError(f"position_update must be one of {POSITION_UPDATES}, not {self.position_update!r}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance must be one of {DISTURBANCES}, not {self.disturbance!r}")
        bad = [m for m in self.mixture_of if m not in DISTURBANCES or m == "mixture"]
        if bad or not self.mixture_of:
            raise ValueError(f"mixture_of must name models of {DISTURBANCES[1:]}, not {self.mixture_of!r}")
        if not 0.0 < self.mixture_challenger_prior <= 1.0:
            raise ValueError(f"mixture_challenger_prior must be in (0, 1], not {self.mixture_challenger_prior!r}")
        if self.bank_limit_rad is not None and not 0.0 < self.bank_limit_rad < math.pi / 2:
            raise ValueError(f"bank_limit_rad must be in (0, pi/2), not {self.bank_limit_rad!r}")


@dataclass(frozen=True, slots=True)
class ObjectReport:
    """What the TCU is told of one object this sample (paper: ``n^m``, ``q``, ``rho``)."""

    object_id: str
    object_class: str
    measurements: tuple[Measurement, ...]
    shape: Ellipsoid


@dataclass(frozen=True, slots=True)
class ReplayPoint:
    """One "replay" prediction completed this sample.

    The internal model and the disturbance estimate as they were at ``t_made_s``, driven
    forward by the setpoints actually applied since: it predicts the UAV's position at
    ``t_made_s + tau ts`` (the convention of ``PlanRecord.uav_m[tau - 1]``), and isolates
    the model's mismatch from re-planning.

    Attributes
    ----------
    t_made_s : float
    tau : int
        1..h_p.
    position_m : ndarray, shape (3,)
    """

    t_made_s: float
    tau: int
    position_m: np.ndarray


@dataclass(frozen=True, slots=True)
class PlanRecord:
    """The TCU's output for one sample.

    Attributes
    ----------
    t_s : float
    setpoints : ndarray, shape (3,)
        Sent to the autopilot: speed [m/s], heading [rad, wrapped], z [m].
    plan : PlanResult
    uav_m : ndarray, shape (h_p, 3)
        Predicted UAV positions (eq. 24); ``uav_m[tau - 1]`` is the position at ``t_s + tau ts``.
    target_m : ndarray, shape (h_p, 3), or None
        The target positions tracked (eqs. 30-31): predicted, or the given path.
    obstacles : dict of str to Prediction
    disturbance : DisturbanceEstimate
    problem : PlanningProblem
    disturbance_m : ndarray, shape (h_p, 3)
        The stochastic part of eq. 24 in ``uav_m`` (``uav_m`` less the internal model's
        own prediction for the same setpoints): the additive part plus, with the
        ``"wind"`` model, the along-track displacement along the planned track.
    setpoints_plan : ndarray, shape (h_p, 3)
        The planned setpoint in force over the step ending at ``t_s + tau ts``
        (``R[min(tau - 1, h_c - 1)]``, held after ``h_c``; heading unwrapped as in the plan).
    replay : tuple of ReplayPoint
        The replay predictions completed this sample (one per tau = 1..h_p, fewer at the start).
    peers : tuple of str
        The peers whose plans entered eq. 27 this sample.
    """

    t_s: float
    setpoints: np.ndarray
    plan: PlanResult
    uav_m: np.ndarray
    target_m: np.ndarray | None
    obstacles: dict[str, Prediction]
    disturbance: DisturbanceEstimate
    problem: PlanningProblem
    disturbance_m: np.ndarray | None = None
    setpoints_plan: np.ndarray | None = None
    replay: tuple[ReplayPoint, ...] = ()
    peers: tuple[str, ...] = ()


#: The displacements and their quarter squares of no sweep (obstacles: :func:`_kernels.enlarged_variances`).
_NO_SWEEP = (np.zeros((0, 0, 3)), np.zeros((0, 0)))


@functools.lru_cache(maxsize=16)
def _shift_index(n: int, h_c: int) -> np.ndarray:
    """Rows ``1 .. n-1, n-1`` (at most ``h_c``): a plan of ``n`` setpoints one sample on, the last held."""
    idx = np.array([*range(1, n), n - 1][:h_c], dtype=np.intp)
    idx.flags.writeable = False
    return idx


@functools.lru_cache(maxsize=16)
def _held_index(h_p: int, h_c: int) -> np.ndarray:
    """``min(tau - 1, h_c - 1)`` for tau = 1..h_p: the plan's setpoint in force over each step."""
    idx = np.minimum(np.arange(h_p), h_c - 1)
    idx.flags.writeable = False
    return idx


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def enlarged(Q_obj_m2: np.ndarray, Q_uav_m2: np.ndarray, direction: np.ndarray | None = None) -> np.ndarray:
    """Outer ellipsoid(s) of the Minkowski sum of two centred ellipsoids, tangent to it along ``direction``.

    ``Q = (1 + 1/p) Q1 + (1 + p) Q2`` holds the sum for every ``p > 0``; with
    ``p = sqrt(l^T Q1 l / l^T Q2 l)`` its support in direction ``l`` is the sum's,
    ``sqrt(l^T Q1 l) + sqrt(l^T Q2 l)`` (exact contact along ``l``); without a direction
    (or a null one) the trace-minimal member (:func:`~flightsim.geometry.ellipsoid.minkowski_outer`).

    Parameters
    ----------
    Q_obj_m2, Q_uav_m2 : ndarray, shape (3, 3) or (..., h, 3, 3)
    direction : ndarray, shape (3,) or (..., h, 3), optional
        Leading dimensions (many objects at once) are batched.

    Returns
    -------
    ndarray, shape (..., h, 3, 3) (or (3, 3) for 2-D inputs and no direction)
    """
    Q1 = np.asarray(Q_obj_m2, dtype=float)
    Q2 = np.asarray(Q_uav_m2, dtype=float)
    if direction is None:
        if Q1.ndim == 2 and Q2.ndim == 2:
            return minkowski_outer(Q1, Q2)
        Q1, Q2 = np.broadcast_arrays(Q1, Q2)
        return np.array([minkowski_outer(a, b) for a, b in zip(Q1, Q2)])
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    Q1 = np.broadcast_to(Q1, d.shape + (3,))
    Q2 = np.broadcast_to(Q2, d.shape + (3,))
    a = np.einsum("...i,...ij,...j->...", d, Q1, d)
    b = np.einsum("...i,...ij,...j->...", d, Q2, d)
    t1 = np.trace(Q1, axis1=-2, axis2=-1)
    t2 = np.trace(Q2, axis1=-2, axis2=-1)
    tr = np.sqrt(t1 / t2)
    ok = (a > 1e-12 * t1) & (b > 1e-12 * t2)
    p = np.where(ok, np.sqrt(np.where(ok, a, 1.0) / np.where(ok, b, 1.0)), tr)
    return (1.0 + 1.0 / p)[..., None, None] * Q1 + (1.0 + p)[..., None, None] * Q2


class TCU:
    """Trajectory control unit of one UAV.

    Parameters
    ----------
    uav_model : ObjectModel
        The UAV's identified G(z) (its internal model).
    classes : dict of str to MotionModel
        Estimation models of the object classes it may meet (the model database).
    position_m, speed_mps, heading_rad : the UAV's initial state (settled flight)
    config : TCUConfig
    uav_id : str
        This UAV's id (what :meth:`broadcast` signs, and which peer plans are its own).
    pool : TrackPool, optional
        Tracks shared with the other TCUs of a mission while their inputs are identical
        (:mod:`flightsim.estimation.trackpool`): the same results, computed once.
    """

    def __init__(self, uav_model: ObjectModel, classes: dict[str, MotionModel], position_m, speed_mps: float,
                 heading_rad: float, config: TCUConfig | None = None, uav_id: str = "",
                 pool: TrackPool | None = None) -> None:
        self.config = c = config or TCUConfig()
        self.classes = classes
        self.uav_id = uav_id
        self.pool = pool
        self._keys: dict[str, int] = {}
        #: Per ellipsoid met (held with its id): trace bounds and sphere shape matrices.
        self._bounds: dict = {}
        p = np.asarray(position_m, dtype=float)
        self.internal = InternalModel(uav_model, p, [speed_mps, heading_rad, p[2]], c.position_update)
        self.ts_s = uav_model.ts_s
        self.observer = self._observer(c.disturbance)
        self.planner = Planner(c.planner)
        _kernels.warm_up()
        self.reset()

    def _observer(self, kind: str):
        c = self.config
        if kind == "wind":
            return WindObserver(self.ts_s, c.position_noise_m, c.wind_noise_mps, c.offset_noise_m,
                                trapezoid=self.internal.trapezoid)
        if kind == "mixture":
            return MixtureObserver({k: self._observer(k) for k in c.mixture_of}, self.ts_s, c.h_p,
                                   self.internal.trapezoid, challenger_prior=c.mixture_challenger_prior)
        return DisturbanceObserver(self.ts_s, c.disturbance_rate_noise_mps, c.position_noise_m, model=kind,
                                   offset_noise_m=c.offset_noise_m)

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self.internal.reset()
        self.observer.reset()
        if self.pool is not None:
            for key in self._keys.values():
                self.pool.release(key)
        self._keys = {}
        self.tracks: dict[str, Track] = {}
        self.prev_plan: np.ndarray | None = None
        #: This sample's (track, estimate) per object, for logs (cleared each sample).
        self.estimates: dict = {}
        self._prev_heading: float | None = None
        self._wind_now = None
        self._reach_now: tuple | None = None  # (d_pred, centre, radius) of :meth:`_reach`
        #: Replay snapshots: [t_made_s, steps done, DisturbanceEstimate, along-track displacement (2,)
        #: (None: no wind, zero), the estimate's additive path as lists (None: none given)].
        self._snapshots: deque = deque()
        #: The last h_p plans' predictions (t_made_s, uav_m (h_p, 3)), for the mismatch statistics.
        self._plans: deque = deque(maxlen=self.config.h_p)
        h = self.config.h_p
        self._mm_sum = np.zeros((h, 3, 3))
        self._mm_w = np.zeros(h)
        self._mm_prior: np.ndarray | None = None  # n0 times the prior of mismatch_cov, made once

    # --- estimation ------------------------------------------------------------------

    def _forget(self, oid: str) -> None:
        del self.tracks[oid]
        if self.pool is not None:
            self.pool.release(self._keys.pop(oid, None))

    def _track(self, rep: ObjectReport, t_s: float) -> Prediction | None:
        if self.pool is not None:
            return self._pooled_track(rep, t_s)
        tr = self.tracks.get(rep.object_id)
        if tr is None:
            if rep.object_class not in self.classes:
                raise KeyError(f"no model for object class {rep.object_class!r}")
            tr = self.tracks[rep.object_id] = Track(self.classes[rep.object_class], rep.object_id,
                                                    **self.config.track_options)
        est = tr.step(t_s, list(rep.measurements), self.config.h_p)
        if tr.dropped:
            self._forget(rep.object_id)
        if est is not None:
            self.estimates[rep.object_id] = (tr, est)
        return None if est is None else est.prediction

    def _pooled_track(self, rep: ObjectReport, t_s: float) -> Prediction | None:
        """:meth:`_track` through the shared pool (the same numbers, computed once per group)."""
        oid, cls = rep.object_id, rep.object_class
        if oid not in self.tracks and cls not in self.classes:
            raise KeyError(f"no model for object class {cls!r}")
        opts = self.config.track_options
        held = self._keys.get(oid)
        # what identifies a new track matters only when there is none yet (TrackPool.step)
        key, est = self.pool.step(held, t_s, list(rep.measurements), self.config.h_p,
                                  lambda: Track(self.classes[cls], oid, **opts),
                                  make_key(oid, cls, self.classes[cls], opts) if held is None else ())
        tr = self.pool.track(key)
        self._keys[oid] = key
        self.tracks[oid] = tr
        if tr.dropped:
            self._forget(oid)
        if est is not None:
            self.estimates[oid] = (tr, est)
        return None if est is None else est.prediction

    def _mismatch_update(self, t_s: float, measured_m: np.ndarray) -> None:
        """Fold this sample's measured position into the per-tau mismatch statistics."""
        lam = self.config.mismatch_memory
        idx, rows = [], []
        for t_made, uav_m in self._plans:
            tau = round((t_s - t_made) / self.ts_s)
            if 1 <= tau <= uav_m.shape[0]:
                idx.append(tau - 1)
                rows.append(uav_m[tau - 1])
        if idx:  # one at a time, in order (two plans of one sample, not in a mission, fold in turn); compiled
            _kernels.mismatch_fold(self._mm_sum, self._mm_w, np.array(idx, dtype=np.intp), np.array(rows),
                                   np.asarray(measured_m, dtype=float), lam)

    def mismatch_cov(self) -> np.ndarray:
        """Variance of this UAV's own prediction at each tau, (h_p, 3, 3) [m^2].

        The forgetting mean of ``(uav_m made tau samples ago - measured position)``
        outer products, blended with a prior of three samples of
        ``(position_noise + tau ts 1 m/s)^2`` per axis, each axis floored at
        ``mismatch_floor_m^2``.
        """
        c = self.config
        n0 = 3.0
        if self._mm_prior is None:  # the prior's three samples depend on the configuration alone
            tau = np.arange(1, c.h_p + 1)
            prior = ((c.position_noise_m + tau * self.ts_s * 1.0) ** 2)[:, None, None] * np.eye(3)[None]
            self._mm_prior = n0 * prior
        # (S + prior) / (w + n0), each axis floored: compiled (the numbers of its numpy form, tests/test_tcu_fast.py)
        return _kernels.mismatch_cov(self._mm_sum, self._mm_w, self._mm_prior, n0, c.mismatch_floor_m**2)

    # --- the planning problem --------------------------------------------------------

    def dr_max(self) -> np.ndarray:
        """Eq. 32's bounds per sample, the heading's limited by ``bank_limit_rad`` (see :class:`TCUConfig`)."""
        c = self.config
        dr = np.asarray(c.dr_max, dtype=float).copy()
        if c.bank_limit_rad is not None:
            rate = G_MPS2 * math.tan(c.bank_limit_rad) / max(c.speed_range_mps[1], 1e-3)
            dr[1] = min(dr[1], rate * self.ts_s)
        return dr

    def _nominal(self, y_free: np.ndarray, phi: np.ndarray, d_add: np.ndarray, dist: DisturbanceEstimate):
        """The warm-start plan's positions (h_p, 3) and headings (h_p,): last plan shifted (or the
        setpoints held), for the headings that turn the safety ellipsoid and the contact directions."""
        c = self.config
        if self.prev_plan is None:
            R = np.tile(self.internal.r_applied, c.h_c)
        else:  # rows 1.. then the last again (one fancy-indexing copy: the values of the stack)
            R = self.prev_plan[_shift_index(len(self.prev_plan), c.h_c)].reshape(-1)
        y = y_free + phi @ R
        P = motion_positions(y, self.internal.position_m, self.ts_s, self.internal.trapezoid,
                             dist.wind_mps if dist.has_wind else None, with_z=True) + d_add
        return P, y[1:, 1]

    def _term(self, centers_m, cov_m2, Q_other, Q_safe, nominal_m, k1_ref_E, d_pred, sweep=None):
        """One moving object's eq. 27 term (enlarged, weighted), or None if it cannot matter."""
        c = self.config
        E = enlarged(Q_other, Q_safe, nominal_m - centers_m)
        if sweep is not None:
            E = swept(E, sweep)
            k1_ref_E = E[0]
        M = cov_m2 + E
        if not self._may_matter(centers_m, M, d_pred):
            return None
        det_e = float(np.linalg.det(k1_ref_E))
        k1_i = c.k1 * det_e ** (1.0 / 6.0) * math.sqrt(det_e)
        return ObstacleTerm(np.ascontiguousarray(centers_m, dtype=float), M, k1_i)

    def _obstacle_terms(self, seen, nominal_m: np.ndarray, Q_safe: np.ndarray, Q_safe_ref: np.ndarray,
                        d_pred: np.ndarray) -> ObstacleStack | None:
        """The eq. 27 terms of the tracked obstacles ``seen`` ((report, prediction) pairs) at once, stacked
        (None if none can matter): :meth:`_term` on stacked arrays (the same numbers), those that cannot
        matter dropped first by the bound of :meth:`_may_matter` with :meth:`_trace_bound` for ``tr E``."""
        c = self.config
        centers = np.stack([pr.position_m for _, pr in seen])
        cov = np.stack([pr.cov_m2 for _, pr in seen])
        origin, reach = self._reach(d_pred)
        low = _kernels.cov_bound(centers, cov, np.array([self._trace_bound(rep.shape) for rep, _ in seen]), origin,
                                 reach, 2.0 * c.k2)  # _min_exponent with tr M <= tr C + the bound of tr E
        maybe = np.flatnonzero(low <= self.PRUNE_EXPONENT * (1.0 + 1e-6))
        if maybe.size == 0:
            return None
        shapes = [self._object_shape(seen[k][0].shape) for k in maybe]
        Q_obj = np.stack([Q for Q, _ in shapes])
        if maybe.size < len(seen):
            centers, cov = centers[maybe], cov[maybe]
        # enlarged, M = C + E and the exact bound of _min_exponent in one compiled pass
        _, M, low = _kernels.enlarged_variances(Q_obj[:, None], self._stacked_safety(Q_safe), nominal_m, centers, cov,
                                                *_NO_SWEEP, False, origin, reach, 2.0 * c.k2)
        ok = np.flatnonzero(low <= self.PRUNE_EXPONENT)
        if ok.size == 0:
            return None
        k1 = []
        for j in ok.tolist():
            k1_i = shapes[j][1]
            if k1_i is None:  # the weight depends on the two shapes alone: once per obstacle shape
                det_e = float(np.linalg.det(minkowski_outer(Q_obj[j], Q_safe_ref)))
                k1_i = c.k1 * det_e ** (1.0 / 6.0) * math.sqrt(det_e)
                shape = seen[maybe[j]][0].shape
                self._bounds[id(shape), "k1"] = (shape, k1_i)
            k1.append(k1_i)
        if ok.size < M.shape[0]:
            centers, M = centers[ok], M[ok]
        return ObstacleStack(np.ascontiguousarray(centers), M, np.array(k1))

    def _object_shape(self, shape: Ellipsoid) -> tuple[np.ndarray, float | None]:
        """An obstacle's shape matrix unturned and its eq. 27 weight if known (``_obstacle_terms``),
        kept per ellipsoid object (reports carry their class's ellipsoid every sample)."""
        hit = self._bounds.get((id(shape), "shape"))
        if hit is None or hit[0] is not shape:
            hit = self._bounds[id(shape), "shape"] = (shape, shape.shape())
        k1 = self._bounds.get((id(shape), "k1"))
        return hit[1], (k1[1] if k1 is not None and k1[0] is shape else None)

    def _peer_terms(self, peers, t_s: float, nominal_m: np.ndarray, Q_safe: np.ndarray, d_pred: np.ndarray
                    ) -> tuple[ObstacleStack | None, list[str]]:
        """The eq. 27 terms of all peers' plans at once (:meth:`_term` on stacked arrays, the same numbers),
        stacked, with the ids of the peers they come from (None and none if no plan can matter).

        Every plan is shifted onto this horizon (:meth:`~flightsim.planning.peers.PeerPlan.shifted`);
        those whose potential cannot be felt are dropped before any enlargement by the bound of
        :meth:`_may_matter` with an upper bound of ``tr M`` that needs no direction
        (:meth:`_trace_bound`; compiled: :func:`_kernels.peer_bound`); the rest are enlarged (eq. 29),
        swept (:func:`~flightsim.planning.peers.swept`) and tested exactly as one object is.
        """
        c = self.config
        kept, shifts, tr_e, spheres = [], [], [], []
        for peer in peers:
            sh = peer.shifted(t_s, self.ts_s, c.h_p)  # kept in the plan: once for all its receivers
            if sh is not None:
                kept.append(peer)
                shifts.append(sh)
                tb, sphere = self._peer_safety(peer.safety)
                tr_e.append(tb)
                spheres.append(sphere)
        if not kept:
            return None, []
        peers = kept
        packed = np.stack([sh.packed for sh in shifts])  # (K, h_p, 15): positions, steps, variances
        # The cheap bound first: tr M <= tr C + (sqrt(tr E_ub) + |rel| / 2)^2 (the sweep's trace), with
        # the relative displacements over each step (the first extrapolated back one step, for both).
        origin, reach = self._reach(d_pred)
        rel, low = _kernels.peer_bound(packed, nominal_m, np.array(tr_e), origin, reach, 2.0 * c.k2)
        maybe = np.flatnonzero(low <= self.PRUNE_EXPONENT * (1.0 + 1e-6))
        if maybe.size == 0:
            return None, []
        first = spheres[maybe[0]]
        if first is not None and all(spheres[k] is not None and spheres[k][0] == first[0] for k in maybe.tolist()):
            Q_peer = first[1][None, None]  # the usual fleet: one safety sphere
        else:
            Q_peer = np.empty((maybe.size, c.h_p, 3, 3))
            for j, k in enumerate(maybe.tolist()):
                sf = peers[k].safety
                Q_peer[j] = (spheres[k][1] if spheres[k] is not None
                             else [sf.shape(yaw_offset_rad=h) for h in shifts[k].heading_rad])
        if maybe.size < len(peers):  # (a dense fleet keeps most: no copies then)
            packed, rel = packed[maybe], rel[maybe]
        pos = packed[:, :, 0:3]
        # enlarged, swept (peers.swept), M = C + E and the exact bound of _min_exponent in one compiled pass
        E0, M, low = _kernels.enlarged_variances(Q_peer, self._stacked_safety(Q_safe), nominal_m, pos,
                                                 packed[:, :, 6:15].reshape(-1, c.h_p, 3, 3), rel, quarter_square(rel),
                                                 True, origin, reach, 2.0 * c.k2)
        ok = np.flatnonzero(low <= self.PRUNE_EXPONENT)
        if ok.size == 0:
            return None, []
        k1 = [c.k1 * de ** (1.0 / 6.0) * math.sqrt(de) for de in _det(E0[ok] if ok.size < len(E0) else E0).tolist()]
        used = [peers[k].uav_id for k in maybe[ok].tolist()]
        if ok.size < M.shape[0]:
            M = M[ok]
        return ObstacleStack(pos[ok], M, np.array(k1)), used

    def _peer_safety(self, sf: Ellipsoid) -> tuple[float, tuple | None]:
        """A peer's safety ellipsoid: :meth:`_trace_bound`, and for a sphere ``(key, shape matrix)`` with
        ``key`` its semi-axes and angles (None otherwise: it turns with the peer). Spheres of equal keys
        have the same shape matrix to the bit (the same computation on the same numbers), so that the
        ellipsoids of a fleet, each its UAV's own object, are one matrix for :func:`_kernels.enlarged`."""
        hit = self._bounds.get((id(sf), "peer"))
        if hit is None or hit[0] is not sf:
            sphere = None
            if sf.is_sphere:
                key = (*np.asarray(sf.semi_axes_m, float).tolist(), *np.asarray(sf.euler_rad, float).tolist())
                sphere = (key, sf.shape())
            hit = self._bounds[id(sf), "peer"] = (sf, self._trace_bound(sf), sphere)
        return hit[1], hit[2]

    def _safety_shape(self) -> np.ndarray:
        """This UAV's safety ellipsoid's shape matrix unturned (read only): the configuration's, so
        made once rather than every sample."""
        hit = self._bounds.get("own safety")
        if hit is None or hit[0] is not self.config.safety:
            Q = self.config.safety.shape()
            Q.flags.writeable = False
            hit = self._bounds["own safety"] = (self.config.safety, Q)
        return hit[1]

    def _safety_horizon(self, Q_ref: np.ndarray) -> np.ndarray:
        """The unturned safety shape at every step of the horizon, (h_p, 3, 3), a read-only view (the
        broadcast made once)."""
        hit = self._bounds.get("own safety horizon")
        if hit is None or hit[0] is not Q_ref:
            hit = self._bounds["own safety horizon"] = (Q_ref, np.broadcast_to(Q_ref, (self.config.h_p, 3, 3)))
        return hit[1]

    def _dr_bounds(self) -> tuple[float, float, float]:
        """:meth:`dr_max` as floats, kept per configuration."""
        hit = self._bounds.get("dr")
        if hit is None or hit[0] is not self.config:
            hit = self._bounds["dr"] = (self.config, tuple(self.dr_max().tolist()))
        return hit[1]

    def _stacked_safety(self, Q_safe: np.ndarray) -> np.ndarray:
        """``Q_safe`` (h_p, 3, 3) as the compiled :func:`enlarged` takes it, (1, h_p, 3, 3), or for a
        safety sphere (the same matrix at every step) its one matrix, (1, 1, 3, 3)."""
        return self._safety_shape()[None, None] if self.config.safety.is_sphere else Q_safe[None]

    def _trace_bound(self, other: Ellipsoid) -> float:
        """An upper bound of ``tr E`` for ``E = enlarged(Q_other, Q_safe, l)``, any direction ``l``, any yaw.

        ``tr E = tr Q1 + tr Q2 + tr Q1 / p + p tr Q2`` with ``p = sqrt(l^T Q1 l / l^T Q2 l)``
        (or ``sqrt(tr Q1 / tr Q2)``), within ``[q1_min / q2_max, q1_max / q2_min]`` (the
        semi-axes); a relative margin of 1e-9 covers the rounding of the turned matrices.
        """
        hit = self._bounds.get(id(other))
        if hit is not None and hit[0] is other:
            return hit[1]
        lo1, hi1 = other.radii
        lo2, hi2 = self.config.safety.radii
        t1 = float(np.sum(np.square(other.semi_axes_m)))
        t2 = float(np.sum(np.square(self.config.safety.semi_axes_m)))
        bound = (t1 + t2 + t1 * hi2 / lo1 + t2 * hi1 / lo2) * (1.0 + 1e-9)
        if len(self._bounds) > 1024:  # callers that make a new ellipsoid each sample: stay bounded
            self._bounds.clear()
        self._bounds[id(other)] = (other, bound)  # the object held: its id is not reused
        return bound

    def problem(self, t_s: float, uav_position_m, target: ObjectReport | None,
                obstacles: list[ObjectReport], peers=(), target_path_m=None
                ) -> tuple[PlanningProblem, dict, np.ndarray | None, DisturbanceEstimate]:
        """Update the estimators with this sample's information and build the planning problem."""
        c = self.config
        self.estimates = {}
        meas = np.asarray(uav_position_m, dtype=float)
        th_now = float(self.internal.outputs[1])
        heads = None if self._prev_heading is None else (self._prev_heading, th_now)
        dist = self.observer.step(meas - self.internal.position_m, heads)
        self._wind_now = dist.wind_mps if dist.has_wind else None
        self._mismatch_update(t_s, meas)
        if target_path_m is not None:
            target_m = np.array(target_path_m, dtype=float).reshape(-1, 3)
            if target_m.shape != (c.h_p, 3) or not np.all(np.isfinite(target_m)):
                raise ValueError(f"target_path_m must be a finite ({c.h_p}, 3) array, got shape {target_m.shape}")
            target_id = None
        else:
            target_pred = self._track(target, t_s) if target is not None else None
            target_m = None if target_pred is None else target_pred.position_m
            target_id = None if target is None else target.object_id
        reported = {o.object_id for o in obstacles}
        if c.forget_unreported_obstacles:
            for oid in [k for k in self.tracks if k not in reported and k != target_id]:
                self._forget(oid)
        y_free, phi = self.internal.responses(c.h_c, c.h_p)
        d_pred = dist.predict(c.h_p, self.ts_s)
        nominal, headings = self._nominal(y_free, phi, d_pred, dist)
        Q_safe_ref = self._safety_shape()
        Q_safe = (self._safety_horizon(Q_safe_ref) if c.safety.is_sphere
                  else np.array([c.safety.shape(yaw_offset_rad=h) for h in headings]))
        preds, seen = {}, []
        for rep in obstacles:
            pred = self._track(rep, t_s)
            if pred is not None:
                preds[rep.object_id] = pred
                seen.append((rep, pred))
        terms = self._obstacle_terms(seen, nominal, Q_safe, Q_safe_ref, d_pred) if seen else None
        own = [p for p in peers if not (p.uav_id == self.uav_id and self.uav_id)]
        peer_terms, used = self._peer_terms(own, t_s, nominal, Q_safe, d_pred) if own else (None, [])
        if terms is None or peer_terms is None:
            terms = terms or peer_terms or ()
        else:  # the obstacles' terms, then the peers'
            terms = terms.joined(peer_terms)
        self._used_peers = tuple(used)
        th = self.internal.outputs[1]
        r_prev = self.internal.r_applied.copy()
        r_prev[1] = th + wrap(r_prev[1] - th)
        sensor_center = sensor_Qinv = None
        if c.sensor is not None:
            sensor_center = np.array(uav_position_m, dtype=float)  # a copy: the caller moves on
            sensor_Qinv = _inv(c.sensor.shape(yaw_offset_rad=th))  # positive definite
        dr = self._dr_bounds()
        problem = PlanningProblem(
            ts_s=self.ts_s, h_c=c.h_c, h_p=c.h_p, y_free=y_free, phi=phi, p0_m=self.internal.position_m.copy(),
            dist_m=d_pred, r_prev=r_prev,
            r_lo=np.array([c.speed_range_mps[0], th - c.heading_span_rad, c.z_range_m[0]]),
            r_hi=np.array([c.speed_range_mps[1], th + c.heading_span_rad, c.z_range_m[1]]),
            dr_lo=np.array([-d for d in dr]), dr_hi=np.array(dr), lam=np.asarray(c.lam),
            target_m=target_m, obstacles=terms, k2=c.k2,
            sensor_center_m=sensor_center, sensor_Qinv=sensor_Qinv,
            speed_lo_mps=c.speed_range_mps[0], speed_hi_mps=c.speed_range_mps[1],
            trapezoid=self.internal.trapezoid, wind_mps=dist.wind_mps.copy() if dist.has_wind else None)
        return problem, preds, target_m, dist

    #: An obstacle term is left out of the planning problem when its eq. 27 potential is below
    #: exp(-PRUNE_EXPONENT) of its weight everywhere the UAV can reach within the horizon: at
    #: exp(-60) ~ 1e-26 neither it nor its gradient changes a cost of order one in double precision.
    PRUNE_EXPONENT = 60.0

    def _may_matter(self, centers_m: np.ndarray, M_m2: np.ndarray, d_pred_m: np.ndarray) -> bool:
        """Whether an obstacle's potential (eq. 27) can be felt anywhere the UAV can be over the horizon.

        At step tau the predicted UAV position is ``p0 + ts sum_(j<tau) v_j + d(tau)``
        (eq. 24), so horizontally it is within ``tau ts v_max`` of ``p0 + d(tau)``, with ``v_max``
        1.5 times the fastest speed the bounds allow (the internal model's speed response may
        overshoot its setpoint) plus the along-track disturbance's largest speed. The exponent of
        eq. 27, ``chi^T (k2 M)^-1 chi / 2``, is at least ``|chi_xy|^2 / (2 k2 tr M)``; an obstacle
        whose bound exceeds :attr:`PRUNE_EXPONENT` at every step contributes nothing (with many
        obstacles shared by a large fleet, most do not).
        """
        return bool(self._min_exponent(centers_m, np.trace(M_m2, axis1=1, axis2=2), d_pred_m)
                    <= self.PRUNE_EXPONENT)

    def _min_exponent(self, centers_m: np.ndarray, trace_m2: np.ndarray, d_pred_m: np.ndarray) -> np.ndarray:
        """The lower bound of :meth:`_may_matter` on eq. 27's exponent, smallest over the horizon, for
        centres (..., h_p, 3) and traces ``tr M`` (..., h_p): shape (...)."""
        origin, reach = self._reach(d_pred_m)
        rel = centers_m[..., :2] - origin
        gap = np.maximum(np.sqrt((rel * rel).sum(axis=-1)) - reach, 0.0)
        expo = gap * gap / (2.0 * self.config.k2 * trace_m2)
        return expo.min(axis=-1)

    def _reach(self, d_pred_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The planar centre ``p0 + d(tau)`` (h_p, 2) and radius ``tau ts v_max`` (h_p,) of where the UAV
        can be at each step (:meth:`_may_matter`); kept for the sample's ``d_pred_m`` (every bound of
        a sample asks for the same, and the state they come from only moves on in :meth:`step`)."""
        hit = self._reach_now
        if hit is not None and hit[0] is d_pred_m:
            return hit[1], hit[2]
        c = self.config
        v_w = float(np.sum(np.abs(self._wind_now))) if self._wind_now is not None else 0.0
        v_max = 1.5 * max(c.speed_range_mps[1], abs(float(self.internal.outputs[0]))) + v_w
        hit = self._bounds.get("tau ts")
        if hit is None or hit[0] != (c.h_p, self.ts_s):
            hit = self._bounds["tau ts"] = ((c.h_p, self.ts_s), np.arange(1, c.h_p + 1) * self.ts_s)
        reach = hit[1] * v_max
        origin = self.internal.position_m[:2] + d_pred_m[:, :2]
        self._reach_now = (d_pred_m, origin, reach)
        return origin, reach

    # --- one sample -------------------------------------------------------------------

    def step(self, t_s: float, uav_position_m, target: ObjectReport | None = None,
             obstacles: list[ObjectReport] | tuple = (), peers=(), target_path_m=None) -> PlanRecord:
        """One TCU sample: estimate, predict, solve; the returned setpoints are applied from ``t_s``.

        Parameters
        ----------
        t_s : float
        uav_position_m : (3,) the UAV's measured position now [m]
        target : ObjectReport, optional
            The target the mission manager gives (tracked, eqs. 23, 30-31).
        obstacles : sequence of ObjectReport
        peers : sequence of PeerPlan
            Other UAVs' plans (:meth:`broadcast`), possibly made samples ago: moving obstacles
            of eq. 27 (module docstring).
        target_path_m : ndarray, shape (h_p, 3), optional
            A known path to track instead of ``target`` (no track is made for it): the
            positions at ``t_s + tau ts``, tau = 1..h_p (a loiter point moving on a circle).
        """
        c = self.config
        problem, preds, target_m, dist = self.problem(t_s, uav_position_m, target, list(obstacles), peers,
                                                      target_path_m)
        # The internal model's heading is unwrapped and so are the plans: last sample's plan is on
        # the same branch as this sample's bounds.
        res = self.planner.solve(problem, self.prev_plan)
        y, P = problem.path(res.R.reshape(-1))
        own = motion_positions(y, problem.p0_m, self.ts_s, problem.trapezoid, with_z=True)
        r0 = res.R[0].copy()
        th0 = float(self.internal.outputs[1])
        # Replay snapshot of this sample, then every snapshot one step on with r0.
        self._snapshots.append([float(t_s), 0, dist, np.zeros(2) if dist.has_wind else None,
                                None if dist.path_m is None else dist.path_m.tolist()])
        self.internal.advance(r0)
        self._reach_now = None
        th1 = float(self.internal.outputs[1])
        self._prev_heading = th0
        replay = self._advance_snapshots(th0, th1)
        self.prev_plan = res.R.copy()
        self._plans.append((float(t_s), P.copy()))
        s0, h0, z0 = r0.tolist()
        out = np.array([s0, wrap(h0), z0])
        return PlanRecord(t_s, out, res, P.copy(), target_m, preds, dist, problem, P - own,
                          res.R[_held_index(c.h_p, c.h_c)],
                          replay, self._used_peers)

    def _advance_snapshots(self, th0: float, th1: float) -> tuple[ReplayPoint, ...]:
        ts = self.ts_s
        U = None
        px, py, pz = self.internal.position_m.tolist()
        rows = []
        for snap in self._snapshots:
            _, k, est, acc, path = snap
            k += 1
            snap[1] = k
            if acc is not None:  # an estimate with wind: its along-track displacement one period on
                if U is None:
                    U = track_regressor(th0, th1, self.internal.trapezoid)
                acc = snap[3] = acc + ts * (U @ est.wind_mps)
                a0, a1 = acc.tolist()
            else:
                a0 = a1 = 0.0
            row = path[k - 1] if path is not None and k <= len(path) else est.additive(k, ts).tolist()
            # the position + additive part, then + along-track displacement (zero without wind):
            # element-wise on Python floats, the numbers of the arrays
            rows.append([(px + row[0]) + a0, (py + row[1]) + a1, pz + row[2]])
        pos = np.array(rows, dtype=float).reshape(-1, 3)  # the points' positions are rows of one array
        out = tuple(ReplayPoint(snap[0], snap[1], p) for snap, p in zip(self._snapshots, pos))
        while self._snapshots and self._snapshots[0][1] >= self.config.h_p:
            self._snapshots.popleft()
        return out

    def broadcast(self, rec: PlanRecord) -> PeerPlan:
        """What this UAV sends its linked peers after the sample of ``rec``: its eq. 24 prediction
        ``rec.uav_m``, the variance per tau of its own measured mismatch (:meth:`mismatch_cov`),
        its safety ellipsoid and its planned headings."""
        y, _ = rec.problem.path(rec.plan.R.reshape(-1))
        return PeerPlan(self.uav_id, float(rec.t_s), rec.uav_m, self.mismatch_cov(), self.config.safety, y[1:, 1])
