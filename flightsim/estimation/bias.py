"""Constant per-sensor position biases, estimated from simultaneous measurements of one object.

Sensor ``s`` measures ``z_s = n + b_s + nu_s`` (eq. 15 plus a constant bias ``b_s``, 3
components, NED [m]). The paper's future work asks for fault detection that removes
sensor biases; the gate of :mod:`flightsim.estimation.ekf` rejects outliers, which a
bias is not.

**Method: a separate bias filter on measurement differences** (two-stage, rather than
augmenting the track's state). When sensors ``s_1 .. s_m`` measure the object at the
same sample, the differences ``d_i = z_(s_i) - z_(s_1) = b_(s_i) - b_(s_1) + nu_(s_i) - nu_(s_1)``
do not depend on the object's state at all: a linear, static measurement of the
biases, whose noise covariance is ``R_i + R_1`` (diagonal blocks) and ``R_1`` (off
them). With a flat prior on the object's position these differences carry *all* the
information the stacked measurement has on the biases, so the separate filter loses
nothing to the augmented one while staying linear, independent of the motion model
and of the IMM's modes, and shared between tracks if wanted (the bias belongs to the
sensor, not to the object). The track then uses the corrected measurements
``z_s - b_hat_s`` with ``R_s`` plus the covariance of the corrections, correlated
across sensors (the ``R_extra`` of :meth:`ObjectEKF.update`).

**Observability.** A common bias of every sensor is a shift of the whole scene:
differences cannot see it. Absolute biases need a *reference*: a sensor declared
calibrated (``prior_sigma_m = 0``; in a mission, the UAV whose sensor was surveyed,
or a cooperative object's own broadcast position). Per source :meth:`observability`
reports

* ``"reference"`` - declared calibrated, bias 0;
* ``"observable"`` - measured together with a reference, directly or through other
  sensors: its bias converges to the truth;
* ``"relative"`` - measured together with others but no reference among them: only
  the differences are known, and each bias is the prior-weighted split of them;
* ``"unobservable"`` - never measured together with another sensor (a single UAV):
  the estimate stays the prior's 0 with the prior's sigma and is not applied.

Differences are gated: a difference whose NIS exceeds the chi-square quantile
``gate_probability`` (3 degrees of freedom) is an outlier of one of the two sensors, not
information on the bias, and is skipped (only the measurements the track accepted are
offered, so a gross outlier never arrives here).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from flightsim.estimation.ekf import Measurement


@dataclass(frozen=True, slots=True)
class BiasConfig:
    """Prior of the sensor biases.

    Attributes
    ----------
    prior_sigma_m : float
        Standard deviation per axis [m] of the bias of a sensor not named in
        ``source_sigma_m``: 30 m, the scale of a sensor's alignment or registration error
        at a few hundred metres' range.
    source_sigma_m : tuple of (str, float)
        Per-source overrides [m]; 0 declares a calibrated reference.
    gate_probability : float
        Chi-square quantile (3 degrees of freedom) of the difference gate.
    """

    prior_sigma_m: float = 30.0
    source_sigma_m: tuple[tuple[str, float], ...] = ()
    gate_probability: float = 0.9999

    def sigma_for(self, source: str) -> float:
        return dict(self.source_sigma_m).get(source, self.prior_sigma_m)


@dataclass(frozen=True, slots=True)
class BiasState:
    """The bias estimates at one sample.

    Attributes
    ----------
    bias_m : dict of str to ndarray (3,)
        Estimated bias per source [m] (0 for an unobservable one).
    sigma_m : dict of str to ndarray (3,)
        Standard deviation of each estimate per axis [m].
    observability : dict of str to str
        ``"reference"``, ``"observable"``, ``"relative"`` or ``"unobservable"`` (module docstring).
    """

    bias_m: dict = field(default_factory=dict)
    sigma_m: dict = field(default_factory=dict)
    observability: dict = field(default_factory=dict)


class SensorBiasFilter:
    """Kalman filter of the constant biases of the sensors that measured one object (or several).

    Parameters
    ----------
    config : BiasConfig
    """

    def __init__(self, config: BiasConfig | None = None) -> None:
        self.config = config or BiasConfig()
        self.sources: list[str] = []
        self.b = np.zeros(0)
        self.P = np.zeros((0, 0))
        self._partners: dict[str, set[str]] = {}
        self._gate = float(chi2.ppf(self.config.gate_probability, 3))
        self.skipped = 0  # differences gated out

    def _index(self, source: str) -> int:
        if source not in self.sources:
            self.sources.append(source)
            s2 = self.config.sigma_for(source) ** 2
            n = len(self.b)
            self.b = np.append(self.b, np.zeros(3))
            P = np.zeros((n + 3, n + 3))
            P[:n, :n] = self.P
            P[n:, n:] = np.eye(3) * s2
            self.P = P
            self._partners[source] = set()
        return self.sources.index(source)

    def observability(self, source: str) -> str:
        """``"reference"``, ``"observable"``, ``"relative"`` or ``"unobservable"`` (module docstring)."""
        if source in self.sources and self.config.sigma_for(source) == 0.0:
            return "reference"
        if not self._partners.get(source):
            return "unobservable"
        seen, todo = {source}, [source]
        while todo:  # the sensors linked to this one through co-measurements
            for p in self._partners[todo.pop()]:
                if p not in seen:
                    seen.add(p)
                    todo.append(p)
        return "observable" if any(self.config.sigma_for(s) == 0.0 for s in seen) else "relative"

    def _applied(self, source: str) -> bool:
        # An unobservable bias stays at its prior 0: subtracting nothing, adding its prior
        # covariance would only hide a bias the data cannot see.
        return self.observability(source) not in ("unobservable", "reference")

    def correct(self, measurements: list[Measurement]) -> tuple[list[Measurement], np.ndarray | None]:
        """Measurements with their estimated bias removed, and the (3 m, 3 m) covariance of the corrections.

        The covariance is ``None`` when nothing is corrected (no source with a bias to apply).
        A sample with a course-carrying measurement is returned unchanged: its stacked
        rows are not three per measurement (a cooperative object's own report needs no
        registration).
        """
        if any(m.heading_rad is not None for m in measurements):
            return list(measurements), None
        idx = [self.sources.index(m.source) if m.source in self.sources and self._applied(m.source) else -1
               for m in measurements]
        if all(i < 0 for i in idx):
            return list(measurements), None
        out = []
        R = np.zeros((3 * len(measurements), 3 * len(measurements)))
        for a, (m, i) in enumerate(zip(measurements, idx)):
            if i < 0:
                out.append(m)
                continue
            out.append(Measurement(m.t_s, m.position_m - self.b[3 * i:3 * i + 3], m.cov_m2, m.source))
            for c, j in enumerate(idx):
                if j >= 0:
                    R[3 * a:3 * a + 3, 3 * c:3 * c + 3] = self.P[3 * i:3 * i + 3, 3 * j:3 * j + 3]
        return out, R

    def update(self, measurements: list[Measurement]) -> int:
        """Update with one sample's accepted measurements of one object; returns the differences used.

        Several measurements of one source in a sample are fused first (they share its bias).
        """
        by: dict[str, list[Measurement]] = {}
        for m in measurements:
            by.setdefault(m.source, []).append(m)
        if len(by) < 2:
            for s in by:
                self._index(s)
            return 0
        fused = []
        for s, ms in by.items():
            info = sum(np.linalg.inv(m.cov_m2) for m in ms)
            cov = np.linalg.inv(info)
            fused.append((self._index(s), s, cov @ sum(np.linalg.solve(m.cov_m2, m.position_m) for m in ms), cov))
        i1, s1, z1, R1 = fused[0]
        rows = []
        for i, s, z, R in fused[1:]:
            # d = z_i - z_1 = b_i - b_1 + nu_i - nu_1, gated alone first (an outlier of either sensor)
            H = np.zeros((3, len(self.b)))
            H[:, 3 * i:3 * i + 3] = np.eye(3)
            H[:, 3 * i1:3 * i1 + 3] -= np.eye(3)
            d = z - z1 - H @ self.b
            S = H @ self.P @ H.T + R + R1
            if float(d @ np.linalg.solve(S, d)) > self._gate:
                self.skipped += 1
                continue
            rows.append((s, H, d, R))
        if not rows:
            return 0
        # the joint update of the kept differences: they share nu_1, so their noise covariance
        # is blockdiag(R_i) + R_1 in every block
        H = np.vstack([r[1] for r in rows])
        d = np.concatenate([r[2] for r in rows])
        Rd = np.kron(np.ones((len(rows), len(rows))), R1)
        for a_, r in enumerate(rows):
            Rd[3 * a_:3 * a_ + 3, 3 * a_:3 * a_ + 3] += r[3]
        S = H @ self.P @ H.T + Rd
        K = np.linalg.solve(S, H @ self.P).T
        self.b = self.b + K @ d
        IKH = np.eye(len(self.b)) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ Rd @ K.T  # Joseph form: P stays positive semi-definite
        self.P = 0.5 * (self.P + self.P.T)
        for s, *_ in rows:
            self._partners[s].add(s1)
            self._partners[s1].add(s)
        return len(rows)

    def state(self) -> BiasState:
        """The current estimates, sigmas and observability of every source seen."""
        bias, sig, obs = {}, {}, {}
        for i, s in enumerate(self.sources):
            o = self.observability(s)
            applied = o not in ("unobservable", "reference")
            bias[s] = self.b[3 * i:3 * i + 3].copy() if applied else np.zeros(3)
            sig[s] = np.sqrt(np.maximum(np.diag(self.P)[3 * i:3 * i + 3], 0.0))
            obs[s] = o
        return BiasState(bias, sig, obs)
