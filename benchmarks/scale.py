"""Cost of a mission as the fleet grows: N UAVs among M moving obstacles.

Each fleet is generated: N UAVs spread over a 4 km start line heading north to one target
5 km away, M moving obstacles on a jittered grid across their way, each of a random shape
(spheres, prolate and oblate ellipsoids of 40-90 m semi-axes) and orientation, moving at
8-16 m/s across the UAVs' path (half of them turning once), 120 s simulated, cooperation
on, 2 m noise. Reported per (N, M): milliseconds of mission-loop wall time per
UAV-simulated-second (``Mission.run`` only; building the FDMs is start-up, and an untimed flight
first loads the compiled kernels; a fleet flown in under 5 s is flown up to 5 times and the
quickest taken), collisions with obstacles, and planner fallbacks.

Then the shape ratio: one fleet flown with its rotated ellipsoids and again with spheres of the
same volumes, three such pairs in turn, the median ratio printed. Then the scale ratio's two
ends, the smallest and the largest (N, M), flown in turn twice more, so that each end has three
timings (the grid's and these) and each pair of them shares the machine's state of the moment:
R is the median of the three pairs' ratios (on this 2-core VM single pairs gave 1.28-1.61 on
the same code). Last line: ``scale ratio R collisions C`` with R the cost per UAV-sim-second at
the largest (N, M) over that at the smallest, and C the total of obstacle collisions over every
flight (the same seed flies the same mission, so the repeats only confirm the grid's).

    python benchmarks/scale.py                       # N in 2 8 32 64, M in 1 16 64
    python benchmarks/scale.py --n 2 8 --m 1 16 --duration-s 60 --seed 3
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.resources import data_root

HEADER = """name = "fleet-{n}x{m}"
seed = {seed}
duration_s = {duration}
ts_s = 2.0
fdm_rate_hz = 120
cooperation = true

[planner]
speed_min_mps = 19.0
speed_max_mps = 24.0

[measurement]
sigma_m = [2.0, 2.0, 2.0]

[[target]]
id = "target"
model = "identification/target.json"
truth = "identification/target-truth.json"
position_m = [5000.0, 0.0, -400.0]
radii_m = [50.0, 50.0, 50.0]
[[target.setpoint]]
t_s = 0.0
speed_mps = 5.0
heading_deg = 90.0
z_m = -400.0
"""

UAV = """
[[uav]]
id = "uav{i:02d}"
aircraft = "uav"
model = "identification/uav.json"
position_m = [{x:.1f}, {y:.1f}, {z:.1f}]
heading_deg = {hdg:.2f}
speed_mps = 22.0
safety_radii_m = [10.0, 10.0, 10.0]
sensor_radii_m = [550.0, 550.0, 550.0]
comm_radii_m = [1500.0, 1500.0, 1500.0]
"""

OBSTACLE = """
[[obstacle]]
id = "obs{j:02d}"
model = "identification/obstacle.json"
truth = "identification/obstacle-truth.json"
position_m = [{x:.1f}, {y:.1f}, -400.0]
radii_m = [{a:.1f}, {b:.1f}, {c:.1f}]
orientation_deg = [{roll:.1f}, {pitch:.1f}, {yaw:.1f}]
[[obstacle.setpoint]]
t_s = 0.0
speed_mps = {v:.2f}
heading_deg = {hdg:.1f}
z_m = -400.0
"""

TURN = """[[obstacle.setpoint]]
t_s = {t:.1f}
speed_mps = {v:.2f}
heading_deg = {hdg:.1f}
z_m = -400.0
"""


def fleet_scenario(n_uav: int, n_obs: int, seed: int = 1, duration_s: float = 120.0, spheres: bool = False) -> str:
    """TOML text of one generated fleet (see the module docstring); ``spheres``: every obstacle a
    sphere of the same volume as its ellipsoid (for the shape-cost comparison)."""
    rng = np.random.default_rng(seed)
    parts = [HEADER.format(n=n_uav, m=n_obs, seed=seed, duration=duration_s)]
    ys = np.linspace(-2000.0, 2000.0, n_uav) if n_uav > 1 else np.zeros(1)
    for i, y in enumerate(ys):
        # a staggered line: neighbours 60+ m apart even at 64 UAVs, each heading at the target
        x = -150.0 * (i % 2)
        parts.append(UAV.format(i=i + 1, x=x, y=y, z=-400.0 - 20.0 * (i % 3), hdg=math.degrees(math.atan2(-y, 5000 - x))))
    if n_obs:
        cols = max(1, round(math.sqrt(n_obs)))
        rows = math.ceil(n_obs / cols)
        for j in range(n_obs):
            r, c = divmod(j, cols)
            x = 1200.0 + 2600.0 * (r + 0.5) / rows + rng.uniform(-60, 60)
            y = -2600.0 + 5200.0 * (c + 0.5) / cols + rng.uniform(-60, 60)
            kind = rng.integers(3)
            a = rng.uniform(40.0, 90.0)
            axes = [a, a, a] if kind == 0 else ([a, 0.55 * a, 0.55 * a] if kind == 1 else [a, a, 0.45 * a])
            if spheres:
                axes = [float(np.prod(axes)) ** (1.0 / 3.0)] * 3
            hdg = 90.0 if (r + c) % 2 == 0 else -90.0
            hdg += rng.uniform(-25.0, 25.0)
            v = rng.uniform(8.0, 16.0)
            parts.append(OBSTACLE.format(j=j + 1, x=x, y=y, a=axes[0], b=axes[1], c=axes[2],
                                         roll=rng.uniform(-30, 30), pitch=rng.uniform(-30, 30),
                                         yaw=rng.uniform(-180, 180), v=v, hdg=hdg))
            if j % 2:
                parts.append(TURN.format(t=rng.uniform(20.0, 80.0), v=v, hdg=hdg + rng.choice([-60.0, 60.0])))
    return "".join(parts)


def measure(n_uav: int, n_obs: int, seed: int, duration_s: float, spheres: bool = False) -> dict:
    """Build and fly one fleet; the loop's cost per UAV-simulated-second and what happened."""
    text = fleet_scenario(n_uav, n_obs, seed, duration_s, spheres)
    src = data_root() / "scenarios" / f"fleet-{n_uav}x{n_obs}.toml"  # a name; relative models resolve from here
    sc = load_scenario(src, text)
    m = Mission(sc)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = m.run(Path(d) / "run", progress=False)
        wall = time.perf_counter() - t0
    ms = 1e3 * wall / (n_uav * s["sim_time_s"])
    return {"ms": ms, "collisions": s["collisions"], "uav_collisions": s.get("uav_collisions", 0),
            "fallbacks": s["planner"]["fallbacks"], "p95": s["planner"]["solve_ms_p95"], "status": s["status"],
            "wall_s": wall}


