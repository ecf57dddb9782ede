"""Weather and airframe mismatch on real JSBSim: wind, course hold, gusts, turbulence seeds, scales, input."""

import math

import numpy as np
import pytest

from flightsim.errors import AircraftError, InputError
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import Vehicle, VehicleState
from flightsim.flight.weather import (
    CALM,
    SEVERITY_W20_MPS,
    Gust,
    Mismatch,
    Weather,
    mismatch_from_table,
    turbulence,
    weather_from_table,
)
from flightsim.io.fields import Table
from tests.conftest import fly

WEST_5 = Weather(wind_speed_mps=5.0, wind_from_deg=270.0)  # from the west: the air moves east at 5 m/s


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def rows(v, n_samples, steps=12):
    """Fly on the current setpoints; the states as an array (one row per sample)."""
    out = []
    for _ in range(n_samples):
        v.advance(steps)
        s = v.state()
        out.append([getattr(s, f) for f in VehicleState.__slots__])
    return np.array(out)


# --- the wind field --------------------------------------------------------------------

def test_wind_from_the_west_blows_east_and_shapes_follow_z():
    w = WEST_5
    assert w.wind_ned_mps(0.0, -400.0) == pytest.approx([0.0, 5.0, 0.0], abs=1e-12)
    assert w.wind_ned_mps(0.0, np.array([-100.0, -400.0])).shape == (2, 3)
    north = Weather(wind_speed_mps=3.0, wind_from_deg=0.0)
    assert north.wind_ned_mps(0.0, -1.0) == pytest.approx([-3.0, 0.0, 0.0], abs=1e-12)
    assert CALM.calm and not w.calm


def test_wind_profile_is_linear_in_z_between_points_and_constant_beyond():
    w = Weather(wind_profile=((-600.0, 8.0, 270.0), (-200.0, 2.0, 270.0)))
    got = w.wind_ned_mps(0.0, np.array([-100.0, -200.0, -400.0, -600.0, -900.0]))[:, 1]
    assert got == pytest.approx([2.0, 2.0, 5.0, 8.0, 8.0], abs=1e-12)


def test_gust_shape_is_one_minus_cosine_over_its_length_then_back():
    g = Gust(t_s=10.0, length_m=100.0, amplitude_mps=4.0, from_deg=180.0, updraft_mps=2.0)
    w = Weather(gusts=(g,))
    v_a = 20.0  # crossed at 20 m/s: peak 5 s after the start, gone 10 s after it
    for t, f in ((9.0, 0.0), (10.0, 0.0), (12.5, 0.5), (15.0, 1.0), (17.5, 0.5), (20.0, 0.0), (25.0, 0.0)):
        # from the south: the air moves north; the updraft is a negative NED down component
        assert w.wind_ned_mps(t, -400.0, airspeed_mps=v_a) == pytest.approx([4.0 * f, 0.0, -2.0 * f], abs=1e-12)
    assert w.wind_ned_mps(15.0, -400.0) == pytest.approx([0.0, 0.0, 0.0])  # drifting with the air: no gust
    held = Gust(t_s=0.0, length_m=100.0, amplitude_mps=4.0, from_deg=0.0, hold_m=200.0)
    assert [held.factor(x) for x in (100.0, 200.0, 300.0, 350.0, 400.0)] == pytest.approx([1, 1, 1, 0.5, 0])


# --- flying in a steady wind -----------------------------------------------------------

