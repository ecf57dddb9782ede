"""The mission manager, the network's loss and latency, the plan log, and their scenario fields."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from flightsim.errors import InputError
from flightsim.estimation.ekf import Measurement
from flightsim.mission.comm import CommConfig, Network, Packet, carry_forward
from flightsim.mission.manager import NEVER_S, MissionManager, TargetView, UAVView, intercept_time_s
from flightsim.mission.planlog import PlanLog
from flightsim.mission.scenario import load_scenario
from flightsim.mission.sensing import groups, shared

ROOT = Path(__file__).resolve().parents[1]
CASE2 = ROOT / "scenarios" / "paper-case-2.toml"


def test_intercept_time_solves_the_meeting():
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.normal(0, 1000, 3)
        p = rng.normal(0, 1000, 3)
        v = rng.normal(0, 8, 3)
        v *= min(1.0, 20.0 / np.linalg.norm(v))  # slower than the UAV: always caught
        s = 22.0
        t = intercept_time_s(u, s, p, v)
        assert t < NEVER_S
        # at t the target is exactly s t from the UAV's start
        assert np.linalg.norm(p + v * t - u) == pytest.approx(s * t, rel=1e-9, abs=1e-6)
        # and not before: halfway the UAV cannot be there yet
        assert np.linalg.norm(p + v * t / 2 - u) > s * t / 2 - 1e-6
    # a target faster than the UAV flying straight away is never caught
    assert intercept_time_s(np.zeros(3), 10.0, np.array([100.0, 0, 0]), np.array([20.0, 0, 0])) == NEVER_S


def _views(uav_pos, tgt_pos, tgt_vel=None):
    uavs = [UAVView(f"u{i}", np.asarray(p, float), np.array([20.0, 0, 0]), 24.0, math.radians(30), 10.0)
            for i, p in enumerate(uav_pos)]
    tv = tgt_vel or [np.zeros(3)] * len(tgt_pos)
    targets = {f"t{j}": TargetView(f"t{j}", np.asarray(p, float), np.asarray(v, float), np.repeat(
        np.asarray(p, float)[None], 10, axis=0), 50.0) for j, (p, v) in enumerate(zip(tgt_pos, tv))}
    return uavs, targets


def test_visit_all_goes_nearest_first_then_the_rest_and_completes():
    uavs, targets = _views([[0, 0, -400], [0, 5000, -400]], [[1000, 0, -400], [0, 4000, -400]])
    m = MissionManager("visit-all", ["u0", "u1"], ["t0", "t1"])
    m.step(0.0, uavs, targets)
    assert m.assigned == {"u0": "t0", "u1": "t1"}
    m.record("u0", "t0", 50.0)
    m.step(2.0, uavs, targets)
    assert m.assigned["u0"] == "t1" and not m.complete
    m.record("u0", "t1", 100.0)
    m.record("u1", "t1", 110.0)
    m.step(4.0, uavs, targets)
    assert m.done("u0") and m.assigned["u1"] == "t0"
    assert not m.record("u0", "t0", 120.0)  # a second touch does not count
    m.record("u1", "t0", 200.0)
    assert m.complete and m.complete_s == 200.0
    assert m.interceptions["u0"] == [("t0", 50.0), ("t1", 100.0)]
    assert m.intercepted_by["t1"] == [("u0", 100.0), ("u1", 110.0)]


def test_visit_all_follows_a_given_order():
    uavs, targets = _views([[0, 0, -400]], [[1000, 0, -400], [0, 4000, -400]])
    m = MissionManager("visit-all", ["u0"], ["t0", "t1"], order=("t1", "t0"))
    m.step(0.0, uavs, targets)
    assert m.assigned["u0"] == "t1"


def test_assign_matches_by_time_queues_extra_targets_and_reassigns():
    # u0 is near t1, u1 near t0: the match crosses the listing order
    uavs, targets = _views([[0, 0, -400], [0, 6000, -400]], [[0, 5500, -400], [300, 0, -400], [0, 3000, -400]])
    m = MissionManager("assign", ["u0", "u1"], ["t0", "t1", "t2"])
    changes = m.step(0.0, uavs, targets)
    assert m.assigned == {"u0": "t1", "u1": "t0"} and ("u0", "t1") in changes
    m.step(2.0, uavs, targets)  # nothing new: no change
    assert m.assigned == {"u0": "t1", "u1": "t0"}
    m.record("u0", "t1", 30.0)  # the queued target goes to the UAV that is free
    assert not m.record("u1", "t1", 31.0)  # under assign a target is intercepted once
    assert m.intercepted_by["t1"] == [("u0", 30.0)] and m.interceptions["u1"] == []
    m.step(4.0, uavs, targets)
    assert m.assigned == {"u0": "t2", "u1": "t0"}
    m.fail("u1")
    m.step(6.0, uavs, targets)
    assert m.assigned["u1"] is None and m.assigned["u0"] in ("t0", "t2")
    m.record("u0", "t2", 60.0)
    m.record("u0", "t0", 90.0)
    assert m.complete and m.complete_s == 90.0


def test_assign_takes_a_better_offer_only_beyond_the_hysteresis():
    uavs, targets = _views([[0, 0, -400], [0, 2000, -400]], [[0, 500, -400], [0, 1500, -400]])
    m = MissionManager("assign", ["u0", "u1"], ["t0", "t1"])
    m.step(0.0, uavs, targets)
    assert m.assigned == {"u0": "t0", "u1": "t1"}
    # the UAVs swap places: the old match now costs far more, so it is replaced
    uavs2, _ = _views([[0, 2000, -400], [0, 0, -400]], [])
    m.step(2.0, uavs2, targets)
    assert m.assigned == {"u0": "t1", "u1": "t0"}


def test_loiter_path_is_on_the_standoff_circle_at_the_uav_speed():
    uavs, targets = _views([[100, 0, -400]], [[0, 0, -400]])
    m = MissionManager("visit-all", ["u0"], ["t0"])
    m.record("u0", "t0", 10.0)
    path = m.loiter_path(uavs[0], targets, 22.0, 10, 2.0)
    R = m.loiter_radius(uavs[0], 50.0)
    turn = 24.0**2 / (9.80665 * math.tan(math.radians(30)))
    assert R == pytest.approx(2 * turn)
    assert np.allclose(np.hypot(path[:, 0], path[:, 1]), R)
    step = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    assert np.allclose(step, 2 * R * np.sin(22.0 * 2.0 / (2 * R)))  # chord of 44 m of arc
    # it turns the way the UAV is going: flying north (+x) at +x... velocity (20, 0) at (100, 0) is radial; the
    # sense is then counter-clockwise by convention; a UAV flying east at +x turns clockwise seen from above (NED)
    u_e = UAVView("u0", np.array([100.0, 0, -400]), np.array([0.0, 20.0, 0]), 24.0, math.radians(30), 10.0)
    p_e = m.loiter_path(u_e, targets, 22.0, 10, 2.0)
    assert np.arctan2(p_e[1, 1], p_e[1, 0]) > np.arctan2(p_e[0, 1], p_e[0, 0])


def _meas(t, src, x=0.0):
    return Measurement(t, np.array([x, 0.0, -400.0]), np.eye(3), src)


def test_ideal_network_gives_the_paper_group_sharing():
    ids = ["a", "b", "c", "d"]
    links = {("a", "b"), ("b", "c")}
    own = {"a": {"o1": _meas(0, "a")}, "b": {"o1": _meas(0, "b"), "o2": _meas(0, "b")}, "c": {}, "d": {"o1": _meas(0, "d")}}
    net = Network(CommConfig(), 1, 2.0)
    got = net.step(0.0, ids, links, {i: Packet(i, 0.0, own[i]) for i in ids})
    ref = shared(own, groups(ids, links, True))
    for u in ids:
        known = {oid: [m] for oid, m in own[u].items()}
        for d in got[u]:
            for oid, m in d.packet.measurements.items():
                known.setdefault(oid, []).append(m)
        assert {k: [id(m) for m in v] for k, v in known.items()} == {k: [id(m) for m in v] for k, v in ref[u].items()}
    assert net.reached["a"] == ["b", "c"] and net.reached["d"] == []


def test_loss_rate_and_latency():
    ids = ["a", "b"]
    net = Network(CommConfig(loss=0.3, latency_samples=1), 5, 2.0)
    arrivals = []
    for k in range(2000):
        got = net.step(2.0 * k, ids, {("a", "b")}, {i: Packet(i, 2.0 * k, {}) for i in ids})
        arrivals += [(2.0 * k, d.packet.t_s) for d in got["b"]]
    assert all(t - sent == pytest.approx(2.0) for t, sent in arrivals)  # one sample late, each one
    assert len(arrivals) / 2000 == pytest.approx(0.7, abs=0.03)
    st = net.stats.as_dict()
    assert st["packets_lost"] / st["packets_sent"] == pytest.approx(0.3, abs=0.02)
    # the same seed gives the same losses; another seed others
    a = Network(CommConfig(loss=0.3), 5, 2.0)
    b = Network(CommConfig(loss=0.3), 5, 2.0)
    c = Network(CommConfig(loss=0.3), 6, 2.0)

    def pattern(n):
        return [len(n.step(2.0 * k, ids, {("a", "b")}, {i: Packet(i, 0, {}) for i in ids})["b"]) for k in range(50)]

    pa, pb, pc = pattern(a), pattern(b), pattern(c)
    assert pa == pb and pa != pc


def test_carry_forward_moves_a_late_measurement_by_the_track_velocity():
    m = Measurement(10.0, np.array([100.0, 50.0, -400.0]), np.eye(3) * 4.0, "a")
    v = np.array([10.0, -5.0, 0.0])
    out = carry_forward(m, 12.0, v, np.eye(3) * 0.25, 30.0, accel_mps2=1.0)
    assert np.allclose(out.position_m, [120.0, 40.0, -400.0]) and out.t_s == 12.0
    assert np.allclose(np.diag(out.cov_m2), 4.0 + 4.0 * 0.25 + (0.5 * 4.0) ** 2)
    blind = carry_forward(m, 12.0, None, None, 30.0)
    assert np.allclose(blind.position_m, m.position_m) and np.allclose(np.diag(blind.cov_m2), 4.0 + 3600.0)


class _Rec:
    def __init__(self, uav_m, replay=()):
        self.uav_m = np.asarray(uav_m, dtype=float)
        self.replay = replay


def test_plan_log_errors_per_tau():
    log = PlanLog(None, 2.0)
    # the UAV flies x = 10 t; every plan predicts x = 10 t + 1 (as planned)
    for k in range(6):
        t = 2.0 * k
        log.reached(t, {"u": np.array([10.0 * t, 0.0, 0.0])})
        pred = np.array([[10.0 * (t + 2.0 * tau) + 1.0, 0.0, 0.0] for tau in (1, 2, 3)])
        log.add("u", t, _Rec(pred))
    log.reached(12.0, {"u": np.array([120.0, 0.0, 0.0])})
    e = log.errors()["u"]["as_planned"]
    assert e["rms"] == [1.0, 1.0, 1.0] and e["n"] == [6, 5, 4]



def test_plan_log_rows_are_the_csv_writers_of_each_cell(tmp_path):
    """plans.csv's hand-formatted lines: what csv.writer writes from one f"{v:.3f}" per cell, empty
    cells where a value is not finite, the id quoted where the CSV rules say, -0.000 kept."""
    import csv
    import io

    class Rec(_Rec):
        def __init__(self, uav_m, dist, setp, replay=()):
            super().__init__(uav_m, replay)
            self.disturbance_m, self.setpoints_plan = dist, setp

    rng = np.random.default_rng(5)
    h = 4
    out = io.StringIO()
    log = PlanLog(out, 2.0)
    uids = ("u1", 'odd, "id"')
    expect = io.StringIO()
    w = csv.writer(expect, lineterminator="\n")
    recs = {}
    for uid in uids:
        pred = rng.normal(0.0, 3000.0, (h, 3))
        pred[1, 2] = -0.0
        dist = rng.normal(0.0, 2.0, (h, 3))
        dist[2, 1] = math.inf
        setp = np.column_stack([rng.uniform(15, 30, h), rng.uniform(-9.0, 9.0, h), rng.uniform(-500, -100, h)])
        setp[3, 1] = math.nan
        recs[uid] = (pred, dist, setp)
        log.add(uid, 0.0, Rec(pred, dist, setp))
    reached = {uid: rng.normal(0.0, 3000.0, 3).round(3) for uid in uids}
    log.reached(2.0, reached)  # tau 1 reached; the rest stays empty, replays unknown
    log.close()

    def f(v):
        return "" if not math.isfinite(v) else f"{v:.3f}"

    for uid in uids:
        pred, dist, setp = recs[uid]
        for i in range(h):
            hd = setp[i, 1]
            head = "" if not math.isfinite(hd) else f"{math.degrees(math.atan2(math.sin(hd), math.cos(hd))):.3f}"
            rch = reached[uid] if i == 0 else [math.nan] * 3
            w.writerow([uid, "0.000", str(i + 1), *map(f, pred[i]), *map(f, dist[i]), f(setp[i, 0]), head,
                        f(setp[i, 2]), "", "", "", *map(f, rch)])
    assert out.getvalue() == expect.getvalue()
    assert ",-0.000," in out.getvalue() and '"odd, ""id"""' in out.getvalue()

