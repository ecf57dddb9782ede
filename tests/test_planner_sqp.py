"""The compiled SQP of the planner (flightsim.planning.sqp) on problems recorded from missions.

Checks: the Lagrangian Hessian against finite differences, both QP solvers against the
KKT conditions (and each other), the SQP's plans against the SLSQP path's costs and the
constraints of eqs. 32-35, and the fallbacks on a problem nothing can satisfy.
"""

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightsim.planning import _kernels, sqp
from flightsim.planning.mpc import FALLBACK_HOLD, FALLBACK_SHIFTED, FEAS_TOL, OPTIMAL, Planner, PlannerConfig, shifted

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_planner", ROOT / "benchmarks" / "planner.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


BENCH = _bench()
RECORDED = BENCH.load_problems()


def test_recorded_set_is_what_the_issue_asks_and_round_trips(tmp_path):
    sources = {s for s, _, _ in RECORDED}
    assert {"paper-case-1", "paper-case-2", "paper-case-2-3uav", "fleet-8x16", "fleet-3x64"} <= sources
    assert 200 <= len(RECORDED) <= 600
    assert max(len(p.obstacles) for _, p, _ in RECORDED) >= 4  # many obstacles at once
    # rotated ellipsoids: enlarged variances with off-diagonal terms
    assert any(abs(ob.M_m2[0, 0, 1]) > 1.0 for _, p, _ in RECORDED for ob in p.obstacles)
    assert (ROOT / "benchmarks/data/planner_problems.npz").stat().st_size < 2e6
    BENCH.save_problems(tmp_path / "x.npz", RECORDED[:20])
    again = BENCH.load_problems(tmp_path / "x.npz")
    for (s1, p1, v1), (s2, p2, v2) in zip(RECORDED[:20], again):
        assert s1 == s2 and (v1 is None) == (v2 is None)
        R = shifted(v1, p1)
        assert p1.cost(R) == p2.cost(R)
        np.testing.assert_array_equal(p1.constraints(R), p2.constraints(R))


def _with(pred):
    return [(p, prev) for _, p, prev in RECORDED if pred(p)]


def _lagrangian_grad(p, R, mu):
    """grad of j - mu^T g (mu on all constraint rows)."""
    _, g = p.cost_grad(R)
    return g - p.constraints_jac(R).T @ mu


