"""The trajectory control unit of one UAV (paper Fig. 3).

Each sample the TCU takes the UAV's measured position and what it knows of the
target and of the obstacles (measurements, shapes), updates its estimators
(section 2, one track per object), predicts its own trajectory (section 4.3),
solves the predictive-control problem (section 4.4) and returns the autopilot
setpoints with a record of the plan.

Collision-criterion enlargement (eq. 29 and the remark after eq. 31): ``M`` is the
predicted variance of the obstacle's centre plus the shape matrix of an ellipsoid
holding the Minkowski sum of the obstacle's ellipsoid and the UAV's safety
ellipsoid (:func:`~flightsim.geometry.ellipsoid.minkowski_outer`). With no
uncertainty, ``chi^T M^-1 chi = 1`` is then contact of the two ellipsoids (exact for
spheres, outside it otherwise), and uncertainty widens the potential further.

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

import math
from dataclasses import dataclass, field

import numpy as np

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import Prediction
from flightsim.estimation.track import Track
from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer
from flightsim.identification.model import ObjectModel
from flightsim.planning import _kernels
from flightsim.planning.mpc import Planner, PlannerConfig, PlanResult
from flightsim.planning.problem import ObstacleTerm, PlanningProblem
from flightsim.planning.uav_model import DisturbanceEstimate, DisturbanceObserver, InternalModel


@dataclass(frozen=True, slots=True)
class TCUConfig:
    """Horizons, weights and limits of one UAV's TCU (SI units, radians)."""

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


@dataclass(frozen=True, slots=True)
class ObjectReport:
    """What the TCU is told of one object this sample (paper: ``n^m``, ``q``, ``rho``)."""

    object_id: str
    object_class: str
    measurements: tuple[Measurement, ...]
    shape: Ellipsoid


