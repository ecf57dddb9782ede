"""Ellipsoids arbitrarily oriented in space (paper section 3).

An ellipsoid is ``{p : (p - c)^T Q^-1 (p - c) <= 1}`` with the shape matrix
``Q = R diag(q^2) R^T``: semi-axes ``q`` (m) along the body axes, turned by the
Euler angles ``rho = (roll, pitch, yaw)`` (rad, the aerospace z-y-x sequence, NED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsim.geometry import _kernels as _k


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
        q = np.asarray(self.semi_axes_m, dtype=float).tolist()
        if not any(map(math.isnan, q)):  # Python's min and max are numpy's, exactly, without a NaN
            return min(q), max(q)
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


def touch_scale(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> float:
    """Scale ``alpha`` (>= 0) by which both ellipsoids, scaled about their centres, just touch.

    ``alpha > 1``: apart; ``alpha <= 1``: they intersect (an exact test for arbitrary
    orientations, not a bounding-sphere shortcut). ``alpha^2 = max_s d^T (Q1/(1-s) + Q2/s)^-1 d``
    over ``s`` in (0, 1), a concave function zero at both ends (Gilitschenski and Hanebeck 2014:
    the ellipsoids overlap iff it is <= 1), maximised by golden section after the joint
    diagonalisation of ``(Q1, Q2)`` makes each evaluation O(3) (:func:`_kernels.k_max`).
    """
    d = np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float)
    if not np.any(d):
        return 0.0
    return math.sqrt(max(_k.k_max(np.ascontiguousarray(Q1, dtype=float), np.ascontiguousarray(Q2, dtype=float), d),
                         0.0))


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


@dataclass(frozen=True, slots=True)
class Body:
    """A shape matrix with everything the contact tests need of it, computed once.

    Attributes
    ----------
    Q : ndarray, shape (3, 3)
        Shape matrix [m^2].
    w : ndarray, shape (3,)
        Its eigenvalues, ascending: the squared semi-axes [m^2].
    U : ndarray, shape (3, 3)
        Its eigenvectors (columns).
    r_in, r_out : float
        Smallest and largest semi-axis [m]: inscribed and bounding sphere radii.
    sphere : float or None
        The radius when ``Q`` is a sphere's (its tests are closed-form), else None.
    """

    Q: np.ndarray
    w: np.ndarray
    U: np.ndarray
    r_in: float
    r_out: float
    sphere: float | None

    @staticmethod
    def of(Q: np.ndarray) -> Body:
        Q = np.ascontiguousarray(Q, dtype=float)
        w, U = np.linalg.eigh(Q)
        return Body(Q, w, np.ascontiguousarray(U), math.sqrt(float(w[0])), math.sqrt(float(w[-1])), _is_sphere(Q))


def body_clearance(c1, b1: Body, c2, b2: Body) -> float:
    """:func:`clearance` of two :class:`Body` shapes centred at ``c1``, ``c2`` [m]."""
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    if b1.sphere is not None and b2.sphere is not None:
        d = c2 - c1
        return math.sqrt(float(d @ d)) - b1.sphere - b2.sphere
    return _k.clearance(c1, b1.Q, b1.w, b1.U, c2, b2.Q, b2.w, b2.U)


def separation_bound(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> np.ndarray:
    """Lower bound of the clearance of many ellipsoid pairs at once [m]: the gap along the centre line.

    With ``u`` the unit vector from ``c1`` to ``c2``, every point of ellipsoid 1 lies within
    ``sqrt(u^T Q1 u)`` of ``c1`` along ``u`` (the support function), so the clearance is at least
    ``|d| - sqrt(u^T Q1 u) - sqrt(u^T Q2 u)``; a positive bound proves the pair apart. Tighter
    than bounding spheres for elongated shapes, and as cheap.

    Parameters
    ----------
    c1, c2 : ndarray, shape (..., 3)
    Q1, Q2 : ndarray, shape (..., 3, 3)
        Broadcast against each other.
    """
    d = np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float)
    dist = np.sqrt(np.sum(d * d, axis=-1))
    u = d / np.where(dist > 0.0, dist, 1.0)[..., None]
    h1 = np.sqrt(np.maximum(np.einsum("...i,...ij,...j->...", u, Q1, u), 0.0))
    h2 = np.sqrt(np.maximum(np.einsum("...i,...ij,...j->...", u, Q2, u), 0.0))
    return np.where(dist > 0.0, dist - h1 - h2, -np.inf)


def separation_bounds(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> np.ndarray:
    """:func:`separation_bound` of every pair of ``c1[i], Q1[i]`` and ``c2[j], Q2[j]``, shape (N, M) [m].

    One compiled pass over the pairs (the same numbers, bit for bit), where gathering every pair's
    shapes for :func:`separation_bound` moves N M (3, 3) matrices.

    Parameters
    ----------
    c1 : ndarray, shape (N, 3)
    Q1 : ndarray, shape (N, 3, 3)
    c2 : ndarray, shape (M, 3)
    Q2 : ndarray, shape (M, 3, 3)
    """
    c1, c2 = (np.ascontiguousarray(c, dtype=float).reshape(-1, 3) for c in (c1, c2))
    Q1, Q2 = (np.ascontiguousarray(Q, dtype=float).reshape(-1, 3, 3) for Q in (Q1, Q2))
    out = np.empty((c1.shape[0], c2.shape[0]))
    _k.separation_bounds(c1, Q1, c2, Q2, out)
    return out


def body_intersects(c1, b1: Body, c2, b2: Body) -> bool:
    """:func:`intersects` of two :class:`Body` shapes."""
    d = np.asarray(c2, dtype=float) - np.asarray(c1, dtype=float)
    dist = math.sqrt(float(d @ d))
    if dist > b1.r_out + b2.r_out:
        return False
    if dist <= b1.r_in + b2.r_in:
        return True
    return _k.k_max(b1.Q, b2.Q, d) <= 1.0


def clearance(c1, Q1: np.ndarray, c2, Q2: np.ndarray) -> float:
    """Surface clearance [m] between two ellipsoids: the shortest distance between them when
    apart; when they overlap, minus the depth along the centre line (``-|d| (1/alpha - 1)``
    at the touching scale ``alpha``). Exact for two spheres either way (``|d| - r1 - r2``).
    """
    return body_clearance(c1, Body.of(Q1), c2, Body.of(Q2))


def closest_point(c, Q: np.ndarray, p) -> np.ndarray:
    """The point of the ellipsoid ``(x-c)^T Q^-1 (x-c) <= 1`` closest to ``p`` (``p`` if inside)."""
    b = Body.of(Q)
    return _k.closest_point(np.asarray(c, dtype=float), b.w, b.U, np.asarray(p, dtype=float))
