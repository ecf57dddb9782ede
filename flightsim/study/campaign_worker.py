"""One campaign run, isolated in its own process: the Dask task and the mission process behind it.

Why a process per worker behind each Dask task, and not the mission in the Dask worker itself:
a run must be stoppable when it hangs (``--timeout-s``) and must not take its worker down
when JSBSim aborts the process. A Python thread cannot be killed, and a Dask worker that
dies has its task retried on the other workers (so one aborting run would kill them in
turn) before the scheduler gives up. So each Dask task hands its run to a **mission
process** (``python -m flightsim.study.campaign_worker``) over a pipe and waits for the
reply with a deadline: on a timeout it kills the process, on an abort it sees the pipe
close and reads the exit code; either way it records the run as failed with the reason and
the next task starts a fresh process. A mission process that finishes normally is kept for
the next run of that worker, so the imports (about 1.5 s) are paid once per worker, not per
run. The mission process runs each mission in its main thread (signal handlers work there)
with single-threaded BLAS.

Test-only fault hook: ``FLIGHTSIM_TEST_FAULT="raise:r0001,hang:r0002,exit:r0003"`` makes
those runs raise, hang forever or ``os._exit(3)`` just before flying. It is read only by
:func:`execute` and exists so that the tests can prove the fault isolation; it is not a
user feature.
"""

from __future__ import annotations

import inspect
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

FAULT_ENV = "FLIGHTSIM_TEST_FAULT"
READY_TIMEOUT_S = 300.0  # a mission process's start-up (imports) on a loaded machine
#: Single-threaded BLAS in every mission process: the planner's and the EKF's matrices are tiny,
#: and multithreaded BLAS in two processes on two cores makes parallel runs much slower.
BLAS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
MARKER = "campaign-run.json"


def _fault(run_id: str) -> None:
    """The test-only fault hook (see the module docstring)."""
    spec = os.environ.get(FAULT_ENV, "")
    for item in filter(None, (s.strip() for s in spec.split(","))):
        kind, _, target = item.partition(":")
        if target != run_id:
            continue
        if kind == "raise":
            raise RuntimeError(f"test fault in {run_id}")
        if kind == "hang":
            while True:
                time.sleep(3600)
        if kind == "exit":
            os._exit(3)


def fly(sc, out_dir: Path) -> dict:
    """The one call into the mission runner (its keywords are changing: ``overwrite`` once it exists)."""
    from flightsim.mission.runner import Mission

    kw = {"progress": False}
    if "overwrite" in inspect.signature(Mission.run).parameters:
        kw["overwrite"] = True
    return Mission(sc).run(out_dir, **kw)


def execute(task: dict) -> dict:
    """Fly one run (in a mission process, or in-process with ``--workers 0``); exceptions are the caller's."""
    from flightsim.mission.scenario import load_scenario

    _fault(task["run_id"])
    sc = load_scenario(task["base_path"], task["text"])
    out = Path(task["out_dir"])
    summary = fly(sc, out)
    if task.get("plots") and summary["status"] != "failed":
        from flightsim.study.mission_plots import plot_run

        plot_run(out)
    reason = "the mission ended failed (see its events.csv)" if summary["status"] == "failed" else ""
    return {"status": summary["status"], "reason": reason, "summary": summary}


def _failure(exc: BaseException, out: Path) -> dict:
    # The whole traceback goes beside the run; the table gets its last line.
    try:
        (out / "campaign-error.txt").write_text("".join(traceback.format_exception(exc)))
    except OSError:
        pass
    return {"status": "failed", "reason": f"{type(exc).__name__}: {exc}".replace("\n", " ")[:300]}


# ---------------------------------------------------------------------------------------------
# The mission process and its pool (one per Dask worker thread)


