"""Closed-loop step responses of the autopilot on real JSBSim, for both airframes."""

import math

import numpy as np
import pytest

from flightsim.flight.autopilot import Setpoints
from tests.conftest import CRUISE, fly, settle_time

AIRFRAMES = ["uav", "c172p"]


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("name", AIRFRAMES)
def test_speed_step(vehicles, name):
    v = vehicles(name)
    v0 = CRUISE[name]
    states = fly(v, Setpoints(v0 + 3.0, 0.0, -400.0), 40.0)
    t = [s.t_s for s in states]
    ts = settle_time(t, [s.speed_xy_mps - (v0 + 3.0) for s in states], 0.5)
    assert ts < 30.0


@pytest.mark.parametrize("name", AIRFRAMES)
def test_heading_step_90(vehicles, name):
    v = vehicles(name)
    states = fly(v, Setpoints(CRUISE[name], math.radians(90.0), -400.0), 50.0)
    t = [s.t_s for s in states]
    ts = settle_time(t, [wrap_deg(math.degrees(s.heading_rad) - 90.0) for s in states], 2.0)
    assert ts < 40.0
    bank_limit = math.degrees(v.gains.bank_max_rad)
    # A proportional roll loop leaves a steady over-bank of about 1 deg in a held
    # turn (roll due to yaw rate); 1.5 deg is the allowance, not a loosened bound.
    assert max(abs(math.degrees(s.roll_rad)) for s in states) <= bank_limit + 1.5


@pytest.mark.parametrize("name", AIRFRAMES)
def test_heading_step_across_180_turns_the_short_way(vehicles, name):
    v = vehicles(name)
    fly(v, Setpoints(CRUISE[name], math.radians(170.0), -400.0), 45.0)
    states = fly(v, Setpoints(CRUISE[name], math.radians(-170.0), -400.0), 40.0)
    # Short way from 170 to -170 is a right turn through 180: heading never passes 90.
    hd = [math.degrees(s.heading_rad) for s in states]
    assert all(abs(h) > 150.0 for h in hd)
    assert min(math.degrees(s.roll_rad) for s in states) > -3.0  # no left bank
    assert abs(wrap_deg(hd[-1] + 170.0)) < 2.0


@pytest.mark.parametrize("name", AIRFRAMES)
def test_climb_50m(vehicles, name):
    v = vehicles(name)
    states = fly(v, Setpoints(CRUISE[name], 0.0, -450.0), 70.0)
    t = [s.t_s for s in states]
    z = np.array([s.z_m for s in states])
    ts = settle_time(t, z + 450.0, 2.0)
    overshoot = max(0.0, -(z.min() + 450.0))
    assert ts < 60.0
    assert overshoot <= 0.10 * 50.0


def test_reset_restores_the_initial_trim(vehicles):
    v = vehicles("uav")
    s0 = v.state()
    fly(v, Setpoints(25.0, 1.0, -420.0), 10.0)
    v.reset(1)
    s1 = v.state()
    assert s1.t_s == 0.0
    assert s1.x_m == pytest.approx(s0.x_m) and s1.z_m == pytest.approx(s0.z_m)
    assert s1.airspeed_mps == pytest.approx(s0.airspeed_mps)
    # integrators zeroed: the same flight again gives the same states
    a = fly(v, Setpoints(25.0, 1.0, -420.0), 5.0)
    v.reset(1)
    b = fly(v, Setpoints(25.0, 1.0, -420.0), 5.0)
    assert b[-1].x_m == pytest.approx(a[-1].x_m, abs=1e-6)
    assert b[-1].roll_rad == pytest.approx(a[-1].roll_rad, abs=1e-9)


def test_advance_recording_gives_the_states_of_advancing_in_bursts():
    # Flying one vehicle ahead of the rest (the mission's fly-ahead) must see the states that
    # advancing it burst by burst would: the same steps, the same numbers.
    from flightsim.flight.vehicle import Vehicle

    for z in (-400.0, -30.0):  # the ground out of reach (no ground check needed), and not
        a, b = (Vehicle("uav", [0.0, 0.0, z], 0.0, 22.0, seed=1) for _ in range(2))
        assert a.ground_out_of_reach(1.0) == (z < -100.0)
        for v in (a, b):
            v.set_setpoints(Setpoints(24.0, 0.6, z - 20.0))
        rec = a.advance_recording(120, 12)
        ref = []
        for _ in range(10):
            b.advance(12)
            ref.append(b.state())
        assert rec == ref and len(rec) == 10


def test_advance_over_a_stretch_flies_the_checked_steps():
    # Out of the ground's reach advance() skips its per-step check: the same steps, the same
    # numbers as stepping one at a time (always checked); within reach it checks every step.
    from flightsim.flight.vehicle import Vehicle

    for z in (-400.0, -30.0):
        a, b = (Vehicle("uav", [0.0, 0.0, z], 0.0, 22.0, seed=1) for _ in range(2))
        for v in (a, b):
            v.set_setpoints(Setpoints(24.0, 0.6, z - 20.0))
        assert a.advance(240) == "flying"
        for _ in range(240):
            b.advance(1)
        assert a.state() == b.state()


def test_advance_over_a_stretch_catches_a_non_finite_state_at_its_end():
    from flightsim.flight.vehicle import Vehicle

    a, b = (Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1) for _ in range(2))
    for v in (a, b):
        v["ap/setpoint/h-sl-ft"] = math.nan  # the altitude loop's command goes NaN, then the state
    assert a.ground_out_of_reach(1.0)
    assert a.advance(120) == "non_finite" and a.t_s == pytest.approx(1.0)  # caught at the stretch's end
    assert a.advance(120) == "non_finite" and a.t_s == pytest.approx(1.0)  # and nothing more is flown
    steps = 0
    while b.advance(1) == "flying":  # step by step: caught at its step
        steps += 1
    assert b.status == "non_finite" and steps < 120


def test_ground_out_of_reach_needs_the_height_of_a_dive():
    from flightsim.flight.vehicle import Vehicle

    high = Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1)
    low = Vehicle("uav", [0.0, 0.0, -30.0], 0.0, 22.0, seed=1)
    assert high.ground_out_of_reach(1.0) and high.ground_out_of_reach(2.0)
    assert not high.ground_out_of_reach(8.0)  # 22 m/s and 3 g for 8 s: 1.1 km
    assert not low.ground_out_of_reach(1.0)  # 30 m against 22 m + 15 m and the gear's clearance