@pytest.mark.parametrize("trap, wind", [(False, None), (True, None), (True, [0.6, 3.0, -4.0]), (False, [0.3, -2.0, 5.0])])
def test_lagrangian_hessian_matches_finite_differences(trap, wind):
    # Both position updates (eq. 11 and the trapezoid) and the along-track "wind" disturbance.
    p0, prev = max(_with(lambda q: q.sensor_Qinv is not None and q.target_m is not None),
                   key=lambda t: len(t[0].obstacles))
    p = replace(p0, trapezoid=trap, wind_mps=None if wind is None else np.array(wind))
    assert len(p.obstacles) >= 2
    rng = np.random.default_rng(3)
    R = shifted(prev, p) + rng.normal(0, [0.5, 0.05, 2.0] * p.h_c)
    m = p.constraints(R).shape[0]
    n, h_p = p.n, p.h_p
    mu = np.zeros(m)
    mu[2 * n:] = rng.uniform(0.1, 2.0, m - 2 * n)  # sensor and speed rows
    pre = p._pre()
    y, P, Jx, Jy, Jz, *_ = _kernels.evaluate(R, pre["y_free"], pre["phi2"], pre["p0_m"], pre["dist_m"], p.ts_s,
                                             pre["r_prev"], pre["lam3"], pre["target"], True, p.eps_m, pre["O"],
                                             pre["Minv"], pre["coef"], trap, pre["wind"])
    H = sqp.lagrangian_hessian(R, y, P, Jx, Jy, Jz, pre["phi2"], pre["lam3"], pre["target"], True, p.eps_m,
                               pre["O"], pre["Minv"], pre["coef"], True, pre["sc"], pre["sQ"], True,
                               pre["speed_hi"] ** 2, p.ts_s, mu[2 * n:2 * n + h_p], mu[2 * n + h_p:2 * n + 2 * h_p],
                               mu[2 * n + 2 * h_p:], trap, pre["wind"])
    step = 1e-6 * np.maximum(1.0, np.abs(R))
    Hn = np.empty((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = step[k]
        Hn[:, k] = (_lagrangian_grad(p, R + e, mu) - _lagrangian_grad(p, R - e, mu)) / (2 * step[k])
    np.testing.assert_allclose(H, H.T, atol=1e-12 * np.abs(H).max())
    np.testing.assert_allclose(H, Hn, rtol=1e-4, atol=1e-5 * np.abs(H).max())
    # and the gradient of the cost and the constraint Jacobian (the kernels the SQP shares)
    _, g = p.cost_grad(R)
    gn = np.array([(p.cost(R + e) - p.cost(R - e)) / (2 * step[k]) for k, e in
                   enumerate(np.diag(step))])
    np.testing.assert_allclose(g, gn, rtol=1e-5, atol=1e-6 * np.abs(g).max())
    J = p.constraints_jac(R)
    Jn = np.array([(p.constraints(R + e) - p.constraints(R - e)) / (2 * step[k]) for k, e in
                   enumerate(np.diag(step))]).T
    np.testing.assert_allclose(J, Jn, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_kernel_positions_match_the_numpy_motion_equations():
    # _kernels.evaluate (compiled) against uav_model.motion_positions (numpy), both updates, with wind.
    from flightsim.planning.uav_model import motion_positions
    p0, prev = _with(lambda q: q.target_m is not None)[5]
    for trap in (False, True):
        for wind in (None, np.array([0.5, -3.0, 4.0])):
            p = replace(p0, trapezoid=trap, wind_mps=wind)
            R = shifted(prev, p)
            y, P, _ = p.trajectory(R)
            xy = motion_positions(y, p.p0_m, p.ts_s, trap, wind) + p.dist_m[:, :2]
            np.testing.assert_allclose(P[:, :2], xy, atol=1e-9)
            np.testing.assert_allclose(P[:, 2], y[1:, 2] + p.dist_m[:, 2], atol=1e-9)
    # and the two updates differ by what the trapezoid adds: half a step of the velocity change
    a = replace(p0, trapezoid=False)
    b = replace(p0, trapezoid=True)
    R = shifted(prev, p0)
    assert np.abs(a.trajectory(R)[1] - b.trajectory(R)[1]).max() > 0.01


def test_sqp_solves_trapezoid_and_wind_problems_to_kkt_points():
    sq = Planner()
    for _, p0, prev in RECORDED[::25]:
        p = replace(p0, trapezoid=True, wind_mps=np.array([0.3, 4.0, -3.0]))
        res = sq.solve(p, prev)
        assert res.status == OPTIMAL
        R = res.R.reshape(-1)
        assert p.violation(R) <= FEAS_TOL
        again = sqp.solve(p, R)
        assert again.status == sqp.CONVERGED and again.iterations <= 2


def _random_qp(rng, n=8, m=20):
    A = rng.normal(size=(n, n))
    H = A @ A.T + 0.1 * np.eye(n)
    q = rng.normal(size=n) * 3
    G = rng.normal(size=(m, n))
    G[: m // 2] *= rng.random((m // 2, n)) < 0.3  # sparse rows too
    x_feas = rng.normal(size=n)
    h = G @ x_feas - rng.uniform(0, 1, m)  # x_feas strictly feasible
    return H, q, G, h


def _kkt(H, q, G, h, x, z, tol):
    assert np.all(z >= -tol)
    assert np.all(G @ x - h >= -tol)
    np.testing.assert_allclose(H @ x + q - G.T @ z, 0.0, atol=tol * max(1.0, np.abs(q).max()))
    assert abs(z @ (G @ x - h)) <= tol * max(1.0, np.abs(z).sum())


@pytest.mark.parametrize("seed", range(8))
def test_qp_solvers_satisfy_kkt_and_agree(seed):
    H, q, G, h = _random_qp(np.random.default_rng(seed))
    guess = np.zeros(len(h), dtype=bool)
    x, z, ok = sqp.qp_dual_active_set(H, q, G, h, 200, 1e-12, guess)
    assert ok
    _kkt(H, q, G, h, x, z, 1e-8)
    assert (z > 0).any()  # the constraints matter in these
    xi, _zi, oki = sqp.qp_ipm(H, q, G, h, 60, 1e-10)
    assert oki
    np.testing.assert_allclose(xi, x, atol=1e-6)
    # Warm started from the right active set: the same point straight away; from a wrong one: still it.
    xw, _zw, _okw = sqp.qp_dual_active_set(H, q, G, h, 200, 1e-12, z > 0)
    np.testing.assert_allclose(xw, x, atol=1e-9)
    xb, _zb, okb = sqp.qp_dual_active_set(H, q, G, h, 200, 1e-12, ~(z > 0))
    assert okb
    np.testing.assert_allclose(xb, x, atol=1e-8)


def test_qp_reports_an_infeasible_qp():
    H, q = np.eye(2), np.zeros(2)
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    h = np.array([1.0, 0.0])  # x0 >= 1 and x0 <= 0
    assert not sqp.qp_dual_active_set(H, q, G, h, 50, 1e-12, np.zeros(2, dtype=bool))[2]
    assert not sqp.qp_ipm(H, q, G, h, 60, 1e-10)[2]


def test_sqp_plans_are_feasible_kkt_points_at_most_slsqp_cost():
    sq, sl = Planner(), Planner(PlannerConfig(method="slsqp"))
    sample = RECORDED[::10]
    worse = []
    for _, p, prev in sample:
        a, b = sq.solve(p, prev), sl.solve(p, prev)
        assert a.status == OPTIMAL
        R = a.R.reshape(-1)
        assert p.violation(R) <= FEAS_TOL
        ca = p.cost(R)
        if b.status == OPTIMAL and ca > p.cost(b.R.reshape(-1)) * (1 + 1e-3) + 1e-9:
            worse.append((ca, p.cost(b.R.reshape(-1))))
        # A KKT point: restarted at its own solution the SQP stops at once, where it is.
        again = sqp.solve(p, R)
        assert again.status == sqp.CONVERGED and again.iterations <= 2
        assert abs(p.cost(again.R) - ca) <= 1e-6 * max(1.0, abs(ca))
    assert len(worse) <= len(sample) // 30, worse  # at most one in thirty a worse local minimum


def test_sqp_start_from_infeasible_point_reaches_feasibility():
    # A start outside eq. 32 (the heading setpoint turned by a radian at once): the merit function's
    # penalty brings the iterates back inside.
    p, _prev = _with(lambda q: q.sensor_Qinv is not None and not q.obstacles)[0]
    R0 = np.tile(p.r_prev, p.h_c).reshape(p.h_c, 3)
    R0[:, 1] += 1.0
    assert p.violation(R0.reshape(-1)) > 0.3  # eq. 32: a 57 deg heading step against 30 deg per sample
    out = sqp.solve(p, R0.reshape(-1))
    assert out.status == sqp.CONVERGED and p.violation(out.R) <= FEAS_TOL


@pytest.mark.parametrize("method", ["sqp", "slsqp"])
def test_infeasible_problem_falls_back(method):
    # A 1 m sensor ellipsoid at the UAV: eq. 34 cannot hold once it moves at >= 17 m/s.
    _, p, prev = next(t for t in RECORDED if t[2] is not None and t[1].sensor_Qinv is not None)
    bad = replace(p, sensor_Qinv=np.eye(3))
    pl = Planner(PlannerConfig(method=method))
    for prev_plan, want in ((None, FALLBACK_HOLD), (prev, FALLBACK_SHIFTED)):
        res = pl.solve(bad, prev_plan)
        assert res.status == want
        R = res.R.reshape(-1)
        assert np.all(np.isfinite(R))
        lo, hi = bad.bounds()
        assert np.all(R >= lo - 1e-9) and np.all(R <= hi + 1e-9)
        dr = bad.increments(R)
        assert np.all(dr >= bad.dr_lo - 1e-9) and np.all(dr <= bad.dr_hi + 1e-9)
        assert res.violation > 1e-3
        if want == FALLBACK_SHIFTED:
            np.testing.assert_allclose(R, _kernels.clip_plan(shifted(prev, bad), bad.r_prev, bad.dr_lo, bad.dr_hi,
                                                             bad.r_lo, bad.r_hi))


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method"):
        Planner(PlannerConfig(method="newton"))


def test_work_per_solve_has_no_tail_on_recorded_problems():
    # Iterations, not wall time (the machine's load is not the solver's): p95 <= 3x median.
    pl = Planner()
    its = np.array([pl.solve(p, prev).iterations for _, p, prev in RECORDED[::3]], dtype=float)
    assert np.percentile(its, 95) <= 3 * np.median(its)
    assert its.max() <= 10 * np.median(its)
    assert math.isfinite(its.sum())


def test_no_crawl_along_negative_curvature_on_synthetic_problems():
    # Synthetic problems 24 and 79 (seed 7) once took 505 and 222 iterations: the Hessian was
    # convexified at every iterate and full steps crept along a valley (issue 13). With the
    # extrapolated steps every problem of the set ends within a few dozen iterations, feasible.
    pl = Planner()
    items = BENCH.problems(120, 7)
    for i in (24, 28, 75, 79):
        p, prev = items[i]
        res = pl.solve(p, prev)
        assert res.status == OPTIMAL
        assert res.iterations <= 60, (i, res.iterations)


def test_convexified_reports_whether_the_hessian_was_positive_definite():
    H = np.diag([2.0, 1.0, 0.5])
    K, pd = sqp._convexified(H)
    assert pd and np.array_equal(K, H)
    K, pd = sqp._convexified(np.diag([2.0, -1.0, 0.5]))
    assert not pd
    np.testing.assert_allclose(K, np.diag([2.0, 1.0, 0.5]), atol=1e-12)
    np.testing.assert_allclose(sqp.convexify(np.diag([2.0, -1.0, 0.5])), K)


def test_distinct_starts_drops_those_near_an_earlier_kept_one_as_the_numpy_loop_did():
    from flightsim.planning.mpc import _SAME_START
    rng = np.random.default_rng(4)
    dropped = 0
    for _ in range(200):
        base = rng.normal([22.0, 0.0, -400.0], [3.0, 0.5, 10.0], (5, 3))
        S = np.array([base[rng.integers(0, 3)] + rng.normal(0.0, [0.3, 0.05, 1.2], (5, 3)) for _ in range(6)]).reshape(6, -1)
        if rng.uniform() < 0.2:
            S[rng.integers(0, 6), rng.integers(0, 15)] = np.nan
        unique = []  # the loop of Planner.starts before it was compiled
        for R in S:
            d = [np.abs(R - U).reshape(-1, 3).max(axis=0) for U in unique]
            if not any(x[0] < 0.5 and x[1] < math.radians(5.0) and x[2] < 2.0 for x in d):
                unique.append(R)
        keep = _kernels.distinct_starts(S, _SAME_START)
        assert keep.sum() == len(unique) and np.array_equal(np.array(unique), S[keep], equal_nan=True)
        dropped += len(S) - len(unique)
    assert 0 < dropped < 200 * 5
