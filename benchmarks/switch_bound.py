"""Study: how well *can* the paper obstacle's new heading setpoint be known 5 samples after its switch? (issue 15)

Issue 15 asks that the estimated heading setpoint be within 5 deg of the new one at
k = 45 (the switch -110 -> -70 deg is at k = 40, :mod:`flightsim.estimation.paper_case`)
in >= 95 % of runs at 2 and 5 m noise. This script gives the Cramer-Rao bound of that
estimate for an estimator that knows the truth's own G(z) (``paper_case.TRUE_OBSTACLE``,
which the database model does not) and that the setpoints are constant apart from the one
switch: a batch least-squares fit of the horizontal positions of samples ``k0 .. 45`` over

    theta = [x0, y0, heading before, speed, heading after (the unknown asked for), switch time]

with the Fisher information ``J^T J / sigma^2`` (``J`` by central differences of the
truth's trajectory, flown at 0.1 s; the switch time moved by +-0.3 s). The bound of the
new heading is the (5, 5) entry of its inverse, and no unbiased estimator is closer on
average; the share within 5 deg is that of a Gaussian of this spread, a ceiling for any
real filter, which also has model mismatch and the process noise it needs for real objects
(a walk on the setpoints: a memory of some 10-20 samples, ``k0 = 30``).

Measured (``python benchmarks/switch_bound.py``)::

    k0 = 0,  switch time known:   2 m: sd 0.92 deg (100 %),  5 m: sd 2.29 deg (97.1 %)
    k0 = 0,  switch time unknown: 2 m: sd 2.04 deg (98.6 %), 5 m: sd 5.10 deg (67.3 %)
    k0 = 30, switch time known:   2 m: sd 1.10 deg (100 %),  5 m: sd 2.76 deg (93.0 %)
    k0 = 30, switch time unknown: 2 m: sd 2.18 deg (97.8 %), 5 m: sd 5.45 deg (64.1 %)

So at 5 m the figure is out of reach unless the estimator knows *when* the setpoint
switched (the IMM's entry jump puts switches at sample instants, which the paper obstacle's
is: the 97 % ceiling) *and* uses some 40 samples of constant-setpoint history with no walk;
the shipped IMM's 62 % is near the 64-67 % of an estimator that does not know the instant.
At 2 m the bound leaves room (98 %), but a filter must come within 80 % of it on a model
whose heading loop is 20 % slower than the truth's.

    python benchmarks/switch_bound.py [--k 45]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.stats import norm

from flightsim.estimation import paper_case as pc
from flightsim.mission.objects import ModelObject

DT_S = 0.1  # ModelObject's own step: the switch time moves in steps of it


def trajectory(p: np.ndarray, n: int) -> np.ndarray:
    """Horizontal truth positions (n, 2) at the TCU samples for ``p`` = theta of the module docstring."""
    x0, y0, before_deg, speed, after_deg, t_switch = p
    obj = ModelObject(pc.TRUE_OBSTACLE, [x0, y0, pc.Z_M], [speed, math.radians(before_deg), pc.Z_M])
    steps = round(pc.TS_S / DT_S)
    out = []
    for k in range(n):
        out.append(obj.state().position_m[:2].copy())
        for i in range(steps):
            t = (k * steps + i) * DT_S
            if t <= t_switch < t + DT_S - 1e-9:
                obj.set_setpoints([speed, math.radians(after_deg), pc.Z_M])
            obj.advance(DT_S)
    return np.array(out)


def bound(k: int, k0: int, sigma_m: float, switch_known: bool) -> float:
    """Cramer-Rao standard deviation [deg] of the new heading setpoint from samples ``k0 .. k``."""
    p0 = np.array([0.0, 0.0, pc.HEADING_BEFORE_DEG, pc.SPEED_MPS, pc.HEADING_AFTER_DEG,
                   pc.SWITCH_K * pc.TS_S + 0.5 * DT_S])
    eps = np.array([1.0, 1.0, 0.1, 0.05, 0.1, 0.3])
    npar = 5 if switch_known else 6
    cols = []
    for i in range(npar):
        d = np.zeros(6)
        d[i] = eps[i]
        cols.append(((trajectory(p0 + d, k + 1) - trajectory(p0 - d, k + 1)) / (2.0 * eps[i]))[k0:].ravel())
    J = np.array(cols).T
    return sigma_m * math.sqrt(float(np.linalg.inv(J.T @ J)[4, 4]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=pc.SWITCH_K + 5, help="the sample the setpoint is judged at")
    args = ap.parse_args()
    for k0 in (0, 30):
        for known in (True, False):
            cells = []
            for sigma in (2.0, 5.0):
                sd = bound(args.k, k0, sigma, known)
                cells.append(f"{sigma:g} m: sd {sd:.2f} deg ({100 * (2 * norm.cdf(5.0 / sd) - 1):.1f} %)")
            print(f"k0 = {k0:2d}, switch time {'known' if known else 'unknown'}: " + ", ".join(cells))


if __name__ == "__main__":
    main()
