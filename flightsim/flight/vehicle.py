"""One UAV (or any aircraft) flown by JSBSim under the flightsim autopilot.

A :class:`Vehicle` owns its own ``FGFDMExec``: created from an aircraft name, an
initial NED position, heading and speed, and a seed; trimmed in level flight; then
stepped at the FDM rate while it holds the setpoints it is given. Its state comes
back as a :class:`VehicleState` in SI units and the local NED frame.

A vehicle may fly in weather (:mod:`flightsim.flight.weather`: steady wind with an
altitude profile, 1-cosine gusts, JSBSim's Dryden turbulence on a generator of its own)
and with an airframe mismatch (mass, drag and thrust factors). The autopilot holds the
ground course (the direction of the horizontal ground velocity), so in a wind the
aircraft crabs, and it holds true airspeed in calm air and the horizontal ground speed in
weather (its airspeed kept within the airframe's envelope): it starts trimmed that way.
This holds for every vehicle, UAV or JSBSim-flown target or obstacle alike: each holds
the ground motion its identified model predicts. Without weather and mismatch (or with
calm weather and unit factors) it flies exactly, bit for bit, as in calm air.

Local frame: x north, y east, z down, origin on the reference ellipsoid at
latitude/longitude 0. Geodetic positions are mapped to it by the local
linearization x = M dlat, y = N cos(lat0) dlon (M, N the WGS-84 radii of
curvature), exact to millimetres over the tens of kilometres of a mission.
"""

from __future__ import annotations

import gc
import math
import sys
import warnings
from dataclasses import dataclass

import jsbsim
import numpy as np
from scipy.optimize import least_squares

from flightsim.errors import AircraftError
from flightsim.flight import aircraft as aircraft_mod
from flightsim.flight.autopilot import AutopilotGains, Setpoints, load_gains
from flightsim.flight.weather import TURBULENCE_MODELS, Mismatch, Weather, interpolate_profile
from flightsim.units import FT_PER_M, M_PER_FT

# WGS-84 radii of curvature at the frame origin (latitude 0).
_A = 6378137.0
_E2 = 6.69437999014e-3
LAT0_RAD = 0.0
LON0_RAD = 0.0
_S2 = math.sin(LAT0_RAD) ** 2
R_MERIDIAN_M = _A * (1 - _E2) / (1 - _E2 * _S2) ** 1.5
R_NORMAL_M = _A / math.sqrt(1 - _E2 * _S2)

FLYING = "flying"
GROUND_CONTACT = "ground_contact"
NON_FINITE = "non_finite"

