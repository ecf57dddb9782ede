"""Planner speed and quality against a reference: the same problems in CasADi + IPOPT.

Two sets of planning problems (paper section 4.4, eqs. 25-35):

* **synthetic** (:func:`problems`): a fixed, seeded set built the way the TCU builds
  them: the UAV's identified G(z) as internal model at a random speed, heading and
  altitude, the trapezoidal position update, a disturbance ramp (and in two of three an
  along-track wind, :mod:`flightsim.planning.uav_model`), a target 1-3 km away on a predicted straight track, and
  0-3 obstacles (150-400 m radius) near the way to it with predicted tracks whose
  variance grows along the horizon; (h_c, h_p) = (3, 10), (5, 10) and (5, 20).
* **recorded** (``benchmarks/data/planner_problems.npz``): problems captured from real
  missions by ``--record`` (every :class:`PlanningProblem` the TCUs handed to the solver,
  with the plan of the sample before for the warm start): both paper cases, paper case
  2 with a third UAV, and two generated fleets of :mod:`benchmarks.scale` (8 UAVs among
  16 and 3 UAVs among 64 obstacles: rotated spheres, prolate and oblate ellipsoids,
  several known at once). A seeded, stratified selection (problems with obstacles first)
  is stored, a few hundred in all.

Each problem is solved by the project's planner (:class:`flightsim.planning.mpc.Planner`)
and by IPOPT on the same formulation written in CasADi (exact Hessian by automatic
differentiation; one solver per problem shape, the data passed as parameters), both
warm started from the same shifted plan and timed in turn, so that a ratio is measured
under the same load. Costs are compared with the project's own cost function on each
solution; IPOPT's solution counts only if feasible. ``cost-ok`` is the share of problems
where the planner returned ``optimal`` with a cost within 1e-3 relative of IPOPT's or
better. ``--slsqp`` also times the planner's SLSQP path (the solver before the SQP of
:mod:`flightsim.planning.sqp`) on the same problems.

``--loaded`` starts a second process burning a CPU for the whole measurement (the
machine has two cores); ``--missions`` also flies the shipped scenarios and reports
the planner's solve times in them (from each run's ``summary.json``). BLAS runs single
threaded throughout (threadpoolctl), as in the mission loop.

Last line (the figures of issue 13 over both sets together)::

    planner p95 ratio R median M ms p95 P ms max X ms cost-ok C

with R the planner's p95 over IPOPT's p95 (target R <= 0.5, P <= 3 M, X <= 10 M,
C >= 0.99). CasADi is a benchmark-only dependency (``pip install casadi``)::

    python benchmarks/planner.py [--n 120] [--seed 7] [--loaded] [--missions [--all-missions]] [--slsqp]
    python benchmarks/planner.py --record          # re-capture the recorded set
    python benchmarks/planner.py --disturbances [--seeds 7 8] [--models mixture wind ramp offset gust]

``--disturbances`` flies paper case 2 in calm air, a 5 m/s wind and moderate turbulence
(the shipped scenarios), an 8 m/s tail wind and turbulence in another wind (variants of them,
:data:`WEATHERS`) with each disturbance model of eq. 24 and prints the replay plan error at
tau = 1, 5, 10 (issue 11).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer
from flightsim.identification.model import load_model
from flightsim.planning.mpc import OPTIMAL, Planner, PlannerConfig, shifted
from flightsim.planning.problem import ObstacleTerm, PlanningProblem
from flightsim.planning.tcu import TCUConfig
from flightsim.planning.uav_model import DisturbanceEstimate, InternalModel

ROOT = Path(__file__).resolve().parents[1]
SHAPES = [(3, 10, 0), (3, 10, 1), (5, 10, 2), (5, 20, 1), (5, 20, 3)]
RECORDED = ROOT / "benchmarks" / "data" / "planner_problems.npz"
SHIPPED = ("paper-case-1.toml", "paper-case-2.toml")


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
        # the TCU's defaults: the trapezoidal update and, in two of three, an along-track wind
        wind = np.array([0.0, *rng.normal(0, 3.0, 2)]) if i % 3 else None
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
            speed_lo_mps=cfg.speed_range_mps[0], speed_hi_mps=cfg.speed_range_mps[1],
            trapezoid=cfg.position_update == "trapezoid", wind_mps=wind)
        prev = np.tile(r_prev, (h_c, 1))
        prev[:, 1] += rng.uniform(-0.2, 0.2) * np.minimum(1, np.arange(h_c))
        out.append((prob, prev))
    return out


# --- recorded problems ------------------------------------------------------------------

_VEC = ("p0_m", "r_prev", "r_lo", "r_hi", "dr_lo", "dr_hi", "lam")  # (3,) each
_SCAL = ("ts_s", "k2", "speed_lo_mps", "speed_hi_mps", "eps_m")


def save_problems(path: Path, items: list[tuple[str, PlanningProblem, np.ndarray | None]]) -> None:
    """Store ``(source, problem, prev_plan)`` compactly: one flat float array walked by
    :func:`load_problems` (an npz entry per problem would cost more in zip headers than the
    data), the internal model's ``phi`` stored once per distinct value, ``M`` by its six
    upper entries (it is symmetric)."""
    sources = sorted({s for s, _, _ in items})
    phis: list[np.ndarray] = []
    meta, flat = [], []
    iu = np.triu_indices(3)
    for src, p, prev in items:
        pid = next((j for j, f in enumerate(phis) if f.shape == p.phi.shape and np.array_equal(f, p.phi)), None)
        if pid is None:
            phis.append(np.asarray(p.phi, dtype=float))
            pid = len(phis) - 1
        flags = ((p.target_m is not None) | ((p.sensor_Qinv is not None) << 1) | ((prev is not None) << 2)
                 | (bool(p.trapezoid) << 3) | ((p.wind_mps is not None) << 4))
        meta.append([p.h_c, p.h_p, len(p.obstacles), pid, flags, sources.index(src)])
        parts = [np.array([getattr(p, k) for k in _SCAL], dtype=float)] + [np.asarray(getattr(p, k), float) for k in _VEC]
        parts += [p.y_free, p.dist_m]
        if p.target_m is not None:
            parts.append(p.target_m)
        if p.sensor_Qinv is not None:
            parts += [p.sensor_center_m, p.sensor_Qinv]
        if prev is not None:
            parts.append(np.asarray(prev, float).reshape(p.h_c, 3))
        if p.wind_mps is not None:
            parts.append(np.asarray(p.wind_mps, float))
        for ob in p.obstacles:
            parts += [ob.position_m, ob.M_m2[:, iu[0], iu[1]], [ob.k1]]
        flat.append(np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in parts]))
    np.savez_compressed(path, meta=np.array(meta, dtype=np.int32), data=np.concatenate(flat),
                        phi=np.concatenate([f.ravel() for f in phis]),
                        phi_shape=np.array([f.shape for f in phis], dtype=np.int32), sources=np.array(sources))


def load_problems(path: Path = RECORDED) -> list[tuple[str, PlanningProblem, np.ndarray | None]]:
    """The problems :func:`save_problems` stored, as ``(source, problem, prev_plan)``."""
    z = np.load(path)
    phis, o = [], 0
    for shp in z["phi_shape"]:
        k = int(np.prod(shp))
        phis.append(z["phi"][o:o + k].reshape(shp))
        o += k
    data, sources, pos, out = z["data"], [str(s) for s in z["sources"]], 0, []
    iu = np.triu_indices(3)

    def take(*shape):
        nonlocal pos
        k = int(np.prod(shape))
        a = data[pos:pos + k].reshape(shape).copy()
        pos += k
        return a

    for h_c, h_p, n_obs, pid, flags, src in z["meta"]:
        kw = dict(zip(_SCAL, take(len(_SCAL)).tolist()))
        kw.update({k: take(3) for k in _VEC})
        kw.update(h_c=int(h_c), h_p=int(h_p), phi=phis[pid], y_free=take(h_p + 1, 3), dist_m=take(h_p, 3))
        if flags & 1:
            kw["target_m"] = take(h_p, 3)
        if flags & 2:
            kw["sensor_center_m"], kw["sensor_Qinv"] = take(3), take(3, 3)
        prev = take(h_c, 3) if flags & 4 else None
        kw["trapezoid"] = bool(flags & 8)
        if flags & 16:
            kw["wind_mps"] = take(3)
        obs = []
        for _ in range(n_obs):
            position = take(h_p, 3)
            up = take(h_p, 6)
            M = np.empty((h_p, 3, 3))
            M[:, iu[0], iu[1]] = up
            M[:, iu[1], iu[0]] = up
            obs.append(ObstacleTerm(position, M, float(take(1)[0])))
        out.append((sources[src], PlanningProblem(obstacles=tuple(obs), **kw), prev))
    return out


def mission_scenarios() -> dict:
    """The missions problems are recorded from: name -> loaded scenario."""
    from flightsim.mission.scenario import load_scenario
    from flightsim.resources import data_root

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from scale import fleet_scenario

    sdir = data_root() / "scenarios"
    case2 = (sdir / "paper-case-2.toml").read_text()
    # A third UAV behind and south of the other two, on a course that meets the obstacle's
    # turned track: three TCUs sharing one obstacle over the links.
    uav3 = """
