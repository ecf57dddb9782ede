"""Physically impossible inputs are refused with one line naming the file and field (issue 16).

Scenarios: ranges of every number, objects overlapping at t = 0, setpoints outside a model's
envelope, degenerate shapes. Tools: tracking several objects of one file, a bounded horizon, an
output that would overwrite its input, identification of noise, the export origin. And the
regressions of the bugs the fuzzing (tests/test_fuzz.py) found.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flightsim.errors import InputError
from flightsim.identification.data import Record
from flightsim.identification.identify import check_ts_s, identify
from flightsim.identification.model import DEFAULT_ENVELOPE, load_model, save_model
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]

BASE = """
name = "v"
seed = 3
duration_s = 20.0
ts_s = 2.0
fdm_rate_hz = 120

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
{uav2}
[[target]]
id = "target"
model = "identification/target.json"
truth = "identification/target-truth.json"
position_m = [{target_pos}]
radii_m = [25.0, 25.0, 25.0]
orientation_deg = [{target_orient}]
[[target.setpoint]]
t_s = 0.0
speed_mps = {target_speed}
heading_deg = 180.0
z_m = -400.0
{obstacles}
"""

UAV2 = """
[[uav]]
id = "uav2"
aircraft = "uav"
model = "identification/uav.json"
position_m = [{pos}]
heading_deg = {heading}
speed_mps = 22.0
safety_radii_m = [{safety}]
sensor_radii_m = [550.0, 550.0, 550.0]
comm_radii_m = [1500.0, 1500.0, 1500.0]
"""

OBSTACLE = """
[[obstacle]]
id = "{id}"
model = "identification/obstacle.json"
truth = "identification/obstacle-truth.json"
position_m = [{pos}]
radii_m = [{radii}]
[[obstacle.setpoint]]
t_s = 0.0
speed_mps = 0.5
heading_deg = 90.0
z_m = -400.0
"""


def scenario_text(uav2: str = "", target_pos: str = "2000.0, 0.0, -400.0", target_orient: str = "0.0, 0.0, 0.0",
                  target_speed: float = 1.0, obstacles: str = "") -> str:
    return BASE.format(uav2=uav2, target_pos=target_pos, target_orient=target_orient, target_speed=target_speed,
                       obstacles=obstacles)


def refused(path: Path, field: str, *problem: str) -> str:
    """The one-line message of ``load_scenario(path)``, which must name ``path`` and ``field``."""
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: {field}: "), msg
    assert "\n" not in msg
    for p in problem:
        assert p in msg, msg
    return msg


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_base_scenario_and_the_paper_cases_validate(tmp_path):
    load_scenario(write(tmp_path, scenario_text()))
    load_scenario(write(tmp_path, scenario_text(obstacles=OBSTACLE.format(id="rock", pos="300.0, 0.0, -400.0",
                                                                            radii="3.0, 3.0, 3.0"))))
    for c in (1, 2):
        load_scenario(ROOT / f"scenarios/paper-case-{c}.toml")


def test_a_mismatch_on_an_airframe_that_cannot_fly_it_is_refused_at_load(tmp_path):
    """Only the project's own UAV exposes mismatch/* properties: a c172p with a mismatch is a
    one-line error at validation, not when its vehicle is built."""
    text = scenario_text().replace('speed_mps = 22.0\n', 'speed_mps = 22.0\nmismatch = { drag_scale = 1.3 }\n', 1)
    load_scenario(write(tmp_path, text))
    c172 = (text.replace('aircraft = "uav"', 'aircraft = "c172p"', 1)
            .replace("identification/uav.json", "identification/c172p.json", 1)
            .replace("speed_mps = 22.0\nmismatch", "speed_mps = 45.0\nmismatch", 1))
    refused(write(tmp_path, c172, "c.toml"), "uav[0].mismatch", "'c172p'", "mismatch/mass-scale")
    # unit factors are no mismatch: any airframe flies them (as the vehicle does)
    load_scenario(write(tmp_path, c172.replace("drag_scale = 1.3", "drag_scale = 1.0"), "c1.toml"))


def test_the_mismatch_check_reads_system_files_and_ignores_comments(tmp_path):
    from flightsim.flight.aircraft import MISMATCH_PROPERTIES, AircraftSource, missing_mismatch_property
    (tmp_path / "Systems").mkdir()
    decl = "".join(f"<property value=\"1.0\"> {p} </property>" for p in MISMATCH_PROPERTIES)
    xml = tmp_path / "a.xml"

    def src():
        return AircraftSource("a", tmp_path, tmp_path, tmp_path / "none", xml, tmp_path / "g.toml", "project")
    xml.write_text(f"<fdm_config><system name='m'>{decl}</system></fdm_config>")
    assert missing_mismatch_property(src()) is None
    xml.write_text(f"<fdm_config><!-- <system name='m'>{decl}</system> --></fdm_config>")
    assert missing_mismatch_property(src()) == MISMATCH_PROPERTIES[0]
    (tmp_path / "Systems" / "mm.xml").write_text(f"<system name='m'>{decl}</system>")
    xml.write_text('<fdm_config><system file="mm"/></fdm_config>')
    assert missing_mismatch_property(src()) is None
    (tmp_path / "Systems" / "mm.xml").write_text(f"<system name='m'>{decl.replace('thrust', 'lift')}</system>")
    assert missing_mismatch_property(src()) == "mismatch/thrust-scale"


# --- overlaps at t = 0 ------------------------------------------------------------

def test_a_uav_starting_inside_an_obstacle(tmp_path):
    p = write(tmp_path, scenario_text(obstacles=OBSTACLE.format(id="rock", pos="20.0, 0.0, -400.0",
                                                                 radii="30.0, 30.0, 30.0")))
    refused(p, "obstacle[0].position_m", "'rock'", "'uav1'", "overlaps", "t = 0")


def test_two_uavs_at_one_start(tmp_path):
    p = write(tmp_path, scenario_text(uav2=UAV2.format(pos="0.0, 0.0, -400.0", heading=0.0, safety="10.0, 10.0, 10.0")))
    refused(p, "uav[1].position_m", "'uav2'", "'uav1'", "safety ellipsoid")
    # 25 m apart with 10 m safety spheres: apart, accepted
    load_scenario(write(tmp_path, scenario_text(uav2=UAV2.format(pos="0.0, 25.0, -400.0", heading=0.0,
                                                                  safety="10.0, 10.0, 10.0"))))


def test_an_obstacle_so_large_it_swallows_the_uavs(tmp_path):
    p = write(tmp_path, scenario_text(obstacles=OBSTACLE.format(id="cloud", pos="1000.0, 0.0, -400.0",
                                                                 radii="5000.0, 5000.0, 5000.0")))
    refused(p, "obstacle[0].position_m", "'cloud'", "'uav1'")


def test_a_uav_starting_inside_the_target(tmp_path):
    refused(write(tmp_path, scenario_text(target_pos="20.0, 0.0, -400.0")), "target[0].position_m", "'target'",
            "'uav1'")


def test_overlapping_obstacles_are_refused_but_a_target_may_pass_through_one(tmp_path):
    two = (OBSTACLE.format(id="a", pos="800.0, 0.0, -400.0", radii="50.0, 50.0, 50.0")
           + OBSTACLE.format(id="b", pos="850.0, 0.0, -400.0", radii="50.0, 50.0, 50.0"))
    refused(write(tmp_path, scenario_text(obstacles=two)), "obstacle[1].position_m", "'b'", "'a'")
    inside = OBSTACLE.format(id="a", pos="2000.0, 0.0, -400.0", radii="200.0, 200.0, 200.0")
    load_scenario(write(tmp_path, scenario_text(obstacles=inside)))


def test_the_safety_ellipsoid_turns_with_the_heading(tmp_path):
    """A UAV 60 m east of uav1 with a safety ellipsoid 100 m long: clear heading north, overlapping heading east."""
    north = UAV2.format(pos="0.0, 60.0, -400.0", heading=0.0, safety="100.0, 5.0, 5.0")
    load_scenario(write(tmp_path, scenario_text(uav2=north)))
    east = UAV2.format(pos="0.0, 60.0, -400.0", heading=90.0, safety="100.0, 5.0, 5.0")
    refused(write(tmp_path, scenario_text(uav2=east)), "uav[1].position_m", "'uav2'", "'uav1'")


# --- ranges ----------------------------------------------------------------------

def test_a_target_at_5000_mps_is_outside_its_models_envelope(tmp_path):
    msg = refused(write(tmp_path, scenario_text(target_speed=5000.0)), "target[0].setpoint[0].speed_mps",
                  "5000 m/s", "envelope", "[0, 30]")
    assert "target.json" in msg


def test_a_target_underground(tmp_path):
    refused(write(tmp_path, scenario_text(target_pos="2000.0, 0.0, 50.0")), "target[0].position_m", "underground")


@pytest.mark.parametrize("edit, field, problem", [
    (lambda s: s.replace("orientation_deg = [0.0, 0.0, 0.0]", "orientation_deg = [0.0, 0.0, 1e9]"),
     "target[0].orientation_deg", "outside [-360, 360]"),
    (lambda s: s.replace("heading_deg = 0.0", "heading_deg = 7200.0"), "uav[0].heading_deg", "must be <= 360"),
    (lambda s: s.replace("[2000.0, 0.0, -400.0]", "[1e9, 0.0, -400.0]"), "target[0].position_m", "mission area"),
    (lambda s: s.replace("[2000.0, 0.0, -400.0]", "[2000.0, 0.0, -1e6]"), "target[0].position_m", "ceiling"),
    (lambda s: s.replace("radii_m = [25.0, 25.0, 25.0]", "radii_m = [1e-200, 25.0, 25.0]"), "target[0].radii_m",
     "outside [0.1, 20000]"),
    (lambda s: s.replace("radii_m = [25.0, 25.0, 25.0]", "radii_m = [25000.0, 25.0, 25.0]"), "target[0].radii_m",
     "outside [0.1, 20000]"),
    (lambda s: s.replace("radii_m = [25.0, 25.0, 25.0]", "radii_m = [10000.0, 1.0, 1.0]"), "target[0].radii_m",
     "axis ratio 1e+04 exceeds 1000"),
    (lambda s: s.replace("sensor_radii_m = [550.0, 550.0, 550.0]", "sensor_radii_m = [1e-200, 1e-200, 1e-200]"),
     "uav[0].sensor_radii_m", "outside [0.1, 100000]"),
    (lambda s: s.replace("safety_radii_m = [10.0, 10.0, 10.0]", "safety_radii_m = [5000.0, 10.0, 10.0]"),
     "uav[0].safety_radii_m", "outside [0.1, 1000]"),
    (lambda s: s + "\n[measurement]\nsigma_m = [0.0, 1.0, 1.0]\n", "measurement.sigma_m", "radii must be > 0"),
    (lambda s: s + "\n[measurement]\nsigma_m = [1e-9, 1.0, 1.0]\n", "measurement.sigma_m", "outside [0.001, 1000]"),
    (lambda s: s.replace("z_m = -400.0\n", "z_m = -40000.0\n", 1), "target[0].setpoint[0].z_m", "must be >= -20000"),
    (lambda s: s.replace("seed = 3", "seed = 99999999999999999999"), "seed", "must be <="),
    (lambda s: s + "\n[planner]\ndr_speed_mps = 2.0\ndr_heading_deg = 1000.0\ndr_z_m = 10.0\n",
     "planner.dr_heading_deg", "must be <= 180"),
    (lambda s: s + "\n[planner]\nk1 = 1e30\n", "planner.k1", "must be <= 1e+06"),
    (lambda s: s + "\n[origin]\nlat_deg = 95.0\n", "origin.lat_deg", "within [-90, 90]"),
    (lambda s: s + "\n[origin]\nlon_deg = nan\n", "origin.lon_deg", "finite"),
    (lambda s: s + "\n[target.noise]\nmax_gap_s = 1e9\n", "target[0].noise.max_gap_s", "must be <= 3600"),
])
def test_every_number_has_a_range(tmp_path, edit, field, problem):
    refused(write(tmp_path, edit(scenario_text())), field, problem)


def test_a_model_without_an_envelope_gets_the_documented_default(tmp_path):
    d = json.loads((ROOT / "identification/target.json").read_text())
    d.pop("envelope")
    (tmp_path / "plain.json").write_text(json.dumps(d))
    m = load_model(tmp_path / "plain.json", ts_s=2.0)
    assert m.envelope is None and DEFAULT_ENVELOPE.speed_max_mps == 100.0
    text = scenario_text(target_speed=60.0).replace('model = "identification/target.json"', 'model = "plain.json"')
    text = text.replace('truth = "identification/target-truth.json"', 'truth = "plain.json"')
    load_scenario(write(tmp_path, text))  # 60 m/s: inside the default envelope
    refused(write(tmp_path, text.replace("speed_mps = 60.0", "speed_mps = 150.0")), "target[0].setpoint[0].speed_mps",
            "[0, 100]")
    # the truth's envelope counts too: the shipped truth allows 30 m/s
    only_model = scenario_text(target_speed=60.0).replace('model = "identification/target.json"',
                                                          'model = "plain.json"')
    refused(write(tmp_path, only_model), "target[0].setpoint[0].speed_mps", "truth (target-truth.json)")
    d["envelope"] = {"speed_min_mps": 10.0, "speed_max_mps": 5.0, "z_min_m": -100.0, "z_max_m": 0.0}
    (tmp_path / "bad-env.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"bad-env\.json: envelope\.speed_max_mps: must be >= speed_min_mps"):
        load_model(tmp_path / "bad-env.json", ts_s=2.0)


def test_degenerate_shapes_at_the_limits_fly_without_linalg_errors(tmp_path):
    """The smallest semi-axes and the largest axis ratio the ranges allow: the run completes or times out."""
    uav2 = UAV2.format(pos="-100.0, 40.0, -400.0", heading=0.0, safety="0.1, 0.1, 0.1").replace(
        "sensor_radii_m = [550.0, 550.0, 550.0]", "sensor_radii_m = [0.1, 0.1, 0.1]").replace(
        "comm_radii_m = [1500.0, 1500.0, 1500.0]", "comm_radii_m = [100.0, 0.1, 0.1]")
    needle = OBSTACLE.format(id="needle", pos="250.0, 0.0, -400.0", radii="100.0, 0.1, 0.1")
    flat = OBSTACLE.format(id="sheet", pos="400.0, 150.0, -400.0", radii="100.0, 100.0, 0.1")
    text = scenario_text(uav2=uav2, obstacles=needle + flat).replace(
        "safety_radii_m = [10.0, 10.0, 10.0]", "safety_radii_m = [10.0, 10.0, 0.01]", 1)
    refused(write(tmp_path, text), "uav[0].safety_radii_m", "outside [0.1, 1000]")
    text = text.replace("safety_radii_m = [10.0, 10.0, 0.01]", "safety_radii_m = [10.0, 10.0, 0.1]")
    text = text.replace("sensor_radii_m = [550.0, 550.0, 550.0]", "sensor_radii_m = [550.0, 550.0, 0.55]", 1)
    summary = Mission(load_scenario(write(tmp_path, text))).run(tmp_path / "run", progress=False)
    assert summary["status"] in ("completed", "timeout")


# --- tools: track ------------------------------------------------------------------

def _multi_object_csv(path: Path) -> Path:
    """A run-style measurements.csv: two objects on straight lines, each seen by two UAVs at once."""
    rng = np.random.default_rng(4)
    cols = ("uav_id", "object_id", "t_s", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m")
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(40):
            t = 2.0 * k
            for oid, p0, v in (("target", (3000.0, 0.0), (-5.0, 0.0)), ("obstacle", (0.0, 2000.0), (0.0, -16.0))):
                for uav in ("uav1", "uav2"):
                    x, y = p0[0] + v[0] * t + rng.normal(0, 2.0), p0[1] + v[1] * t + rng.normal(0, 2.0)
                    w.writerow([uav, oid, f"{t:.3f}", f"{x:.3f}", f"{y:.3f}", "-400.000", "2.0", "2.0", "2.0"])
    return path


def test_track_follows_each_object_of_a_multi_object_file(tmp_path):
    from flightsim.estimation.noise import NoiseConfig
    from flightsim.estimation.trackfile import read_measurements, track_file

    meas = _multi_object_csv(tmp_path / "measurements.csv")
    with pytest.raises(InputError) as exc:
        read_measurements(meas, 2.0, 5.0)
    assert str(exc.value).startswith(f"{meas}: object_id: 2 objects")
    model = load_model(ROOT / "identification/obstacle.json", ts_s=2.0)
    out = tmp_path / "tracks.csv"
    res = track_file(meas, out, model, NoiseConfig(), horizon=3)
    assert set(res["objects"]) == {"target", "obstacle"} and res["tracks"] == 2
    assert res["rejected"] <= 2  # merged into one track, a third of them were rejected (issue 16)
    rows = list(csv.DictReader(out.open()))
    assert rows[0].keys() >= {"object_id", "t_s", "tau", "x_m"}
    last = {r["object_id"]: r for r in rows if r["tau"] == "0"}
    assert float(last["target"]["x_m"]) == pytest.approx(3000.0 - 5.0 * 78.0, abs=15.0)
    assert float(last["obstacle"]["y_m"]) == pytest.approx(2000.0 - 16.0 * 78.0, abs=15.0)
    one = track_file(meas, tmp_path / "one.csv", model, NoiseConfig(), horizon=1, object_id="target")
    assert set(one["objects"]) == {"target"}
    with pytest.raises(InputError, match=r"object_id: no object 'nope' \(the file has target, obstacle\)"):
        track_file(meas, tmp_path / "x.csv", model, NoiseConfig(), object_id="nope")


def test_track_refuses_an_output_equal_to_an_input_and_an_unbounded_horizon(tmp_path):
    from flightsim.estimation.noise import NoiseConfig
    from flightsim.estimation.trackfile import MAX_HORIZON, track_file

    meas = _multi_object_csv(tmp_path / "m.csv")
    model = load_model(ROOT / "identification/obstacle.json", ts_s=2.0)
    before = meas.read_bytes()
    for out in (meas, tmp_path / "." / "m.csv"):
        with pytest.raises(InputError, match=r"^flightsim track: --out: .* is also an input"):
            track_file(meas, out, model, NoiseConfig())
    assert meas.read_bytes() == before
    link = tmp_path / "link.csv"
    link.symlink_to(meas)
    with pytest.raises(InputError, match="is also an input"):
        track_file(meas, link, model, NoiseConfig())
    for h in (0, MAX_HORIZON + 1, 100_000):
        with pytest.raises(InputError, match=rf"^flightsim track: --horizon: must be within \[1, {MAX_HORIZON}\]"):
            track_file(meas, tmp_path / "o.csv", model, NoiseConfig(), horizon=h)
    assert not (tmp_path / "o.csv").exists()


# --- tools: identify ---------------------------------------------------------------

def _noise_records(seed: int, n: int = 300) -> Record:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1, 1, (n // 10, 3)), 10, axis=0)
    y = rng.standard_normal((n, 3))  # the outputs have nothing to do with the setpoints
    return Record(f"noise-{seed}.csv", "0" * 64, 2.0, np.arange(n) * 2.0, u, y, 0)


def test_identify_refuses_pure_noise_unless_forced(tmp_path):
    with pytest.raises(InputError) as exc:
        identify([_noise_records(1)], [_noise_records(2)], name="noise")
    msg = str(exc.value)
    assert msg.startswith("noise-1.csv: r_speed_mps: the speed channel is implausible") and "--force" in msg
    model, _ = identify([_noise_records(1)], [_noise_records(2)], name="noise", force=True)
    path = tmp_path / "noise.json"
    save_model(model, path)
    forced = json.loads(path.read_text())["provenance"]["forced"]
    assert set(forced) == {"speed", "heading", "altitude"}
    load_model(path)  # forced: it loads, and the file says why
    d = json.loads(path.read_text())
    del d["provenance"]["forced"]
    path.write_text(json.dumps(d))
    with pytest.raises(InputError) as exc:
        load_model(path)
    assert str(exc.value).startswith(f"{path}: channels.speed: ")


def test_identify_rejects_a_period_of_zero():
    for bad in (0.0, -2.0, math.nan, math.inf, 1e9):
        with pytest.raises(InputError, match=r"^flightsim identify: --ts-s: the TCU period must be > 0"):
            check_ts_s(bad)
    assert check_ts_s(2) == 2.0


def test_identify_plan_rejects_a_zero_period_before_flying(tmp_path):
    from flightsim.identification.plan import identify_plan, load_identification_plan

    plan = load_identification_plan(ROOT / "identification/plans/uav.toml")
    with pytest.raises(InputError, match="--ts-s: the TCU period must be > 0"):
        identify_plan(plan, tmp_path / "data", ts_s=0.0, log=lambda *a: None)
    assert not (tmp_path / "data").exists()


# --- tools: export -------------------------------------------------------------------

@pytest.mark.parametrize("origin, field, problem", [
    ((math.nan, 0.0, 0.0), "--origin LAT_DEG", "must be finite"),
    ((95.0, 0.0, 0.0), "--origin LAT_DEG", "within [-90, 90]"),
    ((46.0, 200.0, 0.0), "--origin LON_DEG", "within [-180, 180]"),
    ((46.0, -71.0, 1e6), "--origin ALT_M", "within [-500, 10000]"),
    ((46.0, -71.0), "--origin", "expected 3 numbers"),
])
def test_export_validates_the_origin(tmp_path, origin, field, problem):
    from flightsim.study.export import check_origin, write_kml

    with pytest.raises(InputError) as exc:
        check_origin(origin)
    assert str(exc.value).startswith(f"flightsim export: {field}: ") and problem in str(exc.value)
    with pytest.raises(InputError):  # before the run folder is even read
        write_kml(tmp_path / "no-run", tmp_path / "x.kml", origin)
    assert check_origin((46.78, -71.27, 0.0)) == (46.78, -71.27, 0.0) and check_origin(None) is None


# --- loaders: file problems and the bugs the fuzzing found -----------------------------

def test_file_problems_are_input_errors(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(scenario_text().replace('"v"', '"\xe9t\xe9"').encode("latin-1"))
    refused_file = [(p, "not UTF-8"), (tmp_path, "is a folder"), (tmp_path / "none.toml", "file not found")]
    for path, problem in refused_file:
        with pytest.raises(InputError, match=problem):
            load_scenario(path)


@pytest.mark.parametrize("line, field, problem", [
    ("duration_s = " + "9" * 400, "duration_s", "must be finite"),  # a huge integer: OverflowError before
    ("duration_s = " + "[" * 5000 + "]" * 5000, None, "nested too deeply"),  # RecursionError before
    ("duration_s = " + "7" * 5000, None, "not valid TOML"),  # int()'s digit limit: ValueError before
])
def test_fuzz_regressions_in_toml(tmp_path, line, field, problem):
    from flightsim.flight.steptest import load_plan

    text = (ROOT / "identification/plans/uav-steptest.toml").read_text().replace("duration_s = 150", line)
    p = write(tmp_path, text, "plan.toml")
    with pytest.raises(InputError) as exc:
        load_plan(p)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{p}: {field + ': ' if field else ''}") and problem in msg


def test_fuzz_regressions_in_model_files(tmp_path):
    d = json.loads((ROOT / "identification/target.json").read_text())
    d["channels"]["heading"]["den"] = [11.111111, 6.0, 1e300]  # LinAlgError before
    (tmp_path / "m.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"m\.json: channels\.heading\.den: "):
        load_model(tmp_path / "m.json", ts_s=2.0)
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(InputError, match="nested too deeply"):
        load_model(tmp_path / "deep.json")


def test_fuzz_regressions_in_csv_files(tmp_path):
    from flightsim.estimation.trackfile import read_measurements

    p = tmp_path / "t.csv"
    p.write_text("t_s,x_m,y_m,z_m\n0,1,1,-400\n2,1,1,-400,5\n")  # pandas' two-line message before
    with pytest.raises(InputError) as exc:
        read_measurements(p, 2.0, 5.0)
    assert "\n" not in str(exc.value) and "not a readable CSV" in str(exc.value)
    p.write_text("t_s,x_m,y_m,z_m\n0,1,1,-400\n2,1,1,-400\n4e9,1,1,-400\n")  # two billion lists before
    with pytest.raises(InputError, match=r"t_s: spans 4e\+09 s, more than 200000 samples"):
        read_measurements(p, 2.0, 5.0)
