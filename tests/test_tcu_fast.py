"""Bit-identity pins of the planning bookkeeping's shortcuts (each replaces a numpy expression whose
exact rounding the mission outputs depend on: these tests fail if a numpy or BLAS changes that)."""

import numpy as np
import pytest

from flightsim.planning import _linalg

RNG_SEED = 20240607


def _bits(a) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


def test_stacked_matvec_is_each_matvec():
    """MixtureObserver: ``U @ w`` of many estimates as one stacked product (a matrix-matrix product of
    all of them rounds differently)."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(3000):
        U = rng.normal(size=(2, 3)) * rng.uniform(0.1, 10.0)
        ws = [rng.normal(size=3) * rng.uniform(0.01, 10.0) for _ in range(int(rng.integers(1, 12)))]
        one = np.array([U @ w for w in ws])
        stacked = (U[None] @ np.array(ws)[:, :, None])[:, :, 0]
        assert _bits(one) == _bits(stacked)


def test_identity_less_gain_columns():
    """WindObserver: ``I - K [I_2 0]`` as the identity less ``K`` in its first two columns."""
    rng = np.random.default_rng(RNG_SEED + 1)
    eye = np.eye(5)
    for _ in range(3000):
        K = rng.normal(size=(5, 2)) * rng.uniform(1e-6, 10.0)
        K[rng.random(size=(5, 2)) < 0.1] = 0.0
        IK = eye.copy()
        IK[:, :2] -= K
        assert _bits(IK) == _bits(eye - K[:, :2] @ eye[:2])


@pytest.mark.parametrize("n", [2, 3])
def test_inv_is_numpy_inv(n):
    rng = np.random.default_rng(RNG_SEED + n)
    for _ in range(2000):
        A = rng.normal(size=(n, n))
        A = A @ A.T + rng.uniform(0.01, 10.0) * np.eye(n)
        assert _bits(_linalg.inv(A)) == _bits(np.linalg.inv(A))
        assert _bits(_linalg.det(A)) == _bits(np.linalg.det(A))
    M = rng.normal(size=(4, 10, 3, 3))
    M = M @ np.swapaxes(M, -1, -2) + np.eye(3)
    assert _bits(_linalg.inv(M)) == _bits(np.linalg.inv(M))
    assert _bits(_linalg.det(M)) == _bits(np.linalg.det(M))


# --- the TCU's eq. 27 terms of obstacles and peers (issue 13: dozens per UAV per sample) -------------

def _tcu(**kw):
    from pathlib import Path

    from flightsim.estimation.motion import MotionModel
    from flightsim.estimation.noise import NoiseConfig
    from flightsim.identification.model import load_model
    from flightsim.planning.tcu import TCU, TCUConfig

    root = Path(__file__).resolve().parents[1]
    classes = {c: MotionModel(load_model(root / f"identification/{c}.json", ts_s=2.0), NoiseConfig(measurement_m=2.0))
               for c in ("target", "obstacle")}
    return TCU(load_model(root / "identification/uav.json"), classes, [0.0, 0.0, -400.0], 22.0, 0.0,
               TCUConfig(**kw), uav_id="me")


def _shift_numpy(P, C, lag, ts_s, h_p, sigma_mps):
    """The shift of a peer's plan as numpy computed it (``peers.shift_plan``): positions, variances, steps."""
    h = P.shape[0]
    idx = np.arange(lag, lag + h_p)
    inside = np.minimum(idx, h - 1)
    pos, cov = P[inside], C[inside]
    if lag + h_p > h:
        v = (P[-1] - P[-2]) if h > 1 else np.zeros(3)
        k = np.maximum(idx - (h - 1), 0)
        pos += k[:, None] * v
        grow = (sigma_mps * ts_s * k) ** 2
        cov += grow[:, None, None] * np.eye(3)
    step = pos - (np.concatenate((2 * pos[:1] - pos[1:2], pos[:-1])) if h_p > 1 else pos)
    return pos, cov, step


