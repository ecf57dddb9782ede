"""Inter-UAV avoidance (issue 14): peer plans as moving obstacles of eq. 27, their shifting and broadcast."""

import math
from pathlib import Path

import numpy as np
import pytest

from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.geometry.ellipsoid import Ellipsoid
from flightsim.identification.model import load_model
from flightsim.planning.mpc import OPTIMAL
from flightsim.planning.peers import PeerPlan, shift_plan, shift_plans, swept
from flightsim.planning.tcu import TCU, TCUConfig
from flightsim.planning.uav_model import InternalModel

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
UAV = load_model(ROOT / "identification/uav.json")
CLASSES = {c: MotionModel(load_model(ROOT / f"identification/{c}.json", ts_s=TS), NoiseConfig(measurement_m=2.0))
           for c in ("target", "obstacle")}
SAFETY = 10.0


def head_on(exchange: bool, n: int = 45, latency: int = 1, lateral_m: float = 4.0):
    """Two UAVs 2.4 km apart flying at each other, each tracking a fixed point behind the other;
    closed loop on internal models (the plan is exact). Returns the smallest centre distance over
    the flight (checked at 10 points per sample) and the records."""
    starts = [(np.array([0.0, 0.0, -400.0]), 0.0, np.array([4000.0, 0.0, -400.0])),
              (np.array([2400.0, lateral_m, -400.0]), math.pi, np.array([-1600.0, lateral_m, -400.0]))]
    tcus, truths = [], []
    for i, (p, th, _) in enumerate(starts):
        tcus.append(TCU(UAV, CLASSES, p, 22.0, th, TCUConfig(), uav_id=f"uav{i + 1}"))
        truths.append(InternalModel(UAV, p, [22.0, th, p[2]]))
    sent: list[list[PeerPlan]] = [[], []]  # what each has broadcast, by sample
    d_min, recs = math.inf, [[], []]
    for k in range(n):
        t = k * TS
        before = [tr.position_m.copy() for tr in truths]
        for i, (tcu, tr) in enumerate(zip(tcus, truths)):
            other = sent[1 - i]
            peers = [other[k - latency]] if exchange and k - latency >= 0 else []
            path = np.tile(starts[i][2], (tcu.config.h_p, 1))
            rec = tcu.step(t, tr.position_m.copy(), peers=peers, target_path_m=path)
            recs[i].append(rec)
            sent[i].append(tcu.broadcast(rec))
        for tcu, tr in zip(tcus, truths):
            tr.advance(tcu.internal.r_applied)
        after = [tr.position_m.copy() for tr in truths]
        for s in np.linspace(0.0, 1.0, 11):
            a = before[0] + s * (after[0] - before[0])
            b = before[1] + s * (after[1] - before[1])
            d_min = min(d_min, float(np.linalg.norm(a - b)))
    return d_min, recs


def test_head_on_uavs_exchanging_plans_keep_their_safety_spheres_apart():
    d_with, recs = head_on(True)
    d_without, _ = head_on(False)
    assert d_without < 2 * SAFETY  # on the internal models, without the peers' plans they collide
    assert d_with > 2 * SAFETY + 5.0  # with them, a margin above contact
    assert any(rec.peers == ("uav2",) for rec in recs[0])  # the peer's plan was in eq. 27
    assert sum(rec.plan.status == OPTIMAL for r in recs for rec in r) >= 0.95 * sum(len(r) for r in recs)
    # and both went on past each other toward their points
    assert recs[0][-1].uav_m[-1][0] > 1500.0 and recs[1][-1].uav_m[-1][0] < 900.0


def test_avoidance_survives_two_samples_of_latency():
    d_with, _ = head_on(True, latency=2)
    assert d_with > 2 * SAFETY


def test_shift_plan_drops_elapsed_steps_and_extrapolates_the_end():
    h = 10
    pos = np.array([[10.0 * tau, 0.0, -400.0] for tau in range(1, h + 1)])
    cov = np.stack([np.eye(3) * tau for tau in range(1, h + 1)])
    peer = PeerPlan("a", 4.0, pos, cov, Ellipsoid.sphere(10.0), np.zeros(h))
    p, c, hd = shift_plan(peer, 4.0, TS, h)  # no latency: the plan itself
    np.testing.assert_array_equal(p, pos)
    np.testing.assert_array_equal(c, cov)
    p, c, hd = shift_plan(peer, 8.0, TS, h)  # two samples late: taus 3..10, then two extrapolated
    np.testing.assert_allclose(p[:8], pos[2:])
    np.testing.assert_allclose(p[8:, 0], [110.0, 120.0])  # the last velocity, 10 m per sample
    np.testing.assert_allclose(c[:8], cov[2:])
    assert c[9, 0, 0] > c[8, 0, 0] > cov[-1, 0, 0]  # uncertainty grows where it is extrapolated
    assert shift_plan(peer, 4.0 + h * TS, TS, h) is None  # all elapsed
    assert shift_plan(peer, 2.0, TS, h) is None  # from the future
    # without headings: the direction of its displacement
    _, _, hd = shift_plan(PeerPlan("a", 0.0, pos[:, [1, 0, 2]], cov), 0.0, TS, h)
    np.testing.assert_allclose(hd, math.pi / 2)


