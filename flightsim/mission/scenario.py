"""Mission scenario files (TOML), validated on load. The format is documented in ``scenarios/README.md``.

Every error names the file and the dotted field: unknown keys, missing fields, NaN or
infinite numbers, duplicate ids, model files that are missing or invalid, setpoints outside
an airframe's or a model's envelope, and every number outside its physical range (the
constants below; their reasons are in ``scenarios/README.md``, "Ranges"). Objects whose
ellipsoids overlap at t = 0 are refused, naming both: a UAV's safety ellipsoid (turned with its
heading) against the target's and every obstacle's ellipsoid and against the other UAVs' safety
ellipsoids, and the obstacles against each other.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from flightsim.errors import InputError
from flightsim.estimation.bias import BiasConfig
from flightsim.estimation.noise import NoiseConfig, noise_from_table
from flightsim.estimation.track import ESTIMATORS, STARTS
from flightsim.flight import aircraft as aircraft_mod
from flightsim.flight.autopilot import Setpoints, load_gains
from flightsim.geometry.ellipsoid import Ellipsoid, intersects
from flightsim.identification.model import DEFAULT_ENVELOPE, ObjectModel, load_model
from flightsim.io.fields import Table, parse_toml, read_text, validate_origin
from flightsim.mission.comm import CommConfig
from flightsim.resources import find_file

#: Geodetic origin of the NED frame for exports: Universite Laval, Quebec City (where the paper was
#: written), latitude and longitude [deg], altitude above the WGS-84 ellipsoid [m].
DEFAULT_ORIGIN = (46.7817, -71.2747, 0.0)
JSBSIM_PREFIX = "jsbsim:"

# --- physical ranges (why: scenarios/README.md, "Ranges") ---------------------------------
#: Mission area: |x|, |y| of every position [m] from the NED origin.
MAX_HORIZONTAL_M = 200_000.0
#: Ceiling, as the most negative NED z [m] (20 km up); the ground is z = 0.
CEILING_Z_M = -20_000.0
#: Semi-axes [m] of each kind of ellipsoid: (smallest, largest).
RADII_RANGE_M = {"object": (0.1, 20_000.0), "safety": (0.1, 1_000.0), "sensor": (0.1, 100_000.0),
                 "comm": (0.1, 200_000.0)}
#: Largest ratio of an ellipsoid's longest to its shortest semi-axis.
MAX_AXIS_RATIO = 1000.0
#: Orientation (roll, pitch, yaw) and heading angles [deg]: one turn either way.
MAX_ANGLE_DEG = 360.0
#: Measurement standard deviation per axis [m].
SIGMA_RANGE_M = (1e-3, 1_000.0)
#: Largest seed: TOML integers are 64-bit signed.
MAX_SEED = 2**63 - 1
#: Planner weights and gains (eqs. 26-27): at most this (the defaults are 0.2-50).
MAX_WEIGHT = 1e6
#: Planner rate limits per sample (eq. 32): speed [m/s], heading [deg], z [m].
MAX_DR = (50.0, 180.0, 500.0)
#: Largest sensor bias per axis [m].
MAX_BIAS_M = 1_000.0
#: Largest link latency [TCU samples].
MAX_LATENCY_SAMPLES = 20
#: Mission-manager policies (scenarios/README.md, "[mission]").
POLICIES = ("visit-all", "assign")
#: Who avoids whom among linked UAVs (scenarios/README.md, "[mission]").
UAV_PRIORITIES = ("order", "mutual")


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
    bank_limit_rad: float = math.radians(30.0)  # the autopilot's bank limit
    sensor_bias_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # added to its measurements
    mismatch: object | None = None  # flightsim.flight.weather.Mismatch: the airframe flown against its model
    targets: tuple[str, ...] | None = None  # visit-all: the targets it must intercept (None: all)


@dataclass(frozen=True, slots=True)
class MissionSpec:
    """What the mission manager asks of the fleet (section 3)."""

    policy: str = "visit-all"  # every UAV intercepts every target; "assign": each target once, by any UAV
    order: tuple[str, ...] = ()  # visit-all: the order of the targets (empty: nearest predicted first)
    loiter_radius_m: float | None = None  # standoff circle after a UAV's work (None: from its bank limit)
    loiter_point_m: np.ndarray | None = None  # fixed loiter centre (None: the UAV's last target)
    avoid_uavs: bool = True  # linked UAVs exchange plans and avoid each other (eq. 27)
    uav_priority: str = "order"  # "order": a UAV avoids the plans of those listed before it; "mutual": all


@dataclass(frozen=True, slots=True)
class EstimationSpec:
    """Options of every track the TCUs start (:class:`~flightsim.estimation.track.Track`; None: its default)."""

    estimator: str | None = None
    start: str | None = None
    estimate_bias: bool = False
    reference_sensors: tuple[str, ...] = ()  # calibrated sensors (bias 0): the others' biases become absolute

    def track_options(self) -> dict:
        out: dict = {}
        if self.estimator is not None:
            out["estimator"] = self.estimator
        if self.start is not None:
            out["start"] = self.start
        if self.estimate_bias:
            out["bias"] = BiasConfig(source_sigma_m=tuple((u, 0.0) for u in self.reference_sensors))
        return out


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
    disturbance: str | None = None
    position_update: str | None = None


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
    mission: MissionSpec = field(default_factory=MissionSpec)
    comm: CommConfig = field(default_factory=CommConfig)
    weather: object | None = None  # flightsim.flight.weather.Weather; None: calm
    estimation: EstimationSpec = field(default_factory=EstimationSpec)


def _aircraft(t: Table, key: str, name: str) -> aircraft_mod.AircraftSource:
    """The aircraft ``name``; its errors, and the OS's (a name longer than a file name may be), name ``key``."""
    try:
        return aircraft_mod.resolve(name)
    except InputError as exc:
        raise t.error(key, str(exc)) from None
    except OSError as exc:  # found by the fuzzing: ENAMETOOLONG escapes Path.is_file
        raise t.error(key, f"not a usable aircraft name ({exc.strerror or exc})") from None


