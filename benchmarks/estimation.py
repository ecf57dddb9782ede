"""Cost of the estimator: one EKF update plus an h_p = 20 prediction with its variance, per object.

Prints, per model (obstacle: 12 states, uav: 13, c172p: 15), the time of

* ``update``: gate + filterpy ``ExtendedKalmanFilter.update`` (Joseph form) for one
  position measurement, and the ``predict`` to ``x(k+1|k)``;
* ``prediction``: eqs. (17) and (20) over ``h_p = 20`` (recursion);
* ``eq20 literal``: the printed sum of products, for comparison;

and, as the in-run baseline for filterpy's share, the same update written directly
in numpy (Joseph form), so ``filterpy/numpy`` says what filterpy's generality costs.

    python benchmarks/estimation.py [--repeat 2000]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from flightsim.estimation.ekf import Measurement, ObjectEKF
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import predict_trajectory, variance_eq20
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]


def _numpy_update(x, P, z, R, C):
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T
    x = x + K @ (z - C @ x)
    IKH = np.eye(len(x)) - K @ C
    return x, IKH @ P @ IKH.T + K @ R @ K.T


def bench(name: str, repeat: int) -> None:
    m = MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=2.0))
    r = np.array([20.0, math.radians(30.0), -400.0])
    x0 = m.state(r, r, np.zeros(2))
    P0 = np.eye(m.n)
    R = np.eye(3) * 4.0
    rng = np.random.default_rng(0)
    zs = [m.S @ x0 + rng.standard_normal(3) for _ in range(repeat)]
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
          f"total {(t_upd + t_pred) * 1e6:7.1f} us  | eq20 literal {t_lit * 1e6:8.1f} us  "
          f"| numpy update+predict {t_np * 1e6:6.1f} us, filterpy/numpy {t_upd / t_np:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    for name in ("obstacle", "uav", "c172p"):
        bench(name, args.repeat)


if __name__ == "__main__":
    main()