def test_swept_ellipsoid_covers_the_segment_between_samples():
    E = np.eye(3)[None] * 20.0**2
    d = np.array([[88.0, 0.0, 0.0]])
    S = swept(E, d)[0]
    Sinv = np.linalg.inv(S)
    for s in np.linspace(-0.5, 0.5, 11):  # every point of the segment, fattened by 20 m across it
        for off in ([0.0, 20.0, 0.0], [0.0, 0.0, -20.0], [0.0, 0.0, 0.0]):
            x = s * d[0] + np.array(off) * math.sqrt(max(0.0, 1 - (2 * s) ** 2))
            assert x @ Sinv @ x <= 1.0 + 1e-9
    assert np.sqrt(S[0, 0]) < 20.0 + 44.0 + 5.0  # and not much more along it


def test_broadcast_variance_comes_from_the_measured_mismatch_and_is_floored():
    cfg = TCUConfig()
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, cfg, uav_id="me")
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    path = np.tile([3000.0, 800.0, -400.0], (cfg.h_p, 1))
    for k in range(30):  # a truth that drifts 3 m/s east of the model (a wind the observer learns)
        rec = tcu.step(k * TS, truth.position_m + [0.0, 3.0 * TS * k, 0.0], target_path_m=path)
        truth.advance(tcu.internal.r_applied)
    plan = tcu.broadcast(rec)
    assert plan.uav_id == "me" and plan.t_s == rec.t_s
    np.testing.assert_array_equal(plan.positions_m, rec.uav_m)
    sd = np.sqrt(np.einsum("tii->ti", plan.cov_m2))
    assert np.all(sd >= cfg.mismatch_floor_m - 1e-9)
    assert sd[-1].max() > sd[0].max()  # longer predictions are worse
    assert plan.heading_rad.shape == (cfg.h_p,)
    # an exact model: the variance falls to the floor
    exact = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, cfg, uav_id="x")
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    for k in range(60):
        rec = exact.step(k * TS, truth.position_m.copy(), target_path_m=path)
        truth.advance(exact.internal.r_applied)
    sd_exact = np.sqrt(np.einsum("tii->ti", exact.broadcast(rec).cov_m2))
    assert sd_exact[-1].max() < sd[-1].max()
    np.testing.assert_allclose(sd_exact[0], cfg.mismatch_floor_m, rtol=0.2)


@pytest.mark.parametrize("own", [True, False])
def test_own_plan_is_not_an_obstacle(own):
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(), uav_id="me")
    path = np.tile([3000.0, 0.0, -400.0], (10, 1))
    rec = tcu.step(0.0, np.array([0.0, 0.0, -400.0]), target_path_m=path)
    plan = tcu.broadcast(rec)
    if not own:
        plan = PeerPlan("other", plan.t_s, plan.positions_m + [30.0, 0.0, 0.0], plan.cov_m2, plan.safety)
    rec2 = tcu.step(2.0, tcu.internal.position_m.copy(), peers=[plan], target_path_m=path)
    assert rec2.peers == (() if own else ("other",))


def test_a_plan_is_checked_and_frozen_when_made_and_shifted_once_per_lag():
    h = 10
    pos = np.array([[10.0 * tau, 0.0, -400.0] for tau in range(1, h + 1)])
    cov = np.stack([np.eye(3) * tau for tau in range(1, h + 1)])
    with pytest.raises(ValueError, match="9 variances for 10 positions"):
        PeerPlan("a", 0.0, pos, cov[:9])
    with pytest.raises(ValueError, match="3 headings for 10 positions"):
        PeerPlan("a", 0.0, pos, cov, heading_rad=np.zeros(3))
    plan = PeerPlan("a", 0.0, pos.tolist(), cov, heading_rad=np.zeros(h))
    pos[0, 0] = 1e6  # the sender's arrays move on: the plan sent does not
    assert plan.positions_m[0, 0] == 10.0 and plan.positions_m.dtype == np.float64
    with pytest.raises(ValueError):
        plan.cov_m2[0, 0, 0] = 0.0  # read only
    s = plan.shifted(2.0, TS, h)
    assert plan.shifted(2.4, TS, h) is s  # the same lag for another receiver: computed once
    assert plan.shifted(4.0, TS, h) is not s and plan.shifted(-2.0, TS, h) is None
    np.testing.assert_array_equal(s.step_m[1:], np.diff(s.positions_m, axis=0))
    np.testing.assert_array_equal(s.step_m[0], s.step_m[1])  # extrapolated back one step
    assert not s.positions_m.flags.writeable


