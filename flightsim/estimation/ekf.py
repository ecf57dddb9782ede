"""One object's extended Kalman filter (paper section 2.1), with filterpy's EKF algebra.

Each TCU sample ``k``:

1. **gate** every measurement of the object taken at ``k`` (one per UAV that saw it)
   on its normalized innovation squared ``NIS = nu^T S^-1 nu`` against the
   chi-square quantile with 3 degrees of freedom (fault detection, the paper's
   future work); a rejected one is counted and not used, unless it and the previous
   sample's rejected one agree with each other (a manoeuvre, not a fault: the gate
   reopens with the setpoint covariance widened);
2. **fuse** the accepted ones in one update: stacked measurement, block-diagonal
   ``R`` of their own covariances (data reconciliation of repeated measurements,
   also future work there), which is the exact joint update, not a random pick;
3. **update** as filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` does (Joseph
   form covariance update), giving ``x(k|k)``, ``P(k|k)``: the same products in the same
   order, so the same bits (``tests/test_ekf_core.py``), without the copies of the
   prior, posterior and measurement filterpy keeps for inspection on every step;
4. **predict** ``x(k+1|k) = f[x(k|k)]`` (eq. 13) and
   ``P(k+1|k) = A_k P(k|k) A_k^T + W_l`` (eq. 14), the paper's one-step-ahead output.

A sample with no accepted measurement is a prediction only.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.stats import chi2

from flightsim.estimation import _kernels
from flightsim.estimation.motion import MotionModel


@dataclass(frozen=True, slots=True)
class Measurement:
    """A position measurement of one object, optionally with its course.

    Attributes
    ----------
    t_s : float
        Sample time [s].
    position_m : ndarray, shape (3,)
        NED position [m].
    cov_m2 : ndarray, shape (3, 3)
        Its covariance [m^2].
    source : str
        Who measured it (a UAV name, a file row).
    heading_rad : float, optional
        Course over ground, when the report carries one (a cooperative object's
        broadcast, say); it measures the output ``theta`` of eq. 5, and its residual is
        wrapped to (-pi, pi].
    heading_sigma_rad : float
        Standard deviation of ``heading_rad``.
    """

    t_s: float
    position_m: np.ndarray
    cov_m2: np.ndarray
    source: str = ""
    heading_rad: float | None = None
    heading_sigma_rad: float = 0.05


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True, slots=True)
class UpdateReport:
    """What one sample did: NIS of each measurement, which were rejected, whether the gate reopened."""

    nis: tuple[float, ...]
    rejected: tuple[bool, ...]
    reopened: bool = False

    @property
    def used(self) -> int:
        return self.rejected.count(False)


def fuse(measurements: list[Measurement]) -> tuple[np.ndarray, np.ndarray]:
    """Information-weighted mean of several position measurements and its covariance."""
    info = sum(np.linalg.inv(m.cov_m2) for m in measurements)
    cov = np.linalg.inv(info)
    pos = cov @ sum(np.linalg.solve(m.cov_m2, m.position_m) for m in measurements)
    return pos, cov


def loglik_reference(S: np.ndarray, nu: np.ndarray) -> float:
    """``log N(nu; 0, S)`` in numpy (what :func:`flightsim.estimation._kernels.gauss_loglik`
    computes; the tests' reference): ``nu`` (m,), ``S`` (m, m); raises ``LinAlgError`` if ``S`` is
    not positive definite."""
    L = np.linalg.cholesky(S)
    a = np.linalg.solve(L, nu)
    return -0.5 * float(a @ a) - float(np.sum(np.log(np.diag(L)))) - 0.5 * len(nu) * np.log(2.0 * np.pi)


def straight_line_nis(a: tuple, b: tuple, c: tuple, accel_mps2: float) -> float:
    """NIS of the third of three ``(t_s, position_m, cov_m2)`` against the line through the first two.

    The allowance ``accel_mps2`` is a constant acceleration the path may have.
    """
    (t0, p0, c0), (t1, p1, c1), (t2, p2, c2) = a, b, c
    r = (t2 - t1) / (t1 - t0)
    d = p2 - (p1 + r * (p1 - p0))
    allowance = 0.5 * accel_mps2 * (t2 - t1) * (t2 - t0)
    S = c2 + (1 + r) ** 2 * c1 + r**2 * c0 + np.eye(3) * allowance**2
    return float(d @ np.linalg.solve(S, d))


#: Types :func:`deepcopy_sharing` assigns without calling ``copy.deepcopy`` (which returns them unchanged).
_ATOMIC = frozenset((int, float, bool, str, type(None)))


def deepcopy_sharing(obj, memo: dict, shared: frozenset[str]):
    """``copy.deepcopy`` of ``obj``'s attributes except those named in ``shared``, which the copy shares.

    For the classes a track is made of (the track pool copies a track whenever two TCUs' histories
    part, :mod:`flightsim.estimation.trackpool`): their motion models, configurations and
    constant matrices are never written after construction, and copying them generically (through
    ``__reduce_ex__``, attribute by attribute) was most of a copy's cost. Everything else is deep
    copied through ``memo`` as before, so the copy steps exactly as a full copy would.
    """
    new = obj.__class__.__new__(obj.__class__)
    memo[id(obj)] = new
    d = new.__dict__
    for k, v in obj.__dict__.items():
        # numbers, strings and None are their own deep copies (copy.deepcopy returns them as they are)
        d[k] = v if k in shared or type(v) in _ATOMIC else copy.deepcopy(v, memo)
    return new


@functools.cache
def chi2_quantile(p: float, dof: float) -> float:
    """``chi2.ppf(p, dof)`` as a float, computed once per ``(p, dof)``: scipy's ppf costs about
    0.2 ms a call and every new filter and track needs the same few quantiles."""
    return float(chi2.ppf(p, dof))


class _EKFCore:
    """The predict and update of filterpy's ``ExtendedKalmanFilter`` with the state transition (13).

    ``x`` is a column (n, 1) as in filterpy, and every product is filterpy's own (``np.dot``
    on the same shapes, in the same order, ``scipy.linalg.inv`` for ``S^-1``), so the numbers
    are filterpy's bit for bit (``tests/test_ekf_core.py``). What filterpy adds on every step
    and nothing here reads (copies of the prior and the posterior, a deep copy of ``z``,
    likelihood caches) is left out: it was most of a step's cost, and of copying a track.
    """

    __slots__ = ("F", "P", "Q", "S", "_I", "motion", "x", "y")

    def __init__(self, motion: MotionModel, x: np.ndarray, P: np.ndarray) -> None:
        self.motion = motion
        self.x = x
        self.P = P
        self.F = None
        self.Q = motion.W_l
        self.y = None
        self.S = None
        self._I = np.eye(motion.n)

    def __deepcopy__(self, memo: dict) -> _EKFCore:
        # The state is x and P (deep-copied: a deep copy owns its state, :meth:`fork` shares it);
        # F, Q, y, S and the identity are only read or rebound, and the motion model is never
        # written (:func:`deepcopy_sharing`).
        new = _EKFCore.__new__(_EKFCore)
        new.motion, new.F, new.Q, new.y, new.S, new._I = self.motion, self.F, self.Q, self.y, self.S, self._I
        new.x = copy.deepcopy(self.x, memo)  # through the memo: whatever else refers to them stays so
        new.P = copy.deepcopy(self.P, memo)
        return new

    def fork(self) -> _EKFCore:
        """A copy sharing every array with the original: a step replaces ``x``, ``P``, ``F``, ``Q``,
        ``y`` and ``S``, never writes them in place (:meth:`ObjectEKF.fork`)."""
        new = _EKFCore.__new__(_EKFCore)
        new.motion, new.F, new.Q, new.y, new.S, new._I = self.motion, self.F, self.Q, self.y, self.S, self._I
        new.x, new.P = self.x, self.P
        return new

    def predict(self) -> None:
        """filterpy's ``predict()`` with ``x = f(x)`` for ``F x``."""
        self.x = self.motion.f(self.x.reshape(-1)).reshape(-1, 1)
        self.P = np.dot(self.F, self.P).dot(self.F.T) + self.Q

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, mask: np.ndarray) -> None:
        """filterpy's ``update(z, HJacobian=H, Hx=H x, R, residual)`` (Joseph form), ``z`` (m, 1)."""
        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        SI = scipy.linalg.inv(self.S)
        K = PHT.dot(SI)
        hx = H @ self.x
        if np.count_nonzero(mask):
            self.y = ObjectEKF._residual(z.reshape(-1), hx.reshape(-1), mask).reshape(-1, 1)
        else:  # no course to wrap: the residual's subtraction as it is, in (m, 1)
            self.y = z - hx
        self.x = self.x + np.dot(K, self.y)
        I_KH = self._I - np.dot(K, H)
        self.P = np.dot(I_KH, self.P).dot(I_KH.T) + np.dot(K, R).dot(K.T)