def _stamp(src: aircraft_mod.AircraftSource) -> tuple:
    out = []
    for p in (src.xml_path, src.gains_path):
        try:
            st = Path(p).stat()
            out.append((st.st_mtime_ns, st.st_size))
        except OSError:
            out.append(None)
    return tuple(out)


_AIRFRAMES: dict[tuple[str, str], tuple] = {}


def _airframe(t: Table, key: str, name: str) -> tuple[aircraft_mod.AircraftSource, object]:
    """The aircraft ``name`` and its autopilot's envelope, cached per name and aircraft search path while its
    XML and gains files are unchanged (resolving parses the XML: 5 ms a UAV, most of a scenario's load)."""
    ck = (name, os.environ.get(aircraft_mod.SEARCH_ENV, ""))
    hit = _AIRFRAMES.get(ck)
    if hit is not None and hit[2] == _stamp(hit[0]):
        return hit[0], hit[1]
    src = _aircraft(t, key, name)
    gains = load_gains(src.gains_path)
    if len(_AIRFRAMES) > 64:
        _AIRFRAMES.clear()
    _AIRFRAMES[ck] = (src, gains.envelope, _stamp(src), gains.bank_max_rad)
    return src, gains.envelope


def _resolve(t: Table, key: str, base: Path) -> Path:
    raw = t.string(key, required=True)
    try:
        found = find_file(raw, base)
    except (OSError, ValueError) as exc:  # a name too long for the file system, say
        raise t.error(key, f"not a usable path: {raw[:60]!r} ({getattr(exc, 'strerror', None) or exc})") from None
    if found is None:
        raise t.error(key, f"file not found: {raw} (looked as given, beside the scenario and in the packaged data)")
    return found


