"""The TCU's obstacle terms against the exact contact radius worked by hand.

A UAV flying east with a 60 x 10 x 10 m safety ellipsoid (long along its heading) and a
300 m obstacle on its path: along the line between them the enlarged ellipsoid of eq. 29
must reach exactly 300 + 60 m from the obstacle's centre; with the obstacle abeam instead,
300 + 10 m. With spheres (10 m safety) the enlargement is the sphere of radius 310 m in every
direction and the weight is ``k1 r sqrt|E| = k1 310^4``. The potential's exponent, at the
exact contact point and no uncertainty, is ``-1/2`` (``chi^T M^-1 chi = 1``, ``k2 = 1``).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.geometry.ellipsoid import Ellipsoid
from flightsim.identification.model import load_model
from flightsim.planning.tcu import TCU, ObjectReport, TCUConfig

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
UAV = load_model(ROOT / "identification/uav.json")
CLASSES = {c: MotionModel(load_model(ROOT / f"identification/{c}.json", ts_s=TS), NoiseConfig(measurement_m=1.0))
           for c in ("target", "obstacle")}


def obstacle_terms(safety, obstacle_at, velocity, radius=300.0, k1=10.0, n=4):
    """Build the TCU's problem n samples running, east at 22 m/s from the origin, with exact measurements
    of a moving sphere. Only the problem is built (no plan is made or flown), so the warm-start plan
    is the setpoints held: the UAV's nominal positions are [0, 44 tau, -400] m, heading east."""
    cfg = TCUConfig(safety=safety, sensor=Ellipsoid.sphere(5000.0), k1=k1)
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, math.pi / 2, cfg)
    for k in range(n):
        t = k * TS
        pos = np.asarray(obstacle_at, float) + np.asarray(velocity, float) * t
        rep = ObjectReport("o", "obstacle", (Measurement(t, pos, np.eye(3) * 1.0),), Ellipsoid.sphere(radius))
        problem, preds, _, _ = tcu.problem(t, [0.0, 0.0, -400.0], None, [rep])
    assert "o" in preds and len(problem.obstacles) == 1
    nominal = np.array([[0.0, 22.0 * TS * tau, -400.0] for tau in range(1, cfg.h_p + 1)])
    return problem.obstacles[0], preds["o"], problem, nominal


def enlargement(term, pred):
    return term.M_m2 - pred.cov_m2


SAFETY = Ellipsoid(np.array([60.0, 10.0, 10.0]))


def support(Q, u):
    u = u / np.linalg.norm(u)
    return math.sqrt(u @ Q @ u)


@pytest.mark.parametrize("where, velocity, axis", [
    ([0.0, 1500.0, -400.0], [0.0, 5.0, 0.0], 60.0),    # dead ahead: the long semi-axis along the line
    ([900.0, 0.0, -400.0], [0.0, 22.0, 0.0], 10.0),    # abeam to the north: about the short one
])
def test_the_enlargement_is_exact_contact_toward_the_uav_with_the_safety_ellipsoid_turned(where, velocity, axis):
    term, pred, _problem, nominal = obstacle_terms(SAFETY, where, velocity)
    E = enlargement(term, pred)
    Qs = SAFETY.shape(math.pi / 2)  # turned to the heading: long east-west
    Qo = np.eye(3) * 300.0**2
    rng = np.random.default_rng(0)
    for Ek, c, p in zip(E, pred.position_m, nominal):
        d = p - c
        # along the line from the obstacle to the UAV: exactly the sum of the supports (contact)
        assert support(Ek, d) == pytest.approx(support(Qo, d) + support(Qs, d), rel=1e-6)
        # and it holds the Minkowski sum in every direction
        for v in rng.normal(size=(200, 3)):
            assert support(Ek, v) >= support(Qo, v) + support(Qs, v) - 1e-6
    # the first step by hand: dead ahead the contact radius is 300 + 60, abeam nearly 300 + 10
    d = nominal[0] - pred.position_m[0]
    assert support(E[0], d) == pytest.approx(300.0 + axis, abs=5.0)
    np.testing.assert_allclose(term.position_m, pred.position_m)


