"""Run folders cannot be mixed or lost: refusal, overwrite, lock, SIGTERM, killed runs; one CLI error path."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightsim.cli import main
from flightsim.errors import InputError
from flightsim.mission.runfolder import RunFolder

ROOT = Path(__file__).resolve().parents[1]
CASE2 = ROOT / "scenarios" / "paper-case-2.toml"


def _short_case(tmp_path: Path, duration_s: float = 20.0) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(CASE2.read_text().replace("duration_s = 400.0", f"duration_s = {duration_s}"))
    return p


def _error(capsys, argv) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.startswith("flightsim: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_a_run_refuses_a_non_empty_folder_and_overwrite_removes_the_old_run(tmp_path, capsys):
    sc = _short_case(tmp_path, 4.0)
    out = tmp_path / "run"
    assert main(["run", str(sc), "--out", str(out), "--quiet", "--no-plots"]) == 0
    (out / "plan.png").write_bytes(b"old figure")
    (out / "replay.acmi").write_text("old export")
    before = (out / "trajectories.csv").read_bytes()
    err = _error(capsys, ["run", str(sc), "--out", str(out), "--quiet", "--no-plots"])
    assert str(out) in err and "--overwrite" in err
    assert (out / "trajectories.csv").read_bytes() == before  # the refusal touched nothing
    assert main(["run", str(sc), "--out", str(out), "--quiet", "--no-plots", "--overwrite"]) == 0
    assert not (out / "plan.png").exists() and not (out / "replay.acmi").exists()
    assert (out / "trajectories.csv").read_bytes() == before  # same scenario, same seed, same bytes
    assert b"\r\n" not in before


def test_overwrite_never_empties_a_folder_that_is_not_a_run(tmp_path, capsys):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    err = _error(capsys, ["run", str(_short_case(tmp_path, 2.0)), "--out", str(d), "--quiet", "--no-plots",
                          "--overwrite"])
    assert "not a run folder" in err
    assert (d / "thesis.tex").read_text() == "precious"


def test_a_second_run_into_a_locked_folder_fails_at_once(tmp_path):
    out = tmp_path / "run"
    with RunFolder(out):
        # another process, as a user would start it
        t0 = time.perf_counter()
        proc = subprocess.run(check=False, args=[sys.executable, "-m", "flightsim.cli", "run", str(_short_case(tmp_path, 2.0)),
                               "--out", str(out), "--quiet", "--no-plots", "--overwrite"],
                              capture_output=True, text=True, timeout=120)
        assert time.perf_counter() - t0 < 60
    assert proc.returncode == 2
    assert "another flightsim run is writing into this folder" in proc.stderr and "Traceback" not in proc.stderr
    # the lock dies with its holder: the folder is usable again
    with RunFolder(out, overwrite=True):
        pass


def test_two_concurrent_runs_into_one_folder_one_fails_the_other_is_whole(tmp_path):
    # a long run (no target within reach), so that it is surely still writing when the second starts
    sc = tmp_path / "long.toml"
    sc.write_text(CASE2.read_text().replace("duration_s = 400.0", "duration_s = 3000.0")
                  .replace("position_m = [3000.0, -500.0, -400.0]", "position_m = [60000.0, -500.0, -400.0]"))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "flightsim.cli", "run", str(sc), "--out", str(out), "--quiet", "--no-plots"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / "summary.json").exists() and time.time() < deadline:
        time.sleep(0.05)
    second = subprocess.run(check=False, args=cmd + ["--overwrite"], capture_output=True, text=True, timeout=120)
    still_flying = first.poll() is None
    first.send_signal(signal.SIGTERM)
    _, err1 = first.communicate(timeout=120)
    assert still_flying, "the first run ended before the second started: the test proves nothing"
    assert second.returncode == 2 and "another flightsim run is writing into this folder" in second.stderr
    assert first.returncode == 130, err1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted"
    lines = (out / "trajectories.csv").read_text().splitlines()
    assert len(lines) > 100 and len({ln.count(",") for ln in lines}) == 1  # no interleaved rows
    events = (out / "events.csv").read_text().splitlines()
    assert len({ln.count(",") for ln in events}) == 1


def test_sigterm_ends_a_real_run_as_interrupted_with_summary_and_figures(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "flightsim.cli", "run", str(CASE2), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    # wait until it flies (rows after the header), then stop it as a batch system would
    while time.time() < deadline:
        t = out / "trajectories.csv"
        if t.exists() and t.stat().st_size > 20000:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["interrupted_by"] == "SIGTERM"
    assert 0 < s["sim_time_s"] < 187.0
    assert (out / "plan.png").is_file() and (out / "time.png").is_file()
    rows = (out / "trajectories.csv").read_text().splitlines()
    assert all(r.count(",") == rows[0].count(",") for r in rows)


def test_a_killed_run_leaves_a_folder_the_study_tools_read_and_call_incomplete(tmp_path, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "flightsim.cli", "run", str(CASE2), "--out", str(out), "--quiet",
                             "--no-plots"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline:
        t = out / "trajectories.csv"
        if t.exists() and t.stat().st_size > 20000:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert json.loads((out / "summary.json").read_text())["status"] == "running"
    assert main(["compare", str(out)]) == 0
    err = capsys.readouterr().err
    assert "incomplete run" in err and "killed" in err
    assert main(["export", str(out), "--format", "kml"]) == 0
    assert (out / "paths.kml").is_file()


@pytest.mark.parametrize("make, argv, expect", [
    (lambda d: (d / "s.toml").write_bytes(b"name = \"\xff\xfe\"\n"), ["validate", "{d}/s.toml"], "not UTF-8"),
    (lambda d: (d / "sc").mkdir(), ["validate", "{d}/sc"], "is a folder"),
    (lambda d: (d / "sc").mkdir(), ["run", "{d}/sc", "--out", "{d}/r"], "is a folder"),
    (lambda d: (d / "f").write_text("x"), ["run", "{case2}", "--out", "{d}/f", "--quiet"], "not a folder"),
    (lambda d: (d / "f").write_text("x"), ["run", "{case2}", "--out", "{d}/f/sub", "--quiet"], "{d}/f/sub"),
    (lambda d: (d / "f").write_text("x"), ["steptest", "{plan}", "--out", "{d}/f/x.csv"], "cannot create its folder"),
    (lambda d: None, ["steptest", "{plan}", "--out", "{d}"], "names a folder"),
    (lambda d: None, ["track", "{d}/m.csv", "--model", "{obst}", "--out", "{d}/nope/p.csv"], "{d}/m.csv: file not found"),
    (lambda d: None, ["plot", "{d}"], "not a run folder"),
    (lambda d: None, ["identify", "{d}/a.csv", "--out", "{d}/m.json", "--ts-s", "0"], "--ts-s: the TCU period must be > 0"),
    (lambda d: None, ["init", "{d}"], "not an empty folder"),
])
def test_file_problems_are_one_line_errors_naming_the_path(tmp_path, capsys, make, argv, expect):
    (tmp_path / "keep").write_text("so the folder is not empty")
    make(tmp_path)
    fmt = {"d": tmp_path, "case2": CASE2, "plan": ROOT / "identification/plans/uav-steptest.toml",
           "obst": ROOT / "identification/obstacle.json"}
    err = _error(capsys, [a.format(**fmt) for a in argv])
    assert expect.format(**fmt) in err


def test_init_copies_a_study_whose_scenarios_run_from_it(tmp_path, monkeypatch, capsys):
    study = tmp_path / "study"
    assert main(["init", str(study)]) == 0
    assert (study / "scenarios/paper-case-1.toml").is_file() and (study / "identification/plans/uav.toml").is_file()
    monkeypatch.chdir(study)
    assert main(["validate", "scenarios/paper-case-1.toml"]) == 0
    assert "ok" in capsys.readouterr().out


def test_version_and_every_subcommand_explains_itself(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("flightsim 0.")
    for cmd in ("steptest", "identify", "track", "run", "plot", "compare", "export", "validate", "init"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        out = capsys.readouterr().out
        assert "examples:" in out and "%%" not in out, cmd
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    for f in ("trajectories.csv", "events.csv", "predictions.csv", "measurements.csv", "summary.json",
              "--overwrite", "SIGTERM"):
        assert f in out


def test_runfolder_refuses_a_file_as_folder(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        RunFolder(f).__enter__()


def test_the_readme_walkthrough_writes_only_under_runs():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Walkthrough", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    cmds = [ln for ln in block.replace("\\\n", " ").splitlines() if ln.startswith("flightsim ")]
    assert len(cmds) >= 8
    for c in cmds:
        words = c.split()
        for opt in ("--out", "--csv", "--plot", "--data-dir"):
            if opt in words:
                assert words[words.index(opt) + 1].startswith("runs/"), c
        if words[1] == "export":  # writes beside the run
            assert words[2].startswith("runs/"), c


def test_command_line_data_files_are_found_in_the_package_from_any_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--out", "r", "--quiet", "--no-plots"]) == 0
    assert main(["track", "r/measurements.csv", "--model", "identification/obstacle.json", "--object", "obstacle",
                 "--out", "t/obstacle.csv"]) == 0
    rows = (tmp_path / "t/obstacle.csv").read_bytes()
    assert b"\r" not in rows and rows.startswith(b"object_id,t_s,tau,")


def test_a_name_too_long_for_the_file_system_is_a_one_line_error(tmp_path, capsys):
    from flightsim.resources import find_file

    assert find_file("a" * 300) is None
    c = tmp_path / "c.toml"
    c.write_text(f'name = "c"\nseed = 1\nreplicates = 1\nscenarios = ["{"a" * 300}.toml"]\n'
                 '[[sweep]]\npath = "cooperation"\nvalues = [true]\n')
    assert main(["campaign", "check", str(c)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"flightsim: error: {c}") and "Traceback" not in err


def test_hand_formatted_trajectory_rows_are_what_the_csv_writer_writes(tmp_path):
    # trajectories.csv is formatted by hand (one write per log instant) with the id and kind cells
    # quoted once by the CSV module: ids that need quoting must come out as the writer would write them.
    import csv
    import io

    from test_mission import BASE

    from flightsim.mission.runner import Mission
    from flightsim.mission.scenario import load_scenario

    text = BASE.format(duration=4.0, target_x=900.0, obstacle="", planner="")
    text = text.replace('id = "uav1"', 'id = "uav,1"').replace('id = "target"', 'id = "the \\"target\\""')
    p = tmp_path / "quoted.toml"
    p.write_text(text)
    Mission(load_scenario(p)).run(tmp_path / "run", progress=False)
    raw = (tmp_path / "run" / "trajectories.csv").read_text(encoding="utf-8")
    rows = list(csv.reader(io.StringIO(raw, newline="")))
    assert {r[1] for r in rows[1:]} == {"uav,1", 'the "target"'}
    again = io.StringIO()
    csv.writer(again, lineterminator="\n").writerows(rows)
    assert again.getvalue() == raw