class ObjectEKF:
    """The EKF of one tracked object.

    Parameters
    ----------
    motion : MotionModel
    x0 : ndarray, shape (n,)
        Prior state at the first sample it will be updated at.
    P0 : ndarray, shape (n, n)
        Its covariance.
    detector : bool
        Whether the manoeuvre detector may switch the setpoint random walk to
        ``W_l_maneuver`` (the shipped default). ``False`` is the paper's EKF: ``W_l``
        throughout.
    gate : bool
        Whether to gate measurements. ``False`` uses every one (the IMM's mode filters:
        the IMM gates on the mixture, :mod:`flightsim.estimation.imm`).
    """

    #: What a copy shares with the original (:func:`deepcopy_sharing`): the motion model, and the
    #: rejected and the last used measurements and their fusion, which are replaced, never written in place.
    _SHARED = frozenset(("motion", "_suspect", "_used", "_fused"))

    def __init__(self, motion: MotionModel, x0: np.ndarray, P0: np.ndarray, detector: bool = True,
                 gate: bool = True) -> None:
        self.motion = motion
        self.detector = detector
        self.gating = gate
        self._kf = _EKFCore(motion, np.asarray(x0, dtype=float).reshape(-1, 1).copy(),
                            np.asarray(P0, dtype=float).copy())
        self._gates: dict[int, float] = {}
        self._gate = self._gate_for(3)
        self.consecutive_rejections = 0
        self.rejected_total = 0
        # Manoeuvre detection (adjustable process noise, Bar-Shalom et al. 2001, sec. 11.2):
        # a fading sum of NIS above its chi-square quantile switches the setpoint random
        # walk to a higher level until the innovations are consistent again.
        n = motion.noise
        self._fade = n.maneuver_fading
        self._nis_sum = 0.0
        # The fading sum of chi-square(3) terms is close to c chi-square(nu) with the same
        # mean and variance: c = 1 / (1 + a), nu = 3 (1 + a) / (1 - a).
        a = self._fade
        self._maneuver_threshold = chi2_quantile(n.maneuver_probability, 3.0 * (1 + a) / (1 - a)) / (1 + a)
        self.maneuvering = False
        self._suspect: Measurement | None = None  # last sample's rejected measurement
        self._used: tuple[Measurement, ...] | None = None  # the last sample's accepted measurements
        self._fused: tuple[float, np.ndarray, np.ndarray] | None = None  # their _last_used, once read
        self.x_filt = self.x_prior.copy()
        self.P_filt = self.P_prior.copy()

    def __deepcopy__(self, memo: dict) -> ObjectEKF:
        return deepcopy_sharing(self, memo, self._SHARED)

    def fork(self) -> ObjectEKF:
        """A copy that steps on its own, sharing the original's arrays and measurements.

        What the track pool steps when two TCUs' histories part (:meth:`Track.fork`): a filter
        replaces its arrays on every step (``x``, ``P``, ``x_filt``, ``P_filt``, and its gate's
        rejected and used measurements), never writes them in place, so the two share them until
        either steps, and step bit for bit as two deep copies would (``tests/test_trackpool.py``);
        a fifth of a deep copy's cost, which copies every array through ``copy.deepcopy``.
        """
        new = ObjectEKF.__new__(ObjectEKF)
        new.__dict__.update(self.__dict__)
        new._kf = self._kf.fork()
        new._gates = dict(self._gates)
        return new

    @property
    def x_prior(self) -> np.ndarray:
        """``x(k|k-1)`` before :meth:`update`, ``x(k+1|k)`` after :meth:`predict`, shape (n,)."""
        return self._kf.x.reshape(-1)

    @property
    def P_prior(self) -> np.ndarray:
        return self._kf.P

    def _rows(self, m: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``z``, ``H``, ``R`` and the angle mask of one measurement (eq. 15, plus the course if given)."""
        if m.heading_rad is None:
            return m.position_m, self.motion.C, m.cov_m2, np.zeros(3, bool)
        h = np.zeros((1, self.motion.n))
        h[0, self.motion.i_theta] = 1.0
        R = np.zeros((4, 4))
        R[:3, :3] = m.cov_m2
        R[3, 3] = m.heading_sigma_rad**2
        return (np.append(m.position_m, m.heading_rad), np.vstack([self.motion.C, h]), R,
                np.array([False, False, False, True]))

    @staticmethod
    def _residual(z, hx, mask):
        nu = np.asarray(z, dtype=float) - np.asarray(hx, dtype=float)
        if np.count_nonzero(mask):  # only a course residual is wrapped (most measurements carry none)
            nu[mask] = _wrap(nu[mask])
        return nu

    def _gate_for(self, dof: int) -> float:
        g = self._gates.get(dof)
        if g is None:  # once per degree of freedom (and chi2_quantile once per process)
            p = self.motion.noise.gate_probability
            g = self._gates[dof] = chi2_quantile(p, dof) if p < 1 else np.inf
        return g

    def nis(self, m: Measurement, R_extra: np.ndarray | None = None) -> float:
        """Normalized innovation squared of ``m`` against the current prior (course residual wrapped).

        ``R_extra`` (3, 3) [m^2] is added to the position block of ``R`` (a bias correction's
        covariance).
        """
        z, H, R, mask = self._rows(m)
        if R_extra is not None:
            R = R.copy()
            R[:3, :3] += R_extra
        nu = self._residual(z, H @ self.x_prior, mask)
        S = H @ self.P_prior @ H.T + R
        return float(nu @ np.linalg.solve(S, nu))

    def _nis_all(self, measurements: list[Measurement], blocks: list[np.ndarray | None]) -> list[float]:
        """:meth:`nis` of each measurement (``blocks``: each one's ``R_extra`` or None), bit for bit.

        Position-only measurements (all but a cooperative object's reports) share ``H = C``, so
        ``H x`` and ``H P H^T`` are made once and the ``S nu' = nu`` solved in one call (numpy's
        solve is LAPACK's on each matrix alike): a group's dozen measurements of an obstacle cost
        a dozen of each before, most of its update.
        """
        if len(measurements) < 2 or any(m.heading_rad is not None for m in measurements):
            return [self.nis(m, b) for m, b in zip(measurements, blocks)]  # one: nis() is the quicker
        C = self.motion.C
        nu = np.array([m.position_m for m in measurements], dtype=float) - C @ self.x_prior
        R = np.array([m.cov_m2 for m in measurements], dtype=float)
        for r, b in zip(R, blocks):
            if b is not None:
                r += b
        sol = np.linalg.solve(C @ self.P_prior @ C.T + R, nu[:, :, None])
        return [float(v @ w[:, 0]) for v, w in zip(nu, sol)]

    def _agrees(self, prev: Measurement, cur: Measurement) -> bool:
        """Whether the last used, ``prev`` and ``cur`` positions lie on a smooth path.

        Two isolated outliers cannot: with equal offsets from the path, the second
        difference of (good, outlier, outlier) is at least one offset long.
        """
        if self._last_used is None:
            return False
        t0, p0, c0 = self._last_used
        if not t0 < prev.t_s < cur.t_s:
            return False
        return straight_line_nis((t0, p0, c0), (prev.t_s, prev.position_m, prev.cov_m2),
                                 (cur.t_s, cur.position_m, cur.cov_m2),
                                 self.motion.noise.accel_allowance_mps2) <= self._gate

    def gate(self, measurements: list[Measurement], R_extra: np.ndarray | None = None
             ) -> tuple[list[float], list[bool], bool]:
        """Step 1 of the module docstring: NIS of each measurement, which are rejected, whether the gate reopened.

        On a reopening the setpoint block of ``P`` is widened by ``reopen_inflation`` (the
        NIS are then those against the widened prior). ``R_extra`` as in :meth:`update`.
        """
        blocks = [None if R_extra is None else R_extra[3 * i:3 * i + 3, 3 * i:3 * i + 3]
                  for i in range(len(measurements))]
        nis = self._nis_all(measurements, blocks)
        dofs = [3 if m.heading_rad is None else 4 for m in measurements]
        rejected = [self.gating and v > self._gate_for(k) for v, k in zip(nis, dofs)]
        reopened = False
        if measurements and all(rejected):
            self.consecutive_rejections += 1
            best = int(np.argmin(nis))
            # A faulty sensor's outliers are isolated; a manoeuvre the random walk did not
            # foresee gives rejected measurements that agree with each other. Two in a row
            # that agree with the estimated motion between them (within the acceleration
            # allowance), or too many in a row, reopen the gate.
            agree = self._suspect is not None and self._agrees(self._suspect, measurements[best])
            if agree or self.consecutive_rejections > self.motion.noise.gate_open_after:
                i_r = self.motion.i_r
                # on a copy: a forked filter shares its P with the original (:meth:`fork`)
                P = self._kf.P.copy()
                P[i_r, i_r] *= self.motion.noise.reopen_inflation
                self._kf.P = P
                rejected[best] = False
                nis = self._nis_all(measurements, blocks)
                reopened = True
                self.consecutive_rejections = 0
                self._suspect = None
            else:
                self._suspect = measurements[best]
        elif measurements:
            self.consecutive_rejections = 0
            self._suspect = None
        self.rejected_total += sum(rejected)
        return nis, rejected, reopened

    def note_used(self, used: list[Measurement]) -> None:
        """Remember the accepted measurements, whose fused position :meth:`_agrees` reads (:attr:`_last_used`)."""
        self._used = tuple(used)
        self._fused = None

    @property
    def _last_used(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """``(t [s], fused position (3,) [m], its covariance (3, 3) [m^2])`` of the last accepted measurements.

        Fused when first read: only the gate's reopening test reads it, after a rejection, and
        fusing on every update (two inverses and a solve) was a fifth of an EKF update's time.
        """
        if self._used is None:
            return None
        if self._fused is None:
            self._fused = (self._used[0].t_s, *fuse(list(self._used)))
        return self._fused

    def update(self, measurements: list[Measurement], R_extra: np.ndarray | None = None) -> UpdateReport:
        """Gate, fuse and apply this sample's measurements; sets ``x_filt``, ``P_filt`` (``x(k|k)``).

        ``R_extra`` (shape (3 m, 3 m) for the m position measurements, all without a
        course) is added to the stacked block-diagonal ``R``: the covariance of their
        sensor-bias corrections, correlated across sensors (:mod:`flightsim.estimation.bias`).
        """
        nis, rejected, reopened = self.gate(measurements, R_extra)
        dofs = [3 if m.heading_rad is None else 4 for m in measurements]
        used, extra = accepted(measurements, rejected, R_extra)
        if used:
            self.apply(used, extra)
            # in 3-degree-of-freedom units, so that course-carrying reports weigh alike
            used_nis = min(v * 3.0 / k for v, k, r in zip(nis, dofs, rejected) if not r)
            self._nis_sum = self._fade * self._nis_sum + used_nis
            self.maneuvering = self.detector and self._nis_sum > self._maneuver_threshold
        self.x_filt = self.x_prior.copy()
        self.P_filt = self.P_prior.copy()
        return UpdateReport(tuple(nis), tuple(rejected), reopened)

    def stacked(self, used: list[Measurement], R_extra: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The stacked ``z`` (m, 1), ``H`` (m, n), block-diagonal ``R`` (plus ``R_extra``) and angle
        mask (m,) of ``used``: what :meth:`apply_stacked` needs (the IMM builds it once for all modes)."""
        if all(m.heading_rad is None for m in used):  # position-only (nearly all): the rows directly
            z = np.concatenate([m.position_m for m in used]).reshape(-1, 1)
            H = np.vstack([self.motion.C] * len(used))
            mask = np.zeros(3 * len(used), bool)
            R = np.zeros((len(mask), len(mask)))
            for i, m in enumerate(used):
                R[3 * i:3 * i + 3, 3 * i:3 * i + 3] = m.cov_m2
        else:
            rows = [self._rows(m) for m in used]
            z = np.concatenate([r[0] for r in rows]).reshape(-1, 1)
            H = np.vstack([r[1] for r in rows])
            mask = np.concatenate([r[3] for r in rows])
            R = np.zeros((len(mask), len(mask)))
            i = 0
            for r in rows:
                k = len(r[0])
                R[i:i + k, i:i + k] = r[2]
                i += k
        if R_extra is not None:
            R = R + R_extra
        return z, H, R, mask

    def apply_stacked(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, mask: np.ndarray) -> float:
        """The update with a stacked measurement (:meth:`stacked`); returns its log-likelihood.

        Unlike :meth:`apply` it does not remember the fused position for the gate's
        reopening test: a filter that never gates (the IMM's modes) has no use for it.
        """
        self._kf.update(z, H, R, mask)
        self._kf.P = 0.5 * (self._kf.P + self._kf.P.T)
        nu = self._kf.y.reshape(-1)
        S = self._kf.S
        # log N(nu; 0, S) through a Cholesky factor: S is positive definite (R is); compiled, as the
        # three numpy calls it replaces (loglik_reference) cost 15 us, twice per IMM update
        loglik = _kernels.gauss_loglik(S, nu)
        if math.isnan(loglik):  # not positive definite: numpy's cholesky says so
            loglik = loglik_reference(S, nu)
        self.x_filt = self.x_prior.copy()
        self.P_filt = self.P_prior.copy()
        return loglik

    def apply(self, used: list[Measurement], R_extra: np.ndarray | None = None) -> float:
        """The stacked update with ``used`` (no gating); returns its log-likelihood.

        ``log N(nu; 0, S)`` of the stacked innovation ``nu`` with ``S = H P H^T + R`` (the
        IMM's mode likelihood). ``R_extra`` is added to the stacked ``R``.
        """
        loglik = self.apply_stacked(*self.stacked(used, R_extra))
        self.note_used(used)
        return loglik

    def set_prior(self, x: np.ndarray, P: np.ndarray) -> None:
        """Replace the current state and covariance (the IMM's mixing), shape (n,) and (n, n)."""
        self._kf.x = np.asarray(x, dtype=float).reshape(-1, 1).copy()
        self._kf.P = np.asarray(P, dtype=float).copy()

    def predict(self) -> None:
        """``x(k+1|k)``, ``P(k+1|k)`` from ``x(k|k)`` (eqs. 13, 14)."""
        self._kf.F = self.motion.jacobian(self.x_prior)
        self._kf.Q = self.motion.W_l_maneuver if self.maneuvering else self.motion.W_l
        self._kf.predict()
        self._kf.P = 0.5 * (self._kf.P + self._kf.P.T)

    @property
    def mode_probabilities(self) -> tuple[float, ...]:
        """A single model: probability 1 (the IMM's has one per mode)."""
        return (1.0,)

    def predict_horizon(self, h_p: int, t0_s: float = 0.0):
        """Eqs. (17) and (20) from the current ``x(k+1|k)``, ``P(k+1|k)``
        (:func:`~flightsim.estimation.prediction.predict_trajectory`)."""
        from flightsim.estimation.prediction import predict_trajectory

        return predict_trajectory(self.motion, self.x_prior, self.P_prior, h_p, t0_s=t0_s)


def accepted(measurements: list, rejected: list[bool], R_extra: np.ndarray | None):
    """The measurements the gate let through and the rows and columns of ``R_extra`` (3 per
    measurement, stacked) that belong to them; ``([], None)`` when none passed."""
    used = [m for m, r in zip(measurements, rejected) if not r]
    if not used or R_extra is None:
        return used, None
    keep = np.repeat(~np.asarray(rejected), 3)
    return used, R_extra[np.ix_(keep, keep)]
