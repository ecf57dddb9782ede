"""Study: is the predicted spread honest, in straight flight and in turns? (issue 15)

Synthetic truths that are not the database model (:mod:`flightsim.estimation.truthsim`:
first-order and faster / slower second-order heading lags, other speed lags; turns of
20-90 deg every 25-45 samples, half of them with a speed change of 1-4 m/s), 150
samples of 2 s each, seeds 0 .. N-1 per noise level (2, 5, 10 m per axis), tracked
from the first detection by each estimator (``imm``, ``detector``: the shipped EKF,
``ekf``: the paper's). For every estimate after the first 10 samples and for
``tau = 1, 5, 10``, is each horizontal axis of the ``tau``-step position error within
2 sigma (95.4 % for a Gaussian)? Categories, by when the prediction is made:

* **straight**: in straight flight (not within 20 s of a manoeuvre start), the horizon
  may hold a turn the object has not begun; split into *no turn in horizon* and
  *turn in horizon* to show where the misses are;
* **turn**: within 20 s after a manoeuvre starts.

The altitude is constant in these runs and reported apart (``z``), and so is how wide the
spread is where it need not be: the median predicted sigma against the RMS error at tau = 10
with no turn in the horizon (an over-wide sigma enlarges the obstacle in the planner, eq. 29).
Then:

* heading-setpoint error RMS in straight flight (synthetic runs at 5 m, samples more
  than 30 s after any manoeuvre start; and the paper's obstacle, samples 10-40 and
  60-99), and the paper obstacle's switch at k = 40 followed within 5 samples (within
  5 deg at k = 45) over the seeds, at 2 m (the paper's) and 5 m noise;
* a 30 m bias on one of two sensors (5 m noise, ``uav1`` declared the calibrated
  reference): fused RMS position error over the no-bias run's, and with no bias the
  share of runs whose bias estimate is within 3 sigma of 0 on every axis;
* ANEES / ANIS on matched data (the paper's EKF, and the IMM on a truth switching as
  its chain does) against their 95 % chi-square bands.

With ``--holdout`` the coverage and setpoint figures are taken on truths and seeds kept out
of the tuning (:data:`~flightsim.estimation.truthsim.HOLDOUT_MODELS`, seeds from 1000) at
3 and 7 m. The IMM's coverage is also printed by samples since the last turn began (the
first one or two are straight flight to any estimator: the limit of the turn figure).

    nice python benchmarks/estimation_coverage.py [--seeds 100] [--estimators imm,detector,ekf] [--holdout]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flightsim.estimation import paper_case as pc
from flightsim.estimation import truthsim as ts
from flightsim.estimation.bias import BiasConfig, SensorBiasFilter
from flightsim.estimation.consistency import matched_monte_carlo, matched_monte_carlo_imm
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.imm import IMMConfig, mode_motions
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.estimation.track import Track
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]
SIGMAS = (2.0, 5.0, 10.0)
TAUS = (1, 5, 10)
TARGET = (92.0, 98.0)  # 95 +/- 3 %


def coverage_rows(estimator: str, sigma: float, seeds: int, model, truths=ts.TRUTH_MODELS, seed0: int = 0,
                  by_age: dict | None = None) -> tuple[list, list]:
    """Scored predictions (truthsim.score rows), straight-flight heading-setpoint errors [deg] and
    the tau = 10 horizontal errors and predicted sigmas [m] of predictions with no turn in their
    horizon, shape (M, 2) each.

    ``by_age``, if given, collects per ``(samples since the last turn began (1-10), tau)`` whether
    each horizontal axis was inside 2 sigma.
    """
    motion = MotionModel(model, NoiseConfig(measurement_m=sigma))
    rows, sp_err, quiet = [], [], []
    for seed in range(seed0, seed0 + seeds):
        run = ts.synthetic_run(seed, truths[seed % len(truths)], sigma)
        est = ts.track_run(run, motion, h_p=max(TAUS), estimator=estimator, start="first")
        rows += ts.score(run, est, TAUS)
        if by_age is not None:
            for k, e in est.items():
                age = min((k - km for km in run.starts if 0 < k - km <= 10), default=None)
                for tau in TAUS if age is not None and k >= 10 else ():
                    if k + tau < len(run.truth_m):
                        err = run.truth_m[k + tau, :2] - e.prediction.position_m[tau - 1, :2]
                        sd = np.sqrt(np.diag(e.prediction.cov_m2[tau - 1])[:2])
                        by_age.setdefault((age, tau), []).extend(np.abs(err) <= 2.0 * sd)
        for k, e in est.items():
            if k >= 10 and k + 10 < len(run.truth_m) and ts.classify(run, k, 10) == "straight":
                quiet.append((run.truth_m[k + 10, :2] - e.prediction.position_m[9, :2],
                              np.sqrt(np.diag(e.prediction.cov_m2[9])[:2])))
            if k >= 10 and not any(0 < k - km <= 15 for km in run.starts):
                d = e.x_filt[motion.i_r][1] - run.setpoints[k, 1]
                sp_err.append(math.degrees(math.atan2(math.sin(d), math.cos(d))))
    return rows, sp_err, (np.array([q[0] for q in quiet]), np.array([q[1] for q in quiet]))


def pct(rows, cat, tau) -> float:
    sel = {"straight": lambda c: c != "turn", "turn": lambda c: c == "turn",
           "no turn in horizon": lambda c: c == "straight",
           "turn in horizon": lambda c: c == "straight, turn in horizon"}[cat]
    v = [r[2] for r in rows if sel(r[0]) and r[1] == tau]
    return 100.0 * float(np.mean(np.concatenate(v))) if v else math.nan


def paper_obstacle(estimator: str, sigma: float, seeds: int, model) -> tuple[float, float]:
    """(share of runs within 5 deg of the new setpoint at k = 45 [%], straight heading-setpoint RMS [deg])."""
    motion = MotionModel(model, NoiseConfig(measurement_m=sigma))
    at45, sq = [], []
    cov = np.eye(3) * sigma**2
    for seed in range(seeds):
        run = pc.fly_obstacle(seed, 110, sigma_m=sigma)
        tr = Track(motion, "obstacle", estimator=estimator, start="first")
        r = np.array([math.degrees(tr.step(k * pc.TS_S, [Measurement(k * pc.TS_S, run.meas_m[k], cov, "s")], 1)
                                   .x_filt[motion.i_r][1]) for k in range(100)])
        wrap = lambda a: (a + 180.0) % 360.0 - 180.0
        at45.append(abs(wrap(r[pc.SWITCH_K + 5] - pc.HEADING_AFTER_DEG)) < 5.0)
        sq += list(wrap(r[10:41] - pc.HEADING_BEFORE_DEG) ** 2) + list(wrap(r[60:100] - pc.HEADING_AFTER_DEG) ** 2)
    return 100.0 * float(np.mean(at45)), math.sqrt(float(np.mean(sq)))


def bias_study(seeds: int, model, estimator: str = "imm", sigma: float = 5.0) -> dict:
    motion = MotionModel(model, NoiseConfig(measurement_m=sigma))
    bias = np.array([[0.0, 0.0, 0.0], [30.0, -10.0, 5.0]])
    out = {"ratio_ref": [], "ratio_noref": [], "ratio_none": [], "zero_ok": []}

    def rms(run, filt):
        est = ts.track_run(run, motion, h_p=1, estimator=estimator, bias=filt)
        e = np.array([motion.S @ est[k].x_filt - run.truth_m[k] for k in est if k >= 20])
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    ref = BiasConfig(source_sigma_m=(("uav1", 0.0),))
    for seed in range(seeds):
        tm = ts.TRUTH_MODELS[seed % len(ts.TRUTH_MODELS)]
        biased = ts.synthetic_run(seed, tm, sigma, n=100, sensors=2, bias_m=bias)
        clean = ts.synthetic_run(seed, tm, sigma, n=100, sensors=2)
        f0 = SensorBiasFilter(ref)
        base = rms(clean, f0)
        st = f0.state()
        out["zero_ok"].append(bool(np.all(np.abs(st.bias_m["uav2"]) <= 3.0 * st.sigma_m["uav2"])))
        out["ratio_ref"].append(rms(biased, SensorBiasFilter(ref)) / base)
        out["ratio_noref"].append(rms(biased, SensorBiasFilter(BiasConfig())) / base)
        out["ratio_none"].append(rms(biased, None) / rms(clean, None))
    return {k: np.array(v) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100, help="seeded runs per noise level")
    ap.add_argument("--estimators", default="imm,detector,ekf")
    ap.add_argument("--holdout", action="store_true", help="coverage and setpoint only, on the held-out truths")
    args = ap.parse_args()
    model = load_model(ROOT / "identification/obstacle.json", ts_s=2.0)
    estimators = args.estimators.split(",")
    truths, seed0, sigmas = ((ts.HOLDOUT_MODELS, 1000, (3.0, 7.0)) if args.holdout else (ts.TRUTH_MODELS, 0, SIGMAS))
    t0 = time.perf_counter()
    with threadpool_limits(1):
        results, ages = {}, {}
        for est in estimators:
            for sigma in sigmas:
                age = ages.setdefault(sigma, {}) if est == "imm" else None
                results[est, sigma] = coverage_rows(est, sigma, args.seeds, model, truths, seed0, age)
        print(f"2-sigma coverage [%] of the tau-step horizontal position errors, {args.seeds} runs per noise level "
              f"(150 samples, truths {', '.join(t.name for t in truths)}; seeds {seed0}-{seed0 + args.seeds - 1}), "
              f"target {TARGET[0]:g}-{TARGET[1]:g}")
        head = "  ".join(f"tau={t:<2d}" for t in TAUS)
        print(f"{'estimator':9s} {'sigma':>5s} | straight {head} | turn     {head} | no turn in hz  "
              f"{head} | turn in hz     {head} | z all | hdg setpoint RMS, median |err| | no turn in hz, tau=10: "
              "median sigma / RMS error")
        for (est, sigma), (rows, sp, (q_err, q_sd)) in results.items():
            cells = []
            for cat in ("straight", "turn", "no turn in horizon", "turn in horizon"):
                cells.append("  ".join(f"{pct(rows, cat, t):6.1f}" for t in TAUS))
            z = 100.0 * np.mean([r[3] for r in rows])
            rms_sp = math.sqrt(float(np.mean(np.square(sp))))
            print(f"{est:9s} {sigma:5.1f} |          {cells[0]} |          {cells[1]} |                "
                  f"{cells[2]} |                {cells[3]} | {z:5.1f} | {rms_sp:5.2f}, {np.median(np.abs(sp)):4.2f} deg | "
                  f"{np.median(q_sd):5.1f} / {math.sqrt(float(np.mean(q_err**2))):4.1f} m")

        for sigma, age in ages.items():
            print(f"imm {sigma:4.1f} m, within 20 s after a turn began, by samples since it began (1 .. 10): "
                  + "; ".join(f"tau={t}: " + " ".join(f"{100 * np.mean(age[a, t]):.0f}" for a in range(1, 11)
                                                       if (a, t) in age) for t in TAUS))
        if args.holdout:
            summarize(estimators, results, sigmas, t0)
            return

        print("\nThe paper's obstacle (switch -110 -> -70 deg at k = 40), seeds 0 ..", args.seeds - 1)
        for est in estimators:
            for sigma in (2.0, 5.0):
                share, rms_sp = paper_obstacle(est, sigma, args.seeds, model)
                print(f"  {est:9s} sigma {sigma:4.1f} m: setpoint within 5 deg at k = 45 in {share:5.1f} % of runs; "
                      f"straight-flight heading-setpoint RMS {rms_sp:.2f} deg")

        b = bias_study(args.seeds, model)
        print(f"\nSensor bias (IMM, 5 m noise, 2 sensors, [30, -10, 5] m on uav2), {args.seeds} seeds: fused RMS error "
              f"over the no-bias run's: uav1 declared reference: median {np.median(b['ratio_ref']):.2f}, 90th pct "
              f"{np.percentile(b['ratio_ref'], 90):.2f}, <= 1.2 in {100 * np.mean(b['ratio_ref'] <= 1.2):.0f} % of "
              f"seeds; no reference (difference only): median {np.median(b['ratio_noref']):.2f}; no bias estimation: "
              f"median {np.median(b['ratio_none']):.2f}. No bias: estimate within 3 sigma of 0 on every axis in "
              f"{100 * np.mean(b['zero_ok']):.0f} % of seeds")

        r0 = np.array([pc.SPEED_MPS, math.radians(pc.HEADING_BEFORE_DEG), pc.Z_M])
        m = MotionModel(model, NoiseConfig(maneuver_inflation=1.0))
        s = matched_monte_carlo(m, r0).summary()
        print(f"\nMatched data, paper EKF: ANEES {s['anees']:.2f} in [{s['nees_lo']:.2f}, {s['nees_hi']:.2f}], "
              f"ANIS {s['anis']:.2f} in [{s['nis_lo']:.2f}, {s['nis_hi']:.2f}]")
        cfg = IMMConfig()
        s = matched_monte_carlo_imm(mode_motions(MotionModel(model, NoiseConfig()), cfg), cfg.Pi,
                                    np.array(cfg.initial_probabilities), r0,
                                    entry=[(md.entry_speed_mps, md.entry_heading_rad, md.entry_z_m)
                                           for md in cfg.modes], entry_steps=cfg.entry_steps).summary()
        print(f"Matched switching data, IMM: ANEES {s['anees']:.2f} in [{s['nees_lo']:.2f}, {s['nees_hi']:.2f}], "
              f"ANIS {s['anis']:.2f} in [{s['nis_lo']:.2f}, {s['nis_hi']:.2f}]")

    summarize(estimators, results, sigmas, t0)


def summarize(estimators, results, sigmas, t0) -> None:
    for est in estimators:
        cov = {cat: [pct(results[est, s][0], cat, t) for s in sigmas for t in TAUS] for cat in ("straight", "turn")}
        ok = {cat: all(TARGET[0] <= v <= TARGET[1] for v in vals) for cat, vals in cov.items()}
        print(f"{est}: coverage over {'/'.join(f'{s:g}' for s in sigmas)} m and tau 1/5/10: straight {min(cov['straight']):.1f}-"
              f"{max(cov['straight']):.1f} % ({'inside' if ok['straight'] else 'OUTSIDE'} {TARGET[0]:g}-{TARGET[1]:g}), "
              f"turn {min(cov['turn']):.1f}-{max(cov['turn']):.1f} % ({'inside' if ok['turn'] else 'OUTSIDE'}); "
              f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
