"""Scenario files: every setting read into its place, and each refusal naming the file, the field and
the problem (checked against what the file says, not against another reader)."""

import math
from pathlib import Path

import pytest

from flightsim.errors import InputError
from flightsim.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]

TEXT = """
name = "two-targets"
seed = 11
duration_s = 60.0
ts_s = 2.0
fdm_rate_hz = 120
log_dt_s = 0.5
cooperation = false

[origin]
lat_deg = 45.5
lon_deg = -73.6
alt_m = 120.0

[measurement]
sigma_m = [1.0, 2.0, 3.0]

[[uav]]
id = "uav1"
aircraft = "uav"
model = "{root}/identification/uav.json"
position_m = [0.0, 0.0, -400.0]
heading_deg = 30.0
speed_mps = 22.0
safety_radii_m = [12.0, 8.0, 6.0]
sensor_radii_m = [600.0, 550.0, 500.0]
comm_radii_m = [1600.0, 1500.0, 1400.0]
{uav_extra}

[[target]]
id = "t1"
model = "{root}/identification/target.json"
truth = "{truth}"
position_m = [2000.0, 0.0, -400.0]
radii_m = [25.0, 25.0, 25.0]
[[target.setpoint]]
t_s = 0.0
speed_mps = 1.0
heading_deg = 180.0
z_m = -400.0

[[target]]
id = "{t2}"
model = "{root}/identification/target.json"
truth = "{root}/identification/target-truth.json"
position_m = [0.0, 2000.0, -400.0]
radii_m = [25.0, 25.0, 25.0]
[[target.setpoint]]
t_s = 0.0
speed_mps = 1.0
heading_deg = 0.0
z_m = -400.0

{extra}
"""


def scenario(tmp_path, extra="", uav_extra="", t2="t2", truth=None, **replace):
    text = TEXT.format(root=ROOT, extra=extra, uav_extra=uav_extra, t2=t2,
                       truth=truth or f"{ROOT}/identification/target-truth.json")
    for k, v in replace.items():
        text = text.replace(k, v)
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_every_setting_is_read_into_its_place(tmp_path):
    extra = """
[mission]
policy = "visit-all"
order = ["t2", "t1"]
loiter_radius_m = 150.0
loiter_point_m = [100.0, 200.0, -350.0]
avoid_uavs = false
uav_priority = "mutual"

[comm]
loss = 0.25
latency_samples = 2

[estimation]
estimator = "detector"
start = "three"
"""
    sc = load_scenario(scenario(tmp_path, extra=extra, uav_extra='targets = ["t2"]'))
    assert (sc.name, sc.seed, sc.duration_s, sc.ts_s, sc.fdm_rate_hz, sc.log_dt_s, sc.cooperation) == (
        "two-targets", 11, 60.0, 2.0, 120.0, 0.5, False)
    assert tuple(sc.origin) == (45.5, -73.6, 120.0)
    assert tuple(sc.sigma_m) == (1.0, 2.0, 3.0)
    u = sc.uavs[0]
    assert tuple(u.position_m) == (0.0, 0.0, -400.0) and u.heading_rad == pytest.approx(math.radians(30.0))
    assert u.speed_mps == 22.0 and u.targets == ("t2",)
    assert tuple(u.safety.semi_axes_m) == (12.0, 8.0, 6.0)
    assert tuple(u.sensor.semi_axes_m) == (600.0, 550.0, 500.0)
    assert tuple(u.comm.semi_axes_m) == (1600.0, 1500.0, 1400.0)
    m = sc.mission
    assert (m.policy, m.order, m.avoid_uavs, m.uav_priority) == ("visit-all", ("t2", "t1"), False, "mutual")
    assert m.loiter_radius_m == 150.0 and tuple(m.loiter_point_m) == (100.0, 200.0, -350.0)
    assert (sc.comm.loss, sc.comm.latency_samples) == (0.25, 2)
    assert sc.estimation.track_options() == {"estimator": "detector", "start": "three"}
    assert [t.id for t in sc.targets] == ["t1", "t2"]
    # and the defaults when the tables are absent
    d = load_scenario(scenario(tmp_path))
    assert (d.mission.policy, d.mission.order, d.mission.avoid_uavs, d.mission.uav_priority) == (
        "visit-all", (), True, "order")
    assert d.uavs[0].targets is None and (d.comm.loss, d.comm.latency_samples) == (0.0, 0)
    assert d.estimation.track_options() == {}
    sa = load_scenario(scenario(tmp_path, extra='[mission]\npolicy = "assign"\n'))
    assert sa.mission.policy == "assign"


@pytest.mark.parametrize("kw, field, words", [
    ({"extra": '[mission]\npolicy = "assign"\norder = ["t1", "t2"]\n'}, "order", 'for policy = "visit-all"'),
    ({"extra": '[mission]\norder = ["t1"]\n'}, "order", "must list every target once: t1, t2"),
    ({"extra": '[mission]\norder = ["t1", "t3"]\n'}, "order[1]", "unknown target 't3'"),
    ({"extra": '[mission]\norder = "t1"\n'}, "order", "expected a list of target ids"),
    ({"uav_extra": 'targets = ["t9"]'}, "uav[0].targets[0]", "unknown target 't9'"),
    ({"uav_extra": 'targets = ["t1"]', "extra": '[mission]\npolicy = "assign"\n'}, "uav[0].targets",
     "for [mission] policy"),
    ({"uav_extra": "targets = []"}, "targets", "expected a non-empty list of target ids"),
    ({"t2": "uav1"}, "target[1].id", "duplicate id 'uav1'"),
    (dict(**{"log_dt_s = 0.5": "log_dt_s = 0.3"}), "log_dt_s", "must divide ts_s (2 s)"),
    (dict(**{"position_m = [0.0, 0.0, -400.0]": "position_m = [0.0, -400.0]"}), "position_m",
     "expected 3 numbers, got 2"),
    (dict(**{"alt_m = 120.0": "alt_m = 20000.0"}), "alt_m", ""),
    ({"extra": "[comm]\nloss = 1.0\n"}, "loss", "must be < 1"),
    ({"extra": "[planner]\nh_q = 3\n"}, "h_q", ""),
    ({"extra": "[comm]\nlatency = 3\n"}, "latency", ""),
    ({"truth": f"{ROOT}/identification/no-such-truth.json"}, "truth", ""),
    ({"truth": "jsbsim:no-such-aircraft"}, "target[0].truth", "no-such-aircraft"),
])
def test_a_bad_scenario_names_the_file_the_field_and_the_problem(tmp_path, kw, field, words):
    p = scenario(tmp_path, **kw)
    with pytest.raises(InputError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert str(p) in msg and field in msg and words in msg, msg
