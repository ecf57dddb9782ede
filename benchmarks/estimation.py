"""Cost of the estimator: one EKF update plus an h_p = 20 prediction with its variance, per object.

Prints, per model (obstacle: 12 states, uav: 13, c172p: 15), the time of

* ``update``: gate + the EKF update (Joseph form; filterpy's algebra, done in-house by
  :class:`flightsim.estimation.ekf._EKFCore`) for one position measurement, its mode
  log-likelihood, and the ``predict`` to ``x(k+1|k)``;
* ``prediction``: eqs. (17) and (20) over ``h_p = 20`` (the compiled recursion,
  :func:`~flightsim.estimation.prediction.predict_trajectory`);
* ``numpy recursion``: the same in numpy (:func:`~flightsim.estimation.prediction.predict_trajectory_reference`);
* ``eq20 literal``: the printed sum of products, for comparison;

and, as the in-run baseline for the EKF's bookkeeping, the bare update written directly
in numpy (Joseph form, no gate, no likelihood), so ``EKF/bare numpy`` says what the
gate, the likelihood and the manoeuvre detector cost on top of the algebra.

Then the IMM (:mod:`flightsim.estimation.imm`, default two modes): gate on the
mixture, one update per mode, mixing (with the entry jump), one predict per mode, and the
``h_p = 20`` prediction on the mixed state with the propagated mode probabilities and the
second recursion of the setpoint changes still to come (:func:`~flightsim.estimation.imm.hazard_scale`);
the last line
is the IMM's time per object over the single EKF's (update + predict + prediction).
BLAS is limited to one thread, as in a mission run. Each model is run once before it is
timed, so that loading (or, on a fresh clone, compiling) the numba kernels is not counted.

    python benchmarks/estimation.py [--repeat 2000]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flightsim.estimation.ekf import Measurement, ObjectEKF
from flightsim.estimation.imm import IMMConfig, ObjectIMM
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import predict_trajectory, predict_trajectory_reference, variance_eq20
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def _numpy_update(x, P, z, R, C):
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T
    x = x + K @ (z - C @ x)
    IKH = np.eye(len(x)) - K @ C
    return x, IKH @ P @ IKH.T + K @ R @ K.T


def bench(name: str, repeat: int) -> tuple[float, float]:
    """Print one model's line; return the EKF's and the IMM's time per object and sample [s]."""
    m = MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=2.0))
    r = np.array([20.0, math.radians(30.0), -400.0])
    x0 = m.state(r, r, np.zeros(2))
    P0 = np.eye(m.n)
    R = np.eye(3) * 4.0
    rng = np.random.default_rng(0)
    zs = [m.S @ x0 + rng.standard_normal(3) for _ in range(repeat)]
    # warm-up: the kernels' first calls load them from numba's cache (or compile them)
    warm = ObjectIMM.from_config(m, IMMConfig(), x0, P0)
    warm.update([Measurement(0.0, zs[0], R)])
    warm.predict()
    warm.predict_horizon(20)
    ekf = ObjectEKF(m, x0, P0)

    t = time.perf_counter()
    for k, z in enumerate(zs):
        ekf.update([Measurement(k * 2.0, z, R)])
        ekf.predict()
    t_upd = (time.perf_counter() - t) / repeat

    t = time.perf_counter()
    for _ in range(repeat):
        predict_trajectory(m, ekf.x_prior, ekf.P_prior, 20)
    t_pred = (time.perf_counter() - t) / repeat

    n_ref = max(1, repeat // 5)
    t = time.perf_counter()
    for _ in range(n_ref):
        predict_trajectory_reference(m, ekf.x_prior, ekf.P_prior, 20)
    t_ref = (time.perf_counter() - t) / n_ref

    n_lit = max(1, repeat // 20)
    t = time.perf_counter()
    for _ in range(n_lit):
        variance_eq20(m, ekf.x_prior, ekf.P_prior, 20)
    t_lit = (time.perf_counter() - t) / n_lit

    x, P = x0.copy(), P0.copy()
    t = time.perf_counter()
    for z in zs:
        x, P = _numpy_update(x, P, z, R, m.C)
        A = m.jacobian(x)
        x, P = m.f(x), A @ P @ A.T + m.W_l
    t_np = (time.perf_counter() - t) / repeat

    print(f"{name:9s} n={m.n:2d}  update+predict {t_upd * 1e6:7.1f} us  prediction h_p=20 {t_pred * 1e6:7.1f} us  "
          f"total {(t_upd + t_pred) * 1e6:7.1f} us  | numpy recursion {t_ref * 1e6:6.1f} us  "
          f"eq20 literal {t_lit * 1e6:8.1f} us  | bare numpy update+predict {t_np * 1e6:6.1f} us, "
          f"EKF/bare numpy {t_upd / t_np:.2f}")

    imm = ObjectIMM.from_config(m, IMMConfig(), x0, P0)
    t = time.perf_counter()
    for k, z in enumerate(zs):
        imm.update([Measurement(k * 2.0, z, R)])
        imm.predict()
    t_imm_upd = (time.perf_counter() - t) / repeat
    t = time.perf_counter()
    for _ in range(repeat):
        imm.predict_horizon(20)
    t_imm_pred = (time.perf_counter() - t) / repeat
    t_ekf, t_imm = t_upd + t_pred, t_imm_upd + t_imm_pred
    print(f"{'':9s} IMM ({len(imm.modes)} modes) update+predict {t_imm_upd * 1e6:7.1f} us  prediction h_p=20 "
          f"{t_imm_pred * 1e6:7.1f} us  total {t_imm * 1e6:7.1f} us  = {t_imm / t_ekf:.2f}x the EKF")
    return t_ekf, t_imm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    with threadpool_limits(1):
        times = [bench(name, args.repeat) for name in ("obstacle", "uav", "c172p")]
    ratios = [b / a for a, b in times]
    print(f"IMM update + h_p = 20 prediction per object: {min(ratios):.2f}-{max(ratios):.2f}x the single EKF's "
          f"(obstacle, uav, c172p; limit 3x)")


if __name__ == "__main__":
    main()
