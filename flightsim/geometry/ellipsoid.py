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