def test_compiled_shift_is_the_numpy_shift():
    from flightsim.planning import _kernels
    from flightsim.planning.peers import EXTRAPOLATION_SIGMA_MPS, PeerPlan

    rng = np.random.default_rng(RNG_SEED + 10)
    for _ in range(3000):
        h, h_p = int(rng.integers(1, 14)), int(rng.integers(1, 14))
        P = rng.normal(size=(h, 3)) * rng.uniform(1.0, 3000.0)
        P[rng.random(size=(h, 3)) < 0.05] = -0.0  # signed zeros: x + 0 k v turns -0 into +0
        C = rng.normal(size=(h, 3, 3)) * rng.uniform(0.1, 100.0)
        C[rng.random(size=(h, 3, 3)) < 0.2] = -0.0
        lag = int(rng.integers(0, h))
        ts = float(rng.choice([0.5, 1.0, 2.0, 0.3]))
        peer = PeerPlan("p", 0.0, P, C)
        want = _shift_numpy(peer.positions_m, peer.cov_m2, lag, ts, h_p, EXTRAPOLATION_SIGMA_MPS)
        got = peer.shifted(lag * ts, ts, h_p)
        assert _bits(got.positions_m) == _bits(want[0]) and _bits(got.cov_m2) == _bits(want[1])
        assert _bits(got.step_m) == _bits(want[2])
        assert _bits(got.packed) == _bits(_kernels.shifted_plan(peer.positions_m, peer.cov_m2, lag, h_p,
                                                                 EXTRAPOLATION_SIGMA_MPS * ts))


def _nominal_steps(nominal):
    return nominal - (np.vstack([2 * nominal[:1] - nominal[1:2], nominal[:-1]]) if len(nominal) > 1 else nominal)


@pytest.mark.parametrize("h", [1, 2, 10])
def test_compiled_peer_bound_is_the_numpy_bound(h):
    """The cheap bound of ``TCU._peer_terms`` as numpy computed it: relative steps, ``|rel|^2 / 4`` by
    ``np.sum``, ``tr M`` by ``np.einsum`` plus the sweep's trace bound, then ``TCU._min_exponent``."""
    from flightsim.planning import _kernels

    tcu = _tcu(h_p=h)
    rng = np.random.default_rng(RNG_SEED + 20 + h)
    for _ in range(300):
        K = int(rng.integers(1, 40))
        packed = rng.normal(size=(K, h, 15)) * rng.uniform(1.0, 2000.0, size=(K, 1, 1))
        packed[:, :, 6:15] = np.abs(packed[:, :, 6:15]) * 1e-2
        nominal = rng.normal(size=(h, 3)) * rng.uniform(1.0, 3000.0)
        d_pred = rng.normal(size=(h, 3)) * 5.0
        tr_e = rng.uniform(10.0, 1e5, size=K)
        if K > 2:
            packed[1, 0, 0] = np.nan
        rel_want = packed[:, :, 3:6] - _nominal_steps(nominal)
        q = 0.25 * np.sum(rel_want * rel_want, axis=-1)
        cov = packed[:, :, 6:15].reshape(K, h, 3, 3)
        tr_m = np.einsum("ktii->kt", cov) + (np.sqrt(tr_e[:, None]) + np.sqrt(q)) ** 2
        want = tcu._min_exponent(packed[:, :, 0:3], tr_m, d_pred)
        rel, low = _kernels.peer_bound(packed, nominal, tr_e, *tcu._reach(d_pred), 2.0 * tcu.config.k2)
        assert _bits(rel) == _bits(rel_want)
        assert _bits(low) == _bits(want)
        tb = rng.uniform(10.0, 1e5, size=K)
        want = tcu._min_exponent(packed[:, :, 0:3], np.einsum("ktii->kt", cov) + tb[:, None], d_pred)
        got = _kernels.cov_bound(packed[:, :, 0:3], np.ascontiguousarray(cov), tb, *tcu._reach(d_pred),
                                 2.0 * tcu.config.k2)
        assert _bits(got) == _bits(want)


