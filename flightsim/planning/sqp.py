"""A tailored SQP for :class:`~flightsim.planning.problem.PlanningProblem` (paper eqs. 25-35), compiled.

Each iteration at the plan ``R`` (shape (n,), ``n = 3 h_c``):

1. the cost ``j`` of eq. 25 and its gradient, the constraints of eqs. 32, 34, 35 as
   ``g(R) >= 0`` and their Jacobian (the kernels of :mod:`flightsim.planning._kernels`,
   the very functions the SLSQP path evaluates);
2. the **exact Hessian of the Lagrangian** ``j - sum_i lambda_i g_i`` (:func:`lagrangian_hessian`):
   setpoint weighting (eq. 26), the target (eqs. 30-31) and obstacle (eq. 27) terms'
   Hessians in the positions seen through the position Jacobian, the curvature of the
   motion equations themselves (heading enters the positions through cos/sin: for the
   heading channel that term is larger than all the others), the sensor ellipsoid
   (eq. 34) and the speed bounds (eq. 35), each weighted by its multiplier from the
   previous QP; its eigenvalues are then made positive (the obstacle potential is not
   convex) so that every QP is strictly convex;
3. the QP ``min 1/2 d^T H d + grad^T d`` subject to the linearized eqs. 32, 34, 35 and the
   bounds of eq. 33, solved by the dual active-set method of Goldfarb and Idnani
   (:func:`qp_dual_active_set`), first tried on the last iteration's active set (near
   convergence it no longer changes, and one linear solve settles the QP); a dense
   primal-dual interior point method (:func:`qp_ipm`) is kept as its cross-check in the
   tests;
4. a backtracking line search on the l1 merit function ``j / j0 + nu sum max(0, -g_i)``
   (the bounds of eq. 33 hold at every iterate); where the Hessian had to be convexified
   and the full step is accepted, the step is doubled while the merit keeps falling (up
   to :data:`EXTRAPOLATIONS` times): along a direction of negative curvature the mirrored
   model under-estimates how far the cost keeps decreasing, and full steps alone crept
   along such valleys for hundreds of iterations (issue 13).

It stops when the QP's predicted decrease is below ``ftol`` (relative to the cost at the
start) at a point feasible within :data:`flightsim.planning.mpc.FEAS_TOL`. Everything
runs inside one compiled function, and so does the planner's multi-start
(:func:`multistart`): no Python call per iteration or per start (the SLSQP path spends
most of its time in those). A screening run of one iteration from each start is a
real-time iteration in the sense of Diehl et al. (one QP on the exact Hessian).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightsim.planning import _kernels
from flightsim.planning.problem import PlanningProblem

#: Doublings of a full step tried where the Hessian was convexified (:func:`_sqp`, step 4).
EXTRAPOLATIONS = 6

# Status codes of :func:`_sqp`.
CONVERGED, MAX_ITER, QP_FAILED, LINE_SEARCH_FAILED, NOT_FINITE = 0, 1, 2, 3, 4
MESSAGES = {CONVERGED: "SQP converged", MAX_ITER: "SQP iteration limit reached",
            QP_FAILED: "QP subproblem infeasible or not converged",
            LINE_SEARCH_FAILED: "line search failed", NOT_FINITE: "non-finite cost or constraints"}


@njit(cache=True)
def lagrangian_hessian(R, y, P, Jx, Jy, Jz, phi2, lam3, target, has_target, eps, O, Minv, coef,
                       has_sensor, sc, sQ, speed, ref, ts, mu_sens, mu_lo, mu_hi, trap, wind):
    """Exact Hessian of ``j(R) - sum_i mu_i g_i(R)``, shape (n, n).

    Parameters
    ----------
    R : ndarray, shape (n,)
    y, P, Jx, Jy, Jz : the trajectory at ``R`` from :func:`_kernels.evaluate`, shapes
        (h_p+1, 3), (h_p, 3), (h_p, n) x 3
    mu_sens, mu_lo, mu_hi : ndarray, shape (h_p,)
        Multipliers of eq. 34 and of the lower and upper rows of eq. 35 (the linear
        eq. 32 adds no curvature).
    trap, wind : the position update and the along-track disturbance ``[b, w_n, w_e]``
        (:func:`_kernels.evaluate`).
    Other arguments as in :func:`_kernels.evaluate` and :func:`_kernels.constraints`.
    """
    n = R.shape[0]
    h_c = n // 3
    h_p = P.shape[0]
    H = np.zeros((n, n))
    # eq. 26: 2 D^T Lambda D, D the first difference over the control horizon.
    for i in range(h_c):
        for c in range(3):
            k = 3 * i + c
            H[k, k] += 2.0 * lam3[c]
            if i > 0:
                H[k - 3, k - 3] += 2.0 * lam3[c]
                H[k - 3, k] -= 2.0 * lam3[c]  # upper triangle; mirrored at the end
    # Gradient gL (h_p, 3) and Hessian W (h_p, 3, 3) of the Lagrangian in the positions.
    gL = np.zeros((h_p, 3))
    W = np.zeros((h_p, 3, 3))
    for t in range(h_p):
        if has_target:  # eqs. 30-31 (smoothed norm)
            d0 = P[t, 0] - target[t, 0]
            d1 = P[t, 1] - target[t, 1]
            d2 = P[t, 2] - target[t, 2]
            nrm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + eps * eps)
            d = (d0, d1, d2)
            for a in range(3):
                gL[t, a] += d[a] / nrm
                for b in range(3):
                    W[t, a, b] += ((1.0 if a == b else 0.0) - d[a] * d[b] / (nrm * nrm)) / nrm
        for o in range(O.shape[0]):  # eq. 27
            x0 = P[t, 0] - O[o, t, 0]
            x1 = P[t, 1] - O[o, t, 1]
            x2 = P[t, 2] - O[o, t, 2]
            m = Minv[o, t]
            mc = (m[0, 0] * x0 + m[0, 1] * x1 + m[0, 2] * x2, m[1, 0] * x0 + m[1, 1] * x1 + m[1, 2] * x2,
                  m[2, 0] * x0 + m[2, 1] * x1 + m[2, 2] * x2)
            V = coef[o, t] * math.exp(-0.5 * (x0 * mc[0] + x1 * mc[1] + x2 * mc[2]))
            for a in range(3):
                gL[t, a] -= V * mc[a]
                for b in range(3):
                    W[t, a, b] += V * (mc[a] * mc[b] - m[a, b])
        if has_sensor and mu_sens[t] != 0.0:  # eq. 34: g = 1 - e^T Q e, -mu g adds mu (e^T Q e)
            e0 = P[t, 0] - sc[0]
            e1 = P[t, 1] - sc[1]
            e2 = P[t, 2] - sc[2]
            for a in range(3):
                gL[t, a] += 2.0 * mu_sens[t] * (sQ[a, 0] * e0 + sQ[a, 1] * e1 + sQ[a, 2] * e2)
                for b in range(3):
                    W[t, a, b] += 2.0 * mu_sens[t] * sQ[a, b]
    # sum_t J_t^T W_t J_t
    WJ = np.empty((3, n))
    for t in range(h_p):
        for a in range(3):
            for k in range(n):
                WJ[a, k] = W[t, a, 0] * Jx[t, k] + W[t, a, 1] * Jy[t, k] + W[t, a, 2] * Jz[t, k]
        for k in range(n):  # the upper triangle; mirrored at the end
            jx, jy, jz = Jx[t, k], Jy[t, k], Jz[t, k]
            for l in range(k, n):
                H[k, l] += jx * WJ[0, l] + jy * WJ[1, l] + jz * WJ[2, l]
    # Curvature of the motion equations: [x, y]_t = p0 + sum_j w_tj v_j with v_j = (s_j + a(theta_j)) u_j,
    # a = b + w_n cos + w_e sin, s_j = a_j R + ., theta_j = b_j R + .; w_tj = ts for j <= t (eq. 11) or
    # ts (1/2 at j = 0 and j = t + 1, 1 between) for the trapezoid. v_j is weighted by G_j = sum_t w_tj gL_t:
    # d2v/ds dtheta = u_perp, d2v/dtheta2 = -(s + 2 a - b) u + 2 a' u_perp (a' = da/dtheta).
    b0, wn, we = wind[0], wind[1], wind[2]
    Sx = 0.0
    Sy = 0.0
    for j in range(h_p, -1, -1):
        if j < h_p:
            Sx += gL[j, 0]
            Sy += gL[j, 1]
        if trap:
            Gx = Sx + (0.5 * gL[j - 1, 0] if j >= 1 else -0.5 * Sx)
            Gy = Sy + (0.5 * gL[j - 1, 1] if j >= 1 else -0.5 * Sy)
        else:
            Gx, Gy = Sx, Sy
        if Gx == 0.0 and Gy == 0.0:
            continue
        s, th = y[j, 0], y[j, 1]
        c, sn = math.cos(th), math.sin(th)
        a = b0 + wn * c + we * sn
        da = -wn * sn + we * c
        cab = ts * (Gy * c - Gx * sn)
        cbb = ts * (-(s + 2.0 * a - b0) * (Gx * c + Gy * sn) + 2.0 * da * (Gy * c - Gx * sn))
        ra, rb = 3 * j, 3 * j + 1
        for k in range(n):
            ak, bk = phi2[ra, k], phi2[rb, k]
            if ak == 0.0 and bk == 0.0:
                continue
            for l in range(k, n):
                H[k, l] += cab * (ak * phi2[rb, l] + bk * phi2[ra, l]) + cbb * bk * phi2[rb, l]
    # eq. 35: g_lo = (S^2 - s_lo^2) / ref, g_hi = (s_hi^2 - S^2) / ref, S^2 = s^2 + zdot^2.
    if speed:
        for t in range(h_p):
            w = 2.0 * (mu_lo[t] - mu_hi[t]) / ref
            if w == 0.0:
                continue
            rs, rz1, rz0 = 3 * (t + 1), 3 * (t + 1) + 2, 3 * t + 2
            for k in range(n):
                ak = phi2[rs, k]
                bk = (phi2[rz1, k] - phi2[rz0, k]) / ts
                for l in range(k, n):
                    H[k, l] -= w * (ak * phi2[rs, l] + bk * (phi2[rz1, l] - phi2[rz0, l]) / ts)
    for k in range(n):
        for l in range(k):
            H[k, l] = H[l, k]
    return H


@njit(cache=True)
def _cholesky(K):
    """Lower Cholesky factor of a symmetric matrix; ``(L, ok)``, ``ok`` False if not positive definite."""
    n = K.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = K[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return L, False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = K[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return L, True


@njit(cache=True)
def _chol_apply(L, rhs):
    """``(L L^T)^-1 rhs``."""
    n = L.shape[0]
    x = rhs.copy()
    for i in range(n):
        s = x[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


@njit(cache=True)
def _cholesky_solve(K, rhs):
    """Solve ``K x = rhs`` for symmetric positive definite ``K``; returns ``(x, ok)``."""
    L, ok = _cholesky(K)
    if not ok:
        return rhs.copy(), False
    return _chol_apply(L, rhs), True


@njit(cache=True)
def convexify(H):
    """``H`` itself if positive definite (a Cholesky factor exists: the usual case near a
    minimum), else its eigenvalues mirrored where negative and floored at 1e-8 of the
    largest: the obstacle potential is concave on its flanks and the motion equations'
    curvature has either sign, and a mirrored Hessian still measures how fast the cost
    turns along each direction, which a shift of the diagonal would not."""
    return _convexified(H)[0]


@njit(cache=True)
def _convexified(H):
    """:func:`convexify` and whether ``H`` was positive definite already."""
    n = H.shape[0]
    _L, ok = _cholesky(H)
    if ok:
        return H, True
    w, U = np.linalg.eigh(H)
    wmax = 0.0
    for k in range(n):
        wmax = max(wmax, abs(w[k]))
    floor = max(1e-8 * wmax, 1e-12)
    for k in range(n):
        w[k] = max(abs(w[k]), floor)
    K = np.empty((n, n))
    for a in range(n):
        for b in range(a, n):
            acc = 0.0
            for k in range(n):
                acc += U[a, k] * w[k] * U[b, k]
            K[a, b] = acc
            K[b, a] = acc
    return K, False


@njit(cache=True)
def qp_ipm(H, q, G, h, max_iter, tol):
    """``min 1/2 x^T H x + q^T x`` s.t. ``G x >= h``; primal-dual interior point (Mehrotra).

    Parameters
    ----------
    H : ndarray, shape (n, n), symmetric positive definite
    q : ndarray, shape (n,)
    G : ndarray, shape (m, n); rows with few non-zeros are cheap
    h : ndarray, shape (m,)

    Returns
    -------
    x : ndarray, shape (n,)
    z : ndarray, shape (m,)
        Multipliers (>= 0).
    ok : bool
        Residuals and complementarity below ``tol`` within ``max_iter`` Newton steps (an
        infeasible QP never gets there).
    """
    n = H.shape[0]
    m = G.shape[0]
    # Sparsity of each row: the increment and bound rows have one or two entries.
    nnz = np.zeros(m, dtype=np.int64)
    idx = np.zeros((m, n), dtype=np.int64)
    for i in range(m):
        c = 0
        for k in range(n):
            if G[i, k] != 0.0:
                idx[i, c] = k
                c += 1
        nnz[i] = c
    x = np.zeros(n)
    s = np.empty(m)
    z = np.ones(m)
    for i in range(m):
        gx = -h[i]
        s[i] = max(gx, 1.0)
    qn = 1.0
    for k in range(n):
        qn = max(qn, abs(q[k]))
    rd = np.empty(n)
    rp = np.empty(m)
    Gx = np.empty(m)
    dx = np.empty(n)
    ds = np.empty(m)
    dz = np.empty(m)
    for it in range(max_iter):
        # residuals
        for k in range(n):
            acc = q[k]
            for l in range(n):
                acc += H[k, l] * x[l]
            rd[k] = acc
        for i in range(m):
            acc = 0.0
            for c in range(nnz[i]):
                acc += G[i, idx[i, c]] * x[idx[i, c]]
            Gx[i] = acc
            rp[i] = acc - s[i] - h[i]
            for c in range(nnz[i]):
                rd[idx[i, c]] -= G[i, idx[i, c]] * z[i]
        mu = 0.0
        for i in range(m):
            mu += s[i] * z[i]
        mu /= m
        rdn = 0.0
        for k in range(n):
            rdn = max(rdn, abs(rd[k]))
        rpn = 0.0
        for i in range(m):
            rpn = max(rpn, abs(rp[i]))
        if rdn <= tol * qn and rpn <= tol and mu <= tol:
            return x, z, True
        # K = H + G^T diag(z / s) G
        K = H.copy()
        for i in range(m):
            w = z[i] / s[i]
            for a in range(nnz[i]):
                ka = idx[i, a]
                ga = w * G[i, ka]
                for b in range(nnz[i]):
                    K[ka, idx[i, b]] += ga * G[i, idx[i, b]]
        sigma_mu = 0.0
        for phase in range(2):
            # rc = complementarity target; phase 0 affine, phase 1 Mehrotra corrector
            rhs = -rd
            for i in range(m):
                if phase == 0:
                    rc = -s[i] * z[i]
                else:
                    rc = -s[i] * z[i] - ds[i] * dz[i] + sigma_mu
                t = (rc - z[i] * rp[i]) / s[i]
                for c in range(nnz[i]):
                    rhs[idx[i, c]] += G[i, idx[i, c]] * t
                ds[i] = rc  # stash rc until dx is known
            sol, ok = _cholesky_solve(K, rhs)
            if not ok:
                return x, z, False
            for k in range(n):
                dx[k] = sol[k]
            for i in range(m):
                rc = ds[i]
                acc = 0.0
                for c in range(nnz[i]):
                    acc += G[i, idx[i, c]] * dx[idx[i, c]]
                ds[i] = acc + rp[i]
                dz[i] = (rc - z[i] * ds[i]) / s[i]
            a_p = 1.0
            a_d = 1.0
            for i in range(m):
                if ds[i] < 0.0:
                    a_p = min(a_p, -s[i] / ds[i])
                if dz[i] < 0.0:
                    a_d = min(a_d, -z[i] / dz[i])
            if phase == 0:
                a = min(a_p, a_d)
                mu_aff = 0.0
                for i in range(m):
                    mu_aff += (s[i] + a * ds[i]) * (z[i] + a * dz[i])
                mu_aff /= m
                sigma = (mu_aff / mu) ** 3 if mu > 0.0 else 0.0
                sigma_mu = sigma * mu
        a_p = min(1.0, 0.99 * a_p)
        a_d = min(1.0, 0.99 * a_d)
        for k in range(n):
            x[k] += a_p * dx[k]
        for i in range(m):
            s[i] += a_p * ds[i]
            z[i] += a_d * dz[i]
        if not np.isfinite(mu) or mu > 1e30:
            return x, z, False
    return x, z, False


@njit(cache=True)
def _spd_inverse(H):
    """Inverse of a symmetric positive definite matrix via Cholesky; ``(Hinv, ok)``."""
    n = H.shape[0]
    Hinv = np.empty((n, n))
    L, ok = _cholesky(H)
    if not ok:
        return Hinv, False
    e = np.zeros(n)
    for k in range(n):
        e[:] = 0.0
        e[k] = 1.0
        Hinv[:, k] = _chol_apply(L, e)
    return Hinv, True


@njit(cache=True)
def _ghrow(GH, have, Hinv, G, i):
    if not have[i]:
        n = Hinv.shape[0]
        for k in range(n):
            acc = 0.0
            for l in range(n):
                if G[i, l] != 0.0:
                    acc += Hinv[k, l] * G[i, l]
            GH[i, k] = acc
        have[i] = True


@njit(cache=True)
def qp_dual_active_set(H, q, G, h, max_iter, tol, guess):
    """``min 1/2 x^T H x + q^T x`` s.t. ``G x >= h``: the dual active-set method of Goldfarb and
    Idnani (1983), with the projections recomputed from ``H^-1`` at each step (the active set
    holds a handful of constraints, so that is cheaper than updating factorizations).

    It starts at the unconstrained minimum and adds the most violated constraint at a time,
    dropping those whose multiplier would turn negative; every iterate is dual feasible, so
    the first primal-feasible one is the optimum. Before that, the active set ``guess`` (the
    last SQP iteration's, which rarely changes near convergence) is tried: if its equality
    constrained solution is primal feasible with non-negative multipliers it satisfies the
    KKT conditions of this strictly convex QP, hence is its solution.

    Parameters
    ----------
    H : ndarray, shape (n, n), symmetric positive definite
    q : ndarray, shape (n,)
    G : ndarray, shape (m, n)
    h : ndarray, shape (m,)
    max_iter : int
    tol : float
        Feasibility tolerance on ``G x - h`` relative to each row's norm.
    guess : ndarray of bool, shape (m,)
        Constraints believed active.

    Returns
    -------
    x : ndarray, shape (n,)
    z : ndarray, shape (m,)
        Multipliers (>= 0, zero off the active set).
    ok : bool
        False if the QP is infeasible (or the iteration limit is hit).
    """
    n = H.shape[0]
    m = G.shape[0]
    z = np.zeros(m)
    Hinv, ok = _spd_inverse(H)
    if not ok:
        return np.zeros(n), z, False
    # Row i of GH is (Hinv n_i)^T, computed when constraint i is first needed (most never are).
    GH = np.empty((m, n))
    have = np.zeros(m, dtype=np.bool_)
    x0 = -(Hinv @ q)
    rn = np.empty(m)
    for i in range(m):
        acc = 0.0
        for k in range(n):
            acc += G[i, k] * G[i, k]
        rn[i] = math.sqrt(max(acc, 1e-300))
    # --- warm start: the guessed active set's KKT point --------------------------------
    ng = 0
    for i in range(m):
        if guess[i]:
            ng += 1
    if 0 < ng <= n:
        A = np.empty(ng, dtype=np.int64)
        c = 0
        for i in range(m):
            if guess[i]:
                A[c] = i
                c += 1
        M = np.empty((ng, ng))
        v = np.empty(ng)
        for a in range(ng):
            _ghrow(GH, have, Hinv, G, A[a])
        for a in range(ng):
            v[a] = h[A[a]] - G[A[a]] @ x0
            for b in range(ng):
                M[a, b] = GH[A[a]] @ G[A[b]]
        u, ok = _cholesky_solve(M, v)
        if ok:
            good = True
            for a in range(ng):
                if u[a] < -1e-12:
                    good = False
            if good:
                x = x0.copy()
                for a in range(ng):
                    x += u[a] * GH[A[a]]
                for i in range(m):
                    if (G[i] @ x - h[i]) / rn[i] < -tol:
                        good = False
                        break
                if good:
                    for a in range(ng):
                        z[A[a]] = max(u[a], 0.0)
                    return x, z, True
    # --- cold: Goldfarb-Idnani from the unconstrained minimum --------------------------
    x = x0
    sl = G @ x - h
    active = np.empty(n, dtype=np.int64)
    u = np.zeros(n + 1)
    nact = 0
    Mq = np.empty((n, n))
    for outer in range(max_iter):
        p = -1
        worst = -tol
        for i in range(m):
            viol = sl[i] / rn[i]
            if viol < worst:
                worst = viol
                p = i
        if p < 0:
            for j in range(nact):
                z[active[j]] = u[j]
            return x, z, True
        if nact >= n:
            return x, z, False
        up = 0.0
        np_ = G[p]
        _ghrow(GH, have, Hinv, G, p)
        hn = GH[p]
        for inner in range(max_iter):
            # r = (N^T Hinv N)^-1 N^T Hinv n_p ; step = Hinv n_p - Hinv N r
            r = np.zeros(nact)
            if nact > 0:
                v = np.empty(nact)
                for a in range(nact):
                    v[a] = hn @ G[active[a]]
                r, ok = _cholesky_solve(Mq[:nact, :nact].copy(), v)
                if not ok:
                    return x, z, False
            step = hn.copy()
            for a in range(nact):
                step -= r[a] * GH[active[a]]
            zn = step @ np_
            t1 = np.inf
            l = -1
            for a in range(nact):
                if r[a] > 1e-14 and u[a] / r[a] < t1:
                    t1 = u[a] / r[a]
                    l = a
            full = zn > 1e-12 * max(1.0, np_ @ hn)
            t2 = -sl[p] / zn if full else np.inf
            t = min(t1, t2)
            if not np.isfinite(t):
                return x, z, False  # infeasible
            if full:
                x = x + t * step
                sl += t * (G @ step)
            for a in range(nact):
                u[a] -= t * r[a]
            up += t
            if full and t2 <= t1:
                for a in range(nact):
                    Mq[a, nact] = Mq[nact, a] = GH[active[a]] @ np_
                Mq[nact, nact] = hn @ np_
                active[nact] = p
                u[nact] = up
                nact += 1
                break
            # drop constraint l
            for a in range(l, nact - 1):
                active[a] = active[a + 1]
                u[a] = u[a + 1]
            for a in range(l, nact - 1):
                for b in range(nact):
                    Mq[a, b] = Mq[a + 1, b]
            for b in range(l, nact - 1):
                for a in range(nact - 1):
                    Mq[a, b] = Mq[a, b + 1]
            nact -= 1
        else:
            return x, z, False
    return x, z, False


@njit(cache=True)
def _merit(f, f0, g, nu):
    v = 0.0
    for i in range(g.shape[0]):
        if g[i] < 0.0:
            v -= g[i]
    return f / f0 + nu * v, v


@njit(cache=True)
def _sqp(R0, lo, hi, rng, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv, coef,
         dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi, max_iter, ftol, feas_tol, trap, wind):
    """The SQP of the module docstring from ``R0`` (inside eq. 33); returns
    ``(R, status, iterations, max violation of eqs. 32, 34, 35)``."""
    n = R0.shape[0]
    h_p = y_free.shape[0] - 1
    R = R0.copy()
    for k in range(n):
        R[k] = min(max(R[k], lo[k]), hi[k])
    y, P, Jx, Jy, Jz, dr, j_r, j_tgt, j_obt, grad = _kernels.evaluate(
        R, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv, coef, trap, wind)
    f = j_r + j_tgt + j_obt
    f0 = max(1.0, abs(f))
    g, Jg = _kernels.constraints(y, P, Jx, Jy, Jz, dr, dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi, ts,
                                 phi2, True)
    mg = g.shape[0]
    m = mg + 2 * n
    ref = shi * shi
    mu_sens = np.zeros(h_p)
    mu_lo = np.zeros(h_p)
    mu_hi = np.zeros(h_p)
    nu = 1.0
    G = np.zeros((m, n))
    hq = np.empty(m)
    guess = np.zeros(m, dtype=np.bool_)
    off_s = 2 * n
    off_v = off_s + (h_p if has_sensor else 0)
    status = MAX_ITER
    it = 0
    n_eval = 1
    for it in range(1, max_iter + 1):
        if not np.isfinite(f):
            status = NOT_FINITE
            break
        H = lagrangian_hessian(R, y, P, Jx, Jy, Jz, phi2, lam3, target, has_target, eps, O, Minv, coef,
                               has_sensor, sc, sQ, speed, ref, ts, mu_sens, mu_lo, mu_hi, trap, wind) / f0
        H, convex = _convexified(H)
        q = grad / f0
        for i in range(mg):
            for k in range(n):
                G[i, k] = Jg[i, k]
            hq[i] = -g[i]
        for k in range(n):  # eq. 33 in units of the increment range: rows of order one
            G[mg + k, k] = 1.0 / rng[k]
            hq[mg + k] = (lo[k] - R[k]) / rng[k]
            G[mg + n + k, k] = -1.0 / rng[k]
            hq[mg + n + k] = (R[k] - hi[k]) / rng[k]
        d, z, ok = qp_dual_active_set(H, q, G, hq, 4 * m, 1e-12, guess)
        for i in range(m):
            guess[i] = z[i] > 0.0
        if not ok:
            status = QP_FAILED
            break
        for t in range(h_p):
            if has_sensor:
                mu_sens[t] = z[off_s + t]
            if speed:
                mu_lo[t] = z[off_v + t]
                mu_hi[t] = z[off_v + h_p + t]
        pred = 0.0
        for k in range(n):
            pred += q[k] * d[k]
        curv = 0.0
        for a in range(n):
            for b in range(n):
                curv += d[a] * H[a, b] * d[b]
        gmin = 0.0
        for i in range(mg):
            gmin = min(gmin, g[i])
        if -gmin <= feas_tol and abs(pred) + 0.5 * curv <= ftol:
            status = CONVERGED
            break
        zmax = 0.0
        for i in range(mg):
            zmax = max(zmax, z[i])
        nu = max(nu, 1.5 * zmax)
        m0, v0 = _merit(f, f0, g, nu)
        slope = pred - nu * v0
        alpha = 1.0
        accepted = False
        for _ in range(30):
            n_eval += 1
            Rt = R + alpha * d
            for k in range(n):
                Rt[k] = min(max(Rt[k], lo[k]), hi[k])
            yt, Pt, Jxt, Jyt, Jzt, drt, a1, a2, a3, gradt = _kernels.evaluate(
                Rt, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv, coef, trap, wind)
            ft = a1 + a2 + a3
            gt, _Jgt = _kernels.constraints(yt, Pt, Jxt, Jyt, Jzt, drt, dr_lo, dr_hi, has_sensor, sc, sQ, speed,
                                           slo, shi, ts, phi2, False)
            mt, _vt = _merit(ft, f0, gt, nu)
            if np.isfinite(mt) and mt <= m0 + 1e-4 * alpha * min(slope, 0.0):
                accepted = True
                break
            alpha *= 0.5
        if accepted and not convex and alpha == 1.0:
            # Where the Hessian was convexified the cost curves down along the step more than
            # the model (its curvature mirrored) says: a full step is then too short (a crawl of
            # hundreds of iterations along such a valley). Longer steps while the merit keeps falling.
            for _ in range(EXTRAPOLATIONS):
                a2 = 2.0 * alpha
                R2 = R + a2 * d
                for k in range(n):
                    R2[k] = min(max(R2[k], lo[k]), hi[k])
                e2 = _kernels.evaluate(R2, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O,
                                       Minv, coef, trap, wind)
                f2 = e2[6] + e2[7] + e2[8]
                g2, _Jg2 = _kernels.constraints(e2[0], e2[1], e2[2], e2[3], e2[4], e2[5], dr_lo, dr_hi, has_sensor,
                                                sc, sQ, speed, slo, shi, ts, phi2, False)
                n_eval += 1
                m2, _v2 = _merit(f2, f0, g2, nu)
                if not (np.isfinite(m2) and m2 < mt):
                    break
                alpha, mt, Rt, ft = a2, m2, R2, f2
                yt, Pt, Jxt, Jyt, Jzt, drt, gradt = e2[0], e2[1], e2[2], e2[3], e2[4], e2[5], e2[9]
        if not accepted:
            # No decrease along the step: at the precision of the merit function the point
            # is stationary if it is feasible (a converged plan), else the start failed.
            status = CONVERGED if -gmin <= feas_tol and abs(pred) <= 1e3 * ftol else LINE_SEARCH_FAILED
            break
        R, y, P, Jx, Jy, Jz, dr, f, grad = Rt, yt, Pt, Jxt, Jyt, Jzt, drt, ft, gradt
        g, Jg = _kernels.constraints(y, P, Jx, Jy, Jz, dr, dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi, ts,
                                     phi2, True)
    viol = 0.0
    for i in range(g.shape[0]):
        viol = max(viol, -g[i])
    return R, status, it, viol, n_eval


@njit(cache=True)
def _multistart(starts, screen_iter, max_iter, finish_best, lo, hi, rng, y_free, phi2, p0, dist, ts, r_prev, lam3,
                target, has_target, eps, O, Minv, coef, dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi, ftol,
                feas_tol, trap, wind):
    """The planner's multi-start (:meth:`flightsim.planning.mpc.Planner.solve`) in one compiled call.

    With more than two starts each gets ``screen_iter`` iterations without eq. 35, and they
    are finished in order (those within 1e-3 of feasible first, then by cost) until
    ``finish_best`` converge feasible; with two or fewer (no obstacle felt: the problem is
    smooth) they are finished in turn until one does. Returns ``(R, found, n_ok, iterations,
    statuses)``, ``statuses[i]`` the finishing status of start ``i`` (-1: not finished).
    """
    k, n = starts.shape
    statuses = np.full(k, -1, dtype=np.int64)
    total = 0
    cand = starts.copy()
    order = np.arange(k)
    wanted = 1
    if k > 2 and screen_iter > 0:
        keys = np.empty(k)
        bad = np.empty(k, dtype=np.bool_)
        for i in range(k):
            R, st, it, viol, _ne = _sqp(starts[i], lo, hi, rng, y_free, phi2, p0, dist, ts, r_prev, lam3, target,
                                       has_target, eps, O, Minv, coef, dr_lo, dr_hi, has_sensor, sc, sQ, False, slo,
                                       shi, screen_iter, ftol, feas_tol, trap, wind)
            total += it
            cand[i] = R
            bad[i] = viol > 1e-3
            e = _kernels.evaluate(R, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv,
                                  coef, trap, wind)
            keys[i] = e[6] + e[7] + e[8]
        # within 1e-3 of feasible (eqs. 32, 34) first, then cheapest; stable, like Python's sort
        order = np.argsort(keys, kind="mergesort")
        good_first = np.empty(k, dtype=np.int64)
        c = 0
        for flag in (False, True):
            for j in order:
                if bad[j] == flag:
                    good_first[c] = j
                    c += 1
        order = good_first
        wanted = finish_best
    best = np.empty(n)
    best_f = np.inf
    found = False
    n_ok = 0
    for j in order:
        R, st, it, viol, _ne = _sqp(cand[j], lo, hi, rng, y_free, phi2, p0, dist, ts, r_prev, lam3, target,
                                   has_target, eps, O, Minv, coef, dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi,
                                   max_iter, ftol, feas_tol, trap, wind)
        total += it
        statuses[j] = st
        if st == CONVERGED and viol <= feas_tol:
            n_ok += 1
            e = _kernels.evaluate(R, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv,
                                  coef, trap, wind)
            f = e[6] + e[7] + e[8]
            if not found or f < best_f:
                best[:] = R
                best_f = f
                found = True
            if n_ok >= wanted:
                break
    return best, found, n_ok, total, statuses


def multistart(problem: PlanningProblem, starts: np.ndarray, screen_iter: int, max_iter: int, finish_best: int,
               ftol: float = 1e-9, feas_tol: float = 1e-6):
    """:func:`_multistart` on ``problem`` from ``starts`` (shape (k, n), inside eq. 33)."""
    pre = problem._pre()
    return _multistart(
        np.ascontiguousarray(starts, dtype=float), int(screen_iter), int(max_iter), int(finish_best), pre["lo"],
        pre["hi"], pre["rng"], pre["y_free"], pre["phi2"], pre["p0_m"], pre["dist_m"], float(problem.ts_s),
        pre["r_prev"], pre["lam3"], pre["target"], problem.target_m is not None, float(problem.eps_m), pre["O"],
        pre["Minv"], pre["coef"], pre["dr_lo"], pre["dr_hi"], problem.sensor_Qinv is not None, pre["sc"], pre["sQ"],
        bool(pre["has_speed"]), float(problem.speed_lo_mps), pre["speed_hi"], float(ftol), float(feas_tol),
        bool(problem.trapezoid), pre["wind"])


@dataclass(frozen=True, slots=True)
class SQPResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    R : ndarray, shape (n,)
    status : int
        One of ``CONVERGED``, ``MAX_ITER``, ``QP_FAILED``, ``LINE_SEARCH_FAILED``, ``NOT_FINITE``.
    iterations : int
    violation : float
        Largest violation of the scaled eqs. 32, 34, 35 at ``R`` (eq. 33 always holds).
    evaluations : int
        Cost evaluations (one per iteration plus the line search's backtracking).
    """

    R: np.ndarray
    status: int
    iterations: int
    violation: float
    evaluations: int = 0

    @property
    def message(self) -> str:
        return MESSAGES[self.status]


def solve(problem: PlanningProblem, R0: np.ndarray, max_iter: int = 50, ftol: float = 1e-9, speed: bool = True,
          feas_tol: float = 1e-6) -> SQPResult:
    """Run the SQP on ``problem`` from ``R0`` (shape (n,)).

    ``speed=False`` leaves eq. 35 out (screening starts, as the SLSQP path does);
    ``ftol`` bounds the QP's predicted decrease of ``j / max(1, |j(R0)|)`` at the end.
    """
    pre = problem._pre()
    R, status, it, viol, n_eval = _sqp(
        np.ascontiguousarray(R0, dtype=float), pre["lo"], pre["hi"], pre["rng"], pre["y_free"], pre["phi2"],
        pre["p0_m"], pre["dist_m"], float(problem.ts_s), pre["r_prev"], pre["lam3"], pre["target"],
        problem.target_m is not None, float(problem.eps_m), pre["O"], pre["Minv"], pre["coef"],
        pre["dr_lo"], pre["dr_hi"], problem.sensor_Qinv is not None, pre["sc"], pre["sQ"],
        bool(speed and pre["has_speed"]), float(problem.speed_lo_mps), pre["speed_hi"], int(max_iter), float(ftol),
        float(feas_tol), bool(problem.trapezoid), pre["wind"])
    return SQPResult(R, int(status), int(it), float(viol), int(n_eval))


_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's cache) the SQP now, so that no solve pays for it."""
    global _WARM
    if _WARM:
        return
    _kernels.warm_up()
    h_c, h_p = 1, 2
    n = 3 * h_c
    phi = np.zeros((h_p + 1, 3, n))
    for t in range(1, h_p + 1):
        phi[t, :, :] = np.eye(3)
    p = PlanningProblem(ts_s=1.0, h_c=h_c, h_p=h_p, y_free=np.zeros((h_p + 1, 3)), phi=phi, p0_m=np.zeros(3),
                        dist_m=np.zeros((h_p, 3)), r_prev=np.array([20.0, 0.0, -400.0]),
                        r_lo=np.array([17.0, -3.0, -4000.0]), r_hi=np.array([32.0, 3.0, -30.0]),
                        dr_lo=-np.ones(3), dr_hi=np.ones(3), lam=np.ones(3), target_m=np.ones((h_p, 3)),
                        sensor_center_m=np.zeros(3), sensor_Qinv=np.eye(3) * 1e-6, speed_lo_mps=17.0,
                        speed_hi_mps=32.0)
    for trap in (False, True):
        q = PlanningProblem(**{**{f: getattr(p, f) for f in ("ts_s", "h_c", "h_p", "y_free", "phi", "p0_m", "dist_m",
                                                             "r_prev", "r_lo", "r_hi", "dr_lo", "dr_hi", "lam",
                                                             "target_m", "sensor_center_m", "sensor_Qinv",
                                                             "speed_lo_mps", "speed_hi_mps")},
                               "trapezoid": trap, "wind_mps": np.zeros(3)})
        solve(q, np.tile(q.r_prev, h_c), max_iter=2)
        multistart(q, np.tile(q.r_prev, (3, h_c)), 1, 2, 1)
    _WARM = True
