"""Study: the paper's two cases over several seeds and measurement noises (robustness of the result).

For each seed and sigma, both cases are flown (the scenario files with only ``seed`` and
``[measurement] sigma_m`` changed) and the mission times, collisions and UAV 2's peak
bank are printed, then whether case 2 (cooperation) was the shorter every time.

    python benchmarks/paper_cases.py [--seeds 6] [--sigma 2 5]
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.resources import data_root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--sigma", type=float, nargs="+", default=[2.0, 5.0])
    args = ap.parse_args()
    shorter, runs, collisions = 0, 0, 0
    times = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        for sigma in args.sigma:
            for seed in range(1, args.seeds + 1):
                res = {}
                for c in (1, 2):
                    text = (data_root() / f"scenarios/paper-case-{c}.toml").read_text()
                    text = re.sub(r"(?m)^seed = \d+", f"seed = {seed}", text)
                    text = re.sub(r"(?m)^sigma_m = \[.*\]", f"sigma_m = [{sigma}, {sigma}, {sigma}]", text)
                    p = Path(tmp) / f"case{c}-{seed}-{sigma}.toml"
                    p.write_text(text)
                    s = Mission(load_scenario(p)).run(Path(tmp) / p.stem, progress=False)
                    res[c] = s
                    collisions += s["collisions"]
                    if s["mission_time_s"] is not None:
                        times[c].append(s["mission_time_s"])
                runs += 1
                t1, t2 = res[1]["mission_time_s"], res[2]["mission_time_s"]
                shorter += int(t1 is not None and t2 is not None and t2 < t1)
                print(f"sigma {sigma:g} m seed {seed}: case 1 {t1} s, case 2 {t2} s, collisions "
                      f"{res[1]['collisions'] + res[2]['collisions']}, UAV 2 peak bank "
                      f"{res[1]['uavs']['uav2']['peak_bank_deg']} / {res[2]['uavs']['uav2']['peak_bank_deg']} deg")
    print(f"{runs} seed/sigma pairs: case 2 shorter in {shorter}; collisions {collisions}; mission time case 1 "
          f"{min(times[1]):.1f}-{max(times[1]):.1f} s, case 2 {min(times[2]):.1f}-{max(times[2]):.1f} s")


if __name__ == "__main__":
    main()
