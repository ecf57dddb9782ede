"""Whole missions (real JSBSim) for issues 11 and 14: the plan log, several targets, loiter, link faults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "scenarios"


def _scenario(tmp_path: Path, name: str, edit=lambda s: s, file="variant.toml"):
    text = edit((SC / name).read_text()).replace('"identification/', f'"{ROOT}/identification/')
    f = tmp_path / file
    f.write_text(text)
    return load_scenario(f)


def _run(sc, out):
    return Mission(sc).run(out, progress=False)


def test_plan_log_reached_positions_are_the_trajectories(tmp_path):
    sc = _scenario(tmp_path, "paper-case-2.toml", lambda s: s.replace("duration_s = 400.0", "duration_s = 40.0"))
    s = _run(sc, tmp_path / "run")
    plans = pd.read_csv(tmp_path / "run" / "plans.csv")
    traj = pd.read_csv(tmp_path / "run" / "trajectories.csv")
    h_p = s["h_p"]
    assert len(plans) == 2 * 20 * h_p  # every UAV, sample and tau: 20 samples of 2 s
    reached = plans.dropna(subset=["reached_x_m"])
    uav = traj[traj.kind == "uav"].set_index(["id", "t_s"])
    for r in reached.itertuples():
        t = round(r.t_s + r.tau * sc.ts_s, 3)
        row = uav.loc[(r.uav_id, t)]
        assert (r.reached_x_m, r.reached_y_m, r.reached_z_m) == (row.x_m, row.y_m, row.z_m)
    # rows beyond the end are written, unreached, with their predictions
    late = plans[plans.t_s + plans.tau * sc.ts_s > 40.0 + 1e-6]
    assert len(late) and late.reached_x_m.isna().all() and late.x_m.notna().all()
    # the summary's statistics are those of the file
    for uid, g in reached.groupby("uav_id"):
        e = np.linalg.norm(g[["x_m", "y_m", "z_m"]].to_numpy() - g[["reached_x_m", "reached_y_m", "reached_z_m"]]
                           .to_numpy(), axis=1)
        for tau in (1, h_p):
            sel = e[(g.tau == tau).to_numpy()]
            assert s["plan_error_m"][uid]["as_planned"]["rms"][tau - 1] == pytest.approx(
                math.sqrt(np.mean(sel**2)), abs=2e-3)
    # replay predictions exist for every tau whose setpoints were all applied; tau = 1 equals the plan's
    rp = reached.dropna(subset=["replay_x_m"])
    assert set(rp.tau) == set(range(1, h_p + 1))
    one = rp[rp.tau == 1]
    assert np.allclose(one[["replay_x_m", "replay_y_m"]].to_numpy(), one[["x_m", "y_m"]].to_numpy(), atol=2e-3)


def test_two_targets_visit_all_then_loiter(tmp_path):
    sc = load_scenario(SC / "two-targets.toml")
    s = _run(sc, tmp_path / "run")
    assert s["status"] == "completed" and s["collisions"] == 0 and s["uav_collisions"] == 0
    for uid, u in s["uavs"].items():
        assert sorted(t for t, _ in u["interceptions"]) == ["target1", "target2"]
        assert u["intercept_time_s"] == u["interceptions"][-1][1]
    assert s["mission_time_s"] == max(u["intercept_time_s"] for u in s["uavs"].values())
    assert {k: len(v["intercepted_by"]) for k, v in s["targets"].items()} == {"target1": 2, "target2": 2}
    ev = pd.read_csv(tmp_path / "run" / "events.csv", keep_default_na=False)
    assigns = ev[ev.event == "assign"]
    # every UAV is first given a target, then the other after its first interception
    for uid in ("uav1", "uav2"):
        a = assigns[assigns.id == uid]
        first = s["uavs"][uid]["interceptions"][0]
        assert a.iloc[0].t_s == 0.0 and a.iloc[1].other_id == ("target2" if first[0] == "target1" else "target1")
    # the UAV that finished first loiters, inside its bank limit, and its mission figures stop at its work
    done_first = min(s["uavs"], key=lambda u: s["uavs"][u]["intercept_time_s"])
    lo = s["uavs"][done_first]["loiter"]
    assert lo["since_s"] >= s["uavs"][done_first]["intercept_time_s"]
    assert lo["peak_bank_deg"] <= 30.0 + 1.0
    traj = pd.read_csv(tmp_path / "run" / "trajectories.csv")
    u = traj[(traj.id == done_first) & (traj.t_s > lo["since_s"] + 40.0)]
    last = s["uavs"][done_first]["interceptions"][-1][0]
    tg = traj[traj.id == last].set_index("t_s").loc[u.t_s]
    r = np.hypot(u.x_m.to_numpy() - tg.x_m.to_numpy(), u.y_m.to_numpy() - tg.y_m.to_numpy())
    assert r.min() > 60.0 and r.max() < 600.0  # on a standoff circle, not chasing through the target
    # the figures: a distance line per UAV and target, and the plan mismatch
    from flightsim.study.mission_plots import plot_run, plot_time

    figs = plot_run(tmp_path / "run")
    assert [f.name for f in figs] == ["plan.png", "view3d.png", "time.png", "mismatch.png"]
    dist = plot_time(tmp_path / "run", tmp_path / "t.png")["distance"]
    assert set(dist) == {(u, t) for u in ("uav1", "uav2") for t in ("target1", "target2")}
    t1, d1 = dist[(done_first, last)]
    i = int(np.argmin(np.abs(t1 - s["uavs"][done_first]["intercept_time_s"])))
    assert d1[i] < 70.0  # 50 m target + 10 m safety, within a log step


def test_assign_policy_intercepts_each_target_once(tmp_path):
    sc = _scenario(tmp_path, "two-targets.toml", lambda s: s.replace('policy = "visit-all"', 'policy = "assign"'))
    s = _run(sc, tmp_path / "run")
    assert s["status"] == "completed" and s["collisions"] == 0
    assert s["policy"] == "assign"
    by = {k: v["intercepted_by"] for k, v in s["targets"].items()}
    assert all(len(v) >= 1 for v in by.values())
    # the two UAVs took one target each
    assert {v[0][0] for v in by.values()} == {"uav1", "uav2"}
    assert s["mission_time_s"] == max(v[0][1] for v in by.values())


def test_lossy_links_keep_paper_case_2_and_report_what_they_lost(tmp_path):
    ideal = _run(load_scenario(SC / "paper-case-2.toml"), tmp_path / "ideal")
    sc = _scenario(tmp_path, "paper-case-2.toml",
                   lambda s: s.replace("[planner]", "[comm]\nloss = 0.3\nlatency_samples = 1\n\n[planner]", 1))
    s = _run(sc, tmp_path / "run")
    assert s["status"] == "completed" and s["collisions"] == 0 and s["uav_collisions"] == 0
    c = s["comm"]
    assert 0.2 < c["packets_lost"] / c["packets_sent"] < 0.4
    assert c["deliveries"] == c["deliveries_late"]  # one sample late, every one
    assert 0.55 < c["cooperation_kept"] < 0.85
    assert abs(s["mission_time_s"] - ideal["mission_time_s"]) <= 0.1 * ideal["mission_time_s"]
    # a late measurement is logged once, when taken, with the UAVs it reaches
    meas = pd.read_csv(tmp_path / "run" / "measurements.csv", keep_default_na=False)
    obs = meas[meas.object_id == "obstacle"]
    assert set(obs.source) <= {"uav1", "uav2"} and (obs.received_by.str.split().str.len() <= 2).all()


def test_turbulent_missions_are_reproducible_and_every_vehicle_meets_its_own_air(tmp_path):
    sc = _scenario(tmp_path, "paper-case-2-turbulence.toml",
                   lambda s: s.replace("duration_s = 400.0", "duration_s = 16.0"))
    m = Mission(sc)
    seeds = [a.vehicle.turbulence_seed for a in m.uavs]
    kws = [m._vehicle_kw(k)["turbulence_seed"] for k in range(len(sc.uavs) + len(sc.targets) + len(sc.obstacles))]
    assert len(set(kws)) == len(kws)  # one stream per JSBSim vehicle, derived from the scenario seed
    assert seeds == kws[:2]
    for d in ("a", "b"):
        Mission(sc).run(tmp_path / d, progress=False)
    for f in ("trajectories.csv", "plans.csv", "measurements.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    # the air moves both UAVs: their rolls differ from the calm run's
    calm = _scenario(tmp_path, "paper-case-2.toml", lambda s: s.replace("duration_s = 400.0", "duration_s = 16.0"),
                     file="calm.toml")
    Mission(calm).run(tmp_path / "calm", progress=False)
    ta = pd.read_csv(tmp_path / "a" / "trajectories.csv")
    tc = pd.read_csv(tmp_path / "calm" / "trajectories.csv")
    for uid in ("uav1", "uav2"):
        ra = ta[ta.id == uid].roll_deg.to_numpy()
        rc = tc[tc.id == uid].roll_deg.to_numpy()
        assert np.abs(ra - rc).max() > 0.5


def test_a_biased_sensor_is_estimated_against_a_reference_and_removed(tmp_path):
    def edit(s):
        s = s.replace("cooperation = true\n", 'cooperation = true\n\n[estimation]\nestimate_bias = true\n'
                      'reference_sensors = ["uav1"]\n', 1)
        parts = s.split("[[uav]]")
        parts[2] = parts[2].replace("comm_radii_m = [1500.0, 1500.0, 1500.0]\n",
                                    "comm_radii_m = [1500.0, 1500.0, 1500.0]\nsensor_bias_m = [30.0, 0.0, 0.0]\n", 1)
        return "[[uav]]".join(parts)

    s = _run(_scenario(tmp_path, "paper-case-2.toml", edit), tmp_path / "run")
    assert s["status"] == "completed" and s["collisions"] == 0
    for uid in ("uav1", "uav2"):
        b = s["sensor_bias"][uid]["obstacle"]
        assert b["uav1"]["observability"] == "reference"
        est, sig = np.array(b["uav2"]["bias_m"]), np.array(b["uav2"]["sigma_m"])
        assert b["uav2"]["observability"] == "observable"
        assert np.all(np.abs(est - [30.0, 0.0, 0.0]) <= 3.0 * sig + 1.0)
        assert s["sensor_bias"][uid]["target"]["mission manager"]["observability"] == "unobservable"
    # the biased measurements are logged as measured (bias included)
    meas = pd.read_csv(tmp_path / "run" / "measurements.csv", keep_default_na=False)
    traj = pd.read_csv(tmp_path / "run" / "trajectories.csv")
    obs = traj[traj.id == "obstacle"].set_index("t_s")
    for src, off in (("uav1", 0.0), ("uav2", 30.0)):
        m = meas[(meas.object_id == "obstacle") & (meas.source == src)]
        dx = m.x_m.to_numpy() - obs.loc[m.t_s, "x_m"].to_numpy()
        assert abs(dx.mean() - off) < 2.0
