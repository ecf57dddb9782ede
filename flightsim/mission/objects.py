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


def discretize(channels, dt_s: float) -> tuple[list, list, list]:
    """Per channel ``(A, B, C)`` of the zero-order-hold discretization at ``dt_s`` [s]: the
    ``system`` argument of :class:`ModelObject`, computed once for many objects of one model."""
    sys_ = [control.ss(control.sample_system(c, float(dt_s), method="zoh")) for c in channels]
    return ([np.asarray(s.A) for s in sys_], [np.asarray(s.B)[:, 0] for s in sys_], [np.asarray(s.C)[0] for s in sys_])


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

    def __init__(self, channels, position_m, setpoints, dt_s: float = 0.1, system=None) -> None:
        self.dt_s = float(dt_s)
        self._A, self._B, self._C = system if system is not None else discretize(channels, self.dt_s)
        self._pow_cache: dict[int, list] = {}
        #: Per interval length n: its matrices (see _powers), the ground velocities' buffer, dt / 2.
        self._plans: dict[int, tuple] = {}
        self._r_terms: tuple | None = None  # (setpoints, n, their terms): see step_n()
        self._p0 = np.asarray(position_m, dtype=float).copy()
        self._r0 = np.asarray(setpoints, dtype=float).copy()
        #: Per channel, its C as a Python float for a one-state channel (None: a matrix product).
        #: ``C @ x`` of one state is ``0.0 + c x`` (a sum started at +0), which Python floats compute
        #: for a fraction of numpy's per-call cost; the speed and altitude channels of the shipped
        #: truth models have one state each.
        self._c1 = [float(C[0]) if C.shape == (1,) else None for C in self._C]
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self.t_s = 0.0
        self.r = self._readonly(self._r0)
        self._x = []
        for A, B, r in zip(self._A, self._B, self.r):
            self._x.append(np.linalg.solve(np.eye(A.shape[0]) - A, B * r))  # settled on r
        self._xy = self._p0[:2].tolist()  # Python floats: see step_n
        self._y = None

    def _outputs(self) -> tuple[float, float, float]:
        """Speed, heading and z now (computed once per state: read many times between steps).

        ``C @ x``, not ``C.dot(x)``: for one state the two differ in the sign of a zero product, which
        a stationary object's speed would show (``-0.000``).
        """
        y = self._y
        if y is None:
            (C0, C1, C2), (c0, c1, c2), (x0, x1, x2) = self._C, self._c1, self._x
            y = self._y = (C0 @ x0 if c0 is None else 0.0 + c0 * x0.item(), C1 @ x1 if c1 is None else 0.0 + c1 * x1.item(),
                           C2 @ x2 if c2 is None else 0.0 + c2 * x2.item())
        return y

    def set_setpoints(self, setpoints) -> None:
        self.r = self._readonly(setpoints)

    @staticmethod
    def _readonly(setpoints) -> np.ndarray:
        """A read-only copy: setpoints change only by a new ``r``, so step_n can cache their terms by identity."""
        r = np.array(setpoints, dtype=float)
        r.flags.writeable = False
        return r

    def _powers(self, n: int):
        """Per channel: ``C A^k`` (n+1, nx), ``C sum_(j<k) A^j B`` (n+1,), ``A^n`` and ``sum_(j<n) A^j B``."""
        hit = self._pow_cache.get(n)
        if hit is not None:
            return hit
        out = []
        for A, B, C in zip(self._A, self._B, self._C):
            nx = A.shape[0]
            CA = np.empty((n + 1, nx))
            CS = np.empty(n + 1)
            Ak, Sk = np.eye(nx), np.zeros(nx)
            for k in range(n + 1):
                CA[k] = C @ Ak
                CS[k] = C @ Sk
                if k < n:
                    Sk = A @ Sk + B
                    Ak = A @ Ak
            out.append((CA, CS, Ak, Sk))
        self._pow_cache[n] = out
        return out

    def advance(self, duration_s: float) -> ObjectState:
        """Fly ``duration_s`` (a whole number of ``dt_s``) on the current setpoints.

        All the internal steps of the interval are computed at once (the setpoints are
        constant over it), so a long interval costs little more than one step.
        """
        self.step(duration_s)
        return self.state()

    def _setpoint_terms(self, n: int, r: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
        """``CS r`` of speed and heading and ``Sn r`` of each channel over ``n`` steps (see :meth:`_powers`)."""
        (_, CS0, _, Sn0), (_, CS1, _, Sn1), (_, _, _, Sn2) = self._powers(n)
        return CS0 * r[0], CS1 * r[1], Sn0 * r[0], Sn1 * r[1], Sn2 * r[2]

    def step(self, duration_s: float) -> None:
        """:meth:`advance` without building the state at the end (the mission reads it when it needs it)."""
        n = round(duration_s / self.dt_s)
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s} s is not a whole number of {self.dt_s} s steps")
        self.step_n(n)

    def _plan(self, n: int) -> tuple:
        """The matrices and buffers of an interval of ``n`` steps (made once per length)."""
        plan = self._plans.get(n)
        if plan is None:
            (CA0, _, An0, _), (CA1, _, An1, _), (_, _, An2, _) = self._powers(n)
            # A^n of a one-state channel as a Python float (None: a matrix product), the (n + 1, 2)
            # buffer of the ground velocities, and the trapezoid's factor
            a0, a2 = (float(A[0, 0]) if A.shape == (1, 1) else None for A in (An0, An2))
            v = np.empty((n + 1, 2))  # the (n + 1) ground velocities
            # its views, made once (columns, rows but the last, rows but the first) and the (n, 2)
            # buffer of the trapezoid's sums
            plan = self._plans[n] = (CA0, CA1, An0, An1, An2, a0, a2, (v[:, 0], v[:, 1], v[:-1], v[1:], np.empty((n, 2))),
                                     0.5 * self.dt_s)
        return plan

    def _terms(self, n: int, a0, a2) -> tuple:
        """The setpoints' terms over ``n`` steps: the same products every interval until the setpoints
        change (they change only by replacing ``r``, which is read-only: see set_setpoints)."""
        terms = self._r_terms
        if terms is None or terms[0] is not self.r or terms[1] != n:
            r = self.r
            ys0, ys1, xs0, xs1, xs2 = self._setpoint_terms(n, (float(r[0]), float(r[1]), float(r[2])))
            # a one-state channel's term as a Python float: the (1,) array's number
            terms = self._r_terms = (r, n, (ys0, ys1, xs0 if a0 is None else xs0.item(), xs1,
                                            xs2 if a2 is None else xs2.item()))
        return terms[2]

    def step_n(self, n: int) -> None:
        """:meth:`step` over ``n >= 0`` internal steps (the mission's FDM steps: no duration to check)."""
        if n == 0:
            return
        CA0, CA1, An0, An1, An2, a0, a2, (v0, v1, v_lo, v_hi, w), half_dt = self._plan(n)
        x = self._x
        ys0, ys1, xs0, xs1, xs2 = self._terms(n, a0, a2)
        # speed and heading along the interval (the position integrates them); z only at its end
        s = CA0 @ x[0] + ys0
        th = CA1 @ x[1] + ys1
        # A^n x + S_n r; for one state A^n @ x is 0.0 + a x (numpy's sum starts at +0), then the
        # term is added: Python floats give the arrays' numbers, written into the (1,) state in
        # place (an object's states are its own: reset makes them, nothing else holds them)
        if a0 is None:
            x[0] = An0 @ x[0] + xs0
        else:
            x0 = x[0]
            x0[0] = (0.0 + a0 * x0.item()) + xs0
        x[1] = An1 @ x[1] + xs1
        if a2 is None:
            x[2] = An2 @ x[2] + xs2
        else:
            x2 = x[2]
            x2[0] = (0.0 + a2 * x2.item()) + xs2
        self._y = None
        # (n + 1, 2) ground velocities, summed down the rows (np.add.reduce: what sum(axis=0) calls):
        # filled in place, as column_stack would, without its per-call overhead.
        np.multiply(s, np.cos(th), out=v0)
        np.multiply(s, np.sin(th), out=v1)
        # xy + dt / 2 * sum on Python floats: numpy's elementwise products and sums, number for number
        sx, sy = np.add.reduce(np.add(v_lo, v_hi, out=w), axis=0).tolist()
        px, py = self._xy
        self._xy = [px + half_dt * sx, py + half_dt * sy]
        self.t_s += n * self.dt_s

    def step_record(self, n: int, k: int) -> list[tuple[np.ndarray, float, float]]:
        """``k`` intervals of ``n >= 0`` steps each on the current setpoints, and :meth:`kinematics`
        after each: what ``k`` calls of :meth:`step_n` and :meth:`kinematics` give, bit for bit.

        The states are stepped interval by interval with :meth:`step_n`'s arithmetic; the speeds and
        headings along all the intervals, their ground velocities and the trapezoid's sums are then
        computed at once (elementwise, and each interval's sum down its own rows: the same numbers),
        which saves the per-interval numpy calls of a mission's blocks flown ahead.

        Returns
        -------
        list of (position (3,) [m], speed [m/s], heading [rad])
        """
        if k <= 0:
            return []
        if n == 0:  # step_n(0) does nothing
            return [self.kinematics() for _ in range(k)]
        CA0, CA1, An0, An1, An2, a0, a2, _, half_dt = self._plan(n)
        ys0, ys1, xs0, xs1, xs2 = self._terms(n, a0, a2)
        (C0, C1, C2), (c0, _, c2) = self._C, self._c1
        x0, x1, x2 = self._x
        # One-state channels on Python floats (step_n's and _outputs' arithmetic), the others and the
        # heading's C A^k x by the same matrix products as step_n, interval by interval.
        f0 = None if a0 is None else x0.item()
        f2 = None if a2 is None else x2.item()
        th = np.empty((k, n + 1))
        s = np.empty((k, n + 1))
        speeds, headings, zs = [], [], []
        for i in range(k):
            th[i] = CA1 @ x1
            x1 = An1 @ x1 + xs1
            headings.append(float(C1 @ x1))
            if f0 is None:
                s[i] = CA0 @ x0
                x0 = An0 @ x0 + xs0
                speeds.append(float(C0 @ x0))
            else:
                s[i] = f0  # C A^k x of one state is (C A^k) x: the products below
                f0 = (0.0 + a0 * f0) + xs0
                speeds.append(0.0 + c0 * f0)
            if f2 is None:
                x2 = An2 @ x2 + xs2
                zs.append(float(C2 @ x2))
            else:
                f2 = (0.0 + a2 * f2) + xs2
                zs.append(0.0 + c2 * f2)
            self.t_s += n * self.dt_s
        if f0 is not None:
            # a single product, summed from +0 as the matrix product does (``+ 0.0``: a -0 product is +0)
            s *= CA0[:, 0]
            s += 0.0
        s += ys0
        th += ys1
        v = np.empty((k, n + 1, 2))
        np.multiply(s, np.cos(th), out=v[:, :, 0])
        np.multiply(s, np.sin(th), out=v[:, :, 1])
        # each interval's sum down its own rows, as step_n's reduce of its (n, 2) buffer
        sums = np.add.reduce(v[:, :-1] + v[:, 1:], axis=1).tolist()
        px, py = self._xy
        out = []
        for (sx, sy), speed, heading, z in zip(sums, speeds, headings, zs):
            px, py = px + half_dt * sx, py + half_dt * sy
            out.append((np.array([px, py, z]), speed, heading))
        # the states written back as step_n leaves them (one-state channels in place)
        if f0 is None:
            self._x[0] = x0
        else:
            self._x[0][0] = f0
        self._x[1] = x1
        if f2 is None:
            self._x[2] = x2
        else:
            self._x[2][0] = f2
        self._xy = [px, py]
        self._y = None
        return out

    def state(self) -> ObjectState:
        pos, speed, heading = self.kinematics()
        return ObjectState(self.t_s, pos, speed, heading, self.r.copy())

    def kinematics(self) -> tuple[np.ndarray, float, float]:
        """Position [m], speed [m/s] and heading [rad] now: what :meth:`state` holds of them, without
        the record (the mission reads them at every log instant)."""
        speed, heading, z = self._outputs()
        x, y = self._xy
        return np.array([x, y, z]), float(speed), float(heading)


