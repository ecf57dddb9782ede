"""The UAV airframe: trim envelope, stall, climb, coordinated turn; loading rules."""

import math

import numpy as np
import pytest

from flightsim.errors import AircraftError
from flightsim.flight import aircraft
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import Vehicle
from tests.conftest import fly


@pytest.mark.parametrize("speed", [19.0, 22.0, 26.0, 30.0])
def test_uav_trims_in_level_flight(speed):
    v = Vehicle("uav", [0, 0, -400], 0.0, speed, seed=1)
    s0 = v.state()
    assert s0.airspeed_mps == pytest.approx(speed, abs=1e-6)
    v["ap/engaged"] = 0  # open loop: a true trim holds on its own
    v.advance(int(5 * v.rate_hz))
    s = v.state()
    assert abs(s.airspeed_mps - speed) < 0.05
    assert abs(s.vd_mps) < 0.05
    assert abs(math.degrees(s.roll_rad)) < 0.2


def test_uav_stalls_in_a_plausible_band():
    """The lift curve JSBSim evaluates peaks at a plausible angle and C_L,max."""
    alphas, cl = _lift_curve()
    i = int(np.argmax(cl))
    cl_max = float(cl[i])
    v_stall = math.sqrt(2 * 11.0 * 9.80665 / (1.225 * 0.55 * cl_max))
    assert 10.0 < math.degrees(alphas[i]) < 18.0
    assert 1.0 < cl_max < 1.6
    assert 12.0 < v_stall < 17.0
    assert cl[-1] < 0.8 * cl_max  # lift collapses past the stall
    # and below the stall speed there is no level trim at all
    with pytest.raises(AircraftError, match="no level trim"):
        Vehicle("uav", [0, 0, -400], 0.0, 0.9 * v_stall, seed=1)


def _lift_curve():
    """C_L(alpha) evaluated by JSBSim from the model's own functions."""
    v = Vehicle("uav", [0, 0, -400], 0.0, 22.0, seed=1)
    alphas = np.radians(np.arange(0.0, 25.0, 0.25))
    cls = []
    for a in alphas:
        v._fdm["ic/alpha-rad"] = a
        v._fdm["fcs/elevator-cmd-norm"] = 0.0
        v._fdm.set_trim_status(True)
        v._fdm.run_ic()
        v._fdm.set_trim_status(False)
        q_s = v["aero/qbar-psf"] * v["metrics/Sw-sqft"]
        cls.append(v["aero/force/uav/lift-alpha"] / q_s)
    return alphas, np.array(cls)


def test_uav_climbs_2mps_at_full_power_from_cruise():
    v = Vehicle("uav", [0, 0, -400], 0.0, 22.0, seed=1)
    # Ask for far more climb than the airframe can give: the speed loop then sits at
    # full throttle holding cruise airspeed, and the climb rate is what it sustains.
    v["ap/limit/climb-fps"] = 30.0  # let the climb-rate loop ask for more than it can get
    v["ap/limit/pitch-up-rad"] = math.radians(25.0)
    states = fly(v, Setpoints(22.0, 0.0, -1500.0), 40.0)
    late = states[-100:]
    climb = -np.mean([s.vd_mps for s in late])
    speed = np.mean([s.airspeed_mps for s in late])
    assert np.mean([s.throttle_norm for s in late]) > 0.99
    assert speed > 19.0
    assert climb >= 2.0


def test_uav_flies_a_coordinated_30_degree_turn():
    v = Vehicle("uav", [0, 0, -400], 0.0, 22.0, seed=1)
    v.set_setpoints(Setpoints(22.0, math.radians(179.0), -400.0))
    betas, rolls, zs = [], [], []
    for _ in range(40):
        v.advance(12)
        s = v.state()
        if 3.0 < s.t_s < 9.0:  # established in the turn
            betas.append(abs(math.degrees(v["aero/beta-rad"])))
            rolls.append(math.degrees(s.roll_rad))
            zs.append(s.z_m)
    assert np.mean(rolls) == pytest.approx(30.0, abs=1.5)
    assert max(betas) < 2.0  # coordinated: sideslip small
    assert max(abs(z + 400.0) for z in zs) < 3.0


def test_uav_loads_without_the_jsbsim_package_files():
    src = aircraft.resolve("uav")
    pkg = aircraft.jsbsim_root().resolve()
    for p in (src.aircraft_path, src.systems_path, src.xml_path, src.gains_path):
        assert pkg not in p.resolve().parents


def test_package_aircraft_loads_by_name_with_its_own_gains():
    src = aircraft.resolve("c172p")
    assert src.origin == "jsbsim"
    assert "flightsim_autopilot" in src.xml_path.read_text()
    original = aircraft.jsbsim_root() / "aircraft" / "c172p" / "c172p.xml"
    assert "flightsim_autopilot" not in original.read_text()
    assert src.gains_path == aircraft.PROJECT_AIRCRAFT / "c172p" / "autopilot.toml"
