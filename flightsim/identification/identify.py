"""Choose, per channel, the order and delay of G(z) by validation fit, and build the model.

For every channel and every candidate (``1..max_order`` poles, ``0..max_delay``
extra samples of delay) an output-error model is fitted on the estimation records
(:func:`flightsim.identification.oe.fit_oe`) and simulated over validation records it
never saw. The chosen candidate is the simplest one (fewest parameters, then the
better validation fit) whose validation fit is within :data:`TOLERANCE_PCT` points
of the best: a higher order that wins by less than that is fitting noise.

Without validation files, the last :data:`HOLDOUT` of each estimation record is held
out: the model is fitted on the rest, simulated over the whole record (so its state
at the split comes from the model, not the data) and scored on the held-out part.

A chosen channel must be plausible for a setpoint-tracking loop
(:func:`flightsim.identification.model.implausibility`: DC gain within
:data:`~flightsim.identification.model.DC_GAIN_RANGE`, validation fit at least
:data:`~flightsim.identification.model.MIN_FIT_VALIDATION_PCT` %); otherwise identification
fails, unless ``force``, which keeps the channel and records why in ``provenance.forced`` (the
model file then loads, and says so).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import control
import numpy as np

from flightsim.errors import InputError
from flightsim.identification import oe
from flightsim.identification.data import CHANNELS, INPUT_NAMES, Record
from flightsim.identification.model import ChannelModel, ObjectModel, assemble, implausibility

TOLERANCE_PCT = 0.1
HOLDOUT = 0.3
#: A channel whose setpoint never moves by more than this (its unit) carries no information.
MIN_EXCITATION = 1e-4


#: Longest TCU period [s] a model is identified at (the scenario's ``ts_s`` bound).
MAX_TS_S = 60.0


def check_ts_s(ts_s: float, source: str = "flightsim identify", field: str = "--ts-s") -> float:
    """``ts_s`` as a float if it is a finite period in ``(0, MAX_TS_S]`` [s]; else :class:`InputError`.

    Zero is an error, not "the default": a model at a period of 0 s does not exist.
    """
    if isinstance(ts_s, bool) or not isinstance(ts_s, (int, float)):
        raise InputError(source, field, f"expected a number of seconds, got {ts_s!r}")
    if not (math.isfinite(ts_s) and 0.0 < ts_s <= MAX_TS_S):
        raise InputError(source, field, f"the TCU period must be > 0 and <= {MAX_TS_S:g} s, got {ts_s:g}")
    return float(ts_s)


@dataclass(frozen=True, slots=True)
class Candidate:
    """One fitted structure and its fits [%]."""

    order: int
    delay: int
    fit_estimation_pct: float
    fit_validation_pct: float
    max_pole_abs: float
    fit: oe.SisoFit

    @property
    def stable(self) -> bool:
        return self.max_pole_abs < 1.0 - oe.MARGIN


@dataclass(frozen=True, slots=True)
class ChannelResult:
    name: str
    chosen: Candidate
    candidates: tuple[Candidate, ...]


@dataclass(frozen=True, slots=True)
class Segment:
    """A record simulated whole and scored from sample ``start`` on."""

    record: Record
    start: int = 0


def _check(estimation: list[Record], validation: list[Segment], max_order: int, max_delay: int) -> None:
    names = ", ".join(r.source for r in estimation)
    n_est = sum(r.n for r in estimation)
    need = oe.min_samples(max_order, max_delay)
    if n_est < need:
        raise InputError(names, None, f"too short for order {max_order} with delay {max_delay}: "
                         f"{n_est} samples at ts_s = {estimation[0].ts_s:g} s, needs at least {need}")
    for c, cname in enumerate(CHANNELS):
        ptp = max(float(np.ptp(r.u[:, c])) for r in estimation)
        if ptp < MIN_EXCITATION:
            raise InputError(names, INPUT_NAMES[c], f"no excitation: the {cname} setpoint never changes in the "
                             "estimation data")
        ptp_v = max(float(np.ptp(s.record.u[s.start:, c])) if s.record.n > s.start else 0.0 for s in validation)
        if ptp_v < MIN_EXCITATION:
            raise InputError(", ".join(sorted({s.record.source for s in validation})), INPUT_NAMES[c],
                             f"no excitation: the {cname} setpoint never changes in the validation data")


def _fit_channel(c: int, estimation: list[Record], validation: list[Segment], max_order: int,
                 max_delay: int) -> ChannelResult:
    us = [r.u[:, c] for r in estimation]
    ys = [r.y[:, c] for r in estimation]
    cands = []
    for order in range(1, max_order + 1):
        for delay in range(max_delay + 1):
            f = oe.fit_oe(us, ys, order, delay)
            fe = oe.fit_percent(ys, [f.simulate(u) for u in us])
            yv = [s.record.y[s.start:, c] for s in validation]
            sv = [f.simulate(s.record.u[:, c])[s.start:] for s in validation]
            fv = oe.fit_percent(yv, sv)
            cands.append(Candidate(order, delay, fe, fv, float(np.max(np.abs(f.poles))), f))
    stable = [k for k in cands if k.stable and np.isfinite(k.fit_validation_pct)]
    if not stable:
        worst = max(cands, key=lambda k: k.fit_validation_pct)
        raise InputError(", ".join(r.source for r in estimation), INPUT_NAMES[c],
                         f"no stable model: every candidate has a pole on or outside the unit circle (best has "
                         f"|pole| = {worst.max_pole_abs:.4f}); the {CHANNELS[c]} loop looks unstable or integrating")
    best = max(k.fit_validation_pct for k in stable)
    near = [k for k in stable if k.fit_validation_pct >= best - TOLERANCE_PCT]
    chosen = min(near, key=lambda k: (k.fit.n_params, -k.fit_validation_pct))
    return ChannelResult(CHANNELS[c], chosen, tuple(cands))


def _date_utc() -> str:
    # SOURCE_DATE_EPOCH (the reproducible-builds convention) pins the date, so that a
    # regenerated model file can be byte-identical to the shipped one.
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    now = (_dt.datetime.fromtimestamp(int(epoch), _dt.UTC) if epoch else _dt.datetime.now(_dt.UTC))
    return now.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def _version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "unknown"


def identify(estimation: list[Record], validation: list[Record] | None = None, *, name: str,
             airframe: str = "", description: str = "", max_order: int = 3, max_delay: int = 2,
             provenance: dict | None = None, relative_to: str | Path | None = None, force: bool = False
             ) -> tuple[ObjectModel, list[ChannelResult]]:
    """Identify the three channels of G(z) from step-test records.

    Parameters
    ----------
    estimation : list of Record
        Records the parameters are fitted on (same ``ts_s``).
    validation : list of Record, optional
        Records used only to score and choose the structure. If absent, the last
        :data:`HOLDOUT` of each estimation record is held out.
    name, airframe, description : str
        Written into the model.
    max_order, max_delay : int
        Candidate structures: 1..max_order poles, 0..max_delay extra samples of delay.
    provenance : dict, optional
        Extra provenance (the plan) merged into the model's.
    relative_to : path, optional
        Directory that data paths in the provenance are written relative to.
    force : bool
        Keep a channel whose DC gain or validation fit is implausible
        (:func:`~flightsim.identification.model.implausibility`), recording why in
        ``provenance.forced``; without it, such a channel is an :class:`InputError`.

    Returns
    -------
    model : ObjectModel
    results : list of ChannelResult
        Every candidate of every channel, for reports and plots.
    """
    if not estimation:
        raise InputError("identify", "data", "no estimation data")
    if not 1 <= max_order <= 3 or not 0 <= max_delay <= 2:
        raise InputError("identify", "max_order", "orders 1 to 3 and delays 0 to 2 are supported")
    ts = check_ts_s(estimation[0].ts_s, estimation[0].source, "ts_s")
    for r in list(estimation) + list(validation or []):
        if abs(r.ts_s - ts) > 1e-12:
            raise InputError(r.source, "ts_s", f"sampled at {r.ts_s:g} s, the others at {ts:g} s")
    if validation:
        est, val = list(estimation), [Segment(r) for r in validation]
    else:
        est, val = [], []
        for r in estimation:
            cut = round(r.n * (1.0 - HOLDOUT))
            est.append(Record(r.source, r.sha256, r.ts_s, r.t_s[:cut], r.u[:cut], r.y[:cut], r.off_grid_changes))
            val.append(Segment(r, cut))
    _check(est, val, max_order, max_delay)
    results = [_fit_channel(c, est, val, max_order, max_delay) for c in range(3)]

    channels = []
    for c, res in enumerate(results):
        f = res.chosen.fit
        # G(z) = z^-d (b_1 z^(n-1) + ... + b_n) / (z^n + a_1 z^(n-1) + ... + a_n)
        tf = control.tf(f.b, f.a, dt=ts)
        ch = ChannelModel(res.name, tf, f.delay)
        # Report fits from python-control's own simulation of the final object.
        fe = oe.fit_percent([r.y[:, c] for r in est], [ch.simulate(r.u[:, c]) for r in est])
        fv = oe.fit_percent([s.record.y[s.start:, c] for s in val],
                            [ch.simulate(s.record.u[:, c])[s.start:] for s in val])
        channels.append(ChannelModel(res.name, tf, f.delay, fe, fv))
    forced = {}
    for ch in channels:
        why = implausibility(ch)
        if why is None:
            continue
        if not force:
            raise InputError(", ".join(r.source for r in estimation), ch.input_name,
                             f"the {ch.name} channel is implausible: {why} (force it with --force)")
        forced[ch.name] = why

    def rel(p: str) -> str:
        if relative_to is None:
            return Path(p).as_posix()
        return Path(os.path.relpath(Path(p).resolve(), Path(relative_to).resolve())).as_posix()

    prov = dict(provenance or {})
    prov["data"] = [{"file": rel(r.source), "sha256": r.sha256, "role": "estimation"} for r in estimation]
    if validation:
        prov["data"] += [{"file": rel(r.source), "sha256": r.sha256, "role": "validation"} for r in validation]
    else:
        prov["validation"] = f"last {HOLDOUT:.0%} of each estimation record held out"
    if forced:
        prov["forced"] = forced
    prov["off_grid_setpoint_changes"] = sum(r.off_grid_changes for r in list(estimation) + list(validation or []))
    prov["method"] = (f"output-error fit per channel, orders 1-{max_order}, delays 0-{max_delay}, chosen by "
                      f"validation fit (simplest within {TOLERANCE_PCT} points of the best)")
    prov["versions"] = {p: _version(p) for p in ("flightsim", "jsbsim", "control", "numpy", "scipy")}
    prov["created_utc"] = _date_utc()
    selection = {
        res.name: [{"order": k.order, "delay_samples": k.delay, "fit_estimation_pct": round(k.fit_estimation_pct, 3),
                    "fit_validation_pct": round(k.fit_validation_pct, 3), "max_pole_abs": round(k.max_pole_abs, 6),
                    "chosen": k is res.chosen} for k in res.candidates]
        for res in results
    }
    meta = {"airframe": airframe or name, "description": description, "selection": selection, "provenance": prov}
    if not description:
        meta.pop("description")
    return assemble(name, ts, channels, "", meta), results