@pytest.mark.parametrize("name,speed", [("uav", 22.0), ("c172p", 50.0)])
def test_steady_wind_ground_speed_and_course_are_held_and_the_air_is_what_the_triangle_needs(name, speed):
    v = Vehicle(name, [0.0, 0.0, -400.0], 0.0, speed, seed=1, weather=WEST_5)
    # north at `speed` over the ground in a 5 m/s wind from the west: air velocity [speed, -5]
    air_speed = math.hypot(speed, 5.0)
    crab = math.degrees(math.atan2(5.0, speed))
    s0 = v.state()
    # trimmed in the wind: ground speed and ground course as asked, the nose crabbed into the wind
    assert s0.speed_xy_mps == pytest.approx(speed, abs=1e-3)
    assert s0.airspeed_mps == pytest.approx(air_speed, abs=1e-3)
    assert abs(math.degrees(s0.heading_rad)) < 0.01
    assert wrap_deg(math.degrees(s0.yaw_rad)) == pytest.approx(-crab, abs=0.2)
    states = fly(v, Setpoints(speed, 0.0, -400.0), 30.0, sample_s=0.5)
    for s in states:
        wind = v.wind_ned_mps()
        assert wind == pytest.approx([0.0, 5.0, 0.0], abs=1e-9)
        air = np.array([s.vn_mps, s.ve_mps, s.vd_mps]) - wind  # ground = air + wind
        assert np.linalg.norm(air) == pytest.approx(s.airspeed_mps, abs=1e-6)
        assert abs(math.degrees(s.heading_rad)) < 0.3  # course held, not heading
        assert s.speed_xy_mps == pytest.approx(speed, abs=0.25)  # ground speed held, not airspeed
        assert wrap_deg(math.degrees(s.yaw_rad)) == pytest.approx(-crab, abs=0.5)
    end = states[-1]
    assert abs(end.y_m) < 1.0  # no drift off the track...
    assert end.x_m == pytest.approx(30.0 * speed, rel=0.01)  # ...at the ground speed the plan asked for


def test_ground_speed_held_in_head_and_cross_wind_airspeed_floored_at_the_envelope_in_a_tail_wind():
    """The autopilot holds the ground speed while the airspeed that needs lies in the envelope
    ([19, 32] m/s for the UAV); a 5 m/s tail wind at 22 m/s would need 17 m/s, so the
    airspeed is held at 19 m/s and the ground speed is 24 m/s."""
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=WEST_5)
    for course_deg, ground_mps, air_mps in ((90.0, 24.0, 19.0), (180.0, 22.0, math.hypot(22.0, 5.0)),
                                            (270.0, 22.0, 27.0)):
        states = fly(v, Setpoints(22.0, math.radians(course_deg), -400.0), 40.0)
        late = states[-50:]
        assert max(abs(wrap_deg(math.degrees(s.heading_rad) - course_deg)) for s in late) < 1.0
        assert np.mean([s.airspeed_mps for s in late]) == pytest.approx(air_mps, abs=0.15)
        assert np.mean([s.speed_xy_mps for s in late]) == pytest.approx(ground_mps, abs=0.15)


def test_into_a_head_wind_the_airspeed_is_capped_at_the_envelope_top_in_flight():
    """30 m/s over the ground into a 5 m/s head wind needs 35 m/s of air: the hold stops at the
    UAV's 32 m/s top airspeed (the PI neither winds up nor overshoots it) and flies 27 m/s."""
    v = Vehicle("uav", [0.0, 0.0, -400.0], math.radians(270.0), 22.0, seed=1, weather=WEST_5)
    states = fly(v, Setpoints(30.0, math.radians(270.0), -400.0), 60.0)
    late = states[-100:]
    assert max(s.airspeed_mps for s in states) < 32.2
    assert np.mean([s.airspeed_mps for s in late]) == pytest.approx(32.0, abs=0.1)
    assert np.mean([s.speed_xy_mps for s in late]) == pytest.approx(27.0, abs=0.1)
    v.set_setpoints(Setpoints(22.0, math.radians(270.0), -400.0))  # back inside: the ground speed again
    late = fly(v, Setpoints(22.0, math.radians(270.0), -400.0), 40.0)[-100:]
    assert np.mean([s.speed_xy_mps for s in late]) == pytest.approx(22.0, abs=0.1)


def test_a_tail_wind_start_is_trimmed_at_the_lowest_airspeed_of_the_envelope():
    v = Vehicle("uav", [0.0, 0.0, -400.0], math.radians(90.0), 22.0, seed=1, weather=WEST_5)
    s0 = v.state()
    assert s0.airspeed_mps == pytest.approx(19.0, abs=1e-3)
    assert s0.speed_xy_mps == pytest.approx(24.0, abs=1e-3)


@pytest.mark.parametrize("wind_from_deg,start_deg,step_deg", [(0.0, 0.0, 30.0), (90.0, 90.0, 30.0),
                                                               (270.0, 0.0, -60.0)])
