"""The UAV's own prediction (paper section 4.3, eq. 24): internal model plus disturbance observer.

* **Deterministic part**: the UAV's identified G(z) runs as an internal model beside
  the real UAV, driven by the very setpoints sent to the autopilot, with motion
  equations for its position. It is never corrected by measurements (the
  internal-model structure of GlobPC, Desbiens et al. 2000): what it misses is the
  disturbance. The position update is either the paper's eq. 11 (forward Euler,
  ``p(k+1) = p(k) + ts v(k)``) or the trapezoidal rule
  ``p(k+1) = p(k) + ts (v(k) + v(k+1)) / 2`` (:data:`POSITION_UPDATES`), with
  ``v = s [cos theta, sin theta]`` the planar velocity of the model's outputs.
* **Stochastic part**: the disturbance ``xi = n_measured - n_model`` is observed and
  predicted over the horizon by one of :data:`DISTURBANCES`:

  - ``"offset"``: the paper's integrating disturbance model, ``xi(k+1) = xi(k) + e``
    per axis (a random walk, its steady-state Kalman filter); prediction
    ``xi(k+tau) = xi_hat``, constant;
  - ``"ramp"``: a doubly integrating model per axis, ``xi(k+1) = xi(k) + ts w(k)``,
    ``w(k+1) = w(k) + e`` (an alpha-beta filter); prediction
    ``xi(k+tau) = xi_hat + tau ts w_hat``;
  - ``"wind"``: the autopilot holds the course over ground, so a wind ``w`` (and an
    error ``b`` of the model's speed) can change the ground speed along the track and
    nothing across it. (It holds the ground speed too, but only while the airspeed that
    needs lies in the airframe's envelope: beyond it, a strong tail or head wind, the
    airspeed is held and the wind acts along the track.) The ground velocity is
    ``(s + a(theta)) u(theta)`` with ``u = [cos theta, sin theta]`` and ``a(theta) = b + w_n cos theta + w_e sin theta``.
    A time-varying Kalman filter estimates ``[xi_x, xi_y, b, w_n, w_e]`` from the
    residuals, the headings of the internal model giving the regressor; ``z`` has the
    offset model. The prediction is an offset plus the along-track term, which turns
    with the planned track: it enters the motion equations of the plan
    (:class:`~flightsim.planning.problem.PlanningProblem` ``wind_mps``), not as a fixed
    additive trajectory. ``b`` is held at zero by default (``speed_bias_prior_mps``):
    in straight flight it cannot be told from the along-track wind;
  - ``"gust"``: the ramp with a drift rate that decays over a correlation time (a
    first-order Gauss-Markov velocity, the Dryden turbulence seen from the horizon):
    ``xi(k+tau) = xi_hat + ts w_hat sum_(j<tau) a^j``, ``a = exp(-ts / T)``;
  - ``"mixture"``: the others side by side, weighted by their recent prediction errors
    (:class:`MixtureObserver`).

Every estimate is a :class:`DisturbanceEstimate`: an additive part (offset and rate,
``xi_add(k+tau) = offset + ts rate sum_(j<tau) decay^j``, or an explicit path for the
mixture) and the along-track coefficients ``wind_mps = [b, w_n, w_e]`` (zero but for
``wind`` and ``mixture``).

Measured on paper case 2 (replay error at tau = 10, closed loop; see
:class:`MixtureObserver` and ``benchmarks/planner.py --disturbances``): the trapezoidal
update is about three times more accurate than eq. 11 for the same setpoints. The
autopilot holds the ground speed and course in weather, so a steady wind and the slow part
of turbulence are rejected by its loops: ``offset`` then predicts best in calm air, a 5 m/s
wind and moderate turbulence, and ``wind`` only where the airspeed floor keeps the ground
speed off the plan (a strong tail wind). ``mixture`` starts from ``offset`` and hands the
weight to a challenger only once it predicts clearly better: the default.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_are

from flightsim.identification.model import ObjectModel
from flightsim.planning import _kernels
from flightsim.planning._linalg import inv as _inv

#: The 5 x 5 identity of the wind filter's update, read only.
_EYE5 = np.eye(5)
_EYE5.flags.writeable = False

#: Position updates of the internal model and of the plan's prediction.
POSITION_UPDATES = ("trapezoid", "euler")
#: Disturbance models (module docstring).
DISTURBANCES = ("mixture", "wind", "gust", "ramp", "offset")


def ground_velocity(s: float, theta: float, wind_mps=None) -> np.ndarray:
    """Planar ground velocity ``(s + a(theta)) [cos theta, sin theta]`` [m/s], shape (2,).

    ``wind_mps`` = ``[b, w_n, w_e]`` [m/s] (None: zero), ``a = b + w_n cos theta + w_e sin theta``.
    """
    c, sn = math.cos(theta), math.sin(theta)
    g = s
    if wind_mps is not None:
        g += wind_mps[0] + wind_mps[1] * c + wind_mps[2] * sn
    return np.array([g * c, g * sn])


def motion_positions(y: np.ndarray, p0_m, ts_s: float, trapezoid: bool, wind_mps=None,
                     with_z: bool = False) -> np.ndarray:
    """Planar positions of the motion equations from outputs ``y`` (n+1, 3) at k..k+n.

    Returns (n, 2): ``[x, y](k+tau)``, tau = 1..n, from ``p0_m[:2]`` at k (Euler, eq. 11:
    ``p += ts v(k+tau-1)``; trapezoid: ``p += ts (v(k+tau-1) + v(k+tau)) / 2``). The
    reference of :func:`flightsim.planning._kernels.evaluate`. ``with_z``: (n, 3), the outputs'
    ``z(k+tau)`` as third column (``np.column_stack([xy, y[1:, 2]])``, the same numbers).
    """
    # compiled: the Python floats' operations in their order (p0 + ts cumsum(step) per axis, from the
    # first step on), so the same bits, without numpy's per-call cost on a dozen rows
    return _kernels.motion_positions(np.ascontiguousarray(y, dtype=float), np.asarray(p0_m, dtype=float)[:2],
                                     float(ts_s), bool(trapezoid), wind_mps is not None,
                                     np.zeros(3) if wind_mps is None else np.asarray(wind_mps, dtype=float),
                                     bool(with_z))


@dataclass(frozen=True, slots=True)
class DisturbanceEstimate:
    """Observed disturbance at ``k`` (eq. 24's stochastic part).

    Attributes
    ----------
    offset_m : ndarray, shape (3,)
        ``xi_hat(k)`` [m].
    rate_mps : ndarray, shape (3,)
        Drift rate of the additive part [m/s] (zero for ``offset`` and ``wind``).
    wind_mps : ndarray, shape (3,)
        ``[b, w_n, w_e]`` [m/s], the along-track ground-speed error coefficients (module
        docstring); zero for ``offset``, ``ramp`` and ``gust``.
    decay : float
        Factor per sample of the drift rate ahead (1: a ramp; ``gust``: ``exp(-ts / T)``).
    path_m : ndarray, shape (h, 3), optional
        The additive part at tau = 1..h given outright (``mixture``: the weighted sum of its
        hypotheses'); it takes the place of offset, rate and decay in :meth:`additive`.
    """

    offset_m: np.ndarray
    rate_mps: np.ndarray
    wind_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    decay: float = 1.0
    path_m: np.ndarray | None = None

    def additive(self, tau: int, ts_s: float) -> np.ndarray:
        """The additive part ``xi_add(k+tau)`` [m], shape (3,)."""
        if self.path_m is not None and 1 <= tau <= len(self.path_m):
            return self.path_m[tau - 1].copy()
        a = self.decay
        steps = tau if a == 1.0 else (1.0 - a**tau) / (1.0 - a)
        return self.offset_m + steps * ts_s * self.rate_mps

    def predict(self, h_p: int, ts_s: float) -> np.ndarray:
        """The additive part ``xi_add(k+tau) = offset + ts rate sum_(j<tau) decay^j`` for tau = 1..h_p,
        shape (h_p, 3) [m] (``path_m`` where given).

        The along-track part (``wind_mps``) depends on the planned headings: the plan's
        motion equations add it (:class:`~flightsim.planning.problem.PlanningProblem`).
        """
        if self.path_m is not None:
            if len(self.path_m) >= h_p:
                return np.array(self.path_m[:h_p], dtype=float)
            return np.array([self.additive(t, ts_s) for t in range(1, h_p + 1)]).reshape(h_p, 3)
        # additive() for every tau at once, the same operations in the same order per element
        # ((steps ts) rate, then offset plus it): the same bits, without h_p calls per sample
        return self.offset_m + _drift_steps(self.decay, h_p, ts_s) * self.rate_mps  # (3,) rows broadcast

    @property
    def has_wind(self) -> bool:
        # any non-zero (or NaN) coefficient; on Python floats, asked a dozen times a sample
        w = self.wind_mps
        if type(w) is np.ndarray and w.ndim == 1:
            return any(w.tolist())
        return any(np.asarray(w).ravel().tolist())


@functools.lru_cache(maxsize=64)
def _drift_steps(decay: float, h_p: int, ts_s: float) -> np.ndarray:
    """``ts sum_(j<tau) decay^j`` for tau = 1..h_p as a read-only column (h_p, 1), as
    :meth:`DisturbanceEstimate.additive` computes each (``steps`` first, then times ``ts``); the same
    for every estimate of an observer."""
    tau = np.arange(1, h_p + 1)
    steps = tau if decay == 1.0 else np.array([(1.0 - decay**t) / (1.0 - decay) for t in range(1, h_p + 1)])
    out = (steps * ts_s)[:, None]
    out.flags.writeable = False
    return out


def track_regressor(theta0_rad: float, theta1_rad: float, trapezoid: bool) -> np.ndarray:
    """The regressor of the along-track term over one period from heading ``theta0`` to ``theta1``
    (read only): the mean of :meth:`WindObserver.regressor` at both ends with the trapezoidal
    position update, at the start with Euler.

    The wind filter, the mixture's replays and the TCU's replay snapshots each ask for the one of
    the same period: kept for the last few hundred periods (not for a zero heading, whose sign the
    cache's key would not tell apart).
    """
    if theta0_rad == 0.0 or theta1_rad == 0.0:
        return _track_regressor.__wrapped__(theta0_rad, theta1_rad, trapezoid)
    return _track_regressor(theta0_rad, theta1_rad, trapezoid)


@functools.lru_cache(maxsize=512)
def _track_regressor(theta0_rad: float, theta1_rad: float, trapezoid: bool) -> np.ndarray:
    H = WindObserver.regressor
    U = 0.5 * (H(theta0_rad) + H(theta1_rad)) if trapezoid else H(theta0_rad)
    U.flags.writeable = False
    return U


class DisturbanceObserver:
    """Steady-state Kalman filter of ``[xi, w]`` per axis (``"ramp"``: integrating drift;
    ``"gust"``: a drift rate that is a first-order Gauss-Markov process, ``w(k+1) = a w(k) + e``,
    ``a = exp(-ts / gust_time_s)``, stationary deviation ``gust_sigma_mps``: the Dryden
    turbulence's velocity seen over the horizon), or of ``xi`` alone (``"offset"``: the
    paper's integrating disturbance).

    Parameters
    ----------
    ts_s : float
    rate_noise_mps : float
        Standard deviation of the drift-rate random walk per sample [m/s] (``"ramp"``).
    meas_noise_m : float
        Standard deviation of the position measurement [m].
    model : {"ramp", "offset", "gust"}
    offset_noise_m : float
        Standard deviation of the offset random walk per sample [m] (``"offset"``).
    gust_sigma_mps, gust_time_s : float
        ``"gust"``: the drift rate's stationary deviation [m/s] and correlation time [s].
    """

    def __init__(self, ts_s: float, rate_noise_mps: float = 0.3, meas_noise_m: float = 2.0, model: str = "ramp",
                 offset_noise_m: float = 1.0, gust_sigma_mps: float = 1.5, gust_time_s: float = 10.0) -> None:
        if model not in ("ramp", "offset", "gust"):
            raise ValueError(f"DisturbanceObserver model must be 'ramp', 'offset' or 'gust', not {model!r}")
        self.ts_s = ts_s
        self.model = model
        self.decay = 1.0
        if model == "ramp":
            A = np.array([[1.0, ts_s], [0.0, 1.0]])
            C = np.array([[1.0, 0.0]])
            Q = np.diag([1e-6, rate_noise_mps**2])
        elif model == "gust":
            a = self.decay = math.exp(-ts_s / gust_time_s)
            A = np.array([[1.0, ts_s], [0.0, a]])
            C = np.array([[1.0, 0.0]])
            Q = np.diag([1e-6, gust_sigma_mps**2 * (1.0 - a * a)])
        else:
            A = np.array([[1.0, 0.0], [0.0, 0.0]])  # the rate row is kept at zero
            C = np.array([[1.0, 0.0]])
            Q = np.diag([offset_noise_m**2, 1e-12])
        R = np.array([[meas_noise_m**2]])
        P = solve_discrete_are(A.T, C.T, Q, R)
        self.gain = (P @ C.T / (C @ P @ C.T + R)).reshape(2)  # (alpha, beta / ts)
        if model == "offset":
            self.gain[1] = 0.0
        self._gain_col = self.gain[:, None].copy()  # (2, 1): the update's outer product by broadcasting
        self._A = A
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self._x = np.zeros((2, 3))  # rows: offset, rate; columns: x, y, z
        self._started = False

    def step(self, residual_m: np.ndarray, headings_rad=None) -> DisturbanceEstimate:
        """Update with ``xi(k) = n_measured(k) - n_model(k)`` and return the estimate at ``k``
        (``headings_rad`` is not used: the interface of :class:`WindObserver`)."""
        r = np.asarray(residual_m, dtype=float)
        if not self._started:
            self._x = np.vstack([r, np.zeros(3)])
            self._started = True
        else:
            pred = self._A @ self._x
            self._x = pred + self._gain_col * (r - pred[0])  # np.outer's own product, element-wise
        return DisturbanceEstimate(self._x[0].copy(), self._x[1].copy(), decay=self.decay)


class WindObserver:
    """Kalman filter of the ``"wind"`` disturbance model (module docstring).

    State ``[xi_x, xi_y, b, w_n, w_e]``: over the period from ``k-1`` to ``k`` the planar
    residual grows by ``ts H [b, w_n, w_e]`` with ``H = u [1, cos theta, sin theta]``
    (2 x 3) at the internal model's heading(s) over that period (the mean of both ends
    with the trapezoidal position update, the start with Euler: the discretisation of
    the plan's own motion equations), plus a random walk of ``offset_noise_m`` for what
    the model cannot explain (cross-track errors of the heading response). ``z`` has
    the offset model of :class:`DisturbanceObserver`.

    Parameters
    ----------
    ts_s : float
    meas_noise_m : float
        Standard deviation of the position measurement [m].
    wind_noise_mps : float
        Random walk of ``b``, ``w_n``, ``w_e`` per sample [m/s] (gusts, a changing wind).
    offset_noise_m : float
        Random walk of ``xi_x``, ``xi_y`` per sample [m].
    wind_prior_mps : float
        Prior standard deviation of ``w_n``, ``w_e``.
    speed_bias_prior_mps : float
        Prior standard deviation of ``b`` (its random walk scaled alike); 0 (the default)
        keeps ``b = 0``: in straight flight ``b`` and the along-track wind cannot be told
        apart, and an estimate free to wander between them mispredicts the next turn.
    trapezoid : bool
        The position update the regressor follows.
    """

    def __init__(self, ts_s: float, meas_noise_m: float = 2.0, wind_noise_mps: float = 0.05,
                 offset_noise_m: float = 1.0, wind_prior_mps: float = 5.0, trapezoid: bool = True,
                 speed_bias_prior_mps: float = 0.0) -> None:
        self.ts_s = ts_s
        self.R = meas_noise_m**2 * np.eye(2)
        qb = (speed_bias_prior_mps * wind_noise_mps / max(wind_prior_mps, 1e-9)) ** 2
        self.Q = np.diag([offset_noise_m**2, offset_noise_m**2, qb + 1e-12, wind_noise_mps**2, wind_noise_mps**2])
        self.P0 = np.diag([meas_noise_m**2, meas_noise_m**2, speed_bias_prior_mps**2 + 1e-12, wind_prior_mps**2,
                           wind_prior_mps**2])
        self.trapezoid = trapezoid
        self.z_observer = DisturbanceObserver(ts_s, meas_noise_m=meas_noise_m, model="offset",
                                              offset_noise_m=offset_noise_m)
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self._x = np.zeros(5)
        self._P = self.P0.copy()
        self._started = False
        self.z_observer.reset()

    @staticmethod
    def regressor(theta: float) -> np.ndarray:
        """``H = u [1, cos theta, sin theta]``, shape (2, 3)."""
        c, s = math.cos(theta), math.sin(theta)
        return np.array([[c, c * c, c * s], [s, s * c, s * s]])

    def step(self, residual_m: np.ndarray, headings_rad=None) -> DisturbanceEstimate:
        """Update with ``xi(k)`` (3,); ``headings_rad`` = (theta(k-1), theta(k)) of the internal model."""
        r = np.asarray(residual_m, dtype=float)
        z = self.z_observer.step(r)
        if not self._started or headings_rad is None:
            self._x[:2] = r[:2]
            self._started = True
        else:
            th0, th1 = headings_rad
            H = track_regressor(th0, th1, self.trapezoid)
            F = _EYE5.copy()
            F[:2, 2:] = self.ts_s * H
            x = F @ self._x
            P = F @ self._P @ F.T + self.Q
            S = P[:2, :2] + self.R  # symmetric positive definite (R is): invertible
            K = P[:, :2] @ _inv(S)
            self._x = x + K @ (r[:2] - x[:2])
            # I - K [I_2 0]: the identity less K in its first two columns (the product's other terms
            # are exact zeros and ones: the same numbers for a finite K)
            IK = _EYE5.copy()
            IK[:, :2] -= K
            self._P = IK @ P
            self._P = 0.5 * (self._P + self._P.T)
        off = np.empty(3)
        off[:2] = self._x[:2]
        off[2] = z.offset_m[2]
        return DisturbanceEstimate(off, np.zeros(3), self._x[2:].copy())


class InternalModel:
    """The UAV's G(z) and motion equations, run on the setpoints actually applied.

    Parameters
    ----------
    model : ObjectModel
        The UAV's identified closed-loop model (at the TCU period).
    position_m : (3,) initial NED position [m]
    outputs : (3,) initial speed [m/s], heading [rad], z [m]; the model starts settled there.
    position_update : {"trapezoid", "euler"}
        The planar position update (module docstring; ``"euler"`` is the paper's eq. 11).
    """

    def __init__(self, model: ObjectModel, position_m, outputs, position_update: str = "trapezoid") -> None:
        if position_update not in POSITION_UPDATES:
            raise ValueError(f"position_update must be one of {POSITION_UPDATES}, not {position_update!r}")
        self.model = model
        self.ts_s = model.ts_s
        self.A, self.B, self.C = model.A_G, model.B_G, model.C_G
        self.trapezoid = position_update == "trapezoid"
        self._p0 = np.asarray(position_m, dtype=float).copy()
        self._y0 = np.asarray(outputs, dtype=float).copy()
        self._phis: dict[tuple[int, int], np.ndarray] = {}  # (h_c, h_p) -> Phi (:meth:`_phi`)
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        dc = np.array([ch.dc_gain for ch in self.model.channels])
        self.x = self.model.steady_state(self._y0 / dc)
        self.position_m = self._p0.copy()
        self.position_m[2] = self._y0[2]
        self.r_applied = self._y0 / dc
        self._y_now: tuple | None = None  # (x, C x) of :attr:`outputs`

    @property
    def outputs(self) -> np.ndarray:
        """``[s, theta, z] = C x`` of the model now (theta unwrapped), read-only: kept for the state
        array it was computed from (every step assigns a new ``x``; the TCU reads it several times a
        sample)."""
        hit = self._y_now
        if hit is not None and hit[0] is self.x:
            return hit[1]
        y = self.C @ self.x
        y.flags.writeable = False
        self._y_now = (self.x, y)
        return y

    def advance(self, r: np.ndarray) -> None:
        """Apply setpoints ``r`` (3,) over one period (eq. 11 or the trapezoidal rule for x, y)."""
        s0, th0, _ = self.outputs.tolist()
        self.x = self.A @ self.x + self.B @ np.asarray(r, dtype=float)
        y1 = self.outputs
        # ground_velocity at both ends (or the start), mean, times ts, added: on Python floats, the
        # element-wise operations of the arrays in their order (the same bits, no array per step)
        vx, vy = s0 * math.cos(th0), s0 * math.sin(th0)
        if self.trapezoid:
            s1, th1, _ = y1.tolist()
            vx, vy = 0.5 * (vx + s1 * math.cos(th1)), 0.5 * (vy + s1 * math.sin(th1))
        px, py = self.position_m[:2].tolist()
        self.position_m[0] = px + self.ts_s * vx
        self.position_m[1] = py + self.ts_s * vy
        self.position_m[2] = y1[2]
        self.r_applied = np.asarray(r, dtype=float).copy()

    def responses(self, h_c: int, h_p: int) -> tuple[np.ndarray, np.ndarray]:
        """``y_free`` (h_p+1, 3) and ``Phi`` (h_p+1, 3, 3 h_c): ``y(k+tau) = y_free + Phi R``."""
        xf = self.x.copy()
        y_free = np.empty((h_p + 1, 3))
        for tau in range(h_p + 1):
            y_free[tau] = self.C @ xf
            xf = self.A @ xf
        return y_free, self._phi(h_c, h_p).copy()

    def _phi(self, h_c: int, h_p: int) -> np.ndarray:
        """``Phi`` of :meth:`responses`: G(z)'s forced response, the same every sample (A, B, C
        are fixed), so computed once per horizon pair (it was half the cost of every sample's call)."""
        phi = self._phis.get((h_c, h_p))
        if phi is None:
            n_g = self.A.shape[0]
            S = np.zeros((n_g, 3 * h_c))
            phi = np.empty((h_p + 1, 3, 3 * h_c))
            for tau in range(h_p + 1):
                phi[tau] = self.C @ S
                j = min(tau, h_c - 1)
                S = self.A @ S
                S[:, 3 * j:3 * j + 3] += self.B
            self._phis[h_c, h_p] = phi
        return phi


class MixtureObserver:
    """The ``"mixture"`` disturbance model: ``offset``, ``ramp`` and ``wind`` run side by side and
    are weighted by how well each has predicted lately.

    Each sample every hypothesis's predictions of the residual made over the last ``h_p``
    samples (its replays: its estimate then, driven along the internal model's headings
    since) are compared with the residual now; ``J_i`` is the forgetting mean of their
    squared errors over all steps ahead. The weights are ``pi_i ~ prior_i J_i^-power``
    (the priors alone until every hypothesis has been scored), and the estimate is the
    weighted sum of the hypotheses' (every part of it is linear: offset, rate and
    along-track coefficients) over Occam's window (Madigan and Raftery 1994): those whose
    weight is at least ``window`` times the largest, renormalized (:attr:`blend`). A
    hypothesis far less likely than the best adds only its extrapolation error: with the
    challengers at a few per cent each in calm air or a held ground speed, blending them
    in cost 0.15 m at tau = 10 in the 5 m/s wind (mostly in UAV 1's turn into its loiter).

    ``J^-power`` is the (profile) likelihood of the recent errors with their variance
    unknown, about ``2 power`` of them independent. The weights are rebuilt from ``J``
    every sample, so ``challenger_prior`` acts as a fixed complexity penalty, a hand-over
    threshold, rather than a prior that evidence wears down: a richer hypothesis (ramp,
    wind, gust: more states than the paper's offset, each extrapolating something the data
    may not hold) takes the weight from the first of ``observers`` only once it predicts
    clearly better, ``(J_first / J_i)^power > 1 / challenger_prior``: a 2.7x smaller
    ``J`` (1.65x smaller RMS error) at the defaults. Since the autopilot holds the
    ground speed in weather (``flightsim_autopilot.xml``), the offset is the best single
    hypothesis in calm air, a 5 m/s wind and moderate turbulence, and with equal priors the
    blend lost 0.4-2 m to it at tau = 10; the wind hypothesis is best only where the
    airspeed floor keeps the ground speed off the plan (a tail wind stronger than the margin
    above the airframe's lowest airspeed: 20 m against the offset's 45 m in an 8 m/s tail
    wind). Replay RMS at tau = 10 over seeds 7-12 (``benchmarks/planner.py --disturbances
    --seeds 7 8 9 10 11 12``), mixture against the best fixed model: calm 6.15 / 6.15 m
    (offset), 5 m/s wind 9.10 / 9.10 (offset), moderate turbulence 8.4 / 8.4 (offset),
    8 m/s tail wind 24.2 / 20.2 (wind; offset 44.8, ramp 33.1), turbulence in a 4 m/s wind
    12.5 / 12.9 (offset: the mixture is better). A memory of 0.98 (about 50 samples) rather
    than 0.95 keeps a challenger from taking the weight on the transient of a turn in wind.

    Parameters
    ----------
    observers : dict of str to observer
        The hypotheses (:class:`DisturbanceObserver`, :class:`WindObserver`).
    ts_s : float
    h_p : int
    trapezoid : bool
        The position update (for the along-track part of the replays).
    memory : float
        Forgetting factor per sample of ``J``.
    power : float
        The weights' exponent: higher picks the best hypothesis more sharply, lower blends more.
    challenger_prior : float
        Prior weight of every hypothesis but the first, in (0, 1].
    window : float
        Occam's window, in [0, 1]: 0 blends every hypothesis, 1 only the most likely.
    """

    def __init__(self, observers: dict, ts_s: float, h_p: int, trapezoid: bool = True, memory: float = 0.98,
                 power: float = 3.0, challenger_prior: float = 0.05, window: float = 0.25) -> None:
        if not 0.0 < challenger_prior <= 1.0:
            raise ValueError(f"challenger_prior must be in (0, 1], not {challenger_prior!r}")
        if not 0.0 <= window <= 1.0:
            raise ValueError(f"window must be in [0, 1], not {window!r}")
        self.window = window
        self.observers = dict(observers)
        self.ts_s, self.h_p, self.trapezoid = ts_s, h_p, trapezoid
        self.memory, self.power = memory, power
        first = next(iter(self.observers))
        self.prior = {k: (1.0 if k == first else challenger_prior) for k in self.observers}
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        for ob in self.observers.values():
            ob.reset()
        #: Per hypothesis, the additive paths (h_p, 3) of its estimates of the last h_p samples
        #: (as lists), oldest first; per such estimate its age in samples, and (wind) its
        #: coefficients and the along-track displacement [x, y] its replay has accumulated since.
        self._paths = {k: [] for k in self.observers}
        self._ages: list[int] = []
        self._winds: dict[str, list | None] = {k: None for k in self.observers}  # None: no wind yet
        self._along: dict[str, list | None] = {k: None for k in self.observers}
        self._J = {k: 0.0 for k in self.observers}
        self._W = 0.0
        tot = sum(self.prior.values())
        self.weights = {k: v / tot for k, v in self.prior.items()}
        #: The weights of the last estimate: ``weights`` within Occam's window, renormalized.
        self.blend = dict(self.weights)

    def step(self, residual_m: np.ndarray, headings_rad=None) -> DisturbanceEstimate:
        r = np.asarray(residual_m, dtype=float)
        h, ts = self.h_p, self.ts_s
        if headings_rad is not None and self._ages:
            U = track_regressor(*headings_rad, self.trapezoid)
            lam = self.memory
            cols = self._ages  # each replay's row of its path: its age before this step
            ages = [a + 1 for a in cols]
            r0, r1, r2 = r.tolist()
            for k in self.observers:
                # each replay's additive part now, the row of its path, less the residual, squared and
                # summed over the axes then over the replays oldest first: on Python floats (a dozen
                # rows), the element-wise operations the arrays had, in their order
                winds = self._winds[k]
                e2 = 0.0
                if winds is None:
                    for p, c in zip(self._paths[k], cols):
                        x, y, z = p[c]
                        dx, dy, dz = x - r0, y - r1, z - r2
                        e2 += dx * dx + dy * dy + dz * dz
                else:
                    # U @ w of every estimate, as one stacked matrix-vector product: numpy runs the same
                    # BLAS matrix-vector product for each (the same bits; a matrix-matrix product of all
                    # the estimates would round differently)
                    uw = (U[None] @ np.array(winds)[:, :, None])[:, :, 0].tolist()
                    along = self._along[k] = [[a0 + ts * u0, a1 + ts * u1] for (a0, a1), (u0, u1) in
                                              zip(self._along[k], uw)]
                    for p, c, (a0, a1) in zip(self._paths[k], cols, along):
                        x, y, z = p[c]
                        dx, dy, dz = (x + a0) - r0, (y + a1) - r1, z - r2
                        e2 += dx * dx + dy * dy + dz * dz
                self._J[k] = lam * self._J[k] + e2
            self._W = lam * self._W + 1.0
            expired = sum(1 for a in ages if a >= h)  # the oldest ones have reached the horizon
            self._ages = ages[expired:]
            for k in self.observers:
                del self._paths[k][:expired]
                if self._winds[k] is not None:
                    del self._winds[k][:expired]
                    del self._along[k][:expired]
        ests, paths = {}, {}
        for k, ob in self.observers.items():
            e = ests[k] = ob.step(r, headings_rad)
            paths[k] = e.predict(h, ts)
            self._paths[k].append(paths[k].tolist())
            if e.has_wind:
                if self._winds[k] is None:
                    self._winds[k] = [np.zeros(3)] * len(self._ages)
                    self._along[k] = [[0.0, 0.0]] * len(self._ages)
                self._winds[k].append(e.wind_mps)
                self._along[k].append([0.0, 0.0])
            elif self._winds[k] is not None:
                self._winds[k].append(np.zeros(3))
                self._along[k].append([0.0, 0.0])
        self._ages.append(0)
        if self._W > 0.0:
            inv = {k: self.prior[k] * (self._J[k] / self._W + 1e-9) ** -self.power for k in self._J}
            tot = sum(inv.values())
            self.weights = {k: v / tot for k, v in inv.items()}
        # Occam's window: the blend is over the hypotheses within a factor 1 / window of the best.
        top = max(self.weights.values())
        kept = {k: v for k, v in self.weights.items() if v >= self.window * top}
        tot = sum(kept.values())
        w = self.blend = {k: v / tot for k, v in kept.items()}
        return DisturbanceEstimate(sum(w[k] * ests[k].offset_m for k in w),
                                   sum(w[k] * ests[k].rate_mps for k in w),
                                   sum(w[k] * ests[k].wind_mps for k in w),
                                   path_m=sum(w[k] * paths[k] for k in w))