def test_spheres_enlarge_to_the_sum_of_the_radii_and_weigh_k1_r4():
    term, pred, p, _ = obstacle_terms(Ellipsoid.sphere(10.0), [300.0, 1500.0, -400.0], [0.0, -5.0, 0.0], k1=7.0)
    E = enlargement(term, pred)
    for Ek in E:
        np.testing.assert_allclose(Ek, np.eye(3) * 310.0**2, rtol=1e-9, atol=1e-6)
    assert term.k1 == pytest.approx(7.0 * 310.0**4, rel=1e-9)
    # the potential of eq. 27 without uncertainty at contact: exp(-1/2) of its peak
    assert p.k2 == 1.0
    chi = np.array([0.0, -310.0, 0.0])
    assert float(chi @ np.linalg.solve(Ek, chi)) == pytest.approx(1.0, rel=1e-9)


def test_heading_bound_of_a_bank_limit_worked_by_hand():
    # g tan(30 deg) / 32 m/s = 0.17693 rad/s, over 2 s: 0.35386 rad < the 30 deg of eq. 32
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig(bank_limit_rad=math.radians(30.0)))
    dr = tcu.dr_max()
    assert dr[1] == pytest.approx(9.80665 * math.tan(math.radians(30.0)) / 32.0 * 2.0, rel=1e-12)
    assert (dr[0], dr[2]) == (2.0, 10.0)
    wide = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig(bank_limit_rad=math.radians(80.0)))
    assert wide.dr_max()[1] == pytest.approx(math.radians(30.0))  # the bank allows more: eq. 32's own bound
    assert TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0).dr_max()[1] == pytest.approx(math.radians(30.0))


def test_a_new_tcus_broadcast_variance_is_its_prior():
    # no measured mismatch yet: (position_noise + tau ts 1 m/s)^2 per axis, floored at mismatch_floor^2
    cfg = TCUConfig(position_noise_m=2.0, mismatch_floor_m=5.0)
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, cfg)
    cov = tcu.mismatch_cov()
    assert cov.shape == (cfg.h_p, 3, 3)
    for tau in range(1, cfg.h_p + 1):
        want = max((2.0 + 2.0 * tau) ** 2, 25.0)
        np.testing.assert_allclose(cov[tau - 1], np.eye(3) * want, rtol=1e-12)


def test_the_wind_observer_takes_the_tcus_noise_settings():
    cfg = TCUConfig(disturbance="wind", position_noise_m=3.0, wind_noise_mps=0.07, offset_noise_m=1.5)
    obs = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, cfg).observer
    np.testing.assert_allclose(obs.R, np.eye(2) * 9.0)
    np.testing.assert_allclose(np.diag(obs.Q)[[0, 1, 3, 4]], [1.5**2, 1.5**2, 0.07**2, 0.07**2])


def test_a_given_target_path_is_tracked_as_given_and_a_bad_one_refused():
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0)
    h = tcu.config.h_p
    path = np.column_stack([np.linspace(500, 900, h), np.full(h, 100.0), np.full(h, -400.0)])
    problem, _preds, target_m, _ = tcu.problem(0.0, [0.0, 0.0, -400.0], None, [], target_path_m=path)
    np.testing.assert_array_equal(target_m, path)
    np.testing.assert_array_equal(problem.target_m, path)
    for bad in (path[:-1], np.where(np.arange(h)[:, None] == 3, np.nan, path)):
        with pytest.raises(ValueError, match="target_path_m"):
            tcu.problem(0.0, [0.0, 0.0, -400.0], None, [], target_path_m=bad)


def test_enlarged_without_a_direction_is_the_trace_minimal_bound_per_step():
    from flightsim.geometry.ellipsoid import minkowski_outer
    from flightsim.planning.tcu import enlarged
    rng = np.random.default_rng(6)
    Qs = np.array([Ellipsoid(rng.uniform(5, 50, 3), rng.uniform(-3, 3, 3)).shape() for _ in range(4)])
    Qo = Ellipsoid(np.array([300.0, 100.0, 50.0]), np.array([0.0, 0.0, 0.5])).shape()
    E = enlarged(Qo, Qs)
    assert E.shape == (4, 3, 3)
    for Ek, Q in zip(E, Qs):
        np.testing.assert_allclose(Ek, minkowski_outer(Qo, Q), rtol=1e-12)