def test_course_answers_a_step_in_wind_as_in_calm_air(wind_from_deg, start_deg, step_deg):
    """The bank is commanded for the ground course's turn rate (V_g, crab), so G(z) holds in wind.

    With the calm-air bank (true airspeed) the course lagged or led the calm response
    by 3.6, 3.6 and 3.3 deg in these cases (the ground speed is 17..27 m/s at 22 m/s in 5 m/s)."""
    def course(weather):
        v = Vehicle("uav", [0.0, 0.0, -400.0], math.radians(start_deg), 22.0, seed=1, weather=weather)
        states = fly(v, Setpoints(22.0, math.radians(start_deg + step_deg), -400.0), 30.0)
        return np.array([wrap_deg(math.degrees(s.heading_rad) - start_deg) for s in states])

    calm, windy = course(None), course(Weather(wind_speed_mps=5.0, wind_from_deg=wind_from_deg))
    assert np.abs(windy - calm).max() < 1.5
    assert abs(windy[-1] - step_deg) < 0.5


def test_in_turbulence_the_ground_speed_is_held_and_the_airspeed_takes_the_gusts():
    """The plan moves the UAV by its ground velocity (eq. 11): in moderate turbulence the
    autopilot holds the ground speed (std 0.11 m/s here) while the airspeed takes the gusts
    (std 1.5 m/s), so in 120 s the UAV is where 22 m/s puts it, within 0.1 %."""
    w = Weather(wind_speed_mps=2.0, wind_from_deg=315.0, turbulence=turbulence("milspec", severity="moderate"))
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=w, turbulence_seed=5)
    states = fly(v, Setpoints(22.0, 0.0, -400.0), 120.0)
    ground = np.array([s.speed_xy_mps for s in states])
    air = np.array([s.airspeed_mps for s in states])
    assert ground.std() < 0.25 and abs(ground.mean() - 22.0) < 0.05
    assert air.std() > 4.0 * ground.std()
    t = states[-1].t_s - states[0].t_s
    assert (states[-1].x_m - states[0].x_m) / t == pytest.approx(22.0, rel=1e-3)


def test_wind_follows_the_altitude_profile_as_the_vehicle_climbs():
    w = Weather(wind_profile=((-600.0, 8.0, 270.0), (-300.0, 2.0, 250.0)))
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=w)
    v.set_setpoints(Setpoints(22.0, 0.0, -550.0))
    zs = []
    for _ in range(500):  # 50 s
        z_before = v.state().z_m
        v.advance(12)
        # the wind of the last step is the profile at the altitude that step began from
        z_last = z_before + (v.state().z_m - z_before) * 11 / 12
        assert v.wind_ned_mps() == pytest.approx(w.steady_ned_mps(z_last), abs=2e-3)
        zs.append(v.state().z_m)
    assert min(zs) < -500.0  # it did climb through the profile


# --- gusts ------------------------------------------------------------------------------

def test_cross_gust_blows_in_the_one_minus_cosine_shape_and_the_aircraft_crabs_with_it():
    g = Gust(t_s=2.0, length_m=110.0, amplitude_mps=5.0, from_deg=90.0)  # from the east, across a northbound track
    w = Weather(gusts=(g,))
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=w)
    dt = 1.0 / v.rate_hz
    t, wind, yaw = [], [], []
    for _ in range(int(13.0 * v.rate_hz)):
        v.advance(1)
        s = v.state()
        t.append(s.t_s - dt)  # the step just flown began here
        wind.append(v.wind_ned_mps())
        yaw.append(wrap_deg(math.degrees(s.yaw_rad)))
    t, wind, yaw = np.array(t), np.array(wind), np.array(yaw)
    v0 = v._gust_speed[0]  # the airspeed the gust is crossed at
    assert v0 == pytest.approx(22.0, abs=0.2)
    expected = np.array([w.wind_ned_mps(tk, -400.0, airspeed_mps=v0) for tk in t])
    assert np.abs(wind - expected).max() < 1e-9  # JSBSim flies in exactly that air
    t_peak = g.t_s + g.length_m / v0
    assert t[np.argmin(wind[:, 1])] == pytest.approx(t_peak, abs=dt)
    assert wind[:, 1].min() == pytest.approx(-5.0, abs=1e-3)
    # holding its ground course, the aircraft turns its nose into the gust: crab asin(v_gust / V)
    crab = np.degrees(np.arcsin(-expected[:, 1] / v0))
    assert np.abs(yaw - crab).max() < 1.5
    assert t[np.argmax(yaw)] == pytest.approx(t_peak, abs=0.5)
    assert yaw.max() == pytest.approx(math.degrees(math.asin(5.0 / v0)), abs=0.5)
    assert abs(yaw[-1]) < 0.3  # and back on its nose when it has passed


