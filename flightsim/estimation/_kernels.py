"""Compiled estimator kernels (numba): the trajectory prediction of eqs. (16)-(20) in one call, and
the small per-sample algebra of the EKF and the IMM.

:func:`flightsim.estimation.prediction.predict_trajectory` iterates ``f`` (eq. 13), its
Jacobian (eq. 14) and the covariance recursions ``X <- A X A^T + W`` over ``h_p = 10-20``
steps on (n, n) matrices with n = 12-15; in numpy nearly all of a step is per-call overhead
(about 15 us a step, most of a track's time in a mission). :func:`predict` does the same
arithmetic in one compiled loop and uses the sparsity of ``A_k`` (the identity of the
setpoints, the ``G(z)`` blocks, ``B_n``: 40-50 % of its entries are non-zero). Its sums run
in another order than BLAS's, so it agrees with the numpy recursion
(:func:`flightsim.estimation.prediction.predict_trajectory_reference`) to rounding, not bit
for bit (``tests/test_prediction_kernel.py``).

The others replace numpy code of a few microseconds of arithmetic behind ten of call overhead:
``f`` of eq. (13) (:meth:`MotionModel.f`, to rounding), the IMM's :func:`combine` and
:func:`mix` (elementwise in the numpy code's order: the same bits), :func:`propagate` and the
mode likelihood :func:`gauss_loglik` (to rounding); each has its numpy form kept as the tests'
reference. Loading a cached kernel costs a fresh process 4-20 ms, so only those that repay it
in a short mission are compiled (the Jacobian alone is not).

One signature per kernel: the arrays are float64 and C-contiguous (the callers make them so),
and the recursions :func:`predict` is not asked for get empty arrays (numba compiles once per
signature, and each compile costs a fresh clone a second or more; ``cache=True`` keeps it on
disk after the first).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _f(x, out, A_G, B_G, C_G, ts, ng, i_s, i_th, i_x, i_yy):
    """Eq. (13) without noise into ``out`` (n,): the arithmetic of :meth:`MotionModel.f`, in its order."""
    for i in range(3):
        out[i] = x[i]
    g1 = np.empty(ng)
    for i in range(ng):
        ag = 0.0
        for k in range(ng):
            ag += A_G[i, k] * x[3 + k]
        br = 0.0
        for k in range(3):
            br += B_G[i, k] * x[k]
        g1[i] = ag + br
        out[3 + i] = g1[i]
    for i in range(3):
        y = 0.0
        for k in range(ng):
            y += C_G[i, k] * g1[k]
        out[3 + ng + i] = y
    s, th = x[i_s], x[i_th]
    out[i_x] = x[i_x] + ts * s * math.cos(th)
    out[i_yy] = x[i_yy] + ts * s * math.sin(th)


@njit(cache=True)
def _jacobian(x, A, ts, i_s, i_th, i_x, i_yy):
    """The state-dependent entries of ``A_k`` (``B_n`` of eq. 12) written into ``A`` (n, n) in place."""
    s, th = x[i_s], x[i_th]
    c, sn = math.cos(th), math.sin(th)
    A[i_x, i_s] = ts * c
    A[i_x, i_th] = -ts * s * sn
    A[i_yy, i_s] = ts * sn
    A[i_yy, i_th] = ts * s * c


@njit(cache=True)
def _sparse_product(A, cols, ncols, X, out):
    """``out = A X`` (n, m) with ``A``'s non-zeros per row ``cols[i, :ncols[i]]``: row updates
    ``out_i += a_ik X_k`` in the order of ``cols``."""
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            out[i, j] = 0.0
        for q in range(ncols[i]):
            k = cols[i, q]
            a = A[i, k]
            for j in range(X.shape[1]):
                out[i, j] += a * X[k, j]


@njit(cache=True)
def _sandwich(A, cols, ncols, X, W, U, Ut, out, K):
    """``out_q = A X_q A^T + W_q`` for the ``K`` (n, n) blocks side by side in ``X`` (n, K n).

    ``A``'s non-zeros per row are ``cols[i, :ncols[i]]``. Both products are row updates
    ``row += a * row'`` over whole rows of all blocks at once (vectorised, one pass over ``A``
    for every recursion): ``U = A X``, then ``Z = A U_q^T`` per block and ``out_q = Z_q^T + W_q``
    (``A X A^T = (A (A X)^T)^T``). ``W`` is (n, K n) like ``X``; ``U``, ``Ut`` are scratch of its shape.
    """
    n = X.shape[0]
    _sparse_product(A, cols, ncols, X, U)
    for b in range(K):
        o = b * n
        for k in range(n):
            for j in range(n):
                Ut[k, o + j] = U[j, o + k]
    _sparse_product(A, cols, ncols, Ut, U)
    for b in range(K):
        o = b * n
        for i in range(n):
            for j in range(n):
                out[i, o + j] = U[j, o + i] + W[i, o + j]


@njit(cache=True)
def predict(A0, A_G, B_G, C_G, ts, idx, x1, P1, W, P_base, W_base, mix_scale, W_extra, extra_scale, h_p):
    """Eqs. (16)-(20) over ``h_p`` steps: predicted states, positions and position covariances.

    Parameters
    ----------
    A0 : (n, n)
        The constant part of ``A_k`` (eq. 14), zeros where ``B_n`` goes (``MotionModel._A0``).
    A_G, B_G, C_G : (n_G, n_G), (n_G, 3), (3, n_G)
        ``G(z)`` of eq. (9)-(10).
    ts : float
        TCU period [s].
    idx : (6,) int64
        ``i_s, i_theta, i_z, i_x, i_yy, n_G`` of the state layout (:class:`MotionModel`).
    x1 : (n,)
        ``x(k+1|k)``.
    P1 : (n, n)
        ``P(k+1|k)`` [state units^2].
    W : (T, n, n)
        ``W_nl`` of eq. (20): ``T = 1`` the same at every step, else row ``i`` drives step
        ``i + 1`` from step ``i`` (``T >= h_p - 1``).
    P_base, W_base : (n, n) each, or (0, 0) for no base recursion
        ``B_1`` and the per-step noise of the mixture component propagated on its own.
    mix_scale : (h_p,)
        Factor on ``P - B`` per step (read only with a base recursion).
    W_extra : (n, n), or (0, 0) for none
        Per-step noise of the recursion ``H`` from ``H_1 = 0``.
    extra_scale : (h_p,)
        Factor on ``H`` per step (read only with ``W_extra``).
    h_p : int
        Horizon [samples], >= 1.

    Returns
    -------
    xs : (h_p, n)
        ``x(k+1|k) .. x(k+h_p|k)`` (eq. 17).
    pos : (h_p, 3)
        ``S xs`` (eq. 16) [m].
    cov : (h_p, 3, 3)
        ``S (B + mix_scale (P - B) + extra_scale H) S^T`` per step [m^2], the terms that are
        asked for (``S P S^T`` alone without them).
    """
    n = x1.shape[0]
    i_s, i_th, i_z, i_x, i_yy, ng = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5]
    sel = np.empty(3, np.int64)
    sel[0], sel[1], sel[2] = i_x, i_yy, i_z
    has_base = P_base.shape[0] > 0
    has_extra = W_extra.shape[0] > 0
    K = 1 + int(has_base) + int(has_extra)
    # the non-zeros of A_k per row: those of A0 and the four of B_n (whatever their value)
    A = A0.copy()
    dyn = np.zeros((n, n), np.bool_)
    dyn[i_x, i_s] = dyn[i_x, i_th] = dyn[i_yy, i_s] = dyn[i_yy, i_th] = True
    cols = np.zeros((n, n), np.int64)
    ncols = np.zeros(n, np.int64)
    for i in range(n):
        for k in range(n):
            if A0[i, k] != 0.0 or dyn[i, k]:
                cols[i, ncols[i]] = k
                ncols[i] += 1
    # the recursions side by side, (n, K n): block 0 = P (eq. 20), then B (base) and H (extra) if asked for
    Kn = K * n
    X = np.zeros((n, Kn))
    Xn = np.empty((n, Kn))
    Wall = np.zeros((n, Kn))
    X[:, :n] = P1
    Wall[:, :n] = W[0]
    c = 1
    kb = kh = -1
    if has_base:
        kb = c * n
        X[:, kb:kb + n] = P_base
        Wall[:, kb:kb + n] = W_base
        c += 1
    if has_extra:
        kh = c * n  # H_1 = 0
        Wall[:, kh:kh + n] = W_extra
    per_step = W.shape[0] > 1
    U = np.empty((n, Kn))
    Ut = np.empty((n, Kn))
    xs = np.empty((h_p, n))
    pos = np.empty((h_p, 3))
    cov = np.empty((h_p, 3, 3))
    xs[0] = x1
    for t in range(h_p):
        x = xs[t]
        for a in range(3):
            pos[t, a] = x[sel[a]]
            for b in range(3):
                ia, ib = sel[a], sel[b]
                v = X[ia, ib]
                if has_base:
                    bv = X[ia, kb + ib]
                    v = bv + mix_scale[t] * (v - bv)
                if has_extra:
                    v = v + extra_scale[t] * X[ia, kh + ib]
                cov[t, a, b] = v
        if t + 1 < h_p:
            _jacobian(x, A, ts, i_s, i_th, i_x, i_yy)
            if per_step:
                Wall[:, :n] = W[t]
            _sandwich(A, cols, ncols, X, Wall, U, Ut, Xn, K)
            X, Xn = Xn, X
            _f(x, xs[t + 1], A_G, B_G, C_G, ts, ng, i_s, i_th, i_x, i_yy)
    return xs, pos, cov


@njit(cache=True)
def f(x, A_G, B_G, C_G, ts, idx):
    """Eq. (13) without noise, ``x`` (n,) -> (n,): :meth:`MotionModel.f` compiled (``idx`` as in :func:`predict`)."""
    out = np.empty_like(x)
    _f(x, out, A_G, B_G, C_G, ts, idx[5], idx[0], idx[1], idx[3], idx[4])
    return out


@njit(cache=True)
def combine(w, X, P):
    """Moment-matched mixture of ``M`` modes: mean (n,) and symmetrised covariance (n, n).

    ``w`` (M,) weights, ``X`` (M, n) means, ``P`` (M, n, n) covariances. The elementwise
    arithmetic of :func:`flightsim.estimation.imm.combine_reference`, term for term in its order
    (sums from 0, mode by mode), so the same bits.
    """
    M, n = X.shape
    x = np.zeros(n)
    for j in range(M):
        for i in range(n):
            x[i] += w[j] * X[j, i]
    acc = np.zeros((n, n))
    d = np.empty(n)
    for j in range(M):
        for i in range(n):
            d[i] = X[j, i] - x[i]
        for a in range(n):
            for b in range(n):
                acc[a, b] += w[j] * (P[j, a, b] + d[a] * d[b])
    out = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            out[a, b] = 0.5 * (acc[a, b] + acc[b, a])
    return x, out


@njit(cache=True)
def propagate(c, Pi, steps):
    """Mode probabilities ``c Pi^t`` for ``t = 0 .. steps - 1``, shape (steps, M); ``c`` (M,), ``Pi`` (M, M)."""
    M = c.shape[0]
    out = np.empty((steps, M))
    p = c.copy()
    q = np.empty(M)
    for t in range(steps):
        out[t] = p
        for j in range(M):
            s = 0.0
            for i in range(M):
                s += p[i] * Pi[i, j]
            q[j] = s
        p[:] = q
    return out


@njit(cache=True)
def gauss_loglik(S, nu):
    """``log N(nu; 0, S)`` of an innovation ``nu`` (m,) with covariance ``S`` (m, m), positive definite.

    Through the Cholesky factor ``S = L L^T``: ``-a.a / 2 - sum log L_ii - m log(2 pi) / 2`` with
    ``L a = nu`` (what :meth:`ObjectEKF.apply_stacked` computed with numpy's cholesky and solve,
    the same to rounding). Returns NaN if ``S`` is not positive definite.
    """
    m = nu.shape[0]
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return np.nan
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    aa = 0.0
    logdet = 0.0
    a = np.empty(m)
    for i in range(m):
        s = nu[i]
        for k in range(i):
            s -= L[i, k] * a[k]
        a[i] = s / L[i, i]
        aa += a[i] * a[i]
        logdet += math.log(L[i, i])
    return -0.5 * aa - logdet - 0.5 * m * math.log(2.0 * math.pi)


@njit(cache=True)
def mix(mu, Pi, c, X, P, J, has_J):
    """The IMM's mixing (step 4) given ``c = mu Pi``: each mode's mixed ``x0_j`` (M, n) and ``P0_j`` (M, n, n).

    ``mu`` (M,) posterior mode probabilities, ``Pi`` (M, M) transitions, ``X`` (M, n) and ``P``
    (M, n, n) the modes' ``x_j(k|k)``, ``P_j(k|k)``; ``J`` (M, n, n) the entry jump of each mode
    where ``has_J`` (M,) is set, added to the other modes' ``P_i`` in mode ``j``'s mixture. The
    elementwise arithmetic of :func:`flightsim.estimation.imm.mix_reference` in its order (the same
    bits; ``c`` comes from numpy, whose vector-matrix product may fuse).
    """
    M, n = X.shape
    x0s = np.empty((M, n))
    P0s = np.empty((M, n, n))
    w = np.empty(M)
    Pj = np.empty((M, n, n))
    for j in range(M):
        for i in range(M):
            # mu_(i|j) = Pi[i, j] mu_i / c_j; a mode of zero prior probability mixes evenly
            w[i] = Pi[i, j] * mu[i] / c[j] if c[j] > 0 else 1.0 / M
            if has_J[j] and i != j:
                for a in range(n):
                    for b in range(n):
                        Pj[i, a, b] = P[i, a, b] + J[j, a, b]
            else:
                Pj[i] = P[i]
        x0s[j], P0s[j] = combine(w, X, Pj)
    return x0s, P0s