def timed(n_uav: int, n_obs: int, seed: int, duration_s: float) -> dict:
    """:func:`measure` of one fleet, the quickest of several flights where one flight is quick.

    A fleet flown in under a second is timed at the whim of the machine: the quick ones are
    flown again (until 5 s of flight or 5 runs) and the quickest taken. That can only lower the
    small fleets' cost, the ratio's denominator: R errs on the high side.
    """
    runs = [measure(n_uav, n_obs, seed, duration_s)]
    while len(runs) < 5 and sum(r["wall_s"] for r in runs) < 5.0:
        runs.append(measure(n_uav, n_obs, seed, duration_s))
    return min(runs, key=lambda r: r["ms"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2, 8, 32, 64])
    ap.add_argument("--m", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration-s", type=float, default=120.0)
    ap.add_argument("--shape-case", type=int, nargs=2, default=[8, 16], metavar=("N", "M"),
                    help="fleet flown twice, with ellipsoids and with equal-volume spheres")
    args = ap.parse_args()
    # One untimed flight first: the process loads its compiled kernels (numba's cache) on their
    # first calls, ~0.1 s once, which would otherwise be charged to the first, smallest fleet's
    # per-UAV-second cost and so to the ratio's denominator.
    measure(min(args.n), min(args.m), args.seed, min(args.duration_s, 20.0))
    res = {}
    print(f"{'N':>3} {'M':>3}  {'ms/UAV-s':>9}  {'coll':>4}  {'uav-coll':>8}  {'fallbk':>6}  {'p95 ms':>7}  wall s")
    for n in args.n:
        for m in args.m:
            r = res[n, m] = timed(n, m, args.seed, args.duration_s)
            print(f"{n:3d} {m:3d}  {r['ms']:9.2f}  {r['collisions']:4d}  {r['uav_collisions']:8d}  {r['fallbacks']:6d}  "
                  f"{r['p95']:7.2f}  {r['wall_s']:.1f}", flush=True)
    # The same fleet with every obstacle an equal-volume sphere: what exact ellipsoid tests cost.
    # Three pairs flown in turn, the median ratio: one pair on this machine swung 1.07-1.41.
    n_s, m_s = args.shape_case
    pairs = []
    for _ in range(3):
        ell = measure(n_s, m_s, args.seed, args.duration_s)
        sph = measure(n_s, m_s, args.seed, args.duration_s, spheres=True)
        pairs.append((ell["ms"] / sph["ms"], ell["ms"], sph["ms"]))
    ratio, e_ms, s_ms = sorted(pairs)[1]
    print(f"shape ratio {ratio:.2f} (median of 3 pairs, {min(p[0] for p in pairs):.2f}-{max(p[0] for p in pairs):.2f}; "
          f"rotated ellipsoids {e_ms:.2f} ms vs equal-volume spheres {s_ms:.2f} ms per UAV-s at N = {n_s}, M = {m_s})")
    lo, hi = (min(args.n), min(args.m)), (max(args.n), max(args.m))
    ends = [(res[lo], res[hi])]
    for _ in range(2):
        ends.append((timed(*lo, args.seed, args.duration_s), timed(*hi, args.seed, args.duration_s)))
    ratios = sorted(b["ms"] / a["ms"] for a, b in ends)
    print(f"ends: {lo[0]}x{lo[1]} " + ", ".join(f"{a['ms']:.2f}" for a, _ in ends) + f" ms, {hi[0]}x{hi[1]} "
          + ", ".join(f"{b['ms']:.2f}" for _, b in ends) + " ms per UAV-s; pair ratios "
          + ", ".join(f"{x:.2f}" for x in ratios))
    c = sum(r["collisions"] for r in res.values()) + sum(a["collisions"] + b["collisions"] for a, b in ends[1:])
    print(f"scale ratio {ratios[1]:.2f} collisions {c}")


if __name__ == "__main__":
    main()
