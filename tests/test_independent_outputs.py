"""Output files against the vehicle state and hand-worked values, not against each other.

* the local NED <-> geodetic linearization of the vehicle, worked by hand at latitude 0;
* ``Vehicle.state`` against JSBSim's raw properties (feet, radians);
* the step-test CSV row, column by column, from a state built by hand;
* a short run's ``trajectories.csv`` against its own kinematics (finite differences of the
  positions give the speed and the course; the roll of a coordinated turn), the scenario's
  initial state, and ``measurements.csv`` against the true positions;
* the replay exports' geodetic points against a local-tangent-plane computation worked here
  from the WGS-84 radii (not pymap3d), and the KML's ``lon,lat,alt`` / ACMI ``lon|lat|alt`` order.
"""

import csv
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flightsim.flight import vehicle as vh
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.steptest import COLUMNS, row
from flightsim.flight.vehicle import VehicleState
from flightsim.mission.runner import TRAJ_COLUMNS, Mission
from flightsim.mission.scenario import load_scenario
from flightsim.study.export import geodetic, parse_acmi, write_acmi, write_kml

ROOT = Path(__file__).resolve().parents[1]
A = 6378137.0
E2 = 6.69437999014e-3
FT = 0.3048


def radii(lat_deg):
    """WGS-84 meridian and normal radii of curvature [m]."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    return A * (1 - E2) / (1 - E2 * s2) ** 1.5, A / math.sqrt(1 - E2 * s2)


def ltp_geodetic(x, y, z, origin):
    """Latitude, longitude [deg], altitude [m] of a small NED offset by the local tangent plane."""
    M, N = radii(origin[0])
    return (origin[0] + math.degrees(x / M), origin[1] + math.degrees(y / (N * math.cos(math.radians(origin[0])))),
            origin[2] - z)


# --- the vehicle's frame ------------------------------------------------------------------------------

def test_ned_geodetic_conversion_worked_by_hand_at_latitude_0():
    # at latitude 0: M = a (1 - e^2) = 6335439.327 m, N = a
    assert vh.R_MERIDIAN_M == pytest.approx(6335439.327, abs=1e-3)
    assert vh.R_NORMAL_M == pytest.approx(6378137.0, abs=1e-6)
    lat, lon = vh.ned_to_geodetic(1000.0, -2000.0)
    assert lat == pytest.approx(1000.0 / 6335439.327, rel=1e-9)
    assert lon == pytest.approx(-2000.0 / 6378137.0, rel=1e-12)
    x, y = vh.geodetic_to_ned(1e-3, -2e-3)
    assert x == pytest.approx(1e-3 * 6335439.327, rel=1e-9)
    assert y == pytest.approx(-2e-3 * 6378137.0, rel=1e-12)


def test_vehicle_state_is_jsbsims_state_in_si_and_ned(vehicles):
    v = vehicles("uav")
    v.set_setpoints(Setpoints(22.0, 1.2, -420.0))
    v.advance(round(6.0 * v.rate_hz))  # turning and climbing: every velocity component is non-zero
    s = v.state()
    raw = {p: v[p] for p in ("position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-ft",
                             "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
                             "velocities/vt-fps", "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
                             "fcs/throttle-cmd-norm", "simulation/sim-time-sec")}
    vn, ve, vd = (raw[f"velocities/v-{k}-fps"] * FT for k in ("north", "east", "down"))
    assert min(abs(vn), abs(ve)) > 1.0 and abs(vd) > 0.05
    assert s.t_s == raw["simulation/sim-time-sec"]
    assert s.x_m == pytest.approx(raw["position/lat-geod-rad"] * 6335439.327, rel=1e-9, abs=1e-6)
    assert s.y_m == pytest.approx(raw["position/long-gc-rad"] * 6378137.0, rel=1e-9, abs=1e-6)
    assert s.z_m == pytest.approx(-raw["position/h-sl-ft"] * FT, rel=1e-12)
    assert (s.vn_mps, s.ve_mps, s.vd_mps) == pytest.approx((vn, ve, vd), rel=1e-12)
    assert s.speed_xy_mps == pytest.approx(math.hypot(vn, ve), rel=1e-12)
    assert s.heading_rad == pytest.approx(math.atan2(ve, vn), rel=1e-12)
    assert s.airspeed_mps == pytest.approx(raw["velocities/vt-fps"] * FT, rel=1e-12)
    assert (s.roll_rad, s.pitch_rad, s.yaw_rad) == (raw["attitude/phi-rad"], raw["attitude/theta-rad"],
                                                    raw["attitude/psi-rad"])
    assert s.throttle_norm == raw["fcs/throttle-cmd-norm"]
    np.testing.assert_array_equal(s.position_m, [s.x_m, s.y_m, s.z_m])


# --- the step-test CSV -----------------------------------------------------------------------------------

def test_steptest_row_is_the_state_in_column_order():
    s = VehicleState(t_s=12.5, x_m=101.0, y_m=-202.0, z_m=-303.0, vn_mps=3.0, ve_mps=4.0, vd_mps=-0.5,
                     speed_xy_mps=5.0, heading_rad=math.radians(53.0), airspeed_mps=6.5, roll_rad=math.radians(-7.0),
                     pitch_rad=math.radians(2.0), yaw_rad=math.radians(50.0), throttle_norm=0.625)
    sp = Setpoints(21.0, math.radians(190.0), -350.0)  # the heading setpoint is written wrapped: -170
    got = dict(zip(COLUMNS, (float(v) for v in row(s, sp))))
    want = {"t_s": 12.5, "x_m": 101.0, "y_m": -202.0, "z_m": -303.0, "speed_xy_mps": 5.0, "heading_deg": 53.0,
            "r_speed_mps": 21.0, "r_heading_deg": -170.0, "r_z_m": -350.0, "airspeed_mps": 6.5, "roll_deg": -7.0,
            "pitch_deg": 2.0, "throttle_norm": 0.625}
    assert list(got) == list(want) and len(row(s, sp)) == len(COLUMNS)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, abs=2e-6), k


# --- a short run ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Paper case 1 for its first 100 s (the obstacle is sensed, the UAVs turn): about 2 s."""
    d = tmp_path_factory.mktemp("run")
    text = (ROOT / "scenarios/paper-case-1.toml").read_text()
    text = re.sub(r"(?m)^duration_s = .*$", "duration_s = 100.0", text)
    text = re.sub(r'(?m)^(model|aircraft) = "(identification/[^"]+)"', lambda m: f'{m[1]} = "{ROOT / m[2]}"', text)
    sc_path = d / "case.toml"
    sc_path.write_text(text)
    sc = load_scenario(sc_path)
    Mission(sc).run(d / "out", progress=False)
    return d / "out", sc


