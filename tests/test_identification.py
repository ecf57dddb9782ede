"""Identification: known systems recovered, bad data refused, model files round-trip."""

import csv
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from flightsim.cli import main
from flightsim.errors import InputError
from flightsim.identification.data import Record, read_steptest_csv
from flightsim.identification.identify import identify
from flightsim.identification.model import load_model, save_model
from flightsim.identification.oe import fit_oe, fit_percent, step_down, step_up

ROOT = Path(__file__).resolve().parents[1]

TS = 2.0
# (G(z) without delay, extra delay): one per channel, as the identification sees them.
KNOWN = (
    (control.tf([0.35], [1.0, -0.65], dt=TS), 0),
    (control.tf([0.30, 0.15], [1.0, -1.10, 0.55], dt=TS), 1),
    (control.tf([0.03, 0.025, 0.01], [1.0, -1.9, 1.305, -0.34], dt=TS), 2),
)


def _steps(rng, n, hold=(8, 30), amp=1.0):
    u, k = np.zeros(n), 10
    while k < n:
        h = int(rng.integers(*hold))
        u[k:k + h] = rng.uniform(-amp, amp)
        k += h
    return u


def _response(G, d, u):
    Gd = G * control.tf([1.0], [1.0] + [0.0] * d, dt=TS) if d else G
    return np.asarray(control.forced_response(Gd, np.arange(len(u)) * TS, u).outputs).reshape(-1)


def _records(seed, n=800, noise=0.005):
    """Three channels driven by random steps from rest, with white output noise."""
    rng = np.random.default_rng(seed)
    u = np.column_stack([_steps(rng, n) for _ in KNOWN])
    y = np.column_stack([_response(G, d, u[:, c]) for c, (G, d) in enumerate(KNOWN)])
    y += noise * rng.standard_normal(y.shape)
    return Record(f"synthetic-{seed}", "0" * 64, TS, np.arange(n) * TS, u, y, 0)


def test_reflection_coefficients_round_trip():
    a = np.real(np.poly([0.9, 0.5 + 0.3j, 0.5 - 0.3j]))
    np.testing.assert_allclose(step_up(step_down(a)), a, atol=1e-12)
    assert np.all(np.abs(step_down(a)) < 1.0)


def test_known_systems_are_recovered_from_noisy_data():
    model, results = identify([_records(1)], [_records(2)], name="known")
    for ch, (G, d), res in zip(model.channels, KNOWN, results):
        assert (ch.order, ch.delay) == (len(G.den[0][0]) - 1, d), res.name
        true_p, got_p = np.sort_complex(G.poles()), np.sort_complex(ch.poles)
        np.testing.assert_allclose(got_p, true_p, rtol=0.02, atol=0.0, err_msg=res.name)
        assert ch.dc_gain == pytest.approx(float(np.real(G.dcgain())), rel=0.02), res.name
        assert ch.fit_validation_pct > 90.0
    # The realization is python-control's: each diagonal entry of G is the channel.
    assert model.G.ninputs == 3 and model.G.noutputs == 3
    assert model.n_states == sum(ch.order + ch.delay for ch in model.channels)
    assert np.all(model.G.D == 0.0)
    w = np.array([0.05, 0.4, 1.2])
    for i, (G, d) in enumerate(KNOWN):
        for j in range(3):
            resp = model.G[i, j].frequency_response(w).complex.reshape(-1)
            if i == j:
                expect = (G * control.tf([1.0], [1.0] + [0.0] * d, dt=TS)).frequency_response(w).complex.reshape(-1)
                np.testing.assert_allclose(resp, expect, rtol=0.03, atol=0.01)  # |G| ~ 1 at low frequency
            else:
                np.testing.assert_allclose(resp, 0.0, atol=1e-12)


