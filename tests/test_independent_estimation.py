"""Estimation pinned against independent computations: finite differences of ``f``, the sample
covariance of Monte Carlo propagation, the structure of the noise covariances worked from the
paper's equations, and the EKF's manoeuvre handling driven by measurements built to trigger it.

Estimators are named explicitly (``detector=``/``gate=``) so that these hold whatever the defaults are.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from flightsim.estimation.ekf import Measurement, ObjectEKF, fuse, straight_line_nis
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]
MODELS = ["obstacle", "target", "uav", "c172p"]


def motion(name="obstacle", ts=2.0, **noise):
    return MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=ts), NoiseConfig(**noise))


def random_state(m, rng):
    y = np.array([rng.uniform(5, 30), rng.uniform(-math.pi, math.pi), rng.uniform(-600, -100)])
    r = y + rng.normal(0, [2.0, 0.3, 10.0])
    x = m.state(r, y, rng.uniform(-500, 500, 2))
    x[m.i_G] += rng.normal(0, 0.5, m.n_G)  # off the steady state: f must not depend on it being steady
    return x


# --- f and its Jacobian ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", MODELS)
def test_jacobian_equals_central_finite_differences_of_f(name):
    m = motion(name)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_state(m, rng)
        J = np.empty((m.n, m.n))
        for j in range(m.n):
            h = 1e-6 * max(1.0, abs(x[j]))
            e = np.zeros(m.n)
            e[j] = h
            J[:, j] = (m.f(x + e) - m.f(x - e)) / (2 * h)
        np.testing.assert_allclose(m.jacobian(x), J, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_f_is_the_state_equation_worked_by_hand(name):
    """eq. 13 written out from the model's own A_G, B_G, C_G (not through the class)."""
    m = motion(name)
    mod = load_model(ROOT / f"identification/{name}.json", ts_s=2.0)
    x = random_state(m, np.random.default_rng(5))
    ng = mod.n_states
    r, g = x[:3], x[3:3 + ng]
    s, th = x[3 + ng], x[4 + ng]
    g1 = mod.A_G @ g + mod.B_G @ r
    want = np.concatenate([r, g1, mod.C_G @ g1, [x[6 + ng] + 2.0 * s * math.cos(th), x[7 + ng] + 2.0 * s * math.sin(th)]])
    np.testing.assert_allclose(m.f(x), want, rtol=1e-12, atol=1e-9)
    # the selections of eqs. 15, 16: x, y, z
    np.testing.assert_array_equal(m.S @ x, [x[6 + ng], x[7 + ng], x[5 + ng]])


