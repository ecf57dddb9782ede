"""Bad input gives one clear error naming file and field, and nothing is lost."""

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flightsim.cli import main
from flightsim.errors import AircraftError, InputError
from flightsim.flight import aircraft
from flightsim.flight.steptest import load_plan, run_steptest

PLAN = """
aircraft = "{aircraft}"
rate_hz = 120
sample_s = 0.1
duration_s = {duration}
seed = 1
{extra}
[initial]
speed_mps = 22.0
heading_deg = 0.0
z_m = {z0}
{steps}
"""


def write_plan(tmp_path, aircraft="uav", duration=5.0, extra="", z0=-400.0, steps=""):
    p = tmp_path / "plan.toml"
    p.write_text(PLAN.format(aircraft=aircraft, duration=duration, extra=extra, z0=z0, steps=steps))
    return p


def cli_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "\n" not in err and "Traceback" not in err
    return err


def test_unknown_aircraft(tmp_path, capsys):
    plan = write_plan(tmp_path, aircraft="no-such-plane")
    err = cli_error(capsys, ["steptest", str(plan), "--out", str(tmp_path / "o.csv")])
    assert "unknown aircraft 'no-such-plane'" in err and "uav" in err
    assert not (tmp_path / "o.csv").exists()


def test_unknown_plan_key(tmp_path, capsys):
    plan = write_plan(tmp_path, extra="sampel_s = 0.2")
    err = cli_error(capsys, ["steptest", str(plan), "--out", str(tmp_path / "o.csv")])
    assert str(plan) in err and "sampel_s" in err and "unknown field" in err


def test_missing_field(tmp_path):
    p = tmp_path / "plan.toml"
    p.write_text('aircraft = "uav"\nduration_s = 5\n')
    with pytest.raises(InputError, match="initial: missing required field"):
        load_plan(p)


@pytest.mark.parametrize("steps, field, problem", [
    ("[[step]]\nt_s = 1.0\nspeed_mps = nan\n", "step[0].speed_mps", "must be finite"),
    ("[[step]]\nt_s = 1.0\nz_m = inf\n", "step[0].z_m", "must be finite"),
    ("[[step]]\nt_s = 1.0\nspeed_mps = 60.0\n", "speed_mps", "outside the airframe's"),
    ("[[step]]\nt_s = 1.0\nz_m = 50.0\n", "step[0].z_m", "must be <= 0"),
    ("[[step]]\nt_s = 99.0\nz_m = -300.0\n", "step[0].t_s", "must be <="),
    ("[[step]]\nt_s = 1.0\n", "step[0]", "needs at least one"),
])
def test_bad_setpoints(tmp_path, steps, field, problem):
    plan = write_plan(tmp_path, steps=steps)
    with pytest.raises(InputError) as exc:
        load_plan(plan)
    assert field in str(exc.value) and problem in str(exc.value) and str(plan) in str(exc.value)


def _airframe(tmp_path, name, xml_text):
    d = tmp_path / "aircraft" / name
    d.mkdir(parents=True)
    (d / f"{name}.xml").write_text(xml_text)
    shutil.copy(aircraft.PROJECT_AIRCRAFT / "uav" / "autopilot.toml", d / "autopilot.toml")
    return tmp_path / "aircraft"


def test_malformed_aircraft_file(tmp_path, monkeypatch):
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(_airframe(tmp_path, "broken", "<fdm_config><metrics>")))
    with pytest.raises(AircraftError, match="broken.xml: malformed XML"):
        aircraft.resolve("broken")


def test_incomplete_aircraft_file(tmp_path, monkeypatch):
    text = (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text()
    start, end = text.index("<aerodynamics>"), text.index("</aerodynamics>") + len("</aerodynamics>")
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(_airframe(tmp_path, "noaero", text[:start] + text[end:])))
    with pytest.raises(AircraftError, match="noaero.xml: aerodynamics: missing section"):
        aircraft.resolve("noaero")


def test_aircraft_with_a_bad_property_is_caught_in_a_subprocess(tmp_path, monkeypatch):
    """A model JSBSim cannot load (here a misspelled property) never runs in-process."""
    text = (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text()
    text = text.replace("velocities/q-aero-rad_sec", "velocities/q-areo-rad_sec", 1).replace('name="uav"', 'name="typo"')
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(_airframe(tmp_path, "typo", text)))
    src = aircraft.resolve("typo")
    with pytest.raises(AircraftError) as exc:
        aircraft.vet(src)
    assert "typo.xml" in str(exc.value)


def test_missing_gains_file(tmp_path, monkeypatch):
    d = _airframe(tmp_path, "nogains", (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text())
    (d / "nogains" / "autopilot.toml").unlink()
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(d))
    with pytest.raises(AircraftError, match="autopilot.toml: missing"):
        aircraft.resolve("nogains")