def test_output_error_beats_equation_error_on_coloured_noise():
    """The fit minimises the simulation error, which is what the planner relies on."""
    rng = np.random.default_rng(5)
    G, d = KNOWN[1]
    u = _steps(rng, 300)
    y = _response(G, d, u) + 0.05 * rng.standard_normal(300)
    f = fit_oe([u], [y], 2, 1)
    uv = _steps(np.random.default_rng(6), 300)
    yv = _response(G, d, uv)
    assert fit_percent([yv], [f.simulate(uv)]) > 97.0


def test_delay_free_first_order_is_not_overfitted():
    rng = np.random.default_rng(3)
    G = control.tf([0.4], [1.0, -0.6], dt=TS)
    recs = []
    for seed in (10, 11):
        r = np.random.default_rng(seed)
        u = np.column_stack([_steps(r, 300) for _ in range(3)])
        y = np.column_stack([_response(G, 0, u[:, c]) for c in range(3)]) + 0.02 * rng.standard_normal((300, 3))
        recs.append(Record(f"s{seed}", "0" * 64, TS, np.arange(300) * TS, u, y, 0))
    model, _ = identify([recs[0]], [recs[1]], name="first")
    assert all((ch.order, ch.delay) == (1, 0) for ch in model.channels)


# --- step-test CSVs -------------------------------------------------------------

COLUMNS = ("t_s", "x_m", "y_m", "z_m", "speed_xy_mps", "heading_deg", "r_speed_mps", "r_heading_deg", "r_z_m",
           "airspeed_mps", "roll_deg", "pitch_deg", "throttle_norm")


def write_csv(path, rec, drop=None, sub_s=0.5):
    """``rec`` as a step-test CSV logged every ``sub_s`` (outputs held between TCU samples)."""
    per = round(rec.ts_s / sub_s)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([c for c in COLUMNS if c != drop])
        for k in range(rec.n):
            for j in range(per if k + 1 < rec.n else 1):
                row = {"t_s": rec.t_s[k] + j * sub_s, "x_m": 0.0, "y_m": 0.0, "airspeed_mps": rec.y[k, 0],
                       "roll_deg": 0.0, "pitch_deg": 0.0, "throttle_norm": 0.5,
                       "speed_xy_mps": 22.0 + rec.y[k, 0], "heading_deg": math.degrees(rec.y[k, 1]),
                       "z_m": -400.0 + rec.y[k, 2], "r_speed_mps": 22.0 + rec.u[k, 0],
                       "r_heading_deg": math.degrees(rec.u[k, 1]), "r_z_m": -400.0 + rec.u[k, 2]}
                w.writerow([f"{row[c]:.9f}" for c in COLUMNS if c != drop])
    return path


def test_csv_round_trip_samples_at_ts(tmp_path):
    rec = _records(1, n=50)
    got = read_steptest_csv(write_csv(tmp_path / "a.csv", rec), TS)
    assert got.n == rec.n and got.off_grid_changes == 0
    np.testing.assert_allclose(got.t_s - got.t_s[0], rec.t_s, atol=1e-9)
    np.testing.assert_allclose(got.u[:, 0], 22.0 + rec.u[:, 0], atol=1e-8)
    np.testing.assert_allclose(got.y[:, 2], -400.0 + rec.y[:, 2], atol=1e-8)


def test_heading_is_unwrapped_and_setpoint_taken_the_short_way(tmp_path):
    p = tmp_path / "wrap.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for k in range(41):
            t = 0.5 * k
            hd = 170.0 + min(t, 10.0) * 2.0  # 170 -> 190, logged wrapped as -170
            hd = (hd + 180.0) % 360.0 - 180.0
            r = 170.0 if t < 2.0 else -170.0
            w.writerow([t, 0, 0, -400, 22, hd, 22, r, -400, 22, 0, 0, 0.5])
    rec = read_steptest_csv(p, TS)
    assert np.all(np.diff(rec.y[:, 1]) >= -1e-12)  # no jump of -360 deg
    assert math.degrees(rec.y[-1, 1]) == pytest.approx(190.0)
    assert math.degrees(rec.u[-1, 1]) == pytest.approx(190.0)  # -170 deg, reached by turning right


