"""Missions: ellipsoid geometry, sensing and link rules, contacts between samples, scenario
validation, reproducibility, and what an interrupted run keeps."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flightsim.cli import main
from flightsim.errors import InputError
from flightsim.geometry.ellipsoid import Ellipsoid, clearance, intersects, touch_scale
from flightsim.mission import sensing
from flightsim.mission.runner import TRAJ_COLUMNS, Mission
from flightsim.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def random_ellipsoid(rng):
    return Ellipsoid(rng.uniform(1.0, 5.0, 3), rng.uniform(-math.pi, math.pi, 3))


def inside(points, c, Q):
    d = points - c
    return np.einsum("ij,jk,ik->i", d, np.linalg.inv(Q), d) <= 1.0


def sample_inside(rng, c, Q, n):
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u *= rng.uniform(0.0, 1.0, (n, 1)) ** (1.0 / 3.0)
    return c + u @ np.linalg.cholesky(Q).T


def test_intersection_agrees_with_brute_force_sampling():
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 80:
        Q1, Q2 = random_ellipsoid(rng).shape(), random_ellipsoid(rng).shape()
        c1, c2 = np.zeros(3), rng.uniform(-9.0, 9.0, 3)
        if abs(touch_scale(c1, Q1, c2, Q2) - 1.0) < 0.03:
            continue  # too close to tangency for sampling to decide
        brute = inside(sample_inside(rng, c1, Q1, 30000), c2, Q2).any()
        assert intersects(c1, Q1, c2, Q2) == brute
        checked += 1


def test_clearance_agrees_with_brute_force_sampling():
    rng = np.random.default_rng(1)
    from scipy.spatial import cKDTree

    for _ in range(25):
        Q1, Q2 = random_ellipsoid(rng).shape(), random_ellipsoid(rng).shape()
        c1, c2 = np.zeros(3), rng.uniform(-14.0, 14.0, 3)
        cl = clearance(c1, Q1, c2, Q2)
        if touch_scale(c1, Q1, c2, Q2) <= 1.0:
            assert cl <= 0.0
            continue

        def surface(c, Q):
            u = rng.normal(size=(4000, 3))
            return c + (u / np.linalg.norm(u, axis=1)[:, None]) @ np.linalg.cholesky(Q).T

        brute = cKDTree(surface(c2, Q2)).query(surface(c1, Q1))[0].min()
        assert cl <= brute + 1e-9 and brute - cl < 0.15  # the sampled surfaces only bound it from above
    # spheres: exact either way
    assert clearance([0, 0, 0], np.eye(3) * 9.0, [10, 0, 0], np.eye(3) * 4.0) == pytest.approx(5.0)
    assert clearance([0, 0, 0], np.eye(3) * 9.0, [4, 0, 0], np.eye(3) * 4.0) == pytest.approx(-1.0)


def test_sensor_and_comm_ellipsoids_turn_with_the_heading():
    long_ahead = Ellipsoid(np.array([500.0, 50.0, 50.0]))
    obstacle = Ellipsoid.sphere(10.0).shape()
    assert sensing.detects([0, 0, 0], 0.0, long_ahead, [400, 0, 0], obstacle)
    assert not sensing.detects([0, 0, 0], math.pi / 2, long_ahead, [400, 0, 0], obstacle)
    assert sensing.detects([0, 0, 0], math.pi / 2, long_ahead, [0, 400, 0], obstacle)


def test_links_need_both_ranges():
    big, small = Ellipsoid.sphere(1500.0), Ellipsoid.sphere(500.0)
    pos = [np.zeros(3), np.array([1000.0, 0, 0]), np.array([2200.0, 0, 0])]
    assert sensing.links(["a", "b", "c"], pos, [0, 0, 0], [big, big, big]) == {("a", "b"), ("b", "c")}
    # a reaches b but b does not reach a: no link
    assert sensing.links(["a", "b"], pos[:2], [0, 0], [big, small]) == set()


def test_cooperation_relays_and_knowledge_is_lost_outside_all_sensor_ranges():
    ids = ["a", "b", "c"]
    pairs = {("a", "b"), ("b", "c")}
    coop = sensing.groups(ids, pairs, True)
    assert coop["a"] == {"a", "b", "c"}  # b relays what c has to a
    alone = sensing.groups(ids, pairs, False)
    assert alone["a"] == {"a"}
    own = {"a": {}, "b": {}, "c": {"obs": "m_c"}}
    assert sensing.shared(own, coop)["a"] == {"obs": ["m_c"]}
    assert sensing.shared(own, alone)["a"] == {}
    # once no UAV of the group senses it, nobody knows it (nothing is sent while none is known)
    gone = sensing.shared({"a": {}, "b": {}, "c": {}}, coop)
    assert all(v == {} for v in gone.values())
    # two UAVs that both sense it: both measurements reach each, own first
    both = sensing.shared({"a": {"obs": "m_a"}, "b": {"obs": "m_b"}, "c": {}}, coop)
    assert both["a"]["obs"] == ["m_a", "m_b"] and both["b"]["obs"] == ["m_b", "m_a"]


# --- small scenarios flown in JSBSim -----------------------------------------------

BASE = """
name = "unit"
seed = 3
duration_s = {duration}
ts_s = 2.0
fdm_rate_hz = 120
cooperation = true
{planner}
[measurement]
sigma_m = [1.0, 1.0, 1.0]

