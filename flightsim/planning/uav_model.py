"""The UAV's own prediction (paper section 4.3, eq. 24): internal model plus disturbance observer.

* **Deterministic part**: the UAV's identified G(z) runs as an internal model beside
  the real UAV, driven by the very setpoints sent to the autopilot, with the motion
  equations (11) for its position. It is never corrected by measurements (the
  internal-model structure of GlobPC, Desbiens et al. 2000): what it misses is the
  disturbance.
* **Stochastic part**: the disturbance ``xi = n_measured - n_model`` is observed with
  an integrating model per axis, ``xi(k+1) = xi(k) + ts w(k)``, ``w(k+1) = w(k) + e``:
  a constant wind or a model gain error makes the position error a ramp, which is
  non-stationary. The observer is the steady-state Kalman filter of that model (an
  alpha-beta filter) and the prediction extrapolates the ramp,
  ``xi(k+tau) = xi_hat + tau ts w_hat``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from flightsim.identification.model import ObjectModel


@dataclass(frozen=True, slots=True)
class DisturbanceEstimate:
    """Observed disturbance at ``k``: offset [m] and drift rate [m/s], shape (3,) each."""

    offset_m: np.ndarray
    rate_mps: np.ndarray

    def predict(self, h_p: int, ts_s: float) -> np.ndarray:
        """``xi(k+tau)`` for tau = 1..h_p, shape (h_p, 3)."""
        tau = np.arange(1, h_p + 1)[:, None]
        return self.offset_m + tau * ts_s * self.rate_mps


class DisturbanceObserver:
    """Steady-state Kalman filter of ``[xi, w]`` per axis (integrating disturbance model).

    Parameters
    ----------
    ts_s : float
    rate_noise_mps : float
        Standard deviation of the drift-rate random walk per sample [m/s].
    meas_noise_m : float
        Standard deviation of the position measurement [m].
    """

    def __init__(self, ts_s: float, rate_noise_mps: float = 0.3, meas_noise_m: float = 2.0) -> None:
        self.ts_s = ts_s
        A = np.array([[1.0, ts_s], [0.0, 1.0]])
        C = np.array([[1.0, 0.0]])
        Q = np.diag([1e-6, rate_noise_mps**2])
        R = np.array([[meas_noise_m**2]])
        P = solve_discrete_are(A.T, C.T, Q, R)
        self.gain = (P @ C.T / (C @ P @ C.T + R)).reshape(2)  # (alpha, beta / ts)
        self._A = A
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self._x = np.zeros((2, 3))  # rows: offset, rate; columns: x, y, z
        self._started = False

    def step(self, residual_m: np.ndarray) -> DisturbanceEstimate:
        """Update with ``xi(k) = n_measured(k) - n_model(k)`` and return the estimate at ``k``."""
        r = np.asarray(residual_m, dtype=float)
        if not self._started:
            self._x = np.vstack([r, np.zeros(3)])
            self._started = True
        else:
            pred = self._A @ self._x
            self._x = pred + np.outer(self.gain, r - pred[0])
        return DisturbanceEstimate(self._x[0].copy(), self._x[1].copy())


class InternalModel:
    """The UAV's G(z) and motion equations, run on the setpoints actually applied.

    Parameters
    ----------
    model : ObjectModel
        The UAV's identified closed-loop model (at the TCU period).
    position_m : (3,) initial NED position [m]
    outputs : (3,) initial speed [m/s], heading [rad], z [m]; the model starts settled there.
    """

    def __init__(self, model: ObjectModel, position_m, outputs) -> None:
        self.model = model
        self.ts_s = model.ts_s
        self.A, self.B, self.C = model.A_G, model.B_G, model.C_G
        self._p0 = np.asarray(position_m, dtype=float).copy()
        self._y0 = np.asarray(outputs, dtype=float).copy()
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        dc = np.array([ch.dc_gain for ch in self.model.channels])
        self.x = self.model.steady_state(self._y0 / dc)
        self.position_m = self._p0.copy()
        self.position_m[2] = self._y0[2]
        self.r_applied = self._y0 / dc

    @property
    def outputs(self) -> np.ndarray:
        """``[s, theta, z]`` of the model now (theta unwrapped)."""
        return self.C @ self.x

    def advance(self, r: np.ndarray) -> None:
        """Apply setpoints ``r`` (3,) over one period."""
        y = self.outputs
        self.position_m[0] += self.ts_s * y[0] * math.cos(y[1])
        self.position_m[1] += self.ts_s * y[0] * math.sin(y[1])
        self.x = self.A @ self.x + self.B @ np.asarray(r, dtype=float)
        self.position_m[2] = (self.C @ self.x)[2]
        self.r_applied = np.asarray(r, dtype=float).copy()

    def responses(self, h_c: int, h_p: int) -> tuple[np.ndarray, np.ndarray]:
        """``y_free`` (h_p+1, 3) and ``Phi`` (h_p+1, 3, 3 h_c): ``y(k+tau) = y_free + Phi R``."""
        n_g = self.A.shape[0]
        xf = self.x.copy()
        S = np.zeros((n_g, 3 * h_c))
        y_free = np.empty((h_p + 1, 3))
        phi = np.empty((h_p + 1, 3, 3 * h_c))
        for tau in range(h_p + 1):
            y_free[tau] = self.C @ xf
            phi[tau] = self.C @ S
            j = min(tau, h_c - 1)
            xf = self.A @ xf
            S = self.A @ S
            S[:, 3 * j:3 * j + 3] += self.B
        return y_free, phi
