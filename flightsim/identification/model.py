"""Object models: the closed-loop G(z) of paper Fig. 1, as files and python-control objects.

A model file (JSON) describes one class of object (an airframe under its autopilot,
a target, an obstacle) by three SISO channels, setpoint to output::

    speed     r_speed_mps   -> speed_mps     (horizontal speed)
    heading   r_heading_rad -> heading_rad   (course, unwrapped)
    altitude  r_z_m         -> z_m           (NED z, down)

Each channel is ``G_i(z) = z^-d_i num_i(z) / den_i(z)`` at ``ts_s`` (``num``, ``den``
in descending powers of ``z``, as :func:`control.tf` takes them), strictly proper so
that the realization has no feed-through (paper eqs. 9-10). A file with ``ts_s = 0``
holds continuous-time channels ``num(s)/den(s)`` with an optional ``delay_s``; they
are discretized with a zero-order hold (the setpoints are held over each TCU period)
when loaded at a TCU period.

A file may declare the object's ``envelope`` (``speed_min_mps``, ``speed_max_mps``, ``z_min_m``,
``z_max_m``: the setpoints the class can follow, as an airframe's autopilot declares its own);
a declared target or obstacle model without one gets :data:`DEFAULT_ENVELOPE`. Every channel
must be plausible for a setpoint-tracking closed loop (:func:`implausibility`): a DC gain near 1
and, for an identified channel, a validation fit of at least :data:`MIN_FIT_VALIDATION_PCT`,
unless its provenance records that it was identified with ``force`` (``provenance.forced``).

The diagonal 3x3 ``G`` is assembled with :func:`control.append` from each channel's
:func:`control.ss` realization, giving ``(A_G, B_G, C_G)`` of eqs. (9)-(10).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control
import numpy as np

from flightsim.errors import InputError
from flightsim.identification.data import CHANNELS, INPUT_NAMES, OUTPUT_NAMES
from flightsim.io.fields import Table, load_json

FORMAT = "flightsim-model"
VERSION = 1
MAX_DELAY = 10
#: Every channel is a setpoint-tracking closed loop (an autopilot with integral action, or an object's own
#: pilot): in steady state it holds its setpoint, so its DC gain is 1. The shipped models are within 0.2 %
#: of it; 20 % off means the loop does not hold its setpoints (or the data was not a step test of it), and
#: the planner, which steers through the setpoints, would be steering a different vehicle.
DC_GAIN_RANGE = (0.8, 1.2)
#: An identified channel's fit on validation data it never saw [%] (100 (1 - |y - y_model| / |y - mean y|)):
#: the shipped models reach 92-97 %; pure noise gives about 0 %. Below 50 % the model explains less than half
#: of the output's variation about its mean, and the EKF's and the planner's predictions are mostly wrong.
MIN_FIT_VALIDATION_PCT = 50.0


@dataclass(frozen=True, slots=True)
class ModelEnvelope:
    """Setpoints an object class can follow: horizontal speed [m/s] and NED z [m] (negative up)."""

    speed_min_mps: float
    speed_max_mps: float
    z_min_m: float
    z_max_m: float

    def problem(self, speed_mps: float, z_m: float) -> tuple[str, str] | None:
        """``(field, problem)`` for a setpoint outside the envelope, else None."""
        if not self.speed_min_mps <= speed_mps <= self.speed_max_mps:
            return "speed_mps", (f"{speed_mps:g} m/s outside the envelope [{self.speed_min_mps:g}, "
                                 f"{self.speed_max_mps:g}] m/s")
        if not self.z_min_m <= z_m <= self.z_max_m:
            return "z_m", f"{z_m:g} m outside the envelope [{self.z_min_m:g}, {self.z_max_m:g}] m"
        return None


#: Envelope of a model file that declares none (a declared target or obstacle): standing still to 100 m/s
#: (360 km/h, beyond every airframe flown here: the linear closed loops and the EKF's first-order motion
#: equation, eq. 12, are for objects of the paper's speeds, 6-17 m/s), from the ground up to 20 km.
DEFAULT_ENVELOPE = ModelEnvelope(0.0, 100.0, -20000.0, 0.0)


@dataclass(frozen=True, slots=True)
class ChannelModel:
    """One SISO channel.

    Attributes
    ----------
    name : str
        ``speed``, ``heading`` or ``altitude``.
    tf : control.TransferFunction
        The delay-free part, discrete (``dt = ts_s``).
    delay : int
        Extra input delay [samples].
    fit_estimation_pct, fit_validation_pct : float or None
        Fits on the estimation and validation data (None for a declared model).
    continuous : control.TransferFunction or None
        The declared continuous-time model this channel was discretized from.
    """

    name: str
    tf: control.TransferFunction
    delay: int
    fit_estimation_pct: float | None = None
    fit_validation_pct: float | None = None
    continuous: control.TransferFunction | None = None

    @property
    def input_name(self) -> str:
        return INPUT_NAMES[CHANNELS.index(self.name)]

    @property
    def output_name(self) -> str:
        return OUTPUT_NAMES[CHANNELS.index(self.name)]

    @property
    def order(self) -> int:
        return len(self.den) - 1

    @property
    def num(self) -> np.ndarray:
        return np.asarray(self.tf.num[0][0], dtype=float)

    @property
    def den(self) -> np.ndarray:
        return np.asarray(self.tf.den[0][0], dtype=float)

    @property
    def tf_delayed(self) -> control.TransferFunction:
        """``z^-delay tf``: the whole channel."""
        if self.delay == 0:
            return self.tf
        return self.tf * control.tf([1.0], [1.0] + [0.0] * self.delay, dt=self.tf.dt)

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``G(1)`` (finite: the channel is stable, no pole at ``z = 1``)."""
        return float(np.polyval(self.num, 1.0) / np.polyval(self.den, 1.0))

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Response to ``u`` (shape (N,)) from the steady state of ``u[0]``, by :func:`control.forced_response`."""
        sys = control.ss(self.tf_delayed)
        A, B = np.asarray(sys.A), np.asarray(sys.B)
        x0 = np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 0] * u[0])
        t = np.arange(len(u)) * float(self.tf.dt)
        return np.asarray(control.forced_response(sys, t, u, X0=x0).outputs, dtype=float).reshape(-1)

    @property
    def poles(self) -> np.ndarray:
        return self.tf.poles()


@dataclass(frozen=True, slots=True)
class ObjectModel:
    """The closed-loop model of one object class at the TCU period.

    Attributes
    ----------
    name : str
    ts_s : float
        Sample period of ``G`` [s].
    channels : tuple of ChannelModel
        Speed, heading, altitude, in that order.
    G : control.StateSpace
        Diagonal 3x3 realization; inputs ``INPUT_NAMES``, outputs ``OUTPUT_NAMES``.
    source : str
        File it was loaded from ("" if built in memory).
    meta : dict
        The rest of the file (airframe, description, provenance, candidate table).
    envelope : ModelEnvelope or None
        The setpoints the class can follow, if the file declares them.
    """

    name: str
    ts_s: float
    channels: tuple[ChannelModel, ChannelModel, ChannelModel]
    G: control.StateSpace
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    envelope: ModelEnvelope | None = None

    @property
    def A_G(self) -> np.ndarray:
        """State matrix, shape (n_G, n_G)."""
        return np.asarray(self.G.A)

    @property
    def B_G(self) -> np.ndarray:
        """Input matrix, shape (n_G, 3)."""
        return np.asarray(self.G.B)

    @property
    def C_G(self) -> np.ndarray:
        """Output matrix, shape (3, n_G)."""
        return np.asarray(self.G.C)

    @property
    def n_states(self) -> int:
        return self.A_G.shape[0]

    def steady_state(self, r: np.ndarray) -> np.ndarray:
        """Internal state ``x_G`` held by constant setpoints ``r`` (shape (3,)), shape (n_G,)."""
        n = self.n_states
        return np.linalg.solve(np.eye(n) - self.A_G, self.B_G @ np.asarray(r, dtype=float))

    def channel(self, name: str) -> ChannelModel:
        return self.channels[CHANNELS.index(name)]


def implausibility(ch: ChannelModel) -> str | None:
    """Why ``ch`` is not a plausible setpoint-tracking loop (DC gain, validation fit), or None."""
    lo, hi = DC_GAIN_RANGE
    g = ch.dc_gain
    if not lo <= g <= hi:
        return f"DC gain {g:.4g} outside [{lo:g}, {hi:g}]: the loop does not hold its setpoint"
    fv = ch.fit_validation_pct
    if fv is not None and not fv >= MIN_FIT_VALIDATION_PCT:
        return f"validation fit {fv:.3g} % below {MIN_FIT_VALIDATION_PCT:g} %: the model does not explain the data"
    return None


def _numerics_error(source: str, field: str, exc: Exception) -> InputError:
    return InputError(source, field, f"cannot be realized numerically ({type(exc).__name__}: {exc}); are the "
                      "coefficients scaled sensibly?")


#: What python-control and numpy raise on a polynomial they cannot handle (overflowing coefficients).
_NUMERIC_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError, TypeError)


def assemble(name: str, ts_s: float, channels: list[ChannelModel], source: str = "",
             meta: dict[str, Any] | None = None, envelope: ModelEnvelope | None = None) -> ObjectModel:
    """Realize each channel and append them into the diagonal ``G`` (python-control)."""
    try:
        parts = [control.ss(ch.tf_delayed) for ch in channels]
        G = control.append(*parts, inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES), name=name)
    except _NUMERIC_ERRORS as exc:
        raise _numerics_error(source or name, "channels", exc) from None
    if not all(np.all(np.isfinite(np.asarray(m))) for m in (G.A, G.B, G.C, G.D)):
        raise InputError(source or name, "channels", "the realization of G is not finite: badly scaled coefficients")
    if np.any(np.asarray(G.D) != 0.0):
        raise InputError(source or name, "channels", "a channel has feed-through; G must be strictly proper")
    return ObjectModel(name, float(ts_s), tuple(channels), G, source, dict(meta or {}), envelope)


def _poly(t: Table, key: str) -> np.ndarray:
    p = np.trim_zeros(np.asarray(t.numbers(key), dtype=float), "f")
    if p.size == 0:
        raise t.error(key, "all coefficients are zero")
    return p


def _channel_from_table(t: Table, name: str, ts_s: float, tcu_ts_s: float | None) -> ChannelModel:
    inp = t.string("input", required=True)
    out = t.string("output", required=True)
    ci = CHANNELS.index(name)
    if inp != INPUT_NAMES[ci] or out != OUTPUT_NAMES[ci]:
        raise t.error("input", f"channel {name} maps {INPUT_NAMES[ci]} -> {OUTPUT_NAMES[ci]}, file says "
                      f"{inp} -> {out}")
    num, den = _poly(t, "num"), _poly(t, "den")
    if len(num) >= len(den):
        raise t.error("num", "the channel must be strictly proper (degree of num < degree of den)")
    # A fit is at most 100 %; it can be any negative number (a model worse than the output's mean).
    fe = t.number("fit_estimation_pct", math.nan, max=100.0) if t.has("fit_estimation_pct") else None
    fv = t.number("fit_validation_pct", math.nan, max=100.0) if t.has("fit_validation_pct") else None
    if ts_s > 0.0:
        delay = t.integer("delay_samples", 0, min=0, max=MAX_DELAY)
        try:
            tf = control.tf(num, den, dt=ts_s)
            poles = tf.poles()
        except _NUMERIC_ERRORS as exc:
            raise _numerics_error(t.source, t.name("den"), exc) from None
        if not np.all(np.isfinite(poles)):
            raise t.error("den", "the poles are not finite: badly scaled coefficients")
        if np.any(np.abs(poles) >= 1.0):
            raise t.error("den", f"unstable: pole(s) {np.round(poles[np.abs(poles) >= 1.0], 4)} on or outside "
                          "the unit circle")
        t.done()
        return ChannelModel(name, tf, delay, fe, fv)
    delay_s = t.number("delay_s", 0.0, min=0.0, max=600.0)
    t.done()
    try:
        ct = control.tf(num, den)
        poles = ct.poles()
    except _NUMERIC_ERRORS as exc:
        raise _numerics_error(t.source, t.name("den"), exc) from None
    if not np.all(np.isfinite(poles)):
        raise t.error("den", "the poles are not finite: badly scaled coefficients")
    if np.any(np.real(poles) >= 0.0):
        raise t.error("den", f"unstable: pole(s) {np.round(poles[np.real(poles) >= 0.0], 4)} in the closed "
                      "right half-plane")
    assert tcu_ts_s is not None
    delay = delay_s / tcu_ts_s
    if abs(delay - round(delay)) > 1e-6:
        raise t.error("delay_s", f"{delay_s:g} s is not a whole number of TCU periods ({tcu_ts_s:g} s)")
    try:
        tf = control.sample_system(ct, tcu_ts_s, method="zoh")
        tf = control.tf(tf.num[0][0], tf.den[0][0], dt=tcu_ts_s)
    except _NUMERIC_ERRORS as exc:
        raise _numerics_error(t.source, t.name("den"), exc) from None
    ch = ChannelModel(name, tf, round(delay), fe, fv, ct)
    if not (np.all(np.isfinite(ch.num)) and np.all(np.isfinite(ch.den)) and ch.den.size > ch.num.size
            and np.all(np.abs(ch.poles) < 1.0)):
        raise t.error("den", f"its discretization at {tcu_ts_s:g} s is not a finite, stable, strictly proper G(z): "
                      "badly scaled coefficients")
    return ch


def load_model(path: str | Path, ts_s: float | None = None) -> ObjectModel:
    """Load and validate a model file.

    Parameters
    ----------
    path : path
        Model file (JSON).
    ts_s : float, optional
        TCU period [s]. A continuous-time model is discretized at it (required then); a
        discrete model must have been identified at it.

    Raises
    ------
    InputError
        Naming the file and the field: wrong format, a missing or unknown field, a
        non-finite coefficient, a non-proper or unstable channel, a period mismatch.
    """
    src = str(path)
    top = Table(load_json(path), src)
    fmt = top.string("format", required=True)
    if fmt != FORMAT:
        raise top.error("format", f"expected {FORMAT!r}, got {fmt!r}")
    version = top.integer("version", required=True)
    if version != VERSION:
        raise top.error("version", f"this flightsim reads version {VERSION}, file has {version}")
    name = top.string("name", required=True)
    file_ts = top.number("ts_s", required=True, min=0.0, max=600.0)
    if file_ts == 0.0:
        if ts_s is None:
            raise top.error("ts_s", "a continuous-time model (ts_s = 0) needs the TCU period to be loaded at")
        tcu_ts = ts_s
    else:
        if ts_s is not None and abs(ts_s - file_ts) > 1e-9 * file_ts:
            raise top.error("ts_s", f"identified at {file_ts:g} s, asked for {ts_s:g} s: identify it at that "
                            "period")
        tcu_ts = file_ts
    if not tcu_ts > 0.0:
        raise top.error("ts_s", f"TCU period must be > 0, got {tcu_ts}")
    chans = top.table("channels")
    channels = [_channel_from_table(chans.table(c), c, file_ts, tcu_ts) for c in CHANNELS]
    chans.done()
    meta = {}
    for key in ("airframe", "description"):
        if top.has(key):
            meta[key] = top.string(key)
    for key in ("provenance", "selection"):
        value = top.mapping(key)
        if value is not None:
            meta[key] = value
    envelope = _envelope(top.table("envelope")) if top.has("envelope") else None
    top.done()
    forced = (meta.get("provenance") or {}).get("forced")
    forced = forced if isinstance(forced, dict) else {}
    for ch in channels:
        why = implausibility(ch)
        if why is not None and ch.name not in forced:
            fix = ("a declared loop must hold its setpoints: fix num/den" if ch.continuous is not None
                   else "re-identify it, or identify with force to keep it")
            raise InputError(src, f"channels.{ch.name}", f"{why} ({fix})")
    meta["declared_ts_s"] = file_ts
    return assemble(name, tcu_ts, channels, src, meta, envelope)


def _envelope(t: Table) -> ModelEnvelope:
    """An ``envelope`` table: speeds from 0 to 1000 m/s and z from -30 km to the ground, each range not empty."""
    env = ModelEnvelope(t.number("speed_min_mps", required=True, min=0.0, max=1000.0),
                        t.number("speed_max_mps", required=True, min=0.0, max=1000.0),
                        t.number("z_min_m", required=True, min=-30000.0, max=0.0),
                        t.number("z_max_m", required=True, min=-30000.0, max=0.0))
    if env.speed_max_mps < env.speed_min_mps:
        raise t.error("speed_max_mps", f"must be >= speed_min_mps ({env.speed_min_mps:g})")
    if env.z_max_m < env.z_min_m:
        raise t.error("z_max_m", f"must be >= z_min_m ({env.z_min_m:g})")
    t.done()
    return env


def _channel_json(ch: ChannelModel) -> dict[str, Any]:
    out: dict[str, Any] = {"input": ch.input_name, "output": ch.output_name}
    if ch.continuous is not None:
        out["num"] = [float(c) for c in ch.continuous.num[0][0]]
        out["den"] = [float(c) for c in ch.continuous.den[0][0]]
        out["delay_s"] = ch.delay * float(ch.tf.dt)
    else:
        out["num"] = [float(c) for c in ch.num]
        out["den"] = [float(c) for c in ch.den]
        out["delay_samples"] = ch.delay
    if ch.fit_estimation_pct is not None:
        out["fit_estimation_pct"] = round(ch.fit_estimation_pct, 3)
    if ch.fit_validation_pct is not None:
        out["fit_validation_pct"] = round(ch.fit_validation_pct, 3)
    return out


def model_json(model: ObjectModel) -> dict[str, Any]:
    """The file form of ``model`` (discrete at ``model.ts_s``)."""
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "name": model.name}
    for key in ("airframe", "description"):
        if key in model.meta:
            out[key] = model.meta[key]
    out["ts_s"] = model.ts_s
    out["channels"] = {ch.name: _channel_json(ch) for ch in model.channels}
    if model.envelope is not None:
        e = model.envelope
        out["envelope"] = {"speed_min_mps": e.speed_min_mps, "speed_max_mps": e.speed_max_mps, "z_min_m": e.z_min_m,
                           "z_max_m": e.z_max_m}
    for key in ("selection", "provenance"):
        if key in model.meta:
            out[key] = model.meta[key]
    return out


def save_model(model: ObjectModel, path: str | Path) -> None:
    """Write ``model`` as JSON (full float precision, so that loading gives the same objects)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(model_json(model), indent=2) + "\n")
