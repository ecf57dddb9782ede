"""Mission scenario files (TOML), validated on load. The format is documented in ``scenarios/README.md``.

Every error names the file and the dotted field: unknown keys, missing fields, NaN or
infinite numbers, negative radii, duplicate ids, model files that are missing or
invalid, setpoints outside an airframe's envelope.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsim.errors import InputError
from flightsim.estimation.noise import NoiseConfig, noise_from_table
from flightsim.flight import aircraft as aircraft_mod
from flightsim.flight.autopilot import Setpoints, load_gains
from flightsim.geometry.ellipsoid import Ellipsoid
from flightsim.identification.model import load_model
from flightsim.io.fields import Table, parse_toml, read_text
from flightsim.resources import find_file

#: Geodetic origin of the NED frame for exports: Universite Laval, Quebec City (where the paper was
#: written), latitude and longitude [deg], altitude above the WGS-84 ellipsoid [m].
DEFAULT_ORIGIN = (46.7817, -71.2747, 0.0)
JSBSIM_PREFIX = "jsbsim:"


@dataclass(frozen=True, slots=True)
class SetpointChange:
    t_s: float
    speed_mps: float
    heading_rad: float
    z_m: float


@dataclass(frozen=True, slots=True)
class ObjectSpec:
    """A target or an obstacle."""

    id: str
    kind: str  # "target" or "obstacle"
    model: Path  # the database model the estimators assume
    truth: str  # a model file path, or "jsbsim:AIRCRAFT"
    position_m: np.ndarray
    shape: Ellipsoid
    schedule: tuple[SetpointChange, ...]
    noise: NoiseConfig | None = None


@dataclass(frozen=True, slots=True)
class UAVSpec:
    id: str
    aircraft: str
    model: Path
    position_m: np.ndarray
    heading_rad: float
    speed_mps: float
    safety: Ellipsoid
    sensor: Ellipsoid
    comm: Ellipsoid
    speed_range_mps: tuple[float, float]
    z_range_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class PlannerSpec:
    """Overrides of :class:`~flightsim.planning.tcu.TCUConfig` (None keeps its default)."""

    h_c: int | None = None
    h_p: int | None = None
    lam: tuple[float, float, float] | None = None
    k1: float | None = None
    k2: float | None = None
    dr_max: tuple[float, float, float] | None = None
    speed_range_mps: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class Scenario:
    source: str
    text: str
    name: str
    seed: int
    duration_s: float
    ts_s: float
    fdm_rate_hz: float
    log_dt_s: float
    cooperation: bool
    sigma_m: np.ndarray
    planner: PlannerSpec
    uavs: tuple[UAVSpec, ...]
    targets: tuple[ObjectSpec, ...]
    obstacles: tuple[ObjectSpec, ...]
    origin: tuple[float, float, float] = DEFAULT_ORIGIN


def _resolve(t: Table, key: str, base: Path) -> Path:
    raw = t.string(key, required=True)
    found = find_file(raw, base)
    if found is None:
        raise t.error(key, f"file not found: {raw} (looked as given, beside the scenario and in the packaged data)")
    return found


def _vec3(t: Table, key: str, *, positive: bool = False, default=None) -> np.ndarray:
    if default is not None and not t.has(key):
        return np.asarray(default, dtype=float)
    v = t.numbers(key)
    if len(v) != 3:
        raise t.error(key, f"expected 3 numbers, got {len(v)}")
    if positive and min(v) <= 0.0:
        raise t.error(key, f"radii must be > 0, got {v}")
    return np.asarray(v, dtype=float)


def _check_model(t: Table, key: str, path: Path, ts_s: float) -> None:
    try:
        load_model(path, ts_s=ts_s)
    except InputError as exc:
        raise t.error(key, f"invalid model file: {exc}") from None


def _object(t: Table, kind: str, base: Path, ts_s: float) -> ObjectSpec:
    oid = t.string("id", required=True)
    model = _resolve(t, "model", base)
    _check_model(t, "model", model, ts_s)
    truth_raw = t.string("truth", str(model))
    envelope = None
    if truth_raw.startswith(JSBSIM_PREFIX):
        name = truth_raw[len(JSBSIM_PREFIX):]
        try:
            envelope = load_gains(aircraft_mod.resolve(name).gains_path).envelope
        except InputError as exc:
            raise t.error("truth", str(exc)) from None
        truth = truth_raw
    else:
        tp = _resolve(t, "truth", base) if t.has("truth") else model
        try:
            m = load_model(tp, ts_s=ts_s)
        except InputError as exc:
            raise t.error("truth", f"invalid model file: {exc}") from None
        if any(ch.continuous is None for ch in m.channels):
            raise t.error("truth", "a truth model must be continuous-time (ts_s = 0) or jsbsim:AIRCRAFT")
        truth = str(tp)
    pos = _vec3(t, "position_m")
    shape = Ellipsoid(_vec3(t, "radii_m", positive=True),
                      np.radians(_vec3(t, "orientation_deg", default=[0.0, 0.0, 0.0])))
    sched = []
    for s in t.tables("setpoint", required=True):
        sched.append(SetpointChange(s.number("t_s", required=True, min=0.0), s.number("speed_mps", required=True, min=0.0),
                                    math.radians(s.number("heading_deg", required=True, min=-360.0, max=360.0)),
                                    s.number("z_m", required=True, max=0.0)))
        s.done()
    if not sched:
        raise t.error("setpoint", "needs at least one [[...setpoint]] (from t_s = 0)")
    if envelope is not None:  # an object flown by JSBSim must stay inside its autopilot's envelope
        for i, c in enumerate(sched):
            envelope.check(Setpoints(c.speed_mps, c.heading_rad, c.z_m), f"{t.source}: {t.name('setpoint')}[{i}]")
    if sched[0].t_s != 0.0:
        raise t.error("setpoint[0].t_s", "the first setpoint must be at t_s = 0")
    if any(b.t_s <= a.t_s for a, b in itertools.pairwise(sched)):
        raise t.error("setpoint", "setpoint times must increase")
    noise = noise_from_table(t.table("noise")) if t.has("noise") else None
    t.done()
    return ObjectSpec(oid, kind, model, truth, pos, shape, tuple(sched), noise)


def _uav(t: Table, base: Path, ts_s: float) -> UAVSpec:
    uid = t.string("id", required=True)
    name = t.string("aircraft", required=True)
    try:
        src = aircraft_mod.resolve(name)
    except InputError as exc:
        raise t.error("aircraft", str(exc)) from None
    env = load_gains(src.gains_path).envelope
    model = _resolve(t, "model", base)
    _check_model(t, "model", model, ts_s)
    m = load_model(model, ts_s=ts_s)
    if m.meta.get("declared_ts_s", 0.0) == 0.0:
        raise t.error("model", "a UAV's model must be identified (discrete) at the scenario's ts_s")
    pos = _vec3(t, "position_m")
    heading = math.radians(t.number("heading_deg", required=True, min=-360.0, max=360.0))
    speed = t.number("speed_mps", required=True, min=env.speed_min_mps, max=env.speed_max_mps)
    if not env.z_min_m <= pos[2] <= env.z_max_m:
        raise t.error("position_m", f"z = {pos[2]:g} m outside the airframe's [{env.z_min_m:g}, {env.z_max_m:g}] m")
    out = UAVSpec(uid, name, model, pos, heading, speed, Ellipsoid(_vec3(t, "safety_radii_m", positive=True)),
                  Ellipsoid(_vec3(t, "sensor_radii_m", positive=True)), Ellipsoid(_vec3(t, "comm_radii_m", positive=True)),
                  (env.speed_min_mps, env.speed_max_mps), (env.z_min_m, env.z_max_m))
    t.done()
    return out


def _planner(t: Table) -> PlannerSpec:
    def tri(key_s, key_h, key_z, conv_h=float):
        if not any(t.has(k) for k in (key_s, key_h, key_z)):
            return None
        return (t.number(key_s, required=True, min=0.0), conv_h(t.number(key_h, required=True, min=0.0)),
                t.number(key_z, required=True, min=0.0))

    spec = PlannerSpec(
        h_c=t.integer("h_c", required=True, min=1, max=20) if t.has("h_c") else None,
        h_p=t.integer("h_p", required=True, min=1, max=60) if t.has("h_p") else None,
        lam=tri("lambda_speed_per_mps2", "lambda_heading_per_rad2", "lambda_z_per_m2"),
        k1=t.number("k1", required=True, min=0.0) if t.has("k1") else None,
        k2=t.number("k2", required=True, min=0.0, min_exclusive=True) if t.has("k2") else None,
        dr_max=tri("dr_speed_mps", "dr_heading_deg", "dr_z_m", math.radians),
        speed_range_mps=((t.number("speed_min_mps", required=True, min=0.0), t.number("speed_max_mps", required=True,
                                                                                       min=0.0))
                         if t.has("speed_min_mps") or t.has("speed_max_mps") else None),
    )
    if spec.speed_range_mps is not None and spec.speed_range_mps[0] >= spec.speed_range_mps[1]:
        raise t.error("speed_max_mps", "must exceed speed_min_mps")
    if spec.h_c is not None and spec.h_p is not None and spec.h_c > spec.h_p:
        raise t.error("h_c", f"must be <= h_p ({spec.h_p})")
    t.done()
    return spec


def load_scenario(path: str | Path, text: str | None = None) -> Scenario:
    """Read and validate a scenario; nothing is flown.

    Parameters
    ----------
    path : str or Path
        The scenario file; with ``text``, the name it is known by (errors name it, and relative
        model paths are looked up beside it).
    text : str, optional
        The scenario's TOML, for a scenario that exists only in memory (a campaign's expansion).
    """
    src = str(path)
    if text is None:
        text = read_text(path)
    top = Table(parse_toml(text, src), src)
    base = Path(path).resolve().parent
    name = top.string("name", required=True)
    seed = top.integer("seed", required=True, min=0)
    duration_s = top.number("duration_s", required=True, min=0.0, min_exclusive=True, max=86400.0)
    ts_s = top.number("ts_s", 2.0, min=0.0, min_exclusive=True, max=60.0)
    fdm_rate_hz = top.number("fdm_rate_hz", 120.0, min=20.0, max=2000.0)
    log_dt_s = top.number("log_dt_s", 0.1, min=0.0, min_exclusive=True, max=ts_s)
    for key, val in (("ts_s", ts_s), ("log_dt_s", log_dt_s)):
        n = val * fdm_rate_hz
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise top.error(key, f"must be a whole number of FDM steps (1/{fdm_rate_hz:g} s)")
    if abs(ts_s / log_dt_s - round(ts_s / log_dt_s)) > 1e-6:
        raise top.error("log_dt_s", f"must divide ts_s ({ts_s:g} s)")
    cooperation = top.boolean("cooperation", True)
    org = top.table("origin", required=False)
    origin = (org.number("lat_deg", DEFAULT_ORIGIN[0], min=-90.0, max=90.0),
              org.number("lon_deg", DEFAULT_ORIGIN[1], min=-180.0, max=180.0),
              org.number("alt_m", DEFAULT_ORIGIN[2], min=-500.0, max=10000.0))
    org.done()
    meas = top.table("measurement", required=False)
    sigma = _vec3(meas, "sigma_m", positive=True, default=[5.0, 5.0, 5.0])
    meas.done()
    planner = _planner(top.table("planner", required=False))
    uavs = tuple(_uav(t, base, ts_s) for t in top.tables("uav", required=True))
    if planner.speed_range_mps is not None:
        for i, u in enumerate(uavs):
            lo, hi = u.speed_range_mps
            if planner.speed_range_mps[0] < lo or planner.speed_range_mps[1] > hi:
                raise InputError(src, "planner.speed_max_mps", f"[{planner.speed_range_mps[0]:g}, "
                                 f"{planner.speed_range_mps[1]:g}] m/s is outside uav[{i}]'s envelope [{lo:g}, {hi:g}]")
    if not uavs:
        raise top.error("uav", "needs at least one [[uav]]")
    targets = tuple(_object(t, "target", base, ts_s) for t in top.tables("target", required=True))
    if len(targets) != 1:
        raise top.error("target", f"needs exactly one [[target]], got {len(targets)}")
    obstacles = tuple(_object(t, "obstacle", base, ts_s) for t in top.tables("obstacle"))
    top.done()
    seen: set[str] = set()
    for group, items in (("uav", uavs), ("target", targets), ("obstacle", obstacles)):
        for i, it in enumerate(items):
            if it.id in seen:
                raise InputError(src, f"{group}[{i}].id", f"duplicate id {it.id!r}")
            seen.add(it.id)
    return Scenario(src, text, name, seed, duration_s, ts_s, fdm_rate_hz, log_dt_s, cooperation,
                    sigma, planner, uavs, targets, obstacles, origin)
