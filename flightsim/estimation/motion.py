"""The object motion model of paper Fig. 1 as a state equation (eqs. 3-15).

State (eq. 3), ``n = 8 + n_G``::

    x = [x_r (3): r_s, r_theta, r_z        setpoints, random walks (eq. 8)
         x_G (n_G)                         internal states of G(z) (eq. 9)
         x_y (3): s, theta, z              outputs of G(z) (eq. 10)
         x_n (2): x, y]                    planar position (eq. 11)

Non-linear state equation (13), ``f``::

    x_r(k+1) = x_r(k)
    x_G(k+1) = A_G x_G(k) + B_G x_r(k)
    x_y(k+1) = C_G x_G(k+1)
    x_n(k+1) = x_n(k) + ts [s cos theta, s sin theta](k)

and its Jacobian ``A_k`` (eq. 14, with ``B_n`` of eq. 12). Headings are unwrapped
(G(z) is linear in them); only reports wrap them.

Measurement (eqs. 7, 15): ``y = C x = [x, y, z]``; the position output (eq. 16)
``n = S x`` is the same selection, so ``C = S`` here.
"""

from __future__ import annotations

import numpy as np

from flightsim.estimation import _kernels
from flightsim.estimation.noise import NoiseConfig
from flightsim.identification.model import ObjectModel