def test_ground_contact_ends_the_run_and_keeps_rows(tmp_path, monkeypatch):
    # A UAV whose tail skid hangs 4 m below the CG, commanded down to 2 m above
    # the ground: the skid strikes and the run stops there, keeping its rows.
    text = (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text()
    text = text.replace("<x> 1.20 </x> <y> 0.0 </y> <z> -0.15 </z>", "<x> 1.20 </x> <y> 0.0 </y> <z> -4.0 </z>", 1)
    text = text.replace('name="uav"', 'name="lowskid"')
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(_airframe(tmp_path, "lowskid", text)))
    plan = write_plan(tmp_path, aircraft="lowskid", duration=60.0, z0=-20.0,
                      steps="[[step]]\nt_s = 0.5\nz_m = -2.0\n")
    out = tmp_path / "o.csv"
    res = run_steptest(load_plan(plan), out)
    assert res.status == "ground_contact"
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == res.rows > 5
    assert float(rows[-1]["t_s"]) < 60.0
    assert -4.5 < float(rows[-1]["z_m"]) < -3.5  # the CG is about 4 m up when the skid touches



def test_ground_contact_stops_at_the_step_the_gear_force_appears(tmp_path, monkeypatch):
    """Vehicle.advance reads the gear force only below its clearance height: the gear force is zero
    above it all the way down, and the run stops at the very step a check of both every step stops."""
    import math

    from flightsim.flight.autopilot import Setpoints
    from flightsim.flight.vehicle import GROUND_CONTACT, Vehicle

    text = (aircraft.PROJECT_AIRCRAFT / "uav" / "uav.xml").read_text()
    text = text.replace("<x> 1.20 </x> <y> 0.0 </y> <z> -0.15 </z>", "<x> 1.20 </x> <y> 0.0 </y> <z> -4.0 </z>", 1)
    monkeypatch.setenv(aircraft.SEARCH_ENV, str(_airframe(tmp_path, "lowskid", text.replace('name="uav"',
                                                                                            'name="lowskid"'))))
    v, ref = (Vehicle("lowskid", [0.0, 0.0, -20.0], 0.0, 22.0, seed=1) for _ in range(2))
    # the skid hangs 4 m (13 ft) below the CG: the clearance is beyond it
    assert 4.0 / 0.3048 < v._clear_ft < 2.0 * 4.2 / 0.3048 + 10.0
    for a in (v, ref):
        a.set_setpoints(Setpoints(22.0, 0.0, -2.0))
    run = ref._fdm.run
    steps = 0
    while True:  # the reference: both read every step
        run()
        steps += 1
        gear, agl = ref["forces/fbz-gear-lbs"], ref["position/h-agl-ft"]
        assert gear == 0.0 or agl <= v._clear_ft
        if gear != 0.0 or not agl > 0.0:
            break
        assert steps < 120 * 60
    assert gear != 0.0 and math.isfinite(agl)
    while v.advance(7) == "flying":
        pass
    assert v.status == GROUND_CONTACT and v.t_s == ref.t_s and v.state() == ref.state()

def test_cli_steptest_writes_csv_and_plot(tmp_path):
    plan = write_plan(tmp_path, duration=20.0, steps="[[step]]\nt_s = 2.0\nspeed_mps = 25.0\n")
    out, png = tmp_path / "o.csv", tmp_path / "o.png"
    proc = subprocess.run([sys.executable, "-m", "flightsim.cli", "steptest", str(plan), "--out", str(out),
                           "--plot", str(png)], check=False, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 201
    for col in ("t_s", "x_m", "y_m", "z_m", "speed_xy_mps", "heading_deg", "r_speed_mps", "r_heading_deg",
                "r_z_m", "airspeed_mps", "roll_deg", "pitch_deg", "throttle_norm"):
        assert col in rows[0]
    assert float(rows[-1]["r_speed_mps"]) == 25.0
    assert abs(float(rows[-1]["speed_xy_mps"]) - 25.0) < 0.5
    assert png.stat().st_size > 10_000
    # JSBSim leaves no output files in the working directory
    assert sorted(p.name for p in Path(tmp_path).iterdir()) == ["o.csv", "o.png", "plan.toml"]


def test_same_seed_gives_byte_identical_csv(tmp_path):
    plan = load_plan(write_plan(tmp_path, duration=10.0, steps="[[step]]\nt_s = 1.0\nheading_deg = 45.0\n"))
    run_steptest(plan, tmp_path / "a.csv")
    run_steptest(plan, tmp_path / "b.csv")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
