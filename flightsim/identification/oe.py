"""Output-error identification of one SISO discrete channel.

Model structure (``q`` the shift operator, ``d`` extra input delay in samples)::

    y(k) = B(q) / A(q) u(k - d)
    A(q) = 1 + a_1 q^-1 + ... + a_n q^-n
    B(q) =     b_1 q^-1 + ... + b_n q^-n

i.e. ``G(z) = z^-d (b_1 z^(n-1) + ... + b_n) / (z^n + a_1 z^(n-1) + ... + a_n)``,
strictly proper as paper eqs. (9)-(10) require (no feed-through). The parameters
minimise the *simulation* error ``sum (y - y_sim)^2`` over every estimation record,
each simulated from the steady state of its first setpoint (step tests start in
trim): the planner runs the model open-loop over its horizon, so the one-step-ahead
error that ARX least squares minimises is the wrong criterion.

``A`` is parameterised by reflection coefficients ``k_i = K_MAX tanh(phi_i)`` (the
Schur-Cohn step-up recursion), so every iterate is stable and the search is
unconstrained; an ARX fit supplies the starting point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

#: Stability margin: a pole this close to the unit circle is not a usable model.
MARGIN = 1e-3
#: Bound on the reflection coefficients, so that no iterate reaches the unit circle.
K_MAX = 1.0 - 1e-4


@dataclass(frozen=True, slots=True)
class SisoFit:
    """A fitted channel: ``b``, ``a`` in powers of ``q^-1`` (``a[0] = 1``), delay ``d``."""

    order: int
    delay: int
    b: np.ndarray  # shape (order,): b_1..b_n
    a: np.ndarray  # shape (order + 1,)
    cost: float

    @property
    def n_params(self) -> int:
        return 2 * self.order

    @property
    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    @property
    def dc_gain(self) -> float:
        return float(np.sum(self.b) / np.sum(self.a))

    def simulate(self, u: np.ndarray) -> np.ndarray:
        return simulate(self.b, self.a, self.delay, u)


def step_up(k: np.ndarray) -> np.ndarray:
    """Polynomial ``A`` (``a[0] = 1``) from reflection coefficients; stable iff all ``|k| < 1``."""
    a = np.array([1.0])
    for km in k:
        ap = np.append(a, 0.0)
        a = ap + km * ap[::-1]
    return a


def step_down(a: np.ndarray) -> np.ndarray:
    """Reflection coefficients of a stable monic polynomial (inverse of :func:`step_up`)."""
    a = np.asarray(a, dtype=float) / a[0]
    ks = []
    while len(a) > 1:
        km = a[-1]
        ks.append(km)
        a = (a[:-1] - km * a[:0:-1]) / (1.0 - km * km)
    return np.array(ks[::-1])


def _stabilise(a: np.ndarray) -> np.ndarray:
    """Reflect poles outside the circle inwards, and pull those on it inside the margin."""
    r = np.roots(a)
    r = np.where(np.abs(r) > 1.0, 1.0 / np.conj(r), r)
    mag = np.abs(r)
    r = np.where(mag > 1.0 - 2 * MARGIN, r / np.maximum(mag, 1e-300) * (1.0 - 2 * MARGIN), r)
    return np.real(np.poly(r))


def _shift(x: np.ndarray, k: int) -> np.ndarray:
    """``q^-k x`` with zeros shifted in (deviation signals are zero before the record)."""
    if k == 0:
        return x
    out = np.zeros_like(x)
    out[k:] = x[:-k] if k < len(x) else 0.0
    return out


def simulate(b: np.ndarray, a: np.ndarray, delay: int, u: np.ndarray) -> np.ndarray:
    """Simulate from the steady state of ``u[0]`` (the record starts in trim).

    Written as ``y = G(1) u[0] + B/A q^-d (u - u[0])`` from rest, which is the same
    thing and makes the parameter derivatives two filters (:func:`_jacobian`).

    Parameters
    ----------
    b : ndarray, shape (n,)
    a : ndarray, shape (n + 1,)
    delay : int
    u : ndarray, shape (N,)
    """
    du = _shift(u - u[0], 1 + delay)  # b_1 then multiplies u(k - 1 - d)
    return float(np.sum(b) / np.sum(a)) * u[0] + lfilter(b, a, du)


def _jacobian(b: np.ndarray, a: np.ndarray, delay: int, u: np.ndarray, y_sim: np.ndarray) -> np.ndarray:
    """d y_sim / d [a_1..a_n, b_1..b_n], shape (N, 2n), by filtering (the classic OE gradient)."""
    n = len(b)
    u0 = u[0]
    sa, sb = float(np.sum(a)), float(np.sum(b))
    du = _shift(u - u0, 1 + delay)
    fu = lfilter([1.0], a, du)  # (1/A) q^-(1+d) (u - u0)
    fy = lfilter([1.0], a, y_sim - sb / sa * u0)  # (1/A) (y_sim - y0)
    jac = np.empty((len(u), 2 * n))
    for j in range(1, n + 1):
        jac[:, j - 1] = -_shift(fy, j) - u0 * sb / sa**2
    for i in range(1, n + 1):
        jac[:, n + i - 1] = _shift(fu, i - 1) + u0 / sa
    return jac


def fit_percent(ys: list[np.ndarray], ysims: list[np.ndarray]) -> float:
    """``100 (1 - ||y - y_sim|| / ||y - mean(y)||)``, over all records together.

    Each record is centred on its own mean: pooling records flown at different trims
    would otherwise inflate the denominator and flatter the fit.
    """
    num = np.sqrt(sum(float(np.sum((y - s) ** 2)) for y, s in zip(ys, ysims)))
    den = np.sqrt(sum(float(np.sum((y - np.mean(y)) ** 2)) for y in ys))
    return float(100.0 * (1.0 - num / den)) if den > 0 else float("nan")


def _regressors(u: np.ndarray, y: np.ndarray, n: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    start = n + d
    rows = []
    for k in range(start, len(y)):
        rows.append(np.concatenate([-y[k - n:k][::-1], u[k - d - n:k - d][::-1]]))
    return np.array(rows).reshape(-1, 2 * n), y[start:]


def _arx(us, ys, n, d) -> tuple[np.ndarray, np.ndarray]:
    """Equation-error start: least squares on deviations from each record's first sample."""
    phis, targets = [], []
    for u, y in zip(us, ys):
        phi, tgt = _regressors(u - u[0], y - y[0], n, d)
        phis.append(phi)
        targets.append(tgt)
    theta, *_ = np.linalg.lstsq(np.vstack(phis), np.concatenate(targets), rcond=None)
    return theta[n:], np.concatenate([[1.0], theta[:n]])


