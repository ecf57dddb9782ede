"""Cost of the whole mission pipeline: the paper's case 2 against bare JSBSim stepping.

* mission: ``flightsim run scenarios/paper-case-2.toml`` in-process (JSBSim UAVs under
  the autopilot, truth objects, sensing, links, two TCUs with their EKFs and planners,
  contact checks, CSV logging), timed from the first sample to the summary;
* bare: the same airframe without the autopilot, one plain ``FGFDMExec`` per UAV,
  ``run()`` called for the same simulated time at the same rate (as in ``flight.py``).

Prints both wall times, where the mission's time goes (one more run with the TCUs, the mission
manager's target tracks and the JSBSim stepping timed apart, in CPU seconds: what JSBSim and the
planner cost is not the mission loop's own) and last ``mission ratio R`` (target R <= 2.0).

    python benchmarks/mission.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/ is not a package: reuse the flight benchmark's bare baseline from beside this file.
sys.path.insert(0, str(Path(__file__).resolve().parent))

from flight import bare_fdms

from flightsim.flight.vehicle import Vehicle
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.planning.tcu import TCU
from flightsim.resources import data_root


def breakdown(sc) -> tuple[float, dict[str, float]]:
    """One more run, CPU seconds in total and in TCU.step, Mission._manage and Vehicle.advance."""
    acc: dict[str, float] = {}
    saved = []

    def timed(cls, name, label):
        f = getattr(cls, name)
        saved.append((cls, name, f))

        @functools.wraps(f)
        def g(*a, **k):
            t0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.process_time() - t0
        setattr(cls, name, g)

    timed(TCU, "step", "TCU.step (planning, its tracks)")
    timed(Mission, "_manage", "mission manager (target tracks)")
    timed(Vehicle, "advance", "JSBSim stepping (Vehicle.advance)")
    try:
        m = Mission(sc)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.process_time()
            m.run(d, progress=False)
            total = time.process_time() - t0
    finally:
        for cls, name, f in saved:
            setattr(cls, name, f)
    return total, acc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = load_scenario(data_root() / "scenarios/paper-case-2.toml")
    mission_s, bare_s, sim_s = [], [], 0.0
    for _ in range(args.repeat):
        m = Mission(sc)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            summary = m.run(d, progress=False)
            mission_s.append(time.perf_counter() - t0)
        sim_s = summary["sim_time_s"]
        fdms = bare_fdms([a.vehicle for a in m.uavs])
        n = round(sim_s * sc.fdm_rate_hz)
        t0 = time.perf_counter()
        for f in fdms:
            run = f.run
            for _ in range(n):
                run()
        bare_s.append(time.perf_counter() - t0)
    mb, bb = min(mission_s), min(bare_s)
    print(f"paper-case-2: {summary['status']}, {sim_s:g} s simulated at {sc.fdm_rate_hz:g} Hz, "
          f"{len(sc.uavs)} UAVs, best of {args.repeat}")
    print(f"whole mission     {mb * 1e3:8.1f} ms")
    print(f"bare run() calls  {bb * 1e3:8.1f} ms")
    total, acc = breakdown(sc)
    print(f"where it goes (CPU, one more run: {total * 1e3:.1f} ms)")
    for k, v in acc.items():
        print(f"  {k:36s} {v * 1e3:8.1f} ms  {100 * v / total:4.0f} %")
    rest = total - sum(acc.values())
    print(f"  {'the mission loop itself':36s} {rest * 1e3:8.1f} ms  {100 * rest / total:4.0f} %")
    print(f"mission ratio {mb / bb:.2f}")


if __name__ == "__main__":
    main()