def _vec3(t: Table, key: str, *, positive: bool = False, default=None, lo: float | None = None,
          hi: float | None = None) -> np.ndarray:
    """Three finite numbers; > 0 if ``positive``; each within ``[lo, hi]`` if given."""
    if default is not None and not t.has(key):
        return np.asarray(default, dtype=float)
    v = t.numbers(key)
    if len(v) != 3:
        raise t.error(key, f"expected 3 numbers, got {len(v)}")
    if positive and min(v) <= 0.0:
        raise t.error(key, f"radii must be > 0, got {v}")
    for i, x in enumerate(v):
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise t.error(key, f"[{i}] = {x:g} outside [{lo:g}, {hi:g}]")
    return np.asarray(v, dtype=float)


def _position(t: Table, key: str = "position_m") -> np.ndarray:
    """A NED position inside the mission area, between the ceiling and the ground."""
    p = _vec3(t, key)
    if max(abs(p[0]), abs(p[1])) > MAX_HORIZONTAL_M:
        raise t.error(key, f"x, y = {p[0]:g}, {p[1]:g} m: outside the mission area (|x|, |y| <= "
                      f"{MAX_HORIZONTAL_M:g} m)")
    if p[2] > 0.0:
        raise t.error(key, f"z = {p[2]:g} m is underground (NED z is down: the ground is z = 0)")
    if p[2] < CEILING_Z_M:
        raise t.error(key, f"z = {p[2]:g} m is above the {-CEILING_Z_M:g} m ceiling")
    return p


def _radii(t: Table, key: str, kind: str) -> np.ndarray:
    """Semi-axes within :data:`RADII_RANGE_M` of ``kind`` and :data:`MAX_AXIS_RATIO` of each other."""
    lo, hi = RADII_RANGE_M[kind]
    q = _vec3(t, key, positive=True, lo=lo, hi=hi)
    if q.max() > MAX_AXIS_RATIO * q.min():
        raise t.error(key, f"axis ratio {q.max() / q.min():.4g} exceeds {MAX_AXIS_RATIO:g}")
    return q


@lru_cache(maxsize=64)
def _model_cached(path: str, mtime_ns: int, size: int, ts_s: float) -> ObjectModel | InputError:
    """A model file loaded (or its error) per file version: a scenario names the same files many times."""
    try:
        return load_model(path, ts_s=ts_s)
    except InputError as exc:
        return exc


def _model(path: Path, ts_s: float) -> ObjectModel:
    """:func:`load_model`, cached on the file's path, modification time and size."""
    try:
        st = path.stat()
    except OSError:
        return load_model(path, ts_s=ts_s)  # let the loader name the problem
    out = _model_cached(str(path), st.st_mtime_ns, st.st_size, ts_s)
    if isinstance(out, InputError):
        raise InputError(out.source, out.field, out.problem)
    return out


def _check_model(t: Table, key: str, path: Path, ts_s: float) -> ObjectModel:
    try:
        return _model(path, ts_s)
    except InputError as exc:
        raise t.error(key, f"invalid model file: {exc}") from None