def test_compiled_enlarged_variances_are_the_numpy_ones():
    """``M = C + swept(enlarged(Q1, Q2, nominal - centre), rel)`` (or unswept) and its exact bound, as numpy
    computes them (``tcu.enlarged``, ``peers.swept``, ``TCU._min_exponent``), also on views of stacked plans."""
    from flightsim.planning import _kernels
    from flightsim.planning.peers import quarter_square, swept
    from flightsim.planning.tcu import enlarged

    tcu = _tcu()
    h = tcu.config.h_p
    rng = np.random.default_rng(RNG_SEED + 30)
    for trial in range(200):
        K = int(rng.integers(1, 30))
        A = rng.normal(size=(K, h, 3, 3)) * rng.uniform(1.0, 50.0)
        Q1 = A @ np.swapaxes(A, -1, -2) + np.eye(3)
        B = rng.normal(size=(h, 3, 3)) * 10.0
        Q2 = B @ np.swapaxes(B, -1, -2) + np.eye(3)
        q1, q2 = [(Q1, Q2[None]), (Q1[:, :1], Q2[:1][None]), (Q1[:1, :1], Q2[None])][trial % 3]
        packed = rng.normal(size=(K, h, 15)) * rng.uniform(1.0, 2000.0)
        packed[:, :, 6:15] = np.abs(packed[:, :, 6:15])
        centers, cov = packed[:, :, 0:3], packed[:, :, 6:15].reshape(K, h, 3, 3)
        nominal = rng.normal(size=(h, 3)) * 1000.0
        if trial % 5 == 0:
            nominal[2] = centers[0, 2]  # no direction: the trace ratio
        d = rng.normal(size=(K, h, 3)) * 40.0
        d[0, 3] = 0.0  # no relative motion: E as it is
        d_pred = rng.normal(size=(h, 3))
        E = enlarged(np.broadcast_to(q1, (K, h, 3, 3)), np.broadcast_to(q2, (K, h, 3, 3)), nominal - centers)
        for sweep in (True, False):
            S = swept(E, d) if sweep else E
            M = cov + S
            want = tcu._min_exponent(centers, np.trace(M, axis1=-2, axis2=-1), d_pred)
            S0, M_got, low = _kernels.enlarged_variances(np.ascontiguousarray(q1), np.ascontiguousarray(q2), nominal,
                                                         centers, cov, d, quarter_square(d), sweep,
                                                         *tcu._reach(d_pred), 2.0)
            assert _bits(S0) == _bits(S[:, 0]) and _bits(M_got) == _bits(M) and _bits(low) == _bits(want)


def test_equal_safety_spheres_of_distinct_objects_are_one_matrix():
    """``TCU._peer_safety``: a fleet's UAVs each hold their own sphere; equal semi-axes and angles are the
    same shape matrix to the bit (what lets the compiled enlargement broadcast one), turned ones not merged."""
    from flightsim.geometry.ellipsoid import Ellipsoid

    tcu = _tcu()
    a, b = Ellipsoid.sphere(10.0), Ellipsoid.sphere(10.0)
    ka, kb = tcu._peer_safety(a)[1], tcu._peer_safety(b)[1]
    assert ka[0] == kb[0] and _bits(ka[1]) == _bits(kb[1])
    turned = Ellipsoid(np.full(3, 10.0), np.array([0.0, 0.0, 0.3]))
    assert tcu._peer_safety(turned)[1][0] != ka[0]
    assert tcu._peer_safety(Ellipsoid(np.array([10.0, 5.0, 5.0])))[1] is None
    assert tcu._peer_safety(a)[0] == tcu._trace_bound(a)


