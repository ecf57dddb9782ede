"""Weather and airframe mismatch for JSBSim vehicles: records, their TOML tables, the wind field.

The air a :class:`~flightsim.flight.vehicle.Vehicle` flies in is a :class:`Weather`:

* a **steady wind**, uniform or varying with altitude (``wind_profile``), set through
  JSBSim's ``atmosphere/wind-{north,east,down}-fps``; a profile is looked up again
  before an FDM step whenever the vehicle's altitude has moved 5 cm;
* **discrete gusts** (:class:`Gust`), the 1-cosine shape of MIL-F-8785C, written into
  JSBSim's ``atmosphere/gust-{north,east,down}-fps`` at every step while one is
  blowing;
* **turbulence** (:class:`Turbulence`) from JSBSim's own Dryden models (MIL-F-8785C
  "milspec" or its Tustin discretisation), driven by a random generator of the
  vehicle's own (``atmosphere/randomseed``: JSBSim's default generator is seeded the
  same in every instance).

Frame and conventions: NED (x north, y east, z down), SI units, angles in degrees only
at the boundary (``from_deg``). A wind "from" 270 deg comes from the west and blows the
air east: its velocity is ``-speed (cos from, sin from, 0)`` in NED.

Gust shape (the discrete gust of MIL-F-8785C as a function of the distance ``x``
the aircraft has flown through the air since the gust began, ``d`` = ``length_m``,
``h`` = ``hold_m``, ``A`` = the amplitude)::

    v(x) = A/2 (1 - cos(pi x / d))              0 <= x <= d          ramp up
    v(x) = A                                    d <  x <= d + h      hold
    v(x) = A/2 (1 - cos(pi (2d + h - x) / d))   d + h < x <= 2d + h  ramp down
    v(x) = 0                                    otherwise

The ramp up is MIL-F-8785C's; the hold (default none) and the mirrored ramp down are this
project's choice, so that a gust passes (with ``hold_m = 0`` it is the full "1 - cos"
bump, peak ``A`` at ``x = d``). An aircraft crosses the gust at the true airspeed it has
when the gust begins (``x = V_a (t - t_s)``), so a gust of length ``d`` peaks
``d / V_a`` seconds after ``t_s``. Gusts add; overlapping gusts are allowed.

JSBSim has a 1-cosine gust of its own (``atmosphere/cosine-gust/*``: start, steady and
end durations in seconds); it works in jsbsim 1.3.3, but it is one gust at a time,
started by a property write at whatever step the caller manages, and timed in seconds
rather than air distance. The vehicle therefore writes the shape above into
``atmosphere/gust-*-fps`` (the same term of JSBSim's total wind) itself, step by step,
so that it is exactly :meth:`Weather.gust_ned_mps` at every step.

Turbulence seeding: FGWinds draws from the FDM's generator (``simulation/randomseed``,
seeded alike in every instance) unless ``atmosphere/randomseed`` is written, which gives
it a generator of its own, created anew (so restarted) at each write. The vehicle writes
it after every trim with its ``turbulence_seed``, and switches the turbulence on only
then: the trim's evaluations draw nothing, and a vehicle's stream depends on its seed
alone.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from flightsim.io.fields import Table

#: Accepted ranges (SI). A wind or gust beyond these is a scenario error, not weather.
WIND_SPEED_MAX_MPS = 60.0
GUST_LENGTH_MAX_M = 5000.0
GUST_AMPLITUDE_MAX_MPS = 30.0
GUST_HOLD_MAX_M = 50000.0
WIND_20FT_MAX_MPS = 40.0
PROFILE_Z_ABS_MAX_M = 30000.0
MISMATCH_SCALE_MAX = 5.0

#: JSBSim's atmosphere/turb-type values of the two Dryden models.
TURBULENCE_MODELS = {"milspec": 3, "tustin": 4}
#: Severity words: JSBSim's probability-of-exceedance index of MIL-F-8785C, Fig. 7
#: (light: 10^-2, moderate: 10^-3, severe: 10^-5).
SEVERITY_WORDS = {"light": 3, "moderate": 4, "severe": 6}
_KT = 1852.0 / 3600.0
#: The 20 ft wind W20 [m/s] that goes with each severity index when only the severity is
#: given (the low-altitude Dryden model, below 1000 ft, is scaled by W20; the severity
#: scales it above 2000 ft; between, JSBSim interpolates). MIL-F-8785C pairs light,
#: moderate and severe with W20 = 15, 30 and 45 kt; indices 1, 2, 5 and 7 are this
#: project's interpolation (5, 10, 37.5 and 52.5 kt).
SEVERITY_W20_MPS = {1: 5.0 * _KT, 2: 10.0 * _KT, 3: 15.0 * _KT, 4: 30.0 * _KT,
                    5: 37.5 * _KT, 6: 45.0 * _KT, 7: 52.5 * _KT}


def _toward(speed_mps: float, from_deg: float) -> tuple[float, float]:
    """North and east velocity [m/s] of air moving at ``speed_mps`` from ``from_deg``."""
    a = math.radians(from_deg)
    return -speed_mps * math.cos(a), -speed_mps * math.sin(a)


@dataclass(frozen=True, slots=True)
class Gust:
    """One MIL-F-8785C discrete (1-cosine) gust; shape in the module docstring.

    Attributes
    ----------
    t_s : float
        Time the gust begins, s (>= 0).
    length_m : float
        Gust length d: the air distance over which it ramps up, m (0 < d <= 5000).
    amplitude_mps : float
        Peak horizontal gust speed A, m/s (0..30).
    from_deg : float
        Direction the horizontal gust comes from, deg (meteorological, as the wind).
    updraft_mps : float
        Peak vertical gust, m/s, positive up (air rising; NED down component negative),
        -30..30; same shape in time.
    hold_m : float
        Air distance the gust holds its peak between the ramps, m (>= 0).
    """

    t_s: float
    length_m: float
    amplitude_mps: float
    from_deg: float = 0.0
    updraft_mps: float = 0.0
    hold_m: float = 0.0

    def __post_init__(self) -> None:
        values = (self.t_s, self.length_m, self.amplitude_mps, self.from_deg, self.updraft_mps, self.hold_m)
        if not all(math.isfinite(x) for x in values) or self.length_m <= 0.0 or self.hold_m < 0.0 \
                or self.amplitude_mps < 0.0:
            raise ValueError(f"a gust needs finite values, length_m > 0, hold_m >= 0, amplitude_mps >= 0: {self}")

    def factor(self, x_m: float) -> float:
        """Shape factor in [0, 1] after ``x_m`` of air travelled since the gust began."""
        d, h = self.length_m, self.hold_m
        if x_m < 0.0 or x_m > 2.0 * d + h:
            return 0.0
        if x_m <= d:
            return 0.5 * (1.0 - math.cos(math.pi * x_m / d))
        if x_m <= d + h:
            return 1.0
        return 0.5 * (1.0 - math.cos(math.pi * (2.0 * d + h - x_m) / d))

    def end_s(self, airspeed_mps: float) -> float:
        """Time the gust has passed for an aircraft crossing it at ``airspeed_mps``."""
        return self.t_s + (2.0 * self.length_m + self.hold_m) / airspeed_mps

    def velocity_ned_mps(self, t_s: float, airspeed_mps: float) -> tuple[float, float, float]:
        """Gust air velocity (north, east, down) [m/s] at ``t_s`` for an aircraft at ``airspeed_mps``."""
        f = self.factor(airspeed_mps * (t_s - self.t_s))
        if f == 0.0:
            return 0.0, 0.0, 0.0
        n, e = _toward(self.amplitude_mps * f, self.from_deg)
        return n, e, -self.updraft_mps * f


@dataclass(frozen=True, slots=True)
class Turbulence:
    """Continuous turbulence from JSBSim's Dryden models (FGWinds, MIL-F-8785C).

    Attributes
    ----------
    model : str
        ``"milspec"`` (MIL-STD-1797A discretisation, ``atmosphere/turb-type`` 3) or
        ``"tustin"`` (Tustin discretisation, 4).
    severity : int
        Probability-of-exceedance index 1..7 of MIL-F-8785C Fig. 7
        (``atmosphere/turbulence/milspec/severity``): light = 3, moderate = 4,
        severe = 6 (the words are accepted too). It scales the turbulence above
        2000 ft; JSBSim blends it with the low-altitude model between 1000 and 2000 ft.
    wind_20ft_mps : float
        Wind speed 20 ft above ground, W20 [m/s] (0..40), which scales the
        low-altitude model (below 1000 ft: sigma_w = 0.1 W20).

    Give either or both; the one left out is derived from the other: severity only,
    W20 from :data:`SEVERITY_W20_MPS`; W20 only, the severity whose W20 in that table
    is nearest (the higher on a tie). Bad values raise ``ValueError``.
    """

    model: str = "milspec"
    severity: int | None = None
    wind_20ft_mps: float | None = None

    def __post_init__(self) -> None:
        severity, w20 = self.severity, self.wind_20ft_mps
        if self.model not in TURBULENCE_MODELS:
            raise ValueError(f"model must be one of {', '.join(TURBULENCE_MODELS)}, got {self.model!r}")
        if isinstance(severity, str):
            if severity not in SEVERITY_WORDS:
                raise ValueError(f"severity must be 1..7 or one of {', '.join(SEVERITY_WORDS)}, got {severity!r}")
            severity = SEVERITY_WORDS[severity]
        if severity is None and w20 is None:
            raise ValueError("give a severity or wind_20ft_mps")
        if severity is not None and (isinstance(severity, bool) or not isinstance(severity, (int, float))
                                     or int(severity) != severity or not 1 <= severity <= 7):
            raise ValueError(f"severity must be an integer 1..7, got {severity!r}")
        if w20 is not None and not (math.isfinite(w20) and 0.0 <= w20 <= WIND_20FT_MAX_MPS):
            raise ValueError(f"wind_20ft_mps must be within [0, {WIND_20FT_MAX_MPS:g}], got {w20!r}")
        if w20 is None:
            w20 = SEVERITY_W20_MPS[int(severity)]
        if severity is None:
            severity = min(SEVERITY_W20_MPS, key=lambda k: (abs(SEVERITY_W20_MPS[k] - w20), -k))
        object.__setattr__(self, "severity", int(severity))
        object.__setattr__(self, "wind_20ft_mps", float(w20))


def turbulence(model: str = "milspec", severity: int | str | None = None,
               wind_20ft_mps: float | None = None) -> Turbulence:
    """``Turbulence(model, severity, wind_20ft_mps)``: the missing one of severity and W20 derived."""
    return Turbulence(model, severity, wind_20ft_mps)


@dataclass(frozen=True, slots=True)
class Weather:
    """The air JSBSim vehicles fly in (module docstring: frames, shapes, conventions).

    Attributes
    ----------
    wind_speed_mps : float
        Steady wind speed, m/s (uniform in altitude; 0 when ``wind_profile`` is given).
    wind_from_deg : float
        Direction the steady wind blows from, deg (270: from the west, blowing east).
    wind_profile : tuple of (z_m, speed_mps, from_deg)
        Steady wind against NED altitude z [m]; its north and east components are
        linear in z between the points (sorted by z) and constant beyond the end
        points. Empty: the uniform wind above.
    gusts : tuple of Gust
        Discrete gusts, added to the steady wind.
    turbulence : Turbulence or None
        Continuous turbulence (JSBSim's), or none.
    drift_objects : bool
        Whether targets and obstacles under truth models drift with the steady wind
        (the mission runner moves them by :meth:`steady_ned_mps`).
    """

    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    wind_profile: tuple = ()
    gusts: tuple[Gust, ...] = ()
    turbulence: Turbulence | None = None
    drift_objects: bool = False

    def __post_init__(self) -> None:
        prof = tuple(sorted((float(z), float(s), float(d)) for z, s, d in self.wind_profile))
        speeds = [self.wind_speed_mps, self.wind_from_deg] + [x for p in prof for x in p]
        if not all(math.isfinite(x) for x in speeds) or self.wind_speed_mps < 0 or any(p[1] < 0 for p in prof):
            raise ValueError("wind speeds must be finite and >= 0, directions finite")
        if any(b[0] == a[0] for a, b in itertools.pairwise(prof)):
            raise ValueError("wind_profile: two points at the same z_m")
        if prof and self.wind_speed_mps != 0.0:
            raise ValueError("give wind_speed_mps or wind_profile, not both")
        object.__setattr__(self, "wind_profile", prof)
        object.__setattr__(self, "gusts", tuple(self.gusts))

    @property
    def calm(self) -> bool:
        """No wind, no gust, no turbulence: a vehicle flies exactly as with no weather."""
        no_wind = self.wind_speed_mps == 0.0 and all(s == 0.0 for _, s, _ in self.wind_profile)
        no_gust = all(g.amplitude_mps == 0.0 and g.updraft_mps == 0.0 for g in self.gusts)
        return no_wind and no_gust and self.turbulence is None

    @property
    def varies_with_altitude(self) -> bool:
        return len(self.wind_profile) > 1

    def profile_ne(self) -> tuple[tuple[float, float, float], ...]:
        """The profile as (z_m, north_mps, east_mps) points, sorted by z (empty: uniform wind)."""
        return tuple((z, *_toward(s, d)) for z, s, d in self.wind_profile)

    def steady_ne_mps(self, z_m: float) -> tuple[float, float]:
        """Steady wind (north, east) [m/s] at NED altitude ``z_m`` (a float)."""
        if not self.wind_profile:
            return _toward(self.wind_speed_mps, self.wind_from_deg)
        return interpolate_profile(self.profile_ne(), z_m)

    def steady_ned_mps(self, z_m) -> np.ndarray:
        """Steady wind velocity of the air in NED [m/s]: (3,) for a scalar ``z_m``, (n, 3) for (n,)."""
        z = np.asarray(z_m, dtype=float)
        flat = z.reshape(-1)
        out = np.zeros((flat.size, 3))
        for k, zk in enumerate(flat):
            out[k, :2] = self.steady_ne_mps(float(zk))
        return out[0] if z.ndim == 0 else out

    def gust_ned_mps(self, t_s: float, airspeed_mps: float) -> np.ndarray:
        """Sum of the gusts (3,) [m/s] at ``t_s`` for an aircraft crossing them at ``airspeed_mps``."""
        out = np.zeros(3)
        for g in self.gusts:
            out += g.velocity_ned_mps(t_s, airspeed_mps)
        return out

    def wind_ned_mps(self, t_s: float, z_m, airspeed_mps: float | None = None) -> np.ndarray:
        """Velocity of the air in NED [m/s] at time ``t_s`` and altitude ``z_m`` (scalar or (n,)).

        The steady wind (with its altitude profile), plus the gusts as seen by an aircraft
        flying through them at ``airspeed_mps`` (a gust is a pattern in the air: how long
        it lasts depends on the speed it is crossed at). Without ``airspeed_mps`` the
        gusts are left out: what an object drifting with the air meets, which is what
        ``drift_objects`` moves targets and obstacles by. Turbulence (random, per vehicle)
        is never included.

        Returns
        -------
        ndarray, shape (3,) for a scalar ``z_m``, (n, 3) for an (n,) array.
        """
        out = self.steady_ned_mps(z_m)
        if airspeed_mps is not None and self.gusts:
            out = out + self.gust_ned_mps(t_s, airspeed_mps)
        return out


CALM = Weather()


def interpolate_profile(points: tuple[tuple[float, float, float], ...], z_m: float) -> tuple[float, float]:
    """Wind (north, east) [m/s] at ``z_m`` from (z_m, north, east) points sorted by z: linear, held beyond."""
    if len(points) == 1 or z_m <= points[0][0]:
        return points[0][1], points[0][2]
    if z_m >= points[-1][0]:
        return points[-1][1], points[-1][2]
    i = 1
    while points[i][0] < z_m:
        i += 1
    (z0, n0, e0), (z1, n1, e1) = points[i - 1], points[i]
    w = (z_m - z0) / (z1 - z0)
    return n0 + w * (n1 - n0), e0 + w * (e1 - e0)


def weather_from_table(t: Table) -> Weather:
    """Read a scenario's ``[wind]`` table (all keys optional; unknown keys are errors).

    Keys (every one optional; without ``[wind]``, or with nothing in it, the air is calm)::

        [wind]
        speed_mps = 5.0          # steady wind, 0..60 m/s (default 0)
        from_deg = 270.0         # direction it blows FROM, deg, -360..360 (270: from the west; default 0)
        # profile = [            # instead of speed_mps/from_deg: the wind against NED altitude z_m,
        #   { z_m = -100.0, speed_mps = 3.0, from_deg = 250.0 },   # north/east components linear in z
        #   { z_m = -600.0, speed_mps = 8.0, from_deg = 280.0 },   # between points, constant beyond
        # ]
        drift_objects = false    # targets/obstacles under truth models drift with the steady wind

        [[wind.gust]]            # any number; the MIL-F-8785C 1-cosine shape of this module's docstring
        t_s = 60.0               # start, s (>= 0; required)
        length_m = 120.0         # ramp-up air distance d, (0, 5000] m (required); peak d/V_a after t_s
        amplitude_mps = 5.0      # peak horizontal gust, 0..30 m/s (default 0)
        from_deg = 180.0         # where it comes from, deg (required when amplitude_mps > 0)
        updraft_mps = 0.0        # peak vertical gust, -30..30 m/s, positive up (default 0)
        hold_m = 0.0             # air distance held at the peak before the ramp down, 0..50000 m (default 0)

        [wind.turbulence]        # JSBSim's Dryden turbulence
        model = "milspec"        # or "tustin" (default "milspec")
        severity = "moderate"    # 1..7, or "light" (3), "moderate" (4), "severe" (6)
        wind_20ft_mps = 15.4     # and/or the 20 ft wind W20, 0..40 m/s (at least one of the two)

    Raises
    ------
    InputError
        ``FILE: wind.FIELD: problem``, one line.
    """
    has_profile = t.has("profile")
    if has_profile and (t.has("speed_mps") or t.has("from_deg")):
        raise t.error("profile", "give speed_mps/from_deg or profile, not both")
    speed = t.number("speed_mps", 0.0, min=0.0, max=WIND_SPEED_MAX_MPS)
    from_deg = t.number("from_deg", 0.0, min=-360.0, max=360.0)
    profile: list[tuple[float, float, float]] = []
    points = t.tables("profile")
    if has_profile and not points:
        raise t.error("profile", "expected a non-empty list of {z_m, speed_mps, from_deg} tables")
    for pt in points:
        z = pt.number("z_m", required=True, min=-PROFILE_Z_ABS_MAX_M, max=PROFILE_Z_ABS_MAX_M)
        if any(z == q[0] for q in profile):
            raise pt.error("z_m", f"a second point at z_m = {z:g}")
        profile.append((z, pt.number("speed_mps", required=True, min=0.0, max=WIND_SPEED_MAX_MPS),
                        pt.number("from_deg", required=True, min=-360.0, max=360.0)))
        pt.done()
    gusts = []
    for g in t.tables("gust"):
        amp = g.number("amplitude_mps", 0.0, min=0.0, max=GUST_AMPLITUDE_MAX_MPS)
        up = g.number("updraft_mps", 0.0, min=-GUST_AMPLITUDE_MAX_MPS, max=GUST_AMPLITUDE_MAX_MPS)
        gusts.append(Gust(
            t_s=g.number("t_s", required=True, min=0.0, max=1e7),
            length_m=g.number("length_m", required=True, min=0.0, min_exclusive=True, max=GUST_LENGTH_MAX_M),
            amplitude_mps=amp,
            from_deg=g.number("from_deg", required=amp > 0.0, default=0.0, min=-360.0, max=360.0),
            updraft_mps=up,
            hold_m=g.number("hold_m", 0.0, min=0.0, max=GUST_HOLD_MAX_M),
        ))
        g.done()
    turb = None
    raw_turb = t.mapping("turbulence")
    if raw_turb is not None:
        tt = Table(raw_turb, t.source, t.name("turbulence"))
        model = tt.string("model", "milspec")
        if model not in TURBULENCE_MODELS:
            raise tt.error("model", f"must be one of {', '.join(repr(m) for m in TURBULENCE_MODELS)}, got {model!r}")
        severity = None
        if tt.has("severity"):
            if isinstance(tt.data["severity"], str):
                word = tt.string("severity", required=True)
                if word not in SEVERITY_WORDS:
                    raise tt.error("severity", f"must be 1..7 or one of {', '.join(SEVERITY_WORDS)}, got {word!r}")
                severity = SEVERITY_WORDS[word]
            else:
                severity = tt.integer("severity", required=True, min=1, max=7)
        w20 = tt.number("wind_20ft_mps", 0.0, min=0.0, max=WIND_20FT_MAX_MPS)
        w20 = w20 if tt.has("wind_20ft_mps") else None
        if severity is None and w20 is None:
            raise tt.error(None, "give severity (1..7, light, moderate, severe) or wind_20ft_mps")
        tt.done()
        turb = turbulence(model, severity, w20)
    drift = t.boolean("drift_objects", False)
    t.done()
    return Weather(wind_speed_mps=speed, wind_from_deg=from_deg, wind_profile=tuple(profile), gusts=tuple(gusts),
                   turbulence=turb, drift_objects=drift)


@dataclass(frozen=True, slots=True)
class Mismatch:
    """An airframe flown off its nominal (identified) self.

    Each scale multiplies one property of the JSBSim model (the project's ``uav`` exposes
    them, see ``aircraft/uav/uav.xml``): ``mass_scale`` the total mass (a point mass of
    (scale - 1) x the empty mass at the CG: the CG and the inertia tensor stay),
    ``drag_scale`` the whole drag force (``mismatch/drag-scale``), ``thrust_scale`` the
    propeller thrust (``mismatch/thrust-scale``; the motor torque stays, as for a less
    or more efficient propeller). All in (0, 5].
    """

    mass_scale: float = 1.0
    drag_scale: float = 1.0
    thrust_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("mass_scale", "drag_scale", "thrust_scale"):
            x = getattr(self, name)
            if not (math.isfinite(x) and 0.0 < x <= MISMATCH_SCALE_MAX):
                raise ValueError(f"{name} must be within (0, {MISMATCH_SCALE_MAX:g}], got {x!r}")

    @property
    def nominal(self) -> bool:
        return self.mass_scale == 1.0 and self.drag_scale == 1.0 and self.thrust_scale == 1.0


def mismatch_from_table(t: Table) -> Mismatch:
    """Read a UAV's ``mismatch = {mass_scale, drag_scale, thrust_scale}`` (each optional, (0, 5], default 1).

    For example ``[[uav]] ... mismatch = { mass_scale = 1.2, drag_scale = 1.3 }``: a 20 %
    heavier, 30 % draggier airframe than the one its G(z) was identified on. Only
    airframes that expose the ``mismatch/*`` properties (the project's ``uav``) take one.

    Raises
    ------
    InputError
        ``FILE: uav[i].mismatch.FIELD: problem``, one line; unknown keys too.
    """
    kw = {k: t.number(k, 1.0, min=0.0, min_exclusive=True, max=MISMATCH_SCALE_MAX)
          for k in ("mass_scale", "drag_scale", "thrust_scale")}
    t.done()
    return Mismatch(**kw)