def _object(t: Table, kind: str, base: Path, ts_s: float) -> ObjectSpec:
    oid = t.string("id", required=True)
    model = _resolve(t, "model", base)
    m_model = _check_model(t, "model", model, ts_s)
    truth_raw = t.string("truth", str(model))
    envelope = None
    # The speeds and altitudes the estimators' model and the truth model can follow.
    model_envelopes = [(f"model ({model.name})", m_model.envelope or DEFAULT_ENVELOPE)]
    if truth_raw.startswith(JSBSIM_PREFIX):
        name = truth_raw[len(JSBSIM_PREFIX):]
        envelope = _airframe(t, "truth", name)[1]
        truth = truth_raw
    else:
        tp = _resolve(t, "truth", base) if t.has("truth") else model
        m = _check_model(t, "truth", tp, ts_s)
        if any(ch.continuous is None for ch in m.channels):
            raise t.error("truth", "a truth model must be continuous-time (ts_s = 0) or jsbsim:AIRCRAFT")
        truth = str(tp)
        if tp != model:
            model_envelopes.append((f"truth ({tp.name})", m.envelope or DEFAULT_ENVELOPE))
    pos = _position(t)
    shape = Ellipsoid(_radii(t, "radii_m", "object"),
                      np.radians(_vec3(t, "orientation_deg", default=[0.0, 0.0, 0.0], lo=-MAX_ANGLE_DEG,
                                       hi=MAX_ANGLE_DEG)))
    sched = []
    for s in t.tables("setpoint", required=True):
        sched.append(SetpointChange(s.number("t_s", required=True, min=0.0, max=86400.0),
                                    s.number("speed_mps", required=True, min=0.0),
                                    math.radians(s.number("heading_deg", required=True, min=-MAX_ANGLE_DEG,
                                                          max=MAX_ANGLE_DEG)),
                                    s.number("z_m", required=True, min=CEILING_Z_M, max=0.0)))
        s.done()
    if not sched:
        raise t.error("setpoint", "needs at least one [[...setpoint]] (from t_s = 0)")
    if envelope is not None:  # an object flown by JSBSim must stay inside its autopilot's envelope
        for i, c in enumerate(sched):
            envelope.check(Setpoints(c.speed_mps, c.heading_rad, c.z_m), f"{t.source}: {t.name('setpoint')}[{i}]")
    for i, c in enumerate(sched):  # and every object inside its models' envelopes
        for which, env in model_envelopes:
            bad = env.problem(c.speed_mps, c.z_m)
            if bad is not None:
                raise t.error(f"setpoint[{i}].{bad[0]}", f"{bad[1]} of its {which}")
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
    src, env = _airframe(t, "aircraft", name)
    bank = _AIRFRAMES[(name, os.environ.get(aircraft_mod.SEARCH_ENV, ""))][3]
    model = _resolve(t, "model", base)
    m = _check_model(t, "model", model, ts_s)
    if m.meta.get("declared_ts_s", 0.0) == 0.0:
        raise t.error("model", "a UAV's model must be identified (discrete) at the scenario's ts_s")
    pos = _position(t)
    heading = math.radians(t.number("heading_deg", required=True, min=-MAX_ANGLE_DEG, max=MAX_ANGLE_DEG))
    speed = t.number("speed_mps", required=True, min=env.speed_min_mps, max=env.speed_max_mps)
    if not env.z_min_m <= pos[2] <= env.z_max_m:
        raise t.error("position_m", f"z = {pos[2]:g} m outside the airframe's [{env.z_min_m:g}, {env.z_max_m:g}] m")
    bias = _vec3(t, "sensor_bias_m", default=[0.0, 0.0, 0.0], lo=-MAX_BIAS_M, hi=MAX_BIAS_M)
    own_targets = None
    if t.has("targets"):  # checked against the targets once they are read (load_scenario)
        own_targets = tuple(t.strings("targets", what="target"))
    mismatch = None
    if t.has("mismatch"):
        from flightsim.flight.weather import mismatch_from_table
        mismatch = mismatch_from_table(t.table("mismatch"))
        missing = None if mismatch.nominal else aircraft_mod.missing_mismatch_property(src)
        if missing is not None:
            raise t.error("mismatch", f"aircraft {name!r} exposes no {missing} "
                          "(an airframe mismatch needs the mismatch/* properties of aircraft/uav/uav.xml)")
    out = UAVSpec(uid, name, model, pos, heading, speed, Ellipsoid(_radii(t, "safety_radii_m", "safety")),
                  Ellipsoid(_radii(t, "sensor_radii_m", "sensor")), Ellipsoid(_radii(t, "comm_radii_m", "comm")),
                  (env.speed_min_mps, env.speed_max_mps), (env.z_min_m, env.z_max_m), bank, bias, mismatch, own_targets)
    t.done()
    return out


