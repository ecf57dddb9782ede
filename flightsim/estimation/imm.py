"""Interacting multiple model (IMM) estimator over the paper's EKF (Bar-Shalom et al. 2001, sec. 11.6).

The paper's single EKF (section 2.1) models the unknown setpoints as one random walk
(eq. 8): small, and a turn is followed late; large, and straight flight is noisy and
its predicted spread too cautious. The IMM runs one EKF per *mode*, each the paper's
filter (:class:`~flightsim.estimation.ekf.ObjectEKF`: state equation (13), Jacobian
(14), measurement (15)) with its own setpoint random walk ``omega_r`` in ``W_l`` /
``W_nl``, and a Markov chain on the modes (transition matrix ``Pi``,
``Pi[i, j] = P(mode j at k+1 | mode i at k)``). Each TCU sample:

1. **gate** every measurement against the prior of the mode whose predicted position
   is the most uncertain (a measurement is an outlier only if no mode explains it), or of
   the mixture right after a rejection, with the EKF's chi-square gate and reopening rules;
2. **update** each mode's EKF with the accepted measurements; the mode
   probabilities follow Bayes: ``mu_j(k) = c_j L_j / sum_i c_i L_i`` with ``L_j`` the
   Gaussian likelihood of the stacked innovation of mode ``j``;
3. **combine**: ``x(k|k) = sum_j mu_j x_j``,
   ``P(k|k) = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)`` (the estimate reported);
4. **mix**: ``c_j = sum_i Pi[i, j] mu_i`` (the prior mode probabilities of ``k+1``),
   ``mu_(i|j) = Pi[i, j] mu_i / c_j``, and each mode starts its prediction from
   ``x0_j = sum_i mu_(i|j) x_i``, ``P0_j = sum_i mu_(i|j) (P_i + J_ij + (x_i - x0_j)(x_i - x0_j)^T)``
   with ``J_ij`` the covariance of the setpoint jump a switch ``i -> j`` brings (zero for
   ``i = j``; :class:`IMMMode` ``entry_*``: entering the manoeuvre mode is a new setpoint);
5. **predict** each mode with eqs. (13)-(14) and its own ``W_l``; the mixture prior
   ``x(k+1|k)``, ``P(k+1|k)`` combines them with ``c``.

filterpy's :class:`~filterpy.kalman.IMMEstimator` performs steps 2-5 on linear filters
only (it calls ``predict()`` / ``update(z)`` without the EKF's Jacobians); the mixing
here is written on the project's EKF and checked against filterpy's on a linear case
(``tests/test_imm.py``).

**Prediction (eqs. 16-20) on the mixed state, with mode probabilities propagated over
the horizon, plus the setpoint changes still to come.** The modes share the state
equation ``f`` and differ only in their noise covariances (``omega_r``, ``omega_G``,
``omega_n``); so the mixture's predicted mean is ``f`` iterated on the mixed
``x(k+1|k)`` (to first order; eq. 17), and the spread between the modes' means is
already inside the mixed ``P(k+1|k)``. Over the horizon the object may switch modes:
the probability of mode ``j`` at ``k+tau`` is ``c Pi^(tau-1)``, and since the process
noises are zero-mean and independent of the mode sequence, the covariance of their sum
over a random mode sequence is the sum of the *probability-weighted* covariances
``W(tau) = sum_j P(mode j at k+tau) W_nl,j`` (a mode's ``W_nl`` may hold a
prediction-only setpoint walk, :class:`IMMMode` ``horizon_*``). The object may also
*begin* a manoeuvre during the horizon: setpoint changes at the rate
``ts / manoeuvre_interval_s`` with rms ``jump_*`` (:class:`IMMConfig`) are a compound
Poisson process, propagated by the same Jacobians in a recursion of its own and scaled
per ``tau`` so that the 2-sigma bound holds 95.4 % of the no-change / change mixture
rather than matching its second moment (:func:`hazard_scale`; a moment-matched Gaussian
holds about 88 % of it at ``tau = 10``). The same holds for the modes at hand: a
manoeuvre suspected with probability 0.1-0.5 (the first samples of a turn) adds only
``sqrt(p)`` of the spread it needs to a moment-matched mixture, so the share of the modes
other than the least uncertain one is scaled by :func:`coverage_scale` of their
probability at ``k+1`` (``IMMConfig.mode_coverage``): the spread widens as fast as the
manoeuvre probability rises, and in straight flight (a few per cent) stays as it was.
Running eqs. (16)-(20) per mode and combining
would cost one prediction per mode (the prediction is a fifth to a quarter of the IMM's
time since it is compiled, two thirds before; ``benchmarks/estimation.py``) and would freeze each mode over the horizon, which is the
opposite of what the object does.

**What it cannot do.** Eq. 11 reads the heading of the sample before, so in the model a
turn leaves no trace on the next position; the truth's does (2-8 m one sample after a
turn of 20-90 deg for these loops), but that is 1-4 sigma of 2 m noise and less of 5-10 m:
the IMM's manoeuvre mode takes the paper obstacle's 40 deg switch 2 or 3 samples after it
at 2 m, 3 or 4 at 5 m. Until then the predictions are those of straight flight, and only
a spread that holds a whole turn in *every* straight-flight prediction would hold them,
which the straight-flight coverage forbids (a turn begins within 10 samples of 29 % of the
synthetic truths' straight-flight samples; ``benchmarks/estimation_coverage.py`` prints the
coverage by samples since a turn began, and with no turn in the horizon, already 100 %).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri
from scipy.stats import norm

from flightsim.estimation import _kernels
from flightsim.estimation.ekf import Measurement, ObjectEKF, UpdateReport, accepted, deepcopy_sharing
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.prediction import Prediction, predict_trajectory


@dataclass(frozen=True, slots=True)
class IMMMode:
    """One mode: standard deviations per TCU sample of the setpoint random walk (eq. 8) and of the loop noise.

    ``setpoint_*`` is ``omega_r`` (how fast the object's intent may change); ``loop_*``
    is ``omega_G`` (eq. 9: the error of the database's G(z), which matters while the
    loops are in a transient and hardly at all once they have settled);
    ``linearization_m`` is ``omega_n`` (eq. 12: the error of the Euler step, of order
    ``ts s dtheta^2 / 2``, which is 0.3 m in straight flight and several metres in a
    turn of 20-40 deg per sample). ``None`` keeps the class's
    :class:`~flightsim.estimation.noise.NoiseConfig` value. The measurement noise is
    always the class's.

    ``horizon_*`` (prediction only): an extra setpoint walk per sample in this mode over
    the prediction horizon (eq. 20), on top of ``setpoint_*``. The filter's walk is
    tuned to *follow* a change: a larger one makes the estimated setpoints chase the
    noise whenever the mode has some probability. The prediction must *hold* the rest of
    a change under way, which needs the larger spread (:meth:`ObjectIMM.predict_horizon`).

    ``entry_*``: the setpoint jump (rms) that a switch *into* this mode brings. A new
    setpoint is a jump, not a walk: the mixing (step 4) adds its covariance to the
    components that come from the other modes, so the mode holds "a jump has just
    happened" next to "the change is under way" without a walk so large that it chases
    the noise once the jump is known (:func:`mix`).
    """

    name: str
    setpoint_speed_mps: float
    setpoint_heading_rad: float
    setpoint_z_m: float
    loop_speed_mps: float | None = None
    loop_heading_rad: float | None = None
    loop_z_m: float | None = None
    linearization_m: float | None = None
    horizon_speed_mps: float = 0.0
    horizon_heading_rad: float = 0.0
    horizon_z_m: float = 0.0
    entry_speed_mps: float = 0.0
    entry_heading_rad: float = 0.0
    entry_z_m: float = 0.0


#: Constant setpoints: the object holds its intent; the walk only absorbs the slow drift
#: of a setpoint the database model does not reproduce exactly (0.05 m/s, 0.5 deg and
#: 0.2 m per sample: 0.2 m/s, 2 deg, 0.9 m over a 20-sample horizon). Settled loops
#: need little loop noise (0.05 m/s and 0.2 deg per sample, against the class's 0.3 m/s
#: and 1.5 deg that must also cover transients), and the Euler step of eq. 11 errs by
#: ``ts s dtheta^2 / 2``, well under 0.2 m, in straight flight.
STEADY = IMMMode("steady", 0.05, math.radians(0.5), 0.2, loop_speed_mps=0.05, loop_heading_rad=math.radians(0.2),
                 linearization_m=0.2)
#: Manoeuvre: a new setpoint has just been taken and the loops are in their transient.
#:
#: * ``entry_*``: switching into the mode brings a setpoint jump of 30 deg, 1.9 m/s and 2 m
#:   rms (with :attr:`IMMConfig.entry_steps` = 1: a jump a sample old). 30 deg holds the
#:   smallest turns of the issue's 20-90 deg within about 1 sigma and the largest within 3,
#:   and the walk below does the rest. The paper obstacle's switch (40 deg, 2 m noise) is
#:   followed within 5 samples and 5 deg in 84 % of 100 runs with 30 deg, 76 % with 40 and
#:   26 % with 20 (too small a jump is followed late, too large a one overshoots); a larger
#:   entry also makes the mode chase the noise in straight flight, where it keeps a few per
#:   cent of probability (heading-setpoint RMS at 5 m noise 2.2, 2.5, 3.0 deg for 20, 30, 40
#:   deg on 30 runs; 4.1 with the turns' own rms, 58.6 deg);
#: * ``setpoint_*``: 0.5 m/s, 7 deg and 3 m per sample while it lasts (a 20 deg walk makes the
#:   setpoint estimate wander +-10 deg through the transient; 14 deg: heading-setpoint RMS
#:   3.2 deg in straight flight at 5 m, against 2.7 with 7 deg, both with a 10 s transient);
#: * ``loop_*``, ``linearization_m``: while the loops are in a transient the database's G(z)
#:   errs more than in steady flight (1 m/s and 6 deg per sample), and so does the Euler step
#:   of eq. 11 (2 m: ``ts s dtheta^2 / 2`` at 15-20 deg per sample);
#: * ``horizon_heading_rad``: the prediction widens the heading walk by 30 deg per sample (to
#:   31 deg) while the mode lasts: the final setpoint of a change under way is still
#:   uncertain by the size of the turn; it touches neither the filter nor its estimates.
#:
#: Chosen on the synthetic truths of :mod:`flightsim.estimation.truthsim` (seeds 0-29, 2, 5
#: and 10 m) and checked on others (``benchmarks/estimation_coverage.py --holdout``).
MANOEUVRE = IMMMode("manoeuvre", 0.5, math.radians(7.0), 3.0, loop_speed_mps=1.0,
                    loop_heading_rad=math.radians(6.0), linearization_m=2.0,
                    horizon_heading_rad=math.radians(30.0), entry_speed_mps=1.9,
                    entry_heading_rad=math.radians(30.0), entry_z_m=2.0)


#: The mode names every IMM of the project uses, in order; ``predictions.csv`` and ``flightsim
#: track`` write one ``p_mode_<name>`` column per name (:data:`flightsim.estimation.trackfile.MODE_COLUMNS`).
MODE_NAMES = ("steady", "manoeuvre")


@dataclass(frozen=True, slots=True)
class IMMConfig:
    """Modes, Markov switching matrix and initial mode probabilities of the IMM.

    Attributes
    ----------
    modes : tuple of IMMMode
        Default: :data:`STEADY` and :data:`MANOEUVRE`.
    transition : tuple of tuples, shape (M, M)
        ``Pi[i][j] = P(mode j at k+1 | mode i at k)`` per TCU sample; rows sum to 1.
        Default ``((0.97, 0.03), (0.12, 0.88))``: a manoeuvre begins with probability
        ``ts / manoeuvre_interval_s`` = 2 / 70 per sample (the rate below), and its
        transient lasts 1 / 0.12 = 8 samples (17 s) on average: the database's heading
        loop (0.4 rad/s, damping 0.9) settles to 5 % in ``3 / (zeta w_n)`` = 8 s, its
        speed loop (10 s time constant) needs about twice that. A shorter one (0.2: 10 s)
        hands the setpoint back to the steady mode before it has settled (heading-setpoint
        RMS 2.7 deg in straight flight at 5 m noise against 2.6, 1.7 against 1.5 on the paper
        obstacle at 2 m).
    initial_probabilities : tuple of float, shape (M,)
        Mode probabilities at the first update (the prior of a new track): even, as the
        object may be turning when it is first seen.
    manoeuvre_interval_s : float
        Mean time between the object's setpoint changes [s]: 70 s (the synthetic truths
        change every 50-90 s; the paper's obstacle once in its 200 s). The prediction
        holds the changes still to come (:meth:`hazard_walk`, :func:`hazard_scale`).
    jump_speed_mps, jump_heading_rad, jump_z_m : float
        rms of a setpoint change: 1.9 m/s (half of the changes carry 1-4 m/s), 58.6 deg (a
        turn uniform on 20-90 deg, either side), 0 m (the objects hold their altitude; a
        class that climbs needs its own).
    mode_coverage : bool
        Whether the prediction scales the share of the uncertain modes in its variance to the
        2-sigma coverage of the mixture (:meth:`ObjectIMM.predict_horizon`, :func:`coverage_scale`):
        True by default; False moment-matches it (the mixed ``P(k+1|k)`` propagated as is).
    entry_steps : int
        Samples a jump has acted on the loops when the switch into a mode with ``entry_*``
        is made: 1 (the first sample after a jump does not show in the position, eq. 11
        reads the heading of the sample before; so the switch is recognized a sample late,
        and the jump entered with its first loop step, ``B_G`` and ``C_G B_G``, already taken
        shows at the next measurement: faster detection).
    """

    modes: tuple[IMMMode, ...] = (STEADY, MANOEUVRE)
    transition: tuple[tuple[float, ...], ...] = ((0.97, 0.03), (0.12, 0.88))
    initial_probabilities: tuple[float, ...] = (0.5, 0.5)
    manoeuvre_interval_s: float = 70.0
    jump_speed_mps: float = 1.9
    jump_heading_rad: float = math.radians(58.6)
    jump_z_m: float = 0.0
    entry_steps: int = 1
    mode_coverage: bool = True

    def __post_init__(self) -> None:
        M = len(self.modes)
        Pi = np.asarray(self.transition, dtype=float)
        mu = np.asarray(self.initial_probabilities, dtype=float)
        if M < 1 or Pi.shape != (M, M) or mu.shape != (M,):
            raise ValueError(f"IMMConfig: {M} modes need a {M}x{M} transition and {M} initial probabilities")
        if np.any(Pi < 0) or not np.allclose(Pi.sum(axis=1), 1.0, atol=1e-9):
            raise ValueError("IMMConfig: transition rows must be probabilities summing to 1")
        if np.any(mu < 0) or not math.isclose(float(mu.sum()), 1.0, abs_tol=1e-9):
            raise ValueError("IMMConfig: initial_probabilities must sum to 1")
        for m in self.modes:
            if min(m.setpoint_speed_mps, m.setpoint_heading_rad, m.setpoint_z_m) < 0:
                raise ValueError(f"IMMConfig: mode {m.name!r} has a negative standard deviation")
        if not self.manoeuvre_interval_s > 0 or min(self.jump_speed_mps, self.jump_heading_rad, self.jump_z_m) < 0:
            raise ValueError("IMMConfig: manoeuvre_interval_s must be > 0 and the jump sizes >= 0")
        if self.entry_steps < 0:
            raise ValueError("IMMConfig: entry_steps must be >= 0")

    def hazard_walk(self, ts_s: float) -> np.ndarray:
        """Per-sample setpoint variances [m^2/s^2, rad^2, m^2] of the changes still to come, shape (3,).

        Setpoint changes arrive at random, ``ts / manoeuvre_interval_s`` per sample, each a
        zero-mean jump of rms ``jump_*``: a compound Poisson process whose variance grows by
        ``ts / interval * jump^2`` per sample, the same second moments as a random walk of that
        variance (:meth:`ObjectIMM.predict_horizon`).
        """
        rate = ts_s / self.manoeuvre_interval_s
        return rate * np.square([self.jump_speed_mps, self.jump_heading_rad, self.jump_z_m])

    @property
    def Pi(self) -> np.ndarray:
        """The transition matrix, shape (M, M)."""
        return np.asarray(self.transition, dtype=float)


@functools.lru_cache(maxsize=64)
def _shared_mode_motions(motion: MotionModel, config: IMMConfig) -> tuple[MotionModel, ...]:
    """:func:`mode_motions` made once per class model and configuration (the motion models are never
    written: every IMM of the class shares them, as its copies do); each new track's two IMMs made
    their own, 80 us each. Keyed on the model's identity and the (frozen) configuration's value."""
    return tuple(mode_motions(motion, config))


def mode_motions(motion: MotionModel, config: IMMConfig) -> list[MotionModel]:
    """One :class:`MotionModel` per mode: the class's G(z) and noises, the mode's setpoint walk."""
    out = []
    for mode in config.modes:
        n = motion.noise
        noise = dataclasses.replace(
            n, setpoint_speed_mps=mode.setpoint_speed_mps, setpoint_heading_rad=mode.setpoint_heading_rad,
            setpoint_z_m=mode.setpoint_z_m, maneuver_inflation=1.0,
            loop_speed_mps=n.loop_speed_mps if mode.loop_speed_mps is None else mode.loop_speed_mps,
            loop_heading_rad=n.loop_heading_rad if mode.loop_heading_rad is None else mode.loop_heading_rad,
            loop_z_m=n.loop_z_m if mode.loop_z_m is None else mode.loop_z_m,
            linearization_m=n.linearization_m if mode.linearization_m is None else mode.linearization_m)
        out.append(MotionModel(motion.model, noise))
    return out


def entry_covariances(motion: MotionModel, entry: list[tuple[float, float, float]] | None, steps: int = 0
                      ) -> list[np.ndarray | None] | None:
    """Per mode, the (n, n) state covariance of its entry jump (:class:`IMMMode` ``entry_*``), or None.

    A setpoint jump ``dr`` (rms ``entry`` per mode) that has acted on the loops for ``steps``
    samples moves the state by ``T dr``: ``x_r`` by ``dr``, ``x_G`` by
    ``sum_(i<steps) A_G^i B_G dr`` and ``x_y`` by ``C_G`` of that (the linear part of eq. 13;
    the position moves a sample later). Returns None when no mode has an entry jump.
    """
    if entry is None or not any(np.any(np.asarray(e) > 0) for e in entry):
        return None
    m = motion
    T = np.zeros((m.n, 3))
    T[m.i_r] = np.eye(3)
    for _ in range(steps):
        T[m.i_G] = m.A_G @ T[m.i_G] + m.B_G
        T[m.i_y] = m.C_G @ T[m.i_G]
    out = []
    for e in entry:
        J = T @ np.diag(np.square(np.asarray(e, dtype=float))) @ T.T
        out.append(J if np.any(J > 0) else None)
    return out


# --- the IMM's probability algebra (steps 2-4), on plain arrays ---------------------

def combine(w: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Moment-matched mixture: mean (n,) and covariance (n, n) of modes with weights ``w`` (M,).

    Compiled (:func:`flightsim.estimation._kernels.combine`): the arithmetic of
    :func:`combine_reference` term for term, the same bits in a fifth of the time.
    """
    return _kernels.combine(np.ascontiguousarray(w, dtype=np.float64), np.array(xs, dtype=np.float64),
                            np.array(Ps, dtype=np.float64))


def combine_reference(w: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`combine` in numpy (the tests' reference)."""
    x = sum(wi * xi for wi, xi in zip(w, xs))
    P = 0  # summed from 0 as sum() does (the same bits, signed zeros included)
    for wi, xi, Pi in zip(w, xs, Ps):
        d = xi - x
        P = P + wi * (Pi + d[:, None] * d[None, :])  # np.outer's own product, without its checks
    return x, 0.5 * (P + P.T)


def mix(mu: np.ndarray, Pi: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray],
        entry: list[np.ndarray | None] | None = None) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Step 4: prior mode probabilities ``c`` (M,) and each mode's mixed initial condition.

    Parameters
    ----------
    mu : (M,) mode probabilities at ``k`` (after the update)
    Pi : (M, M) transition matrix
    xs, Ps : per mode, ``x_j(k|k)`` (n,) and ``P_j(k|k)`` (n, n)
    entry : per mode, ``None`` or an (n, n) covariance added to every *other* mode's ``P_i``
        in mode ``j``'s mixture: the jump that a switch ``i -> j`` brings (a new setpoint on
        entering the manoeuvre mode, :class:`IMMMode` ``entry_*``)

    Returns
    -------
    c : (M,) ``P(mode j at k+1 | Z^k)``
    x0s, P0s : per mode, the mixed ``x0_j`` and ``P0_j``
    """
    c, x0s, P0s = mix_stacked(mu, Pi, xs, Ps, *entry_stack(entry, len(mu), np.shape(Ps[0])[0]))
    return c, list(x0s), list(P0s)


def entry_stack(entry: list[np.ndarray | None] | None, M: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mix`'s ``entry`` as the compiled mixing reads it: the jumps (M, n, n), zero where a mode
    has none, and which modes have one (M,) (made once per IMM: :meth:`ObjectIMM.predict`)."""
    J = np.zeros((M, n, n))
    has_J = np.zeros(M, dtype=np.bool_)
    for j, e in enumerate(entry or ()):
        if e is not None:
            J[j], has_J[j] = e, True
    return J, has_J


def mix_stacked(mu: np.ndarray, Pi: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray], J: np.ndarray,
                has_J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`mix` with the entry jumps of :func:`entry_stack`; ``x0s`` (M, n) and ``P0s`` (M, n, n) as arrays."""
    mu = np.ascontiguousarray(mu, dtype=np.float64)
    Pi = np.ascontiguousarray(Pi, dtype=np.float64)
    c = mu @ Pi
    # compiled: the elementwise arithmetic of mix_reference in its order, the same bits
    x0s, P0s = _kernels.mix(mu, Pi, c, np.array(xs, dtype=np.float64), np.array(Ps, dtype=np.float64), J, has_J)
    return c, x0s, P0s


def _argmax(values: list[float]) -> int:
    """``np.argmax`` of a short list of floats (the first of the largest; a NaN, as in numpy, counts
    as the largest) without making an array of it, a few microseconds on every IMM sample."""
    best = 0
    for i in range(1, len(values)):
        v, b = values[i], values[best]
        if not math.isnan(b) and (v > b or math.isnan(v)):
            best = i
    return best


def _argmin(values: list[float]) -> int:
    """``np.argmin`` of a short list of floats, as :func:`_argmax` (a NaN counts as the smallest)."""
    best = 0
    for i in range(1, len(values)):
        v, b = values[i], values[best]
        if not math.isnan(b) and (v < b or math.isnan(v)):
            best = i
    return best


def mix_reference(mu: np.ndarray, Pi: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray],
                  entry: list[np.ndarray | None] | None = None
                  ) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """:func:`mix` in numpy (the tests' reference)."""
    c = mu @ Pi
    # mu_(i|j) = Pi[i, j] mu_i / c_j; a mode of zero prior probability mixes evenly (it is unused)
    W = Pi * mu[:, None]
    W = np.where(c > 0, W / np.where(c > 0, c, 1.0), 1.0 / len(mu))
    x0s, P0s = [], []
    for j in range(len(mu)):
        J = None if entry is None else entry[j]
        x0, P0 = combine_reference(W[:, j], xs, Ps if J is None else [P if i == j else P + J for i, P in enumerate(Ps)])
        x0s.append(x0)
        P0s.append(P0)
    return c, x0s, P0s


def posterior(c: np.ndarray, loglik: np.ndarray) -> np.ndarray:
    """Step 2: ``mu_j = c_j L_j / sum_i c_i L_i`` from log-likelihoods (shifted: no underflow)."""
    a = np.log(np.maximum(c, 1e-300)) + loglik
    a = np.exp(a - np.max(a))
    return a / a.sum()


#: Share of the predicted positions the 2-sigma bound of a horizontal axis holds for a Gaussian.
HAZARD_COVERAGE = float(2.0 * norm.cdf(2.0) - 1.0)


def coverage_scale(p: np.ndarray, coverage: float = HAZARD_COVERAGE) -> np.ndarray:
    """Factor on the variance of a mixture component of probability ``p``, per entry of ``p`` (same shape).

    The error is near zero with probability ``1 - p`` and of variance ``V / p`` with the
    component (its moment, ``V``, is what a moment-matched mixture adds). A Gaussian of variance
    ``V`` holds far less than ``coverage`` of such a mixture within 2 sigma once ``p`` is a few
    tenths (92 % at ``p = 0.3``: the misses are the component's). The variance whose 2-sigma
    bound holds ``coverage`` of it, taking the component as Gaussian, is ``f V`` with
    ``f = z^2 / (4 p)`` and ``z`` the two-sided quantile of ``1 - (1 - coverage) / p``; ``f >= 1``
    (never below the moment), and ``f = 1`` where ``p <= 1 - coverage`` (the rest holds the
    coverage alone) or ``p = 1`` (no mixture).
    """
    p = np.asarray(p, dtype=float)
    out = np.ones(p.shape)
    need = p > 1.0 - coverage
    q = 1.0 - (1.0 - coverage) / p[need]
    # norm.ppf is ndtri inside (times scale 1, plus loc 0) behind ~100 us of argument checks per
    # call, and this runs every prediction; its argument is in (0.5, 1], where both agree bit for bit
    z = ndtri(0.5 * (1.0 + q))
    out[need] = np.maximum(1.0, z**2 / (4.0 * p[need]))
    return out


def coverage_scale1(p: float, coverage: float = HAZARD_COVERAGE) -> float:
    """:func:`coverage_scale` of one probability ``p`` on Python floats (the same bits; the array
    path's checks and masks cost 10 us, on every IMM prediction)."""
    if not p > 1.0 - coverage:
        return 1.0
    q = 1.0 - (1.0 - coverage) / p
    z = float(ndtri(0.5 * (1.0 + q)))
    return max(1.0, z * z / (4.0 * p))  # z**2 of an array is z * z (np.square)


def hazard_scale(rate: float, h_p: int, coverage: float = HAZARD_COVERAGE) -> np.ndarray:
    """Factor on the variance of the setpoint changes still to come, per ``tau = 1 .. h_p``, shape (h_p,).

    By ``k + tau`` a change has come with probability ``p = 1 - (1 - rate)^(tau - 1)``, and
    the position error is a mixture: near zero without one, of variance ``V / p`` with one
    (``V`` the compound-Poisson variance of :meth:`IMMConfig.hazard_walk`). A Gaussian of
    variance ``V`` (moment matching) holds far less than ``coverage`` of such a mixture
    within 2 sigma (92 % at ``p = 0.3``: the misses are the changes). The variance
    whose 2-sigma bound holds ``coverage`` of it, taking the error given a change as
    Gaussian, is ``f V`` with ``f = z^2 / (4 p)`` and ``z`` the two-sided quantile of
    ``1 - (1 - coverage) / p``; ``f >= 1`` (never below the moment).
    """
    tau = np.arange(1, h_p + 1)
    return coverage_scale(1.0 - (1.0 - min(max(rate, 0.0), 1.0)) ** (tau - 1), coverage)


def propagate(c: np.ndarray, Pi: np.ndarray, steps: int) -> np.ndarray:
    """Mode probabilities ``c Pi^t`` for ``t = 0 .. steps - 1``, shape (steps, M).

    Compiled (:func:`flightsim.estimation._kernels.propagate`; :func:`propagate_reference` in
    numpy, the same to rounding): 20 vector-matrix products of size 2 are all call overhead.
    """
    return _kernels.propagate(np.ascontiguousarray(c, dtype=np.float64), np.ascontiguousarray(Pi, dtype=np.float64),
                              int(steps))


def propagate_reference(c: np.ndarray, Pi: np.ndarray, steps: int) -> np.ndarray:
    """:func:`propagate` in numpy (the tests' reference)."""
    out = np.empty((steps, len(c)))
    p = np.asarray(c, dtype=float)
    for t in range(steps):
        out[t] = p
        p = p @ Pi
    return out


class ObjectIMM:
    """The IMM of one tracked object; the same interface as :class:`~flightsim.estimation.ekf.ObjectEKF`.

    Parameters
    ----------
    modes : list of MotionModel
        One per mode, sharing G(z) (and so ``f`` and ``A_k``), differing in ``W_l`` /
        ``W_nl`` (:func:`mode_motions`). The first one's noise settings gate.
    transition : ndarray, shape (M, M)
    x0 : ndarray, shape (n,)
        Prior state at the first sample it will be updated at, the same for every mode.
    P0 : ndarray, shape (n, n)
    c0 : ndarray, shape (M,)
        Prior mode probabilities at that sample.
    names : tuple of str, optional
    horizon : list of (speed [m/s], heading [rad], z [m]), optional
        Per mode, the prediction-only extra setpoint walk per sample (:class:`IMMMode`);
        none by default.

    Attributes
    ----------
    x_filt, P_filt : the combined ``x(k|k)``, ``P(k|k)`` after :meth:`update`
    mu : ndarray, shape (M,)
        Mode probabilities ``P(mode j at k | Z^k)`` after :meth:`update`, and
        ``P(mode j at k+1 | Z^k)`` after :meth:`predict`.
    """

    #: What a copy shares with the original (:func:`~flightsim.estimation.ekf.deepcopy_sharing`):
    #: the modes' motion models and the matrices fixed at construction, and the cache of hazard
    #: scales (a function of ``h_p`` and those constants alone).
    _SHARED = frozenset(("modes", "motion", "Pi", "names", "_W_nl", "_entry", "_entry_J", "_entry_has", "_hazard",
                         "_scales", "_sel"))

    def __init__(self, modes: list[MotionModel], transition: np.ndarray, x0: np.ndarray, P0: np.ndarray,
                 c0: np.ndarray, names: tuple[str, ...] | None = None,
                 horizon: list[tuple[float, float, float]] | None = None,
                 hazard: np.ndarray | None = None, hazard_rate: float = 0.0,
                 entry: list[tuple[float, float, float]] | None = None, entry_steps: int = 0,
                 coverage: float = HAZARD_COVERAGE, mode_coverage: bool = True) -> None:
        self.modes = list(modes)
        self.motion = self.modes[0]
        self.Pi = np.asarray(transition, dtype=float)
        self.names = names or tuple(f"mode{j}" for j in range(len(self.modes)))
        self.filters = [ObjectEKF(m, x0, P0, detector=False, gate=False) for m in self.modes]
        # The gate is a filter of its own whose prior is the mixture's; it keeps the EKF's
        # rejection and reopening memory (consecutive rejections, the suspect, the last used).
        self._gater = ObjectEKF(self.motion, x0, P0, detector=False, gate=True)
        self.mu = np.asarray(c0, dtype=float).copy()
        self._W_nl = np.array([m.W_nl for m in self.modes])  # (M, n, n)
        # the prediction's walk per mode: the filter's W_nl plus the horizon-only setpoint walk
        for j, extra in enumerate(horizon if horizon is not None else [(0.0, 0.0, 0.0)] * len(self.modes)):
            self._W_nl[j][self.motion.i_r, self.motion.i_r] += np.diag(np.square(extra))
        # the setpoint jump of a switch into each mode (IMMMode entry_*)
        self._entry = entry_covariances(self.motion, entry, entry_steps)
        self._entry_J, self._entry_has = entry_stack(self._entry, len(self.modes), self.motion.n)
        # the setpoint changes still to come (IMMConfig.hazard_walk): the same in every mode, in a
        # recursion of its own so that its share can be scaled to a coverage (predict_horizon)
        self._hazard = None
        self._hazard_rate = 0.0 if hazard is None else float(hazard_rate)
        self._coverage = coverage
        if hazard is not None and np.any(np.asarray(hazard) > 0):
            self._hazard = np.zeros((self.motion.n, self.motion.n))
            self._hazard[self.motion.i_r, self.motion.i_r] = np.diag(np.asarray(hazard, dtype=float))
        self._scales: dict[int, np.ndarray] = {}
        self._mode_coverage = mode_coverage
        # S of eq. 16 as the state indices it selects, if it is a selection (MotionModel's is):
        # the trace of S P S^T is then three diagonal entries (_position_trace)
        S = np.asarray(self.motion.S)
        rows = np.argmax(S, axis=1)
        self._sel = tuple(int(i) for i in rows) if np.array_equal(S, np.eye(S.shape[1])[rows]) else None
        self._set_prior()
        self.x_filt, self.P_filt = self.x_prior.copy(), self.P_prior.copy()

    @classmethod
    def from_config(cls, motion: MotionModel, config: IMMConfig, x0: np.ndarray, P0: np.ndarray) -> ObjectIMM:
        """The IMM of ``config``'s modes on ``motion``'s class, starting on ``config.initial_probabilities``."""
        return cls(list(_shared_mode_motions(motion, config)), config.Pi, x0, P0,
                   np.asarray(config.initial_probabilities),
                   tuple(m.name for m in config.modes),
                   [(m.horizon_speed_mps, m.horizon_heading_rad, m.horizon_z_m) for m in config.modes],
                   config.hazard_walk(motion.ts_s), motion.ts_s / config.manoeuvre_interval_s,
                   [(m.entry_speed_mps, m.entry_heading_rad, m.entry_z_m) for m in config.modes],
                   config.entry_steps, mode_coverage=config.mode_coverage)

    def __deepcopy__(self, memo: dict) -> ObjectIMM:
        return deepcopy_sharing(self, memo, self._SHARED)

    def fork(self) -> ObjectIMM:
        """A copy that steps on its own, sharing the original's arrays (:meth:`ObjectEKF.fork`): the
        mode probabilities, priors and the combined estimate are replaced on every step, never
        written in place, and the modes' filters and the gate are forked."""
        new = ObjectIMM.__new__(ObjectIMM)
        new.__dict__.update(self.__dict__)
        new.filters = [f.fork() for f in self.filters]
        new._gater = self._gater.fork()
        return new

    def _set_prior(self) -> None:
        self._x_prior, self._P_prior = combine(self.mu, [f.x_prior for f in self.filters],
                                               [f.P_prior for f in self.filters])
        # The gate rejects what no mode can explain: it uses the mode whose predicted position
        # is the most uncertain (the manoeuvre mode, once it has been predicted). Gating on the
        # mixture instead rejects the first samples of a sharp turn while the steady mode
        # dominates, and the reopening that follows comes too late.
        # After a rejection, though, the mixture: the most uncertain mode's prior balloons over
        # a coasted sample, and a faulty sensor's outliers come in bursts (with 5 % of them, 2 of
        # 40 paper-obstacle runs let the second of a burst through); a turn's rejections still
        # reopen the gate when they agree (ObjectEKF.gate).
        if self._gater.consecutive_rejections > 0:
            self._gater.set_prior(self._x_prior, self._P_prior)
            return
        j = _argmax([self._position_trace(f.P_prior) for f in self.filters])
        self._gater.set_prior(self.filters[j].x_prior, self.filters[j].P_prior)

    def _position_trace(self, P: np.ndarray) -> float:
        """``trace(S P S^T)`` [m^2] of an (n, n) covariance: the same bits as the matrix products
        (a selection's products are exact, and the diagonal is summed in the same order)."""
        if self._sel is None:
            S = self.motion.S
            return float(np.trace(S @ P @ S.T))
        t = P[self._sel[0], self._sel[0]]
        for i in self._sel[1:]:
            t = t + P[i, i]
        return float(t)

    @property
    def x_prior(self) -> np.ndarray:
        """The mixture's ``x(k|k-1)`` before :meth:`update`, ``x(k+1|k)`` after :meth:`predict`, shape (n,)."""
        return self._x_prior

    @property
    def P_prior(self) -> np.ndarray:
        return self._P_prior

    @property
    def rejected_total(self) -> int:
        return self._gater.rejected_total

    @property
    def mode_probabilities(self) -> tuple[float, ...]:
        return tuple(self.mu.tolist())

    def nis(self, m: Measurement, R_extra: np.ndarray | None = None) -> float:
        """NIS of ``m`` against the gate's prior (the most uncertain mode's)."""
        return self._gater.nis(m, R_extra)

    def update(self, measurements: list[Measurement], R_extra: np.ndarray | None = None) -> UpdateReport:
        """Steps 1-3: gate on the mixture, update each mode, Bayes on the mode probabilities, combine."""
        nis, rejected, reopened = self._gater.gate(measurements, R_extra)
        if reopened:
            # The gate reopened on a manoeuvre no mode foresaw: every mode's setpoint covariance
            # grows by two samples of the widest mode's walk at 2 sigma (additively: multiplying an
            # already wide manoeuvre covariance, as the single EKF does, lets the linearization of
            # eq. 12 break down and the heading spin), and the likelihoods credit the mode that
            # explains the measurement.
            i_r = self.motion.i_r
            widest = max((f.motion.W_l[i_r, i_r] for f in self.filters), key=np.trace)
            for f in self.filters:
                P = f.P_prior.copy()
                P[i_r, i_r] += 8.0 * widest
                f.set_prior(f.x_prior, P)
        used, extra = accepted(measurements, rejected, R_extra)
        if used:
            stacked = self.filters[0].stacked(used, extra)  # the same rows for every mode (C, R are the class's)
            loglik = np.array([f.apply_stacked(*stacked) for f in self.filters])
            self.mu = posterior(self.mu, loglik)
            self._gater.note_used(used)
        self.x_filt, self.P_filt = combine(self.mu, [f.x_prior for f in self.filters],
                                           [f.P_prior for f in self.filters])
        return UpdateReport(tuple(nis), tuple(rejected), reopened)

    def predict(self) -> None:
        """Steps 4-5: mix, predict each mode (eqs. 13, 14), combine the prior with ``c``."""
        c, x0s, P0s = mix_stacked(self.mu, self.Pi, [f.x_prior for f in self.filters],
                                  [f.P_prior for f in self.filters], self._entry_J, self._entry_has)
        for f, x0, P0 in zip(self.filters, x0s, P0s):
            f.set_prior(x0, P0)
            f.predict()
        self.mu = c
        self._set_prior()

    def horizon_probabilities(self, h_p: int) -> np.ndarray:
        """``P(mode j at k+tau | Z^k)`` for ``tau = 1 .. h_p``, shape (h_p, M) (after :meth:`predict`)."""
        return propagate(self.mu, self.Pi, h_p)

    def predict_horizon(self, h_p: int, t0_s: float = 0.0) -> Prediction:
        """Eqs. (17) and (20) on the mixed ``x(k+1|k)``, ``P(k+1|k)`` with the mode-weighted ``W(tau)``.

        ``W(tau) = sum_j P(mode j at k+tau) W_nl,j`` drives ``x(k+tau|k)`` from
        ``x(k+tau-1|k)``, ``tau = 2 .. h_p`` (module docstring), with each mode's ``W_nl``
        holding its horizon-only setpoint walk (:class:`IMMMode`).

        With ``mode_coverage`` the share of the uncertain modes is scaled to the coverage of the
        mixture (:func:`coverage_scale`): the least uncertain mode ``b`` (the steady one in straight
        flight) is propagated on its own, ``B(tau)`` from its ``P_b(k+1|k)`` with its ``W_nl,b``,
        and the variance is ``B + f (P - B)`` with ``P`` the mixture's above and ``f`` the
        scale of the probability ``p = 1 - c_b`` that the object is in another mode at ``k+1``:
        the evidence of a manoeuvre under way. (Not ``1 - P(mode b at k+tau)``: the chain's
        propagation adds the manoeuvres still to come, which the hazard term holds with its
        own scale; scaling them again widened straight flight too, the paper obstacle's 10-step
        coverage to 99.5 %.) Moment matching (``f = 1``) makes a mode of probability 0.2-0.5
        (a turn suspected for a sample or two) widen the spread by only ``sqrt(p)`` of what
        that mode needs, and the first samples of a turn are missed; the scaled share widens it
        as fast as the mode probability rises, and in straight flight (probability of the
        manoeuvre mode at ``k+1`` a few per cent) leaves it nearly as it was. The scaled
        variance stays positive semi-definite: ``P >= c_b B`` (the mixture holds mode ``b``
        with weight ``c_b``, and the other modes' noises exceed its own: true of the shipped
        modes, where the least uncertain mode is also the one of the smallest ``W_nl``), so
        ``B + f (P - B) >= (1 - f p) B``, and ``f p = z^2 / 4 <= 1``.
        """
        all_probs = self.horizon_probabilities(h_p)
        W = np.einsum("tm,mij->tij", all_probs[1:], self._W_nl)  # tau = 2 .. h_p
        base = {}
        if self._mode_coverage and len(self.filters) > 1:
            b = _argmin([self._position_trace(f.P_prior) for f in self.filters])
            base = {"P_base": self.filters[b].P_prior, "W_base": self._W_nl[b],
                    "mix_scale": np.full(h_p, coverage_scale1(1.0 - float(all_probs[0, b]), self._coverage))}
        if self._hazard is None:
            return predict_trajectory(self.motion, self.x_prior, self.P_prior, h_p, t0_s=t0_s, W_nl=W, **base)
        scale = self._scales.get(h_p)
        if scale is None:
            scale = self._scales[h_p] = hazard_scale(self._hazard_rate, h_p, self._coverage)
        return predict_trajectory(self.motion, self.x_prior, self.P_prior, h_p, t0_s=t0_s, W_nl=W,
                                  W_extra=self._hazard, extra_scale=scale, **base)
