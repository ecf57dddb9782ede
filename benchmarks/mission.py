"""Cost of the whole mission pipeline: the paper's case 2 against bare JSBSim stepping.

* mission: ``flightsim run scenarios/paper-case-2.toml`` in-process (JSBSim UAVs under
  the autopilot, truth objects, sensing, links, two TCUs with their EKFs and planners,
  contact checks, CSV logging), timed from the first sample to the summary;
* bare: the same airframe without the autopilot, one plain ``FGFDMExec`` per UAV,
  ``run()`` called for the same simulated time at the same rate (as in ``flight.py``).

Prints both wall times, where the mission's time goes (one more run with JSBSim, the TCUs and
inside them their tracks, planner and disturbance observer, the mission manager, the truth objects,
the contact checks, the logging and the sensing timed apart, in CPU seconds: what is left is the
mission loop's own) and last ``mission ratio R`` (issue 13: R <= 3.0 on the way to 2.0).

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

from flight import bare_fdms, check_airborne

from flightsim.estimation.trackpool import TrackPool
from flightsim.flight.vehicle import Vehicle
from flightsim.mission import sensing
from flightsim.mission.comm import Network
from flightsim.mission.planlog import PlanLog
from flightsim.mission.runner import Mission, MissionLog
from flightsim.mission.scenario import load_scenario
from flightsim.mission.truth import TruthObject
from flightsim.planning.mpc import Planner
from flightsim.planning.tcu import TCU
from flightsim.planning.uav_model import MixtureObserver
from flightsim.resources import data_root

#: What the breakdown times apart: (class or module, function, label). A label met inside another
#: (the tracks inside TCU.step and inside the manager) is shown under it; several functions may
#: share a label. What no label covers is the mission loop's own (its states and bookkeeping).
_TIMED = (
    (Vehicle, "advance", "JSBSim stepping (Vehicle.advance)"),
    (Vehicle, "advance_recording", "JSBSim stepping (Vehicle.advance)"),  # a UAV flown ahead, its log states read
    (TCU, "step", "TCU.step (planning, its tracks)"),
    (Mission, "_manage", "mission manager (target tracks)"),
    (TrackPool, "step", "tracks (IMM/EKF, in the pool)"),
    (Planner, "solve", "planner solve"),
    (MixtureObserver, "step", "disturbance observer"),
    (TruthObject, "advance", "truth objects"),
    # A block whose objects fly ahead with its UAVs: their steps, its checks and rows, in one place.
    (Mission, "_fly_block", "block flown ahead (objects, checks, rows)"),
    (Mission, "_contacts", "contacts and broad phase"),
    (Mission, "_uav_contacts", "contacts and broad phase"),
    (Mission, "_near", "contacts and broad phase"),
    (Mission, "_read_states", "state reads (JSBSim, truth objects)"),
    (Mission, "_log_instant", "logging (CSV rows, plan log)"),
    (Mission, "_reached", "logging (CSV rows, plan log)"),
    (MissionLog, "predictions", "logging (CSV rows, plan log)"),
    (MissionLog, "measurements", "logging (CSV rows, plan log)"),
    (PlanLog, "add", "logging (CSV rows, plan log)"),
    (sensing, "detections", "sensing, links, network"),
    (sensing, "links", "sensing, links, network"),
    (Network, "step", "sensing, links, network"),
)


def breakdown(sc) -> tuple[float, dict[tuple[str, ...], float]]:
    """One more run: CPU seconds in total and per label of :data:`_TIMED`, keyed by the path of labels."""
    acc: dict[tuple[str, ...], float] = {}
    stack: list[str] = []
    saved = []

    def timed(owner, name, label):
        f = getattr(owner, name)
        saved.append((owner, name, f))

        @functools.wraps(f)
        def g(*a, **k):
            inner = bool(stack) and stack[-1] == label  # a label inside itself counts once
            if not inner:
                stack.append(label)
            t0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                if not inner:
                    path = tuple(stack)
                    acc[path] = acc.get(path, 0.0) + time.process_time() - t0
                    stack.pop()
        setattr(owner, name, g)

    for owner, name, label in _TIMED:
        timed(owner, name, label)
    try:
        m = Mission(sc)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.process_time()
            m.run(d, progress=False)
            total = time.process_time() - t0
    finally:
        for owner, name, f in reversed(saved):
            setattr(owner, name, f)
    return total, acc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = load_scenario(data_root() / "scenarios/paper-case-2.toml")
    mission_s, bare_s, sim_s = [], [], 0.0
    for _ in range(args.repeat):
        m = Mission(sc)
        # The bare airframes start from the UAVs' own trims, before the mission moves them: made
        # from the flown vehicles, they would start from the end state's controls and angle of
        # attack with the initial position, a state out of trim that spirals into the ground and
        # on to NaN, and the baseline would time a crash instead of a flight.
        fdms = bare_fdms([a.vehicle for a in m.uavs])
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            summary = m.run(d, progress=False)
            mission_s.append(time.perf_counter() - t0)
        sim_s = summary["sim_time_s"]
        n = round(sim_s * sc.fdm_rate_hz)
        t0 = time.perf_counter()
        for f in fdms:
            run = f.run
            for _ in range(n):
                run()
        bare_s.append(time.perf_counter() - t0)
        check_airborne(fdms)
    mb, bb = min(mission_s), min(bare_s)
    print(f"paper-case-2: {summary['status']}, {sim_s:g} s simulated at {sc.fdm_rate_hz:g} Hz, "
          f"{len(sc.uavs)} UAVs, best of {args.repeat}")
    print(f"whole mission     {mb * 1e3:8.1f} ms")
    print(f"bare run() calls  {bb * 1e3:8.1f} ms")
    total, acc = min((breakdown(sc) for _ in range(2)), key=lambda ta: ta[0])  # the less disturbed of two
    print(f"where it goes (CPU, the quicker of two more runs: {total * 1e3:.1f} ms; indented: inside the line above)")
    top = {p[0]: 0.0 for p in acc}
    for p, v in acc.items():
        if len(p) == 1:
            top[p[0]] += v
    for label, v in sorted(top.items(), key=lambda kv: -kv[1]):
        print(f"  {label:38s} {v * 1e3:8.1f} ms  {100 * v / total:4.0f} %")
        for p, w in sorted(acc.items(), key=lambda kv: -kv[1]):
            if len(p) == 2 and p[0] == label:
                print(f"    {p[1]:36s} {w * 1e3:8.1f} ms  {100 * w / total:4.0f} %")
    rest = total - sum(top.values())
    print(f"  {'the mission loop itself':38s} {rest * 1e3:8.1f} ms  {100 * rest / total:4.0f} %")
    print(f"mission ratio {mb / bb:.2f}")


if __name__ == "__main__":
    main()