def _planner(t: Table) -> PlannerSpec:
    def tri(key_s, key_h, key_z, conv_h=float, *, hi):
        if not any(t.has(k) for k in (key_s, key_h, key_z)):
            return None
        return (t.number(key_s, required=True, min=0.0, max=hi[0]),
                conv_h(t.number(key_h, required=True, min=0.0, max=hi[1])),
                t.number(key_z, required=True, min=0.0, max=hi[2]))

    w = (MAX_WEIGHT,) * 3
    spec = PlannerSpec(
        h_c=t.integer("h_c", required=True, min=1, max=20) if t.has("h_c") else None,
        h_p=t.integer("h_p", required=True, min=1, max=60) if t.has("h_p") else None,
        lam=tri("lambda_speed_per_mps2", "lambda_heading_per_rad2", "lambda_z_per_m2", hi=w),
        k1=t.number("k1", required=True, min=0.0, max=MAX_WEIGHT) if t.has("k1") else None,
        k2=t.number("k2", required=True, min=0.0, min_exclusive=True, max=MAX_WEIGHT) if t.has("k2") else None,
        dr_max=tri("dr_speed_mps", "dr_heading_deg", "dr_z_m", math.radians, hi=MAX_DR),
        speed_range_mps=((t.number("speed_min_mps", required=True, min=0.0, max=1000.0),
                          t.number("speed_max_mps", required=True, min=0.0, max=1000.0))
                         if t.has("speed_min_mps") or t.has("speed_max_mps") else None),
    )
    for key in ("disturbance", "position_update"):
        if t.has(key):
            from flightsim.planning import tcu as tcu_mod
            allowed = getattr(tcu_mod, {"disturbance": "DISTURBANCES", "position_update": "POSITION_UPDATES"}[key],
                              None)
            val = t.string(key, required=True)
            if allowed is not None and val not in allowed:
                raise t.error(key, f"{val!r} is not one of {', '.join(allowed)}")
            spec = _replace(spec, **{key: val})
    if spec.speed_range_mps is not None and spec.speed_range_mps[0] >= spec.speed_range_mps[1]:
        raise t.error("speed_max_mps", "must exceed speed_min_mps")
    if spec.h_c is not None and spec.h_p is not None and spec.h_c > spec.h_p:
        raise t.error("h_c", f"must be <= h_p ({spec.h_p})")
    t.done()
    return spec


def _replace(obj, **kw):
    return type(obj)(**{**{f: getattr(obj, f) for f in obj.__dataclass_fields__}, **kw})


def _choice(t: Table, key: str, allowed: tuple[str, ...], default: str | None) -> str | None:
    if not t.has(key):
        return default
    val = t.string(key, required=True)
    if val not in allowed:
        raise t.error(key, f"{val!r} is not one of {', '.join(allowed)}")
    return val


def _mission(t: Table, targets: tuple) -> MissionSpec:
    policy = _choice(t, "policy", POLICIES, "visit-all")
    ids = [o.id for o in targets]
    order: tuple[str, ...] = ()
    if t.has("order"):
        order = tuple(t.strings("order", choices=ids, what="target"))
        if set(order) != set(ids):
            raise t.error("order", f"must list every target once: {', '.join(ids)}")
        if policy != "visit-all":
            raise t.error("order", "an order is for policy = \"visit-all\"")
    radius = (t.number("loiter_radius_m", required=True, min=1.0, max=RADII_RANGE_M["comm"][1])
              if t.has("loiter_radius_m") else None)
    point = _position(t, "loiter_point_m") if t.has("loiter_point_m") else None
    out = MissionSpec(policy, order, radius, point, t.boolean("avoid_uavs", True),
                      _choice(t, "uav_priority", UAV_PRIORITIES, "order"))
    t.done()
    return out


def _comm(t: Table) -> CommConfig:
    loss = t.number("loss", 0.0, min=0.0, max=1.0)
    if loss >= 1.0:
        raise t.error("loss", f"must be < 1 (a link that loses every packet is no link), got {loss:g}")
    out = CommConfig(loss, t.integer("latency_samples", 0, min=0, max=MAX_LATENCY_SAMPLES))
    t.done()
    return out


