"""The mission's broad phase changes no result: clearances and contacts against a brute-force pass."""

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flightsim.geometry.ellipsoid import clearance, intersects
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.resources import data_root

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from scale import fleet_scenario


def assert_same_run_files(a: Path, b: Path) -> None:
    """Two run folders hold the same CSV files byte for byte, and the same summary but for timings."""
    import json

    for f in ("trajectories.csv", "events.csv", "predictions.csv", "measurements.csv", "plans.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for summary in (sa, sb):
        summary.pop("wall_time_s")
        summary.pop("planner")
    assert sa == sb


@pytest.fixture(scope="module")
def fleet_run(tmp_path_factory):
    text = fleet_scenario(3, 9, seed=4, duration_s=40.0)
    sc = load_scenario(data_root() / "scenarios" / "fleet-test.toml", text)
    out = tmp_path_factory.mktemp("fleet") / "run"
    summary = Mission(sc).run(out, progress=False)
    return sc, summary, pd.read_csv(out / "trajectories.csv"), pd.read_csv(out / "events.csv", keep_default_na=False)


def test_minimum_clearances_equal_a_brute_force_pass_over_the_log(fleet_run):
    sc, summary, traj, _ = fleet_run
    shapes = {o.id: o.shape.shape() for o in sc.obstacles}
    rotated = sum(not o.shape.is_sphere for o in sc.obstacles)
    assert rotated >= 3  # the case the broad phase could get wrong
    for u in sc.uavs:
        tu = traj[traj.id == u.id]
        pu, hu = tu[["x_m", "y_m", "z_m"]].to_numpy(float), np.radians(tu.heading_deg.to_numpy(float))
        Qu = [u.safety.shape(yaw_offset_rad=h) for h in hu]
        for oid, Qo in shapes.items():
            po = traj[traj.id == oid][["x_m", "y_m", "z_m"]].to_numpy(float)
            d = np.linalg.norm(po - pu, axis=1)
            near = np.argsort(d)[:40]  # the minimum is among the closest centres (radii differ by < 100 m)
            brute = min(clearance(pu[k], Qu[k], po[k], Qo) for k in near)
            got = summary["uavs"][u.id]["min_clearance_m"][oid]
            # the run sees every log sample (and finer steps near contact): never above the log's minimum;
            # the log rounds positions to 1 mm
            assert got <= brute + 0.01
            assert got >= brute - 2.0  # between log samples a pair closes at most ~50 m/s x 0.05 s


def test_contacts_equal_a_brute_force_pass_over_the_log(fleet_run):
    sc, summary, traj, events = fleet_run
    # every intercept event is a real contact, and no logged sample shows an unreported contact
    Qt = sc.targets[0].shape.shape()
    for u in sc.uavs:
        tu = traj[traj.id == u.id].reset_index(drop=True)
        pu = tu[["x_m", "y_m", "z_m"]].to_numpy(float)
        pt = traj[traj.id == sc.targets[0].id][["x_m", "y_m", "z_m"]].to_numpy(float)
        touching = [intersects(pu[k], u.safety.shape(), pt[k], Qt) for k in range(len(tu))]
        t_int = summary["uavs"][u.id]["intercept_time_s"]
        if any(touching):
            first = tu.t_s[touching.index(True)]
            assert t_int is not None and t_int <= first + 1e-9
        ev = events[(events.event == "intercept") & (events.id == u.id)]
        assert len(ev) == (0 if t_int is None else 1)
    assert summary["collisions"] == int((events.event == "collision").sum())


def test_uav_separations_equal_a_brute_force_pass_over_the_log(fleet_run):
    sc, summary, traj, events = fleet_run
    ids = [u.id for u in sc.uavs]
    pos = {i: traj[traj.id == i][["x_m", "y_m", "z_m"]].to_numpy(float) for i in ids}
    seps = summary["min_uav_separation_m"]
    assert len(seps) == len(ids) * (len(ids) - 1) // 2
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            brute = float(np.min(np.linalg.norm(pos[ids[a]] - pos[ids[b]], axis=1)))
            got = seps[f"{min(ids[a], ids[b])}/{max(ids[a], ids[b])}"]
            assert brute - 2.0 <= got <= brute + 0.01
    n_events = int((events.event == "uav_collision").sum())
    assert summary["uav_collisions"] == n_events
    r = sum(u.safety.radii[1] for u in sc.uavs[:2])
    assert (n_events > 0) == (min(seps.values()) < r)  # spheres: contact iff closer than the radii's sum


def test_a_fleet_of_model_objects_moves_as_each_object_alone():
    from flightsim.identification.model import load_model
    from flightsim.mission.objects import ModelFleet, ModelObject, discretize

    m = load_model(data_root() / "identification/obstacle-truth.json", ts_s=2.0)
    system = discretize([c.continuous for c in m.channels], 1 / 120)
    rng = np.random.default_rng(0)
    fleet, alone = ModelFleet(system, 1 / 120), []
    for _ in range(5):
        p, r = rng.uniform(-1000, 1000, 3), [rng.uniform(10, 16), rng.uniform(-3, 3), -400.0]
        alone.append(ModelObject(None, p, r, dt_s=1 / 120, system=system))
        fleet.add(p, r)
    for step in range(150):
        n = int(rng.integers(1, 13))
        if step % 37 == 0:
            i, r = int(rng.integers(5)), [rng.uniform(10, 16), rng.uniform(-3, 3), -380.0]
            alone[i].set_setpoints(r)
            fleet.set_setpoints(i, r)
        for o in alone:
            o.advance(n / 120)
        fleet.advance(n / 120)
        if step % 13 == 0:  # all members' kinematics at once: each member's state, number for number
            P, speeds, headings = fleet.kinematics()
            assert not P.flags.writeable
            for i in range(5):
                s = fleet.state(i)
                assert (P[i].tobytes(), speeds[i], headings[i]) == (s.position_m.tobytes(), s.speed_mps, s.heading_rad)
    for i, o in enumerate(alone):
        a, b = o.state(), fleet.state(i)
        np.testing.assert_allclose(b.position_m, a.position_m, atol=1e-8)
        assert b.heading_rad == pytest.approx(a.heading_rad, abs=1e-9) and b.speed_mps == pytest.approx(a.speed_mps)


def test_a_model_objects_setpoints_change_only_by_replacing_them():
    # step_n caches the setpoints' terms by the identity of ``r``: an in-place write would leave them
    # stale, so it must fail, and set_setpoints must take effect at the next step.
    from flightsim.identification.model import load_model
    from flightsim.mission.objects import ModelObject, discretize

    m = load_model(data_root() / "identification/obstacle-truth.json", ts_s=2.0)
    system = discretize([c.continuous for c in m.channels], 1 / 120)
    a = ModelObject(None, [0.0, 0.0, -400.0], [12.0, 0.0, -400.0], dt_s=1 / 120, system=system)
    with pytest.raises(ValueError):
        a.r[0] = 14.0
    a.step_n(12)
    a.set_setpoints([14.0, 0.5, -380.0])
    a.step_n(12)
    b = ModelObject(None, [0.0, 0.0, -400.0], [12.0, 0.0, -400.0], dt_s=1 / 120, system=system)
    b.step(0.1)
    b.set_setpoints([14.0, 0.5, -380.0])
    b._r_terms = None  # recomputed from scratch
    b.step(0.1)
    np.testing.assert_array_equal(a.kinematics()[0], b.kinematics()[0])
    assert a.kinematics()[1:] == b.kinematics()[1:] and a.kinematics()[1] > 12.0



@pytest.mark.parametrize("truth", ["obstacle-truth", "target-truth"])
def test_a_model_objects_steps_are_the_matrix_products_bit_for_bit(truth):
    # step_n and the outputs compute one-state channels on Python floats: the numbers must be those
    # of the plain matrix arithmetic (A^n x + S_n r, C A^k x + C S_k r, C x, the trapezoid), bit for bit.
    from flightsim.identification.model import load_model
    from flightsim.mission.objects import ModelObject, discretize

    m = load_model(data_root() / f"identification/{truth}.json", ts_s=2.0)
    system = discretize([c.continuous for c in m.channels], 1 / 120)
    o = ModelObject(None, [10.0, -20.0, -400.0], [12.0, 0.3, -400.0], dt_s=1 / 120, system=system)
    A, B, C = system
    x = [np.linalg.solve(np.eye(a.shape[0]) - a, b * r) for a, b, r in zip(A, B, o.r)]
    xy = np.array([10.0, -20.0])
    rng = np.random.default_rng(3)
    assert [a.shape for a in A] == [(1, 1), (2, 2), (1, 1)]  # the float path is taken
    for k in range(300):
        if k % 23 == 0:
            r = [0.0, -0.0, 0.0] if k == 46 else [rng.uniform(0, 16), rng.uniform(-9, 9), rng.uniform(-500, -100)]
            o.set_setpoints(r)
        n = int(rng.integers(1, 14))
        ys = []
        for i, (a, b, c) in enumerate(zip(A, B, C)):
            Ak, Sk, CA, CS = np.eye(a.shape[0]), np.zeros(a.shape[0]), [], []
            for k in range(n + 1):  # C A^k, C S_k for k = 0..n, and A^n, S_n
                CA.append(c @ Ak)
                CS.append(c @ Sk)
                if k < n:
                    Sk, Ak = a @ Sk + b, a @ Ak
            ys.append(np.array(CA) @ x[i] + np.array(CS) * float(o.r[i]))
            x[i] = Ak @ x[i] + Sk * float(o.r[i])
        s, th = ys[0], ys[1]
        v = np.column_stack([s * np.cos(th), s * np.sin(th)])
        xy = xy + 0.5 * (1 / 120) * np.sum(v[:-1] + v[1:], axis=0)
        o.step_n(n)
        pos, speed, heading = o.kinematics()
        assert pos.tolist() == [*xy.tolist(), float(C[2] @ x[2])]
        assert (speed, heading) == (float(C[0] @ x[0]), float(C[1] @ x[1]))
        assert [xi.tolist() for xi in o._x] == [xi.tolist() for xi in x]

@pytest.mark.parametrize("channels", ["obstacle-truth", "target-truth", "second-order"])
def test_a_model_objects_recorded_block_is_its_steps_bit_for_bit(channels):
    # step_record flies k intervals at once (the speeds, headings and trapezoids of all of them in
    # a few array calls): its states and kinematics must be k step_n + kinematics, bit for bit, on
    # the shipped truth models (one-state speed and altitude on floats) and on a model whose every
    # channel has several states (the matrix products), over random setpoints, lengths and a
    # stationary object at a signed-zero origin.
    import control

    from flightsim.identification.model import load_model
    from flightsim.mission.objects import ModelObject, discretize

    if channels == "second-order":
        chs = [control.tf([0.5], [1, 1.2, 0.5]), control.tf([0.8], [1, 1.5, 0.8]),
               control.tf([0.3, 0.2], [1, 1.1, 0.6, 0.2])]
    else:
        chs = [c.continuous for c in load_model(data_root() / f"identification/{channels}.json", ts_s=2.0).channels]
    system = discretize(chs, 1 / 120)
    rng = np.random.default_rng(11)

    def setpoints():
        return [rng.uniform(0, 30), rng.uniform(-7, 7), rng.uniform(-600, -100)]

    for trial in range(12):
        p0, r0 = (rng.uniform(-1000, 1000, 3), setpoints()) if trial else ([0.0, -0.0, -0.0], [0.0, -0.0, 0.0])
        a = ModelObject(None, p0, r0, dt_s=1 / 120, system=system)
        b = ModelObject(None, p0, r0, dt_s=1 / 120, system=system)
        for block in range(5):
            if trial and block % 2:
                r = setpoints()
                a.set_setpoints(r)
                b.set_setpoints(r)
            n, k = int(rng.integers(0, 26)), int(rng.integers(1, 12))
            steps = []
            for _ in range(k):
                a.step_n(n)
                pos, speed, heading = a.kinematics()
                steps.append((pos.tolist(), speed, heading))
            recorded = [(pos.tolist(), speed, heading) for pos, speed, heading in b.step_record(n, k)]
            assert repr(recorded) == repr(steps)  # repr: -0.0 and 0.0 differ
            assert [x.tolist() for x in b._x] == [x.tolist() for x in a._x]
            assert (b._xy, b.t_s, repr(b.kinematics())) == (a._xy, a.t_s, repr(a.kinematics()))


def test_a_stationary_objects_speed_is_a_positive_zero():
    # The outputs are ``C @ x`` (a sum started at +0): ``C.dot(x)`` of a one-state channel keeps the
    # product's sign, and the trajectories would print a stationary object's speed as -0.000.
    from flightsim.identification.model import load_model
    from flightsim.mission.objects import ModelObject, discretize

    m = load_model(data_root() / "identification/target-truth.json", ts_s=2.0)
    system = discretize([c.continuous for c in m.channels], 1 / 120)
    o = ModelObject(None, [0.0, 0.0, -400.0], [0.0, 0.0, -400.0], dt_s=1 / 120, system=system)
    assert o._x[0].shape == (1,) and not o._x[0].any()
    for zero in (0.0, -0.0):  # a zero state of either sign: one of them makes a -0.0 product
        o._x[0] = np.array([zero])
        o._y = None
        speed = o.kinematics()[1]
        assert speed == 0.0 and f"{speed:.3f}" == "0.000"


def test_a_small_missions_float_checks_give_the_arrays_results(tmp_path, monkeypatch):
    # A small mission of spheres checks its instants on Python floats and falls back to the arrays
    # where a pair may touch: flown both ways, the files must be byte for byte the same, on a run
    # with a UAV-UAV contact (two UAVs 30 m apart turned towards each other, 10 m spheres), a collision and an interception.

    from test_mission import BASE, OBSTACLE

    uav2 = BASE[BASE.index("[[uav]]"):BASE.index("[[target]]")].replace('"uav1"', '"uav2"').replace(
        "position_m = [0.0, 0.0, -400.0]", "position_m = [0.0, 30.0, -400.0]").replace(
        "heading_deg = 0.0", "heading_deg = -25.0")
    text = BASE.format(duration=40.0, target_x=700.0, obstacle=OBSTACLE.format(x=304.0), planner="[planner]\nk1 = 0.0\n")
    text = text.replace("[[target]]", uav2 + "[[target]]", 1)
    p = tmp_path / "small.toml"
    p.write_text(text)
    sc = load_scenario(p)
    assert Mission.SMALL_PAIRS >= len(sc.uavs) * (len(sc.uavs) + len(sc.targets) + len(sc.obstacles))
    outs = {}
    for small in (Mission.SMALL_PAIRS, 0):
        monkeypatch.setattr(Mission, "SMALL_PAIRS", small)
        m = Mission(sc)
        assert m._small == (small > 0)
        outs[small] = tmp_path / f"run{small}"
        m.run(outs[small], progress=False)
    a, b = outs.values()
    events = pd.read_csv(a / "events.csv", keep_default_na=False)
    assert {"uav_collision", "collision", "intercept"} <= set(events.event)
    assert_same_run_files(a, b)


def test_a_small_instants_floats_are_the_arrays_numbers(monkeypatch):
    # The float path redoes numpy's arithmetic entry by entry (its summation order for three terms
    # included): on random positions far and near, every distance and gap must be the array's, bit for bit.
    from flightsim.flight.vehicle import VehicleState

    m = Mission(load_scenario(data_root() / "scenarios" / "paper-case-2.toml"))
    assert m._small
    rng = np.random.default_rng(7)
    for k in range(300):
        scale = 10.0 ** rng.uniform(-2, 4)
        ust = [VehicleState(0.0, *(rng.normal(size=3) * scale), 1.0, 2.0, 0.5, 2.2, 0.3, 22.0, 0.1, 0.0, 0.3, 0.5)
               for _ in m.uavs]
        ost = [(rng.normal(size=3) * scale, 5.0, 0.2) for _ in m.objects]
        monkeypatch.setattr(m, "_read_states", lambda ust=ust, ost=ost: (ust, ost))
        m.t_s = float(k + 1)
        inst = m._instant()
        arr, ref = m._inst_arrays(inst), m._arrays_of(ust, ost)
        for a, b in zip(arr, ref):
            assert a.shape == b.shape and a.tobytes() == np.ascontiguousarray(b).tobytes()


def _contact_scenario(tmp_path):
    """Two UAVs 30 m apart turned towards each other (10 m spheres), an obstacle in the way and a
    target: a UAV-UAV contact, a collision and an interception in one small run; a third UAV
    2 km away, which nothing comes near."""
    from test_mission import BASE, OBSTACLE

    one = BASE[BASE.index("[[uav]]"):BASE.index("[[target]]")]
    uav2 = one.replace('"uav1"', '"uav2"').replace("position_m = [0.0, 0.0, -400.0]", "position_m = [0.0, 30.0, -400.0]"
                                                   ).replace("heading_deg = 0.0", "heading_deg = -25.0")
    uav3 = one.replace('"uav1"', '"uav3"').replace("position_m = [0.0, 0.0, -400.0]", "position_m = [0.0, 2000.0, -400.0]")
    text = BASE.format(duration=40.0, target_x=700.0, obstacle=OBSTACLE.format(x=304.0), planner="[planner]\nk1 = 0.0\n")
    p = tmp_path / "small.toml"
    p.write_text(text.replace("[[target]]", uav2 + uav3 + "[[target]]", 1))
    return load_scenario(p)


def _paper_case_2(seconds: float):
    text = (data_root() / "scenarios" / "paper-case-2.toml").read_text()
    head, tail = text.split("duration_s", 1)
    return load_scenario(data_root() / "scenarios" / "paper-case-2.toml",
                         head + f"duration_s = {seconds}\n" + tail.split("\n", 1)[1])


@pytest.mark.parametrize("case", ["contacts", "fleet", "paper"])
def test_flying_uavs_ahead_gives_the_files_of_flying_them_interval_by_interval(tmp_path, monkeypatch, case):
    # UAVs nothing can come near are flown through a block in one call, their log instants
    # recorded; the others interval by interval with fine steps. Flown both ways the files must be
    # byte for byte the same: on a run with every kind of contact, on a fleet of rotated
    # ellipsoids (array checks) whose UAVs fly ahead most of the time, and on the paper's case 2,
    # whose objects fly ahead with its UAVs (_fly_block) until the obstacle turns.

    from flightsim.flight.vehicle import Vehicle

    sc = {"contacts": lambda: _contact_scenario(tmp_path), "paper": lambda: _paper_case_2(100.0),
          "fleet": lambda: load_scenario(data_root() / "scenarios" / "fleet-test.toml",
                                         fleet_scenario(4, 6, seed=3, duration_s=30.0))}[case]()
    blocks = []
    fly_block = Mission._fly_block
    monkeypatch.setattr(Mission, "_fly_block", lambda self, *a: blocks.append(a) or fly_block(self, *a))
    calls = []
    rec = Vehicle.advance_recording
    monkeypatch.setattr(Vehicle, "advance_recording", lambda self, *a: calls.append(a) or rec(self, *a))
    outs = {}
    for ahead in (True, False):
        monkeypatch.setattr(Mission, "FLY_AHEAD", ahead)
        calls.clear()
        outs[ahead] = tmp_path / f"run{ahead}"
        Mission(sc).run(outs[ahead], progress=False)
        n_blocks = len(calls)
        if ahead:
            flown_ahead = n_blocks
    assert n_blocks == 0 and flown_ahead > 0
    assert (len(blocks) > 10) == (case == "paper")
    a, b = outs.values()
    if case == "contacts":
        events = pd.read_csv(a / "events.csv", keep_default_na=False)
        assert {"uav_collision", "collision", "intercept"} <= set(events.event)
    assert_same_run_files(a, b)


@pytest.mark.parametrize("small", [False, True])
def test_uavs_side_by_side_fly_ahead_and_closing_ones_do_not(monkeypatch, small):
    # The fly-ahead test bounds a UAV pair's closing by its relative velocity and the UAVs'
    # acceleration: side by side 60 m apart at the same velocity they cannot meet within 1 s; head
    # on at 22 m/s each they can; and an object in reach makes its UAV busy. On arrays and on a
    # small mission's Python floats.
    from flightsim.flight.vehicle import VehicleState

    m = Mission(load_scenario(data_root() / "scenarios" / "fleet-test.toml", fleet_scenario(3, 1, seed=1)))
    m._small = small

    def state(x, y, vn, ve):
        return VehicleState(0.0, x, y, -400.0, vn, ve, 0.0, math.hypot(vn, ve), math.atan2(ve, vn), 22.0, 0.0, 0.0,
                            0.0, 0.5)

    far_obj = [(np.array([1e5, 1e5, -400.0]), 10.0, 0.0)] * len(m.objects)
    for ust, ost, want in (
            ([state(0, 0, 22, 0), state(0, 60, 22, 0), state(0, 120, 22, 0)], far_obj, [False] * 3),
            ([state(0, 0, 22, 0), state(60, 0, -22, 0), state(0, 500, 22, 0)], far_obj, [True, True, False]),
            ([state(0, 0, 22, 0), state(0, 500, 22, 0), state(0, 1000, 22, 0)],
             [(np.array([0.0, 560.0, -400.0]), 10.0, 0.0)] + far_obj[1:], [False, True, False])):
        monkeypatch.setattr(m, "_read_states", lambda ust=ust, ost=ost: (ust, ost))
        m.t_s += 1.0
        assert m._busy(1.0) == want


def test_a_block_flown_ahead_with_its_objects_checks_its_instants_as_the_interval_flight(tmp_path, monkeypatch):
    # Every UAV forced ahead, contacts and all: the blocks whose objects fly ahead too (_fly_block),
    # checked at once where nothing can touch and instant by instant on the records where something
    # does, must give the files of flying the objects interval by interval with the same UAVs ahead.
    sc = _contact_scenario(tmp_path)
    monkeypatch.setattr(Mission, "_busy", lambda self, horizon_s: [False] * len(self.uavs))
    outs, contacts = {}, {}
    check = Mission._contacts
    for objects_ahead in (True, False):
        if not objects_ahead:
            monkeypatch.setattr(Mission, "_objects_can_fly_ahead", lambda self, duration_s: False)
        calls = []
        monkeypatch.setattr(Mission, "_contacts", lambda self, *a, calls=calls: calls.append(a) or check(self, *a))
        outs[objects_ahead] = tmp_path / f"run{objects_ahead}"
        Mission(sc).run(outs[objects_ahead], progress=False)
        contacts[objects_ahead] = len(calls)
    events = pd.read_csv(outs[True] / "events.csv", keep_default_na=False)
    assert {"uav_collision", "collision", "intercept"} <= set(events.event)
    assert 10 < contacts[True] < contacts[False]  # some blocks checked at once, some instant by instant
    assert_same_run_files(outs[True], outs[False])


def test_a_fleets_states_read_at_once_are_each_objects_own(tmp_path, monkeypatch):
    """Mission._object_states: the members of a fleet read from its kinematics at once are their own
    TruthObject.state, position bytes and all, at every instant of a run (fine steps included)."""
    sc = load_scenario(data_root() / "scenarios" / "fleet-test.toml", fleet_scenario(3, 9, seed=4, duration_s=20.0))
    m = Mission(sc)
    assert m._fleet_members and sum(len(s) for _, s in m._fleet_members) >= 8
    seen = [0]
    orig = Mission._object_states

    def checked(self):
        got = orig(self)
        want = [o.state() for o in self.objects]
        assert [(p.tobytes(), p.flags.writeable, s, h) for p, s, h in got] == [
            (p.tobytes(), p.flags.writeable, s, h) for p, s, h in want]
        seen[0] += 1
        return got

    monkeypatch.setattr(Mission, "_object_states", checked)
    m.run(tmp_path / "run", progress=False)
    assert seen[0] > 100


@pytest.mark.parametrize("seed", range(6))
def test_held_clearances_settle_as_the_instant_by_instant_checks(seed):
    """Mission._hold / _settle against computing every candidate pair's clearance at its instant: the
    same minima and last closest points, bit for bit, over random walks of UAV spheres among rotated
    ellipsoids that come close (bounds not positive: the warm-started exact test between holds) and
    touch, settled every few instants."""
    from types import SimpleNamespace

    from flightsim.geometry import _kernels as gk
    from flightsim.geometry.ellipsoid import Body, Ellipsoid, separation_bounds

    rng = np.random.default_rng(seed)
    n, m = 4, 5
    r_u = rng.uniform(5.0, 15.0, n)
    Q_u = np.array([np.eye(3) * r * r for r in r_u])
    obs = [Ellipsoid(rng.uniform(20.0, 90.0, 3), rng.uniform(-3.0, 3.0, 3)).shape() for _ in range(m)]
    Q_o = np.array(obs)
    bo, bu = [Body.of(Q) for Q in obs], [Body.of(Q) for Q in Q_u]
    w_o, U_o = np.array([b.w for b in bo]), np.ascontiguousarray([b.U for b in bo])
    w_u, U_u = np.array([b.w for b in bu]), np.ascontiguousarray([b.U for b in bu])
    ell = np.ones((n, m), dtype=bool)
    ell[:, 0] = rng.random(n) < 0.5  # some pairs not checked at all

    def state():
        return SimpleNamespace(_min_clear=np.full((n, m), math.inf), _closest=np.full((n, m, 3), np.nan),
                               _held=[], _q=0, _settled_q=np.zeros((n, m), dtype=np.int64),
                               SETTLE_EVERY=int(rng.integers(1, 9)), _r_sphere_uav=r_u, _w_obj=w_o, _U_obj=U_o)

    eager, lazy = state(), state()
    lazy._settle = lambda ei=None, ej=None: Mission._settle(lazy, ei, ej)
    po = rng.uniform(-300.0, 300.0, (m, 3))
    pu = rng.uniform(-300.0, 300.0, (n, 3))
    vu = rng.normal(0.0, 6.0, (n, 3))
    for _ in range(400):
        vu += rng.normal(0.0, 1.5, (n, 3)) - 0.01 * pu  # pulled to the middle: close passes, contacts
        pu = pu + vu
        po = po + rng.normal(0.0, 2.0, (m, 3))
        bound = separation_bounds(pu, Q_u, po, Q_o)
        for st in (eager, lazy):
            ei, ej = np.nonzero(ell & (bound < st._min_clear))
            if st is lazy and ei.size:
                ei, ej = Mission._hold(lazy, ei, ej, bound, pu, po)
            if ei.size:
                c = gk.clearances_from(ei, ej, pu, Q_u, w_u, U_u, po, Q_o, w_o, U_o, st._closest,
                                       bound[ei, ej] > 0.0, r_u)
                st._min_clear[ei, ej] = np.minimum(st._min_clear[ei, ej], c)
        if rng.random() < 0.05:  # a summary now and then settles every pair
            Mission._settle(lazy)
            assert lazy._min_clear.tobytes() == eager._min_clear.tobytes()
    Mission._settle(lazy)
    assert lazy._min_clear.tobytes() == eager._min_clear.tobytes()
    assert lazy._closest.tobytes() == eager._closest.tobytes()


def test_settling_with_a_bound_equal_to_the_minimum_replays_in_time_order():
    """flightsim.mission._kernels.settle where a held bound equals its clearance (a tight bound, the
    minimum): which instant the checks computed last is then only told by checking in time order."""
    from flightsim.geometry import _kernels as gk
    from flightsim.geometry.ellipsoid import Body, Ellipsoid
    from flightsim.mission import _kernels as mk

    rng = np.random.default_rng(3)
    b = Body.of(Ellipsoid(np.array([60.0, 30.0, 20.0]), np.array([0.3, 0.2, 0.1])).shape())
    w2, U2 = b.w[None], np.ascontiguousarray(b.U[None])
    r1 = np.array([10.0])
    for _ in range(200):
        k = int(rng.integers(1, 12))
        pu = rng.uniform(-400.0, 400.0, (k, 3))
        po = np.zeros((k, 3))
        c = np.array([gk.sphere_distance(pu[e], 10.0, po[e], b.w, b.U)[0] for e in range(k)])
        bound = c - rng.uniform(0.0, 50.0, k) * (rng.random(k) < 0.6)  # some bounds tight
        q = rng.permutation(k).astype(np.int64) + 1
        m0 = float(rng.choice([math.inf, c.max(), c.min() + 1.0]))
        keep = bound < m0  # what was held: bounds below the minimum then
        pu, po, bound, q = pu[keep], po[keep], bound[keep], q[keep]
        if not keep.any():
            continue
        zeros = np.zeros(len(q), dtype=np.int64)
        m, start = np.full((1, 1), m0), np.full((1, 1, 3), np.nan)
        mk.settle(np.lexsort((bound, zeros)), zeros, zeros, bound, q, pu, po, r1, w2, U2, m, start)
        want_m, want_x = m0, np.full(3, np.nan)
        for e in np.argsort(q):  # the checks, instant by instant
            if bound[e] < want_m:
                ce, x = gk.sphere_distance(pu[e], 10.0, po[e], b.w, b.U)
                want_m, want_x = min(want_m, ce), x
        assert m[0, 0] == want_m and start[0, 0].tobytes() == want_x.tobytes()