@dataclass(frozen=True, slots=True)
class PlanRecord:
    """The TCU's output for one sample."""

    t_s: float
    setpoints: np.ndarray  # (3,) sent to the autopilot: speed [m/s], heading [rad, wrapped], z [m]
    plan: PlanResult
    uav_m: np.ndarray  # (h_p, 3) predicted UAV positions (eq. 24)
    target_m: np.ndarray | None  # (h_p, 3)
    obstacles: dict[str, Prediction]
    disturbance: DisturbanceEstimate
    problem: PlanningProblem


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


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
    """

    def __init__(self, uav_model: ObjectModel, classes: dict[str, MotionModel], position_m, speed_mps: float,
                 heading_rad: float, config: TCUConfig | None = None) -> None:
        self.config = config or TCUConfig()
        self.classes = classes
        p = np.asarray(position_m, dtype=float)
        self.internal = InternalModel(uav_model, p, [speed_mps, heading_rad, p[2]])
        self.observer = DisturbanceObserver(uav_model.ts_s, self.config.disturbance_rate_noise_mps,
                                            self.config.position_noise_m)
        self.planner = Planner(self.config.planner)
        _kernels.warm_up()
        self.ts_s = uav_model.ts_s
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self.internal.reset()
        self.observer.reset()
        self.tracks: dict[str, Track] = {}
        self.prev_plan: np.ndarray | None = None
        #: This sample's (track, estimate) per object, for logs (cleared each sample).
        self.estimates: dict = {}

    def _track(self, rep: ObjectReport, t_s: float) -> Prediction | None:
        tr = self.tracks.get(rep.object_id)
        if tr is None:
            if rep.object_class not in self.classes:
                raise KeyError(f"no model for object class {rep.object_class!r}")
            tr = self.tracks[rep.object_id] = Track(self.classes[rep.object_class], rep.object_id)
        est = tr.step(t_s, list(rep.measurements), self.config.h_p)
        if tr.dropped:
            del self.tracks[rep.object_id]
        if est is not None:
            self.estimates[rep.object_id] = (tr, est)
        return None if est is None else est.prediction

    def problem(self, t_s: float, uav_position_m, target: ObjectReport | None,
                obstacles: list[ObjectReport]) -> tuple[PlanningProblem, dict, np.ndarray | None, DisturbanceEstimate]:
        """Update the estimators with this sample's information and build the planning problem."""
        c = self.config
        self.estimates = {}
        dist = self.observer.step(np.asarray(uav_position_m, dtype=float) - self.internal.position_m)
        target_pred = self._track(target, t_s) if target is not None else None
        reported = {o.object_id for o in obstacles}
        if c.forget_unreported_obstacles:
            for oid in [k for k in self.tracks if k not in reported and (target is None or k != target.object_id)]:
                del self.tracks[oid]
        terms, preds = [], {}
        Q_safe = c.safety.shape()
        d_pred = dist.predict(c.h_p, self.ts_s)
        for rep in obstacles:
            pred = self._track(rep, t_s)
            if pred is None:
                continue
            preds[rep.object_id] = pred
            E = minkowski_outer(rep.shape.shape(), Q_safe)
            M = pred.cov_m2 + E
            if not self._may_matter(pred.position_m, M, d_pred):
                continue
            det_e = float(np.linalg.det(E))
            k1_i = c.k1 * det_e ** (1.0 / 6.0) * math.sqrt(det_e)
            terms.append(ObstacleTerm(pred.position_m, M, k1_i))
        y_free, phi = self.internal.responses(c.h_c, c.h_p)
        th = self.internal.outputs[1]
        r_prev = self.internal.r_applied.copy()
        r_prev[1] = th + wrap(r_prev[1] - th)
        sensor_center = sensor_Qinv = None
        if c.sensor is not None:
            sensor_center = np.array(uav_position_m, dtype=float)  # a copy: the caller moves on
            sensor_Qinv = np.linalg.inv(c.sensor.shape(yaw_offset_rad=th))
        problem = PlanningProblem(
            ts_s=self.ts_s, h_c=c.h_c, h_p=c.h_p, y_free=y_free, phi=phi, p0_m=self.internal.position_m.copy(),
            dist_m=d_pred, r_prev=r_prev,
            r_lo=np.array([c.speed_range_mps[0], th - c.heading_span_rad, c.z_range_m[0]]),
            r_hi=np.array([c.speed_range_mps[1], th + c.heading_span_rad, c.z_range_m[1]]),
            dr_lo=-np.asarray(c.dr_max), dr_hi=np.asarray(c.dr_max), lam=np.asarray(c.lam),
            target_m=None if target_pred is None else target_pred.position_m, obstacles=tuple(terms), k2=c.k2,
            sensor_center_m=sensor_center, sensor_Qinv=sensor_Qinv,
            speed_lo_mps=c.speed_range_mps[0], speed_hi_mps=c.speed_range_mps[1])
        return problem, preds, None if target_pred is None else target_pred.position_m, dist

    #: An obstacle term is left out of the planning problem when its eq. 27 potential is below
    #: exp(-PRUNE_EXPONENT) of its weight everywhere the UAV can reach within the horizon: at
    #: exp(-60) ~ 1e-26 neither it nor its gradient changes a cost of order one in double precision.
    PRUNE_EXPONENT = 60.0

    def _may_matter(self, centers_m: np.ndarray, M_m2: np.ndarray, d_pred_m: np.ndarray) -> bool:
        """Whether an obstacle's potential (eq. 27) can be felt anywhere the UAV can be over the horizon.

        At step tau the predicted UAV position is ``p0 + ts sum_(j<tau) s_j [cos, sin] + d(tau)``
        (eq. 24), so horizontally it is within ``tau ts v_max`` of ``p0 + d(tau)``, with ``v_max``
        1.5 times the fastest speed the bounds allow (the internal model's speed response may
        overshoot its setpoint). The exponent of eq. 27, ``chi^T (k2 M)^-1 chi / 2``, is at least
        ``|chi_xy|^2 / (2 k2 tr M)``; an obstacle whose bound exceeds :attr:`PRUNE_EXPONENT` at
        every step contributes nothing (with many obstacles shared by a large fleet, most do not).
        """
        c = self.config
        tau = np.arange(1, c.h_p + 1)
        v_max = 1.5 * max(c.speed_range_mps[1], abs(float(self.internal.outputs[0])))
        reach = tau * self.ts_s * v_max
        rel = centers_m[:, :2] - (self.internal.position_m[:2] + d_pred_m[:, :2])
        gap = np.maximum(np.sqrt(np.sum(rel * rel, axis=1)) - reach, 0.0)
        expo = gap * gap / (2.0 * c.k2 * np.trace(M_m2, axis1=1, axis2=2))
        return bool(np.min(expo) <= self.PRUNE_EXPONENT)

    def step(self, t_s: float, uav_position_m, target: ObjectReport | None = None,
             obstacles: list[ObjectReport] | tuple = ()) -> PlanRecord:
        """One TCU sample: estimate, predict, solve; the returned setpoints are applied from ``t_s``."""
        problem, preds, target_m, dist = self.problem(t_s, uav_position_m, target, list(obstacles))
        # The internal model's heading is unwrapped and so are the plans: last sample's plan is on
        # the same branch as this sample's bounds.
        res = self.planner.solve(problem, self.prev_plan)
        _, P, _ = problem.trajectory(res.R.reshape(-1))
        r0 = res.R[0].copy()
        self.internal.advance(r0)
        self.prev_plan = res.R.copy()
        out = np.array([r0[0], wrap(r0[1]), r0[2]])
        return PlanRecord(t_s, out, res, P.copy(), target_m, preds, dist, problem)