def test_updraft_gust_lifts_the_aircraft_while_it_blows():
    w = Weather(gusts=(Gust(t_s=1.0, length_m=60.0, amplitude_mps=0.0, updraft_mps=3.0),))
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=w)
    calm = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1)
    a, b = rows(v, 40), rows(calm, 40)  # 4 s
    rise = b[:, 3] - a[:, 3]  # positive: higher than in calm air
    assert rise.max() > 0.5
    assert abs(a[:, 1][-1] - b[:, 1][-1]) < 1.0  # nothing sideways


# --- turbulence ---------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["milspec", "tustin"])
def test_turbulence_streams_are_per_vehicle_and_reproducible(model):
    w = Weather(wind_speed_mps=3.0, wind_from_deg=270.0, turbulence=turbulence(model, "moderate"))

    def make(ts):
        return Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=w, turbulence_seed=ts)

    a1, a2, b = make(101), make(101), make(102)
    ra, winds = [], []
    for _ in range(100):  # interleaved: the streams do not share a generator
        for v in (a1, a2, b):
            v.advance(12)
        s = a1.state()
        ra.append([getattr(s, f) for f in VehicleState.__slots__])
        winds.append(a1.wind_ned_mps())
    ra = np.array(ra)
    sa2 = a2.state()
    assert np.array([getattr(sa2, f) for f in VehicleState.__slots__]).tobytes() == ra[-1].tobytes()
    sb = b.state()
    assert math.dist((sb.x_m, sb.y_m, sb.z_m), (ra[-1][1], ra[-1][2], ra[-1][3])) > 0.1
    gust = np.array(winds) - [0.0, 3.0, 0.0]
    assert np.all(gust.std(axis=0) > 0.2)  # turbulence is on
    assert np.all(gust.std(axis=0) < 3.0)
    # a reset replays its own stream (to round-off: a reset's trim starts from the IC
    # the last flight left, in calm air too, see test_autopilot.test_reset_restores_the_initial_trim)
    a1.reset(1)
    first = rows(a1, 50)
    a1.reset(1)
    assert np.abs(rows(a1, 50) - first).max() < 1e-6
    assert np.abs(first[:, 3] - ra[:50, 3]).max() < 1e-6


def test_same_turbulence_seed_same_trajectory_bytes_in_fresh_vehicles():
    w = Weather(turbulence=turbulence("milspec", severity=6))
    runs = [rows(Vehicle("uav", [0.0, 0.0, -400.0], 0.3, 22.0, seed=1, weather=w, turbulence_seed=7), 60)
            for _ in range(2)]
    assert runs[0].tobytes() == runs[1].tobytes()


def test_severity_and_20ft_wind_each_imply_the_other():
    assert turbulence("milspec", "light") == turbulence("milspec", 3)
    assert turbulence("milspec", 4).wind_20ft_mps == pytest.approx(30.0 * 1852 / 3600)
    assert turbulence("tustin", wind_20ft_mps=SEVERITY_W20_MPS[6]).severity == 6


# --- calm air is untouched ------------------------------------------------------------------

def test_calm_weather_and_nominal_mismatch_fly_exactly_as_none():
    def traj(**kw):
        v = Vehicle("uav", [0.0, 0.0, -400.0], 0.3, 22.0, seed=1, **kw)
        v.set_setpoints(Setpoints(24.0, 1.0, -420.0))
        return rows(v, 40, steps=24)

    ref = traj()
    assert traj(weather=CALM).tobytes() == ref.tobytes()
    assert traj(weather=Weather(gusts=(Gust(1.0, 50.0, 0.0, 0.0),))).tobytes() == ref.tobytes()
    assert traj(mismatch=Mismatch()).tobytes() == ref.tobytes()


# --- airframe mismatch -------------------------------------------------------------------------