def test_stacked_terms_give_the_problem_of_the_terms():
    """``ObstacleStack`` (the TCU's) and a tuple of ``ObstacleTerm`` give the same planner inputs and plan."""
    from dataclasses import replace

    from flightsim.planning.problem import ObstacleStack

    rng = np.random.default_rng(RNG_SEED + 40)
    tcu = _tcu()
    h = tcu.config.h_p
    K = 7
    pos = rng.normal(size=(K, h, 3)) * 300.0 + [600.0, 0.0, -400.0]
    A = rng.normal(size=(K, h, 3, 3)) * 20.0
    M = A @ np.swapaxes(A, -1, -2) + 400.0 * np.eye(3)
    k1 = rng.uniform(1.0, 1e4, size=K)
    stack = ObstacleStack(pos, M, k1)
    problem, *_ = tcu.problem(0.0, [0.0, 0.0, -400.0], None, [], target_path_m=np.tile([4000.0, 0.0, -400.0], (h, 1)))
    a = replace(problem, obstacles=stack)
    b = replace(problem, obstacles=tuple(stack))
    assert len(a.obstacles) == K and len(stack[2:5]) == 3 and stack[3].k1 == float(k1[3])
    for key in ("O", "Minv", "coef"):
        assert _bits(a._pre()[key]) == _bits(b._pre()[key])
    ra, rb = tcu.planner.solve(a), tcu.planner.solve(b)
    assert _bits(ra.R) == _bits(rb.R) and ra.cost == rb.cost


def test_compiled_mismatch_statistics_are_the_numpy_ones():
    """``TCU._mismatch_update`` and ``TCU.mismatch_cov`` as numpy computed them: the outer products folded
    per tau (in order when a tau repeats), ``(S + prior) / (w + n0)`` floored per axis with ``np.maximum``."""
    from flightsim.planning import _kernels

    rng = np.random.default_rng(RNG_SEED + 50)
    h, lam, n0, floor2 = 10, 0.98, 3.0, 9.0
    for trial in range(2000):
        S = rng.normal(size=(h, 3, 3)) * rng.uniform(0.1, 1e3)
        w = rng.uniform(0.0, 50.0, size=h)
        k = int(rng.integers(1, 12))
        idx = rng.integers(0, h, size=k) if trial % 2 else rng.permutation(h)[:k]
        rows = rng.normal(size=(k, 3)) * rng.uniform(1.0, 3000.0)
        measured = rng.normal(size=3) * 1000.0
        S_want, w_want = S.copy(), w.copy()
        for i, row in zip(idx, rows):
            e = row - measured
            S_want[i] = lam * S_want[i] + np.outer(e, e)
            w_want[i] = lam * w_want[i] + 1.0
        _kernels.mismatch_fold(S, w, idx.astype(np.intp), rows, measured, lam)
        assert _bits(S) == _bits(S_want) and _bits(w) == _bits(w_want)
        prior = np.abs(rng.normal(size=(h, 3, 3))) * rng.uniform(1.0, 100.0)
        S[rng.random(size=(h, 3, 3)) < 0.02] = np.nan
        cov = (S + prior) / (w + n0)[:, None, None]
        add = np.maximum(floor2 - np.einsum("tii->ti", cov), 0.0)
        want = cov + add[:, :, None] * np.eye(3)[None]
        assert _bits(_kernels.mismatch_cov(S, w, prior, n0, floor2)) == _bits(want)


