"""Campaigns: expansion and validation, the determinism of the table, resume, fault isolation, report.

Every campaign here flies real missions (the paper's cases), kept small: a few runs, short
``duration_s`` where a full mission is not needed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flightsim.errors import InputError
from flightsim.resources import data_root
from flightsim.study import campaign_cli
from flightsim.study.campaign import _derive_seed, dumps_toml, load_campaign, run_campaign, set_path
from flightsim.study.campaign_report import report

CASE1 = data_root() / "scenarios" / "paper-case-1.toml"
CASE2 = data_root() / "scenarios" / "paper-case-2.toml"

# Both cases x sigma {2, 10} m x 2 replicates = 8 full missions (most complete: the report needs them).
SMALL = f"""
name = "small"
seed = 11
replicates = 2
scenarios = ["{CASE1}", "{CASE2}"]

[[sweep]]
path = "measurement.sigma_m"
values = [2.0, 10.0]
"""


def write(tmp: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    return write(tmp_path_factory.mktemp("campaign"), SMALL, "small.toml")


@pytest.fixture(scope="module")
def serial_dir(small, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("serial") / "out"
    res = run_campaign(load_campaign(small), out, workers=0, progress=False)
    assert res.n_runs == 8 and res.failed == 0
    return out


# ---------------------------------------------------------------------------------------------
# Expansion


def test_expansion_ids_seeds_and_broadcast(small):
    c = load_campaign(small)
    assert [r.run_id for r in c.runs] == [f"r{i:04d}" for i in range(8)]
    # Cartesian product: scenario outermost, then the axis, then the replicate.
    assert [(r.scenario, r.params[0][1], r.replicate) for r in c.runs[:4]] == [
        ("paper-case-1", 2.0, 0), ("paper-case-1", 2.0, 1), ("paper-case-1", 10.0, 0), ("paper-case-1", 10.0, 1)]
    children = np.random.SeedSequence(11).spawn(8)
    assert [r.seed for r in c.runs] == [_derive_seed(ch) for ch in children]
    assert len({r.seed for r in c.runs}) == 8
    doc = tomllib.loads(c.runs[2].text)
    assert doc["seed"] == c.runs[2].seed
    assert doc["measurement"]["sigma_m"] == [10.0, 10.0, 10.0]  # the scalar broadcast to the 3-vector
    assert doc["cooperation"] is False and tomllib.loads(c.runs[5].text)["cooperation"] is True
    assert len({r.sha256 for r in c.runs}) == 8


def test_seed_scope_replicate_shares_seeds_across_points(tmp_path):
    c = load_campaign(write(tmp_path, SMALL.replace("replicates = 2", 'replicates = 2\nseed_scope = "replicate"')))
    by_rep = {}
    for r in c.runs:
        by_rep.setdefault(r.replicate, set()).add(r.seed)
    assert all(len(s) == 1 for s in by_rep.values()) and by_rep[0] != by_rep[1]


def test_toml_writer_round_trips_scenarios_and_awkward_values():
    for p in (CASE1, CASE2):
        doc = tomllib.loads(p.read_text())
        assert tomllib.loads(dumps_toml(doc)) == doc
    odd = {"s": 'quote " back \\ tab \t é', "f": [0.1, 1e-300, 1e20, -0.0, 123456789.123456789], "i": -3,
           "b": [True, False], "t": {"a b": 1, "n": {"x": 2.5}}, "arr": [{"k": 1, "sub": [{"z": 1.0}]}, {"k": 2}],
           "empty": [], "nested": [[1, 2], [3.5]]}
    assert tomllib.loads(dumps_toml(odd)) == odd
    with pytest.raises(TypeError):
        dumps_toml({"when": object()})


def test_dotted_paths_generic_and_range_form(tmp_path):
    doc = tomllib.loads(CASE2.read_text())
    set_path(doc, "planner.k1", 3.0)  # absent in the base: created
    set_path(doc, "uav[1].position_m", [-700.0, -1400.0, -420.0])
    set_path(doc, "uav[0].position_m[2]", -410.0)
    set_path(doc, "cooperation", False)
    set_path(doc, "obstacle[0].setpoint[1].heading_deg", -60.0)
    assert doc["planner"]["k1"] == 3.0 and doc["uav"][1]["position_m"] == [-700.0, -1400.0, -420.0]
    assert doc["uav"][0]["position_m"] == [-40.0, -820.0, -410.0] and doc["cooperation"] is False
    assert doc["obstacle"][0]["setpoint"][1]["heading_deg"] == -60.0
    text = SMALL.replace('path = "measurement.sigma_m"\nvalues = [2.0, 10.0]',
                         'path = "planner.k1"\nrange = {start = 5.0, stop = 15.0, num = 3}\n\n'
                         '[[sweep]]\npath = "planner.h_p"\nrange = {start = 10, stop = 12, num = 2}\n\n'
                         '[[sweep]]\npath = "uav[1].speed_mps"\nvalues = [20.0]')
    c = load_campaign(write(tmp_path, text.replace("replicates = 2", "replicates = 1")))
    assert [a.values for a in c.axes] == [(5.0, 10.0, 15.0), (10, 12), (20.0,)]
    assert len(c.runs) == 2 * 3 * 2
    doc = tomllib.loads(c.runs[-1].text)
    assert doc["planner"]["k1"] == 15.0 and doc["planner"]["h_p"] == 12 and doc["uav"][1]["speed_mps"] == 20.0


# ---------------------------------------------------------------------------------------------
# Running


def test_serial_and_two_workers_give_the_same_table(small, serial_dir, tmp_path):
    par = tmp_path / "par"
    res = run_campaign(load_campaign(small), par, workers=2, progress=False)
    assert res.failed == 0 and res.completed >= 6
    serial_csv = (serial_dir / "campaign.csv").read_bytes()
    assert (par / "campaign.csv").read_bytes() == serial_csv
    assert (par / "campaign.json").read_bytes() == (serial_dir / "campaign.json").read_bytes()
    table = pd.read_csv(serial_dir / "campaign.csv")
    assert list(table.run_id) == sorted(table.run_id) and "wall_time_s" not in table.columns
    wall = pd.read_csv(par / "campaign-wall.csv")
    assert list(wall.run_id) == list(table.run_id) and (wall.wall_time_s > 0).all()
    # Every row is its run folder's summary.
    for row in table.itertuples():
        s = json.loads((serial_dir / "runs" / row.run_id / "summary.json").read_text())
        assert s["seed"] == row.seed and s["status"] == row.status and s["collisions"] == row.collisions
        assert (pd.isna(row.mission_time_s) and s["mission_time_s"] is None) or row.mission_time_s == s["mission_time_s"]


def test_killed_campaign_resumes_to_the_same_table(small, serial_dir, tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, FLIGHTSIM_TEST_FAULT="exit:r0003")  # the serial campaign's process dies in run 3
    proc = subprocess.run(check=False, args=[sys.executable, "-m", "flightsim.study.campaign_cli", "run", str(small), "--out", str(out),
                           "--workers", "0", "--quiet"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert not (out / "campaign.csv").exists()
    assert all((out / "runs" / f"r{i:04d}" / "campaign-run.json").is_file() for i in range(3))
    assert not (out / "runs" / "r0003" / "campaign-run.json").exists()
    # A run whose folder is for another scenario text is flown again.
    m = out / "runs" / "r0001" / "campaign-run.json"
    m.write_text(m.read_text().replace('"scenario_sha256": "', '"scenario_sha256": "0'))
    with pytest.raises(InputError, match="--resume"):
        run_campaign(load_campaign(small), out, workers=0, progress=False)
    res = run_campaign(load_campaign(small), out, workers=0, resume=True, progress=False)
    assert res.resumed == 2 and res.failed == 0
    assert (out / "campaign.csv").read_bytes() == (serial_dir / "campaign.csv").read_bytes()
    wall = pd.read_csv(out / "campaign-wall.csv")
    assert list(wall.resumed) == [1, 0, 1, 0, 0, 0, 0, 0]


def test_raise_hang_and_exit_are_isolated_on_two_workers(tmp_path, monkeypatch):
    text = SMALL.replace("replicates = 2", "replicates = 5").replace(f', "{CASE2}"', "") + \
        '\n[[sweep]]\npath = "duration_s"\nvalues = [20.0]\n'
    text = text.replace("values = [2.0, 10.0]", "values = [2.0]")
    monkeypatch.setenv("FLIGHTSIM_TEST_FAULT", "raise:r0001,hang:r0002,exit:r0003")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    res = run_campaign(load_campaign(write(tmp_path, text)), out, workers=2, timeout_s=10.0, progress=False)
    assert time.perf_counter() - t0 < 240
    table = pd.read_csv(out / "campaign.csv", keep_default_na=False).set_index("run_id")
    assert list(table.status) == ["timeout", "failed", "failed", "failed", "timeout"]  # 20 s: no interception yet
    assert table.reason["r0001"] == "RuntimeError: test fault in r0001"
    assert table.reason["r0002"].startswith("timed out after 10 s")
    assert table.reason["r0003"] == "the run's process died (exit code 3)"
    assert res.failed == 3 and res.n_runs == 5
    assert "RuntimeError" in (out / "runs" / "r0001" / "campaign-error.txt").read_text()
    for rid in ("r0001", "r0002", "r0003"):
        assert json.loads((out / "runs" / rid / "campaign-run.json").read_text())["status"] == "failed"
    assert json.loads((out / "runs" / "r0004" / "summary.json").read_text())["sim_time_s"] == 20.0


# ---------------------------------------------------------------------------------------------
# Report


def test_report_statistics_figure_and_listings(serial_dir):
    rep = report(serial_dir)
    table = pd.read_csv(serial_dir / "report.csv")
    runs = pd.read_csv(serial_dir / "campaign.csv")
    assert len(table) == 4 and list(table.n_runs) == [2, 2, 2, 2]
    for row in table.itertuples():
        g = runs[(runs.scenario == row.scenario) & (runs["measurement.sigma_m"] == row._2)]
        done = g[g.status == "completed"].mission_time_s
        assert row.completed_pct == pytest.approx(100.0 * len(done) / len(g))
        assert row.collisions == g.collisions.sum()
        if len(done):
            assert row.mission_time_mean_s == pytest.approx(done.mean(), abs=1e-3)
            assert row.mission_time_median_s == pytest.approx(done.median(), abs=1e-3)
        if len(done) >= 2 and done.nunique() > 1:
            assert row.mission_time_ci95_low_s <= row.mission_time_mean_s <= row.mission_time_ci95_high_s
        clear = g[["uav1_min_clearance_m", "uav2_min_clearance_m"]].min(axis=1).min()
        assert row.min_clearance_min_m == pytest.approx(clear, abs=1e-3)
        assert row.uav2_intercept_time_mean_s == pytest.approx(g.uav2_intercept_time_s.mean(), abs=1e-3)
    assert (serial_dir / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The extreme runs are listed with folders that flightsim plot can replay.
    listed = [line.split()[-1] for line in rep.text.splitlines() if "longest mission" in line]
    assert listed and all((Path(p) / "summary.json").is_file() for p in listed)
    # Paired comparison of case 2 against case 1, checked against the table.
    c1 = runs[runs.scenario == "paper-case-1"].set_index(["measurement.sigma_m", "replicate"])
    c2 = runs[runs.scenario == "paper-case-2"].set_index(["measurement.sigma_m", "replicate"])
    both = (c1.status == "completed") & (c2.status == "completed")
    diff = (c2.mission_time_s - c1.mission_time_s)[both]
    allrow = rep.pairs[rep.pairs["measurement.sigma_m"] == "all"].iloc[0]
    assert allrow.shorter == (diff < 0).sum() and allrow.pairs_both_completed == len(diff)
    assert allrow.difference_mean_s == pytest.approx(diff.mean(), abs=1e-3)
    first = (serial_dir / "report.csv").read_bytes()
    report(serial_dir, plot=False)
    assert (serial_dir / "report.csv").read_bytes() == first  # the bootstrap is seeded


def test_report_of_a_folder_that_is_not_a_campaign(tmp_path, capsys):
    assert campaign_cli.main(["report", str(tmp_path)]) == 2
    assert "not a campaign folder" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# Bad input: one line, nothing run


BAD = {
    "unknown dotted path": (SMALL.replace("measurement.sigma_m", "planner.k9"), ["sweep[0]", "planner.k9",
                                                                                 "unknown field"]),
    "wrong type": (SMALL.replace('"measurement.sigma_m"\nvalues = [2.0, 10.0]', '"cooperation"\nvalues = [true, "yes"]'),
                   ["sweep[0]", "values[1]", "cooperation", "a boolean"]),
    "invalid expanded scenario": (SMALL.replace("[2.0, 10.0]", "[2.0, -1.0]"),
                                  ["sweep[0] (measurement.sigma_m) values[1] = -1.0", "must be > 0"]),
    "invalid combination": (SMALL.replace('"measurement.sigma_m"\nvalues = [2.0, 10.0]',
                                          '"planner.h_c"\nvalues = [5, 12]\n\n[[sweep]]\npath = "planner.h_p"\n'
                                          'values = [15, 10]'), ["sweep point planner.h_c = 12, planner.h_p = 10",
                                                                 "must be <= h_p"]),
    "empty sweep": (SMALL.replace("[2.0, 10.0]", "[]"), ["sweep[0].values", "empty sweep"]),
    "duplicate axes": (SMALL + '\n[[sweep]]\npath = "measurement.sigma_m"\nvalues = [5.0]\n',
                       ["sweep[1].path", "duplicate axis"]),
    "zero replicates": (SMALL.replace("replicates = 2", "replicates = 0"), ["replicates", "must be >= 1"]),
    "index out of range": (SMALL.replace("measurement.sigma_m", "uav[2].speed_mps"), ["uav[2]", "2 [[uav]]"]),
    "typo at the top": (SMALL.replace("replicates = 2", "replicate = 2"), ["replicate", "unknown field"]),
    "swept seed": (SMALL.replace("measurement.sigma_m", "seed"), ["sweep[0].path", "derived"]),
    "missing base": (SMALL.replace(str(CASE2), "nowhere.toml"), ["scenarios[1]", "file not found"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_campaign_is_one_line_and_nothing_runs(case, tmp_path, capsys):
    text, needles = BAD[case]
    f = write(tmp_path, text)
    out = tmp_path / "out"
    assert campaign_cli.main(["run", str(f), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("flightsim: error: ") and str(f) in err[-1]
    assert sum(line.startswith("flightsim: error:") for line in err) == 1
    for n in needles:
        assert n in err[-1], err[-1]
    assert not out.exists()


def test_unreachable_scheduler_is_an_error_within_30_s(small, tmp_path, capsys):
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert campaign_cli.main(["run", str(small), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert elapsed < 30.0  # validating the campaign comes first, then at most 10 s of connecting
    assert err.startswith("flightsim: error: --scheduler: tcp://127.0.0.1:9: cannot reach a Dask scheduler")
    assert not out.exists()


def test_existing_scheduler_runs_the_campaign_unchanged(tmp_path, capsys):
    from distributed import LocalCluster

    text = SMALL.replace(f', "{CASE2}"', "").replace("values = [2.0, 10.0]", "values = [2.0]") + \
        '\n[[sweep]]\npath = "duration_s"\nvalues = [10.0]\n'
    f = write(tmp_path, text)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        assert campaign_cli.main(["run", str(f), "--out", str(tmp_path / "out"), "--scheduler",
                                  cluster.scheduler_address, "--quiet"]) == 0
        assert campaign_cli.main(["run", str(f), "--out", str(tmp_path / "serial"), "--workers", "0",
                                  "--quiet"]) == 0
    assert "2 runs: 0 completed, 2 timed out" in capsys.readouterr().out
    assert (tmp_path / "out" / "campaign.csv").read_bytes() == (tmp_path / "serial" / "campaign.csv").read_bytes()


def test_timeout_needs_worker_processes(small, tmp_path):
    with pytest.raises(InputError, match="--workers 0"):
        run_campaign(load_campaign(small), tmp_path / "o", workers=0, timeout_s=5.0, progress=False)


def test_cli_register_and_help(capsys):
    parser = argparse.ArgumentParser(prog="flightsim")
    campaign_cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["campaign", "report", "somewhere"])
    assert args.func is campaign_cli._report and args.dir == "somewhere"
    args = parser.parse_args(["campaign", "run", "c.toml", "--out", "o", "--workers", "2", "--resume"])
    assert args.func is campaign_cli._run and args.workers == 2 and args.resume
    for verb in ([], ["run"], ["check"], ["report"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["campaign", *verb, "--help"])
        assert "Example: flightsim campaign" in capsys.readouterr().out.replace("\n", " ").replace("  ", " ")
