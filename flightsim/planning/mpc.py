"""The predictive controller's solver: multi-start SQP on :class:`PlanningProblem`, with fallbacks.

Each sample:

1. **starts**: the previous plan shifted by one sample (warm start), the current
   setpoints held, and, when an obstacle's potential is felt along the warm path (it
   is not convex), headings turned left and right of the current one and one pointing
   at the predicted target; every start is clipped into eqs. 32-33;
2. each start is run a few iterations of the tailored SQP of :mod:`flightsim.planning.sqp`
   (exact Hessian of the Lagrangian, dual active-set QP, l1 line search; the whole
   multi-start in one compiled call: :func:`flightsim.planning.sqp.multistart`), or with
   ``method="slsqp"`` of SciPy's SLSQP with the exact gradients of the problem,
   preconditioned by a Gauss-Newton Hessian (:meth:`Planner._solve_from`); the most
   promising are then solved to convergence;
3. the best **feasible** result (eqs. 32-35 within :data:`FEAS_TOL`) is kept;
4. if none is feasible: the previous plan shifted by one sample, or on the first
   sample the current setpoints held, clipped into eqs. 32-33; the status says which
   and ``violation`` how far the fallback is from eqs. 34-35.

A returned plan never holds NaN or a setpoint outside eqs. 32-33.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from flightsim.planning import _kernels, sqp
from flightsim.planning.problem import PlanningProblem, _tile

FEAS_TOL = 1e-6

OPTIMAL, FALLBACK_SHIFTED, FALLBACK_HOLD = "optimal", "fallback_shifted", "fallback_hold"


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Solver settings.

    Attributes
    ----------
    method : str
        ``"sqp"``: the compiled SQP of :mod:`flightsim.planning.sqp` (the default);
        ``"slsqp"``: SciPy's SLSQP, the solver before it (kept as a reference).
    max_iter : int
        Iterations per start (0 forces every start to fail: tests of the fallback).
    ftol : float
        SLSQP's stopping tolerance on the cost relative to its value at the start.
    sqp_ftol : float
        The SQP's: its QP's predicted decrease of the cost relative to its value at the start.
    extra_starts : bool
        Add the turned and target-pointing starts when obstacles are known.
    turn_deg : float
        Heading offset of the extra starts.
    screen_iter : int
        SLSQP iterations every start gets before the best are finished (0: finish all).
    sqp_screen_iter : int
        The same for the SQP: one iteration (one QP on the exact Hessian, a real-time
        iteration) already ranks the starts as well as three of SLSQP.
    finish_best : int
        How many screened starts must converge (feasible) before the others are skipped.
    near_share : float
        The extra starts are used only when the obstacle potential is at least this share
        of the cost along the warm start's path.
    """

    method: str = "sqp"
    max_iter: int = 100
    ftol: float = 1e-7
    sqp_ftol: float = 1e-9
    extra_starts: bool = True
    turn_deg: float = 45.0
    screen_iter: int = 3
    sqp_screen_iter: int = 1
    finish_best: int = 1
    near_share: float = 1e-4


@dataclass(frozen=True, slots=True)
class PlanResult:
    """A solve's outcome.

    Attributes
    ----------
    R : ndarray, shape (h_c, 3)
        The setpoint plan; ``R[0]`` is applied now.
    cost : float
    terms : dict
        ``j_r``, ``j_obt``, ``j_tgt`` at ``R``.
    status : str
        ``optimal``, ``fallback_shifted`` or ``fallback_hold``.
    starts : int
        Starts tried; ``feasible_starts`` of them ended feasible.
    feasible_starts : int
    solve_s : float
        Wall time of the solve [s].
    message : str
    violation : float
        How far the returned plan is from eqs. 32-35 (0 when ``optimal``).
    iterations : int
        Solver iterations over all starts (the work of the solve, free of the machine's load).
    """

    R: np.ndarray
    cost: float
    terms: dict
    status: str
    starts: int
    feasible_starts: int
    solve_s: float
    message: str = ""
    violation: float = 0.0
    iterations: int = 0


#: Per channel (speed, heading, z), how close every setpoint of a start must be to those of an
#: earlier one for :meth:`Planner.starts` to drop it [m/s, rad, m].
_SAME_START = np.array([0.5, math.radians(5.0), 2.0])
_SAME_START.flags.writeable = False


def clip_plan(problem: PlanningProblem, R: np.ndarray) -> np.ndarray:
    """Project a plan into eqs. 33 (bounds) then 32 (increments), step by step; no NaN."""
    pre = problem._pre()
    r = np.ascontiguousarray(np.asarray(R, dtype=float).reshape(-1)[:problem.n])
    return _kernels.clip_plan(r, pre["r_prev"], pre["dr_lo"], pre["dr_hi"], pre["r_lo"], pre["r_hi"])


