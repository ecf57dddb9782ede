"""Objects that move under a declared closed-loop model (targets and obstacles without JSBSim).

The object's speed, heading and altitude follow its setpoints through continuous-time
transfer functions (the ``ts_s = 0`` channels of a model file), simulated exactly for
setpoints held over each internal step ``dt_s`` (zero-order hold), and its planar
position integrates ``s [cos theta, sin theta]`` at ``dt_s`` (trapezoidal). So its
motion differs from the TCU's discrete model, whose position update (paper eq. 11)
is a forward-Euler step over a whole TCU period: a model mismatch by construction,
even when the channels are the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np


@dataclass(frozen=True, slots=True)
class ObjectState:
    """An object's state at ``t_s``: NED position [m], outputs and setpoints (SI, heading unwrapped)."""

    t_s: float
    position_m: np.ndarray  # (3,)
    speed_mps: float
    heading_rad: float
    setpoints: np.ndarray  # (3,): r_speed_mps, r_heading_rad, r_z_m


class ModelObject:
    """A target or obstacle moving under continuous-time closed loops.

    Parameters
    ----------
    channels : sequence of 3 control.TransferFunction
        Speed, heading, altitude, continuous time, strictly proper.
    position_m : (3,) initial NED position [m]
    setpoints : (3,) initial setpoints [m/s, rad, m]; the object starts settled on them.
    dt_s : float
        Internal step [s].
    """

    def __init__(self, channels, position_m, setpoints, dt_s: float = 0.1) -> None:
        self.dt_s = float(dt_s)
        self._sys = [control.ss(control.sample_system(c, self.dt_s, method="zoh")) for c in channels]
        self._A = [np.asarray(s.A) for s in self._sys]
        self._B = [np.asarray(s.B)[:, 0] for s in self._sys]
        self._C = [np.asarray(s.C)[0] for s in self._sys]
        self._p0 = np.asarray(position_m, dtype=float).copy()
        self._r0 = np.asarray(setpoints, dtype=float).copy()
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self.t_s = 0.0
        self.r = self._r0.copy()
        self._x = []
        for A, B, r in zip(self._A, self._B, self.r):
            self._x.append(np.linalg.solve(np.eye(A.shape[0]) - A, B * r))  # settled on r
        self._xy = self._p0[:2].copy()

    def _outputs(self) -> np.ndarray:
        return np.array([float(C @ x) for C, x in zip(self._C, self._x)])

    def set_setpoints(self, setpoints) -> None:
        self.r = np.asarray(setpoints, dtype=float).copy()

    def advance(self, duration_s: float) -> ObjectState:
        """Fly ``duration_s`` (a whole number of ``dt_s``) on the current setpoints."""
        n = round(duration_s / self.dt_s)
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s} s is not a whole number of {self.dt_s} s steps")
        y = self._outputs()
        for _ in range(n):
            self._x = [A @ x + B * r for A, B, x, r in zip(self._A, self._B, self._x, self.r)]
            y1 = self._outputs()
            v0 = y[0] * np.array([math.cos(y[1]), math.sin(y[1])])
            v1 = y1[0] * np.array([math.cos(y1[1]), math.sin(y1[1])])
            self._xy = self._xy + 0.5 * self.dt_s * (v0 + v1)
            y = y1
        self.t_s += n * self.dt_s
        return self.state()

    def state(self) -> ObjectState:
        y = self._outputs()
        return ObjectState(self.t_s, np.array([self._xy[0], self._xy[1], y[2]]), float(y[0]), float(y[1]),
                           self.r.copy())
