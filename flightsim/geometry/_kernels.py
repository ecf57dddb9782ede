"""Compiled ellipsoid kernels (numba): the touching scale, the closest point and the clearance.

The mission checks contact and clearance between every UAV and every nearby object at the
FDM rate; on 3-vectors numpy's per-call overhead is nearly all of the time, so these loops do
the arithmetic of :mod:`flightsim.geometry.ellipsoid` on scalars. Each takes an ellipsoid by
its eigen-decomposition ``Q = U diag(w) U^T`` (``w`` the squared semi-axes), computed once
per shape and heading by the caller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def k_max(Q1, Q2, d):
    """``max_s d^T (Q1/(1-s) + Q2/s)^-1 d`` over ``s`` in (0, 1): the squared touching scale.

    Jointly diagonalised (``Q1 = L L^T``, ``L^-1 Q2 L^-T = V diag(w) V^T``, ``b = V^T L^-1 d``) the
    function is ``sum b_i^2 / (1/(1-s) + w_i/s)``, concave with zeros at both ends; golden section
    finds its maximum.
    """
    L = np.linalg.cholesky(Q1)
    Li = np.linalg.inv(L)
    M = Li @ Q2 @ Li.T
    w, V = np.linalg.eigh(M)
    b = V.T @ (Li @ d)
    b2 = b * b
    lo, hi = 0.0, 1.0
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    a = hi - gr * (hi - lo)
    bb = lo + gr * (hi - lo)
    fa = 0.0
    fb = 0.0
    for i in range(3):
        fa += b2[i] / (1.0 / (1.0 - a) + w[i] / a)
        fb += b2[i] / (1.0 / (1.0 - bb) + w[i] / bb)
    for _ in range(60):
        if fa < fb:
            lo, a, fa = a, bb, fb
            bb = lo + gr * (hi - lo)
            fb = 0.0
            for i in range(3):
                fb += b2[i] / (1.0 / (1.0 - bb) + w[i] / bb)
        else:
            hi, bb, fb = bb, a, fa
            a = hi - gr * (hi - lo)
            fa = 0.0
            for i in range(3):
                fa += b2[i] / (1.0 / (1.0 - a) + w[i] / a)
    return max(fa, fb)


@njit(cache=True)
def closest_point(c, w, U, p):
    """The point of the ellipsoid (centre ``c``, ``Q = U diag(w) U^T``) closest to ``p`` (``p`` if inside).

    With ``q = U^T (p - c)`` the closest point is ``x_i = w_i q_i / (w_i + t)`` where ``t >= 0``
    solves ``g(t) = sum w_i q_i^2 / (w_i + t)^2 - 1 = 0``. ``g`` is convex and decreasing, so
    Newton's method started at ``t = 0`` (where ``g > 0`` outside) climbs to the root without
    overshooting: a few iterations where bisection needed a hundred.
    """
    q = U.T @ (p - c)
    inside = 0.0
    for i in range(3):
        inside += q[i] * q[i] / w[i]
    if inside <= 1.0:
        return p.copy()
    t = 0.0
    for _ in range(100):
        g = -1.0
        dg = 0.0
        for i in range(3):
            s = w[i] + t
            v = w[i] * q[i] * q[i] / (s * s)
            g += v
            dg -= 2.0 * v / s
        step = -g / dg
        t += step
        if step <= 1e-15 * max(t, 1.0):
            break
    x = np.empty(3)
    for i in range(3):
        x[i] = w[i] * q[i] / (w[i] + t)
    return c + U @ x


@njit(cache=True)
def min_distance(c1, w1, U1, c2, w2, U2):
    """Shortest distance between two disjoint ellipsoids by alternating closest points.

    Each step projects onto one ellipsoid the current point of the other; the distance
    decreases monotonically to the minimum (both sets are convex).
    """
    return min_distance_from(c1, w1, U1, c2, w2, U2, c2)[0]


@njit(cache=True)
def min_distance_from(c1, w1, U1, c2, w2, U2, start):
    """:func:`min_distance` started from the point ``start`` (the other ellipsoid's centre cold, or
    the last closest point of the pair warm: the pair moves little between calls, so a warm start
    converges in a step or two); returns the distance and the closest point on ellipsoid 1."""
    x = closest_point(c1, w1, U1, start)
    prev = math.inf
    dcur = math.inf
    for _ in range(200):
        y = closest_point(c2, w2, U2, x)
        x = closest_point(c1, w1, U1, y)
        dcur = math.sqrt((x[0] - y[0]) ** 2 + (x[1] - y[1]) ** 2 + (x[2] - y[2]) ** 2)
        if prev - dcur < 1e-9 * max(1.0, dcur):
            break
        prev = dcur
    return dcur, x


@njit(cache=True)
def clearance(c1, Q1, w1, U1, c2, Q2, w2, U2):
    """Surface clearance [m] (see :func:`flightsim.geometry.ellipsoid.clearance`) of two ellipsoids
    given with their shape matrices and eigen-decompositions."""
    return clearance_from(c1, Q1, w1, U1, c2, Q2, w2, U2, c2)[0]


@njit(cache=True)
def clearance_from(c1, Q1, w1, U1, c2, Q2, w2, U2, start):
    """:func:`clearance` with the distance iteration started from ``start``; also returns the
    closest point on ellipsoid 1 (the next call's warm start; ``start`` back when they overlap)."""
    d = c2 - c1
    dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if dist == 0.0:
        return -math.sqrt(w1.min()) - math.sqrt(w2.min()), start
    alpha = math.sqrt(max(k_max(Q1, Q2, d), 0.0))
    if alpha <= 1.0:
        return -dist * (1.0 / max(alpha, 1e-12) - 1.0), start
    return min_distance_from(c1, w1, U1, c2, w2, U2, start)


@njit(cache=True)
def sphere_distance(c1, r1, c2, w2, U2):
    """Distance [m] from a sphere (centre ``c1``, radius ``r1``) to a disjoint ellipsoid (centre
    ``c2``, ``Q2 = U2 diag(w2) U2^T``) in closed form per Newton step: the distance from ``c1`` to
    the ellipsoid's closest point, less ``r1``; also returns the sphere's point nearest the ellipsoid.

    The same minimum as :func:`min_distance_from` (between a sphere and a convex set the closest
    points lie on the line from the sphere's centre to the set's point nearest that centre) with
    one closest-point solve instead of alternating projections, on scalars (no temporaries)."""
    p0 = c1[0] - c2[0]
    p1 = c1[1] - c2[1]
    p2 = c1[2] - c2[2]
    q0 = U2[0, 0] * p0 + U2[1, 0] * p1 + U2[2, 0] * p2
    q1 = U2[0, 1] * p0 + U2[1, 1] * p1 + U2[2, 1] * p2
    q2 = U2[0, 2] * p0 + U2[1, 2] * p1 + U2[2, 2] * p2
    a0, a1, a2 = w2[0], w2[1], w2[2]
    t = 0.0
    for _ in range(100):
        s0, s1, s2 = a0 + t, a1 + t, a2 + t
        v0 = a0 * q0 * q0 / (s0 * s0)
        v1 = a1 * q1 * q1 / (s1 * s1)
        v2 = a2 * q2 * q2 / (s2 * s2)
        g = v0 + v1 + v2 - 1.0
        dg = -2.0 * (v0 / s0 + v1 / s1 + v2 / s2)
        step = -g / dg
        t += step
        if step <= 1e-15 * max(t, 1.0):
            break
    x0 = a0 * q0 / (a0 + t)
    x1 = a1 * q1 / (a1 + t)
    x2 = a2 * q2 / (a2 + t)
    # the ellipsoid's point, relative to the sphere's centre
    y0 = c2[0] + U2[0, 0] * x0 + U2[0, 1] * x1 + U2[0, 2] * x2 - c1[0]
    y1 = c2[1] + U2[1, 0] * x0 + U2[1, 1] * x1 + U2[1, 2] * x2 - c1[1]
    y2 = c2[2] + U2[2, 0] * x0 + U2[2, 1] * x1 + U2[2, 2] * x2 - c1[2]
    d = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    x = np.empty(3)
    f = r1 / d if d > 0.0 else 0.0
    x[0] = c1[0] + f * y0
    x[1] = c1[1] + f * y1
    x[2] = c1[2] + f * y2
    return d - r1, x


@njit(cache=True)
def clearances_from(ii, jj, c1, Q1, w1, U1, c2, Q2, w2, U2, start, apart, r1):
    """:func:`clearance_from` for many pairs in one call: pair ``k`` is ellipsoid ``ii[k]`` of the
    first set (centres ``c1`` (N, 3), shapes ``Q1`` (N, 3, 3), eigen-decompositions ``w1``, ``U1``)
    against ellipsoid ``jj[k]`` of the second. ``start`` (N, M, 3) holds each pair's last closest
    point (NaN: none yet, start from the other centre) and is updated in place. ``apart[k]``: the
    pair is known to be disjoint (a positive separation bound), so the overlap test is skipped
    and only the distance runs: :func:`sphere_distance` when the first is a sphere (``r1[i] > 0``,
    its radius; <= 0: an ellipsoid), else the alternating iteration."""
    out = np.empty(ii.shape[0])
    for k in range(ii.shape[0]):
        i, j = ii[k], jj[k]
        if apart[k] and r1[i] > 0.0:
            c, x = sphere_distance(c1[i], r1[i], c2[j], w2[j], U2[j])
        else:
            s = start[i, j] if not np.isnan(start[i, j, 0]) else c2[j]
            if apart[k]:
                c, x = min_distance_from(c1[i], w1[i], U1[i], c2[j], w2[j], U2[j], s)
            else:
                c, x = clearance_from(c1[i], Q1[i], w1[i], U1[i], c2[j], Q2[j], w2[j], U2[j], s)
        out[k] = c
        start[i, j, 0] = x[0]
        start[i, j, 1] = x[1]
        start[i, j, 2] = x[2]
    return out


@njit(cache=True)
def separation_bounds(c1, Q1, c2, Q2, out):
    """:func:`~flightsim.geometry.ellipsoid.separation_bound` of every pair ``(i, j)`` of ellipsoids
    ``c1[i], Q1[i]`` (N) and ``c2[j], Q2[j]`` (M) into ``out`` (N, M), without gathering the pairs.

    The same arithmetic, operation for operation: ``d = c2 - c1``, ``|d|`` as numpy's three-term sum
    ``(d0^2 + d1^2) + d2^2``, the support ``u^T Q u`` summed row by row as numpy's einsum does, and
    ``(|d| - h1) - h2`` (``-inf`` for coincident centres).
    """
    n, m = c1.shape[0], c2.shape[0]
    for i in range(n):
        for j in range(m):
            d0 = c2[j, 0] - c1[i, 0]
            d1 = c2[j, 1] - c1[i, 1]
            d2 = c2[j, 2] - c1[i, 2]
            dist = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
            if not dist > 0.0:
                out[i, j] = -np.inf
                continue
            u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
            a = 0.0
            b = 0.0
            for k in range(3):
                uk = u0 if k == 0 else (u1 if k == 1 else u2)
                a += uk * Q1[i, k, 0] * u0
                a += uk * Q1[i, k, 1] * u1
                a += uk * Q1[i, k, 2] * u2
                b += uk * Q2[j, k, 0] * u0
                b += uk * Q2[j, k, 1] * u1
                b += uk * Q2[j, k, 2] * u2
            # np.maximum(x, 0.0) then the root: NaN stays NaN
            h1 = math.sqrt(a) if a >= 0.0 else (a if math.isnan(a) else 0.0)
            h2 = math.sqrt(b) if b >= 0.0 else (b if math.isnan(b) else 0.0)
            out[i, j] = (dist - h1) - h2


@njit(cache=True)
def centre_distances(c1, c2, r1, r2, dist, gap):
    """Distances from every centre ``c1[i]`` (N) to every ``c2[j]`` (K) into ``dist`` (N, K), and the
    bounding-sphere gaps ``(dist - r1[i]) - r2[j]`` of its last ``M = len(r2)`` columns into ``gap`` (N, M).

    numpy's arithmetic of ``sqrt(((c1[:, None] - c2[None]) ** 2).sum(axis=2))``, term for term:
    each difference squared as ``x * x`` and the three summed in order.
    """
    n, k, m = c1.shape[0], c2.shape[0], r2.shape[0]
    for i in range(n):
        for j in range(k):
            d0 = c1[i, 0] - c2[j, 0]
            d1 = c1[i, 1] - c2[j, 1]
            d2 = c1[i, 2] - c2[j, 2]
            dist[i, j] = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
        for j in range(m):
            gap[i, j] = (dist[i, k - m + j] - r1[i]) - r2[j]