def test_trajectories_columns_agree_with_the_flights_own_kinematics(run):
    out, sc = run
    traj = pd.read_csv(out / "trajectories.csv")
    assert tuple(traj.columns) == TRAJ_COLUMNS
    checked = 0
    for oid, g in traj.groupby("id"):
        g = g.sort_values("t_s")
        t, x, y = g.t_s.to_numpy(), g.x_m.to_numpy(), g.y_m.to_numpy()
        dt = np.diff(t)
        assert np.all(dt > 0)
        vx, vy = np.diff(x) / dt, np.diff(y) / dt  # mean velocity over each interval
        sp = 0.5 * (g.speed_xy_mps.to_numpy()[1:] + g.speed_xy_mps.to_numpy()[:-1])
        hd = np.radians(g.heading_deg.to_numpy())
        mean_dir = np.arctan2(np.sin(hd[1:]) + np.sin(hd[:-1]), np.cos(hd[1:]) + np.cos(hd[:-1]))
        # speed and course over ground, as the positions say (within the change over one log interval)
        assert np.median(np.abs(np.hypot(vx, vy) - sp)) < 0.2, oid
        err = np.angle(np.exp(1j * (np.arctan2(vy, vx) - mean_dir)))
        assert np.median(np.abs(err)) < math.radians(1.0), oid
        kind = g.kind.iloc[0]
        if kind == "uav":
            # airspeed close to the ground speed (calm air), and the roll of a coordinated turn
            assert np.median(np.abs(g.airspeed_mps - g.speed_xy_mps)) < 1.0
            rate = np.angle(np.exp(1j * np.diff(hd))) / dt
            roll = np.radians(0.5 * (g.roll_deg.to_numpy()[1:] + g.roll_deg.to_numpy()[:-1]))
            turning = np.abs(rate) > math.radians(3.0)
            assert turning.sum() >= 3, "the run should turn"
            want = np.arctan(sp * rate / 9.80665)
            assert np.all(np.sign(roll[turning]) == np.sign(want[turning]))
            assert np.median(np.abs(roll[turning] - want[turning])) < math.radians(4.0)
            # the setpoints logged are inside the planner's bounds
            lo, hi = next(u for u in sc.uavs if u.id == oid).speed_range_mps
            assert g.r_speed_mps.between(lo - 1e-3, hi + 1e-3).all()
            assert (g.r_heading_deg.abs() <= 180.0).all()
        else:
            assert g[["r_speed_mps", "r_heading_deg", "r_z_m", "airspeed_mps", "roll_deg"]].isna().all().all()
        checked += 1
    assert checked == len(sc.uavs) + len(sc.targets) + len(sc.obstacles)
    # the first row of each UAV is where and how the scenario starts it
    first = traj[traj.t_s == traj.t_s.min()].set_index("id")
    for u in sc.uavs:
        r = first.loc[u.id]
        np.testing.assert_allclose([r.x_m, r.y_m, r.z_m], u.position_m, atol=1.0)
        assert r.speed_xy_mps == pytest.approx(u.speed_mps, abs=0.5)
        assert r.heading_deg == pytest.approx(math.degrees(u.heading_rad), abs=1.0)


