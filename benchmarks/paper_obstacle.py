"""Study: the estimator on the paper's obstacle over many seeds (figures for the notes).

* matched-data consistency (60 runs x 60 samples): average NEES and NIS against their
  95 % chi-square bands, with the manoeuvre detector off (the paper's filter) and on;
* the paper's obstacle under model mismatch (:mod:`flightsim.estimation.paper_case`):
  the heading setpoint estimate 5 samples after the switch, and the 2-sigma coverage
  of the 10-step-ahead position errors per axis;
* 5 % of measurements replaced by 20-sigma outliers: how many are rejected, and the
  track's RMS position error against the clean run with the same noise.

    python benchmarks/paper_obstacle.py [--seeds 50]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from flightsim.estimation import paper_case as pc
from flightsim.estimation.consistency import matched_monte_carlo
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    args = ap.parse_args()
    model = load_model(ROOT / "identification/obstacle.json", ts_s=pc.TS_S)
    r0 = np.array([pc.SPEED_MPS, math.radians(pc.HEADING_BEFORE_DEG), pc.Z_M])
    for label, infl in (("detector off", 1.0), ("detector on", NoiseConfig().maneuver_inflation)):
        s = matched_monte_carlo(MotionModel(model, NoiseConfig(maneuver_inflation=infl)), r0).summary()
        print(f"matched data, {label}: ANEES {s['anees']:.2f} in [{s['nees_lo']:.2f}, {s['nees_hi']:.2f}] "
              f"({s['nees_inside']:.0%} of samples inside); ANIS {s['anis']:.2f} in [{s['nis_lo']:.2f}, "
              f"{s['nis_hi']:.2f}] ({s['nis_inside']:.0%} inside)")

    motion = MotionModel(model, NoiseConfig(measurement_m=pc.SIGMA_M))
    at45, first, stay, inside = [], [], [], []
    for seed in range(args.seeds):
        run = pc.fly_obstacle(seed, 110)
        est, _ = pc.track_obstacle(run, motion, n=100)
        err = np.array([abs(math.degrees(est[k].x_filt[motion.i_r][1]) - pc.HEADING_AFTER_DEG)
                        for k in range(pc.SWITCH_K, 100)])
        at45.append(err[5])
        first.append(int(np.argmax(err < 5.0)) if np.any(err < 5.0) else 99)
        stay.append(np.mean(err[5:] < 5.0))
        inside.append(pc.coverage(run, est, 10))
    at45, first = np.array(at45), np.array(first)
    cov = np.concatenate(inside)
    print(f"paper obstacle, {args.seeds} seeds, sigma {pc.SIGMA_M:g} m: heading setpoint error 5 samples after "
          f"the switch: median {np.median(at45):.1f} deg, within 5 deg in {np.mean(at45 < 5):.0%} of runs; samples "
          f"to first within 5 deg: median {np.median(first):.0f}, max {first.max()}; share of samples 45-99 within "
          f"5 deg: {np.mean(stay):.0%}")
    print(f"10-step-ahead 2-sigma coverage: x {cov[:, 0].mean():.1%}, y {cov[:, 1].mean():.1%}, "
          f"z {cov[:, 2].mean():.1%}, all axes {cov.mean():.1%}")

    all_rej, ratio, lost = [], [], []
    for seed in range(args.seeds):
        dirty = pc.fly_obstacle(seed, 110, outliers=0.05)
        clean = pc.fly_obstacle(seed, 110)
        est, tr = pc.track_obstacle(dirty, motion, n=100)
        est_c, _ = pc.track_obstacle(clean, motion, n=100)
        rej = np.array([bool(est[k].report.rejected[0]) if k in est else k * pc.TS_S in tr.discarded
                        for k in range(100)])
        bad = dirty.outlier[:100]
        all_rej.append(bool(np.all(rej[bad])))
        lost.append(int(np.sum(rej & ~bad)))
        common = sorted(set(est) & set(est_c))
        e = [np.linalg.norm(motion.S @ est[k].x_filt - dirty.truth_m[k]) for k in common]
        ec = [np.linalg.norm(motion.S @ est_c[k].x_filt - clean.truth_m[k]) for k in common]
        ratio.append(np.sqrt(np.mean(np.square(e))) / np.sqrt(np.mean(np.square(ec))))
    ratio = np.array(ratio)
    print(f"5 % outliers at 20 sigma, {args.seeds} seeds: every outlier rejected in {np.mean(all_rej):.0%} of runs; "
          f"good measurements lost per run: mean {np.mean(lost):.2f}; RMS error / clean: median {np.median(ratio):.2f}, "
          f"max {ratio.max():.2f}")


if __name__ == "__main__":
    main()
