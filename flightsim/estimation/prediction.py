"""Trajectory prediction and its variance (paper section 2.2, eqs. 16-20).

From the EKF's ``x(k+1|k)``, ``P(k+1|k)``:

* the optimal trajectory (eq. 17) iterates the non-linear ``f`` of eq. (13):
  ``x(k+tau+1|k) = f[x(k+tau|k)]``, ``n(k+tau|k) = S x(k+tau|k)`` (eq. 16);
* the variance of the position prediction error (eqs. 19-20) is computed by the
  recursion ``P_(tau+1) = A_(k+tau) P_tau A_(k+tau)^T + W_nl``, ``sigma^2 = S P_tau S^T``,
  with ``A_(k+tau)`` the Jacobian along the predicted trajectory. Unrolled, this is
  exactly eq. (20) with ``M_(j,tau) = A_(k+tau) ... A_(k+tau-j+1)``, but costs
  O(h_p) products instead of O(h_p^2) (:func:`variance_eq20` is the literal sum,
  kept for the test that shows both agree).

:func:`predict_trajectory` runs the recursion compiled (:mod:`flightsim.estimation._kernels`);
:func:`predict_trajectory_reference` is the same in numpy, the reference of its tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsim.estimation import _kernels
from flightsim.estimation.motion import MotionModel


@dataclass(frozen=True, slots=True)
class Prediction:
    """Predicted positions of one object over the horizon.

    Attributes
    ----------
    t0_s : float
        Time ``k`` the prediction is made at [s]; row ``i`` is for ``t0_s + (i+1) ts``.
    position_m : ndarray, shape (h_p, 3)
        ``n(k+1|k) .. n(k+h_p|k)`` (eq. 17) [m].
    cov_m2 : ndarray, shape (h_p, 3, 3)
        ``sigma^2(k+1|k) .. sigma^2(k+h_p|k)`` (eq. 20) [m^2].
    states : ndarray, shape (h_p, n)
        The full predicted states (setpoints, outputs, position).
    """

    t0_s: float
    position_m: np.ndarray
    cov_m2: np.ndarray
    states: np.ndarray


#: Stand-ins for the recursions not asked for (the kernel reads their length only).
_NONE2 = np.zeros((0, 0))
_NONE1 = np.zeros(0)


def _f64(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``a`` as a C-contiguous float64 array of ``shape`` (the kernel's one signature; it does not
    check bounds, so a wrong shape must not reach it)."""
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
    return a


def _numpy_model(motion):
    """``f`` and the Jacobian in numpy (:meth:`MotionModel.f_reference`; the Jacobian is numpy's
    already), or the model's own: the references stay independent of the compiled kernels."""
    return getattr(motion, "f_reference", motion.f), motion.jacobian


def _horizon_noise(motion, h_p: int, W_nl) -> np.ndarray:
    """``W_nl`` for eq. (20), checked against the horizon: (n, n) or (>= h_p - 1, n, n)."""
    if h_p < 1:
        raise ValueError("h_p must be >= 1")
    W_all = motion.W_nl if W_nl is None else np.asarray(W_nl, dtype=float)
    if W_all.ndim == 3 and W_all.shape[0] < h_p - 1:
        raise ValueError(f"W_nl has {W_all.shape[0]} steps, the horizon needs {h_p - 1}")
    return W_all