[[uav]]
id = "uav1"
aircraft = "uav"
model = "identification/uav.json"
position_m = [0.0, 0.0, -400.0]
heading_deg = 0.0
speed_mps = 22.0
safety_radii_m = [10.0, 10.0, 10.0]
sensor_radii_m = [550.0, 550.0, 550.0]
comm_radii_m = [1500.0, 1500.0, 1500.0]

[[target]]
id = "target"
model = "identification/target.json"
truth = "identification/target-truth.json"
position_m = [{target_x}, 0.0, -400.0]
radii_m = [25.0, 25.0, 25.0]
[[target.setpoint]]
t_s = 0.0
speed_mps = 1.0
heading_deg = 180.0
z_m = -400.0
{obstacle}
"""

OBSTACLE = """
[[obstacle]]
id = "rock"
model = "identification/obstacle.json"
truth = "identification/obstacle-truth.json"
position_m = [{x}, 0.0, -400.0]
radii_m = [3.0, 3.0, 3.0]
[[obstacle.setpoint]]
t_s = 0.0
speed_mps = 0.5
heading_deg = 90.0
z_m = -400.0
"""


def scenario(tmp_path, name="s.toml", duration=30.0, target_x=330.0, obstacle="", planner=""):
    p = tmp_path / name
    p.write_text(BASE.format(duration=duration, target_x=target_x, obstacle=obstacle, planner=planner))
    return p


def events(run_dir):
    return list(csv.DictReader((run_dir / "events.csv").open()))


def test_interception_is_caught_between_samples(tmp_path):
    # Two target starts 1 m apart: the interceptions differ by about 0.05 s, so they cannot both
    # fall on the 0.1 s log grid by chance (one alone may: 1 FDM step in 12 is a log instant).
    times = []
    for target_x in (330.0, 331.0):
        out = tmp_path / f"run{target_x:g}"
        summary = Mission(load_scenario(scenario(tmp_path, target_x=target_x))).run(out, progress=False)
        assert summary["status"] == "completed" and summary["collisions"] == 0
        t = summary["uavs"]["uav1"]["intercept_time_s"]
        assert 8.0 < t < 20.0
        k = t * 120.0
        assert abs(k - round(k)) <= 0.0005 * 120.0 + 1e-9  # on the FDM grid (the summary rounds to 1 ms),
        assert abs(t / 2.0 - round(t / 2.0)) > 1e-3  # not on the TCU grid
        # the mission manager gives the UAV its target at t = 0
        assert [(e["event"], e["t_s"]) for e in events(out)] == [("assign", "0.000"), ("intercept", f"{t:.3f}")]
        times.append(t)
    assert any(abs(t / 0.1 - round(t / 0.1)) > 1e-3 for t in times)  # caught between log instants
    assert 0.0 < abs(times[1] - times[0]) < 0.1


def test_a_collision_is_caught_between_samples(tmp_path):
    # No avoidance (k1 = 0) and a 3 m rock on the way: the safety sphere (10 m) hits it (at x = 304 m
    # between log samples; at 300 m it fell on one once the planner's position update became trapezoidal).
    p = scenario(tmp_path, target_x=900.0, obstacle=OBSTACLE.format(x=304.0), planner="[planner]\nk1 = 0.0\n")
    summary = Mission(load_scenario(p)).run(tmp_path / "run", progress=False)
    ev = events(tmp_path / "run")
    hits = [e for e in ev if e["event"] == "collision"]
    assert summary["collisions"] == len(hits) == 1 and hits[0]["other_id"] == "rock"
    t = float(hits[0]["t_s"])
    assert abs(t / 0.1 - round(t / 0.1)) > 1e-3  # between log samples, so at the FDM rate
    assert summary["uavs"]["uav1"]["min_clearance_m"]["rock"] < 0.0
    assert [e["event"] for e in ev if e["event"] != "assign"][:1] == ["detect"]


def test_the_mission_runs_its_blas_on_one_thread(tmp_path, monkeypatch):
    # Small matrices: BLAS threads cost more than they save, far more with another process on the
    # machine (issue 13). Inside the run every BLAS library the process loaded runs one thread,
    # and after it the limits are as they were.
    from threadpoolctl import threadpool_info

    before = [(i["filepath"], i["num_threads"]) for i in threadpool_info()]
    seen = []
    sample = Mission._sample

    def spy(self, *a, **k):
        seen.append({i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return sample(self, *a, **k)

    monkeypatch.setattr(Mission, "_sample", spy)
    Mission(load_scenario(scenario(tmp_path, duration=4.0))).run(tmp_path / "run", progress=False)
    assert seen and all(d and set(d.values()) == {1} for d in seen)
    assert [(i["filepath"], i["num_threads"]) for i in threadpool_info()] == before


def test_same_seed_gives_byte_identical_files(tmp_path):
    p = scenario(tmp_path, target_x=900.0, obstacle=OBSTACLE.format(x=500.0), duration=16.0)
    for d in ("a", "b"):
        Mission(load_scenario(p)).run(tmp_path / d, progress=False)
    for f in ("trajectories.csv", "events.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    rows = list(csv.reader((tmp_path / "a" / "trajectories.csv").open()))
    assert tuple(rows[0]) == TRAJ_COLUMNS
    assert len(rows) == 1 + 3 * (round(16.0 / 0.1) + 1)  # 3 objects, every 0.1 s, both ends


def test_an_interrupted_run_keeps_its_rows_and_says_so(tmp_path, monkeypatch):
    p = scenario(tmp_path, target_x=2000.0, duration=60.0)
    m = Mission(load_scenario(p))
    calls = {"n": 0}
    real = m._sample

    def stop_at_third():
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        real()

    monkeypatch.setattr(m, "_sample", stop_at_third)
    summary = m.run(tmp_path / "run", progress=False)
    assert summary["status"] == "interrupted" and summary["mission_time_s"] is None
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["status"] == "interrupted"
    rows = list(csv.DictReader((tmp_path / "run" / "trajectories.csv").open(newline="")))
    assert len(rows) == 2 * 2 * 20 and float(rows[-1]["t_s"]) == pytest.approx(3.9)  # 2 objects, 2 samples of 20 rows
    assert (tmp_path / "run" / "s.toml").read_text() == p.read_text()


@pytest.mark.parametrize("edit, field, problem", [
    (lambda s: s.replace("seed = 3", "seed = 3\nsede = 4"), "sede", "unknown field"),
    (lambda s: s.replace('name = "unit"\n', ""), "name", "missing required field"),
    (lambda s: s.replace("duration_s = 30.0", "duration_s = nan"), "duration_s", "finite"),
    (lambda s: s.replace("heading_deg = 0.0", "heading_deg = inf"), "uav[0].heading_deg", "finite"),
    (lambda s: s.replace("safety_radii_m = [10.0, 10.0, 10.0]", "safety_radii_m = [10.0, -1.0, 10.0]"),
     "uav[0].safety_radii_m", "radii must be > 0"),
    (lambda s: s.replace('id = "target"', 'id = "uav1"'), "target[0].id", "duplicate id"),
    (lambda s: s.replace("identification/target.json", "identification/nope.json"), "target[0].model",
     "file not found"),
    (lambda s: s.replace("speed_mps = 22.0", "speed_mps = 50.0"), "uav[0].speed_mps", "must be <="),
    (lambda s: s.replace("[[target.setpoint]]\nt_s = 0.0", "[[target.setpoint]]\nt_s = 5.0"),
     "target[0].setpoint[0].t_s", "t_s = 0"),
])
def test_bad_scenarios_name_file_and_field(tmp_path, capsys, edit, field, problem):
    p = tmp_path / "bad.toml"
    p.write_text(edit(BASE.format(duration=30.0, target_x=330.0, obstacle="", planner="")))
    with pytest.raises(InputError) as exc:
        load_scenario(p)
    assert str(exc.value).startswith(f"{p}: {field}") and problem in str(exc.value)
    assert main(["validate", str(p)]) == 2
    assert "\n" not in capsys.readouterr().err.strip()


def test_paper_scenarios_validate():
    for c in (1, 2):
        sc = load_scenario(ROOT / f"scenarios/paper-case-{c}.toml")
        assert sc.cooperation == (c == 2) and len(sc.uavs) == 2 and len(sc.obstacles) == 1
        ob = sc.obstacles[0]
        assert [round(math.degrees(s.heading_rad)) for s in ob.schedule] == [-110, -70]
        assert ob.schedule[1].t_s == 80.0 and ob.shape.semi_axes_m[0] == 300.0


def test_an_obstacle_flown_by_jsbsim(tmp_path):
    ob = OBSTACLE.format(x=2000.0).replace('truth = "identification/obstacle-truth.json"', 'truth = "jsbsim:c172p"')
    ob = ob.replace("speed_mps = 0.5", "speed_mps = 45.0").replace("heading_deg = 90.0", "heading_deg = 180.0")
    p = scenario(tmp_path, target_x=3000.0, obstacle=ob, duration=6.0)
    summary = Mission(load_scenario(p)).run(tmp_path / "run", progress=False)
    assert summary["status"] == "timeout"
    rows = [r for r in csv.DictReader((tmp_path / "run" / "trajectories.csv").open()) if r["id"] == "rock"]
    assert float(rows[-1]["x_m"]) == pytest.approx(2000.0 - 45.0 * 6.0, abs=15.0)  # flown south at 45 m/s
    # and its schedule must fit the airframe: 0.5 m/s is below the c172p's envelope
    slow = OBSTACLE.format(x=2000.0).replace('truth = "identification/obstacle-truth.json"', 'truth = "jsbsim:c172p"')
    with pytest.raises(InputError, match=r"obstacle\[0\]\.setpoint\[0\]: speed_mps"):
        load_scenario(scenario(tmp_path, name="slow.toml", obstacle=slow))


def test_a_vehicle_failure_ends_the_run_as_failed_and_keeps_its_rows(tmp_path, monkeypatch):
    from flightsim.flight import aircraft

    # A UAV whose tail skid hangs 9 m below its CG, 12 m up, sent down to a target at 4 m.
    d = tmp_path / "aircraft" / "lowskid"
    d.mkdir(parents=True)
    text = (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text()
    text = text.replace("<x> 1.20 </x> <y> 0.0 </y> <z> -0.15 </z>", "<x> 1.20 </x> <y> 0.0 </y> <z> -9.0 </z>", 1)
    (d / "lowskid.xml").write_text(text.replace('name="uav"', 'name="lowskid"'))
    (d / "autopilot.toml").write_text((aircraft.PROJECT_AIRCRAFT / "uav" / "autopilot.toml").read_text())
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(tmp_path / "aircraft"))
    s = BASE.format(duration=60.0, target_x=600.0, obstacle="", planner="")
    s = s.replace('aircraft = "uav"', 'aircraft = "lowskid"').replace("position_m = [0.0, 0.0, -400.0]",
                                                                       "position_m = [0.0, 0.0, -12.0]")
    s = s.replace("position_m = [600.0, 0.0, -400.0]", "position_m = [600.0, 0.0, -4.0]").replace(
        "z_m = -400.0", "z_m = -4.0")
    p = tmp_path / "low.toml"
    p.write_text(s)
    summary = Mission(load_scenario(p)).run(tmp_path / "run", progress=False)
    assert summary["status"] == "failed"
    ev = events(tmp_path / "run")
    assert ev[-1]["event"] == "vehicle_failure" and ev[-1]["id"] == "uav1" and ev[-1]["other_id"] == "ground_contact"
    rows = list(csv.DictReader((tmp_path / "run" / "trajectories.csv").open(newline="")))
    assert rows and float(rows[-1]["t_s"]) < 60.0