def test_measurements_are_the_true_positions_plus_the_scenarios_noise(run):
    out, sc = run
    traj = pd.read_csv(out / "trajectories.csv")
    meas = pd.read_csv(out / "measurements.csv", keep_default_na=False)
    assert len(meas) >= 20
    truth = traj.set_index(["t_s", "id"])[["x_m", "y_m", "z_m"]]
    res = []
    for r in meas.itertuples():
        key = (round(r.t_s, 3), r.object_id)
        if key in truth.index:
            res.append(np.array([r.x_m, r.y_m, r.z_m]) - truth.loc[key].to_numpy(dtype=float))
            assert (r.sigma_x_m, r.sigma_y_m, r.sigma_z_m) == pytest.approx(tuple(sc.sigma_m), rel=1e-6)
            assert r.source and set(r.received_by.split()) <= {u.id for u in sc.uavs}
    res = np.array(res)
    assert len(res) >= 20
    # sigma 2 m per axis: the sample standard deviation within 30 % of it, the mean within 4 standard errors
    sd = res.std(axis=0)
    assert np.all((sd > 1.4) & (sd < 2.6)), sd
    assert np.all(np.abs(res.mean(axis=0)) < 4 * 2.0 / math.sqrt(len(res)) + 0.2)


def test_exports_put_lon_lat_alt_where_the_local_tangent_plane_says(run, tmp_path):
    out, sc = run
    traj = pd.read_csv(out / "trajectories.csv")
    origin = (46.7817, -71.2747, 15.0)
    write_kml(out, tmp_path / "r.kml", origin)
    kml = (tmp_path / "r.kml").read_text()
    blocks = re.findall(r"<name>(\S+) \((\w+)\)</name>.*?<coordinates>(.*?)</coordinates>", kml, re.DOTALL)
    assert {b[0] for b in blocks} == set(traj.id)
    for oid, kind, coords in blocks:
        g = traj[traj.id == oid]
        pts = [tuple(float(v) for v in c.split(",")) for c in coords.split()]
        assert len(pts) == len(g)
        assert kind == g.kind.iloc[0]
        for (lon, lat, alt), r in zip(pts[::10], g.iloc[::10].itertuples()):
            la, lo, al = ltp_geodetic(r.x_m, r.y_m, r.z_m, origin)
            # within a few kilometres the tangent plane is good to ~1e-5 deg and a metre of altitude
            assert (lon, lat) == pytest.approx((lo, la), abs=3e-5)
            assert alt == pytest.approx(al, abs=2.0)
    n = write_acmi(out, tmp_path / "r.acmi", origin)
    acmi = parse_acmi(tmp_path / "r.acmi")
    assert n == len(acmi["frames"]) == traj.t_s.nunique()
    ids = {name: hid for hid, name in acmi["names"].items()}
    assert set(ids) == set(traj.id)
    last_t, last = acmi["frames"][-1]
    g = traj[traj.t_s == traj.t_s.max()].set_index("id")
    assert last_t == pytest.approx(traj.t_s.max(), abs=1e-3)
    for oid, hid in ids.items():
        lon, lat, alt = last[hid]
        la, lo, al = ltp_geodetic(*g.loc[oid, ["x_m", "y_m", "z_m"]].to_numpy(dtype=float), origin)
        assert (lon, lat) == pytest.approx((lo, la), abs=3e-5)
        assert alt == pytest.approx(al, abs=2.0)
    # ACMI's T=lon|lat|alt|roll|pitch|yaw: the roll and the heading of a UAV
    text = (tmp_path / "r.acmi").read_text().splitlines()
    u = sc.uavs[0].id
    line = [s for s in text if s.startswith(ids[u] + ",T=")][-1]
    fields = [float(v) for v in line.split(",")[1][2:].split("|")]
    assert fields[3] == pytest.approx(g.loc[u, "roll_deg"], abs=0.01)
    assert fields[5] == pytest.approx(g.loc[u, "heading_deg"], abs=0.01)