def shifted(prev_plan: np.ndarray | None, problem: PlanningProblem) -> np.ndarray:
    """The previous plan one sample on, its last setpoint held (or the current setpoints)."""
    if prev_plan is None:
        return _tile(problem.r_prev, problem.h_c)
    p = np.asarray(prev_plan, dtype=float).reshape(-1, 3)
    p = np.concatenate((p[1:], p[-1:]))
    if len(p) < problem.h_c:
        p = np.vstack([p, np.repeat(p[-1:], problem.h_c - len(p), axis=0)])
    return p[:problem.h_c].reshape(-1)


class Planner:
    """Solves :class:`PlanningProblem` instances; keeps nothing between samples but what it is given."""

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = config or PlannerConfig()
        if self.config.method not in ("sqp", "slsqp"):
            raise ValueError(f"unknown planner method {self.config.method!r} (sqp or slsqp)")
        if self.config.method == "sqp":
            sqp.warm_up()

    def starts(self, problem: PlanningProblem, warm: np.ndarray) -> list[np.ndarray]:
        warm = clip_plan(problem, warm)
        # Far from every obstacle along the warm path the potential is flat there: the problem is
        # locally the smooth no-obstacle one and the extra starts would all end where warm does.
        if problem.obstacles:
            e = problem._eval(warm)
            near = e["j_obt"] > self.config.near_share * e["f"]
        else:
            near = False
        extra = bool(self.config.extra_starts and near)
        bearing = 0.0
        if extra and problem.target_m is not None:
            mid = problem.target_m[problem.h_p // 2]
            bearing = math.atan2(mid[1] - problem.p0_m[1], mid[0] - problem.p0_m[0])
            th = problem.r_prev[1]
            bearing = th + math.atan2(math.sin(bearing - th), math.cos(bearing - th))
        # The current setpoints held, turned left and right, pointed at the target; each clipped, and
        # those within a few degrees and metres of an earlier one dropped (they end in the same minimum).
        pre = problem._pre()
        S = _kernels.plan_starts(warm, _tile(problem.r_prev, problem.h_c), extra, math.radians(self.config.turn_deg),
                                 extra and problem.target_m is not None, bearing, pre["r_prev"], pre["dr_lo"],
                                 pre["dr_hi"], pre["r_lo"], pre["r_hi"], _SAME_START)
        return list(S)

    @staticmethod
    def _preconditioner(problem: PlanningProblem, R: np.ndarray) -> tuple[np.ndarray, float]:
        f0 = max(1.0, abs(problem.cost(R)))
        w, U = np.linalg.eigh(problem.gauss_newton_hessian(R) / f0)
        w = np.maximum(w, 1e-3 * max(float(w.max()), 1e-12))
        return U / np.sqrt(w), f0

    def _solve_from(self, problem: PlanningProblem, R0: np.ndarray, max_iter: int, speed: bool = True,
                    precond: tuple[np.ndarray, float] | None = None):
        """SLSQP from ``R0`` in preconditioned variables ``R = R0 + T u``.

        ``T`` whitens a Gauss-Newton Hessian of the cost at ``R0`` (eigenvalues floored at
        1e-3 of the largest), so SLSQP's initial identity Hessian is already close to the
        true one: it then needs a handful of iterations where it needed fifty. Bounds
        (eq. 33) become linear constraints in ``u``; only those reachable within the
        increment limits of eq. 32 are kept, the others cannot bind.
        """
        if self.config.method == "sqp":
            out = sqp.solve(problem, R0, max_iter, self.config.sqp_ftol, speed, FEAS_TOL)
            self._iterations += out.iterations
            if not np.all(np.isfinite(out.R)):
                return R0, math.inf, False, out.message
            # The SQP's own measure of eqs. 32, 34 (and 35 with ``speed``) at its last iterate, which
            # is inside eq. 33 by construction: problem.violation(out.R) less a second evaluation.
            viol = out.violation
            # Screening runs stop at their iteration limit: a success there is a feasible point.
            ok = (out.status == sqp.CONVERGED or (out.status == sqp.MAX_ITER and max_iter < self.config.max_iter))
            return out.R, viol, ok and viol <= FEAS_TOL, out.message
        T, f0 = precond if precond is not None else self._preconditioner(problem, R0)
        lo, hi = problem.bounds()
        steps = np.repeat(np.arange(1, problem.h_c + 1), 3)
        r_prev = np.tile(problem.r_prev, problem.h_c)
        i_lo = np.flatnonzero(r_prev + steps * np.tile(problem.dr_lo, problem.h_c) < lo)
        i_hi = np.flatnonzero(r_prev + steps * np.tile(problem.dr_hi, problem.h_c) > hi)
        rng = np.tile(np.maximum(problem.dr_hi - problem.dr_lo, 1e-9), problem.h_c)
        Tb = np.vstack([T[i_lo] / rng[i_lo, None], -T[i_hi] / rng[i_hi, None]])

        def f(u):
            val, g = problem.cost_grad(R0 + T @ u)
            return val / f0, (T.T @ g) / f0

        def c(u):
            R = R0 + T @ u
            return np.concatenate([problem.constraints(R, speed), (R[i_lo] - lo[i_lo]) / rng[i_lo],
                                   (hi[i_hi] - R[i_hi]) / rng[i_hi]])

        def cj(u):
            return np.vstack([problem.constraints_jac(R0 + T @ u, speed) @ T, Tb])

        res = minimize(f, np.zeros(problem.n), jac=True, method="SLSQP",
                       constraints=[{"type": "ineq", "fun": c, "jac": cj}],
                       options={"maxiter": max_iter, "ftol": self.config.ftol})
        self._iterations += int(res.nit)
        R = R0 + T @ res.x
        if not np.all(np.isfinite(R)):
            return R0, math.inf, False, str(res.message)
        viol = problem.violation(R)
        return R, viol, bool(res.success) and viol <= FEAS_TOL, str(res.message)

    def solve(self, problem: PlanningProblem, prev_plan: np.ndarray | None = None) -> PlanResult:
        """Plan for ``problem``; ``prev_plan`` (h_c, 3) is last sample's plan (warm start).

        With several starts, each is first run for ``screen_iter`` iterations; the most
        promising (feasible first, then cheapest) are then solved to convergence in
        turn until ``finish_best`` of them converge feasible.
        """
        t0 = time.perf_counter()
        cfg = self.config
        warm = shifted(prev_plan, problem)
        starts = self.starts(problem, warm) if cfg.max_iter > 0 else []
        best, msgs, n_ok = None, [], 0
        self._iterations = 0
        screen_iter = cfg.sqp_screen_iter if cfg.method == "sqp" else cfg.screen_iter
        if cfg.method == "sqp" and starts:
            # The same screening and finishing as below, in one compiled call (no Python per start).
            R, found, n_ok, self._iterations, st = sqp.multistart(
                problem, np.array(starts), screen_iter, cfg.max_iter, cfg.finish_best, cfg.sqp_ftol, FEAS_TOL)
            best = R if found else None
            msgs = [sqp.MESSAGES[int(s)] for s in st if s >= 0]
            candidates = []
        elif len(starts) > 2 and screen_iter > 0:
            screened = []
            # One preconditioner (at the warm start) serves every screening run: only the
            # ranking matters there, and the finishing run computes its own.
            pre = self._preconditioner(problem, starts[0]) if cfg.method == "slsqp" else None
            for R0 in starts:
                # Screening leaves out the speed bounds (eq. 35), rarely active: a smaller QP.
                R, viol, ok, msg = self._solve_from(problem, R0, screen_iter, speed=False, precond=pre)
                screened.append((viol > 1e-3, problem.cost(R), R))
            screened.sort(key=lambda t: (t[0], t[1]))
            candidates, wanted = [R for _, _, R in screened], cfg.finish_best
        else:
            candidates, wanted = starts, 1  # no obstacle: smooth, the first success is the optimum
        for R0 in candidates:
            R, viol, ok, msg = self._solve_from(problem, R0, cfg.max_iter)
            msgs.append(msg)
            if ok:
                n_ok += 1
                if best is None or problem.cost(R) < problem.cost(best):
                    best = R
                if n_ok >= wanted:
                    break  # the others are the less promising; a failure moves on to the next
        status = OPTIMAL
        if best is None:
            # No start converged feasible: last sample's plan one step on (it was chosen with
            # a horizon one step shorter, so eqs. 34-35 may now be violated at its end), or,
            # on the first sample, the current setpoints; both inside eqs. 32-33.
            if prev_plan is not None:
                best, status = clip_plan(problem, warm), FALLBACK_SHIFTED
            else:
                best, status = clip_plan(problem, np.tile(problem.r_prev, problem.h_c)), FALLBACK_HOLD
        terms = problem.terms(best)
        return PlanResult(best.reshape(problem.h_c, 3), float(sum(terms.values())), terms, status,
                          len(starts), n_ok, time.perf_counter() - t0,
                          "; ".join(sorted(set(msgs))) if msgs else "no solver run (max_iter = 0)",
                          problem.violation(best), self._iterations)
