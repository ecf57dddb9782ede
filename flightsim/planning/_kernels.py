"""Compiled inner loops of :class:`~flightsim.planning.problem.PlanningProblem` (numba).

The planner evaluates the cost, its gradient and the constraints a few hundred times
per TCU sample on arrays of a few dozen elements, where numpy's per-call overhead is
most of the time; these loops do the same arithmetic as the numpy code they replace
(the tests compare them with finite differences and with the CasADi formulation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def velocities(y, phi2, trap, wind):
    """Planar ground velocities of the outputs ``y`` (h_p+1, 3) and their derivatives in ``R``.

    ``v = (s + a(theta)) [cos theta, sin theta]``, ``a = b + w_n cos theta + w_e sin theta``
    with ``wind = [b, w_n, w_e]`` (:mod:`flightsim.planning.uav_model`, the ``"wind"``
    disturbance; zero: the model's own velocity). Returns ``V`` (h_p+1, 2) and ``dV``
    (h_p+1, 2, n). ``trap`` is not used here (the signature of the callers).
    """
    hp1 = y.shape[0]
    n = phi2.shape[1]
    V = np.empty((hp1, 2))
    dV = np.empty((hp1, 2, n))
    b, wn, we = wind[0], wind[1], wind[2]
    for j in range(hp1):
        s, th = y[j, 0], y[j, 1]
        c, sn = math.cos(th), math.sin(th)
        gs = s + b + wn * c + we * sn
        da = -wn * sn + we * c
        V[j, 0] = gs * c
        V[j, 1] = gs * sn
        dxs, dys = c, sn
        dxt, dyt = da * c - gs * sn, da * sn + gs * c
        rs, rth = 3 * j, 3 * j + 1
        for k in range(n):
            dV[j, 0, k] = dxs * phi2[rs, k] + dxt * phi2[rth, k]
            dV[j, 1, k] = dys * phi2[rs, k] + dyt * phi2[rth, k]
    return V, dV


@njit(cache=True)
def evaluate(R, y_free, phi2, p0, dist, ts, r_prev, lam3, target, has_target, eps, O, Minv, coef, trap, wind):
    """Trajectory, cost terms and gradient.

    Positions (eq. 24): ``p(k+tau) = p(k+tau-1) + ts v(k+tau-1)`` (eq. 11, ``trap`` False) or
    ``+ ts (v(k+tau-1) + v(k+tau)) / 2`` (trapezoidal), ``v`` of :func:`velocities` with the
    along-track disturbance ``wind`` (3,), plus the additive disturbance ``dist``.

    Returns ``(y, P, Jx, Jy, Jz, dr, j_r, j_tgt, j_obt, g)`` with shapes (h_p+1, 3), (h_p, 3),
    (h_p, n) x 3, (n,), scalars, (n,).
    """
    n = R.shape[0]
    h_c = n // 3
    hp1 = y_free.shape[0]
    h_p = hp1 - 1
    y = np.empty((hp1, 3))
    for t in range(hp1):
        for c in range(3):
            acc = y_free[t, c]
            row = 3 * t + c
            for k in range(n):
                acc += phi2[row, k] * R[k]
            y[t, c] = acc
    V, dV = velocities(y, phi2, trap, wind)
    P = np.empty((h_p, 3))
    Jx = np.zeros((h_p, n))
    Jy = np.zeros((h_p, n))
    Jz = np.empty((h_p, n))
    ax, ay = p0[0], p0[1]
    cx = np.zeros(n)
    cy = np.zeros(n)
    for t in range(h_p):
        if trap:
            ax += 0.5 * ts * (V[t, 0] + V[t + 1, 0])
            ay += 0.5 * ts * (V[t, 1] + V[t + 1, 1])
        else:
            ax += ts * V[t, 0]
            ay += ts * V[t, 1]
        P[t, 0] = ax + dist[t, 0]
        P[t, 1] = ay + dist[t, 1]
        P[t, 2] = y[t + 1, 2] + dist[t, 2]
        for k in range(n):
            if trap:
                cx[k] += 0.5 * ts * (dV[t, 0, k] + dV[t + 1, 0, k])
                cy[k] += 0.5 * ts * (dV[t, 1, k] + dV[t + 1, 1, k])
            else:
                cx[k] += ts * dV[t, 0, k]
                cy[k] += ts * dV[t, 1, k]
            Jx[t, k] = cx[k]
            Jy[t, k] = cy[k]
            Jz[t, k] = phi2[3 * (t + 1) + 2, k]
    dr = np.empty(n)
    g = np.zeros(n)
    j_r = 0.0
    for i in range(h_c):
        for c in range(3):
            prev = r_prev[c] if i == 0 else R[3 * (i - 1) + c]
            d = R[3 * i + c] - prev
            dr[3 * i + c] = d
            j_r += lam3[c] * d * d
            g[3 * i + c] += 2.0 * lam3[c] * d
            if i > 0:
                g[3 * (i - 1) + c] -= 2.0 * lam3[c] * d
    gP = np.zeros((h_p, 3))
    j_tgt = 0.0
    if has_target:
        for t in range(h_p):
            dx = P[t, 0] - target[t, 0]
            dy = P[t, 1] - target[t, 1]
            dz = P[t, 2] - target[t, 2]
            nrm = math.sqrt(dx * dx + dy * dy + dz * dz + eps * eps)
            j_tgt += nrm
            gP[t, 0] += dx / nrm
            gP[t, 1] += dy / nrm
            gP[t, 2] += dz / nrm
    j_obt = 0.0
    for o in range(O.shape[0]):
        for t in range(h_p):
            x0 = P[t, 0] - O[o, t, 0]
            x1 = P[t, 1] - O[o, t, 1]
            x2 = P[t, 2] - O[o, t, 2]
            m = Minv[o, t]
            m0 = m[0, 0] * x0 + m[0, 1] * x1 + m[0, 2] * x2
            m1 = m[1, 0] * x0 + m[1, 1] * x1 + m[1, 2] * x2
            m2 = m[2, 0] * x0 + m[2, 1] * x1 + m[2, 2] * x2
            V = coef[o, t] * math.exp(-0.5 * (x0 * m0 + x1 * m1 + x2 * m2))
            j_obt += V
            gP[t, 0] -= V * m0
            gP[t, 1] -= V * m1
            gP[t, 2] -= V * m2
    for t in range(h_p):
        for k in range(n):
            g[k] += Jx[t, k] * gP[t, 0] + Jy[t, k] * gP[t, 1] + Jz[t, k] * gP[t, 2]
    return y, P, Jx, Jy, Jz, dr, j_r, j_tgt, j_obt, g


@njit(cache=True)
def constraints(y, P, Jx, Jy, Jz, dr, dr_lo, dr_hi, has_sensor, sc, sQ, speed, slo, shi, ts, phi2, jac):
    """Eqs. 32, 34 and (if ``speed``) 35 as ``g >= 0`` with their Jacobian, scaled as in the numpy code."""
    n = dr.shape[0]
    h_p = P.shape[0]
    m = 2 * n + (h_p if has_sensor else 0) + (2 * h_p if speed else 0)
    g = np.empty(m)
    J = np.zeros((m, n)) if jac else np.zeros((0, n))
    for k in range(n):
        c = k % 3
        span = max(dr_hi[c] - dr_lo[c], 1e-12)
        g[k] = (dr_hi[c] - dr[k]) / span
        g[n + k] = (dr[k] - dr_lo[c]) / span
        if jac:
            J[k, k] = -1.0 / span
            J[n + k, k] = 1.0 / span
            if k >= 3:
                J[k, k - 3] = 1.0 / span
                J[n + k, k - 3] = -1.0 / span
    row = 2 * n
    if has_sensor:
        for t in range(h_p):
            e0 = P[t, 0] - sc[0]
            e1 = P[t, 1] - sc[1]
            e2 = P[t, 2] - sc[2]
            q0 = e0 * sQ[0, 0] + e1 * sQ[1, 0] + e2 * sQ[2, 0]
            q1 = e0 * sQ[0, 1] + e1 * sQ[1, 1] + e2 * sQ[2, 1]
            q2 = e0 * sQ[0, 2] + e1 * sQ[1, 2] + e2 * sQ[2, 2]
            g[row] = 1.0 - (e0 * q0 + e1 * q1 + e2 * q2)
            if jac:
                for k in range(n):
                    J[row, k] = -2.0 * (q0 * Jx[t, k] + q1 * Jy[t, k] + q2 * Jz[t, k])
            row += 1
    if speed:
        ref = shi * shi
        for t in range(h_p):
            s = y[t + 1, 0]
            zdot = (y[t + 1, 2] - y[t, 2]) / ts
            S2 = s * s + zdot * zdot
            g[row] = (S2 - slo * slo) / ref
            g[row + h_p] = (shi * shi - S2) / ref
            if jac:
                rs, rz1, rz0 = 3 * (t + 1), 3 * (t + 1) + 2, 3 * t + 2
                for k in range(n):
                    d = (2.0 * s * phi2[rs, k] + 2.0 * zdot * (phi2[rz1, k] - phi2[rz0, k]) / ts) / ref
                    J[row, k] = d
                    J[row + h_p, k] = -d
            row += 1
    return g, J


@njit(cache=True)
def clip_plan(R, r_prev, dr_lo, dr_hi, r_lo, r_hi):
    """Project a flat plan (n,) into eqs. 33 then 32 step by step, non-finite entries replaced by
    ``r_prev`` (the loop of :func:`flightsim.planning.mpc.clip_plan`, without numpy's per-call cost)."""
    n = R.shape[0]
    out = np.empty(n)
    for i in range(n // 3):
        for c in range(3):
            prev = r_prev[c] if i == 0 else out[3 * (i - 1) + c]
            v = R[3 * i + c]
            if not np.isfinite(v):
                v = r_prev[c]
            v = min(max(v, prev + dr_lo[c]), prev + dr_hi[c])
            v = min(max(v, r_lo[c]), r_hi[c])
            out[3 * i + c] = v
    return out


@njit(cache=True)
def plan_starts(warm, held, with_turns, turn, with_bearing, bearing, r_prev, dr_lo, dr_hi, r_lo, r_hi, tol):
    """The starts of :meth:`flightsim.planning.mpc.Planner.starts` after the warm start ``warm`` (clipped
    already), each clipped (:func:`clip_plan`), those near an earlier one dropped (:func:`distinct_starts`):
    the setpoints ``held``; with ``with_turns`` their headings turned by ``+-turn min(1, (i + 1) / 2)`` at
    setpoint ``i``; with ``with_bearing`` the headings all ``bearing``. Returns the kept starts (k, n)."""
    n = warm.shape[0]
    S = np.empty((5, n))
    S[0] = warm
    S[1] = clip_plan(held, r_prev, dr_lo, dr_hi, r_lo, r_hi)
    k = 2
    if with_turns:
        for sign in (1.0, -1.0):
            r = held.copy()
            for i in range(n // 3):
                r[3 * i + 1] += sign * turn * min(1.0, (i + 1) / 2.0)
            S[k] = clip_plan(r, r_prev, dr_lo, dr_hi, r_lo, r_hi)
            k += 1
    if with_bearing:
        r = held.copy()
        for i in range(n // 3):
            r[3 * i + 1] = bearing
        S[k] = clip_plan(r, r_prev, dr_lo, dr_hi, r_lo, r_hi)
        k += 1
    keep = distinct_starts(S[:k], tol)
    return S[:k][keep]


@njit(cache=True)
def distinct_starts(S, tol):
    """Which of the starts ``S`` (k, n) to keep: each that is not within ``tol`` (3,) per channel,
    at every setpoint, of an earlier kept one (``max |R - U| < tol`` per channel; a NaN is never
    within)."""
    k, n = S.shape
    keep = np.zeros(k, dtype=np.bool_)
    for a in range(k):
        dup = False
        for b in range(a):
            if not keep[b]:
                continue
            near = True
            for i in range(n):
                if not abs(S[a, i] - S[b, i]) < tol[i % 3]:
                    near = False
                    break
            if near:
                dup = True
                break
        keep[a] = not dup
    return keep


@njit(cache=True, error_model="numpy")
def enlarged(Q1, Q2, d):
    """:func:`flightsim.planning.tcu.enlarged` with a direction, for stacks: ``Q1`` (A1, B1, 3, 3) and
    ``Q2`` (A2, B2, 3, 3) broadcast over ``d`` (K, h, 3) (``A`` 1 or K, ``B`` 1 or h); returns (K, h, 3, 3).

    numpy's operations in numpy's order, so the same bits: ``l^T Q l`` as its einsum sums,
    ``(l_i Q_ij) l_j`` over ``(i, j)`` in C order from 0, and the traces from the first diagonal
    element on (IEEE semantics of division: ``error_model="numpy"``).
    """
    K, h = d.shape[0], d.shape[1]
    out = np.empty((K, h, 3, 3))
    for k in range(K):
        k1 = k if Q1.shape[0] > 1 else 0
        k2 = k if Q2.shape[0] > 1 else 0
        for t in range(h):
            A = Q1[k1, t if Q1.shape[1] > 1 else 0]
            B = Q2[k2, t if Q2.shape[1] > 1 else 0]
            a = 0.0
            b = 0.0
            for i in range(3):
                for j in range(3):
                    a += d[k, t, i] * A[i, j] * d[k, t, j]
                    b += d[k, t, i] * B[i, j] * d[k, t, j]
            t1 = A[0, 0] + A[1, 1] + A[2, 2]
            t2 = B[0, 0] + B[1, 1] + B[2, 2]
            if a > 1e-12 * t1 and b > 1e-12 * t2:
                p = np.sqrt(a / b)
            else:
                p = np.sqrt(t1 / t2)
            f1 = 1.0 + 1.0 / p
            f2 = 1.0 + p
            for i in range(3):
                for j in range(3):
                    out[k, t, i, j] = f1 * A[i, j] + f2 * B[i, j]
    return out


@njit(cache=True, error_model="numpy")
def swept_variances(E, cov, d, q, sweep, centers, origin, reach, two_k2):
    """``M = cov + swept(E, d)`` (or ``cov + E`` without ``sweep``) for stacks (K, h, 3, 3), the
    swept ``E`` itself, and the lower bound of :meth:`flightsim.planning.tcu.TCU._min_exponent` on
    ``tr M``, smallest over the horizon (K,; NaN where any step's is).

    ``q`` (K, h) is ``|d|^2 / 4`` as :func:`flightsim.planning.peers.swept` computes it (a BLAS dot
    product: left to numpy); the rest is its and the bound's element-wise arithmetic in their
    order, so the same bits: traces from the first diagonal element on, ``a E + b (d_i d_j)``
    with ``a = 1`` and ``b = 0`` where ``q <= 1e-12``, ``max(|chi_xy| - reach, 0)`` as
    ``np.maximum`` (a NaN kept), ``gap^2 / (2 k2 tr M)``.
    """
    K, h = E.shape[0], E.shape[1]
    S = np.empty((K, h, 3, 3))
    M = np.empty((K, h, 3, 3))
    low = np.empty(K)
    for k in range(K):
        m = np.inf
        nan = False
        for t in range(h):
            a, b = 1.0, 0.0
            if sweep:
                qt = q[k, t]
                if qt > 1e-12:
                    p = np.sqrt((E[k, t, 0, 0] + E[k, t, 1, 1] + E[k, t, 2, 2]) / qt)
                    a = 1.0 + 1.0 / p
                    b = (1.0 + p) * 0.25
            for i in range(3):
                for j in range(3):
                    e = E[k, t, i, j]
                    if sweep:
                        e = a * e + b * (d[k, t, i] * d[k, t, j])
                    S[k, t, i, j] = e
                    M[k, t, i, j] = cov[k, t, i, j] + e
            x = _exponent(centers[k, t], origin[t], reach[t], two_k2, M[k, t, 0, 0] + M[k, t, 1, 1] + M[k, t, 2, 2])
            if math.isnan(x):
                nan = True
            elif x < m:
                m = x
        low[k] = np.nan if nan else m
    return S, M, low


@njit(cache=True, error_model="numpy")
def _exponent(center, origin, reach, two_k2, trace):
    """One step's lower bound of eq. 27's exponent, as :meth:`~flightsim.planning.tcu.TCU._min_exponent`
    computes it: ``max(|chi_xy| - reach, 0)`` as ``np.maximum`` (a NaN kept), then ``gap^2 / (2 k2 tr M)``."""
    r0 = center[0] - origin[0]
    r1 = center[1] - origin[1]
    g = np.sqrt(r0 * r0 + r1 * r1) - reach
    if not (g >= 0.0 or math.isnan(g)):
        g = 0.0
    return g * g / (two_k2 * trace)


@njit(cache=True, error_model="numpy")
def min_exponent(centers, trace, origin, reach, two_k2):
    """:meth:`~flightsim.planning.tcu.TCU._min_exponent` for centres (K, h, 3) and traces (K, h): the
    smallest bound over the horizon (K,), NaN where any step's is (the same bits: :func:`_exponent`)."""
    K, h = centers.shape[0], centers.shape[1]
    low = np.empty(K)
    for k in range(K):
        m = np.inf
        nan = False
        for t in range(h):
            x = _exponent(centers[k, t], origin[t], reach[t], two_k2, trace[k, t])
            if math.isnan(x):
                nan = True
            elif x < m:
                m = x
        low[k] = np.nan if nan else m
    return low


@njit(cache=True, error_model="numpy")
def cov_bound(centers, cov, extra, origin, reach, two_k2):
    """:func:`min_exponent` with the traces ``tr cov + extra`` (``cov`` (K, h, 3, 3), ``extra`` (K,)), as
    ``np.einsum("ktii->kt", cov) + extra[:, None]`` rounds them (``(C00 + C11) + C22``, then the extra)."""
    K, h = centers.shape[0], centers.shape[1]
    trace = np.empty((K, h))
    for k in range(K):
        for t in range(h):
            trace[k, t] = (cov[k, t, 0, 0] + cov[k, t, 1, 1] + cov[k, t, 2, 2]) + extra[k]
    return min_exponent(centers, trace, origin, reach, two_k2)


@njit(cache=True, error_model="numpy")
def enlarged_variances(Q1, Q2, nominal, centers, cov, d, q, sweep, origin, reach, two_k2):
    """:func:`enlarged` of ``Q1`` and ``Q2`` in the directions ``nominal - centers`` (``nominal`` (h, 3),
    ``centers`` (K, h, 3); the same subtraction as numpy's), then :func:`swept_variances`: the first
    step's swept ``E`` (K, 3, 3), ``M`` (K, h, 3, 3) and the exact bound (K,). One call for the TCU's
    obstacles (``sweep`` False, ``d`` and ``q`` unused) and peers."""
    K, h = centers.shape[0], centers.shape[1]
    dirs = np.empty((K, h, 3))
    for k in range(K):
        for t in range(h):
            for i in range(3):
                dirs[k, t, i] = nominal[t, i] - centers[k, t, i]
    S, M, low = swept_variances(enlarged(Q1, Q2, dirs), cov, d, q, sweep, centers, origin, reach, two_k2)
    return S[:, 0].copy(), M, low


@njit(cache=True, error_model="numpy")
def shifted_plan(P, C, lag, h_p, sigma_ts):
    """:func:`flightsim.planning.peers.shift_plan` of positions ``P`` (h, 3) and variances ``C`` (h, 3, 3)
    for a lag in ``[0, h)``, packed as :attr:`flightsim.planning.peers.Shifted.packed` (h_p, 15).

    The numpy code's operations in its order, so the same bits: past the plan's end (and, when there
    is such a step, at every step) ``p + k v`` with ``v = P[-1] - P[-2]`` (zero for h = 1) and
    ``C + (sigma_ts k)^2 I`` (``sigma_ts`` the extrapolation's growth per step), the steps
    ``p[t] - p[t - 1]`` with the first ``p[0] - (2 p[0] - p[1])`` (zero for h_p = 1).
    """
    h = P.shape[0]
    out = np.empty((h_p, 15))
    beyond = lag + h_p > h
    v = np.zeros(3)
    if beyond and h > 1:
        for i in range(3):
            v[i] = P[h - 1, i] - P[h - 2, i]
    for t in range(h_p):
        src = min(lag + t, h - 1)
        k = float(max(lag + t - (h - 1), 0))
        g = sigma_ts * k
        grow = g * g
        for i in range(3):
            p = P[src, i]
            out[t, i] = p + k * v[i] if beyond else p
            for j in range(3):
                c = C[src, i, j]
                out[t, 6 + 3 * i + j] = c + grow * (1.0 if i == j else 0.0) if beyond else c
    for t in range(h_p):
        for i in range(3):
            out[t, 3 + i] = _step(out, t, i, h_p)
    return out


@njit(cache=True, error_model="numpy")
def _step(X, t, i, h):
    """``X[t, i] - X[t - 1, i]`` of positions ``X`` (h, >= 3), the first step extrapolated back one
    step (``X[0, i] - (2 X[0, i] - X[1, i])``), zero for h = 1: the numpy code's arithmetic."""
    if h == 1:
        prev = X[0, i]
    elif t == 0:
        prev = 2.0 * X[0, i] - X[1, i]
    else:
        prev = X[t - 1, i]
    return X[t, i] - prev


@njit(cache=True, error_model="numpy")
def peer_bound(packed, nominal, tr_e, origin, reach, two_k2):
    """The cheap bound of :meth:`flightsim.planning.tcu.TCU._peer_terms` on stacked shifted plans
    (:attr:`flightsim.planning.peers.Shifted.packed`, (K, h, 15)) for the receiver's nominal positions
    ``nominal`` (h, 3) and upper bounds ``tr_e`` (K,) of ``tr E``: the relative displacements over
    each step (K, h, 3) and the smallest bound of eq. 27's exponent over the horizon (K,; NaN where any
    step's is).

    The numpy code's element-wise arithmetic in its order, so the same bits: the own step
    ``nominal[t] - nominal[t - 1]`` (the first ``nominal[0] - (2 nominal[0] - nominal[1])``, zero for
    h = 1), ``q = 0.25 ((r0 r0 + r1 r1) + r2 r2)`` (``np.sum`` over the last axis),
    ``tr M <= (C00 + C11) + C22 + (sqrt(tr_e) + sqrt(q))^2`` (``np.einsum("ktii->kt")``), then
    :func:`_exponent`.
    """
    K, h = packed.shape[0], packed.shape[1]
    own = np.empty((h, 3))
    for t in range(h):
        for i in range(3):
            own[t, i] = _step(nominal, t, i, h)
    rel = np.empty((K, h, 3))
    low = np.empty(K)
    for k in range(K):
        se = np.sqrt(tr_e[k])
        m = np.inf
        nan = False
        for t in range(h):
            r0 = packed[k, t, 3] - own[t, 0]
            r1 = packed[k, t, 4] - own[t, 1]
            r2 = packed[k, t, 5] - own[t, 2]
            rel[k, t, 0] = r0
            rel[k, t, 1] = r1
            rel[k, t, 2] = r2
            s = se + np.sqrt(0.25 * (r0 * r0 + r1 * r1 + r2 * r2))
            trace = (packed[k, t, 6] + packed[k, t, 10] + packed[k, t, 14]) + s * s
            x = _exponent(packed[k, t], origin[t], reach[t], two_k2, trace)
            if math.isnan(x):
                nan = True
            elif x < m:
                m = x
        low[k] = np.nan if nan else m
    return rel, low


@njit(cache=True)
def motion_positions(y, p0, ts, trap, has_wind, wind, with_z):
    """:func:`flightsim.planning.uav_model.motion_positions`: the ground velocities of ``y`` (n+1, 3)
    (:func:`~flightsim.planning.uav_model.ground_velocity` of each row, ``wind`` (3,) with ``has_wind``),
    their running sum from the first step on (``np.cumsum``), ``p0 + ts sum`` per axis, and with
    ``with_z`` the outputs' ``z``. Returns (n, 2) or (n, 3). The same operations in the same order on
    the same doubles as the Python floats (``math.cos`` and ``math.sin`` are libm's either way)."""
    n = max(y.shape[0] - 1, 0)
    vx = np.empty(n + 1)
    vy = np.empty(n + 1)
    for j in range(y.shape[0]):
        s, th = y[j, 0], y[j, 1]
        c, sn = math.cos(th), math.sin(th)
        g = s + (wind[0] + wind[1] * c + wind[2] * sn) if has_wind else s
        vx[j] = g * c
        vy[j] = g * sn
    out = np.empty((n, 3 if with_z else 2))
    ax = ay = 0.0
    for i in range(n):
        if trap:
            sx, sy = 0.5 * (vx[i] + vx[i + 1]), 0.5 * (vy[i] + vy[i + 1])
        else:
            sx, sy = vx[i], vy[i]
        if i == 0:
            ax, ay = sx, sy
        else:
            ax, ay = ax + sx, ay + sy
        out[i, 0] = p0[0] + ts * ax
        out[i, 1] = p0[1] + ts * ay
        if with_z:
            out[i, 2] = y[i + 1, 2]
    return out


@njit(cache=True, error_model="numpy")
def mismatch_fold(S, w, idx, rows, measured, lam):
    """Fold prediction errors into the TCU's mismatch statistics in place, one at a time in order:
    ``S[i] = lam S[i] + e e^T``, ``w[i] = lam w[i] + 1`` with ``e = rows[j] - measured``, ``i = idx[j]``
    (numpy's element-wise operations: ``np.outer``'s products, then the sum)."""
    for j in range(idx.shape[0]):
        i = idx[j]
        e0 = rows[j, 0] - measured[0]
        e1 = rows[j, 1] - measured[1]
        e2 = rows[j, 2] - measured[2]
        e = (e0, e1, e2)
        for a in range(3):
            for b in range(3):
                S[i, a, b] = lam * S[i, a, b] + e[a] * e[b]
        w[i] = lam * w[i] + 1.0


@njit(cache=True, error_model="numpy")
def mismatch_cov(S, w, prior, n0, floor2):
    """:meth:`flightsim.planning.tcu.TCU.mismatch_cov` from its statistics: ``C = (S + prior) / (w + n0)``,
    then ``C + max(floor2 - C_ii, 0) I`` row by row (``np.maximum``: a NaN kept; the difference is never
    -0), added to every element of the row as numpy's broadcast product with the identity does."""
    h = S.shape[0]
    out = np.empty((h, 3, 3))
    for t in range(h):
        den = w[t] + n0
        for a in range(3):
            for b in range(3):
                out[t, a, b] = (S[t, a, b] + prior[t, a, b]) / den
        for a in range(3):
            x = floor2 - out[t, a, a]
            add = x if (x > 0.0 or math.isnan(x)) else 0.0
            for b in range(3):
                out[t, a, b] = out[t, a, b] + add * (1.0 if a == b else 0.0)
    return out


_WARM = False


def warm_up() -> None:
    """Compile (or load from the cache) the kernels now, so that no solve pays for it."""
    global _WARM
    if _WARM:
        return
    n, hp = 3, 1
    z = np.zeros
    for trap in (True, False):
        y, P, Jx, Jy, Jz, dr, *_ = evaluate(z(n), z((hp + 1, 3)), z((3 * (hp + 1), n)), z(3), z((hp, 3)), 1.0, z(3),
                                            np.ones(3), z((hp, 3)), True, 1.0, z((1, hp, 3)), np.ones((1, hp, 3, 3)),
                                            np.ones((1, hp)), trap, z(3))
    constraints(y, P, Jx, Jy, Jz, dr, -np.ones(3), np.ones(3), True, z(3), np.eye(3), True, 1.0, 2.0, 1.0,
                z((3 * (hp + 1), n)), True)
    clip_plan(z(n), z(3), -np.ones(3), np.ones(3), -np.ones(3), np.ones(3))
    Q = np.ones((1, 1, 3, 3))
    Q_ro = np.ones((1, 1, 3, 3))
    Q_ro.flags.writeable = False  # the TCU's own safety shape is read only
    for Q2 in (Q, Q_ro):
        enlarged(Q, Q2, np.ones((1, 1, 3)))
    distinct_starts(np.zeros((2, n)), Q_ro[0, 0, 0])
    plan_starts(z(n), z(n), True, 1.0, True, 0.0, z(3), -np.ones(3), np.ones(3), -np.ones(3), np.ones(3), Q_ro[0, 0, 0])
    for sweep in (True, False):
        swept_variances(np.ones((1, 1, 3, 3)), np.ones((1, 1, 3, 3)), np.ones((1, 1, 3)), np.ones((1, 1)), sweep,
                        np.ones((1, 1, 3)), np.ones((1, 2)), np.ones(1), 2.0)
    packed = np.ones((1, 1, 15))  # peers' plans, stacked (peers.Shifted.packed)
    P_ro, C_ro = np.ones((2, 3)), np.ones((2, 3, 3))
    P_ro.flags.writeable = C_ro.flags.writeable = False  # a PeerPlan's arrays are read only
    shifted_plan(P_ro, C_ro, 1, 2, 1.0)
    mismatch_fold(z((1, 3, 3)), z(1), np.zeros(1, dtype=np.intp), z((1, 3)), z(3), 0.5)
    mismatch_cov(z((1, 3, 3)), z(1), z((1, 3, 3)), 3.0, 9.0)
    for trap in (True, False):
        for with_z in (True, False):
            motion_positions(z((2, 3)), z(3), 1.0, trap, True, z(3), with_z)
    min_exponent(np.ones((1, 1, 3)), np.ones((1, 1)), np.ones((1, 2)), np.ones(1), 2.0)
    cov_bound(np.ones((1, 1, 3)), np.ones((1, 1, 3, 3)), np.ones(1), np.ones((1, 2)), np.ones(1), 2.0)
    peer_bound(packed, np.ones((1, 3)), np.ones(1), np.ones((1, 2)), np.ones(1), 2.0)
    for Q2 in (Q, Q_ro):  # obstacles (their own shapes), then peers (plans stacked: views)
        enlarged_variances(Q, Q2, np.ones((1, 3)), np.ones((1, 1, 3)), np.ones((1, 1, 3, 3)), np.ones((1, 1, 3)),
                           np.ones((1, 1)), False, np.ones((1, 2)), np.ones(1), 2.0)
        enlarged_variances(Q, Q2, np.ones((1, 3)), packed[:, :, 0:3], packed[:, :, 6:15].reshape(1, 1, 3, 3),
                           np.ones((1, 1, 3)), np.ones((1, 1)), True, np.ones((1, 2)), np.ones(1), 2.0)
    _WARM = True
