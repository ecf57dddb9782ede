"""Ellipsoids arbitrarily oriented in space (paper section 3).

An ellipsoid is ``{p : (p - c)^T Q^-1 (p - c) <= 1}`` with the shape matrix
``Q = R diag(q^2) R^T``: semi-axes ``q`` (m) along the body axes, turned by the
Euler angles ``rho = (roll, pitch, yaw)`` (rad, the aerospace z-y-x sequence, NED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def rotation(euler_rad) -> np.ndarray:
    """Body-to-NED rotation for ``(roll, pitch, yaw)`` [rad], shape (3, 3)."""
    phi, theta, psi = euler_rad
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


@dataclass(frozen=True, slots=True)
class Ellipsoid:
    """Shape and orientation of an ellipsoid; its centre is given where it is used.

    Attributes
    ----------
    semi_axes_m : ndarray, shape (3,)
        ``q``, along the body x, y, z axes [m].
    euler_rad : ndarray, shape (3,)
        ``rho`` = (roll, pitch, yaw) [rad].
    """

    semi_axes_m: np.ndarray
    euler_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def sphere(radius_m: float) -> Ellipsoid:
        return Ellipsoid(np.full(3, float(radius_m)), np.zeros(3))

    def shape(self, yaw_offset_rad: float = 0.0) -> np.ndarray:
        """``Q = R diag(q^2) R^T`` [m^2], turned by an extra yaw (an ellipsoid that follows a vehicle)."""
        e = np.asarray(self.euler_rad, dtype=float) + [0.0, 0.0, yaw_offset_rad]
        R = rotation(e)
        return R @ np.diag(np.square(self.semi_axes_m)) @ R.T

    @property
    def is_sphere(self) -> bool:
        q = self.semi_axes_m
        return bool(q[0] == q[1] == q[2])

    @property
    def radii(self) -> tuple[float, float]:
        """(smallest, largest) semi-axis [m]."""
        return float(np.min(self.semi_axes_m)), float(np.max(self.semi_axes_m))

    def contains(self, center_m, point_m, yaw_offset_rad: float = 0.0) -> bool:
        d = np.asarray(point_m, dtype=float) - np.asarray(center_m, dtype=float)
        return float(d @ np.linalg.solve(self.shape(yaw_offset_rad), d)) <= 1.0


def minkowski_outer(Q1: np.ndarray, Q2: np.ndarray) -> np.ndarray:
    """Shape matrix of an ellipsoid containing the Minkowski sum of two centred ellipsoids.

    ``Q = (1 + 1/p) Q1 + (1 + p) Q2`` with ``p = sqrt(tr Q1 / tr Q2)``, the trace-minimal
    member of the family of outer bounds (Kurzhanski and Valyi 1997); exact for two
    spheres (radius ``r1 + r2``).
    """
    p = math.sqrt(float(np.trace(Q1)) / float(np.trace(Q2)))
    return (1.0 + 1.0 / p) * Q1 + (1.0 + p) * Q2


def _k_max(Q1: np.ndarray, Q2: np.ndarray, d: np.ndarray) -> float:
    """``max_s d^T (Q1/(1-s) + Q2/s)^-1 d`` over ``s`` in (0, 1): the squared scale ``alpha^2``
    at which the two ellipsoids, grown or shrunk about their centres, just touch.

    The function is concave in ``s`` and zero at both ends, so a golden-section search
    finds its maximum (Gilitschenski and Hanebeck 2014: the ellipsoids overlap iff it is
    <= 1). The joint diagonalisation of ``(Q1, Q2)`` makes each evaluation O(3).
    """
    # Simultaneous diagonalisation: Q1 = L L^T, L^-1 Q2 L^-T = V diag(w) V^T.
    L = np.linalg.cholesky(Q1)
    Li = np.linalg.inv(L)
    w, V = np.linalg.eigh(Li @ Q2 @ Li.T)
    b = V.T @ (Li @ d)
    b2 = b * b

    def f(s: float) -> float:
        # d^T (Q1/(1-s) + Q2/s)^-1 d = sum b_i^2 / (1/(1-s) + w_i/s)
        return float(np.sum(b2 / (1.0 / (1.0 - s) + w / s)))

    # f is concave on (0, 1) with f(0) = f(1) = 0: maximise it; its maximum is alpha^2.
    lo, hi = 0.0, 1.0
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    a, bb = hi - gr * (hi - lo), lo + gr * (hi - lo)
    fa, fb = f(a), f(bb)
    for _ in range(60):
        if fa < fb:
            lo, a, fa = a, bb, fb
            bb = lo + gr * (hi - lo)
            fb = f(bb)
        else:
            hi, bb, fb = bb, a, fa
            a = hi - gr * (hi - lo)
            fa = f(a)
    return max(fa, fb)


def touch_scale(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> float:
    """Scale ``alpha`` (>= 0) by which both ellipsoids, scaled about their centres, just touch.

    ``alpha > 1``: apart; ``alpha <= 1``: they intersect (an exact test for arbitrary
    orientations, not a bounding-sphere shortcut).
    """
    d = np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float)
    if not np.any(d):
        return 0.0
    return math.sqrt(max(_k_max(Q1, Q2, d), 0.0))


def intersects(c1, Q1: np.ndarray, c2, Q2: np.ndarray, radii1: tuple[float, float] | None = None,
               radii2: tuple[float, float] | None = None) -> bool:
    """Whether two ellipsoids (centres ``c``, shape matrices ``Q``) share a point.

    ``radii`` = (smallest, largest) semi-axis, if the caller knows them (saves two
    eigen-decompositions): bounding and inscribed spheres settle most cases, the exact
    test decides the rest.
    """
    d = np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float)
    dist = math.sqrt(float(d @ d))
    i1, r1 = radii1 if radii1 is not None else _radii(Q1)
    i2, r2 = radii2 if radii2 is not None else _radii(Q2)
    if dist > r1 + r2:
        return False
    if dist <= i1 + i2:
        return True
    return touch_scale(c1, Q1, c2, Q2) <= 1.0


def _radii(Q: np.ndarray) -> tuple[float, float]:
    w = np.linalg.eigvalsh(Q)
    return math.sqrt(float(w[0])), math.sqrt(float(w[-1]))


def _is_sphere(Q: np.ndarray) -> float | None:
    r2 = float(Q[0, 0])
    off = abs(Q[0, 1]) + abs(Q[0, 2]) + abs(Q[1, 2])
    if off <= 1e-12 * r2 and abs(Q[1, 1] - r2) <= 1e-12 * r2 and abs(Q[2, 2] - r2) <= 1e-12 * r2:
        return math.sqrt(r2)
    return None


def clearance(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> float:
    """Surface clearance [m] between two ellipsoids: the shortest distance between them when
    apart; when they overlap, minus the depth along the centre line (``-|d| (1/alpha - 1)``
    at the touching scale ``alpha``). Exact for two spheres either way (``|d| - r1 - r2``).
    """
    c1, c2 = np.asarray(c1, dtype=float), np.asarray(c2, dtype=float)
    d = c2 - c1
    dist = float(np.linalg.norm(d))
    r1, r2 = _is_sphere(Q1), _is_sphere(Q2)
    if r1 is not None and r2 is not None:
        return dist - r1 - r2
    alpha = touch_scale(c1, Q1, c2, Q2)
    if alpha <= 1.0:
        return -dist * (1.0 / max(alpha, 1e-12) - 1.0) if dist > 0 else -math.sqrt(float(np.min(
            np.linalg.eigvalsh(Q1)))) - math.sqrt(float(np.min(np.linalg.eigvalsh(Q2))))
    return _min_distance(c1, Q1, c2, Q2)


def _min_distance(c1, Q1, c2, Q2) -> float:
    """Shortest distance between two disjoint ellipsoids: alternating closest points.

    Each step projects onto one ellipsoid the current point of the other; the distance
    decreases monotonically to the minimum (both sets are convex).
    """
    y = c2.copy()
    x = closest_point(c1, Q1, y)
    prev = math.inf
    for _ in range(200):
        y = closest_point(c2, Q2, x)
        x = closest_point(c1, Q1, y)
        dcur = float(np.linalg.norm(x - y))
        if prev - dcur < 1e-9 * max(1.0, dcur):
            break
        prev = dcur
    return float(np.linalg.norm(x - y))


def closest_point(c, Q: np.ndarray, p) -> np.ndarray:
    """The point of the ellipsoid ``(x-c)^T Q^-1 (x-c) <= 1`` closest to ``p`` (``p`` if inside)."""
    w, U = np.linalg.eigh(Q)  # semi-axes^2 and axes
    q = U.T @ (np.asarray(p, dtype=float) - c)
    if float(np.sum(q * q / w)) <= 1.0:
        return np.asarray(p, dtype=float).copy()
    # x_i = w_i q_i / (w_i + t), with t >= 0 the root of sum w_i q_i^2 / (w_i + t)^2 = 1 (monotone).
    lo, hi = 0.0, float(np.linalg.norm(q)) * math.sqrt(float(w.max())) + 1.0
    for _ in range(100):
        t = 0.5 * (lo + hi)
        if float(np.sum(w * q * q / (w + t) ** 2)) > 1.0:
            lo = t
        else:
            hi = t
    t = 0.5 * (lo + hi)
    return c + U @ (w * q / (w + t))