def test_geodetic_points_worked_by_hand():
    # 1 km north at the equator, 100 m up: 1000 / (M(0) + 100) rad of latitude (to second order);
    # 1 km east at 60 N, 50 m up: 1000 / ((N + 50) cos 60) rad of longitude
    lat, lon, alt = geodetic(1000.0, 0.0, -100.0, (0.0, 0.0, 0.0))
    assert lat == pytest.approx(math.degrees(1000.0 / (6335439.327 + 100.0)), abs=1e-9)
    assert lon == pytest.approx(0.0, abs=1e-12)
    assert alt == pytest.approx(100.0, abs=0.2)  # 100 m up, less the curvature drop 1000^2 / 2R = 0.08 m
    _M, N = radii(60.0)
    lat, lon, alt = geodetic(0.0, 1000.0, 0.0, (60.0, 10.0, 50.0))
    assert lon == pytest.approx(10.0 + math.degrees(1000.0 / ((N + 50.0) * 0.5)), abs=1e-9)
    assert lat == pytest.approx(60.0, abs=1e-5)
    assert alt == pytest.approx(50.0, abs=0.2)


# --- track CSVs: what is read, and the counts written ---------------------------------------------------

def _track_csv(path, rows, header):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_a_track_csv_is_read_with_its_own_sigmas_and_courses_on_the_tcu_grid(tmp_path):
    from flightsim.estimation.trackfile import read_measurements
    rows = [[10.0, 1.0, 2.0, -3.0, 1.5, 2.5, 3.5, 90.0, 4.0],
            [10.0, 1.1, 2.1, -3.1, 2.0, 2.0, 2.0, 91.0, 5.0],
            [14.0, 5.0, 6.0, -7.0, 0.5, 0.6, 0.7, -179.0, 1.0]]
    p = _track_csv(tmp_path / "m.csv", rows, ["t_s", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m",
                                               "heading_deg", "sigma_heading_deg"])
    s = read_measurements(p, 2.0, 9.0)
    assert [len(x) for x in s] == [2, 0, 1]  # 10 s, (12 s missing), 14 s
    a, b = s[0]
    c = s[2][0]
    assert (a.t_s, b.t_s, c.t_s) == (10.0, 10.0, 14.0)
    np.testing.assert_array_equal(c.position_m, [5.0, 6.0, -7.0])
    np.testing.assert_allclose(a.cov_m2, np.diag([1.5**2, 2.5**2, 3.5**2]))
    np.testing.assert_allclose(c.cov_m2, np.diag([0.25, 0.36, 0.49]))
    assert a.heading_rad == pytest.approx(math.pi / 2) and a.heading_sigma_rad == pytest.approx(math.radians(4.0))
    assert c.heading_rad == pytest.approx(math.radians(-179.0))
    assert a.source != b.source
    # without sigma or course columns: the default sigma, no course
    p2 = _track_csv(tmp_path / "m2.csv", [r[:4] for r in rows], ["t_s", "x_m", "y_m", "z_m"])
    d = read_measurements(p2, 2.0, 9.0)[0][0]
    np.testing.assert_allclose(d.cov_m2, np.eye(3) * 81.0)
    assert d.heading_rad is None