# --- the noise covariances ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", MODELS)
def test_noise_covariances_have_the_structure_of_eq13(name):
    c = NoiseConfig(setpoint_speed_mps=0.7, setpoint_heading_rad=0.05, setpoint_z_m=1.3, loop_speed_mps=0.4,
                    loop_heading_rad=0.03, loop_z_m=0.6, linearization_m=0.9, maneuver_inflation=7.0)
    m = MotionModel(load_model(ROOT / f"identification/{name}.json", ts_s=2.0), c)
    W = m.W_nl
    np.testing.assert_allclose(W, W.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(W) > -1e-9)
    # setpoint random walk: independent, with its own variances, uncorrelated with the loop
    np.testing.assert_allclose(W[m.i_r, m.i_r], np.diag([0.7**2, 0.05**2, 1.3**2]), atol=1e-15)
    assert np.all(W[m.i_r, 3:] == 0)
    # the outputs are C_G times the loop states, noise included
    WG = W[m.i_G, m.i_G]
    np.testing.assert_allclose(W[m.i_y, m.i_y], m.C_G @ WG @ m.C_G.T, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(W[m.i_y, m.i_G], m.C_G @ WG, rtol=1e-9, atol=1e-15)
    # one sample of loop disturbance moves each output by its sigma (w in output units)
    np.testing.assert_allclose(np.sqrt(np.diag(W[m.i_y, m.i_y])), [0.4, 0.03, 0.6], rtol=1e-9)
    # no noise on the planar position in eq. 13; eq. 14 adds the linearization error there only
    assert np.all(W[m.i_n, :] == 0)
    D = m.W_l - W
    np.testing.assert_allclose(D[m.i_n, m.i_n], np.eye(2) * 0.9**2, atol=1e-15)
    D[m.i_n, m.i_n] = 0
    assert np.all(D == 0)
    # the manoeuvre level: the setpoint block times the inflation, nothing else
    E = m.W_l_maneuver.copy()
    np.testing.assert_allclose(E[m.i_r, m.i_r], 7.0 * m.W_l[m.i_r, m.i_r], rtol=1e-12)
    E[m.i_r, m.i_r] = m.W_l[m.i_r, m.i_r]
    np.testing.assert_array_equal(E, m.W_l)


@pytest.mark.parametrize("linear", [False, True])
def test_sampled_noise_has_the_covariance_it_claims(linear):
    m = motion("obstacle")
    rng = np.random.default_rng(8)
    draws = np.array([m.sample_noise(rng, linear=linear) for _ in range(20000)])
    W = m.W_l if linear else m.W_nl
    sd = np.sqrt(np.diag(W))
    emp = np.cov(draws.T)
    # 20000 draws: the relative standard error of a variance is sqrt(2/20000) = 1 %
    for i in range(m.n):
        if sd[i] == 0:
            assert np.all(draws[:, i] == 0)
        else:
            assert abs(emp[i, i] / W[i, i] - 1) < 0.05
    k = sd > 0
    s = sd[k]
    np.testing.assert_allclose(emp[np.ix_(k, k)] / np.outer(s, s), W[np.ix_(k, k)] / np.outer(s, s), atol=0.05)


# --- the EKF prediction against Monte Carlo ------------------------------------------------------------

def test_predicted_covariance_equals_the_monte_carlo_sample_covariance():
    """P(k+1|k) = A P A^T + W_l against states drawn from N(x, P), propagated by f with noise
    drawn from W_nl by numpy (not the class's sampler), plus the linearization term of eq. 14."""
    m = motion("obstacle")
    rng = np.random.default_rng(12)
    x = random_state(m, rng)
    x[m.i_s] = 15.0
    L = rng.normal(0, 1, (m.n, m.n)) * 0.01
    P = L @ L.T + np.diag(np.full(m.n, 1e-4))
    P[m.i_n, m.i_n] += np.eye(2) * 4.0
    P[m.i_theta, m.i_theta] += 0.02**2
    P[m.i_s, m.i_s] += 0.5**2
    ekf = ObjectEKF(m, x, P, detector=False, gate=False)
    ekf.predict()
    N = 40000
    xs = rng.multivariate_normal(x, P, size=N)
    w = rng.multivariate_normal(np.zeros(m.n), m.W_nl, size=N, method="eigh")
    nxt = np.array([m.f(v) for v in xs]) + w
    emp = np.cov(nxt.T)
    emp[m.i_n, m.i_n] += np.eye(2) * m.noise.linearization_m**2
    np.testing.assert_allclose(ekf.x_prior, m.f(x), atol=1e-9)
    assert np.all(np.abs(nxt.mean(axis=0) - m.f(x)) <= 0.05 + 4 * np.sqrt(np.diag(emp) / N))
    sd = np.sqrt(np.diag(emp))
    # variances within 5 % (standard error 0.7 % at N = 40000; the linearization of a 0.03 rad spread: < 1 %)
    np.testing.assert_allclose(np.diag(ekf.P_prior), np.diag(emp), rtol=0.05)
    np.testing.assert_allclose(ekf.P_prior / np.outer(sd, sd), emp / np.outer(sd, sd), atol=0.03)


def test_prediction_with_the_detector_on_uses_the_manoeuvre_noise():
    m = motion("obstacle")
    x = random_state(m, np.random.default_rng(1))
    P = np.eye(m.n)
    for flag, W in ((False, m.W_l), (True, m.W_l_maneuver)):
        ekf = ObjectEKF(m, x, P, detector=True)
        ekf.maneuvering = flag
        ekf.predict()
        A = m.jacobian(x)
        np.testing.assert_allclose(ekf.P_prior, A @ P @ A.T + W, rtol=1e-10, atol=1e-10)


# --- gating, reopening, detector ----------------------------------------------------------------------

TS = 2.0
SIG = 3.0


def steady_ekf(m, v=15.0, heading=0.4, detector=True):
    y = np.array([v, heading, -400.0])
    x0 = m.state(y, y, np.zeros(2))
    P0 = np.diag(np.r_[np.full(3, 0.1), np.full(m.n_G, 0.1), 0.1, 0.01, 1.0, 4.0, 4.0])
    P0 = m.initial_map() @ np.diag([0.5, 0.05, 2.0, 0.5, 0.02, 2.0, 4.0, 4.0]) ** 2 @ m.initial_map().T
    return ObjectEKF(m, x0, P0, detector=detector), x0


def meas(t, p, sigma=SIG, heading=None, hsig=0.05):
    return Measurement(t, np.asarray(p, dtype=float), np.eye(3) * sigma**2, "s", heading, hsig)


def fly_straight(ekf, m, k_n, t0=0.0, noise=None):
    """Update with exact measurements of the prior's own position (then predict), k_n samples."""
    for k in range(k_n):
        p = m.S @ ekf.x_prior
        ekf.update([meas(t0 + k * TS, p + (0 if noise is None else noise[k]))])
        ekf.predict()
    return t0 + k_n * TS


def test_two_rejections_on_a_new_straight_line_reopen_the_gate_with_the_setpoint_block_inflated():
    m = motion("obstacle", measurement_m=SIG, reopen_inflation=6.0)
    ekf, _ = steady_ekf(m)
    t = fly_straight(ekf, m, 6)
    # The object turns hard (a manoeuvre the random walk did not foresee) and flies straight on:
    # last used, first and second rejected positions on one line.
    p0 = ekf._last_used[1]
    off = np.array([-60.0 * math.sin(0.4), 60.0 * math.cos(0.4), 0.0])
    p1 = m.S @ ekf.x_prior + off
    r1 = ekf.update([meas(t, p1)])
    assert r1.rejected == (True,) and not r1.reopened
    ekf.predict()
    p2 = p1 + (p1 - p0)
    P_before = ekf.P_prior.copy()
    nis, rejected, reopened = ekf.gate([meas(t + TS, p2)])
    assert reopened and rejected == [False]
    P_after = ekf._kf.P
    i_r = m.i_r
    np.testing.assert_allclose(P_after[i_r, i_r], 6.0 * P_before[i_r, i_r], rtol=1e-12)
    mask = np.ones_like(P_before, bool)
    mask[i_r, i_r] = False
    np.testing.assert_array_equal(P_after[mask], P_before[mask])
    # the NIS reported are those against the widened prior
    assert nis[0] == pytest.approx(ekf.nis(meas(t + TS, p2)), rel=1e-12)
    assert ekf.consecutive_rejections == 0 and ekf.rejected_total == 1


def test_isolated_outliers_do_not_reopen_the_gate_until_too_many_in_a_row():
    m = motion("obstacle", measurement_m=SIG, gate_open_after=3)
    ekf, _ = steady_ekf(m)
    t = fly_straight(ekf, m, 6)
    flags = []
    for k in range(4):  # outliers on alternating sides: never on a smooth path
        side = 1 if k % 2 == 0 else -1
        p = m.S @ ekf.x_prior + [0.0, side * 80.0, 0.0]
        rep = ekf.update([meas(t + k * TS, p)])
        flags.append((rep.rejected[0], rep.reopened))
        ekf.predict()
    assert flags == [(True, False), (True, False), (True, False), (False, True)]
    assert ekf.rejected_total == 3


def test_the_gate_threshold_is_the_chi_square_quantile_with_3_or_4_degrees_of_freedom():
    """A measurement built to have a chosen NIS: the gate's decision flips at the quantile of its dof."""
    p_gate = 0.99
    m = motion("obstacle", measurement_m=SIG, gate_probability=p_gate)
    g3, g4 = chi2.ppf(p_gate, 3), chi2.ppf(p_gate, 4)
    for course in (False, True):
        for target in ((g3 * 0.97, g3 * 1.03) if not course else (g4 * 0.97, g4 * 1.03, 0.5 * (g3 + g4))):
            ekf, _x0 = steady_ekf(m)
            H = m.C if not course else np.vstack([m.C, np.eye(m.n)[m.i_theta]])
            R = np.eye(3) * SIG**2 if not course else np.diag([SIG**2] * 3 + [0.05**2])
            S = H @ ekf.P_prior @ H.T + R
            u = np.ones(H.shape[0])
            nu = u * math.sqrt(target / float(u @ np.linalg.solve(S, u)))
            z = H @ ekf.x_prior + nu
            mm = meas(0.0, z[:3], heading=float(z[3]) if course else None)
            assert ekf.nis(mm) == pytest.approx(target, rel=1e-9)
            _, rejected, _ = ekf.gate([mm])
            assert rejected == [target > (g4 if course else g3)], (course, target)


def test_the_manoeuvre_detector_follows_its_fading_nis_sum_and_chi_square_threshold():
    """The detector flag against the fading sum computed here from the reported NIS, and the
    threshold of the moment-matched c chi2(nu): mean 3/(1-a), variance 6/(1-a^2)."""
    a, pm = 0.6, 0.95
    m = motion("obstacle", measurement_m=SIG, maneuver_fading=a, maneuver_probability=pm, gate_probability=1.0)
    c = 1.0 / (1.0 + a)
    nu = 3.0 * (1 + a) / (1 - a)
    assert c * nu == pytest.approx(3 / (1 - a)) and 2 * c * c * nu == pytest.approx(6 / (1 - a * a))
    threshold = chi2.ppf(pm, nu) * c
    rng = np.random.default_rng(4)
    ekf, _ = steady_ekf(m, detector=True)
    paper, _ = steady_ekf(m, detector=False)
    total, seen, course = 0.0, set(), False
    for k in range(40):
        # quiet, then a growing bias (a manoeuvre), then quiet again; every 3rd report carries a course
        bias = 0.0 if k < 10 or k >= 25 else 2.5 * (k - 9)
        course = k % 3 == 0
        p = m.S @ ekf.x_prior + rng.normal(0, SIG, 3) + [0.0, bias, 0.0]
        h = float(ekf.x_prior[m.i_theta] + rng.normal(0, 0.05)) if course else None
        rep = ekf.update([meas(k * TS, p, heading=h)])
        paper.update([meas(k * TS, m.S @ paper.x_prior)])
        total = a * total + rep.nis[0] * (3.0 / (4 if course else 3))
        assert ekf.maneuvering == (total > threshold), k
        assert not paper.maneuvering
        seen.add(ekf.maneuvering)
        ekf.predict()
        paper.predict()
    assert seen == {True, False}  # both states were reached
    assert not ekf.maneuvering  # and it calmed down again


# --- fusion and the straight-line test ---------------------------------------------------------------

def test_fuse_is_the_information_weighted_mean_worked_by_hand():
    a = Measurement(0.0, np.array([10.0, 0.0, 4.0]), np.diag([1.0, 4.0, 9.0]))
    b = Measurement(0.0, np.array([0.0, 10.0, -4.0]), np.diag([4.0, 1.0, 9.0]))
    pos, cov = fuse([a, b])
    # per axis: (x1/v1 + x2/v2) / (1/v1 + 1/v2)
    np.testing.assert_allclose(pos, [(10 / 1) / (1 + 1 / 4), (10 / 1) / (1 / 4 + 1), 0.0], atol=1e-12)
    np.testing.assert_allclose(np.diag(cov), [0.8, 0.8, 4.5], atol=1e-12)


def test_straight_line_nis_worked_by_hand():
    I3 = np.eye(3)
    a = (0.0, np.zeros(3), I3 * 1.0)
    b = (2.0, np.array([10.0, 0.0, 0.0]), I3 * 2.0)
    c = (6.0, np.array([30.0, 4.0, 0.0]), I3 * 3.0)
    # r = 4/2 = 2; predicted 10 + 2*10 = 30; d = (0, 4, 0); S = 3 + 9*2 + 4*1 + (0.5*1*4*6)^2 = 25 + 144
    assert straight_line_nis(a, b, c, 1.0) == pytest.approx(16.0 / 169.0, rel=1e-12)
    assert straight_line_nis(a, b, c, 0.0) == pytest.approx(16.0 / 25.0, rel=1e-12)


# --- track life -----------------------------------------------------------------------------------------

def test_a_new_filter_reports_its_prior_until_it_is_updated():
    m = motion("obstacle")
    x0 = random_state(m, np.random.default_rng(2))
    P0 = np.eye(m.n) * 3.0
    ekf = ObjectEKF(m, x0, P0, detector=False)
    np.testing.assert_array_equal(ekf.x_filt, x0)
    np.testing.assert_array_equal(ekf.P_filt, P0)


def _straight_samples(m, n, v=15.0, heading=0.7, rng=None):
    p0 = np.array([100.0, -300.0, -400.0])
    d = np.array([math.cos(heading), math.sin(heading), 0.0]) * v * m.ts_s
    return [p0 + d * k + (0 if rng is None else rng.normal(0, 2.0, 3)) for k in range(n)]


@pytest.mark.parametrize("estimator", ["detector", "ekf"])
def test_a_track_started_from_three_samples_has_a_positive_definite_covariance(estimator):
    from flightsim.estimation.track import Track
    m = motion("obstacle", measurement_m=2.0)
    tr = Track(m, estimator=estimator, start="three")
    zs = _straight_samples(m, 3, rng=np.random.default_rng(0))
    est = [tr.step(k * m.ts_s, [meas(k * m.ts_s, zs[k], 2.0)]) for k in range(3)]
    assert est[2] is not None
    P = est[2].P_filt  # (the prediction from it may be singular: G(z) with an input delay has a singular A_G)
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > 0.0
    # the velocity's covariance: both end points' noise over dt^2, plus the manoeuvre allowance (a dt / 2)^2
    dt = 2 * m.ts_s
    var_v = 2 * 2.0**2 / dt**2 + (m.noise.accel_allowance_mps2 * dt / 2) ** 2
    assert P[m.i_s, m.i_s] == pytest.approx(var_v + 1e-9, rel=1e-9)
    assert P[m.i_theta, m.i_theta] == pytest.approx(var_v / est[2].x_filt[m.i_s] ** 2 + 1e-9, rel=1e-6)
    # speed and heading of the start are those of the first and last samples
    assert est[2].x_filt[m.i_s] == pytest.approx(np.linalg.norm(zs[2][:2] - zs[0][:2]) / (2 * m.ts_s), rel=1e-9)
    assert est[2].x_filt[m.i_theta] == pytest.approx(math.atan2(*(zs[2][:2] - zs[0][:2])[::-1]), abs=1e-12)


@pytest.mark.parametrize("estimator", ["detector", "ekf"])
def test_a_track_stepped_over_missed_samples_equals_one_stepped_through_them_empty(estimator):
    from flightsim.estimation.track import Track
    m = motion("obstacle", measurement_m=2.0)
    zs = _straight_samples(m, 12, rng=np.random.default_rng(1))
    a, b = Track(m, estimator=estimator, start="three"), Track(m, estimator=estimator, start="three")
    ts = m.ts_s
    for k in range(5):
        ea = a.step(k * ts, [meas(k * ts, zs[k], 2.0)], h_p=4)
        eb = b.step(k * ts, [meas(k * ts, zs[k], 2.0)], h_p=4)
    for k in (5, 6, 7):
        eb = b.step(k * ts, [], h_p=4)
    ea = a.step(8 * ts, [meas(8 * ts, zs[8], 2.0)], h_p=4)
    eb = b.step(8 * ts, [meas(8 * ts, zs[8], 2.0)], h_p=4)
    np.testing.assert_allclose(ea.x_filt, eb.x_filt, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ea.P_filt, eb.P_filt, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ea.prediction.position_m, eb.prediction.position_m, rtol=1e-10, atol=1e-9)


# --- bias corrections' covariance, gated ------------------------------------------------------------------

def _ekf_and_two_sensors():
    m = motion("obstacle", measurement_m=SIG)
    ekf, _ = steady_ekf(m, detector=False)
    p = m.S @ ekf.x_prior
    a = meas(0.0, p + [1.0, -2.0, 0.5])
    b = meas(0.0, p + [-1.5, 1.0, 2.0])
    L = np.random.default_rng(5).normal(0, 1.5, (6, 6))
    R_extra = L @ L.T
    return m, ekf, a, b, R_extra


def test_each_measurement_is_gated_with_its_own_block_of_the_bias_covariance():
    m, ekf, a, b, _ = _ekf_and_two_sensors()
    c = meas(0.0, a.position_m + [2.0, 0.0, -1.0])
    L = np.random.default_rng(6).normal(0, 1.5, (9, 9))
    R_extra = L @ L.T  # three sensors: the middle one's block is not at an edge of the matrix
    nis, rejected, _ = ekf.gate([a, b, c], R_extra)
    assert len(nis) == 3
    for i, mm in enumerate((a, b, c)):
        nu = mm.position_m - m.S @ ekf.x_prior
        S = m.S @ ekf.P_prior @ m.S.T + mm.cov_m2 + R_extra[3 * i:3 * i + 3, 3 * i:3 * i + 3]
        assert nis[i] == pytest.approx(float(nu @ np.linalg.solve(S, nu)), rel=1e-10)
    assert rejected == [False, False, False]


def test_a_rejected_measurement_takes_its_rows_of_the_bias_covariance_with_it():
    m, ekf, a, b, R_extra = _ekf_and_two_sensors()
    far = meas(0.0, b.position_m + [0.0, 200.0, 0.0])
    rep = ekf.update([far, a], R_extra)
    assert rep.rejected == (True, False)
    alone, _ = steady_ekf(m, detector=False)
    alone.update([a], R_extra[3:6, 3:6])
    np.testing.assert_allclose(ekf.x_filt, alone.x_filt, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ekf.P_filt, alone.P_filt, rtol=1e-12, atol=1e-12)


# --- the horizon against Monte Carlo ---------------------------------------------------------------------

def test_predicted_horizon_variance_equals_the_monte_carlo_spread():
    from flightsim.estimation.prediction import predict_trajectory
    m = motion("obstacle")
    rng = np.random.default_rng(21)
    x = random_state(m, rng)
    x[m.i_s] = 15.0
    P = np.diag(np.full(m.n, 1e-4))
    P[m.i_n, m.i_n] += np.eye(2) * 4.0
    h = 6
    W_extra = np.zeros((m.n, m.n))
    W_extra[m.i_r, m.i_r] = np.diag([0.2, 0.01, 0.5]) ** 2
    pred = predict_trajectory(m, x, P, h, W_extra=W_extra)
    assert pred.t0_s == 0.0
    np.testing.assert_allclose(pred.position_m[0], m.S @ x)
    N = 20000
    xs = rng.multivariate_normal(x, P, size=N)
    W = m.W_nl + W_extra
    for tau in range(h):
        cov = np.cov((xs @ m.S.T).T)
        # standard error of a variance at N = 20000: 1 %; the linearization: < 1 % at these spreads
        np.testing.assert_allclose(np.diag(pred.cov_m2[tau]), np.diag(cov), rtol=0.05)
        xs = np.array([m.f(v) for v in xs]) + rng.multivariate_normal(np.zeros(m.n), W, size=N, method="eigh")
    # extra_scale scales the second recursion only, row by row
    base = predict_trajectory(m, x, P, h).cov_m2
    s = np.linspace(0.0, 3.0, h)
    scaled = predict_trajectory(m, x, P, h, W_extra=W_extra, extra_scale=s).cov_m2
    np.testing.assert_allclose(scaled - base, s[:, None, None] * (pred.cov_m2 - base), rtol=1e-9, atol=1e-9)
    # the positions follow f from x, and a per-step W_nl equal to the default changes nothing
    xx = x.copy()
    for tau in range(h):
        np.testing.assert_allclose(pred.position_m[tau], m.S @ xx, atol=1e-9)
        xx = m.f(xx)
    same = predict_trajectory(m, x, P, h, W_nl=np.broadcast_to(m.W_nl, (h - 1, m.n, m.n)))
    np.testing.assert_allclose(same.cov_m2, base, rtol=1e-12)


# --- the [noise] file: every key, its unit and its range -------------------------------------------------

#: key in the file, field, factor file -> field, smallest and largest accepted value (None: unbounded there)
NOISE_KEYS = [
    ("setpoint_speed_mps", "setpoint_speed_mps", 1.0, 0.0, 50.0),
    ("setpoint_heading_deg", "setpoint_heading_rad", math.pi / 180, 0.0, 180.0),
    ("setpoint_z_m", "setpoint_z_m", 1.0, 0.0, 500.0),
    ("loop_speed_mps", "loop_speed_mps", 1.0, 0.0, 50.0),
    ("loop_heading_deg", "loop_heading_rad", math.pi / 180, 0.0, 180.0),
    ("loop_z_m", "loop_z_m", 1.0, 0.0, 500.0),
    ("linearization_m", "linearization_m", 1.0, 0.0, 1000.0),
    ("measurement_m", "measurement_m", 1.0, 1e-3, 1000.0),
    ("gate_probability", "gate_probability", 1.0, 0.5, 1.0),
    ("reopen_inflation", "reopen_inflation", 1.0, 1.0, 1e6),
    ("max_gap_s", "max_gap_s", 1.0, 1e-6, 3600.0),
    ("maneuver_probability", "maneuver_probability", 1.0, 0.5, 1.0),
    ("maneuver_fading", "maneuver_fading", 1.0, 0.0, 0.95),
    ("maneuver_inflation", "maneuver_inflation", 1.0, 1.0, 1e6),
    ("accel_allowance_mps2", "accel_allowance_mps2", 1.0, 0.0, 100.0),
]


@pytest.mark.parametrize("key, field, factor, lo, hi", NOISE_KEYS)
def test_each_noise_key_is_read_into_its_field_and_bounded(tmp_path, key, field, factor, lo, hi):
    from flightsim.errors import InputError
    from flightsim.estimation.noise import load_noise

    def load(value, table=True):
        f = tmp_path / "n.toml"
        f.write_text(("[noise]\n" if table else "") + f"{key} = {value!r}\n")
        return load_noise(f)

    mid = lo + 0.37 * (hi - lo)
    for v in (lo, mid, hi):
        assert getattr(load(v), field) == pytest.approx(v * factor, rel=1e-12, abs=1e-15)
    assert getattr(load(mid, table=False), field) == pytest.approx(mid * factor, rel=1e-12)
    # the other fields keep their defaults
    others = {f: getattr(NoiseConfig(), f) for _, f, *_ in NOISE_KEYS if f != field}
    got = load(mid)
    assert {f: getattr(got, f) for f in others} == pytest.approx(others, rel=1e-12)  # (deg -> rad -> deg)
    for bad in (lo - max(1e-3, 0.01 * abs(lo)) if key != "max_gap_s" else 0.0, hi * 1.01 + 1e-3):
        with pytest.raises(InputError) as e:
            load(bad)
        assert key in str(e.value)


def test_gate_open_after_is_a_bounded_integer(tmp_path):
    from flightsim.errors import InputError
    from flightsim.estimation.noise import load_noise
    f = tmp_path / "n.toml"
    for v, ok in ((1, True), (100, True), (7, True), (0, False), (101, False), (2.5, False)):
        f.write_text(f"gate_open_after = {v}\n")
        if ok:
            assert load_noise(f).gate_open_after == v
        else:
            with pytest.raises(InputError, match="gate_open_after"):
                load_noise(f)
    f.write_text("gate_open_after = 3\nnot_a_key = 1\n")
    with pytest.raises(InputError, match="not_a_key"):
        load_noise(f)


def test_imm_config_refuses_what_is_not_a_markov_chain():
    from flightsim.estimation.imm import IMMConfig
    ok = IMMConfig()
    assert np.allclose(np.sum(ok.transition, axis=1), 1.0) and math.isclose(sum(ok.initial_probabilities), 1.0)
    IMMConfig(transition=((0.9, 0.1), (0.5, 0.5)), initial_probabilities=(1.0, 0.0))
    bad = [{"transition": ((0.9, 0.2), (0.5, 0.5))},            # a row summing to 1.1
           {"transition": ((1.1, -0.1), (0.5, 0.5))},           # a negative probability summing to 1
           {"initial_probabilities": (0.6, 0.6)},
           {"initial_probabilities": (1.2, -0.2)},
           {"initial_probabilities": (1.0,)},
           {"transition": ((1.0,),)},
           {"manoeuvre_interval_s": 0.0},
           {"jump_heading_rad": -0.1},
           {"entry_steps": -1}]
    for kw in bad:
        with pytest.raises(ValueError, match="IMMConfig"):
            IMMConfig(**kw)


def test_imm_horizon_without_setpoint_jumps_is_the_mode_weighted_recursion():
    from flightsim.estimation.imm import IMMConfig, ObjectIMM
    from flightsim.estimation.prediction import predict_trajectory
    m = motion("obstacle")
    x0 = random_state(m, np.random.default_rng(3))
    P0 = np.eye(m.n) * 0.5
    cfg = IMMConfig(jump_speed_mps=0.0, jump_heading_rad=0.0, jump_z_m=0.0)
    imm = ObjectIMM.from_config(m, cfg, x0, P0)
    pred = imm.predict_horizon(6, t0_s=4.0)
    assert pred.position_m.shape == (6, 3) and pred.t0_s == 4.0
    np.testing.assert_allclose(pred.position_m[0], m.S @ imm.x_prior, atol=1e-9)
    np.testing.assert_allclose(pred.cov_m2[0], m.S @ imm.P_prior @ m.S.T, rtol=1e-9)
    # between the recursions of its least and most noisy modes
    lo = predict_trajectory(m, imm.x_prior, imm.P_prior, 6, W_nl=np.zeros((m.n, m.n))).cov_m2
    hi = predict_trajectory(m, imm.x_prior, imm.P_prior, 6, W_nl=1e3 * np.eye(m.n)).cov_m2
    tr = np.trace(pred.cov_m2, axis1=1, axis2=2)
    assert np.all(np.diff(tr) > 0)
    assert np.all(tr[1:] > np.trace(lo, axis1=1, axis2=2)[1:]) and np.all(tr < np.trace(hi, axis1=1, axis2=2) + 1e-9)


def test_after_an_unforeseen_jump_the_gate_reopens_and_the_track_recovers_pooled_over_30_seeds():
    """A 60 m sideways jump onto a parallel line, measured with 3 m noise. The gate mostly rejects the
    jump; it must then take a measurement again after at most gate_open_after rejections in a row
    (a reopening on two agreeing rejections or on the count, or a prior grown wide), and the track
    must be back within 4 sigma of the new line 11 samples after the jump. Required in >= 28 of 30
    seeds: the agreement test runs on noisy positions and the filter's lag depends on the draws;
    with the reopening or its inflation broken the track stays on the old line (60 m off) in most."""
    ok = rejected_seeds = 0
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        m = motion("obstacle", measurement_m=SIG)
        ekf, x0 = steady_ekf(m, detector=False)
        v, hd = 15.0, 0.4
        u = np.array([math.cos(hd), math.sin(hd), 0.0])
        side = np.array([-math.sin(hd), math.cos(hd), 0.0])
        p0 = m.S @ x0
        first_rejection = None
        run = longest = 0
        err = math.inf
        for k in range(30):
            truth = p0 + u * v * TS * k + (side * 60.0 if k >= 12 else 0.0)
            rep = ekf.update([meas(k * TS, truth + rng.normal(0, SIG, 3))])
            if k >= 12 and rep.rejected[0] and first_rejection is None:
                first_rejection = k
            run = run + 1 if rep.rejected[0] else 0
            longest = max(longest, run if k >= 12 else 0)
            if k == 23:
                err = float(np.linalg.norm(m.S @ ekf.x_filt - truth))
            ekf.predict()
        rejected_seeds += first_rejection is not None
        ok += longest <= m.noise.gate_open_after and err < 4 * SIG * math.sqrt(3)
    assert rejected_seeds >= 20  # the jump is mostly a surprise to the gate: the reopening is exercised
    assert ok >= 28, ok
