"""Study outputs: figures of the paper cases, the predictions log, compare, and replay exports."""

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flightsim.cli import main
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.study import mission_plots
from flightsim.study.compare import run_rows
from flightsim.study.export import parse_acmi, to_ned, write_acmi

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Both paper cases, flown once for the module (about 4 s)."""
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for c in (1, 2):
        d = base / f"case{c}"
        Mission(load_scenario(ROOT / f"scenarios/paper-case-{c}.toml")).run(d, progress=False)
        out[c] = d
    return out


def test_figures_are_drawn_from_the_csvs(runs, tmp_path):
    for c, d in runs.items():
        traj = pd.read_csv(d / "trajectories.csv")
        plan = mission_plots.plot_plan(d, tmp_path / f"plan{c}.png")
        for oid, (x, y) in plan["paths"].items():
            g = traj[traj.id == oid]
            np.testing.assert_array_equal(x, g.x_m.to_numpy())
            np.testing.assert_array_equal(y, g.y_m.to_numpy())
        assert {t for t, *_ in plan["snapshots"]} == {80.0, 120.0}  # 200 s is after the mission ends
        v3 = mission_plots.plot_3d(d, tmp_path / f"v3{c}.png")
        np.testing.assert_array_equal(v3["uav2"][2], -traj[traj.id == "uav2"].z_m.to_numpy())
        tp = mission_plots.plot_time(d, tmp_path / f"t{c}.png")
        summary = json.loads((d / "summary.json").read_text())
        for uid, u in summary["uavs"].items():
            # the plotted clearance agrees with the summary's (logged samples vs every check: >=)
            _t, cl = tp["clearance"][(uid, "obstacle")]
            assert cl.min() >= u["min_clearance_m"]["obstacle"] - 5e-3  # summary rounded to mm, CSV too
            assert cl.min() - u["min_clearance_m"]["obstacle"] < 5.0
        pred = pd.read_csv(d / "predictions.csv")
        last = pred[(pred.tau == pred.tau.max()) & (pred.uav_id == "uav1") & (pred.object_id == "target")]
        np.testing.assert_allclose(tp["sigma"][("uav1", "target")][1], np.hypot(last.sigma_x_m, last.sigma_y_m))
        for name in ("plan", "v3", "t"):
            assert (tmp_path / f"{name}{c}.png").stat().st_size > 20_000


def test_flightsim_run_writes_the_figures_too(tmp_path):
    scen = tmp_path / "short.toml"
    scen.write_text((ROOT / "scenarios/paper-case-2.toml").read_text().replace("duration_s = 400.0",
                                                                                "duration_s = 20.0"))
    assert main(["run", str(scen), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    for f in ("plan.png", "view3d.png", "time.png", "trajectories.csv", "events.csv", "summary.json",
              "predictions.csv", "measurements.csv", "short.toml"):
        assert (tmp_path / "r" / f).stat().st_size > 0, f
    assert main(["plot", str(tmp_path / "r")]) == 0


def test_predictions_log_agrees_with_flightsim_track(runs, tmp_path):
    d = runs[2]
    meas = pd.read_csv(d / "measurements.csv")
    m = meas[(meas.object_id == "target") & meas.received_by.str.split().map(lambda r: "uav1" in r)]
    mfile = tmp_path / "m.csv"
    m[["t_s", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m"]].to_csv(mfile, index=False)
    out = tmp_path / "p.csv"
    h_p = json.loads((d / "summary.json").read_text())["h_p"]
    assert main(["track", str(mfile), "--model", str(ROOT / "identification/target.json"), "--horizon", str(h_p),
                 "--out", str(out), "--sigma-m", "2.0"]) == 0
    mine = pd.read_csv(out)
    logged = pd.read_csv(d / "predictions.csv")
    logged = logged[(logged.uav_id == "uav1") & (logged.object_id == "target")].drop(columns=["uav_id", "object_id"])
    assert len(mine) == len(logged) > 100
    cols = ["t_s", "tau", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m", "r_heading_deg", "speed_mps"]
    np.testing.assert_allclose(mine[cols].to_numpy(), logged[cols].to_numpy(), rtol=1e-9, atol=1e-5)


def test_compare_reports_the_summary_numbers(runs, tmp_path, capsys):
    rows = [r for d in runs.values() for r in run_rows(d)]
    for d in runs.values():
        s = json.loads((d / "summary.json").read_text())
        for r in (r for r in rows if r["run"] == d.name):
            u = s["uavs"][r["uav_id"]]
            assert r["mission_time_s"] == s["mission_time_s"] and r["collisions"] == s["collisions"]
            assert r["intercept_time_s"] == u["intercept_time_s"] and r["peak_bank_deg"] == u["peak_bank_deg"]
            assert r["min_clearance_m"] == u["min_clearance_m"]["obstacle"]
            assert r["solve_ms_p95"] == s["planner"]["solve_ms_p95"]
    assert main(["compare", str(runs[1]), str(runs[2]), "--csv", str(tmp_path / "c.csv"),
                 "--plot", str(tmp_path / "c.png")]) == 0
    text = capsys.readouterr().out
    assert "paper-case-1" in text and "paper-case-2" in text
    back = list(csv.DictReader((tmp_path / "c.csv").open()))
    assert len(back) == 4 and float(back[0]["mission_time_s"]) == rows[0]["mission_time_s"]
    # smoother with cooperation: UAV 2's heading-rate RMS and peak bank are lower in case 2
    u2 = {r["run"]: r for r in rows if r["uav_id"] == "uav2"}
    assert u2["case2"]["heading_rate_rms_dps"] < u2["case1"]["heading_rate_rms_dps"]
    assert (tmp_path / "c.png").stat().st_size > 20_000


def test_acmi_parses_back_and_round_trips_to_ned(runs, tmp_path):
    d = runs[2]
    n = write_acmi(d, tmp_path / "r.acmi")
    acmi = parse_acmi(tmp_path / "r.acmi")
    assert acmi["header"]["FileType"] == "text/acmi/tacview" and acmi["header"]["FileVersion"] == "2.1"
    assert sorted(acmi["names"].values()) == ["obstacle", "target", "uav1", "uav2"]
    traj = pd.read_csv(d / "trajectories.csv")
    times = sorted(traj.t_s.unique())
    assert n == len(acmi["frames"]) == len(times)
    origin = load_scenario(d / "paper-case-2.toml").origin
    ids = {v: k for k, v in acmi["names"].items()}
    for k in (0, len(times) // 2, len(times) - 1):
        t, frame = acmi["frames"][k]
        assert t == pytest.approx(times[k])
        for oid in ("uav2", "obstacle"):
            lon, lat, alt = frame[ids[oid]]
            ned = np.array(to_ned(lat, lon, alt, origin))
            row = traj[(traj.t_s == times[k]) & (traj.id == oid)].iloc[0]
            np.testing.assert_allclose(ned, [row.x_m, row.y_m, row.z_m], atol=0.1)


def test_kml_export_is_xml_with_one_line_per_object(runs, tmp_path):
    import xml.etree.ElementTree as ET

    assert main(["export", str(runs[1]), "--format", "kml", "--out", str(tmp_path / "p.kml")]) == 0
    root = ET.parse(tmp_path / "p.kml").getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    assert len(marks) == 4
    coords = marks[0].find(".//k:coordinates", ns).text.split()
    assert len(coords) == len(pd.read_csv(runs[1] / "trajectories.csv").query("id == 'uav1'"))


def test_plot_and_export_refuse_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert main(["export", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
