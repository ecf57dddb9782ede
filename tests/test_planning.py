"""The TCU's predictive controller (paper section 4): gradients, behaviour, constraints, fallbacks."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import approx_fprime

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer
from flightsim.identification.model import load_model
from flightsim.planning.mpc import FALLBACK_HOLD, FALLBACK_SHIFTED, FEAS_TOL, OPTIMAL
from flightsim.planning.tcu import TCU, ObjectReport, TCUConfig
from flightsim.planning.uav_model import DisturbanceObserver, InternalModel

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
UAV = load_model(ROOT / "identification/uav.json")
CLASSES = {c: MotionModel(load_model(ROOT / f"identification/{c}.json", ts_s=TS), NoiseConfig(measurement_m=2.0))
           for c in ("target", "obstacle")}


def report(oid, cls, t, pos, radius):
    return ObjectReport(oid, cls, (Measurement(t, np.asarray(pos, float), np.eye(3) * 4.0),), Ellipsoid.sphere(radius))


def fly(tcu, truth, n, target_fn, obstacles_fn=lambda k, p: [], check=None):
    """Close the loop on a truth UAV (the internal model itself, so the plan is exact); returns records."""
    recs = []
    for k in range(n):
        t = k * TS
        rec = tcu.step(t, truth.position_m.copy(), target_fn(k), obstacles_fn(k, truth.position_m))
        if check:
            check(rec)
        truth.advance(tcu.internal.r_applied)
        recs.append(rec)
    return recs


def assert_plan_feasible(rec):
    """Eqs. 32-35 hold for the returned plan; nothing is NaN; setpoints inside eqs. 32-33."""
    p, R = rec.problem, rec.plan.R.reshape(-1)
    assert np.all(np.isfinite(R)) and np.all(np.isfinite(rec.setpoints))
    lo, hi = p.bounds()
    assert np.all(R >= lo - 1e-9) and np.all(R <= hi + 1e-9)
    dr = p.increments(R)
    assert np.all(dr >= p.dr_lo - 1e-9) and np.all(dr <= p.dr_hi + 1e-9)
    if rec.plan.status == OPTIMAL:
        assert p.violation(R) <= FEAS_TOL


@pytest.mark.parametrize("update, disturbance", [("trapezoid", "mixture"), ("trapezoid", "wind"), ("euler", "ramp")])
def test_exact_gradients_of_cost_and_constraints(update, disturbance):
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.3, TCUConfig(h_c=4, h_p=12, position_update=update,
                                                                disturbance=disturbance))
    drift = np.array([0.0, 4.0 * TS, 0.0])  # the UAV drifts east of its model: a wind (or a ramp) is learned
    for k in range(3):
        tcu.step(k * TS, tcu.internal.position_m + k * drift, report("t", "target", k * TS, [1500, 800 + 11 * k, -420],
                                                                     50),
                 [report("o", "obstacle", k * TS, [600, 300 - 33 * k, -400], 200)])
    p, _, _, _ = tcu.problem(3 * TS, tcu.internal.position_m + 3 * drift,
                             report("t", "target", 6.0, [1500, 833, -420], 50),
                             [report("o", "obstacle", 6.0, [600, 200, -400], 200)])
    assert p.obstacles and p.target_m is not None
    assert p.trapezoid == (update == "trapezoid")
    # the mixture carries the along-track term when its wind hypothesis is within Occam's window
    has_wind = disturbance == "wind" or (disturbance == "mixture" and "wind" in tcu.observer.blend)
    assert (p.wind_mps is not None) == has_wind
    R = np.tile(p.r_prev, p.h_c) + np.random.default_rng(1).normal(0, [0.5, 0.1, 2.0] * p.h_c)
    _, g = p.cost_grad(R)
    np.testing.assert_allclose(g, approx_fprime(R, p.cost, 1e-6), rtol=1e-4, atol=1e-5 * np.abs(g).max())
    J = p.constraints_jac(R)
    Jn = np.array([approx_fprime(R, lambda x, i=i: p.constraints(x)[i], 1e-7) for i in range(J.shape[0])])
    np.testing.assert_allclose(J, Jn, atol=1e-5)


def test_without_obstacles_the_plan_turns_toward_the_target_intercept():
    # UAV north-bound at the origin; the target 1.5 km away at a bearing of 60 deg.
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0)
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    tgt = np.array([750.0, 1300.0, -400.0])
    recs = fly(tcu, truth, 6, lambda k: report("t", "target", k * TS, tgt + [0, -5.6 * TS * k, 0], 50),
               check=assert_plan_feasible)
    first = recs[2]  # the target track exists from the third sample
    assert first.target_m is not None and first.plan.status == OPTIMAL
    bearing = math.atan2(first.target_m[-1][1] - truth.position_m[1], first.target_m[-1][0] - truth.position_m[0])
    # the commanded heading moves from 0 toward the bearing of the predicted target
    assert 0.0 < recs[-1].setpoints[1] <= bearing + math.radians(5)
    assert recs[-1].setpoints[1] > math.radians(30)
    d_end = np.linalg.norm(recs[-1].uav_m[-1] - recs[-1].target_m[-1])
    assert d_end < np.linalg.norm(truth.position_m - recs[-1].target_m[-1])  # the plan closes in


def test_an_obstacle_on_the_straight_path_is_avoided_with_positive_clearance():
    # Target 3 km north; a 150 m obstacle 900 m north, drifting slowly west, in the way.
    cfg = TCUConfig(sensor=Ellipsoid.sphere(1200.0))
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, cfg)
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    obs0, v_obs, r_obs = np.array([900.0, 30.0, -400.0]), np.array([0.0, -2.0, 0.0]), 150.0
    contact = r_obs + 10.0  # obstacle radius + UAV safety radius

    def obstacles(k, p):
        return [report("o", "obstacle", k * TS, obs0 + v_obs * TS * k, r_obs)]

    clear_plan = []

    def check(rec):
        assert_plan_feasible(rec)
        if "o" in rec.obstacles:
            d = np.linalg.norm(rec.uav_m - rec.obstacles["o"].position_m, axis=1) - contact
            clear_plan.append(d.min())

    fly(tcu, truth, 3, lambda k: report("t", "target", k * TS, [3000, 0, -400], 50), obstacles, check)
    actual = []
    for k in range(3, 60):
        rec = tcu.step(k * TS, truth.position_m.copy(), report("t", "target", k * TS, [3000, 0, -400], 50),
                       obstacles(k, truth.position_m))
        check(rec)
        truth.advance(tcu.internal.r_applied)
        actual.append(np.linalg.norm(truth.position_m - (obs0 + v_obs * TS * (k + 1))) - contact)
    assert min(clear_plan) > 0.0  # every planned trajectory keeps clear of the predicted obstacle
    assert min(actual) > 0.0  # and so does the flight
    assert truth.position_m[0] > 1200.0  # and it got past it toward the target


def test_forced_solver_failure_falls_back_to_the_shifted_plan_then_to_holding():
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0)
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    recs = fly(tcu, truth, 4, lambda k: report("t", "target", k * TS, [1500, 900, -400], 50))
    assert recs[-1].plan.status == OPTIMAL
    prev = recs[-1].plan.R.copy()
    tcu.planner.config = replace(tcu.planner.config, max_iter=0)  # every start fails
    rec = tcu.step(4 * TS, truth.position_m.copy(), report("t", "target", 8.0, [1500, 900, -400], 50))
    assert rec.plan.status == FALLBACK_SHIFTED
    np.testing.assert_allclose(rec.plan.R[0], prev[1])
    assert_plan_feasible(rec)
    # A sensor range the UAV cannot stay inside makes every plan infeasible: hold the setpoints.
    tight = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(sensor=Ellipsoid.sphere(30.0)))
    rec = tight.step(0.0, np.array([0.0, 0.0, -400.0]))
    assert rec.plan.status == FALLBACK_HOLD and rec.plan.violation > 0.0
    np.testing.assert_allclose(rec.plan.R, np.tile(rec.problem.r_prev, (5, 1)))  # the setpoints held
    assert_plan_feasible(rec)


def test_every_plan_satisfies_the_constraints_in_a_busy_sky():
    rng = np.random.default_rng(3)
    cfg = TCUConfig(h_c=5, h_p=10)
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 24.0, 0.5, cfg)
    truth = InternalModel(UAV, [0, 0, -400], [24.0, 0.5, -400])
    obs = [(rng.uniform(300, 900, 3) * [1, 1, 0] + [0, 0, -400], rng.normal(0, 8, 3) * [1, 1, 0],
            rng.uniform(100, 250)) for _ in range(3)]

    def obstacles(k, p):
        out = []
        for i, (c, v, r) in enumerate(obs):
            pos = c + v * TS * k
            if np.linalg.norm(pos - p) < 550.0 + r:
                out.append(report(f"o{i}", "obstacle", k * TS, pos, r))
        return out

    statuses = []
    fly(tcu, truth, 40, lambda k: report("t", "target", k * TS, [2500, 2500 - 11 * k, -450], 50), obstacles,
        check=lambda rec: (assert_plan_feasible(rec), statuses.append(rec.plan.status)))
    assert statuses.count(OPTIMAL) >= 36


def test_disturbance_observer_learns_a_wind_drift():
    obs = DisturbanceObserver(TS, rate_noise_mps=0.3, meas_noise_m=2.0)
    rng = np.random.default_rng(0)
    for k in range(40):
        est = obs.step(np.array([0.0, 3.0 * TS * k, 0.0]) + rng.normal(0, 2.0, 3))
    np.testing.assert_allclose(est.rate_mps, [0.0, 3.0, 0.0], atol=0.5)
    pred = est.predict(10, TS)
    assert abs(pred[-1][1] - 3.0 * TS * 49) < 15.0


def test_enlarged_variance_is_contact_for_spheres():
    E = minkowski_outer(Ellipsoid.sphere(300.0).shape(), Ellipsoid.sphere(10.0).shape())
    np.testing.assert_allclose(E, np.eye(3) * 310.0**2)


def test_compiled_enlargement_is_numpys_to_the_bit():
    from flightsim.planning import _kernels
    from flightsim.planning.tcu import enlarged
    rng = np.random.default_rng(7)
    K, h = 40, 10
    A = rng.normal(size=(K, h, 3, 3)) * rng.uniform(1.0, 300.0, size=(K, h, 1, 1))
    Q1 = A @ np.swapaxes(A, -1, -2)
    B = rng.normal(size=(h, 3, 3)) * 10.0
    Q2 = B @ np.swapaxes(B, -1, -2)
    d = rng.normal(size=(K, h, 3)) * rng.uniform(0.1, 3000.0, size=(K, h, 1))
    d[3, 2] = 0.0  # no direction: the trace ratio
    d[5, 7] = [1e-9, 0.0, 0.0]
    for q1, q2 in ((Q1, Q2[None]), (Q1[:, :1], Q2[:1, None]), (Q1[:1, :1], Q2[None])):
        want = enlarged(np.broadcast_to(q1, (K, h, 3, 3)), np.broadcast_to(q2, (K, h, 3, 3)), d)
        assert np.array_equal(_kernels.enlarged(np.ascontiguousarray(q1), np.ascontiguousarray(q2), d), want)


@pytest.mark.parametrize("h_c, h_p", [(3, 10), (5, 20)])
def test_internal_model_responses_match_stepping_it(h_c, h_p):
    im = InternalModel(UAV, [0, 0, -400], [22.0, 0.2, -400])
    y_free, phi = im.responses(h_c, h_p)
    R = np.random.default_rng(2).normal([23, 0.5, -410], [1, 0.2, 5], (h_c, 3))
    y = y_free + phi @ R.reshape(-1)
    for tau in range(h_p + 1):
        np.testing.assert_allclose(y[tau], im.outputs, atol=1e-9)
        im.advance(R[min(tau, h_c - 1)])
