"""Track divergence after gate reopenings: the former x25 inflation against the default (x4).

The single EKF with the manoeuvre detector (``estimator="detector"``), whose reopening multiplies
the setpoint covariance by ``reopen_inflation``; the IMM (the Track default) widens additively
(:meth:`flightsim.estimation.imm.ObjectIMM.update`) and is measured in the last line too.

Over the synthetic truths of :mod:`flightsim.estimation.truthsim` (3 models unlike the database
model) x noise 2, 5, 10 m x 40 seeds: a run diverges when its tau = 1 error exceeds 200 m or its
speed estimate goes negative. Last line: ``reopen divergence old D1/N new D2/N``.

    python benchmarks/reopen_divergence.py
"""

import numpy as np

from flightsim.estimation import truthsim as ts
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.identification.model import load_model
from flightsim.resources import data_root

m = load_model(data_root() / "identification/obstacle.json", ts_s=2.0)
totals: dict = {}
for truth in ts.TRUTH_MODELS:
    for sigma in (2.0, 5.0, 10.0):
        out = []
        for infl in (25.0, 4.0):
            motion = MotionModel(m, NoiseConfig(measurement_m=sigma, reopen_inflation=infl))
            bad = 0; e1 = []
            for seed in range(100, 140):
                run = ts.synthetic_run(seed, truth, sigma)
                est = ts.track_run(run, motion, estimator="detector")
                errs = [float(np.linalg.norm(est[k].prediction.position_m[0] - run.truth_m[k+1])) for k in est if k+1 < len(run.truth_m)]
                spd = min(float(est[k].x_filt[motion.i_s]) for k in est)
                if max(errs) > 200 or spd < 0: bad += 1
                e1.append(np.sqrt(np.mean(np.square(errs))))
            out.append(f"infl {infl:g}: diverged {bad}/40, median tau1 RMS {np.median(e1):.1f} m")
            totals[infl] = totals.get(infl, 0) + bad
        print(f"{truth.name:18s} sigma {sigma:4.1f}: " + " | ".join(out))
n = 40 * 3 * len(ts.TRUTH_MODELS)
imm_bad = 0
for truth in ts.TRUTH_MODELS:
    for sigma in (2.0, 5.0, 10.0):
        motion = MotionModel(m, NoiseConfig(measurement_m=sigma))
        for seed in range(100, 140):
            run = ts.synthetic_run(seed, truth, sigma)
            est = ts.track_run(run, motion)
            errs = [float(np.linalg.norm(est[k].prediction.position_m[0] - run.truth_m[k+1])) for k in est if k+1 < len(run.truth_m)]
            imm_bad += max(errs) > 200 or min(float(est[k].x_filt[motion.i_s]) for k in est) < 0
print(f"reopen divergence old {totals[25.0]}/{n} new {totals[4.0]}/{n}; default Track (IMM) {imm_bad}/{n}")