def _trim(mismatch):
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, mismatch=mismatch)
    return v["fcs/throttle-cmd-norm"], v["aero/alpha-rad"], v["inertia/weight-lbs"], v


def test_mismatch_moves_the_trim_the_expected_way_and_it_holds():
    thr0, alpha0, w0, _ = _trim(None)
    thr, alpha, w, _ = _trim(Mismatch(drag_scale=1.3))
    assert thr > thr0 + 0.02 and w == pytest.approx(w0)
    thr, alpha, w, v = _trim(Mismatch(mass_scale=1.2))
    assert w == pytest.approx(1.2 * w0) and alpha > alpha0 + math.radians(1.0) and thr > thr0
    assert _trim(Mismatch(mass_scale=0.8))[2] == pytest.approx(0.8 * w0)
    assert _trim(Mismatch(thrust_scale=1.2))[0] < thr0 - 0.01
    # trimmed for real: the heavier aircraft holds speed and height on its own
    v["ap/engaged"] = 0
    v.advance(int(5 * v.rate_hz))
    s = v.state()
    assert s.airspeed_mps == pytest.approx(22.0, abs=0.05) and abs(s.vd_mps) < 0.05
    # and a reset keeps the mismatch
    v.reset(1)
    assert v["inertia/weight-lbs"] == pytest.approx(1.2 * w0)


def test_mismatch_needs_an_airframe_that_exposes_it():
    with pytest.raises(AircraftError, match="mismatch"):
        Vehicle("c172p", [0.0, 0.0, -400.0], 0.0, 50.0, seed=1, mismatch=Mismatch(drag_scale=1.3))


def test_wind_stronger_than_the_top_airspeed_across_the_course_is_refused():
    # 25 m/s across is flown (crabbed at the 32 m/s top airspeed, 20.0 m/s over the ground); 35 m/s cannot be
    v = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=Weather(wind_speed_mps=25.0, wind_from_deg=90.0))
    assert v.state().airspeed_mps == pytest.approx(32.0, abs=1e-3)
    assert v.state().speed_xy_mps == pytest.approx(math.sqrt(32.0 ** 2 - 25.0 ** 2), abs=1e-3)
    with pytest.raises(AircraftError, match="cross wind"):
        Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1, weather=Weather(wind_speed_mps=35.0, wind_from_deg=90.0))


# --- input -----------------------------------------------------------------------------------

def wind(d):
    return weather_from_table(Table(d, "s.toml", "wind"))


def test_wind_table_reads_every_key():
    w = wind({"speed_mps": 5.0, "from_deg": 270.0, "drift_objects": True,
              "gust": [{"t_s": 30.0, "length_m": 120.0, "amplitude_mps": 4.0, "from_deg": 180.0,
                        "updraft_mps": 1.0, "hold_m": 20.0}],
              "turbulence": {"model": "tustin", "severity": "moderate", "wind_20ft_mps": 10.0}})
    assert w == Weather(5.0, 270.0, (), (Gust(30.0, 120.0, 4.0, 180.0, 1.0, 20.0),),
                        turbulence("tustin", 4, 10.0), True)
    p = wind({"profile": [{"z_m": -100.0, "speed_mps": 3.0, "from_deg": 250.0},
                          {"z_m": -600.0, "speed_mps": 8.0, "from_deg": 280.0}]})
    assert p.wind_profile == ((-600.0, 8.0, 280.0), (-100.0, 3.0, 250.0))
    assert wind({}).calm
    assert mismatch_from_table(Table({"mass_scale": 1.2, "drag_scale": 1.3}, "s.toml", "uav[0].mismatch")) \
        == Mismatch(1.2, 1.3, 1.0)


def test_the_documented_wind_table_parses_with_the_profile_too():
    import tomllib

    from flightsim.flight import weather as weather_mod

    doc = weather_mod.weather_from_table.__doc__
    block = doc[doc.index("        [wind]\n"):doc.index("    Raises")]
    text = "\n".join(line[8:] for line in block.splitlines())
    w = weather_from_table(Table(tomllib.loads(text)["wind"], "doc.toml", "wind"))
    assert w.wind_speed_mps == 5.0 and len(w.gusts) == 1 and w.turbulence.severity == 4
    uncommented = "\n".join(line.replace("# ", "", 1) if "profile" in line or "z_m =" in line or line.strip() == "# ]"
                             else line for line in text.splitlines() if not line.startswith(("speed_mps = 5", "from_deg = 270")))
    p = weather_from_table(Table(tomllib.loads(uncommented)["wind"], "doc.toml", "wind"))
    assert len(p.wind_profile) == 2


