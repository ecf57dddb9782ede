"""Filter consistency on matched data (Bar-Shalom et al. 2001, sec. 5.4).

The truth is drawn from the very model and noises the filter assumes: the initial
state from the filter's prior, then ``x(k+1) = f[x(k)] + omega^l(k)`` (eqs. 13-14)
and ``y = C x + nu`` (eq. 15). The normalized estimation error squared (NEES) of
``x(k|k)`` and the normalized innovation squared (NIS), averaged over runs, must then
lie in their chi-square bands.

The outputs ``x_y`` equal ``C_G x_G`` exactly in both the truth and the filter (the
paper's ``omega^nl`` carries ``C_G omega_G`` on them), so ``P`` is singular in those
directions; the NEES is taken on the independent states ``[x_r, x_G, x_n]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from flightsim.estimation.ekf import Measurement, ObjectEKF
from flightsim.estimation.motion import MotionModel


@dataclass(frozen=True, slots=True)
class Consistency:
    """NEES and NIS per run and sample, and their 95 % bands for the run average."""

    nees: np.ndarray  # (runs, steps)
    nis: np.ndarray  # (runs, steps)
    nees_dof: int
    nees_band: tuple[float, float]
    nis_band: tuple[float, float]

    def summary(self, burn_in: int = 5) -> dict[str, float]:
        anees, anis = self.nees.mean(axis=0)[burn_in:], self.nis.mean(axis=0)[burn_in:]
        return {
            "anees": float(anees.mean()), "nees_lo": self.nees_band[0], "nees_hi": self.nees_band[1],
            "nees_inside": float(np.mean((anees >= self.nees_band[0]) & (anees <= self.nees_band[1]))),
            "anis": float(anis.mean()), "nis_lo": self.nis_band[0], "nis_hi": self.nis_band[1],
            "nis_inside": float(np.mean((anis >= self.nis_band[0]) & (anis <= self.nis_band[1]))),
        }


def _monte_carlo(m: MotionModel, r0: np.ndarray, runs: int, steps: int, sigma_m: float, seed: int, make_filter,
                 process_noise) -> Consistency:
    """The matched-data loop shared by the single filter and the IMM.

    ``make_filter(x_hat, P0)`` builds a fresh filter (``x_prior``, ``P_prior``, ``update``,
    ``predict``, ``x_filt``, ``P_filt``); ``process_noise(rng)``, called once per run after its initial state
    is drawn, returns the function that draws that run's process noise of each step.
    """
    R = np.eye(3) * sigma_m**2
    keep = [i for i in range(m.n) if not (m.i_y.start <= i < m.i_y.stop)]
    J = m.initial_map()
    P0 = J @ np.diag([1.0, 0.05, 4.0, 1.0, 0.02, 4.0, sigma_m**2, sigma_m**2]) @ J.T
    w, U = np.linalg.eigh(P0)
    nees = np.zeros((runs, steps))
    nis = np.zeros((runs, steps))
    x_hat = m.state(r0, r0, np.zeros(2))
    for run in range(runs):
        rng = np.random.default_rng(seed + run)
        x = x_hat + U @ (np.sqrt(np.maximum(w, 0.0)) * rng.standard_normal(m.n))
        noise = process_noise(rng)
        filt = make_filter(x_hat, P0 + np.eye(m.n) * 1e-12)
        for k in range(steps):
            z = Measurement(k * m.ts_s, m.S @ x + rng.multivariate_normal(np.zeros(3), R), R)
            # against the filter's prior x(k|k-1), P(k|k-1) (the mixture's for the IMM, not its gate's)
            nu = z.position_m - m.S @ filt.x_prior
            nis[run, k] = float(nu @ np.linalg.solve(m.S @ filt.P_prior @ m.S.T + R, nu))
            filt.update([z])
            e = (x - filt.x_filt)[keep]
            nees[run, k] = e @ np.linalg.solve(filt.P_filt[np.ix_(keep, keep)], e)
            filt.predict()
            pre, post = noise()
            x = m.f(x + pre) + post
    dof = len(keep)
    band = tuple(float(b) for b in chi2.ppf([0.025, 0.975], runs * dof) / runs)
    band3 = tuple(float(b) for b in chi2.ppf([0.025, 0.975], runs * 3) / runs)
    return Consistency(nees, nis, dof, band, band3)


def matched_monte_carlo(motion: MotionModel, r0: np.ndarray, runs: int = 60, steps: int = 60,
                        sigma_m: float = 5.0, seed: int = 1000) -> Consistency:
    """Run ``runs`` seeded truths of ``steps`` samples from steady flight on ``r0`` (3,)."""
    return _monte_carlo(motion, r0, runs, steps, sigma_m, seed, lambda x0, P0: ObjectEKF(motion, x0, P0),
                        lambda rng: lambda: (0.0, motion.sample_noise(rng, linear=True)))


def matched_monte_carlo_imm(modes: list[MotionModel], transition: np.ndarray, c0: np.ndarray, r0: np.ndarray,
                            runs: int = 60, steps: int = 60, sigma_m: float = 5.0, seed: int = 2000,
                            entry: list[tuple[float, float, float]] | None = None,
                            entry_steps: int = 0) -> Consistency:
    """The IMM's consistency on matched data: a truth that switches modes as the IMM assumes.

    Each run draws its mode sequence from the Markov chain (``transition`` (M, M), first
    mode from ``c0`` (M,)) and its noises from the active mode's ``omega^l``; a switch into
    a mode with an entry jump (``entry``, per mode the rms of :class:`~flightsim.estimation.imm.IMMMode`
    ``entry_*``, acting ``entry_steps`` samples, :func:`~flightsim.estimation.imm.entry_covariances`)
    adds a draw of it to ``x(k)`` before eq. (13) takes it to ``x(k+1)``, where the IMM's mixing
    puts it (on ``x(k|k)``, :func:`~flightsim.estimation.imm.mix`). (Added after the transition
    instead, the jump has not yet moved the position at ``k+1`` nor taken its second loop step, a
    truth the filter does not assume: ANEES 8.6-11.0 in 6 batches of 30 runs, 2 outside the band,
    against 7.9-9.9, all inside.) The estimate is the IMM's combined ``x(k|k)``, ``P(k|k)`` and the NIS is
    against the mixture's prior. A Gaussian mixture's moments are not chi-square
    distributed exactly, so the bands are the single filter's, an approximation that the
    moment-matched IMM should still meet.
    """
    from flightsim.estimation.imm import ObjectIMM, entry_covariances

    Pi = np.asarray(transition, dtype=float)
    J = entry_covariances(modes[0], entry, entry_steps) or [None] * len(modes)
    roots = [None if Jm is None else np.linalg.cholesky(Jm + np.eye(len(Jm)) * 1e-12) for Jm in J]

    def process_noise(rng):
        mode = [int(rng.choice(len(modes), p=c0))]

        def draw():
            prev = mode[0]
            mode[0] = int(rng.choice(len(modes), p=Pi[prev]))
            w = modes[mode[0]].sample_noise(rng, linear=True)
            jump = 0.0
            if mode[0] != prev and roots[mode[0]] is not None:
                jump = roots[mode[0]] @ rng.standard_normal(len(w))
            return jump, w

        return draw

    return _monte_carlo(modes[0], r0, runs, steps, sigma_m, seed,
                        lambda x0, P0: ObjectIMM(modes, Pi, x0, P0, c0, entry=entry, entry_steps=entry_steps),
                        process_noise)
