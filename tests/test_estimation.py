"""EKF and trajectory prediction (paper section 2): consistency, the paper's obstacle,
outliers, fusion, track management, and the ``flightsim track`` command."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from flightsim.cli import main
from flightsim.estimation import paper_case
from flightsim.estimation.consistency import matched_monte_carlo
from flightsim.estimation.ekf import Measurement, ObjectEKF
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.estimation.prediction import predict_trajectory, variance_eq20
from flightsim.estimation.track import Track
from flightsim.identification.model import load_model
from flightsim.mission.objects import ModelObject

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
V_OBS = paper_case.SPEED_MPS
SIGMA_M = paper_case.SIGMA_M


def obstacle_motion(**noise):
    return MotionModel(load_model(ROOT / "identification/obstacle.json", ts_s=TS), NoiseConfig(**noise))


def meas(t, p, sigma, source=""):
    return Measurement(t, np.asarray(p, dtype=float), np.eye(3) * sigma**2, source)


# --- eq. 20 ---------------------------------------------------------------------

@pytest.mark.parametrize("name", ["obstacle", "uav", "c172p"])
def test_variance_recursion_equals_the_literal_sum_of_eq20(name):
    m = MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=TS))
    r = np.array([20.0, 0.7, -400.0])
    x = m.state(r + [1.0, 0.3, 5.0], r, np.array([10.0, -5.0]))  # turning, climbing, accelerating
    rng = np.random.default_rng(0)
    L = rng.standard_normal((m.n, m.n))
    P = L @ L.T * 0.1 + np.eye(m.n)
    pred = predict_trajectory(m, x, P, 20)
    lit = variance_eq20(m, x, P, 20)
    np.testing.assert_allclose(pred.cov_m2, lit, rtol=1e-9, atol=1e-9 * np.max(np.abs(lit)))
    # and the trajectory iterates f (eq. 17)
    xs = [x]
    for _ in range(19):
        xs.append(m.f(xs[-1]))
    np.testing.assert_allclose(pred.position_m, np.array(xs) @ m.S.T, rtol=1e-12)


# --- consistency on matched data -------------------------------------------------

def test_nees_and_nis_are_consistent_on_matched_data():
    """Truth drawn from the very model and noises the filter assumes: 60 runs of 60 samples."""
    m = obstacle_motion(maneuver_inflation=1.0)
    res = matched_monte_carlo(m, np.array([V_OBS, math.radians(-110.0), -400.0]), runs=60, steps=60)
    s = res.summary()
    assert s["nees_lo"] <= s["anees"] <= s["nees_hi"], s
    assert s["nis_lo"] <= s["anis"] <= s["nis_hi"], s
    assert s["nees_inside"] >= 0.85 and s["nis_inside"] >= 0.85, s


# --- the paper's obstacle, under model mismatch ------------------------------------

def fly_obstacle(seed, n=100, outliers=0.0):
    run = paper_case.fly_obstacle(seed, n + 10, outliers)
    return run.truth_m, run.meas_m, run.outlier


def run_track(zs, n=100, h_p=10, with_track=False, **noise):
    m = obstacle_motion(measurement_m=SIGMA_M, **noise)
    run = paper_case.ObstacleRun(np.zeros_like(zs), zs, np.zeros(len(zs), bool))
    est, tr = paper_case.track_obstacle(run, m, h_p=h_p, n=n)
    return (m, est, tr) if with_track else (m, est)


def test_paper_obstacle_heading_setpoint_follows_the_switch_within_5_samples():
    _, zs, _ = fly_obstacle(seed=3)
    m, est = run_track(zs)
    r_hat = {k: math.degrees(e.x_filt[m.i_r][1]) for k, e in est.items()}
    assert abs(np.mean([r_hat[k] for k in range(20, 40)]) + 110.0) < 2.0  # on -110 before the switch
    assert abs(r_hat[45] + 70.0) < 5.0  # within 5 samples of the switch at k = 40
    assert np.mean([abs(r_hat[k] + 70.0) < 5.0 for k in range(45, 100)]) > 0.9  # and stays there


def test_paper_obstacle_10_step_prediction_is_calibrated_under_model_mismatch():
    inside = []
    for seed in range(8):
        run = paper_case.fly_obstacle(seed, 110)
        est, _ = paper_case.track_obstacle(run, obstacle_motion(measurement_m=SIGMA_M), n=100)
        inside.append(paper_case.coverage(run, est, tau=10))
    inside = np.concatenate(inside)
    assert 0.90 <= inside.mean() <= 0.99, inside.mean(axis=0)


# --- outliers, fusion, track management -----------------------------------------

def test_outliers_are_all_rejected_and_do_not_spoil_the_track():
    truth, zs, bad = fly_obstacle(seed=11, outliers=0.05)
    _, clean_zs, _ = fly_obstacle(seed=11)
    assert bad.sum() >= 3
    m, est, tr = run_track(zs, with_track=True)
    _, est_clean = run_track(clean_zs)
    # Rejected by the gate, or (before the track is confirmed) left out of its start by the
    # three-sample test (a first-detection start on an outlier lasts at most two samples).
    rejected = np.array([k * TS in tr.discarded or (k in est and bool(est[k].report.rejected[0]))
                         for k in range(100)])
    assert np.all(rejected[bad[:100]]), "an outlier got through"
    assert rejected.sum() <= bad[:100].sum() + 2  # and hardly a good one is lost
    # once confirmed (a first detection on an outlier is the outlier itself, until the start test drops it)
    err = np.array([np.linalg.norm(m.S @ est[k].x_filt - truth[k]) for k in est if est[k].confirmed])
    err_clean = np.array([np.linalg.norm(m.S @ est_clean[k].x_filt - truth[k]) for k in est_clean
                          if est_clean[k].confirmed])
    assert np.sqrt(np.mean(err**2)) <= 1.5 * np.sqrt(np.mean(err_clean**2))


def test_fused_measurements_equal_the_joint_update_and_beat_each_alone():
    m = obstacle_motion()
    x0 = m.state(np.array([V_OBS, 0.3, -400.0]), np.array([V_OBS, 0.3, -400.0]), np.zeros(2))
    P0 = np.eye(m.n) * 4.0
    a = Measurement(0.0, m.S @ x0 + [3.0, -1.0, 0.5], np.diag([4.0, 9.0, 1.0]), "uav1")
    b = Measurement(0.0, m.S @ x0 + [-1.0, 2.0, 0.0], np.diag([16.0, 1.0, 4.0]), "uav2")
    both = ObjectEKF(m, x0, P0)
    both.update([a, b])
    seq = ObjectEKF(m, x0, P0)
    seq.update([a])
    seq.update([b])  # independent noises: sequential = joint
    np.testing.assert_allclose(both.x_filt, seq.x_filt, atol=1e-9)
    np.testing.assert_allclose(both.P_filt, seq.P_filt, atol=1e-9)
    for one in (a, b):
        alone = ObjectEKF(m, x0, P0)
        alone.update([one])
        assert np.trace(m.S @ both.P_filt @ m.S.T) < np.trace(m.S @ alone.P_filt @ m.S.T)


def test_a_faulty_sensor_is_rejected_while_a_good_one_is_fused():
    m = obstacle_motion()
    x0 = m.state(np.array([V_OBS, 0.3, -400.0]), np.array([V_OBS, 0.3, -400.0]), np.zeros(2))
    ekf = ObjectEKF(m, x0, np.eye(m.n) * 4.0)
    good = meas(0.0, m.S @ x0 + [1.0, 0.0, 0.0], 2.0, "uav1")
    faulty = meas(0.0, m.S @ x0 + [0.0, 80.0, 0.0], 2.0, "uav2")
    rep = ekf.update([good, faulty])
    assert rep.rejected == (False, True) and ekf.rejected_total == 1
    assert abs((m.S @ ekf.x_filt)[1] - (m.S @ x0)[1]) < 2.0


def test_an_outlier_at_the_start_is_left_out_of_the_track():
    truth, zs, _ = fly_obstacle(seed=2, n=10)
    zs[1] = zs[1] + [40.0, 0.0, 0.0]
    m = obstacle_motion(measurement_m=SIGMA_M)
    tr = Track(m, start="three")  # the first-detection start: tests/test_imm.py
    est = [tr.step(k * TS, [meas(k * TS, zs[k], SIGMA_M)]) for k in range(6)]
    assert tr.discarded == [0.0, TS]  # the triples holding sample 1 slide past it
    assert est[3] is None and est[4] is not None  # started from samples 2, 3, 4
    np.testing.assert_allclose(m.S @ est[4].x_filt, truth[4], atol=3 * SIGMA_M)


def test_track_starts_from_three_samples_coasts_and_is_dropped():
    truth, zs, _ = fly_obstacle(seed=2, n=40)
    m = obstacle_motion(measurement_m=SIGMA_M, max_gap_s=10.0)
    tr = Track(m, start="three")
    assert tr.step(0.0, [meas(0.0, zs[0], SIGMA_M)]) is None
    assert tr.step(TS, [meas(TS, zs[1], SIGMA_M)]) is None and not tr.initialized
    e1 = tr.step(2 * TS, [meas(2 * TS, zs[2], SIGMA_M)])
    assert e1 is not None
    assert e1.x_filt[m.i_s] == pytest.approx(V_OBS, abs=3.0)
    assert math.degrees(e1.x_filt[m.i_theta]) == pytest.approx(-110.0, abs=15.0)
    for k in range(3, 10):
        tr.step(k * TS, [meas(k * TS, zs[k], SIGMA_M)])
    before = tr.ekf.P_prior.copy()
    e = tr.step(10 * TS, [])  # missed: a prediction only
    assert e.report.nis == () and np.trace(e.P_filt) > np.trace(before) * 0.999
    np.testing.assert_allclose(m.S @ e.x_filt, truth[10], atol=10.0)
    for k in range(11, 16):
        e = tr.step(k * TS, [])
    assert tr.dropped and e is None  # 12 s > max_gap_s = 10 s without an update



@pytest.mark.parametrize("estimator", ["imm", "ekf"])
def test_estimate_lines_are_the_csv_writers_of_one_format_per_cell(estimator):
    """The output rows formatted a row at a time are what csv.writer writes from one f-string per
    cell (headings wrapped, NIS the largest finite one, mode cells empty for a single model)."""
    import io

    from flightsim.estimation.imm import MODE_NAMES
    from flightsim.estimation.trackfile import estimate_lines, estimate_rows

    _, zs, _ = fly_obstacle(seed=4, n=8)
    tr = Track(obstacle_motion(measurement_m=SIGMA_M), estimator=estimator)
    m = tr.motion
    checked = 0
    for k in range(8):
        est = tr.step(k * TS, [meas(k * TS, zs[k], SIGMA_M)], h_p=5)
        if est is None:
            continue
        X = np.vstack([est.x_filt[None, :], est.prediction.states])
        cov = np.concatenate([(m.S @ est.P_filt @ m.S.T)[None], est.prediction.cov_m2])
        nis = [v for v in est.report.nis if math.isfinite(v)]
        probs = dict(zip(est.mode_names, est.mode_probabilities)) if len(est.mode_names) > 1 else {}

        def wrap(a):
            d = math.degrees(math.atan2(math.sin(a), math.cos(a)))
            return 180.0 if d == -180.0 else d

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        for tau in range(len(X)):
            x = X[tau]
            w.writerow([f"{est.t_s:.6f}", str(tau), *(f"{v:.6f}" for v in m.S @ x),
                        *(f"{math.sqrt(max(cov[tau][i, i], 0.0)):.6f}" for i in range(3)),
                        f"{x[m.i_r.start]:.6f}", f"{wrap(x[m.i_r.start + 1]):.6f}",
                        f"{x[m.i_r.start + 2]:.6f}", f"{x[m.i_s]:.6f}", f"{wrap(x[m.i_theta]):.6f}",
                        f"{max(nis):.6g}" if nis else "", str(sum(est.report.rejected)),
                        *(f"{probs[n]:.6f}" if n in probs else "" for n in MODE_NAMES)])
        lines = estimate_lines(tr, est)
        assert "".join(lines) == buf.getvalue()
        assert estimate_rows(tr, est) == list(csv.reader(io.StringIO(buf.getvalue())))
        assert all(c == "" for c in estimate_rows(tr, est)[0][-len(MODE_NAMES):]) == (estimator == "ekf")
        checked += 1
    assert checked >= 5

# --- flightsim track ---------------------------------------------------------------

def _write_meas(path, zs, times, sigma=None):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "x_m", "y_m", "z_m"] + (["sigma_x_m", "sigma_y_m", "sigma_z_m"] if sigma else []))
        for t, z in zip(times, zs):
            w.writerow([t, *z] + ([sigma] * 3 if sigma else []))
    return path


def test_cli_track_writes_estimates_and_predictions(tmp_path, capsys):
    truth, zs, _ = fly_obstacle(seed=4, n=30)
    times = [k * TS for k in range(30) if k != 12]  # one missed sample
    p = _write_meas(tmp_path / "m.csv", [zs[k] for k in range(30) if k != 12], times, sigma=SIGMA_M)
    out = tmp_path / "p.csv"
    assert main(["track", str(p), "--model", str(ROOT / "identification/obstacle.json"), "--horizon", "5",
                 "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == ["t_s", "tau", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m",
                             "r_speed_mps", "r_heading_deg", "r_z_m", "speed_mps", "heading_deg", "nis", "rejected",
                             "p_mode_steady", "p_mode_manoeuvre"]
    assert len(rows) == 30 * 6  # every sample from the first detection (12 is a prediction only), tau 0..5
    p = np.array([[float(r["p_mode_steady"]), float(r["p_mode_manoeuvre"])] for r in rows])
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-5)  # the default IMM's mode probabilities
    by = {(float(r["t_s"]), int(r["tau"])): r for r in rows}
    # (t_s, tau) predicts the position at t_s + tau ts from data up to t_s
    for t in (20.0, 30.0, 40.0):
        for tau in (0, 5):
            r = by[(t, tau)]
            err = np.array([float(r[c]) for c in ("x_m", "y_m", "z_m")]) - truth[round(t / TS) + tau]
            sd = np.array([float(r[c]) for c in ("sigma_x_m", "sigma_y_m", "sigma_z_m")])
            assert np.all(np.abs(err) < 4.0 * sd + 1.0)
    assert by[(24.0, 0)]["nis"] == "" and by[(26.0, 0)]["nis"] != ""  # t = 24 s had no measurement
    assert float(by[(30.0, 1)]["sigma_x_m"]) < float(by[(30.0, 5)]["sigma_x_m"])
    assert "1 track(s)" in capsys.readouterr().out


@pytest.mark.parametrize("content, field, problem", [
    ("t_s,x_m,y_m\n0,1,2\n", "z_m", "missing column"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n4,1,2,3\n2,1,2,3\n", "t_s", "backwards"),
    ("t_s,x_m,y_m,z_m\n0,1,2,3\n3,1,2,3\n", "t_s", "not on the 2 s TCU grid"),
    ("t_s,x_m,y_m,z_m\n0,1,nan,3\n", "y_m", "non-finite"),
    ("t_s,x_m,y_m,z_m,sigma_x_m\n0,1,2,3,1\n", "sigma_y_m", "all three"),
])
def test_cli_track_refuses_bad_measurements(tmp_path, capsys, content, field, problem):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    code = main(["track", str(p), "--model", str(ROOT / "identification/obstacle.json"), "--out",
                 str(tmp_path / "o.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and f"bad.csv: {field}: " in err and problem in err
    assert not (tmp_path / "o.csv").exists()


def test_noise_file_is_validated(tmp_path):
    from flightsim.errors import InputError
    from flightsim.estimation.noise import load_noise

    p = tmp_path / "noise.toml"
    p.write_text("[noise]\nsetpoint_heading_deg = 6.0\nmeasurement_m = 2.0\n")
    cfg = load_noise(p)
    assert cfg.setpoint_heading_rad == pytest.approx(math.radians(6.0)) and cfg.measurement_m == 2.0
    p.write_text("[noise]\nsetpoint_headng_deg = 6.0\n")
    with pytest.raises(InputError, match=r"noise\.toml: noise\.setpoint_headng_deg: unknown field"):
        load_noise(p)
    p.write_text("[noise]\nmeasurement_m = -1.0\n")
    with pytest.raises(InputError, match=r"noise\.measurement_m: must be > 0"):
        load_noise(p)


def test_a_reported_course_is_fused_with_a_wrapping_residual(tmp_path):
    """An object flying due south reports courses of +179 and -179 deg: the residual must wrap."""
    obj = ModelObject(paper_case.TRUE_OBSTACLE, [0.0, 0.0, -400.0], [V_OBS, math.pi, -400.0])
    rng = np.random.default_rng(0)
    p = tmp_path / "south.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "x_m", "y_m", "z_m", "heading_deg", "sigma_heading_deg"])
        for k in range(30):
            pos = obj.state().position_m + rng.normal(0, SIGMA_M, 3)
            course = 180.0 + rng.normal(0, 1.0)
            w.writerow([k * TS, *pos, (course + 180.0) % 360.0 - 180.0, 1.0])  # logged in (-180, 180]
            obj.advance(TS)
    out = tmp_path / "o.csv"
    assert main(["track", str(p), "--model", str(ROOT / "identification/obstacle.json"), "--horizon", "3",
                 "--out", str(out), "--sigma-m", str(SIGMA_M)]) == 0
    # from the second sample: the first detection's estimate has no heading (StartPrior: uniform)
    rows = [r for r in csv.DictReader(out.open()) if r["tau"] == "0"][1:]
    hd = np.array([float(r["heading_deg"]) for r in rows])
    assert np.all(np.abs((hd - 180.0 + 180.0) % 360.0 - 180.0) < 3.0)  # within 3 deg of due south throughout
    assert all(r["rejected"] == "0" for r in rows) and max(float(r["nis"]) for r in rows if r["nis"]) < 25.0


def test_tracks_of_fast_turning_objects_do_not_diverge_after_the_gate_reopens():
    """Pooled over 20 seeds and two noise levels on a truth turning faster than the database model
    (second-order heading at 0.5 rad/s): with the default reopening inflation every detector track
    stays with its object. With the former x25 inflation 14-21 of 40 runs diverged (speed estimate
    negative, errors of kilometres); one divergence in 40 is allowed for the rare seed whose
    turns come two samples apart. The default track (the IMM, additive widening) is held to the same."""
    from flightsim.estimation import truthsim

    truth = next(t for t in truthsim.TRUTH_MODELS if t.name == "heading-lag2-fast")
    model = load_model(ROOT / "identification/obstacle.json", ts_s=TS)
    for options in ({"estimator": "detector", "start": "three"}, {}):
        diverged = 0
        for sigma in (2.0, 5.0):
            motion = MotionModel(model, NoiseConfig(measurement_m=sigma))
            for seed in range(200, 220):
                run = truthsim.synthetic_run(seed, truth, sigma, n=120)
                est = truthsim.track_run(run, motion, **options)
                err = max(float(np.linalg.norm(est[k].prediction.position_m[0] - run.truth_m[k + 1]))
                          for k in est if k + 1 < len(run.truth_m) and k >= 3)
                speed = min(float(est[k].x_filt[motion.i_s]) for k in est if k >= 3)
                diverged += err > 200.0 or speed < 0.0
        assert diverged <= 1, (options, diverged)