@pytest.mark.parametrize("rows, field, words", [
    ([[0, 0, 0, 0], [4, 1, 1, 1], [2, 2, 2, 2]], "t_s", "backwards at data row 3 (4 s then 2 s)"),
    ([[0, 0, 0, 0], [3, 1, 1, 1]], "t_s", "3 s (data row 2) is not on the 2 s TCU grid"),
])
def test_a_bad_track_csv_names_the_file_the_field_and_the_row(tmp_path, rows, field, words):
    from flightsim.errors import InputError
    from flightsim.estimation.trackfile import read_measurements
    p = _track_csv(tmp_path / "bad.csv", rows, ["t_s", "x_m", "y_m", "z_m"])
    with pytest.raises(InputError) as e:
        read_measurements(p, 2.0, 5.0)
    msg = str(e.value)
    assert str(p) in msg and field in msg and words in msg


def test_track_file_counts_what_it_read_and_wrote(tmp_path):
    from flightsim.estimation.noise import NoiseConfig
    from flightsim.estimation.trackfile import track_file
    from flightsim.identification.model import load_model
    model = load_model(ROOT / "identification/obstacle.json", ts_s=2.0)
    rng = np.random.default_rng(0)
    rows = []
    for k in range(12):
        for oid, y0 in (("a", 0.0), ("b", 3000.0)):
            if oid == "b" and k in (4, 5):
                continue  # b missed two samples
            rows.append([oid, 2.0 * k, 30.0 * k + rng.normal(0, 2), y0 + rng.normal(0, 2), -400.0])
    p = _track_csv(tmp_path / "m.csv", rows, ["object_id", "t_s", "x_m", "y_m", "z_m"])
    out = tmp_path / "o.csv"
    c = track_file(p, out, model, NoiseConfig(measurement_m=2.0), horizon=3)
    assert c["measurements"] == len(rows) == 22
    assert c["objects"]["a"]["measurements"] == 12 and c["objects"]["b"]["measurements"] == 10
    assert c["samples"] == 12 and c["tracks"] == 2
    written = pd.read_csv(out)
    assert c["rows"] == len(written) and set(written.object_id) == {"a", "b"}
    one = track_file(p, tmp_path / "one.csv", model, NoiseConfig(measurement_m=2.0), horizon=3, object_id="b")
    assert one["measurements"] == 10 and set(pd.read_csv(tmp_path / "one.csv").object_id) == {"b"}
    # a one-object file: the one-object columns, counted the same way
    p1 = _track_csv(tmp_path / "m1.csv", [r[1:] for r in rows if r[0] == "a"], ["t_s", "x_m", "y_m", "z_m"])
    c1 = track_file(p1, tmp_path / "o1.csv", model, NoiseConfig(measurement_m=2.0), horizon=3)
    assert c1["measurements"] == 12 and c1["samples"] == 12
    w1 = pd.read_csv(tmp_path / "o1.csv")
    assert "object_id" not in w1.columns and c1["rows"] == len(w1) == (w1.tau == 0).sum() * 4  # tau 0..3


# --- a scenario's settings reach each UAV's TCU --------------------------------------------------------