def _loop_swept(E, d):
    """The per-step sweep as first written (the reference of the batched one)."""
    out = np.array(E, dtype=float, copy=True)
    for t in range(out.shape[0]):
        q = 0.25 * float(d[t] @ d[t])
        if q <= 1e-12:
            continue
        p = math.sqrt(float(np.trace(out[t])) / q)
        out[t] = (1.0 + 1.0 / p) * out[t] + (1.0 + p) * 0.25 * np.outer(d[t], d[t])
    return out


def test_batched_shift_and_sweep_are_the_per_plan_numbers_to_the_bit():
    rng = np.random.default_rng(3)
    peers = []
    for k in range(12):
        h = int(rng.integers(1, 13))
        hd = rng.normal(size=h) if k % 2 else None
        peers.append(PeerPlan(f"p{k}", 2.0 * float(rng.integers(-2, 12)), rng.normal(size=(h, 3)) * 300.0,
                              rng.normal(size=(h, 3, 3)), heading_rad=hd))
    kept, pos, cov, hd = shift_plans(peers, 8.0, TS, 10)
    assert kept == [i for i, p in enumerate(peers) if shift_plan(p, 8.0, TS, 10) is not None]
    for j, i in enumerate(kept):
        ref = shift_plan(peers[i], 8.0, TS, 10)
        assert all(np.array_equal(a, b) for a, b in zip(ref, (pos[j], cov[j], hd[j])))
    assert shift_plans(peers[:0], 8.0, TS, 10)[1].shape == (0, 10, 3)
    A = rng.normal(size=(5, 10, 3, 3)) * 20.0
    E = A @ np.swapaxes(A, -1, -2)
    d = rng.normal(size=(5, 10, 3)) * 40.0
    d[1, 4] = 0.0  # no relative motion: left as it is
    S = swept(E, d)
    for k in range(5):
        assert np.array_equal(S[k], _loop_swept(E[k], d[k]))


def test_compiled_sweep_and_bound_are_the_numpy_ones_to_the_bit():
    from flightsim.planning import _kernels
    from flightsim.planning.peers import quarter_square
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig())
    rng = np.random.default_rng(9)
    K, h = 30, 10
    A = rng.normal(size=(K, h, 3, 3)) * 20.0
    E = A @ np.swapaxes(A, -1, -2)
    cov = np.broadcast_to(np.eye(3) * 9.0, (K, h, 3, 3)).copy()
    d = rng.normal(size=(K, h, 3)) * 40.0
    d[2, 3] = 0.0  # no relative motion: E as it is
    centers = rng.normal(size=(K, h, 3)) * rng.uniform(10.0, 3000.0, size=(K, 1, 1))
    centers[4, 5, 0] = np.nan
    d_pred = rng.normal(size=(h, 3))
    S, M, low = _kernels.swept_variances(E, cov, d, quarter_square(d), True, centers, *tcu._reach(d_pred), 2.0)
    assert np.array_equal(S, swept(E, d)) and np.array_equal(M, cov + swept(E, d))
    want = tcu._min_exponent(centers, (cov + swept(E, d)).trace(axis1=-2, axis2=-1), d_pred)
    assert np.array_equal(low, want, equal_nan=True) and np.isnan(low[4])
    assert (want <= tcu.PRUNE_EXPONENT).any() and (want > tcu.PRUNE_EXPONENT).any()
    tr = (cov + swept(E, d)).trace(axis1=-2, axis2=-1)
    assert np.array_equal(_kernels.min_exponent(centers, tr, *tcu._reach(d_pred), 2.0), want, equal_nan=True)
    _, M, low = _kernels.swept_variances(E, cov, d[:0], d[:0, :, 0], False, centers, *tcu._reach(d_pred), 2.0)
    assert np.array_equal(M, cov + E)
    assert np.array_equal(low, tcu._min_exponent(centers, (cov + E).trace(axis1=-2, axis2=-1), d_pred), equal_nan=True)