def _b_given_a(us, ys, a, n, d) -> np.ndarray:
    """With ``A`` fixed the simulation error is linear in ``b``: solve it exactly."""
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        cols.append(np.concatenate([simulate(e, a, d, u) for u in us]))
    phi = np.column_stack(cols)
    b, *_ = np.linalg.lstsq(phi, np.concatenate(ys), rcond=None)
    return b


def fit_oe(us: list[np.ndarray], ys: list[np.ndarray], order: int, delay: int) -> SisoFit:
    """Fit one output-error model of ``order`` poles and ``delay`` extra samples.

    Parameters
    ----------
    us, ys : list of ndarray, each shape (N_i,)
        Input and output of each estimation record, same sample period.
    order : int
        Number of poles ``n`` (and numerator coefficients).
    delay : int
        Extra input delay ``d`` in samples, beyond the one sample of a strictly proper model.
    """
    n, d = order, delay

    def unpack(theta):
        return theta[n:], step_up(K_MAX * np.tanh(theta[:n]))

    def resid(theta):
        b, a = unpack(theta)
        return np.concatenate([y - simulate(b, a, d, u) for u, y in zip(us, ys)])

    def jac(theta):
        b, a = unpack(theta)
        # Chain rule through the reflection parameterisation: d a / d phi is n x n and
        # cheap by central differences; d y / d (a, b) comes from two filters per record.
        h = 1e-7
        da_dphi = np.empty((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            da_dphi[:, j] = (step_up(K_MAX * np.tanh(theta[:n] + e))[1:]
                             - step_up(K_MAX * np.tanh(theta[:n] - e))[1:]) / (2 * h)
        blocks = []
        for u in us:
            J = _jacobian(b, a, d, u, simulate(b, a, d, u))
            blocks.append(-np.hstack([J[:, :n] @ da_dphi, J[:, n:]]))
        return np.vstack(blocks)

    starts = []
    try:
        _, a_arx = _arx(us, ys, n, d)
        starts.append(_stabilise(a_arx))
    except np.linalg.LinAlgError:
        pass
    # A second start with real poles spread over (0, 1) guards against a poor ARX start.
    starts.append(np.real(np.poly(np.linspace(0.3, 0.7, n))))
    best = None
    for a0 in starts:
        k0 = np.clip(step_down(a0) / K_MAX, -1 + 1e-9, 1 - 1e-9)
        theta0 = np.concatenate([np.arctanh(k0), _b_given_a(us, ys, a0, n, d)])
        sol = least_squares(resid, theta0, jac=jac, method="trf", x_scale="jac", max_nfev=100 * (2 * n + 1))
        if best is None or sol.cost < best.cost:
            best = sol
    b, a = unpack(best.x)
    return SisoFit(n, d, b, a, float(best.cost))


def min_samples(order: int, delay: int) -> int:
    """Estimation samples a candidate needs: five per parameter, plus the delay and its start."""
    return 5 * 2 * order + delay + order + 1