def test_scenario_planner_and_estimation_settings_reach_every_tcu(tmp_path):
    text = (ROOT / "scenarios/paper-case-1.toml").read_text()
    text = re.sub(r'(?m)^(model|aircraft) = "(identification/[^"]+)"', lambda m: f'{m[1]} = "{ROOT / m[2]}"', text)
    text = text.replace("[planner]\n", "[planner]\nh_c = 4\nh_p = 12\nk1 = 7.5\nk2 = 1.5\n"
                        "lambda_speed_per_mps2 = 1.0\nlambda_heading_per_rad2 = 40.0\nlambda_z_per_m2 = 0.3\n"
                        "dr_speed_mps = 1.5\ndr_heading_deg = 20.0\ndr_z_m = 8.0\n"
                        'disturbance = "wind"\nposition_update = "euler"\n', 1)
    text = text.replace("[measurement]\nsigma_m = [2.0, 2.0, 2.0]", "[measurement]\nsigma_m = [2.0, 3.0, 4.0]")
    text += '\n[estimation]\nestimator = "ekf"\nstart = "three"\n'
    p = tmp_path / "s.toml"
    p.write_text(text)
    sc = load_scenario(p)
    mission = Mission(sc)
    assert len(mission.uavs) == len(sc.uavs) >= 2
    for a, u in zip(mission.uavs, sc.uavs):
        c = a.tcu.config
        assert (c.h_c, c.h_p, c.k1, c.k2) == (4, 12, 7.5, 1.5)
        assert tuple(c.lam) == (1.0, 40.0, 0.3)
        assert tuple(c.dr_max) == pytest.approx((1.5, math.radians(20.0), 8.0))
        assert (c.disturbance, c.position_update) == ("wind", "euler")
        assert tuple(c.speed_range_mps) == (19.0, 24.0)  # the scenario's [planner] speeds
        assert tuple(c.z_range_m) == tuple(u.z_range_m)
        assert c.position_noise_m == pytest.approx(3.0)  # the mean of sigma_m
        assert c.safety == u.safety and c.sensor == u.sensor
        assert c.track_options == {"estimator": "ekf", "start": "three"}


def test_summary_agrees_with_the_logs_of_its_run(run):
    import json
    out, sc = run
    s = json.loads((out / "summary.json").read_text())
    traj = pd.read_csv(out / "trajectories.csv")
    events = pd.read_csv(out / "events.csv", keep_default_na=False)
    assert s["scenario"] == sc.name and s["seed"] == sc.seed and s["ts_s"] == sc.ts_s
    assert s["sim_time_s"] == pytest.approx(traj.t_s.max(), abs=sc.ts_s)
    assert s["collisions"] == int((events.event == "collision").sum())
    assert set(s["uavs"]) == {u.id for u in sc.uavs}
    p = s["planner"]
    # one solve per UAV per TCU sample, and the order statistics in order
    assert p["solves"] == pytest.approx(len(sc.uavs) * (s["sim_time_s"] / sc.ts_s), abs=len(sc.uavs) * 2)
    assert 0 < p["solve_ms_median"] <= p["solve_ms_p95"] <= p["solve_ms_max"]
    assert p["fallbacks"] >= 0
    seps = s["min_uav_separation_m"]
    assert set(seps) == {"/".join(sorted((a.id, b.id))) for i, a in enumerate(sc.uavs) for b in sc.uavs[i + 1:]}
    # the closest the UAVs came, centre to centre less their radii, as the trajectories show (log samples only)
    for key, v in seps.items():
        a, b = key.split("/")
        ga, gb = traj[traj.id == a].set_index("t_s"), traj[traj.id == b].set_index("t_s")
        d = np.linalg.norm(ga[["x_m", "y_m", "z_m"]].to_numpy() - gb.loc[ga.index, ["x_m", "y_m", "z_m"]].to_numpy(),
                           axis=1).min()
        assert v <= d + 1e-3  # the run also looks between log samples
        assert v >= d - 2 * 30.0 - 50.0  # and not far below it (radii, a log interval's travel)


# --- contact events against the trajectories ---------------------------------------------------------