def test_peer_terms_at_once_are_the_per_peer_terms_and_the_prune_keeps_every_one_that_matters():
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig(), uav_id="me")
    rng = np.random.default_rng(5)
    c = tcu.config
    peers = []
    for k in range(40):
        # peers from 30 m to 3 km away, some made a sample or two ago, some ellipsoids turned
        r, b = rng.uniform(30.0, 3000.0), rng.uniform(-math.pi, math.pi)
        p0 = np.array([r * math.cos(b), r * math.sin(b), -400.0 + rng.uniform(-30, 30)])
        v = rng.normal(size=3) * [15.0, 15.0, 0.5]
        tau = np.arange(1, c.h_p + 1)[:, None]
        safety = Ellipsoid.sphere(10.0) if k % 3 else Ellipsoid(np.array([14.0, 8.0, 5.0]), np.array([0.0, 0.1, 0.3]))
        cov = np.array([np.eye(3) * (3.0 + t) ** 2 for t in range(c.h_p)])
        peers.append(PeerPlan(f"p{k}", -TS * float(k % 3), p0 + tau * TS * v, cov, safety,
                              rng.uniform(-3, 3, c.h_p)))
    peers.append(PeerPlan("me", 0.0, peers[0].positions_m, peers[0].cov_m2))  # its own: left out
    seen = {}
    batched = tcu._peer_terms

    def spy(own, t_s, nominal, Q_safe, d_pred):
        seen.update(own=own, nominal=nominal, Q_safe=Q_safe, d_pred=d_pred)
        return batched(own, t_s, nominal, Q_safe, d_pred)

    tcu._peer_terms = spy
    problem, *_ = tcu.problem(0.0, [0.0, 0.0, -400.0], None, [], peers,
                              target_path_m=np.tile([4000.0, 0.0, -400.0], (c.h_p, 1)))
    assert [p.uav_id for p in seen["own"]] == [p.uav_id for p in peers[:-1]]
    # the same problem built one peer at a time, as before: _term per shifted plan
    nominal, Q_safe, d_pred = seen["nominal"], seen["Q_safe"], seen["d_pred"]
    want, ids = [], []
    for peer in peers[:-1]:
        pos, cov, hd = shift_plan(peer, 0.0, TS, c.h_p)
        Qp = (np.broadcast_to(peer.safety.shape(), (c.h_p, 3, 3)) if peer.safety.is_sphere
              else np.array([peer.safety.shape(yaw_offset_rad=h) for h in hd]))
        own_prev = np.vstack([2 * nominal[:1] - nominal[1:2], nominal[:-1]])
        peer_prev = np.vstack([2 * pos[:1] - pos[1:2], pos[:-1]])
        term = tcu._term(pos, cov, Qp, Q_safe, nominal, None, d_pred, sweep=(pos - peer_prev) - (nominal - own_prev))
        if term is not None:
            want.append(term)
            ids.append(peer.uav_id)
    assert 0 < len(want) < 40  # some near, some pruned
    assert tcu._used_peers == tuple(ids)
    assert len(problem.obstacles) == len(want)
    for a, b in zip(problem.obstacles, want):
        assert np.array_equal(a.position_m, b.position_m) and np.array_equal(a.M_m2, b.M_m2) and a.k1 == b.k1


def test_trace_bound_holds_for_every_direction_and_yaw():
    from flightsim.planning.tcu import enlarged
    rng = np.random.default_rng(11)
    safety = Ellipsoid(np.array([12.0, 9.0, 6.0]), np.array([0.0, 0.0, 0.4]))
    tcu = TCU(UAV, CLASSES, [0.0, 0.0, -400.0], 22.0, 0.0, TCUConfig(safety=safety))
    for other in (Ellipsoid.sphere(10.0), Ellipsoid(np.array([90.0, 40.0, 30.0]), np.array([0.3, -0.2, 1.0])),
                  Ellipsoid(np.array([5.0, 5.0, 60.0]), np.zeros(3))):
        bound = tcu._trace_bound(other)
        assert tcu._trace_bound(other) == bound  # kept per ellipsoid
        for _ in range(200):
            l = rng.normal(size=3)
            Q1 = other.shape(yaw_offset_rad=rng.uniform(-3, 3))
            Q2 = safety.shape(yaw_offset_rad=rng.uniform(-3, 3))
            assert np.trace(enlarged(Q1, Q2, l)[0]) <= bound
            assert np.trace(enlarged(Q1, Q2, np.zeros(3))[0]) <= bound  # no direction: the trace-ratio member