def predict_trajectory(motion: MotionModel, x1: np.ndarray, P1: np.ndarray, h_p: int, t0_s: float = 0.0,
                       W_nl: np.ndarray | None = None, W_extra: np.ndarray | None = None,
                       extra_scale: np.ndarray | None = None, P_base: np.ndarray | None = None,
                       W_base: np.ndarray | None = None, mix_scale: np.ndarray | None = None) -> Prediction:
    """Eqs. (17) and (20) from ``x(k+1|k)`` (shape (n,)) and ``P(k+1|k)`` (shape (n, n)), compiled.

    The arithmetic of :func:`predict_trajectory_reference` (same parameters, same results to
    rounding: the compiled sums run in another order than BLAS's) in one call of
    :func:`flightsim.estimation._kernels.predict`. A motion model other than
    :class:`MotionModel` (without its ``kernel_args``: a test's linear model) takes the reference.
    """
    kargs = getattr(motion, "kernel_args", None)
    if kargs is None:
        return predict_trajectory_reference(motion, x1, P1, h_p, t0_s, W_nl, W_extra, extra_scale, P_base,
                                            W_base, mix_scale)
    W_all = _horizon_noise(motion, h_p, W_nl)
    n = motion.n
    W3 = W_all[None] if W_all.ndim == 2 else W_all
    W3 = _f64(W3, (W3.shape[0], n, n), "W_nl")
    if P_base is not None:
        if W_base is None or mix_scale is None:
            raise ValueError("P_base needs W_base and mix_scale (the base recursion's noise and the mixture's scale)")
        Pb, Wb, ms = _f64(P_base, (n, n), "P_base"), _f64(W_base, (n, n), "W_base"), _f64(mix_scale, (h_p,), "mix_scale")
    else:
        Pb, Wb, ms = _NONE2, _NONE2, _NONE1
    if W_extra is not None:
        We = _f64(W_extra, (n, n), "W_extra")
        es = np.ones(h_p) if extra_scale is None else _f64(extra_scale, (h_p,), "extra_scale")
    else:
        We, es = _NONE2, _NONE1
    xs, pos, cov = _kernels.predict(*kargs, _f64(x1, (n,), "x1"), _f64(P1, (n, n), "P1"), W3, Pb, Wb, ms,
                                    We, es, int(h_p))
    return Prediction(t0_s, pos, cov, xs)