def _starts_before(planner, problem, warm):
    """``Planner.starts`` as it was, one start at a time in Python (the reference of its compiled pass)."""
    import math

    from flightsim.planning import _kernels
    from flightsim.planning.mpc import _SAME_START, clip_plan
    from flightsim.planning.problem import _tile

    held = _tile(problem.r_prev, problem.h_c)
    out = [clip_plan(problem, warm), clip_plan(problem, held)]
    e = problem._eval(out[0])
    if planner.config.extra_starts and e["j_obt"] > planner.config.near_share * e["f"]:
        d = math.radians(planner.config.turn_deg)
        for sign in (1.0, -1.0):
            r = held.reshape(problem.h_c, 3).copy()
            r[:, 1] += sign * d * np.minimum(1.0, np.arange(1, problem.h_c + 1) / 2.0)
            out.append(clip_plan(problem, r.reshape(-1)))
        if problem.target_m is not None:
            mid = problem.target_m[problem.h_p // 2]
            bearing = math.atan2(mid[1] - problem.p0_m[1], mid[0] - problem.p0_m[0])
            th = problem.r_prev[1]
            bearing = th + math.atan2(math.sin(bearing - th), math.cos(bearing - th))
            r = held.reshape(problem.h_c, 3).copy()
            r[:, 1] = bearing
            out.append(clip_plan(problem, r.reshape(-1)))
    keep = _kernels.distinct_starts(np.array(out), _SAME_START)
    return [R for R, k in zip(out, keep) if k]


@pytest.mark.parametrize("turn_deg", [45.0, 2.0, -30.0])
def test_compiled_starts_are_the_python_starts(turn_deg):
    from dataclasses import replace

    from flightsim.planning.mpc import PlannerConfig
    from flightsim.planning.problem import ObstacleStack

    rng = np.random.default_rng(RNG_SEED + 60)
    tcu = _tcu(planner=PlannerConfig(turn_deg=turn_deg))
    h = tcu.config.h_p
    extra = 0
    for trial in range(60):
        th = float(rng.uniform(-3.0, 3.0))
        target = np.tile([float(rng.uniform(-5e3, 5e3)), float(rng.uniform(-5e3, 5e3)), -400.0], (h, 1))
        problem, *_ = tcu.problem(2.0 * trial, [0.0, 0.0, -400.0], None, [], target_path_m=target)
        r_prev = problem.r_prev.copy()
        r_prev[1] = th
        pos = np.tile([float(rng.uniform(50.0, 800.0)), float(rng.uniform(-300.0, 300.0)), -400.0], (1, h, 1))
        stack = ObstacleStack(pos, np.broadcast_to(np.eye(3) * 1e4, (1, h, 3, 3)).copy(), np.array([1e9]))
        p = replace(problem, r_prev=r_prev, obstacles=stack if trial % 4 else (),
                    target_m=None if trial % 5 == 0 else problem.target_m)
        warm = rng.normal(size=p.n) * np.tile([6.0, 3.0, 30.0], p.h_c) + np.tile(r_prev, p.h_c)
        got, want = tcu.planner.starts(p, warm), _starts_before(tcu.planner, p, warm)
        extra += len(want) > 2
        assert len(got) == len(want) and all(_bits(a) == _bits(b) for a, b in zip(got, want))
    assert extra > 0


@pytest.mark.parametrize("update", ["trapezoid", "euler"])
def test_internal_model_advance_on_floats_is_the_numpy_update(update):
    """``InternalModel.advance``: the position update as numpy computed it (``ground_velocity`` arrays)."""
    from pathlib import Path

    from flightsim.identification.model import load_model
    from flightsim.planning.uav_model import InternalModel, ground_velocity

    uav = load_model(Path(__file__).resolve().parents[1] / "identification/uav.json")
    rng = np.random.default_rng(RNG_SEED + 70)
    a = InternalModel(uav, [0.0, 0.0, -400.0], [22.0, 0.3, -400.0], update)
    ref = InternalModel(uav, [0.0, 0.0, -400.0], [22.0, 0.3, -400.0], update)
    for _ in range(300):
        r = np.array([rng.uniform(17.0, 32.0), rng.uniform(-6.0, 6.0), rng.uniform(-600.0, -200.0)])
        a.advance(r)
        y0 = ref.outputs
        ref.x = ref.A @ ref.x + ref.B @ r
        y1 = ref.outputs
        v = ground_velocity(y0[0], y0[1])
        if ref.trapezoid:
            v = 0.5 * (v + ground_velocity(y1[0], y1[1]))
        ref.position_m[:2] += ref.ts_s * v
        ref.position_m[2] = y1[2]
        assert _bits(a.position_m) == _bits(ref.position_m) and _bits(a.x) == _bits(ref.x)