class ModelFleet:
    """Many objects of one model, advanced together (the mission's obstacles and targets).

    The same arithmetic as :class:`ModelObject`, on stacked states: with dozens of objects
    the per-object numpy overhead is most of the cost, and one call per interval for the
    whole fleet removes it.

    Parameters
    ----------
    system : tuple
        :func:`discretize` of the shared model at ``dt_s``.
    dt_s : float
        Internal step [s].
    """

    def __init__(self, system, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self._proto = ModelObject(None, np.zeros(3), np.zeros(3), dt_s=self.dt_s, system=system)
        self._A, self._B, self._C = system
        self._x: list[np.ndarray] = [np.zeros((0, A.shape[0])) for A in self._A]
        self.r = np.zeros((0, 3))
        self._xy = np.zeros((0, 2))
        self.t_s = 0.0
        self._y: np.ndarray | None = None
        self._kin: tuple | None = None  # see kinematics()

    def add(self, position_m, setpoints) -> int:
        """A new member settled on ``setpoints`` at ``position_m``; returns its index."""
        r = np.asarray(setpoints, dtype=float)
        for c, (A, B) in enumerate(zip(self._A, self._B)):
            x0 = np.linalg.solve(np.eye(A.shape[0]) - A, B * r[c])
            self._x[c] = np.vstack([self._x[c], x0])
        self.r = np.vstack([self.r, r])
        self._xy = np.vstack([self._xy, np.asarray(position_m, dtype=float)[:2]])
        self._y = None
        return len(self.r) - 1

    def set_setpoints(self, i: int, setpoints) -> None:
        self.r[i] = np.asarray(setpoints, dtype=float)

    def advance(self, duration_s: float) -> None:
        """Every member flies ``duration_s`` (a whole number of ``dt_s``) on its setpoints."""
        n = round(duration_s / self.dt_s)
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s} s is not a whole number of {self.dt_s} s steps")
        if n == 0:
            return
        ys = []
        for c, (CA, CS, An, Sn) in enumerate(self._proto._powers(n)):
            x, r = self._x[c], self.r[:, c:c + 1]
            ys.append(x @ CA.T + r * CS[None, :])  # (K, n + 1)
            self._x[c] = x @ An.T + r * Sn[None, :]
        s, th = ys[0], ys[1]
        vx, vy = s * np.cos(th), s * np.sin(th)
        self._xy = self._xy + 0.5 * self.dt_s * np.column_stack([np.sum(vx[:, :-1] + vx[:, 1:], axis=1),
                                                                 np.sum(vy[:, :-1] + vy[:, 1:], axis=1)])
        self.t_s += n * self.dt_s
        self._y = None

    def outputs(self) -> np.ndarray:
        """(K, 3) speed [m/s], heading [rad], z [m] of every member now."""
        if self._y is None:
            self._y = np.column_stack([x @ C for x, C in zip(self._x, self._C)])
            self._kin = None
        return self._y

    def kinematics(self) -> tuple[np.ndarray, list[float], list[float]]:
        """Every member's position (K, 3) [m] (read only), speed [m/s] and heading [rad] now: what
        :meth:`state` holds of them, for all members at once (the mission reads them at every log
        instant), made once per instant."""
        y = self.outputs()
        if self._kin is None:
            P = np.empty((len(self.r), 3))
            P[:, :2] = self._xy
            P[:, 2] = y[:, 2]
            P.flags.writeable = False
            self._kin = (P, y[:, 0].tolist(), y[:, 1].tolist())
        return self._kin

    def state(self, i: int) -> ObjectState:
        y = self.outputs()[i]
        return ObjectState(self.t_s, np.array([self._xy[i, 0], self._xy[i, 1], y[2]]), float(y[0]), float(y[1]),
                           self.r[i].copy())