class MotionModel:
    """State equation, Jacobian and noise covariances of one object class.

    Parameters
    ----------
    model : ObjectModel
        G(z) of the class at the TCU period.
    noise : NoiseConfig
    """

    def __init__(self, model: ObjectModel, noise: NoiseConfig | None = None) -> None:
        self.model = model
        self.noise = noise or NoiseConfig()
        self.ts_s = model.ts_s
        self.A_G, self.B_G, self.C_G = model.A_G, model.B_G, model.C_G
        ng = model.n_states
        self.n_G = ng
        self.n = 8 + ng
        self.i_r = slice(0, 3)
        self.i_G = slice(3, 3 + ng)
        self.i_y = slice(3 + ng, 6 + ng)
        self.i_n = slice(6 + ng, 8 + ng)
        self.i_s, self.i_theta, self.i_z = 3 + ng, 4 + ng, 5 + ng
        self.i_x, self.i_yy = 6 + ng, 7 + ng
        #: eq. 16 / eq. 15: rows x, y, z of the state.
        self.S = np.zeros((3, self.n))
        self.S[0, self.i_x] = self.S[1, self.i_yy] = self.S[2, self.i_z] = 1.0
        self.C = self.S
        self._CA = self.C_G @ self.A_G
        self._CB = self.C_G @ self.B_G
        # The constant part of A_k; only the B_n block depends on the state.
        A = np.zeros((self.n, self.n))
        A[self.i_r, self.i_r] = np.eye(3)
        A[self.i_G, self.i_r] = self.B_G
        A[self.i_G, self.i_G] = self.A_G
        A[self.i_y, self.i_r] = self._CB
        A[self.i_y, self.i_G] = self._CA
        A[self.i_n, self.i_n] = np.eye(2)
        self._A0 = A
        # What the compiled prediction reads (flightsim.estimation._kernels.predict): contiguous
        # float64 copies and the index layout, made once so that every call has one signature.
        self.kernel_args = (A.copy(), np.ascontiguousarray(self.A_G, dtype=float),
                            np.ascontiguousarray(self.B_G, dtype=float), np.ascontiguousarray(self.C_G, dtype=float),
                            float(self.ts_s),
                            np.array([self.i_s, self.i_theta, self.i_z, self.i_x, self.i_yy, ng], dtype=np.int64))
        self._G_in = self._noise_input()  # loop disturbance w (3,) -> omega_G (n_G,)
        self.W_nl, self.W_l = self._covariances()
        # While a manoeuvre is detected the setpoints walk faster (see ObjectEKF).
        self.W_l_maneuver = self.W_l.copy()
        self.W_l_maneuver[self.i_r, self.i_r] *= self.noise.maneuver_inflation

    def _covariances(self) -> tuple[np.ndarray, np.ndarray]:
        """``W_nl`` of eq. (13) and ``W_l`` of eq. (14), shape (n, n) each.

        ``omega^nl = [omega_r, omega_G, C_G omega_G, 0]`` with ``omega_G = B_G w``: the
        x_G and x_y blocks are correlated exactly as the paper writes them.
        """
        c = self.noise
        Wr = np.diag([c.setpoint_speed_mps, c.setpoint_heading_rad, c.setpoint_z_m]) ** 2
        Ww = np.diag([c.loop_speed_mps, c.loop_heading_rad, c.loop_z_m]) ** 2
        G_in = self._G_in
        WG = G_in @ Ww @ G_in.T
        L = np.zeros((self.n, 3 + self.n_G))
        L[self.i_r, :3] = np.eye(3)
        L[self.i_G, 3:] = np.eye(self.n_G)
        L[self.i_y, 3:] = self.C_G
        Q = np.zeros((3 + self.n_G, 3 + self.n_G))
        Q[:3, :3] = Wr
        Q[3:, 3:] = WG
        W_nl = L @ Q @ L.T
        W_l = W_nl.copy()
        W_l[self.i_n, self.i_n] += np.eye(2) * c.linearization_m**2
        return W_nl, W_l

    def _noise_input(self) -> np.ndarray:
        """Map from loop disturbances ``w`` (3,) to ``omega_G`` (n_G,), scaled per unit of output.

        ``w`` is expressed in output units: a disturbance of 1 m/s on the speed loop
        moves the speed output by 1 m/s within one sample.
        """
        B = self.B_G.copy()
        gain = np.diag(self._CB).copy()
        for c in range(3):
            if abs(gain[c]) < 1e-9:
                # Delay at the input: put the disturbance on the states the output reads.
                B[:, c] = np.linalg.pinv(self.C_G)[:, c]
                gain[c] = float(self.C_G[c] @ B[:, c])
        return B / gain

    # --- state equation ---------------------------------------------------------

    def f(self, x: np.ndarray) -> np.ndarray:
        """Non-linear state equation (13) without noise; ``x`` shape (n,) -> (n,).

        Compiled (:func:`flightsim.estimation._kernels.f`, a fifth of the numpy version's time,
        which is per-call overhead on these sizes); :meth:`f_reference` is the same in numpy.
        """
        _, A_G, B_G, C_G, ts, idx = self.kernel_args
        return _kernels.f(np.ascontiguousarray(x, dtype=np.float64), A_G, B_G, C_G, ts, idx)

    def f_reference(self, x: np.ndarray) -> np.ndarray:
        """Eq. (13) in numpy: what :meth:`f` computes (the same to rounding; the tests' reference)."""
        out = np.empty_like(x)
        r, g = x[self.i_r], x[self.i_G]
        s, th = x[self.i_s], x[self.i_theta]
        out[self.i_r] = r
        g1 = self.A_G @ g + self.B_G @ r
        out[self.i_G] = g1
        out[self.i_y] = self.C_G @ g1
        out[self.i_x] = x[self.i_x] + self.ts_s * s * np.cos(th)
        out[self.i_yy] = x[self.i_yy] + self.ts_s * s * np.sin(th)
        return out

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``A_k`` of eq. (14) at ``x`` (n,), shape (n, n): the constant blocks and ``B_n`` of eq. (12).

        In numpy: a copy and four entries, which a compiled call would make only 0.3 us faster, less
        than loading its kernel costs a short mission (the prediction kernel computes its own).
        """
        A = self._A0.copy()
        s, th = x[self.i_s], x[self.i_theta]
        c, sn = np.cos(th), np.sin(th)
        ts = self.ts_s
        A[self.i_x, self.i_s] = ts * c
        A[self.i_x, self.i_theta] = -ts * s * sn
        A[self.i_yy, self.i_s] = ts * sn
        A[self.i_yy, self.i_theta] = ts * s * c
        return A

    def sample_noise(self, rng: np.random.Generator, linear: bool = True) -> np.ndarray:
        """A draw of ``omega^l`` (or ``omega^nl``), shape (n,), with the structure of eq. (13)."""
        c = self.noise
        wr = rng.standard_normal(3) * [c.setpoint_speed_mps, c.setpoint_heading_rad, c.setpoint_z_m]
        w = rng.standard_normal(3) * [c.loop_speed_mps, c.loop_heading_rad, c.loop_z_m]
        wg = self._G_in @ w
        out = np.zeros(self.n)
        out[self.i_r] = wr
        out[self.i_G] = wg
        out[self.i_y] = self.C_G @ wg
        if linear:
            out[self.i_n] = rng.standard_normal(2) * c.linearization_m
        return out

    # --- building states ----------------------------------------------------------

    def state(self, r: np.ndarray, y: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """The state of an object in steady flight at outputs ``y`` with setpoints ``r``.

        Parameters
        ----------
        r : (3,) setpoints [m/s, rad, m]
        y : (3,) outputs [m/s, rad, m]; ``x_G`` is the steady state that holds them
        xy : (2,) planar position [m]
        """
        x = np.zeros(self.n)
        x[self.i_r] = r
        x[self.i_G] = self._steady_from_output(y)
        x[self.i_y] = y
        x[self.i_n] = xy
        return x

    def _steady_from_output(self, y: np.ndarray) -> np.ndarray:
        # x_G = (I - A)^-1 B r_eq with r_eq = y / dc gain: the loop settled at output y.
        dc = np.array([ch.dc_gain for ch in self.model.channels])
        return self.model.steady_state(np.asarray(y, dtype=float) / dc)

    def initial_map(self) -> np.ndarray:
        """Map from ``[dr (3), y (3), x_n (2)]`` to a steady state, shape (n, 8).

        ``x_r = y + dr``, ``x_G`` the steady state holding ``y``, ``x_y = y``: a covariance of
        these eight unknowns maps to a state covariance with the constraint ``x_y = C_G x_G``.
        """
        J = np.zeros((self.n, 8))
        J[self.i_r, 0:3] = np.eye(3)
        J[self.i_r, 3:6] = np.eye(3)
        J[self.i_G, 3:6] = self.steady_map()
        J[self.i_y, 3:6] = np.eye(3)
        J[self.i_n, 6:8] = np.eye(2)
        return J

    def steady_map(self) -> np.ndarray:
        """d x_G / d y at steady state, shape (n_G, 3)."""
        dc = np.array([ch.dc_gain for ch in self.model.channels])
        T = np.linalg.solve(np.eye(self.n_G) - self.A_G, self.B_G)
        return T / dc