def test_off_grid_setpoint_changes_are_counted(tmp_path):
    p = tmp_path / "off.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for k in range(81):
            t = 0.5 * k
            r = 22.0 + (t >= 4.0) + (t >= 9.5)  # 4 s is on the 2 s grid set by the first change, 9.5 s is not
            w.writerow([t, 0, 0, -400, 22, 0, r, 0, -400, 22, 0, 0, 0.5])
    assert read_steptest_csv(p, TS).off_grid_changes == 1


def _error(fn, *args, **kw) -> str:
    with pytest.raises(InputError) as exc:
        fn(*args, **kw)
    return str(exc.value)


def test_missing_column(tmp_path):
    p = write_csv(tmp_path / "m.csv", _records(1, n=30), drop="r_z_m")
    msg = _error(read_steptest_csv, p, TS)
    assert "m.csv" in msg and "r_z_m" in msg and "missing column" in msg


def test_non_monotonic_time(tmp_path):
    p = write_csv(tmp_path / "t.csv", _records(1, n=30))
    lines = p.read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    p.write_text("\n".join(lines) + "\n")
    msg = _error(read_steptest_csv, p, TS)
    assert "t.csv" in msg and "not strictly increasing" in msg


def test_non_finite_value(tmp_path):
    p = write_csv(tmp_path / "n.csv", _records(1, n=30))
    lines = p.read_text().splitlines()
    lines[3] = ",".join(["nan" if i == 4 else v for i, v in enumerate(lines[3].split(","))])
    p.write_text("\n".join(lines) + "\n")
    assert "speed_xy_mps" in _error(read_steptest_csv, p, TS)


def test_too_short_for_the_order(tmp_path):
    short = read_steptest_csv(write_csv(tmp_path / "s.csv", _records(1, n=20)), TS)
    msg = _error(identify, [short], [short], name="x")
    assert "s.csv" in msg and "too short for order 3 with delay 2" in msg


def test_no_excitation_on_a_channel(tmp_path):
    rec = _records(1, n=100)
    u = rec.u.copy()
    u[:, 2] = 0.0
    flat = Record("flat.csv", rec.sha256, TS, rec.t_s, u, rec.y, 0)
    msg = _error(identify, [flat], [rec], name="x")
    assert "flat.csv" in msg and "r_z_m" in msg and "no excitation" in msg


def test_an_integrating_loop_has_no_stable_model():
    rec = _records(1, n=300)
    y = rec.y.copy()
    y[:, 0] = np.cumsum(rec.u[:, 0])  # speed that integrates its setpoint: no closed loop at all
    rec = Record("drift.csv", rec.sha256, TS, rec.t_s, rec.u, y, 0)
    msg = _error(identify, [rec], None, name="x", max_order=2, max_delay=0)
    assert "drift.csv" in msg and "no stable model" in msg


def test_cli_identify_from_csv_files(tmp_path, capsys):
    est = write_csv(tmp_path / "est.csv", _records(1))
    val = write_csv(tmp_path / "val.csv", _records(2))
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    assert main(["identify", str(est), "--validate", str(val), "--out", str(out), "--plot", str(png)]) == 0
    m = load_model(out)
    assert [(ch.order, ch.delay) for ch in m.channels] == [(1, 0), (2, 1), (3, 2)]
    assert png.stat().st_size > 10_000
    prov = json.loads(out.read_text())["provenance"]
    assert [d["file"] for d in prov["data"]] == ["est.csv", "val.csv"]
    assert "validation 9" in capsys.readouterr().out