# Every property the vehicle reads or writes. JSBSim silently creates a property on
# write, so a misspelled name here would fly a wrong aircraft without a word: the
# catalog is checked for all of them at start-up.
_STATE_PROPS = (
    "simulation/sim-time-sec",
    "position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-ft", "position/h-agl-ft",
    "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
    "velocities/vt-fps", "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "fcs/throttle-cmd-norm", "forces/fbz-gear-lbs", "aero/beta-rad",
    "inertia/cg-x-in", "inertia/cg-y-in", "inertia/cg-z-in",
)
#: What :meth:`Vehicle.state` reads, in its order.
_STATE_READ = ("simulation/sim-time-sec", "position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-ft",
               "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps", "velocities/vt-fps",
               "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "fcs/throttle-cmd-norm")
_CONTROL_PROPS = ("fcs/throttle-cmd-norm", "fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm")
_AP_PROPS = (
    "ap/engaged", "ap/setpoint/vt-fps", "ap/setpoint/course-rad", "ap/setpoint/h-sl-ft",
    "ap/trim/throttle", "ap/trim/elevator", "ap/trim/aileron", "ap/trim/rudder", "ap/trim/theta-rad",
    "ap/bank-cmd-rad", "ap/wind-turn", "ap/ground-speed", "ap/limit/airspeed-min-fps", "ap/limit/airspeed-max-fps",
)
_IC_PROPS = (
    "ic/lat-geod-rad", "ic/long-gc-rad", "ic/h-sl-ft", "ic/psi-true-rad", "ic/vt-fps",
    "ic/gamma-rad", "ic/alpha-rad", "ic/beta-rad", "ic/phi-rad", "simulation/randomseed",
    "accelerations/udot-ft_sec2", "accelerations/vdot-ft_sec2", "accelerations/wdot-ft_sec2",
    "accelerations/pdot-rad_sec2", "accelerations/qdot-rad_sec2", "accelerations/rdot-rad_sec2",
)
# Weather (JSBSim's FGWinds) and the IC of a trim in wind; checked only for a vehicle given weather.
_WIND_PROPS = (
    "atmosphere/wind-north-fps", "atmosphere/wind-east-fps", "atmosphere/wind-down-fps",
    "atmosphere/gust-north-fps", "atmosphere/gust-east-fps", "atmosphere/gust-down-fps",
    "atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps", "atmosphere/total-wind-down-fps",
    "atmosphere/turb-type", "atmosphere/turbulence/milspec/severity",
    "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps", "atmosphere/randomseed",
    "ic/vn-fps", "ic/ve-fps", "ic/vd-fps", "ic/vw-mag-fps", "ic/vw-dir-deg", "ic/theta-rad", "ic/phi-rad",
)
# The altitude change after which a wind profile is looked up again [m].
_PROFILE_STEP_M = 0.05
# Airframe mismatch: properties the airframe's XML must expose (aircraft/uav/uav.xml does).
_MISMATCH_PROPS = (*aircraft_mod.MISMATCH_PROPERTIES,
                   "inertia/pointmass-weight-lbs", "inertia/empty-weight-lbs")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of a vehicle at one instant (SI, local NED).

    Attributes
    ----------
    t_s : float
        Simulation time, s.
    x_m, y_m, z_m : float
        Position north, east, down, m.
    vn_mps, ve_mps, vd_mps : float
        Inertial velocity north, east, down, m/s.
    speed_xy_mps : float
        Horizontal speed over ground s, m/s.
    heading_rad : float
        Horizontal heading (course over ground) theta, rad in (-pi, pi].
    airspeed_mps : float
        True airspeed, m/s.
    roll_rad, pitch_rad, yaw_rad : float
        Euler angles, rad.
    throttle_norm : float
        Throttle command, 0..1.
    """

    t_s: float
    x_m: float
    y_m: float
    z_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    speed_xy_mps: float
    heading_rad: float
    airspeed_mps: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    throttle_norm: float

    @property
    def position_m(self) -> np.ndarray:
        """Position [x, y, z], shape (3,), m."""
        return np.array([self.x_m, self.y_m, self.z_m])


def ned_to_geodetic(x_m: float, y_m: float) -> tuple[float, float]:
    """Local north/east offsets (m) to geodetic latitude and longitude (rad)."""
    return LAT0_RAD + x_m / R_MERIDIAN_M, LON0_RAD + y_m / (R_NORMAL_M * math.cos(LAT0_RAD))


def geodetic_to_ned(lat_rad: float, lon_rad: float) -> tuple[float, float]:
    """Geodetic latitude and longitude (rad) to local north/east offsets (m)."""
    return (lat_rad - LAT0_RAD) * R_MERIDIAN_M, (lon_rad - LON0_RAD) * R_NORMAL_M * math.cos(LAT0_RAD)


class Vehicle:
    """An aircraft in JSBSim under the flightsim autopilot.

    Parameters
    ----------
    aircraft : str
        A folder of ``aircraft/`` or an aircraft of the installed jsbsim package.
    position_m : array_like, shape (3,)
        Initial NED position, m (z negative up).
    heading_rad : float
        Initial heading (course), rad.
    speed_mps : float
        Initial speed, m/s: true airspeed in calm air, horizontal ground speed in weather
        (within what the envelope's airspeeds allow); the vehicle starts trimmed in level flight.
    seed : int
        Seed of the FDM's random generator (``simulation/randomseed``); the
        turbulence has a generator of its own (``turbulence_seed``).
    rate_hz : float
        FDM integration rate, Hz.
    vet : bool
        Load the aircraft in a throw-away subprocess first (see
        :func:`flightsim.flight.aircraft.vet`). Only the probe itself skips it.
    weather : Weather or None
        The air it flies in (:mod:`flightsim.flight.weather`). None or a calm
        weather: exactly the calm-air vehicle. In wind the vehicle starts trimmed at
        ground speed ``speed_mps`` on the ground course ``heading_rad`` (crabbed into the
        wind; the airspeed that needs, clipped to the envelope); the steady wind follows its altitude and the gusts are written at
        every FDM step (nothing for the caller to do but :meth:`advance`).
    turbulence_seed : int or None
        Seed of the vehicle's own turbulence generator (JSBSim's
        ``atmosphere/randomseed``), re-applied at every :meth:`reset`; the same seed
        gives the same trajectory bit for bit, two seeds two independent streams.
        None: ``seed`` seeds it.
    mismatch : Mismatch or None
        Mass, drag and thrust factors against the nominal airframe (the airframe's
        XML must expose ``mismatch/*``, as ``aircraft/uav`` does). None or all 1:
        the nominal airframe.

    Raises
    ------
    AircraftError
        Unknown or broken aircraft, missing property, or no trim at that speed (or
        in that wind).
    """

    def __init__(self, aircraft: str, position_m, heading_rad: float, speed_mps: float,
                 seed: int, rate_hz: float = 120.0, *, vet: bool = True, weather: Weather | None = None,
                 turbulence_seed: int | None = None, mismatch: Mismatch | None = None) -> None:
        if not (math.isfinite(rate_hz) and 20.0 <= rate_hz <= 2000.0):
            raise AircraftError("vehicle", "rate_hz", f"must be within [20, 2000] Hz, got {rate_hz}")
        self.source = aircraft_mod.resolve(aircraft)
        if vet:
            aircraft_mod.vet(self.source)
        self.gains: AutopilotGains = load_gains(self.source.gains_path)
        self.aircraft = aircraft
        self.rate_hz = float(rate_hz)
        self._initial = (np.asarray(position_m, dtype=float).copy(), float(heading_rad), float(speed_mps))
        if self._initial[0].shape != (3,) or not np.all(np.isfinite(self._initial[0])):
            raise AircraftError("vehicle", "position_m", "must be 3 finite numbers")
        #: The weather flown in (None: calm air, the vehicle exactly as without weather).
        self.weather: Weather | None = None if weather is None or weather.calm else weather
        self.turbulence_seed = None if turbulence_seed is None else int(turbulence_seed)
        #: The airframe mismatch (None: nominal).
        self.mismatch: Mismatch | None = None if mismatch is None or mismatch.nominal else mismatch
        self._fdm = self._load()
        self.status = FLYING
        self.setpoints: Setpoints | None = None
        self.reset(seed)

    # -- construction -----------------------------------------------------------------
    def _load(self) -> jsbsim.FGFDMExec:
        src = self.source
        jsbsim.FGJSBBase().debug_lvl = 0  # before construction, or JSBSim prints its banner
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        # JSBSim's <output> files go to a private place, never the working directory.
        fdm.set_output_path(str(aircraft_mod.output_dir()))
        try:
            ok = fdm.load_model_with_paths(src.name, str(src.aircraft_path), str(src.engine_path),
                                           str(src.systems_path))
        except (jsbsim.BaseError, RuntimeError) as exc:
            raise AircraftError(str(src.xml_path), None, f"JSBSim could not load it: {exc}") from None
        if not ok:
            raise AircraftError(str(src.xml_path), None, "JSBSim could not load it")
        fdm.disable_output()
        fdm.set_dt(1.0 / self.rate_hz)
        pm = fdm.get_property_manager()
        gain_props = tuple(self.gains.properties())
        missing = [p for p in _STATE_PROPS + _CONTROL_PROPS + _AP_PROPS + _IC_PROPS + gain_props if not pm.hasNode(p)]
        if missing:
            raise AircraftError(str(src.xml_path), missing[0], "property not in JSBSim's catalog after loading "
                                f"({len(missing)} missing)")
        self._node = {p: pm.get_node(p) for p in _STATE_PROPS}
        #: The readers of what state() returns, in the order it unpacks them.
        self._getters = tuple(self._node[p].get_double_value for p in _STATE_READ)
        self._has_engines = fdm.get_propulsion().get_num_engines() > 0
        if self.weather is not None:
            missing = [p for p in _WIND_PROPS if not pm.hasNode(p)]
            if missing:
                raise AircraftError(str(src.xml_path), missing[0], "weather property not in JSBSim's catalog")
            self._wnode = {p: pm.get_node(p) for p in _WIND_PROPS}
        if self.mismatch is not None:
            missing = [p for p in _MISMATCH_PROPS if not pm.hasNode(p)]
            if missing:
                raise AircraftError(str(src.xml_path), "mismatch", f"this airframe exposes no {missing[0]} "
                                    "(an airframe mismatch needs the mismatch/* properties of aircraft/uav/uav.xml)")
        return fdm

    def reset(self, seed: int) -> None:
        """Put the vehicle back at its initial condition, trimmed, integrators zeroed.

        In weather: trimmed in the steady wind at its start altitude (ground speed and
        ground course as given, crabbed; the airspeed that needs, kept within the
        airframe's envelope: see :meth:`_air_speed_for`), the gusts rescheduled from
        t = 0, and the turbulence generator seeded afresh from ``turbulence_seed`` (or
        ``seed``). The autopilot then holds the horizontal ground speed
        (``ap/ground-speed``, ``flightsim_autopilot.xml``).

        Parameters
        ----------
        seed : int
            Seed for JSBSim's random generator (JSBSim's default seed is the same in
            every instance, so each vehicle must be given its own).
        """
        fdm = self._fdm
        pos, heading, speed = self._initial
        fdm["simulation/randomseed"] = int(seed) % 2**31
        w = self.weather
        if w is not None:
            self._calm_weather_props()  # turbulence off while trimming (the Tustin model is NaN at dt = 0)
        wind_ne = (0.0, 0.0) if w is None else w.steady_ne_mps(float(pos[2]))
        in_wind = wind_ne != (0.0, 0.0)
        lat, lon = ned_to_geodetic(pos[0], pos[1])
        fdm["ic/lat-geod-rad"] = lat
        fdm["ic/long-gc-rad"] = lon
        fdm["ic/h-sl-ft"] = -pos[2] * FT_PER_M
        fdm["ic/psi-true-rad"] = heading
        fdm["ic/vt-fps"] = speed * FT_PER_M
        fdm["ic/gamma-rad"] = 0.0
        air_speed = self._air_speed_for(speed, heading, wind_ne) if in_wind else speed
        if in_wind:
            self._set_ic_in_wind(0.0, 0.0, air_speed, heading, wind_ne)
        fdm["ap/engaged"] = 0.0  # zeroes the autopilot integrators while trimming
        fdm["ap/reset-hold"] = -1.0  # (the inner loops' integrators: flightsim_autopilot.xml)
        fdm.reset_to_initial_conditions(0)
        if self._has_engines:
            self._start_engines()
        # The reset restores every property the system file declares (gains
        # included) to its declared value, so the gains are written after it.
        for name, value in self.gains.properties().items():
            fdm[name] = value
        if w is not None:
            fdm["ap/wind-turn"] = 1.0  # bank for the ground course's turn rate (flightsim_autopilot.xml)
            fdm["ap/ground-speed"] = 1.0  # hold the ground speed the plan predicts, airspeed within the envelope
        if self.mismatch is not None:
            self._apply_mismatch()
        self._trim(air_speed, (heading, wind_ne) if in_wind else None)
        for axis in ("throttle", "elevator", "aileron", "rudder"):
            fdm[f"ap/trim/{axis}"] = fdm[f"fcs/{axis}-cmd-norm"]
        fdm["ap/trim/theta-rad"] = fdm["attitude/theta-rad"]
        self.status = FLYING
        self._clear_ft = self._gear_clear_ft()
        self.set_setpoints(Setpoints(speed, heading, pos[2]))
        fdm["ap/engaged"] = 1.0
        fdm["ap/reset-hold"] = 0.0
        if w is not None:
            self._start_weather(seed)

    def _gear_clear_ft(self) -> float:
        """Height above ground [ft] of the CG above which no contact point can touch the ground.

        A contact point is at most ``reach``, its distance from the CG, nearer the ground than
        the CG is (the height above the ellipsoid changes by at most the distance moved, to
        within r^2 / R ~ 1e-6 ft at these reaches). JSBSim's gear force is non-zero only when a
        contact point is below the ground, so above this height it is zero (see :meth:`advance`).
        Twice the reach and 10 ft more: the CG a JSBSim aircraft moves as it burns fuel (inches)
        stays far inside that, and the mission flies far above it.
        """
        fdm = self._fdm
        cg = np.array([fdm["inertia/cg-x-in"], fdm["inertia/cg-y-in"], fdm["inertia/cg-z-in"]])
        gr = fdm.get_ground_reactions()
        with warnings.catch_warnings():  # jsbsim 1.3 returns locations as np.matrix, which numpy frowns on
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            locs = [np.asarray(gr.get_gear_unit(i).get_location(), dtype=float).ravel()
                    for i in range(gr.get_num_gear_units())]
        reach_in = max((float(np.linalg.norm(loc - cg)) for loc in locs), default=0.0)  # structural frame, inches
        return 2.0 * reach_in / 12.0 + 10.0

    # -- weather and mismatch ---------------------------------------------------------
    def _calm_weather_props(self) -> None:
        """No turbulence, gust or wind in FGWinds (the start of a reset in weather)."""
        fdm = self._fdm
        fdm["atmosphere/turb-type"] = 0
        fdm["atmosphere/turbulence/milspec/severity"] = 0
        for d in ("north", "east", "down"):
            fdm[f"atmosphere/wind-{d}-fps"] = 0.0
            fdm[f"atmosphere/gust-{d}-fps"] = 0.0

    def _air_speed_for(self, ground_speed_mps: float, course_rad: float, wind_ne_mps: tuple[float, float]) -> float:
        """Airspeed [m/s] that flies ``ground_speed_mps`` along ``course_rad`` in the wind, within the envelope.

        Wind triangle: the air velocity is ``g u - w``. Outside the envelope the airspeed is
        clipped to it, as the autopilot's ground-speed hold clips it in flight, and the
        ground speed is then what that airspeed gives (:meth:`_set_ic_in_wind`).
        """
        env = self.gains.envelope
        wn, we = wind_ne_mps
        a = math.hypot(ground_speed_mps * math.cos(course_rad) - wn, ground_speed_mps * math.sin(course_rad) - we)
        return min(max(a, env.speed_min_mps), env.speed_max_mps)

    def _set_ic_in_wind(self, alpha_rad: float, beta_rad: float, speed_mps: float, course_rad: float,
                        wind_ne_mps: tuple[float, float]) -> None:
        """Initial condition in level flight at airspeed ``speed_mps`` on the ground course ``course_rad``.

        JSBSim's IC airspeed setters do not hold in a wind (jsbsim 1.3.3: with an IC
        wind of 16.4 ft/s across, ``ic/vt-fps = 72.2`` flies at 72.38 ft/s: the IC keeps
        its true-airspeed vector as ground velocity plus wind, while the aerodynamics
        use ground velocity minus wind), so the state is given as JSBSim propagates it: the body
        attitude, the ground velocity and the IC wind (which ``run_ic`` copies into
        the atmosphere). Wind triangle: ground velocity ``v_g = g u`` along the course
        ``u``, air velocity ``v_a = v_g - w`` of magnitude ``speed_mps``; the body yaws
        ``beta`` left of ``v_a`` and pitches up by ``alpha`` (wings level).
        """
        wn, we = wind_ne_mps
        un, ue = math.cos(course_rad), math.sin(course_rad)
        along = wn * un + we * ue
        disc = along * along - (wn * wn + we * we) + speed_mps * speed_mps
        if disc <= 0.0:
            raise AircraftError(str(self.source.xml_path), "weather",
                                f"a {math.hypot(wn, we):.3g} m/s cross wind: no course "
                                f"{math.degrees(course_rad):g} deg at {speed_mps:g} m/s airspeed")
        g = along + math.sqrt(disc)
        if g <= 0.0:
            raise AircraftError(str(self.source.xml_path), "weather", f"a {math.hypot(wn, we):.3g} m/s wind "
                                f"stronger than the {speed_mps:g} m/s airspeed: the vehicle would fly backwards")
        vgn, vge = g * un, g * ue
        psi_air = math.atan2(vge - we, vgn - wn)
        fdm = self._fdm
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/theta-rad"] = alpha_rad
        fdm["ic/psi-true-rad"] = psi_air - beta_rad
        fdm["ic/vn-fps"] = vgn * FT_PER_M
        fdm["ic/ve-fps"] = vge * FT_PER_M
        fdm["ic/vd-fps"] = 0.0
        fdm["ic/vw-mag-fps"] = math.hypot(wn, we) * FT_PER_M
        fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn))  # the direction the air moves toward

    def _apply_mismatch(self) -> None:
        m, fdm = self.mismatch, self._fdm
        fdm["mismatch/mass-scale"] = m.mass_scale
        fdm["mismatch/drag-scale"] = m.drag_scale
        fdm["mismatch/thrust-scale"] = m.thrust_scale
        fdm["inertia/pointmass-weight-lbs[0]"] = (m.mass_scale - 1.0) * fdm["inertia/empty-weight-lbs"]

    def _start_weather(self, seed: int) -> None:
        """After the trim: the turbulence on (seeded), the gust schedule cleared, the winds of t = 0."""
        w, fdm = self.weather, self._fdm
        self._wind_set = False
        self._wind_z_m = math.nan
        self._profile = w.profile_ne()
        self._h_ft = self._node["position/h-sl-ft"].get_double_value
        self._t = self._node["simulation/sim-time-sec"].get_double_value
        #: Airspeed [m/s] at which each gust is crossed (fixed when it begins), None before.
        self._gust_speed: list[float | None] = [None] * len(w.gusts)
        self._gust_live = list(range(len(w.gusts)))
        self._gust_next_s = min((g.t_s for g in w.gusts), default=math.inf)
        if w.turbulence is not None:
            # A generator of the vehicle's own (atmosphere/randomseed), new at every
            # reset: same seed, same stream. minstd seeds live in [1, 2^31 - 2].
            ts = self.turbulence_seed if self.turbulence_seed is not None else int(seed)
            fdm["atmosphere/randomseed"] = 1 + ts % (2**31 - 2)
            fdm["atmosphere/turb-type"] = TURBULENCE_MODELS[w.turbulence.model]
            fdm["atmosphere/turbulence/milspec/severity"] = w.turbulence.severity
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w.turbulence.wind_20ft_mps * FT_PER_M
        self._update_weather()

    def _update_weather(self) -> None:
        """Steady wind at the vehicle's altitude and the gusts, for the FDM step about to run."""
        w, n = self.weather, self._wnode
        if w.varies_with_altitude or not self._wind_set:
            z_m = -self._h_ft() * M_PER_FT
            # Rewritten once the altitude has moved 5 cm: the wind is off by at most
            # 0.05 m x its shear (5e-4 m/s for 10 m/s per km), and level flight costs nothing.
            if not abs(z_m - self._wind_z_m) < _PROFILE_STEP_M:
                wn, we = interpolate_profile(self._profile, z_m) if self._profile else w.steady_ne_mps(z_m)
                n["atmosphere/wind-north-fps"].set_double_value(wn * FT_PER_M)
                n["atmosphere/wind-east-fps"].set_double_value(we * FT_PER_M)
                n["atmosphere/wind-down-fps"].set_double_value(0.0)
                self._wind_z_m = z_m
            self._wind_set = True
        if not w.gusts:
            return
        t = self._t()
        if t < self._gust_next_s - 1e-9:
            return
        # Gusts begun and not yet passed; each is crossed at the airspeed it met the vehicle at.
        gn = ge = gd = 0.0
        live = self._gust_live
        for k in list(live):
            g = w.gusts[k]
            if t < g.t_s - 1e-9:
                continue
            v = self._gust_speed[k]
            if v is None:
                v = self._gust_speed[k] = max(self._node["velocities/vt-fps"].get_double_value() * M_PER_FT, 1.0)
            if t > g.end_s(v) + 1e-9:
                live.remove(k)
                continue
            a, b, c = g.velocity_ned_mps(t, v)
            gn, ge, gd = gn + a, ge + b, gd + c
        n["atmosphere/gust-north-fps"].set_double_value(gn * FT_PER_M)
        n["atmosphere/gust-east-fps"].set_double_value(ge * FT_PER_M)
        n["atmosphere/gust-down-fps"].set_double_value(gd * FT_PER_M)
        if not live:
            self._gust_next_s = math.inf
        elif all(self._gust_speed[k] is None for k in live):  # none blowing: sleep till the next
            self._gust_next_s = min(w.gusts[k].t_s for k in live)

    def wind_ned_mps(self) -> np.ndarray:
        """The air's velocity at the vehicle now (steady + gust + turbulence, JSBSim's total), NED, m/s (3,)."""
        f = self._fdm
        return np.array([f["atmosphere/total-wind-north-fps"], f["atmosphere/total-wind-east-fps"],
                         f["atmosphere/total-wind-down-fps"]]) * M_PER_FT

    def _start_engines(self) -> None:
        """Engines running at the initial condition (piston engines: mixture rich, both magnetos)."""
        fdm = self._fdm
        pm = fdm.get_property_manager()
        for prop, value in (("fcs/mixture-cmd-norm", 1.0), ("propulsion/magneto_cmd", 3.0)):
            if pm.hasNode(prop):
                fdm[prop] = value
        fdm["propulsion/set-running"] = -1

    def _trim(self, speed_mps: float, wind: tuple[float, tuple[float, float]] | None = None) -> None:
        """Trim in straight level flight at the initial condition.

        Aircraft with JSBSim engines use JSBSim's full trim (it also brings the
        engines to steady state). An aircraft without engines (the UAV's motor is an
        algebraic external force) gives JSBSim's trim no throttle to move, so it is
        trimmed here: angle of attack, sideslip and the four controls zero the six
        body accelerations, each evaluation a JSBSim ``run_ic``.

        ``wind = (course_rad, (wind_north_mps, wind_east_mps))``: trimmed in that steady
        wind, at airspeed ``speed_mps`` along the ground course (see
        :meth:`_set_ic_in_wind`); None: the calm-air trim, unchanged.
        """
        fdm = self._fdm
        where = f"{self.source.xml_path}"
        if self._has_engines:
            try:
                fdm.run_ic()
                fdm.do_trim(1)
            except (jsbsim.TrimFailureError, jsbsim.BaseError, RuntimeError):
                raise AircraftError(where, None, f"no level trim at {speed_mps:g} m/s") from None
            return
        fdm.set_trim_status(True)  # actuators follow their commands at dt = 0

        def residual(x: np.ndarray) -> list[float]:
            if wind is None:
                fdm["ic/alpha-rad"], fdm["ic/beta-rad"] = x[0], x[1]
            else:
                self._set_ic_in_wind(x[0], x[1], speed_mps, wind[0], wind[1])
            for prop, value in zip(_CONTROL_PROPS, x[2:]):
                fdm[prop] = value
            fdm.run_ic()
            return [fdm["accelerations/udot-ft_sec2"] * M_PER_FT, fdm["accelerations/vdot-ft_sec2"] * M_PER_FT,
                    fdm["accelerations/wdot-ft_sec2"] * M_PER_FT, fdm["accelerations/pdot-rad_sec2"],
                    fdm["accelerations/qdot-rad_sec2"], fdm["accelerations/rdot-rad_sec2"]]

        try:
            sol = least_squares(residual, [0.05, 0.0, 0.5, 0.0, 0.0, 0.0],
                                bounds=([-0.3, -0.3, 0.0, -1.0, -1.0, -1.0], [0.4, 0.3, 1.0, 1.0, 1.0, 1.0]),
                                x_scale=[0.1, 0.1, 0.3, 0.3, 0.3, 0.3], xtol=1e-12, ftol=1e-12)
            res = residual(sol.x)
        finally:
            fdm.set_trim_status(False)
        if not np.all(np.isfinite(res)) or max(abs(r) for r in res) > 1e-4:
            raise AircraftError(where, None, f"no level trim at {speed_mps:g} m/s "
                                f"(residual {max(abs(r) for r in res):.2g})")

    # -- running ----------------------------------------------------------------------
    def set_setpoints(self, sp: Setpoints) -> None:
        """Give the autopilot new setpoints (checked against the airframe's envelope)."""
        self.gains.envelope.check(sp, f"{self.aircraft} setpoint")
        fdm = self._fdm
        fdm["ap/setpoint/vt-fps"] = sp.speed_mps * FT_PER_M
        fdm["ap/setpoint/course-rad"] = math.atan2(math.sin(sp.heading_rad), math.cos(sp.heading_rad))
        fdm["ap/setpoint/h-sl-ft"] = -sp.z_m * FT_PER_M
        self.setpoints = sp

    def advance(self, n_steps: int) -> str:
        """Integrate ``n_steps`` FDM steps; stop early on ground contact or NaN.

        With the ground out of reach for the whole stretch (:meth:`ground_out_of_reach`) no
        step can touch it, so the steps run without the per-step check, and a non-finite state
        (which stays so) is caught at the end of the stretch rather than at its step, as in
        :meth:`advance_recording`.

        Returns
        -------
        str
            The vehicle status: ``"flying"``, ``"ground_contact"`` or ``"non_finite"``.
            Once not flying, further calls do nothing.
        """
        if self.status != FLYING:
            return self.status
        run = self._fdm.run
        gear = self._node["forces/fbz-gear-lbs"].get_double_value
        agl = self._node["position/h-agl-ft"].get_double_value
        clear = self._clear_ft
        update = self._step_update()
        # The test costs two property reads: worth it over a stretch, not for a single step.
        if n_steps > 1 and self.ground_out_of_reach(n_steps / self.rate_hz):
            self._run_unchecked(n_steps, update)
            if not math.isfinite(agl()):
                self.status = NON_FINITE
            return self.status
        # Every step: ground contact (a gear force) or the ground passed or NaN ("not >" catches
        # it). Above _clear_ft no contact point can touch the ground, so the gear force is zero
        # there: one property read a step instead of two, and the same step stops the run.
        if update is None:  # the same loop without the weather's call: this is JSBSim's own inner loop
            for _ in range(n_steps):
                run()
                if not agl() > clear and (gear() != 0.0 or not agl() > 0.0):
                    self.status = NON_FINITE if not math.isfinite(agl()) else GROUND_CONTACT
                    break
            return self.status
        for _ in range(n_steps):
            update()
            run()
            if not agl() > clear and (gear() != 0.0 or not agl() > 0.0):
                self.status = NON_FINITE if not math.isfinite(agl()) else GROUND_CONTACT
                break
        return self.status

    def advance_recording(self, n_steps: int, every: int) -> list[VehicleState]:
        """:meth:`advance` ``n_steps`` in bursts of ``every`` steps, the state after each burst.

        One vehicle flown a long stretch on its own keeps JSBSim's working set in the caches,
        where vehicles taking turns every few steps evict each other's (and the mission's Python
        work between the turns evicts them all). The states are those :meth:`state` gives at
        the same steps. With the ground out of reach for the whole stretch
        (:meth:`ground_out_of_reach`) the steps need no ground check: a non-finite state stops
        the stretch at the end of its burst rather than at its step.

        Returns
        -------
        list of VehicleState
            ``n_steps // every`` states, fewer if the vehicle stopped flying (:attr:`status` says why).
        """
        out = []
        if self.status != FLYING:
            return out
        if not self.ground_out_of_reach(n_steps / self.rate_hz):
            for _ in range(n_steps // every):
                if self.advance(every) != FLYING:
                    break
                out.append(self.state())
            return out
        # The ground out of reach all the way: no contact point can touch it, so no step needs
        # :meth:`advance`'s ground check; a non-finite state (which stays so) is caught at the end
        # of its burst.
        agl = self._node["position/h-agl-ft"].get_double_value
        update = self._step_update()
        for _ in range(n_steps // every):
            self._run_unchecked(every, update)
            if not math.isfinite(agl()):
                self.status = NON_FINITE
                break
            out.append(self.state())
        return out

    def _step_update(self):
        """What must run before every FDM step, or None: in weather, the wind follows the altitude
        and the gusts the time, step by step (:meth:`_update_weather`)."""
        w = self.weather
        return None if w is None or not (w.varies_with_altitude or w.gusts) else self._update_weather

    def _run_unchecked(self, n_steps: int, update) -> None:
        """``n_steps`` FDM steps without any check (``update`` before each, if not None): where the
        ground is out of reach (:meth:`ground_out_of_reach`)."""
        run = self._fdm.run
        if update is None:  # JSBSim's own inner loop
            for _ in range(n_steps):
                run()
        else:
            for _ in range(n_steps):
                update()
                run()

    def ground_out_of_reach(self, duration_s: float) -> bool:
        """Whether no contact point can reach the ground within ``duration_s``, whatever the autopilot does.

        The CG would have to fall below the gear clearance height (see :meth:`_gear_clear_ft`): a
        fall from the current speed at 3 g downward the whole time (a dive beyond any the autopilot's
        bank and pitch limits allow) covers ``v T + 1.5 g T^2``.
        """
        agl_m = self._node["position/h-agl-ft"].get_double_value() * M_PER_FT
        v = self._node["velocities/vt-fps"].get_double_value() * M_PER_FT
        fall = abs(v) * duration_s + 1.5 * 9.80665 * duration_s**2
        return agl_m - self._clear_ft * M_PER_FT > fall  # False for NaN

    @property
    def t_s(self) -> float:
        return self._node["simulation/sim-time-sec"].get_double_value()

    def state(self) -> VehicleState:
        """The current state (see :class:`VehicleState`)."""
        t, lat, lon, h, vn_f, ve_f, vd_f, vt, phi, theta, psi, thr = [g() for g in self._getters]
        x, y = geodetic_to_ned(lat, lon)
        vn, ve = vn_f * M_PER_FT, ve_f * M_PER_FT
        return VehicleState(t, x, y, -h * M_PER_FT, vn, ve, vd_f * M_PER_FT, math.hypot(vn, ve), math.atan2(ve, vn),
                            vt * M_PER_FT, phi, theta, psi, thr)

    def __getitem__(self, prop: str) -> float:
        """Raw JSBSim property read, for diagnostics and tests (JSBSim units)."""
        return self._fdm[prop]

    def __setitem__(self, prop: str, value: float) -> None:
        """Raw JSBSim property write (JSBSim units); the property must exist."""
        if not self._fdm.get_property_manager().hasNode(prop):
            raise AircraftError(str(self.source.xml_path), prop, "no such property")
        self._fdm[prop] = value


def probe(name: str) -> int:
    """Subprocess body of :func:`flightsim.flight.aircraft.vet`: load, trim, fly 2 s, destroy."""
    try:
        v = Vehicle(name, [0.0, 0.0, -500.0], 0.0, _probe_speed(name), seed=1, vet=False)
        v.advance(int(2.0 * v.rate_hz))
        s = v.state()
        if not all(math.isfinite(getattr(s, f)) for f in VehicleState.__slots__):
            print("flightsim-probe: non-finite state after 2 s of flight")
            return 1
        del v
        gc.collect()  # a bad model can abort here, which the parent sees as a signal
    except Exception as exc:  # noqa: BLE001 - the parent process reports it
        print(f"flightsim-probe: {exc}")
        return 1
    print("flightsim-probe: ok")
    return 0


def _probe_speed(name: str) -> float:
    env = load_gains(aircraft_mod.resolve(name).gains_path).envelope
    return 0.5 * (env.speed_min_mps + env.speed_max_mps)


if __name__ == "__main__":
    sys.exit(probe(sys.argv[1]))