# The one-UAV scenario of tests/test_mission.py (its model paths resolve in the packaged data).
from test_mission import BASE as SMALL
from test_mission import OBSTACLE as ROCK


def _fly_small(tmp_path, **kw):
    p = tmp_path / "s.toml"
    p.write_text(SMALL.format(**kw))
    out = tmp_path / "run"
    summary = Mission(load_scenario(p)).run(out, progress=False)
    return summary, pd.read_csv(out / "events.csv", keep_default_na=False), pd.read_csv(out / "trajectories.csv")


def _gap_at(traj, a, b, t):
    """Centre distance of a and b at time t, linearly interpolated between log samples [m]."""
    pa, pb = (traj[traj.id == i].sort_values("t_s") for i in (a, b))
    return float(np.linalg.norm([np.interp(t, pa.t_s, pa[c]) - np.interp(t, pb.t_s, pb[c])
                                 for c in ("x_m", "y_m", "z_m")]))


def test_a_collision_event_is_where_the_trajectories_touch(tmp_path):
    # no avoidance (k1 = 0) and a 3 m rock on the straight path: the 10 m safety sphere hits it
    summary, ev, traj = _fly_small(tmp_path, duration=24.0, target_x=900.0, obstacle=ROCK.format(x=304.0),
                                   planner="[planner]\nk1 = 0.0\n")
    hits = ev[ev.event == "collision"]
    assert summary["collisions"] == len(hits) == 1
    h = hits.iloc[0]
    assert (h.id, h.other_id) == ("uav1", "rock")
    # at the event the centres are 13 m apart (to the interpolation of a 0.1 s log at 22 m/s)
    assert _gap_at(traj, "uav1", "rock", h.t_s) == pytest.approx(13.0, abs=2.5)
    assert _gap_at(traj, "uav1", "rock", h.t_s - 1.0) > 13.0 + 15.0  # a second earlier: well apart
    assert summary["uavs"]["uav1"]["min_clearance_m"]["rock"] < 0.0


def test_an_intercept_event_is_where_the_trajectories_touch(tmp_path):
    summary, ev, traj = _fly_small(tmp_path, duration=30.0, target_x=330.0, obstacle="", planner="")
    assert summary["collisions"] == 0
    hits = ev[ev.event == "intercept"]
    assert len(hits) == 1 and (hits.iloc[0].id, hits.iloc[0].other_id) == ("uav1", "target")
    t = hits.iloc[0].t_s
    assert summary["uavs"]["uav1"]["intercept_time_s"] == pytest.approx(t, abs=1e-3)
    assert _gap_at(traj, "uav1", "target", t) == pytest.approx(35.0, abs=2.5)
    assert _gap_at(traj, "uav1", "target", t - 1.0) > 35.0 + 15.0


def test_a_link_needs_each_ellipsoid_to_hold_the_other_turned_with_its_heading():
    from flightsim.geometry.ellipsoid import Ellipsoid
    from flightsim.mission import sensing
    long_ = Ellipsoid(np.array([1500.0, 300.0, 300.0]))  # 1500 m along the heading, 300 m across
    round_ = Ellipsoid.sphere(1500.0)
    a, b = np.zeros(3), np.array([0.0, 1000.0, 0.0])  # b is 1000 m east of a
    # a heads north: b is across its long axis, outside; b's sphere holds a: no link either way
    assert sensing.links(["a", "b"], [a, b], [0.0, 0.0], [long_, round_]) == set()
    assert sensing.links(["b", "a"], [b, a], [0.0, 0.0], [round_, long_]) == set()
    # a heads east: b is along its long axis: linked
    assert sensing.links(["a", "b"], [a, b], [math.pi / 2, 0.0], [long_, round_]) == {("a", "b")}
    # three in a row 1000 m apart with spheres of 1500 m: neighbours only
    pos = [np.zeros(3), np.array([1000.0, 0, 0]), np.array([2000.0, 0, 0])]
    assert sensing.links(["a", "b", "c"], pos, [0, 0, 0], [round_] * 3) == {("a", "b"), ("b", "c")}