def predict_trajectory_reference(motion: MotionModel, x1: np.ndarray, P1: np.ndarray, h_p: int,
                                 t0_s: float = 0.0, W_nl: np.ndarray | None = None,
                                 W_extra: np.ndarray | None = None, extra_scale: np.ndarray | None = None,
                                 P_base: np.ndarray | None = None, W_base: np.ndarray | None = None,
                                 mix_scale: np.ndarray | None = None) -> Prediction:
    """Eqs. (17) and (20) from ``x(k+1|k)`` (shape (n,)) and ``P(k+1|k)`` (shape (n, n)), in numpy.

    The reference :func:`predict_trajectory` is checked against (and the path of motion models
    without a compiled form); about 15 us a step where the compiled one takes about 1.

    ``W_nl`` replaces ``motion.W_nl`` of eq. (20): shape (n, n), or (h_p - 1, n, n) for one
    per step (row ``i`` drives ``x(k+i+2|k)`` from ``x(k+i+1|k)``; the IMM's mode-weighted
    covariance, :meth:`flightsim.estimation.imm.ObjectIMM.predict_horizon`).

    ``W_extra`` (n, n): a second per-step noise propagated by the same Jacobians in a
    recursion of its own, ``H_(tau+1) = A H_tau A^T + W_extra`` from ``H_1 = 0``, and added to
    the variance scaled per row: ``sigma^2(k+tau|k) = S (P_tau + extra_scale[tau-1] H_tau) S^T``
    (``extra_scale`` shape (h_p,), ones by default; the IMM's setpoint changes still to come).

    ``P_base`` (n, n) with ``W_base`` (n, n): the covariance of one component of a mixture
    (the IMM's least uncertain mode), propagated by the same Jacobians,
    ``B_(tau+1) = A B_tau A^T + W_base`` from ``B_1 = P_base``; the rest of the mixture's
    covariance, ``P_tau - B_tau``, is scaled per row by ``mix_scale`` (h_p,):
    ``sigma^2 = S (B_tau + mix_scale[tau-1] (P_tau - B_tau) + extra_scale[tau-1] H_tau) S^T``
    (:func:`flightsim.estimation.imm.coverage_scale`).
    """
    W_all = _horizon_noise(motion, h_p, W_nl)
    S = motion.S
    n = motion.n
    f, jac = _numpy_model(motion)
    xs = np.empty((h_p, n))
    x = np.asarray(x1, dtype=float).copy()
    # The recursions share the Jacobians: stacked as (K, n, n), one batched product per step instead
    # of one per recursion (the IMM runs three, benchmarks/estimation.py).
    # Row 0: P (eq. 20); then H (W_extra) and B (P_base), if given.
    comps = [np.asarray(P1, dtype=float)]
    Ws = [W_all]
    if W_extra is not None:
        comps.append(np.zeros((n, n)))
        Ws.append(np.asarray(W_extra, dtype=float))
    if P_base is not None:
        if W_base is None or mix_scale is None:
            raise ValueError("P_base needs W_base and mix_scale (the base recursion's noise and the mixture's scale)")
        comps.append(np.asarray(P_base, dtype=float))
        Ws.append(np.asarray(W_base, dtype=float))
    X = np.stack(comps)
    if all(Wc.ndim == 2 for Wc in Ws):  # the same noises at every step (the plain EKF): no per-step copy
        W_const, Wst = np.stack(Ws), None
    else:
        W_const, Wst = None, np.empty((max(h_p - 1, 0), len(comps), n, n))
        for c, Wc in enumerate(Ws):
            Wst[:, c] = Wc[:h_p - 1] if Wc.ndim == 3 else Wc
    # Every step's covariances are kept and eq. (16) is taken on all of them at once: the same
    # product on each (K, n, n) slice as one call per step would make, so the same bits.
    Xs = np.empty((h_p, len(comps), n, n))
    for i in range(h_p):
        xs[i] = x
        Xs[i] = X
        if i + 1 < h_p:
            A = jac(x)
            X = A @ X @ A.T + (W_const if Wst is None else Wst[i])
            x = f(x)
    sel = S @ Xs @ S.T  # eq. (16) on each recursion
    cov = sel[:, 0]
    if P_base is not None:
        Bs = sel[:, -1]
        cov = Bs + np.asarray(mix_scale, dtype=float)[:, None, None] * (cov - Bs)
    if W_extra is not None:
        scale = np.ones(h_p) if extra_scale is None else np.asarray(extra_scale, dtype=float)
        cov = cov + scale[:, None, None] * sel[:, 1]
    return Prediction(t0_s, xs @ S.T, cov, xs)


def variance_eq20(motion: MotionModel, x1: np.ndarray, P1: np.ndarray, h_p: int) -> np.ndarray:
    """Eq. (20) as printed: sums of ``S M P M^T S^T`` and ``S M W M^T S^T``; shape (h_p, 3, 3).

    O(h_p^2) matrix products; for tests only (use :func:`predict_trajectory`).
    """
    S, W = motion.S, motion.W_nl
    f, jac = _numpy_model(motion)
    xs = [np.asarray(x1, dtype=float)]
    for _ in range(h_p - 1):
        xs.append(f(xs[-1]))
    A = [jac(x) for x in xs]  # A[tau] = A_(k+tau), tau = 1 .. h_p-1 used

    def M(j: int, tau: int) -> np.ndarray:
        # M_(j,tau) = A_(k+tau) A_(k+tau-1) ... A_(k+tau-j+1); A_(k+t) is the Jacobian at x(k+t|k) = xs[t-1]
        out = np.eye(motion.n)
        for t in range(tau - j + 1, tau + 1):
            out = A[t - 1] @ out
        return out

    out = np.empty((h_p, 3, 3))
    out[0] = S @ P1 @ S.T
    for tau in range(1, h_p):
        m = M(tau, tau)
        acc = S @ m @ P1 @ m.T @ S.T
        for j in range(1, tau):
            mj = M(j, tau)
            acc += S @ mj @ W @ mj.T @ S.T
        out[tau] = acc + S @ W @ S.T
    return out