class MissionProcess:
    """A ``python -m flightsim.study.campaign_worker`` child speaking one JSON line per run each way."""

    def __init__(self) -> None:
        env = dict(os.environ, **BLAS_ENV)
        self.proc = subprocess.Popen([sys.executable, "-m", "flightsim.study.campaign_worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
        self._buf = b""
        ready = self._read_line(READY_TIMEOUT_S)
        if ready is None or json.loads(ready).get("ready") is not True:
            self.kill()
            raise RuntimeError(f"the mission process did not start ({self._death()})")

    def _read_line(self, timeout_s: float | None) -> bytes | None:
        """One reply line; None if the process closed its pipe (it died); TimeoutError past the deadline."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buf:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            r, _, _ = select.select([fd], [], [], wait)
            if not r:
                raise TimeoutError
            chunk = os.read(fd, 65536)
            if not chunk:
                return None
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line

    def _death(self) -> str:
        try:
            code = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            return "no reply and still running"
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exit code {code}"

    def call(self, task: dict, timeout_s: float | None) -> dict:
        self.proc.stdin.write((json.dumps(task) + "\n").encode())
        self.proc.stdin.flush()
        try:
            line = self._read_line(timeout_s)
        except TimeoutError:
            self.kill()
            return {"status": "failed", "reason": f"timed out after {timeout_s:g} s (wall clock); run killed"}
        if line is None:
            return {"status": "failed", "reason": f"the run's process died ({self._death()})"}
        return json.loads(line)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


_idle: list[MissionProcess] = []
_lock = threading.Lock()


def _take() -> MissionProcess:
    with _lock:
        while _idle:
            p = _idle.pop()
            if p.alive():
                return p
    return MissionProcess()


def _give_back(p: MissionProcess) -> None:
    if p.alive():
        with _lock:
            _idle.append(p)


def warm() -> int:
    """Start this worker's mission process ahead of the runs (the benchmark times runs, not imports)."""
    p = _take()
    _give_back(p)
    return os.getpid()


def run_task(task: dict, timeout_s: float | None, isolate: bool) -> dict:
    """The campaign's task: fly one run into its folder and record the outcome there.

    Parameters
    ----------
    task : dict
        run_id, text (the expanded scenario), base_path, sha256, out_dir, plots.
    timeout_s : float, optional
        Wall-clock limit of the run (only with ``isolate``).
    isolate : bool
        Run in a mission process (Dask workers) rather than in this process (``--workers 0``).

    Returns
    -------
    dict
        status, reason, summary (None if the run produced none), task_wall_s.
    """
    out = Path(task["out_dir"])
    if out.exists():
        shutil.rmtree(out)  # a rerun leaves nothing of an earlier attempt behind
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    if isolate:
        p = _take()
        res = p.call(task, timeout_s)
        _give_back(p)
    else:
        try:
            res = execute(task)
        except Exception as exc:  # noqa: BLE001 - fault isolation: any failure of a run is recorded, not raised
            res = _failure(exc, out)
    res["task_wall_s"] = round(time.perf_counter() - t0, 3)
    marker = {"run_id": task["run_id"], "scenario_sha256": task["sha256"], "status": res["status"],
              "reason": res.get("reason", ""), "task_wall_s": res["task_wall_s"]}
    (out / MARKER).write_text(json.dumps(marker, indent=2) + "\n")  # written last: its presence means finished
    return res


def warm_up() -> None:
    """Fly a 4 s paper-case mission into a throw-away folder: JSBSim's aircraft vetted and loaded,
    the compiled kernels read from their cache, the models cached. Every process pays this once
    at its first mission anyway; a mission process pays it before it says it is ready, so that
    no run's wall time (or ``--timeout-s``) includes it."""
    import tempfile

    from flightsim.mission.scenario import load_scenario
    from flightsim.resources import default_scenario

    path = default_scenario()
    text = path.read_text(encoding="utf-8").replace("duration_s = 400.0", "duration_s = 4.0")
    with tempfile.TemporaryDirectory(prefix="flightsim-warm-") as d:
        fly(load_scenario(path, text), Path(d) / "run")


def _serve() -> None:
    """The mission process: read one task per line on stdin, answer one result per line."""
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    # Anything else written to stdout (JSBSim's C++ messages, stray prints) must not corrupt the pipe.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    sys.stdout = sys.stderr
    try:
        warm_up()
    except Exception:  # noqa: BLE001, S110 - only a head start: a real problem shows in the first run's own record
        pass
    proto.write(json.dumps({"ready": True}) + "\n")
    for line in sys.stdin:
        task = json.loads(line)
        try:
            res = execute(task)
        except Exception as exc:  # noqa: BLE001 - fault isolation: any failure of a run is recorded, not raised
            res = _failure(exc, Path(task["out_dir"]))
        proto.write(json.dumps(res) + "\n")


if __name__ == "__main__":
    _serve()
