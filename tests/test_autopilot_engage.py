"""The cheap form of the autopilot system keeps the behaviour of the switch-based one.

``aircraft/systems/flightsim_autopilot.xml`` writes the surface and throttle commands
from a last channel that JSBSim runs only while ``ap/engaged`` is set, and the inner
loops' integrators read ``ap/reset-hold``, which ``Vehicle.reset`` writes together with
``ap/engaged``. These tests pin the invariants that make that exact.
"""

import xml.etree.ElementTree as ET

import pytest

from flightsim.flight.aircraft import PROJECT_AIRCRAFT
from flightsim.flight.vehicle import Vehicle

SYSTEM = PROJECT_AIRCRAFT / "systems" / "flightsim_autopilot.xml"
COMMANDS = ("throttle", "elevator", "aileron", "rudder")


def test_engage_channel_is_last_gated_and_stateless():
    channels = ET.parse(SYSTEM).getroot().findall("channel")
    engage = channels[-1]
    assert engage.get("name") == "Engage" and engage.get("execute") == "ap/engaged"
    assert engage.get("execrate") is None
    # Skipped while disengaged (trim): it must hold no state the trim's run_ic would advance.
    assert {c.tag for c in engage} == {"fcs_function"}
    outputs = sorted(o.text.strip() for c in engage for o in c.findall("output"))
    assert outputs == sorted(f"fcs/{a}-cmd-norm" for a in COMMANDS)
    # ... and no other channel writes the commands.
    for ch in channels[:-1]:
        for c in ch:
            assert not [o for o in c.findall("output") if o.text.strip().startswith("fcs/")]
    triggers = {c.get("name"): c.findtext("trigger").strip() for ch in channels for c in ch.iter("pid")}
    assert triggers["ap/pitch-pi"] == triggers["ap/bank-cmd-rad"] == "ap/reset-hold"


@pytest.fixture(scope="module")
def uav():
    return Vehicle("uav", [0.0, 0.0, -400.0], 0.0, 22.0, seed=1)


def _assert_inner_integrators_zero(v):
    # With the integrator zeroed a PI is its proportional part alone (kp = 0 for the bank command).
    assert v["ap/pitch-pi"] == pytest.approx(v["ap/gain/pitch-kp"] * v["ap/pitch-error-rad"], rel=1e-15, abs=0.0)
    assert v["ap/bank-cmd-rad"] == 0.0


def test_reset_engages_with_the_inner_integrators_zeroed(uav):
    uav.reset(2)
    assert uav["ap/engaged"] == 1.0 and uav["ap/reset-hold"] == 0.0
    _assert_inner_integrators_zero(uav)  # zeroed through the trim
    uav.advance(8)
    for axis in COMMANDS:
        assert uav[f"fcs/{axis}-cmd-norm"] == uav[f"ap/{axis}-cmd"]


def test_disengaged_autopilot_leaves_the_commands_alone(uav):
    uav.reset(3)
    uav["ap/engaged"] = 0.0
    uav["ap/reset-hold"] = -1.0
    written = {"throttle": 0.61, "elevator": -0.023, "aileron": 0.004, "rudder": -0.002}
    for axis, value in written.items():
        uav[f"fcs/{axis}-cmd-norm"] = value
    uav.advance(10)
    for axis, value in written.items():
        assert uav[f"fcs/{axis}-cmd-norm"] == value
    _assert_inner_integrators_zero(uav)