def _estimation(t: Table, uav_ids: list[str]) -> EstimationSpec:
    refs: tuple[str, ...] = ()
    if t.has("reference_sensors"):
        refs = tuple(t.strings("reference_sensors", choices=uav_ids, what="UAV"))
    out = EstimationSpec(_choice(t, "estimator", ESTIMATORS, None), _choice(t, "start", STARTS, None),
                         t.boolean("estimate_bias", False), refs)
    if refs and not out.estimate_bias:
        raise t.error("reference_sensors", "only with estimate_bias = true")
    t.done()
    return out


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
    seed = top.integer("seed", required=True, min=0, max=MAX_SEED)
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
    origin = validate_origin(org.number("lat_deg", DEFAULT_ORIGIN[0]), org.number("lon_deg", DEFAULT_ORIGIN[1]),
                             org.number("alt_m", DEFAULT_ORIGIN[2]), src)
    org.done()
    meas = top.table("measurement", required=False)
    sigma = _vec3(meas, "sigma_m", positive=True, default=[5.0, 5.0, 5.0], lo=SIGMA_RANGE_M[0], hi=SIGMA_RANGE_M[1])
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
    if not targets:
        raise top.error("target", "needs at least one [[target]]")
    obstacles = tuple(_object(t, "obstacle", base, ts_s) for t in top.tables("obstacle"))
    mission = _mission(top.table("mission", required=False), targets)
    tids = [o.id for o in targets]
    for i, u in enumerate(uavs):
        for j, v in enumerate(u.targets or ()):
            if v not in tids:
                raise InputError(src, f"uav[{i}].targets[{j}]", f"unknown target {v!r} (targets: {', '.join(tids)})")
        if u.targets is not None and mission.policy != "visit-all":
            raise InputError(src, f"uav[{i}].targets", "a UAV's own targets are for [mission] policy = \"visit-all\"")
    comm = _comm(top.table("comm", required=False))
    estimation = _estimation(top.table("estimation", required=False), [u.id for u in uavs])
    weather = None
    if top.has("wind"):
        from flightsim.flight.weather import weather_from_table
        weather = weather_from_table(top.table("wind"))
        if getattr(weather, "calm", False):
            weather = None
    top.done()
    seen: set[str] = set()
    for group, items in (("uav", uavs), ("target", targets), ("obstacle", obstacles)):
        for i, it in enumerate(items):
            if it.id in seen:
                raise InputError(src, f"{group}[{i}].id", f"duplicate id {it.id!r}")
            seen.add(it.id)
    check_no_overlap(src, uavs, targets, obstacles)
    return Scenario(src, text, name, seed, duration_s, ts_s, fdm_rate_hz, log_dt_s, cooperation,
                    sigma, planner, uavs, targets, obstacles, origin, mission, comm, weather, estimation)


def check_no_overlap(source: str, uavs, targets, obstacles) -> None:
    """Refuse objects whose ellipsoids overlap at t = 0, naming both.

    Checked: every UAV's safety ellipsoid (turned with its heading, as in flight) against every
    other UAV's, the target's and every obstacle's ellipsoid; and the obstacles against each
    other. A UAV that starts inside an obstacle collides at t = 0; one that starts inside the
    target has intercepted before anything is planned; two UAVs or two obstacles in one place are
    a mistake of the file, not a mission. (A target may pass through an obstacle: they are not
    checked against each other.)

    Raises
    ------
    InputError
        ``SOURCE: <second object>.position_m: ...`` naming both objects.
    """
    bodies = []
    for i, u in enumerate(uavs):
        bodies.append(("uav", f"uav[{i}]", u.id, u.position_m, u.safety.shape(yaw_offset_rad=u.heading_rad),
                       u.safety.radii, "safety ellipsoid"))
    for group, items in (("target", targets), ("obstacle", obstacles)):
        for i, o in enumerate(items):
            bodies.append((group, f"{group}[{i}]", o.id, o.position_m, o.shape.shape(), o.shape.radii, "ellipsoid"))
    for a, b in itertools.combinations(bodies, 2):
        kinds = {a[0], b[0]}
        if "uav" not in kinds and kinds != {"obstacle"}:
            continue
        if intersects(a[3], a[4], b[3], b[4], a[5], b[5]):
            dist = float(np.linalg.norm(np.asarray(b[3]) - np.asarray(a[3])))
            raise InputError(source, f"{b[1]}.position_m",
                             f"{b[0]} {b[2]!r} ({b[6]}) overlaps {a[0]} {a[2]!r} ({a[6]}, {a[1]}) at t = 0 "
                             f"(centres {dist:.4g} m apart): move one of them")
