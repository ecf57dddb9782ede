"""Planner speed and quality against a reference: the same problems in CasADi + IPOPT.

A fixed, seeded set of planning problems (:func:`problems`) is built the way the TCU
builds them: the UAV's identified G(z) as internal model at a random speed, heading
and altitude, a disturbance ramp, a target 1-3 km away on a predicted straight
track, and 0-3 obstacles (150-400 m radius) placed near the way to it with predicted
tracks whose variance grows along the horizon. Horizons: (h_c, h_p) = (3, 10),
(5, 10) and (5, 20); at least 40 problems are (5, 20) with three obstacles.

Each problem is solved by the project's planner (:class:`flightsim.planning.mpc.Planner`,
multi-start SLSQP with exact gradients) and by IPOPT on the same formulation written
in CasADi (exact Hessian by automatic differentiation; one solver per problem shape,
the data passed as parameters), both warm started from the same shifted plan. Times
are wall times of the solve calls only. Costs are compared with the project's own
cost function on each solution, and IPOPT's solution is checked for feasibility.

Prints median, p95 and max solve times of both, the share of problems where the
project's cost is within 1e-3 relative of IPOPT's or better, and last

    planner p95 ratio R cost-ok F

(target R <= 0.5 with F >= 0.99). CasADi is a benchmark-only dependency
(``pip install casadi``).

    python benchmarks/planner.py [--n 120] [--seed 7]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer
from flightsim.identification.model import load_model
from flightsim.planning.mpc import Planner, shifted
from flightsim.planning.problem import ObstacleTerm, PlanningProblem
from flightsim.planning.tcu import TCUConfig
from flightsim.planning.uav_model import DisturbanceEstimate, InternalModel

ROOT = Path(__file__).resolve().parents[1]
SHAPES = [(3, 10, 0), (3, 10, 1), (5, 10, 2), (5, 20, 1), (5, 20, 3)]


def problems(n: int, seed: int) -> list[tuple[PlanningProblem, np.ndarray]]:
    """``n`` seeded problems with a previous plan each (for the warm start)."""
    rng = np.random.default_rng(seed)
    uav = load_model(ROOT / "identification/uav.json")
    cfg = TCUConfig()
    out = []
    for i in range(n):
        h_c, h_p, n_obs = SHAPES[-1] if i % 3 == 0 else SHAPES[int(rng.integers(len(SHAPES)))]
        speed, heading, z = rng.uniform(19, 28), rng.uniform(-math.pi, math.pi), rng.uniform(-600, -300)
        im = InternalModel(uav, [0.0, 0.0, z], [speed, heading, z])
        # A few samples of a turn so that the model is not in steady state.
        turn = rng.uniform(-0.4, 0.4)
        for _ in range(int(rng.integers(0, 4))):
            im.advance(np.array([speed, heading + turn, z]))
        r_prev = im.r_applied.copy()
        y_free, phi = im.responses(h_c, h_p)
        dist = DisturbanceEstimate(rng.normal(0, 3, 3), rng.normal(0, 0.5, 3) * [1, 1, 0.1])
        bearing = heading + rng.uniform(-2.0, 2.0)
        rng_t = rng.uniform(1000, 3000)
        t0 = im.position_m + rng_t * np.array([math.cos(bearing), math.sin(bearing), 0.0])
        t0[2] = z + rng.uniform(-50, 50)
        tv = 5.6 * np.array([math.cos(rng.uniform(-3, 3)), math.sin(rng.uniform(-3, 3)), 0.0])
        tau = np.arange(1, h_p + 1)[:, None]
        target = t0 + tau * 2.0 * tv
        obstacles = []
        for _ in range(n_obs):
            along = rng.uniform(250, 900)
            lateral = rng.uniform(-350, 350)
            c = im.position_m + along * np.array([math.cos(bearing), math.sin(bearing), 0.0]) \
                + lateral * np.array([-math.sin(bearing), math.cos(bearing), 0.0])
            c[2] = z + rng.uniform(-30, 30)
            ov = 16.7 * np.array([math.cos(rng.uniform(-3, 3)), math.sin(rng.uniform(-3, 3)), 0.0])
            pos = c + tau * 2.0 * ov
            sig = (4.0 + 2.0 * tau[:, 0]) ** 2
            E = minkowski_outer(Ellipsoid.sphere(rng.uniform(150, 400)).shape(), cfg.safety.shape())
            M = np.array([np.diag([s, s, s / 4]) for s in sig]) + E
            det_e = float(np.linalg.det(E))
            obstacles.append(ObstacleTerm(pos, M, cfg.k1 * det_e ** (1 / 6) * math.sqrt(det_e)))
        th = im.outputs[1]
        sensor = Ellipsoid.sphere(550.0 if h_p == 10 else 1100.0)
        prob = PlanningProblem(
            ts_s=2.0, h_c=h_c, h_p=h_p, y_free=y_free, phi=phi, p0_m=im.position_m.copy(),
            dist_m=dist.predict(h_p, 2.0), r_prev=r_prev,
            r_lo=np.array([cfg.speed_range_mps[0], th - cfg.heading_span_rad, cfg.z_range_m[0]]),
            r_hi=np.array([cfg.speed_range_mps[1], th + cfg.heading_span_rad, cfg.z_range_m[1]]),
            dr_lo=-np.asarray(cfg.dr_max), dr_hi=np.asarray(cfg.dr_max), lam=np.asarray(cfg.lam),
            target_m=target, obstacles=tuple(obstacles), k2=cfg.k2,
            sensor_center_m=im.position_m + dist.offset_m, sensor_Qinv=np.linalg.inv(sensor.shape()),
            speed_lo_mps=cfg.speed_range_mps[0], speed_hi_mps=cfg.speed_range_mps[1])
        prev = np.tile(r_prev, (h_c, 1))
        prev[:, 1] += rng.uniform(-0.2, 0.2) * np.minimum(1, np.arange(h_c))
        out.append((prob, prev))
    return out


class IpoptReference:
    """The problem of :class:`PlanningProblem` in CasADi, solved by IPOPT (one solver per shape)."""

    def __init__(self) -> None:
        import casadi  # benchmark-only dependency

        self.ca = casadi
        self._solvers: dict = {}

    def _build(self, h_c: int, h_p: int, n_obs: int, has_tgt: bool):
        ca = self.ca
        n = 3 * h_c
        R = ca.SX.sym("R", n)
        p_yf = ca.SX.sym("yf", h_p + 1, 3)
        p_phi = [ca.SX.sym(f"phi{c}", h_p + 1, n) for c in range(3)]
        p0 = ca.SX.sym("p0", 3)
        dist = ca.SX.sym("dist", h_p, 3)
        r_prev = ca.SX.sym("rprev", 3)
        lam = ca.SX.sym("lam", 3)
        drlo, drhi = ca.SX.sym("drlo", 3), ca.SX.sym("drhi", 3)
        tgt = ca.SX.sym("tgt", h_p, 3)
        sc, sQ = ca.SX.sym("sc", 3), ca.SX.sym("sQ", 3, 3)
        slo, shi = ca.SX.sym("slo"), ca.SX.sym("shi")
        eps, ts = ca.SX.sym("eps"), ca.SX.sym("ts")
        obs = [(ca.SX.sym(f"op{i}", h_p, 3), [ca.SX.sym(f"oM{i}_{t}", 3, 3) for t in range(h_p)],
                ca.SX.sym(f"oc{i}", h_p)) for i in range(n_obs)]
        y = [p_yf[:, c] + ca.mtimes(p_phi[c], R) for c in range(3)]
        s, th, zz = y
        px, py = [], []
        ax, ay = p0[0], p0[1]
        for t in range(h_p):
            ax = ax + ts * s[t] * ca.cos(th[t])
            ay = ay + ts * s[t] * ca.sin(th[t])
            px.append(ax + dist[t, 0])
            py.append(ay + dist[t, 1])
        pz = [zz[t + 1] + dist[t, 2] for t in range(h_p)]
        P = [ca.vertcat(px[t], py[t], pz[t]) for t in range(h_p)]
        rr = ca.reshape(R, 3, h_c)  # column i = r(i)
        prev = r_prev
        j = 0
        dr = []
        for i in range(h_c):
            d = rr[:, i] - prev
            dr.append(d)
            j += ca.sum1(lam * d * d)
            prev = rr[:, i]
        if has_tgt:
            for t in range(h_p):
                d = P[t] - tgt[t, :].T
                j += ca.sqrt(ca.sumsqr(d) + eps**2)
        for op, Minv, coef in obs:
            for t in range(h_p):
                chi = P[t] - op[t, :].T
                j += coef[t] * ca.exp(-0.5 * ca.mtimes([chi.T, Minv[t], chi]))
        g = []
        span = drhi - drlo
        for d in dr:
            g.append((drhi - d) / span)
        for d in dr:
            g.append((d - drlo) / span)
        for t in range(h_p):
            e = P[t] - sc
            g.append(1 - ca.mtimes([e.T, sQ, e]))
        ref = shi**2
        for t in range(h_p):
            zdot = (zz[t + 1] - zz[t]) / ts
            S2 = s[t + 1] ** 2 + zdot**2
            g.append((S2 - slo**2) / ref)
        for t in range(h_p):
            zdot = (zz[t + 1] - zz[t]) / ts
            S2 = s[t + 1] ** 2 + zdot**2
            g.append((shi**2 - S2) / ref)
        params = [ca.vec(p_yf)] + [ca.vec(p) for p in p_phi] + [p0, ca.vec(dist), r_prev, lam, drlo, drhi,
                                                              ca.vec(tgt), sc, ca.vec(sQ), slo, shi, eps, ts]
        for op, Minv, coef in obs:
            params += [ca.vec(op)] + [ca.vec(m) for m in Minv] + [coef]
        nlp = {"x": R, "p": ca.vertcat(*params), "f": j, "g": ca.vertcat(*g)}
        opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "warm_start_init_point": "yes",
                                               "tol": 1e-8}}
        return ca.nlpsol("ref", "ipopt", nlp, opts)

    def solve(self, p: PlanningProblem, R0: np.ndarray) -> tuple[np.ndarray, float, bool]:
        key = (p.h_c, p.h_p, len(p.obstacles), p.target_m is not None)
        if key not in self._solvers:
            self._solvers[key] = self._build(*key)
        solver = self._solvers[key]

        def vec(a):
            return np.asarray(a, dtype=float).reshape(-1, order="F")

        vals = [vec(p.y_free)] + [vec(p.phi[:, c, :]) for c in range(3)] + [
            p.p0_m, vec(p.dist_m), p.r_prev, p.lam, p.dr_lo, p.dr_hi,
            vec(p.target_m if p.target_m is not None else np.zeros((p.h_p, 3))), p.sensor_center_m,
            vec(p.sensor_Qinv), [p.speed_lo_mps], [p.speed_hi_mps], [p.eps_m], [p.ts_s]]
        for ob in p.obstacles:
            Minv = np.linalg.inv(p.k2 * ob.M_m2)
            coef = ob.k1 / np.sqrt(np.linalg.det(ob.M_m2))
            vals += [vec(ob.position_m)] + [vec(m) for m in Minv] + [coef]
        lo, hi = p.bounds()
        t = time.perf_counter()
        sol = solver(x0=R0, p=np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)) for v in vals]),
                     lbx=lo, ubx=hi, lbg=0.0, ubg=np.inf)
        dt = time.perf_counter() - t
        ok = bool(solver.stats()["success"])
        return np.asarray(sol["x"]).reshape(-1), dt, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    probs = problems(args.n, args.seed)
    planner = Planner()
    ref = IpoptReference()
    # Build (and JIT-warm) one solver per shape before timing.
    for p, prev in probs[: len(SHAPES) * 3]:
        ref.solve(p, shifted(prev, p))
        planner.solve(p, prev)
    t_ours, t_ref, ok, statuses = [], [], [], []
    for p, prev in probs:
        R0 = shifted(prev, p)
        res = planner.solve(p, prev)
        Rr, dt, ref_ok = ref.solve(p, R0)
        t_ours.append(res.solve_s)
        t_ref.append(dt)
        statuses.append(res.status)
        c_ours = p.cost(res.R.reshape(-1))
        ref_feasible = ref_ok and p.violation(Rr) <= 1e-5
        c_ref = p.cost(Rr) if ref_feasible else math.inf
        ok.append(res.status == "optimal" and c_ours <= c_ref * (1 + 1e-3) + 1e-9)
    t_ours, t_ref = np.array(t_ours) * 1e3, np.array(t_ref) * 1e3
    for name, t in (("planner", t_ours), ("ipopt  ", t_ref)):
        print(f"{name} solve ms: median {np.median(t):6.2f}  p95 {np.percentile(t, 95):6.2f}  max {t.max():6.2f}")
    n_fb = sum(s != "optimal" for s in statuses)
    print(f"{len(probs)} problems ({sum(p.h_c == 5 and p.h_p == 20 and len(p.obstacles) == 3 for p, _ in probs)} "
          f"with h_c = 5, h_p = 20, 3 obstacles); planner fallbacks: {n_fb}")
    print(f"cost within 1e-3 of IPOPT or better: {np.mean(ok):.1%}")
    print(f"planner p95 ratio {np.percentile(t_ours, 95) / np.percentile(t_ref, 95):.2f} cost-ok {np.mean(ok):.3f}")


if __name__ == "__main__":
    main()