@pytest.mark.parametrize("data,field", [
    ({"speed_mps": 61.0}, "wind.speed_mps"),
    ({"speed_mps": -1.0}, "wind.speed_mps"),
    ({"from_deg": 400.0}, "wind.from_deg"),
    ({"spead_mps": 5.0}, "wind.spead_mps"),
    ({"speed_mps": 5.0, "profile": [{"z_m": -1.0, "speed_mps": 1.0, "from_deg": 0.0}]}, "wind.profile"),
    ({"profile": [{"z_m": -1.0, "speed_mps": 99.0, "from_deg": 0.0}]}, "wind.profile[0].speed_mps"),
    ({"profile": [{"z_m": -1.0, "speed_mps": 1.0, "from_deg": 0.0},
                  {"z_m": -1.0, "speed_mps": 2.0, "from_deg": 0.0}]}, "wind.profile[1].z_m"),
    ({"turbulence": {"severity": 8}}, "wind.turbulence.severity"),
    ({"turbulence": {"severity": 0}}, "wind.turbulence.severity"),
    ({"turbulence": {"severity": "mild"}}, "wind.turbulence.severity"),
    ({"turbulence": {"model": "dryden", "severity": 3}}, "wind.turbulence.model"),
    ({"turbulence": {"wind_20ft_mps": 41.0}}, "wind.turbulence.wind_20ft_mps"),
    ({"turbulence": {}}, "wind.turbulence"),
    ({"turbulence": {"severity": 3, "seed": 4}}, "wind.turbulence.seed"),
    ({"gust": [{"t_s": 1.0, "length_m": 0.0, "amplitude_mps": 3.0, "from_deg": 0.0}]}, "wind.gust[0].length_m"),
    ({"gust": [{"t_s": 1.0, "length_m": -5.0, "amplitude_mps": 3.0, "from_deg": 0.0}]}, "wind.gust[0].length_m"),
    ({"gust": [{"t_s": 1.0, "length_m": 5001.0, "amplitude_mps": 3.0, "from_deg": 0.0}]}, "wind.gust[0].length_m"),
    ({"gust": [{"t_s": 1.0, "length_m": 50.0, "amplitude_mps": 31.0, "from_deg": 0.0}]},
     "wind.gust[0].amplitude_mps"),
    ({"gust": [{"t_s": 1.0, "length_m": 50.0, "amplitude_mps": 3.0}]}, "wind.gust[0].from_deg"),
    ({"gust": [{"t_s": -1.0, "length_m": 50.0, "amplitude_mps": 3.0, "from_deg": 0.0}]}, "wind.gust[0].t_s"),
    ({"gust": [{"t_s": 1.0, "length_m": 50.0, "amplitude_mps": 3.0, "from_deg": 0.0, "lenght_m": 3}]},
     "wind.gust[0].lenght_m"),
    ({"drift_objects": "yes"}, "wind.drift_objects"),
])
def test_bad_wind_is_a_one_line_error_naming_the_field(data, field):
    with pytest.raises(InputError) as exc:
        wind(data)
    msg = str(exc.value)
    assert msg.startswith(f"s.toml: {field}: ")
    assert "\n" not in msg


@pytest.mark.parametrize("data,field", [
    ({"mass_scale": 0.0}, "mass_scale"),
    ({"drag_scale": -1.0}, "drag_scale"),
    ({"thrust_scale": 5.5}, "thrust_scale"),
    ({"drag_scale": "big"}, "drag_scale"),
    ({"lift_scale": 1.1}, "lift_scale"),
])
def test_bad_mismatch_is_a_one_line_error_naming_the_field(data, field):
    with pytest.raises(InputError) as exc:
        mismatch_from_table(Table(data, "s.toml", "uav[1].mismatch"))
    assert str(exc.value).startswith(f"s.toml: uav[1].mismatch.{field}: ")
