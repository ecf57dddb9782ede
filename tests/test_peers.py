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
from flightsim.planning.peers import PeerPlan, shift_plan, swept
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
