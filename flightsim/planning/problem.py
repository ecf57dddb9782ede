"""One planning problem of the trajectory control unit (paper section 4.4), with exact gradients.

Decision variables: the UAV setpoints over the control horizon,
``R = [r(0), ..., r(h_c - 1)]``, ``r = [r_s, r_theta, r_z]`` (shape (3 h_c,)); after
``h_c`` the last one is held.

Prediction (eq. 24): the outputs of the UAV's internal model are affine in ``R``,
``y(k+tau) = y_free(tau) + Phi(tau) R`` (G(z) is linear), and the positions follow
the motion equations plus the predicted disturbance ``d(k+tau)``::

    [x, y](k+tau) = p0 + ts sum_(j<tau) v_j + d_xy(k+tau)                 (eq. 11, Euler)
    [x, y](k+tau) = p0 + ts sum_(j<tau) (v_j + v_(j+1)) / 2 + d_xy(k+tau)   (trapezoid)
    z(k+tau)      = y_z(k+tau) + d_z(k+tau)

with ``v_j = (s_j + a(theta_j)) [cos theta_j, sin theta_j]``, ``a`` the along-track
disturbance of the ``"wind"`` model (``a = b + w_n cos theta + w_e sin theta``,
``wind_mps = [b, w_n, w_e]``; zero otherwise: :mod:`flightsim.planning.uav_model`).
Index convention: ``P[tau - 1]`` (``trajectory``) is the position at ``k + tau``, tau =
1..h_p, from the outputs ``y[0..tau]`` at ``k..k+tau``; so is ``dist_m[tau - 1]``.

Objective (eq. 25) ``j = j_r + j_obt + j_tgt``:

* eq. 26, ``j_r = dR^T Lambda dR`` with ``dr(0) = r(0) - r(k-1)``;
* eq. 27, ``j_obt = sum_i sum_tau k1_i / sqrt|M| exp(-chi^T (k2 M)^-1 chi / 2)`` with
  ``chi`` of eq. 28 and ``M`` the predicted variance of the obstacle's centre (eq. 29)
  enlarged by the obstacle and UAV safety ellipsoids (see :mod:`flightsim.planning.tcu`);
* eqs. 30-31, ``j_tgt = sum_tau ||n_uav - n_tgt||``, smoothed as ``sqrt(d^2 + eps^2)``
  so that its gradient exists at interception.

Constraints, each as ``g(R) >= 0``: eq. 32 on ``dR``; eq. 33 as bounds on ``R``;
eq. 34, every predicted position inside the current sensor ellipsoid; eq. 35, the 3-D
speed of the internal model, ``sqrt(s^2 + zdot^2)``, inside its bounds at every step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flightsim.planning import _kernels
from flightsim.planning._linalg import det as _det
from flightsim.planning._linalg import inv as _inv

#: The increment matrices of :func:`_increment_matrix`, per size.
_D_CACHE: dict[int, np.ndarray] = {}


def _increment_matrix(n: int) -> np.ndarray:
    """``D`` with ``dR = D R - [r_prev, 0, ...]``, shape (n, n); made once per size and read only
    (every sample's problem has the same one)."""
    D = _D_CACHE.get(n)
    if D is None:
        D = _D_CACHE[n] = np.eye(n) - np.eye(n, k=-3)
        D.flags.writeable = False
    return D


def _tile(v, reps: int) -> np.ndarray:
    """``np.tile`` of a (3,) vector as floats, a fresh (3 reps,) array (a copy of its values, as
    np.tile makes, for a fraction of its overhead)."""
    out = np.empty((reps, 3))
    out[:] = np.asarray(v, dtype=float)
    return out.reshape(-1)


@dataclass(frozen=True, slots=True)
class ObstacleTerm:
    """One known obstacle's predicted centre and enlarged variance over the horizon.

    Attributes
    ----------
    position_m : ndarray, shape (h_p, 3)
        ``n_obt(k+tau|k)``, tau = 1..h_p.
    M_m2 : ndarray, shape (h_p, 3, 3)
        ``M`` of eq. 29 after enlargement.
    k1 : float
        The weight ``k1`` of eq. 27 for this obstacle (already scaled, see the TCU).
    """

    position_m: np.ndarray
    M_m2: np.ndarray
    k1: float


class ObstacleStack(Sequence):
    """Many obstacles' eq. 27 terms as stacked arrays (what the TCU builds each sample), read as a
    sequence of :class:`ObstacleTerm` (each made when asked for).

    A fleet's UAV has dozens of terms each sample (obstacles and peers' plans); the planner needs
    them stacked, so they are kept stacked rather than made into objects and stacked again.

    Parameters
    ----------
    positions_m : ndarray, shape (o, h_p, 3)
    M_m2 : ndarray, shape (o, h_p, 3, 3)
    k1 : ndarray, shape (o,)
        Contiguous float arrays (taken as they are, not copied).
    """

    __slots__ = ("M_m2", "k1", "positions_m")

    def __init__(self, positions_m: np.ndarray, M_m2: np.ndarray, k1: np.ndarray) -> None:
        if not (positions_m.shape[0] == M_m2.shape[0] == k1.shape[0]):
            raise ValueError(f"{positions_m.shape[0]} positions, {M_m2.shape[0]} variances, {k1.shape[0]} weights")
        self.positions_m, self.M_m2, self.k1 = positions_m, M_m2, k1

    def __len__(self) -> int:
        return self.k1.shape[0]

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(len(self))[i]]
        return ObstacleTerm(self.positions_m[i], self.M_m2[i], float(self.k1[i]))

    def joined(self, other: ObstacleStack) -> ObstacleStack:
        """This stack's terms, then ``other``'s, in one stack."""
        return ObstacleStack(np.concatenate((self.positions_m, other.positions_m)),
                             np.concatenate((self.M_m2, other.M_m2)), np.concatenate((self.k1, other.k1)))