def test_cli_identify_refuses_bad_data_in_one_line(tmp_path, capsys):
    bad = write_csv(tmp_path / "bad.csv", _records(1, n=30), drop="t_s")
    assert main(["identify", str(bad), "--out", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "bad.csv" in err and "t_s" in err and "\n" not in err
    assert not (tmp_path / "m.json").exists()


# --- model files ----------------------------------------------------------------

def test_model_file_round_trip(tmp_path):
    model, _ = identify([_records(1)], [_records(2)], name="rt", airframe="synthetic")
    save_model(model, tmp_path / "rt.json")
    back = load_model(tmp_path / "rt.json", ts_s=TS)
    for a, b in zip(model.channels, back.channels):
        np.testing.assert_array_equal(a.num, b.num)
        np.testing.assert_array_equal(a.den, b.den)
        assert (a.delay, a.fit_validation_pct) == (b.delay, pytest.approx(b.fit_validation_pct, abs=1e-3))
    for m in ("A_G", "B_G", "C_G"):
        np.testing.assert_array_equal(getattr(model, m), getattr(back, m))
    assert back.meta["airframe"] == "synthetic" and back.meta["provenance"]["data"]


def _model_dict():
    return json.loads((ROOT / "identification/target.json").read_text())


@pytest.mark.parametrize("edit, field, problem", [
    (lambda d: d["channels"]["speed"].update(nmu=[1.0]), "channels.speed.nmu", "unknown field"),
    (lambda d: d["channels"].pop("heading"), "channels.heading", "missing"),
    (lambda d: d["channels"]["speed"].update(den=[float("nan"), 1.0]), "channels.speed.den[0]", "finite"),
    (lambda d: d["channels"]["speed"].update(num=[1.0, 0.0]), "channels.speed.num", "strictly proper"),
    (lambda d: d["channels"]["altitude"].update(den=[15.0, -1.0]), "channels.altitude.den", "unstable"),
    (lambda d: d["channels"]["altitude"].update(delay_s=3.0), "channels.altitude.delay_s", "whole number"),
    (lambda d: d.update(version=7), "version", "version 1"),
    (lambda d: d["channels"]["speed"].update(input="r_z_m"), "channels.speed.input", "r_speed_mps"),
])
def test_bad_model_files_name_file_and_field(tmp_path, edit, field, problem):
    d = _model_dict()
    edit(d)
    p = tmp_path / "bad-model.json"
    p.write_text(json.dumps(d))
    msg = _error(load_model, p, ts_s=TS)
    assert msg.startswith(f"{p}: {field}") and problem in msg


def test_continuous_model_needs_a_period_and_a_discrete_one_its_own(tmp_path):
    assert "TCU period" in _error(load_model, ROOT / "identification/target.json")
    assert "identified at 2 s" in _error(load_model, ROOT / "identification/uav.json", ts_s=1.0)


def test_declared_continuous_models_are_discretized_exactly_for_steps():
    """ZOH is exact for piecewise-constant setpoints: samples of the continuous step response."""
    m = load_model(ROOT / "identification/obstacle.json", ts_s=TS)
    t = np.arange(0, 80.0 + 1e-9, TS)
    for ch in m.channels:
        y_c = control.step_response(ch.continuous, T=t).outputs.reshape(-1)
        y_d = control.step_response(ch.tf_delayed, T=t).outputs.reshape(-1)
        np.testing.assert_allclose(y_d, y_c, atol=1e-9)
    x = m.steady_state([16.7, -1.9, -400.0])
    np.testing.assert_allclose(m.C_G @ x, [16.7, -1.9, -400.0], rtol=1e-12)


# --- identification plans -------------------------------------------------------

def test_plan_typo_names_file_and_field(tmp_path):
    from flightsim.identification.plan import load_identification_plan

    text = (ROOT / "identification/plans/uav.toml").read_text().replace("duration_s = 400", "duraton_s = 400", 1)
    p = tmp_path / "typo.toml"
    p.write_text(text)
    msg = _error(load_identification_plan, p)
    assert msg.startswith(f"{p}: validation[0]") and "duraton_s" in msg


def test_plan_needs_validation_tests(tmp_path):
    from flightsim.identification.plan import load_identification_plan

    text = (ROOT / "identification/plans/uav.toml").read_text()
    p = tmp_path / "noval.toml"
    p.write_text(text[:text.index("[[validation]]")])
    assert "validation" in _error(load_identification_plan, p)