def test_slsqp_with_screened_starts_finds_the_sqp_plans_cost_near_an_obstacle():
    """The multistart path of method="slsqp" (screening runs, then the best finished)."""
    from flightsim.planning.mpc import OPTIMAL, Planner, PlannerConfig, shifted
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, math.pi / 2, TCUConfig(sensor=Ellipsoid.sphere(5000.0)))
    for k in range(3):
        rep = ObjectReport("o", "obstacle", (Measurement(k * TS, np.array([30.0, 700.0 - 10.0 * k, -400.0]),
                                                         np.eye(3)),), Ellipsoid.sphere(200.0))
        tgt = ObjectReport("t", "target", (Measurement(k * TS, np.array([0.0, 3000.0, -400.0]), np.eye(3)),),
                           Ellipsoid.sphere(50.0))
        problem, *_ = tcu.problem(k * TS, [0.0, 0.0, -400.0], tgt, [rep])
    slsqp = Planner(PlannerConfig(method="slsqp"))
    assert len(slsqp.starts(problem, shifted(None, problem))) > 2
    a = slsqp.solve(problem, None)
    b = Planner(PlannerConfig(method="sqp")).solve(problem, None)
    assert a.status == OPTIMAL and b.status == OPTIMAL
    ca, cb = problem.cost(a.R.reshape(-1)), problem.cost(b.R.reshape(-1))
    assert ca <= cb * 1.02 + 1e-6 and cb <= ca * 1.02 + 1e-6


def test_sqp_without_speed_bounds_is_the_problem_without_eq35():
    import dataclasses

    from flightsim.planning import sqp
    from flightsim.planning.mpc import shifted
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0)
    tgt = ObjectReport("t", "target", (Measurement(0.0, np.array([5000.0, 0.0, -400.0]), np.eye(3)),),
                       Ellipsoid.sphere(50.0))
    problem, *_ = tcu.problem(0.0, [0.0, 0.0, -400.0], tgt, [])
    def copy(**kw):  # a new problem (not dataclasses.replace: that would share the constants' cache)
        f = {x.name: getattr(problem, x.name) for x in dataclasses.fields(problem) if x.init and x.name != "_cache"}
        return type(problem)(**{**f, **kw})

    tight = copy(speed_lo_mps=17.0, speed_hi_mps=23.0)  # eq. 35 binds: it wants 32 m/s
    free = copy(speed_lo_mps=0.0, speed_hi_mps=math.inf)
    R0 = shifted(None, problem)
    with_35 = sqp.solve(tight, R0, max_iter=60)
    without = sqp.solve(tight, R0, max_iter=60, speed=False)
    reference = sqp.solve(free, R0, max_iter=60)
    assert np.max(np.abs(with_35.R - without.R)) > 0.5  # the bound matters here
    np.testing.assert_allclose(without.R, reference.R, rtol=0, atol=1e-9)


def test_observers_start_from_the_first_residual():
    from flightsim.planning.uav_model import DisturbanceObserver, MixtureObserver, WindObserver
    r = np.array([3.0, -4.0, 1.5])
    mix = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig(disturbance="mixture")).observer
    assert isinstance(mix, MixtureObserver)
    assert sum(mix.weights.values()) == pytest.approx(1.0)
    est = mix.step(r, None)
    np.testing.assert_allclose(est.offset_m, r, atol=1e-12)  # every model starts at the residual: so does the mixture
    d = DisturbanceObserver(TS, 0.3, 2.0)
    e = d.step(r)
    np.testing.assert_allclose(e.offset_m, r)
    np.testing.assert_allclose(e.rate_mps, 0.0)
    w = WindObserver(TS, meas_noise_m=2.0, wind_prior_mps=5.0, speed_bias_prior_mps=3.0)
    np.testing.assert_allclose(np.diag(w.P0), [4.0, 4.0, 9.0 + 1e-12, 25.0, 25.0])


# Found by these tests: the constants' cache was an __init__ field, so dataclasses.replace() shared it
# (fixed in planning/problem.py, 8a57e43).
def test_a_replaced_problem_is_solved_with_its_own_constants():
    import dataclasses

    from flightsim.planning import sqp
    from flightsim.planning.mpc import shifted
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0)
    tgt = ObjectReport("t", "target", (Measurement(0.0, np.array([5000.0, 0.0, -400.0]), np.eye(3)),),
                       Ellipsoid.sphere(50.0))
    problem, *_ = tcu.problem(0.0, [0.0, 0.0, -400.0], tgt, [])
    sqp.solve(problem, shifted(None, problem), max_iter=60)  # fills the original's cache
    tight = dataclasses.replace(problem, speed_lo_mps=17.0, speed_hi_mps=23.0)
    f = {x.name: getattr(tight, x.name) for x in dataclasses.fields(tight) if x.init and x.name != "_cache"}
    fresh = type(problem)(**f)
    R0 = shifted(None, problem)
    np.testing.assert_allclose(sqp.solve(tight, R0, max_iter=60).R, sqp.solve(fresh, R0, max_iter=60).R, atol=1e-9)