@dataclass(frozen=True, slots=True)
class PlanningProblem:
    """Everything one solve needs; built by the TCU each sample (SI units, radians)."""

    ts_s: float
    h_c: int
    h_p: int
    y_free: np.ndarray  # (h_p + 1, 3) outputs at k..k+h_p with R = 0
    phi: np.ndarray  # (h_p + 1, 3, 3 h_c) d y / d R
    p0_m: np.ndarray  # (3,) internal-model position at k
    dist_m: np.ndarray  # (h_p, 3) predicted disturbance at k+1..k+h_p
    r_prev: np.ndarray  # (3,) setpoints applied over the last period
    r_lo: np.ndarray  # (3,) eq. 33
    r_hi: np.ndarray
    dr_lo: np.ndarray  # (3,) eq. 32
    dr_hi: np.ndarray
    lam: np.ndarray  # (3,) Lambda per channel, eq. 26 [cost / unit^2]
    target_m: np.ndarray | None = None  # (h_p, 3) n_tgt(k+tau|k)
    obstacles: tuple[ObstacleTerm, ...] | ObstacleStack = ()
    k2: float = 1.0
    sensor_center_m: np.ndarray | None = None  # (3,) eq. 34
    sensor_Qinv: np.ndarray | None = None  # (3, 3)
    speed_lo_mps: float = 0.0  # eq. 35
    speed_hi_mps: float = np.inf
    eps_m: float = 1.0
    trapezoid: bool = False  # the position update (module docstring); False: eq. 11 (Euler)
    wind_mps: np.ndarray | None = None  # (3,) [b, w_n, w_e] along-track disturbance [m/s]; None: zero
    #: Constants computed once per problem (:meth:`_pre`); not an argument, so that
    #: ``dataclasses.replace`` gives a new problem a cache of its own.
    _cache: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @property
    def n(self) -> int:
        return 3 * self.h_c

    # --- constants of the problem, computed once ------------------------------------

    def _pre(self) -> dict:
        pre = self._cache.get("pre")
        if pre is not None:
            return pre
        n = self.n
        hc = self.h_c
        pre = {
            "D": _increment_matrix(n), "lam": _tile(self.lam, hc),
            "phi2": np.ascontiguousarray(self.phi.reshape(-1, n), dtype=float),
            "has_speed": bool(np.isfinite(self.speed_hi_mps) or self.speed_lo_mps > 0.0),
            # An infinite upper speed bound is a row that never binds (and keeps one code path).
            "speed_hi": float(self.speed_hi_mps) if np.isfinite(self.speed_hi_mps) else 1e4,
            "lam3": np.ascontiguousarray(self.lam, dtype=float),
            "target": (np.ascontiguousarray(self.target_m, dtype=float) if self.target_m is not None
                       else np.zeros((self.h_p, 3))),
            "O": np.zeros((0, self.h_p, 3)), "Minv": np.zeros((0, self.h_p, 3, 3)), "coef": np.zeros((0, self.h_p)),
            "sc": (np.ascontiguousarray(self.sensor_center_m, dtype=float) if self.sensor_center_m is not None
                   else np.zeros(3)),
            "sQ": (np.ascontiguousarray(self.sensor_Qinv, dtype=float) if self.sensor_Qinv is not None
                   else np.zeros((3, 3))),
            # Contiguous float copies of the small vectors, for the compiled solver and clip_plan.
            **{k: np.ascontiguousarray(getattr(self, k), dtype=float)
               for k in ("r_prev", "dr_lo", "dr_hi", "r_lo", "r_hi", "p0_m", "y_free", "dist_m")},
            "wind": (np.ascontiguousarray(self.wind_mps, dtype=float) if self.wind_mps is not None
                     else np.zeros(3)),
            "lo": _tile(self.r_lo, hc),
            "hi": _tile(self.r_hi, hc),
            "rng": _tile(np.maximum(np.asarray(self.dr_hi, float) - np.asarray(self.dr_lo, float), 1e-9), hc),
        }
        if self.obstacles:
            obs = self.obstacles
            if isinstance(obs, ObstacleStack):  # stacked already (the same values)
                M, O, k1 = obs.M_m2, obs.positions_m, obs.k1
            else:
                M = np.stack([ob.M_m2 for ob in obs])  # (o, h_p, 3, 3)
                O = np.stack([ob.position_m for ob in obs])
                k1 = np.array([ob.k1 for ob in obs])
            pre["O"] = np.ascontiguousarray(O, dtype=float)
            pre["Minv"] = np.ascontiguousarray(_inv(self.k2 * M))  # positive definite
            pre["coef"] = np.ascontiguousarray(k1[:, None] / np.sqrt(_det(M)))
        self._cache["pre"] = pre
        return pre

    # --- prediction -----------------------------------------------------------------

    def trajectory(self, R: np.ndarray):
        """Outputs ``y`` (h_p+1, 3), positions ``P`` (h_p, 3) and ``dP/dR`` (h_p, 3, n) for ``R``."""
        e = self._eval(R)
        J = np.stack([e["Jx"], e["Jy"], e["Jz"]], axis=1)
        return e["y"], e["P"], J

    def path(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`trajectory` without the Jacobian: ``y`` and ``P`` (the problem's own arrays: copy
        them to keep or change them)."""
        e = self._eval(R)
        return e["y"], e["P"]

    def _eval(self, R: np.ndarray) -> dict:
        """Trajectory, cost and gradient at ``R``, cached for the last ``R`` (the solver asks
        for cost and constraints at the same point). The loops are compiled
        (:func:`flightsim.planning._kernels.evaluate`)."""
        R = np.ascontiguousarray(R, dtype=float)
        key = R.tobytes()
        hit = self._cache.get("eval")
        if hit is not None and hit[0] == key:
            return hit[1]
        pre = self._pre()
        y, P, Jx, Jy, Jz, dr, j_r, j_tgt, j_obt, g = _kernels.evaluate(
            R, self.y_free, pre["phi2"], self.p0_m, self.dist_m, self.ts_s, self.r_prev, pre["lam3"],
            pre["target"], self.target_m is not None, self.eps_m, pre["O"], pre["Minv"], pre["coef"],
            bool(self.trapezoid), pre["wind"])
        out = {"y": y, "P": P, "Jx": Jx, "Jy": Jy, "Jz": Jz, "dr": dr, "j_r": j_r, "j_tgt": j_tgt,
               "j_obt": j_obt, "f": j_r + j_tgt + j_obt, "g": g}
        self._cache["eval"] = (key, out)
        return out

    def increments(self, R: np.ndarray) -> np.ndarray:
        """``dR`` (h_c, 3): ``dr(0) = r(0) - r(k-1)``, ``dr(i) = r(i) - r(i-1)``."""
        return self._eval(R)["dr"].reshape(self.h_c, 3)

    # --- objective -----------------------------------------------------------------

    def terms(self, R: np.ndarray) -> dict[str, float]:
        """The three criteria of eq. 25 at ``R``."""
        e = self._eval(R)
        return {"j_r": e["j_r"], "j_obt": e["j_obt"], "j_tgt": e["j_tgt"]}

    def cost(self, R: np.ndarray) -> float:
        return self._eval(R)["f"]

    def cost_grad(self, R: np.ndarray) -> tuple[float, np.ndarray]:
        """``j`` and ``dj/dR`` (exact)."""
        e = self._eval(R)
        return e["f"], e["g"].copy()

    def gauss_newton_hessian(self, R: np.ndarray) -> np.ndarray:
        """A positive semi-definite approximation of ``d2j/dR2``, shape (n, n).

        Exact for ``j_r``; for the position terms ``J^T W J`` with ``W`` the exact Hessian
        of the target term in the positions and the outer-product part of the obstacle
        potential's (the curvature of the motion equations themselves is left out).
        Used to precondition the solver, not in its line search.
        """
        e = self._eval(R)
        pre = self._pre()
        P = e["P"]
        W = np.zeros((self.h_p, 3, 3))
        if self.target_m is not None:
            d = P - self.target_m
            nrm = np.sqrt(np.sum(d * d, axis=1) + self.eps_m**2)
            W += (np.eye(3)[None] - np.einsum("ti,tj->tij", d, d) / (nrm**2)[:, None, None]) / nrm[:, None, None]
        if self.obstacles:
            chi = P[None] - pre["O"]
            Mc = np.einsum("otij,otj->oti", pre["Minv"], chi)
            V = pre["coef"] * np.exp(-0.5 * np.sum(chi * Mc, axis=2))
            W += np.einsum("ot,oti,otj->tij", V, Mc, Mc)
        J = np.stack([e["Jx"], e["Jy"], e["Jz"]], axis=1)
        H = np.einsum("tin,tij,tjm->nm", J, W, J)
        H += 2.0 * pre["D"].T @ (pre["lam"][:, None] * pre["D"])
        return H

    # --- constraints (g(R) >= 0) --------------------------------------------------

    def constraints(self, R: np.ndarray, speed: bool = True) -> np.ndarray:
        return self._constraints(R, jac=False, speed=speed)[0]

    def constraints_jac(self, R: np.ndarray, speed: bool = True) -> np.ndarray:
        return self._constraints(R, jac=True, speed=speed)[1]

    def _constraints(self, R: np.ndarray, jac: bool, speed: bool = True):
        """All of eqs. 32, 34, 35 as ``g >= 0``, each scaled to order one (SQP steps need that):
        increments by their range, the sensor ellipsoid as ``1 - e^T Q^-1 e``, squared speeds
        by the squared upper bound. ``speed=False`` leaves out eq. 35 (screening starts)."""
        e = self._eval(R)
        pre = self._pre()
        return _kernels.constraints(
            e["y"], e["P"], e["Jx"], e["Jy"], e["Jz"], e["dr"], self.dr_lo, self.dr_hi,
            self.sensor_Qinv is not None, pre["sc"], pre["sQ"], bool(speed and pre["has_speed"]),
            float(self.speed_lo_mps), pre["speed_hi"], self.ts_s, pre["phi2"], jac)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 33 as bounds on ``R``, shape (n,) each."""
        pre = self._pre()
        return pre["lo"].copy(), pre["hi"].copy()

    def violation(self, R: np.ndarray) -> float:
        """Largest violation of eqs. 32-35 at ``R`` (0 if feasible), relative to each constraint's scale."""
        pre = self._pre()
        return float(max(0.0, (pre["lo"] - R).max(), (R - pre["hi"]).max(), -self.constraints(R).min()))