def _with(text: str, **subs) -> str:
    for old, new in subs.items():
        text = text.replace(old, new)
    return text


@pytest.mark.parametrize("insert, field", [
    ('[mission]\npolicy = "visit-most"\n', "mission.policy"),
    ('[mission]\norder = ["target", "nobody"]\n', "mission.order[1]"),
    ('[comm]\nloss = 1.0\n', "comm.loss"),
    ('[comm]\nloss = -0.1\n', "comm.loss"),
    ('[comm]\nlatency_samples = -1\n', "comm.latency_samples"),
    ('[comm]\nlosss = 0.1\n', "comm.losss"),
    ('[estimation]\nestimator = "kalman"\n', "estimation.estimator"),
    ('[estimation]\nestimate_bias = true\nreference_sensors = ["nobody"]\n', "estimation.reference_sensors[0]"),
    ('[estimation]\nreference_sensors = ["uav1"]\n', "estimation.reference_sensors"),
    ('[mission]\nuav_priority = "rank"\n', "mission.uav_priority"),
])
def test_bad_mission_fields_name_the_field(tmp_path, insert, field):
    text = CASE2.read_text()
    text = text.replace("[planner]", insert + "\n[planner]", 1)
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError) as exc:
        load_scenario(f)
    assert f"{f}: {field}" in str(exc.value) or re.search(re.escape(field), str(exc.value))
    assert "\n" not in str(exc.value)


def test_a_uav_target_list_must_name_known_targets(tmp_path):
    text = CASE2.read_text().replace('comm_radii_m = [1500.0, 1500.0, 1500.0]\n',
                                     'comm_radii_m = [1500.0, 1500.0, 1500.0]\ntargets = ["nobody"]\n', 1)
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=r"uav\[0\]\.targets\[0\]: unknown target 'nobody'"):
        load_scenario(f)


def test_shipped_multi_target_scenarios_load():
    two = load_scenario(ROOT / "scenarios" / "two-targets.toml")
    assert len(two.targets) == 2 and two.mission.policy == "visit-all"
    cr = load_scenario(ROOT / "scenarios" / "crossing.toml")
    assert len(cr.uavs) == 4 and all(u.targets for u in cr.uavs) and cr.mission.avoid_uavs
