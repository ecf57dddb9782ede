"""The wheel works on its own: data inside it, a mission and an example study from an empty folder."""

import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # setuptools builds in-tree: a build/ left from an earlier wheel would carry removed files along.
    shutil.rmtree(ROOT / "build", ignore_errors=True)
    # Offline and quick: the build tools come with the test extras.
    proc = subprocess.run(check=False, args=[sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
                           "-w", str(out), "-q"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (whl,) = out.glob("flightsim-*.whl")
    return whl


def test_the_wheel_carries_aircraft_models_and_scenarios(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for rel in ("aircraft/uav/uav.xml", "aircraft/uav/autopilot.toml", "aircraft/c172p/autopilot.toml",
                "aircraft/systems/flightsim_autopilot.xml", "identification/uav.json", "identification/obstacle.json",
                "identification/plans/uav.toml", "scenarios/paper-case-1.toml", "scenarios/paper-case-2.toml"):
        assert f"flightsim/_data/{rel}" in names, rel
    shipped = {p.relative_to(ROOT).as_posix() for d in ("aircraft", "identification", "scenarios")
               for p in (ROOT / d).rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert {f"flightsim/_data/{s}" for s in shipped} <= names  # every data file, none forgotten
    assert not any(n.endswith((".nbi", ".nbc", ".pyc")) for n in names)  # no caches baked in


def test_an_installed_wheel_runs_the_default_mission_and_an_example_study(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    # The dependencies come from this interpreter; the package itself only from the wheel.
    venv.EnvBuilder(system_site_packages=True, with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True, timeout=300)
    empty = tmp_path / "elsewhere"
    empty.mkdir()
    where = subprocess.run([py, "-c", "import flightsim; print(flightsim.__file__)"], cwd=empty, capture_output=True,
                           text=True, check=True).stdout
    assert str(env_dir) in where  # not the checkout
    exe = env_dir / "bin" / "flightsim"
    run = subprocess.run(check=False, args=[exe, "run", "--out", "r", "--quiet", "--no-plots"], cwd=empty, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "completed" in run.stdout and (empty / "r" / "summary.json").is_file()
    assert subprocess.run(check=False, args=[exe, "init", "study"], cwd=empty, capture_output=True, timeout=60).returncode == 0
    r1 = subprocess.run(check=False, args=[exe, "run", "scenarios/paper-case-1.toml", "--out", "r1", "--quiet", "--no-plots"],
                        cwd=empty / "study", capture_output=True, text=True, timeout=600)
    assert r1.returncode == 0, r1.stderr
    assert "completed" in r1.stdout
    site = next((env_dir / "lib").glob("python3*/site-packages/flightsim"))
    assert not list(site.rglob("*.nbi"))  # numba caches under the user's cache folder, not here
