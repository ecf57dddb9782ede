"""Output-error identification pinned independently: the simulation against a difference equation
written out by hand, the parameter Jacobian against finite differences, the pole stabilisation, the
fit percentage and the sample budget worked by hand."""

import numpy as np
import pytest

from flightsim.identification import oe


def by_hand(b, a, d, u):
    """y(k) = -sum a_i y(k-i) + sum b_i u(k-i-d), from the steady state of u[0]."""
    n = len(b)
    g = sum(b) / sum(a)
    y = np.full(len(u), g * u[0])
    for k in range(len(u)):
        acc = 0.0
        for i in range(1, n + 1):
            yk = y[k - i] if k - i >= 0 else g * u[0]
            uk = u[k - i - d] if k - i - d >= 0 else u[0]
            acc += -a[i] * yk + b[i - 1] * uk
        y[k] = acc
    return y


CASES = [(np.array([0.3]), np.array([1.0, -0.7]), 0),
         (np.array([0.1, 0.05]), np.array([1.0, -1.2, 0.4]), 2),
         (np.array([0.02, -0.01, 0.03]), np.array([1.0, -1.5, 0.8, -0.1]), 1)]


@pytest.mark.parametrize("b, a, d", CASES)
def test_simulation_is_the_difference_equation_from_trim(b, a, d):
    rng = np.random.default_rng(0)
    u = 3.0 + np.cumsum(rng.normal(0, 0.3, 60))
    np.testing.assert_allclose(oe.simulate(b, a, d, u), by_hand(b, a, d, u), rtol=1e-10, atol=1e-10)
    fit = oe.SisoFit(len(b), d, b, a, 0.0)
    np.testing.assert_allclose(fit.simulate(u), by_hand(b, a, d, u), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("b, a, d", CASES)
def test_jacobian_equals_finite_differences_of_the_simulation(b, a, d):
    rng = np.random.default_rng(1)
    u = 3.0 + np.cumsum(rng.normal(0, 0.3, 50))
    n = len(b)
    J = oe._jacobian(b, a, d, u, oe.simulate(b, a, d, u))
    h = 1e-6
    for j in range(n):  # d / d a_(j+1)
        e = np.zeros(n + 1)
        e[j + 1] = h
        fd = (oe.simulate(b, a + e, d, u) - oe.simulate(b, a - e, d, u)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-5, atol=1e-7)
    for i in range(n):  # d / d b_(i+1)
        e = np.zeros(n)
        e[i] = h
        fd = (oe.simulate(b + e, a, d, u) - oe.simulate(b - e, a, d, u)) / (2 * h)
        np.testing.assert_allclose(J[:, n + i], fd, rtol=1e-5, atol=1e-7)


def test_stabilisation_reflects_and_pulls_poles_inside_the_margin():
    m = oe.MARGIN
    a = np.poly([1.25, 0.5])  # a pole outside: reflected to 0.8
    np.testing.assert_allclose(np.sort(np.roots(oe._stabilise(a)).real), [0.5, 0.8], atol=1e-9)
    a = np.poly([0.9999, -0.3])  # a pole on the edge: pulled in to 1 - 2 margin
    np.testing.assert_allclose(np.sort(np.roots(oe._stabilise(a)).real), [-0.3, 1 - 2 * m], atol=1e-9)
    a = np.poly([0.6, 0.2])  # inside: unchanged
    np.testing.assert_allclose(oe._stabilise(a), a, atol=1e-12)


def test_fit_percent_worked_by_hand():
    y = [np.array([1.0, 2.0, 3.0]), np.array([10.0, 12.0])]
    s = [np.array([1.0, 2.0, 4.0]), np.array([10.0, 11.0])]
    # ||y - s|| = sqrt(1 + 1) ; ||y - mean_each|| = sqrt(2 + 2)
    assert oe.fit_percent(y, s) == pytest.approx(100.0 * (1.0 - np.sqrt(2.0) / 2.0), rel=1e-12)
    assert np.isnan(oe.fit_percent([np.ones(4)], [np.zeros(4)]))  # a constant output: no fit to speak of
    assert oe.fit_percent(y, y) == 100.0


def test_reflection_parameterisation_round_trips():
    rng = np.random.default_rng(3)
    for _ in range(20):
        k = rng.uniform(-0.95, 0.95, 3)
        a = oe.step_up(k)
        assert a[0] == 1.0 and np.all(np.abs(np.roots(a)) < 1.0)
        np.testing.assert_allclose(oe.step_down(a), k, atol=1e-10)


def test_sample_budget_worked_by_hand():
    # five per parameter (2 n), plus the delay and the n samples before the first regressor
    assert oe.min_samples(1, 0) == 12
    assert oe.min_samples(2, 3) == 26
    assert oe.min_samples(3, 1) == 35


@pytest.mark.parametrize("b, a, d", CASES[:2])
def test_noise_free_data_is_fitted_exactly(b, a, d):
    rng = np.random.default_rng(4)
    us = [2.0 + np.repeat(rng.normal(0, 1, 12), 8) for _ in range(2)]
    ys = [oe.simulate(b, a, d, u) for u in us]
    f = oe.fit_oe(us, ys, len(b), d)
    np.testing.assert_allclose(f.a, a, atol=1e-5)
    np.testing.assert_allclose(f.b, b, atol=1e-5)
    assert oe.fit_percent(ys, [f.simulate(u) for u in us]) > 99.99



def test_each_start_of_a_fit_has_the_documented_evaluation_budget(monkeypatch):
    """100 (2 n + 1) residual evaluations per start bound `flightsim identify`'s time: a fit of the wrong
    order can use them all (700 were measured for n = 3), so a larger budget is a slower tool, a smaller
    one an unconverged fit."""
    asked = []
    real = oe.least_squares

    def spy(*args, **kw):
        asked.append(kw.get("max_nfev"))
        return real(*args, **kw)

    monkeypatch.setattr(oe, "least_squares", spy)
    rng = np.random.default_rng(5)
    us = [2.0 + np.repeat(rng.normal(0, 1, 12), 8) for _ in range(2)]
    b, a, d = CASES[0]
    ys = [oe.simulate(b, a, d, u) for u in us]
    for n in (1, 2, 3):
        asked.clear()
        oe.fit_oe(us, ys, n, d)
        assert asked and set(asked) == {100 * (2 * n + 1)}

# --- model files ---------------------------------------------------------------------------------------

import json
from pathlib import Path

from flightsim.errors import InputError
from flightsim.identification.model import load_model, save_model

ROOT = Path(__file__).resolve().parents[1]


def test_a_saved_model_keeps_everything_and_loads_to_the_same_model(tmp_path):
    m = load_model(ROOT / "identification/uav.json")
    save_model(m, tmp_path / "m.json")
    orig, back = json.loads((ROOT / "identification/uav.json").read_text()), json.loads((tmp_path / "m.json").read_text())
    for key in ("selection", "provenance", "airframe", "description", "name", "ts_s", "format", "version"):
        assert back[key] == orig[key], key
    for ch in orig["channels"]:
        for k in ("num", "den", "delay_samples", "fit_estimation_pct", "fit_validation_pct"):
            assert back["channels"][ch][k] == pytest.approx(orig["channels"][ch][k], rel=1e-12), (ch, k)
    m2 = load_model(tmp_path / "m.json")
    np.testing.assert_array_equal(m2.A_G, m.A_G)
    assert [c.fit_validation_pct for c in m2.channels] == [c.fit_validation_pct for c in m.channels]
    # loaded at its own period, or asked for it: the same; asked for another: refused, naming ts_s
    assert load_model(tmp_path / "m.json", ts_s=m.ts_s).ts_s == m.ts_s
    with pytest.raises(InputError, match="ts_s"):
        load_model(tmp_path / "m.json", ts_s=m.ts_s * 2)


@pytest.mark.parametrize("edit, field, words", [
    (lambda c: c.update(num=[1.0, 0.5], den=[1.0, -0.5]), "channels.speed.num", "strictly proper"),
    (lambda c: c.update(den=[1.0, -1.5]), "channels.speed.den", "unstable"),
    (lambda c: c.update(num=[0.0, 0.0]), "channels.speed.num", "all coefficients are zero"),
    (lambda c: c.update(num=[0.5], den=[5e-324, 1.0]), "channels.speed.den", "cannot be realized numerically"),
    (lambda c: c.update(input="r_heading_rad"), "channels.speed.input", "maps r_speed_mps -> speed_mps"),
])
def test_a_bad_channel_names_the_file_the_field_and_the_problem(tmp_path, edit, field, words):
    d = json.loads((ROOT / "identification/uav.json").read_text())
    edit(d["channels"]["speed"])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        load_model(p)
    msg = str(e.value)
    assert str(p) in msg and field in msg and words in msg, msg


def test_the_sampling_grid_is_anchored_on_the_first_setpoint_change(tmp_path):
    import csv

    from flightsim.flight.steptest import COLUMNS
    from flightsim.identification.data import read_steptest_csv
    p = tmp_path / "late.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for k in range(60):
            t = 3.25 + 0.25 * k  # the log starts at 3.25 s; the setpoint steps at 6.75 s
            r = 22.0 + (t >= 6.75)
            w.writerow([t, 0, 0, -400, 22, 0, r, 0, -400, 22, 0, 0, 0.5])
    rec = read_steptest_csv(p, 2.0)
    # the grid runs through 6.75 s: 4.75, 6.75, 8.75, ... (3.25 + fmod(6.75 - 3.25, 2))
    assert rec.t_s[0] == pytest.approx(4.75)
    np.testing.assert_allclose(np.diff(rec.t_s), 2.0)
    assert rec.off_grid_changes == 0
    k = int(np.argmin(np.abs(rec.t_s - 6.75)))
    assert rec.t_s[k] == pytest.approx(6.75) and rec.u[k, 0] == 23.0 and rec.u[k - 1, 0] == 22.0


def test_an_identification_plan_gets_the_documented_defaults(tmp_path):
    from flightsim.identification.plan import load_identification_plan
    p = tmp_path / "plan.toml"
    p.write_text('''name = "mini"
aircraft = "uav"

[[estimation]]
name = "est-a"
duration_s = 40
[estimation.initial]
speed_mps = 22.0
heading_deg = 0.0
z_m = -400.0

[[estimation]]
name = "est-b"
duration_s = 40
[estimation.initial]
speed_mps = 22.0
heading_deg = 0.0
z_m = -400.0

[[validation]]
name = "val-a"
duration_s = 40
[validation.initial]
speed_mps = 22.0
heading_deg = 0.0
z_m = -400.0
''')
    plan = load_identification_plan(p)
    assert (plan.name, plan.aircraft, plan.ts_s, plan.max_order, plan.max_delay) == ("mini", "uav", 2.0, 3, 2)
    assert [(t.name, t.role) for t in plan.tests] == [("est-a", "estimation"), ("est-b", "estimation"),
                                                      ("val-a", "validation")]
    for t in plan.tests:
        assert (t.plan.rate_hz, t.plan.sample_s) == (120.0, 0.1)
    assert [t.plan.seed for t in plan.tests] == [1, 2, 1]  # 1 + the test's index within its role