[[uav]]
id = "uav3"
aircraft = "uav"
model = "identification/uav.json"
position_m = [-300.0, -2300.0, -420.0]
heading_deg = 30.0
speed_mps = 22.0
safety_radii_m = [10.0, 10.0, 10.0]
sensor_radii_m = [550.0, 550.0, 550.0]
comm_radii_m = [1500.0, 1500.0, 1500.0]
"""
    i = case2.index("[[target]]")
    case3 = case2[:i].replace('name = "paper-case-2"', 'name = "paper-case-2-3uav"') + uav3 + "\n" + case2[i:]
    return {
        "paper-case-1": load_scenario(sdir / "paper-case-1.toml"),
        "paper-case-2": load_scenario(sdir / "paper-case-2.toml"),
        "paper-case-2-3uav": load_scenario(sdir / "paper-case-2-3uav.toml", case3),
        "fleet-8x16": load_scenario(sdir / "fleet-8x16.toml", fleet_scenario(8, 16, seed=3, duration_s=120.0)),
        "fleet-3x64": load_scenario(sdir / "fleet-3x64.toml", fleet_scenario(3, 64, seed=5, duration_s=120.0)),
    }


def record(path: Path, with_obstacles: int, without: int, seed: int) -> None:
    """Fly :func:`mission_scenarios`, capture every problem handed to ``Planner.solve`` (the
    method is wrapped for the flight only) and store a seeded selection per mission:
    ``with_obstacles`` problems with at least one known obstacle, ``without`` others."""
    from flightsim.mission.runner import Mission

    rng = np.random.default_rng(seed)
    items = []
    orig = Planner.solve
    for name, sc in mission_scenarios().items():
        got: list = []

        def capture(self, problem, prev_plan=None, _got=got):
            _got.append((problem, None if prev_plan is None else np.array(prev_plan, dtype=float)))
            return orig(self, problem, prev_plan)

        Planner.solve = capture
        try:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                s = Mission(sc).run(Path(d) / "run", progress=False)
        finally:
            Planner.solve = orig
        obs = [g for g in got if g[0].obstacles]
        free = [g for g in got if not g[0].obstacles]
        pick = [obs[i] for i in sorted(rng.choice(len(obs), min(with_obstacles, len(obs)), replace=False))] + \
               [free[i] for i in sorted(rng.choice(len(free), min(without, len(free)), replace=False))]
        n_max = max((len(g[0].obstacles) for g in got), default=0)
        print(f"{name}: {len(got)} problems ({len(obs)} with obstacles, up to {n_max} at once), kept {len(pick)}; "
              f"mission {s['status']}, {s['collisions']} collisions, {time.perf_counter() - t0:.0f} s", flush=True)
        items += [(name, p, prev) for p, prev in pick]
    path.parent.mkdir(parents=True, exist_ok=True)
    save_problems(path, items)
    print(f"{len(items)} problems -> {path} ({path.stat().st_size / 1e3:.0f} kB)")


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
        trap, wind = ca.SX.sym("trap"), ca.SX.sym("wind", 3)  # position update (1: trapezoid), [b, w_n, w_e]
        obs = [(ca.SX.sym(f"op{i}", h_p, 3), [ca.SX.sym(f"oM{i}_{t}", 3, 3) for t in range(h_p)],
                ca.SX.sym(f"oc{i}", h_p)) for i in range(n_obs)]
        y = [p_yf[:, c] + ca.mtimes(p_phi[c], R) for c in range(3)]
        s, th, zz = y
        px, py = [], []
        ax, ay = p0[0], p0[1]
        gs = [s[t] + wind[0] + wind[1] * ca.cos(th[t]) + wind[2] * ca.sin(th[t]) for t in range(h_p + 1)]
        vx = [gs[t] * ca.cos(th[t]) for t in range(h_p + 1)]
        vy = [gs[t] * ca.sin(th[t]) for t in range(h_p + 1)]
        for t in range(h_p):
            ax = ax + ts * ((1 - trap) * vx[t] + trap * 0.5 * (vx[t] + vx[t + 1]))
            ay = ay + ts * ((1 - trap) * vy[t] + trap * 0.5 * (vy[t] + vy[t + 1]))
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
                                                              ca.vec(tgt), sc, ca.vec(sQ), slo, shi, eps, ts, trap, wind]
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
            vec(p.sensor_Qinv), [p.speed_lo_mps], [p.speed_hi_mps], [p.eps_m], [p.ts_s], [float(p.trapezoid)],
            p.wind_mps if p.wind_mps is not None else np.zeros(3)]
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


# --- measurement ------------------------------------------------------------------------

@contextlib.contextmanager
def cpu_burner(on: bool):
    """A second process spinning on one core while the block runs (``--loaded``)."""
    if not on:
        yield
        return
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        yield
    finally:
        proc.kill()
        proc.wait()


def measure(items, planner: Planner, ref: IpoptReference, slsqp: Planner | None = None) -> dict:
    """Solve every ``(problem, prev)`` by the planner, IPOPT (and the SLSQP path), in turn."""
    t_ours, t_ref, t_sl, ok, sl_ok, n_fb, c_ours_t, c_ref_t, iters = [], [], [], [], [], 0, [], [], []
    for p, prev in items:
        R0 = shifted(prev, p)
        c0 = time.thread_time()
        res = planner.solve(p, prev)
        c1 = time.thread_time()
        Rr, dt, ref_ok = ref.solve(p, R0)
        c2 = time.thread_time()
        t_ours.append(res.solve_s)
        t_ref.append(dt)
        c_ours_t.append(c1 - c0)
        c_ref_t.append(c2 - c1)
        iters.append(res.iterations)
        n_fb += res.status != OPTIMAL
        c_ours = p.cost(res.R.reshape(-1))
        c_ref = p.cost(Rr) if ref_ok and p.violation(Rr) <= 1e-5 else math.inf
        ok.append(res.status == OPTIMAL and c_ours <= c_ref * (1 + 1e-3) + 1e-9)
        if slsqp is not None:
            rs = slsqp.solve(p, prev)
            t_sl.append(rs.solve_s)
            c_sl = p.cost(rs.R.reshape(-1)) if rs.status == OPTIMAL else math.inf
            sl_ok.append(res.status == OPTIMAL and c_ours <= c_sl * (1 + 1e-3) + 1e-9)
    out = {"ours": np.array(t_ours) * 1e3, "ref": np.array(t_ref) * 1e3, "ok": np.array(ok), "fallbacks": n_fb,
           "ours_cpu": np.array(c_ours_t) * 1e3, "ref_cpu": np.array(c_ref_t) * 1e3, "iters": np.array(iters, float)}
    if slsqp is not None:
        out["slsqp"], out["slsqp_ok"] = np.array(t_sl) * 1e3, np.array(sl_ok)
    return out


def stats(t: np.ndarray) -> str:
    med = np.median(t)
    return (f"median {med:6.2f}  p95 {np.percentile(t, 95):6.2f} ({np.percentile(t, 95) / med:4.1f}x)  "
            f"max {t.max():6.2f} ({t.max() / med:4.1f}x)")


def report(name: str, m: dict) -> None:
    n = len(m["ours"])
    print(f"[{name}] {n} problems, planner fallbacks {m['fallbacks']}")
    print(f"  planner ms: {stats(m['ours'])}")
    print(f"  ipopt   ms: {stats(m['ref'])}")
    # The same solves in CPU time of the thread (the solver's own work, without the waits a
    # loaded machine's scheduler adds) and in iterations.
    print(f"  planner cpu ms: {stats(m['ours_cpu'])}   iterations: {stats(m['iters'])}")
    print(f"  ipopt   cpu ms: {stats(m['ref_cpu'])}")
    if "slsqp" in m:
        print(f"  slsqp   ms: {stats(m['slsqp'])}   planner cost within 1e-3 of SLSQP's or better: "
              f"{m['slsqp_ok'].mean():.1%}")
    print(f"  p95 ratio to IPOPT {np.percentile(m['ours'], 95) / np.percentile(m['ref'], 95):.3f}  "
          f"cost within 1e-3 of IPOPT or better: {m['ok'].mean():.1%}", flush=True)


def mission_tails(loaded: bool, recorded_too: bool = False) -> None:
    """Fly the shipped scenarios (and with ``recorded_too`` the missions of the recorded set)
    and print the planner's solve times in each: wall time (what ``summary.json`` reports)
    and the thread's CPU time per solve (``Planner.solve`` wrapped for the flight only, as
    ``--record`` does)."""
    from flightsim.mission.runner import Mission
    from flightsim.mission.scenario import load_scenario
    from flightsim.resources import data_root

    orig = Planner.solve
    scenarios = {name: load_scenario(data_root() / "scenarios" / name) for name in SHIPPED}
    if recorded_too:
        scenarios.update({k: v for k, v in mission_scenarios().items() if not k.startswith("paper-case-") or
                          k.endswith("3uav")})
    for name, sc in scenarios.items():
        cpu: list[float] = []

        def timed(self, problem, prev_plan=None, _cpu=cpu):
            c0 = time.thread_time()
            res = orig(self, problem, prev_plan)
            _cpu.append(time.thread_time() - c0)
            return res

        Planner.solve = timed
        try:
            with tempfile.TemporaryDirectory() as d, cpu_burner(loaded):
                s = Mission(sc).run(Path(d) / "run", progress=False)
        finally:
            Planner.solve = orig
        pl = s["planner"]
        med = pl["solve_ms_median"]
        print(f"[mission {name}{' loaded' if loaded else ''}] {pl['solves']} solves, fallbacks {pl['fallbacks']}: "
              f"wall ms median {med:.2f}  p95 {pl['solve_ms_p95']:.2f} ({pl['solve_ms_p95'] / med:.1f}x)  "
              f"max {pl['solve_ms_max']:.2f} ({pl['solve_ms_max'] / med:.1f}x); cpu ms {stats(np.array(cpu) * 1e3)}; "
              f"mission {s['status']} {s.get('mission_time_s')} s, {s['collisions']} collisions", flush=True)


#: Weathers of ``--disturbances`` (issue 11): label, shipped scenario, text replacements. The last
#: two are not shipped: an 8 m/s wind from 200 deg, mostly behind the UAVs, which the ground-speed
#: hold cannot follow at the airframe's lowest airspeed (the case for the wind hypothesis), and
#: moderate turbulence in a 4 m/s wind from the south-east.
WEATHERS = (
    ("paper-case-2", "paper-case-2", {}),
    ("paper-case-2-wind", "paper-case-2-wind", {}),
    ("paper-case-2-turbulence", "paper-case-2-turbulence", {}),
    ("tail-wind-8", "paper-case-2-wind", {"\nspeed_mps = 5.0\n": "\nspeed_mps = 8.0\n",
                                          "from_deg = 270.0": "from_deg = 200.0"}),
    ("turbulence-se-4", "paper-case-2-turbulence", {"\nspeed_mps = 2.0\n": "\nspeed_mps = 4.0\n",
                                                    "from_deg = 315.0": "from_deg = 135.0"}),
)


def disturbance_study(seeds: list[int], models: list[str]) -> None:
    """Paper case 2 in calm air, a 5 m/s wind, moderate turbulence and two variants (:data:`WEATHERS`), with each disturbance model
    (``[planner] disturbance``): the replay plan error per tau (``summary.json`` ``plan_error_m``,
    RMS pooled over the UAVs and seeds) at tau = 1, 5, 10, mission time, collisions, fallbacks."""
    import re

    from flightsim.mission.runner import Mission
    from flightsim.mission.scenario import load_scenario
    from flightsim.resources import data_root

    print("scenario                  model    replay RMS tau=1   5     10 [m]   mission [s]  collisions  fallbacks")
    for name, shipped, edits in WEATHERS:
        base = (data_root() / f"scenarios/{shipped}.toml").read_text()
        for old, new in edits.items():
            if old not in base:
                raise SystemExit(f"{shipped}.toml: no {old!r} to replace for {name}")
            base = base.replace(old, new, 1)
        for model in models:
            sq = {1: [], 5: [], 10: []}
            times, coll, fb = [], 0, 0
            for seed in seeds:
                text = re.sub(r"(?m)^seed = \d+", f"seed = {seed}", base)
                text = text.replace("[planner]\n", f'[planner]\ndisturbance = "{model}"\n', 1)
                with tempfile.TemporaryDirectory() as d:
                    path = Path(d) / f"{name}.toml"
                    path.write_text(text)
                    s = Mission(load_scenario(path)).run(Path(d) / "run", progress=False)
                for errs in s["plan_error_m"].values():
                    for tau, acc in sq.items():
                        acc.append(errs["replay"]["rms"][tau - 1] ** 2)
                times.append(s.get("mission_time_s") or math.nan)
                coll += s["collisions"] + s.get("uav_collisions", 0)
                fb += s["planner"]["fallbacks"]
            rms = {tau: math.sqrt(np.mean(v)) for tau, v in sq.items()}
            print(f"{name:25s} {model:8s} {rms[1]:14.1f} {rms[5]:5.1f} {rms[10]:6.1f} {np.mean(times):13.1f} "
                  f"{coll:11d} {fb:10d}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=120, help="synthetic problems")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--loaded", action="store_true", help="a second process burns a CPU meanwhile")
    ap.add_argument("--missions", action="store_true", help="also the planner's times in the shipped scenarios")
    ap.add_argument("--all-missions", action="store_true",
                    help="with --missions, also in the 3-UAV case and the fleets the recorded set comes from")
    ap.add_argument("--slsqp", action="store_true", help="also time the SLSQP path on the same problems")
    ap.add_argument("--no-recorded", action="store_true", help="the synthetic set only")
    ap.add_argument("--record", action="store_true", help="re-capture the recorded set and stop")
    ap.add_argument("--record-obstacles", type=int, default=50, help="kept per mission, with obstacles")
    ap.add_argument("--record-free", type=int, default=10, help="kept per mission, without")
    ap.add_argument("--disturbances", action="store_true",
                    help="fly paper case 2 in calm, wind and turbulence with each disturbance model and stop")
    ap.add_argument("--seeds", type=int, nargs="+", default=[7], help="with --disturbances")
    ap.add_argument("--models", nargs="+", default=["mixture", "wind", "ramp", "offset"], help="with --disturbances")
    args = ap.parse_args()
    with threadpool_limits(limits=1):
        if args.disturbances:
            disturbance_study(args.seeds, args.models)
            return
        if args.record:
            record(RECORDED, args.record_obstacles, args.record_free, args.seed)
            return
        sets = {"synthetic": [(p, prev) for p, prev in problems(args.n, args.seed)]}
        if not args.no_recorded:
            sets["recorded"] = [(p, prev) for _, p, prev in load_problems(RECORDED)]
        planner = Planner()
        slsqp = Planner(PlannerConfig(method="slsqp")) if args.slsqp else None
        ref = IpoptReference()
        # Build (and JIT-warm) one IPOPT solver per shape before timing.
        for items in sets.values():
            for p, prev in items:
                key = (p.h_c, p.h_p, len(p.obstacles), p.target_m is not None)
                if key not in ref._solvers:
                    ref.solve(p, shifted(prev, p))
                    planner.solve(p, prev)
                    if slsqp is not None:
                        slsqp.solve(p, prev)
        res = {}
        with cpu_burner(args.loaded):
            for name, items in sets.items():
                res[name] = measure(items, planner, ref, slsqp)
                report(name + (" loaded" if args.loaded else ""), res[name])
        if args.missions:
            mission_tails(args.loaded, args.all_missions)
        allm = {k: np.concatenate([r[k] for r in res.values()]) for k in ("ours", "ref", "ok", "ours_cpu", "ref_cpu")}
        c = allm["ours_cpu"]
        print(f"cpu: planner p95 ratio {np.percentile(c, 95) / np.percentile(allm['ref_cpu'], 95):.3f} "
              f"median {np.median(c):.2f} ms p95 {np.percentile(c, 95):.2f} ms max {c.max():.2f} ms")
        t = allm["ours"]
        print(f"planner p95 ratio {np.percentile(t, 95) / np.percentile(allm['ref'], 95):.3f} median {np.median(t):.2f} ms "
              f"p95 {np.percentile(t, 95):.2f} ms max {t.max():.2f} ms cost-ok {allm['ok'].mean():.3f}")


if __name__ == "__main__":
    main()
