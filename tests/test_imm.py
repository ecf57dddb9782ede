"""IMM estimator, horizon mode probabilities, sensor biases and first-detection tracks (issue 15)."""

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter
from threadpoolctl import threadpool_limits

from flightsim.estimation import imm as imm_module
from flightsim.estimation import truthsim
from flightsim.estimation.bias import BiasConfig, SensorBiasFilter
from flightsim.estimation.consistency import matched_monte_carlo_imm
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.imm import IMMConfig, ObjectIMM, coverage_scale, hazard_scale, mode_motions
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.estimation.prediction import predict_trajectory
from flightsim.estimation.track import Track
from flightsim.identification.model import load_model

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
MODEL = load_model(ROOT / "identification/obstacle.json", ts_s=TS)


@pytest.fixture(autouse=True)
def _single_thread_blas():
    # OpenBLAS threads on a 6x6 inverse (filterpy's two-sensor update) cost milliseconds on a
    # shared CPU; the runner limits them too.
    with threadpool_limits(1):
        yield


def motion(sigma_m=5.0, **kw):
    return MotionModel(MODEL, NoiseConfig(measurement_m=sigma_m, **kw))


def meas(t, p, sigma, source=""):
    return Measurement(t, np.asarray(p, dtype=float), np.eye(3) * sigma**2, source)


# --- mixing against filterpy's IMMEstimator on a linear case ----------------------

class LinearMotion:
    """A constant-velocity 3-D model with the attributes ObjectEKF / ObjectIMM read (f = F x)."""

    def __init__(self, q: float) -> None:
        self.n = 6
        self.ts_s = 1.0
        self.F = np.eye(6)
        self.F[:3, 3:] = np.eye(3)
        G = np.vstack([np.eye(3) * 0.5, np.eye(3)])
        self.W_l = self.W_nl = self.W_l_maneuver = G @ G.T * q**2
        self.C = self.S = np.hstack([np.eye(3), np.zeros((3, 3))])
        self.noise = NoiseConfig(gate_probability=1.0)  # no gating: filterpy has none
        self.i_r = slice(3, 6)
        self.i_theta = 3

    def f(self, x):
        return self.F @ x

    def jacobian(self, x):
        return self.F


def test_imm_mixing_equals_filterpys_imm_estimator_on_a_linear_case():
    modes = [LinearMotion(0.05), LinearMotion(2.0)]
    Pi = np.array([[0.9, 0.1], [0.25, 0.75]])
    mu0 = np.array([0.6, 0.4])
    x0 = np.array([0.0, 0.0, 0.0, 1.0, 0.5, 0.0])
    P0 = np.diag([4.0, 4.0, 4.0, 1.0, 1.0, 1.0])
    R = np.diag([1.0, 2.0, 0.5])
    kfs = []
    for md in modes:
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x, kf.P, kf.F, kf.H, kf.Q, kf.R = x0.reshape(-1, 1).copy(), P0.copy(), md.F, md.C, md.W_l, R
        kfs.append(kf)
    ref = IMMEstimator(kfs, mu0.copy(), Pi)
    # filterpy holds mu as the previous posterior and mixes it at its first update with c = mu Pi
    imm = ObjectIMM(modes, Pi, x0, P0, mu0 @ Pi)
    rng = np.random.default_rng(5)
    truth = x0.copy()
    for k in range(40):
        truth = modes[0].F @ truth + np.r_[0.0, 0.0, 0.0, rng.standard_normal(3) * (1.5 if 15 <= k < 25 else 0.05)]
        z = truth[:3] + rng.multivariate_normal(np.zeros(3), R)
        if k:
            ref.predict()
            imm.predict()
        ref.update(z.reshape(-1, 1))
        imm.update([Measurement(float(k), z, R)])
        np.testing.assert_allclose(imm.mu, ref.mu, rtol=0, atol=1e-9)
        np.testing.assert_allclose(imm.x_filt, ref.x.reshape(-1), rtol=0, atol=1e-9)
        np.testing.assert_allclose(imm.P_filt, ref.P, rtol=0, atol=1e-9)
        for f, kf in zip(imm.filters, ref.filters):
            np.testing.assert_allclose(f.x_prior, kf.x.reshape(-1), rtol=0, atol=1e-9)
    assert imm.mu[1] > 0.5 or max(ref.mu) < 1.0  # the manoeuvre of k = 15-24 was seen at some point


# --- prediction over the horizon ---------------------------------------------------

def test_the_mode_choices_on_floats_are_numpys_argmax_and_argmin():
    # the gate's mode (largest position trace) and the coverage's base mode (smallest) are picked on
    # Python floats: the same index as numpy's, first of ties, a NaN as numpy counts it
    nan = math.nan
    cases = [[1.0], [2.0, 1.0], [1.0, 2.0], [3.0, 3.0], [1.0, 3.0, 3.0, 0.5], [nan, 1.0], [1.0, nan],
             [1.0, nan, nan], [nan, nan], [-0.0, 0.0], [0.0, -0.0], [math.inf, 1.0], [-math.inf, nan]]
    rng = np.random.default_rng(0)
    cases += [list(rng.integers(0, 3, 4).astype(float)) for _ in range(50)]
    for v in cases:
        assert imm_module._argmax(v) == int(np.argmax(v)), v
        assert imm_module._argmin(v) == int(np.argmin(v)), v


def test_horizon_variance_uses_the_propagated_mode_probabilities():
    m = motion()
    # the moment-matched mixture (mode_coverage=False); the default scales the uncertain modes' share
    # on top of the same recursions (test_horizon_spread_widens_as_fast_as_the_manoeuvre_probability_rises)
    cfg = IMMConfig(mode_coverage=False)
    r = np.array([16.7, 0.3, -400.0])
    imm = ObjectIMM.from_config(m, cfg, m.state(r, r, np.zeros(2)), np.eye(m.n))
    imm.predict()
    h = 12
    pred = imm.predict_horizon(h)
    probs = imm.horizon_probabilities(h)
    assert np.allclose(probs[0], imm.mu) and np.allclose(probs.sum(axis=1), 1.0)
    # each mode's W_nl (eq. 13) plus its prediction-only setpoint walk, weighted by c Pi^(tau-1)
    Wm = np.array([md.W_nl for md in imm.modes])
    for j, mode in enumerate(cfg.modes):
        Wm[j][m.i_r, m.i_r] += np.diag(np.square([mode.horizon_speed_mps, mode.horizon_heading_rad, mode.horizon_z_m]))
    assert cfg.modes[1].horizon_heading_rad > 0
    W = np.einsum("tm,mij->tij", probs[1:], Wm)
    ref = predict_trajectory(m, imm.x_prior, imm.P_prior, h, W_nl=W)
    # plus the setpoint changes still to come: the same Jacobians from no uncertainty, scaled per tau
    Wh = np.zeros((m.n, m.n))
    Wh[m.i_r, m.i_r] = np.diag(cfg.hazard_walk(TS))
    hz = predict_trajectory(m, imm.x_prior, np.zeros((m.n, m.n)), h, W_nl=Wh).cov_m2
    scale = hazard_scale(TS / cfg.manoeuvre_interval_s, h)
    np.testing.assert_allclose(pred.cov_m2, ref.cov_m2 + scale[:, None, None] * hz, rtol=1e-9, atol=1e-9)
    assert np.all(np.diff(hz[2:, 0, 0] + hz[2:, 1, 1]) > 0) and hz[3, 0, 0] + hz[3, 1, 1] > 0  # from tau = 4 on
    # between freezing the steady mode and freezing the manoeuvre mode over the horizon (from
    # tau = 3: omega^nl has no position part, so a step's noise reaches the position a step later)
    lo = predict_trajectory(imm.modes[0], imm.x_prior, imm.P_prior, h, W_nl=Wm[0]).cov_m2
    hi = predict_trajectory(imm.modes[1], imm.x_prior, imm.P_prior, h, W_nl=Wm[1]).cov_m2
    tr = lambda c: np.trace(c[:, :2, :2], axis1=1, axis2=2)
    assert np.all(tr(lo)[2:] < tr(ref.cov_m2)[2:]) and np.all(tr(ref.cov_m2)[2:] < tr(hi)[2:])


def _imm_with_manoeuvre_probability(p_man, mode_coverage=True):
    """An IMM a few samples into a turn (the modes' estimates apart), its manoeuvre probability set to ``p_man``."""
    m = motion(2.0)
    r = np.array([16.7, 0.3, -400.0])
    imm = ObjectIMM.from_config(m, IMMConfig(mode_coverage=mode_coverage), m.state(r, r, np.zeros(2)), np.eye(m.n))
    pos = np.array([0.0, 0.0, -400.0])
    for k in range(30):
        heading = 0.3 if k < 25 else 0.3 + 0.25 * (k - 24)  # a turn begins at k = 25
        imm.update([meas(k * TS, pos, 2.0)])
        imm.predict()
        pos = pos + TS * 16.7 * np.array([math.cos(heading), math.sin(heading), 0.0])
    imm.mu = np.array([1.0 - p_man, p_man])
    imm._set_prior()  # the mixture prior of these probabilities, as predict() leaves it
    return imm


def test_horizon_spread_widens_as_fast_as_the_manoeuvre_probability_rises():
    """The share of the uncertain modes in the horizon variance is scaled to the mixture's 2-sigma
    coverage (coverage_scale of 1 - P(steady at k+1)): the steady mode B propagated on its own,
    and ``B + f (P - B)`` with P the moment-matched mixture. So the spread is the moment-matched
    one while the manoeuvre mode is as unlikely as in straight flight (p <= 4.55 %) or certain, and
    wider in between, most where a turn is suspected but not confirmed (p = 0.1-0.5: 1.4-1.8 times
    the moment's excess); and it grows with the manoeuvre probability."""
    h = 10
    tr = lambda c: np.trace(c[:, :2, :2], axis1=1, axis2=2)
    spread, ratio = [], []
    for p in (0.02, 0.1, 0.3, 0.6, 1.0):
        imm = _imm_with_manoeuvre_probability(p)
        moment = _imm_with_manoeuvre_probability(p, mode_coverage=False)
        pred, ref = imm.predict_horizon(h), moment.predict_horizon(h)
        np.testing.assert_allclose(pred.position_m, ref.position_m)  # the mean is untouched
        # the literal formula: B from the steady mode's prior with its W_nl, the same hazard term
        b = 0
        B = predict_trajectory(imm.motion, imm.x_prior, imm.filters[b].P_prior, h, W_nl=imm._W_nl[b]).cov_m2
        Wm = np.einsum("tm,mij->tij", imm.horizon_probabilities(h)[1:], imm._W_nl)
        P = predict_trajectory(imm.motion, imm.x_prior, imm.P_prior, h, W_nl=Wm).cov_m2
        f = coverage_scale(np.array([p]))[0]
        np.testing.assert_allclose(pred.cov_m2 - ref.cov_m2, (f - 1.0) * (P - B), rtol=1e-7, atol=1e-7)
        spread.append(tr(pred.cov_m2))
        ratio.append(tr(pred.cov_m2) / tr(ref.cov_m2))
    assert np.allclose(ratio[0], 1.0) and np.allclose(ratio[-1], 1.0)  # straight-flight odds; certain
    # the position variance (steady part and hazard included) is 2-9 % wider at p = 0.1, 11-28 % at 0.3
    assert np.all(ratio[1] > 1.02) and np.all(ratio[2] > 1.1) and ratio[2][-1] > 1.25, (ratio[1], ratio[2])
    assert all(np.all(b[1:] > a[1:]) for a, b in itertools.pairwise(spread))


def test_coverage_scale_makes_the_2_sigma_bound_hold_a_component_of_probability_p():
    """A component of probability p and variance V / p (its moment V) next to a near-zero error: the scaled
    variance f V holds 95.45 % within 2 sigma (400,000 draws), the moment far less once p is a few tenths."""
    rng = np.random.default_rng(1)
    for p in (0.1, 0.3, 0.6):
        f = coverage_scale(np.array([p]))[0]
        comp = rng.random(400_000) < p
        err = np.where(comp, rng.standard_normal(400_000) * math.sqrt(1.0 / p), 0.0)
        assert abs(np.mean(np.abs(err) <= 2.0 * math.sqrt(f)) - 0.9545) < 0.005, p
        assert f > 1.2 and np.mean(np.abs(err) <= 2.0) < 0.95, p
    assert np.allclose(coverage_scale(np.array([0.0, 0.03, 1.0])), 1.0)


def test_hazard_scale_makes_the_2_sigma_bound_hold_the_no_change_change_mixture():
    """By ``tau`` a change has come with probability p; the error is ~0 without one and N(0, V / p) with one.

    A Gaussian of the mixture's variance V (moment matching) holds far less than 95.4 % of it within
    2 sigma; the scaled one holds 95.4 % (checked on 400,000 draws per tau), never less than the moment.
    """
    rate, h = 2.0 / 70.0, 20
    f = hazard_scale(rate, h)
    assert np.all(f >= 1.0) and f[0] == 1.0 and f.max() > 1.5
    rng = np.random.default_rng(0)
    for tau in (6, 10, 20):
        p = 1.0 - (1.0 - rate) ** (tau - 1)
        change = rng.random(400_000) < p
        err = np.where(change, rng.standard_normal(400_000) * math.sqrt(1.0 / p), 0.0)  # V = 1
        assert np.mean(np.abs(err) <= 2.0) < 0.94  # moment matching
        assert abs(np.mean(np.abs(err) <= 2.0 * math.sqrt(f[tau - 1])) - 0.9545) < 0.005, tau


# --- consistency and calibration, pooled over seeds ---------------------------------

def test_imm_anees_and_anis_are_inside_their_bands_on_matched_switching_data():
    """The truth switches modes as the IMM's chain says, with the entry jumps it assumes (on x(k|k),
    before eq. 13, where the mixing puts them): 5 independent batches of 30 runs x 50 samples (150
    runs). ANIS (against the mixture's prior) is inside its 95 % band in every batch (2.83-3.01 in
    [2.19, 3.94]); so is ANEES (7.9-9.9 in [7.55, 10.58], 9 degrees of freedom, 9.1 pooled), although
    a moment-matched mixture's NEES is not chi-square exactly. (The truth used to add the jump after
    eq. 13, a sample later than the filter assumes: ANEES 8.6-11.0, 2 batches outside.) Mixing
    without the entry jumps, or a truth without them, is far outside."""
    m = motion()
    cfg = IMMConfig()
    entry = [(md.entry_speed_mps, md.entry_heading_rad, md.entry_z_m) for md in cfg.modes]
    anees, nees_in = [], 0
    for b in range(5):
        res = matched_monte_carlo_imm(mode_motions(m, cfg), cfg.Pi, np.array(cfg.initial_probabilities),
                                      np.array([16.7, math.radians(-110.0), -400.0]), runs=30, steps=50,
                                      seed=2000 + 1000 * b, entry=entry, entry_steps=cfg.entry_steps)
        s = res.summary()
        assert s["nis_lo"] <= s["anis"] <= s["nis_hi"], (b, s)
        nees_in += s["nees_lo"] <= s["anees"] <= s["nees_hi"]
        anees.append(s["anees"])
    assert nees_in == 5, anees
    assert 0.9 * res.nees_dof <= np.mean(anees) <= 1.1 * res.nees_dof, anees


def _pooled_coverage(estimator, seeds, sigma=5.0):
    m = motion(sigma)
    rows = []
    for seed in seeds:
        run = truthsim.synthetic_run(seed, truthsim.TRUTH_MODELS[seed % 3], sigma, n=110)
        est = truthsim.track_run(run, m, h_p=10, estimator=estimator, start="first")
        rows += truthsim.score(run, est, taus=(1, 10))
    straight = np.concatenate([r[2] for r in rows if r[0] != "turn"])
    turn = np.concatenate([r[2] for r in rows if r[0] == "turn"])
    return straight.mean(), turn.mean()


def test_imm_predictions_are_calibrated_in_straight_flight_and_better_than_the_detector_in_turns():
    """20 seeded synthetic truths that are not the database model (5 m noise), tau = 1 and 10.

    Over 100 seeds (``benchmarks/estimation_coverage.py``) the IMM's 2-sigma coverage at
    5 m is 99.2 % (tau = 1) and 93.2 % (tau = 10) in straight flight (including
    predictions whose horizon a turn enters), 89.8 % and 90.3 % in the 20 s after a turn
    starts, against the detector's 70.5 % and 69.4 %. On these 20 seeds, pooled over both
    taus: 96.7 % straight and 90.5 % in turns (detector 93.6 %, 71.1 %; the moment-matched
    mixture, ``mode_coverage=False``, 96.5 % and 88.8 %). 20 seeds hold about
    2,000 correlated samples per figure, so the straight band is 92-99 % and the turns ask
    for 85 % and a 10-point gap over the detector: a manoeuvre mode entered late or never
    (the detector: 71 %) fails. (Without the setpoint changes still to come,
    ``manoeuvre_interval_s = inf``, these 20 seeds give 95.4 % and 89.2 %: the hazard term
    matters at tau = 10, where the benchmark shows it.)
    """
    seeds = range(20)
    s_imm, t_imm = _pooled_coverage("imm", seeds)
    _, t_det = _pooled_coverage("detector", seeds)
    assert 0.92 <= s_imm <= 0.99, s_imm
    assert t_imm >= 0.85 and t_imm >= t_det + 0.10, (t_imm, t_det)


def _paper_setpoint(estimator, sigma, seeds):
    """The paper's obstacle: (share of runs within 5 deg of -70 at k = 45, straight-flight setpoint RMS [deg])."""
    from flightsim.estimation import paper_case as pc

    m = motion(sigma)
    at45, sq = [], []
    wrap = lambda a: (a + 180.0) % 360.0 - 180.0
    for seed in seeds:
        run = pc.fly_obstacle(seed, 100, sigma_m=sigma)
        est, _ = pc.track_obstacle(run, m, h_p=1, sigma_m=sigma, estimator=estimator)
        r = np.array([math.degrees(est[k].x_filt[m.i_r][1]) for k in range(100)])
        at45.append(abs(wrap(r[pc.SWITCH_K + 5] - pc.HEADING_AFTER_DEG)) < 5.0)
        sq += list(wrap(r[10:41] - pc.HEADING_BEFORE_DEG) ** 2) + list(wrap(r[60:100] - pc.HEADING_AFTER_DEG) ** 2)
    return float(np.mean(at45)), math.sqrt(float(np.mean(sq)))


def test_imm_setpoint_is_quiet_in_straight_flight_and_follows_the_switch():
    """The paper's obstacle (truth unlike the model), 20 seeds per noise level.

    At 5 m noise the heading-setpoint RMS in straight flight (samples 10-40, 60-99) is within
    the issue's 3 deg (2.87 deg on these seeds, 2.85 on 30); at 2 m the IMM is quieter than
    the detector by more than 15 % (1.77 against 2.26 deg) and follows the switch at k = 40
    within 5 samples (5 deg) in at least 80 % of runs (85 % here, as the detector; 90 % on 30
    seeds). A steady mode chasing the noise, or a manoeuvre mode that never lets go, fails
    the first two; a manoeuvre mode entered late fails the last."""
    seeds = range(20)
    _, rms5 = _paper_setpoint("imm", 5.0, seeds)
    switch2, rms2 = _paper_setpoint("imm", 2.0, seeds)
    _, rms2_det = _paper_setpoint("detector", 2.0, seeds)
    assert rms5 <= 3.0, rms5
    assert rms2 <= 0.85 * rms2_det, (rms2, rms2_det)
    assert switch2 >= 0.8, switch2


def test_manoeuvre_mode_takes_the_paper_obstacles_switch_within_3_samples():
    """The paper's obstacle at its 2 m noise, 20 seeds: the manoeuvre mode is the likelier one 2 or 3
    samples after the switch at k = 40 in every run (100 seeds: 64 after 2, 36 after 3; the first
    sample after it moves the true position by 2-3 m, which 2 m noise hides), and never before it
    in straight flight (1 run of 100 has one false take-over in samples 10-40)."""
    from flightsim.estimation import paper_case as pc

    m = motion(2.0)
    first, false = [], 0
    for seed in range(20):
        run = pc.fly_obstacle(seed, 50)
        est, _ = pc.track_obstacle(run, m, h_p=1, n=50)
        ks = [k for k in range(pc.SWITCH_K + 1, 50) if est[k].mode_probabilities[1] > 0.5]
        first.append(ks[0] - pc.SWITCH_K if ks else 99)
        false += any(est[k].mode_probabilities[1] > 0.5 for k in range(10, pc.SWITCH_K + 1))
    assert max(first) <= 3, first
    assert false <= 1, false


def test_steady_mode_dominates_straight_flight_and_the_manoeuvre_mode_turns():
    """Over 20 seeds: in straight flight the steady mode is the likelier one in >= 80 % of
    samples (false manoeuvres on noise are rare: a 3.7-sigma NIS), and within 4-8 samples
    after each turn of >= 45 deg the manoeuvre mode has been the likelier one at least once
    in >= 90 % of turns (a large turn leaves innovations that only it explains)."""
    m = motion(5.0)
    steady, seen = [], []
    for seed in range(20):
        run = truthsim.synthetic_run(seed, truthsim.TRUTH_MODELS[seed % 3], 5.0, n=110)
        est = truthsim.track_run(run, m, h_p=1, estimator="imm", start="first")
        for k, e in est.items():
            if k >= 10 and truthsim.classify(run, k, 10) == "straight":
                steady.append(e.mode_probabilities[0] > 0.5)
        for km in run.starts:
            big = abs(run.setpoints[km + 1, 1] - run.setpoints[km, 1]) >= math.radians(45.0)
            if big and km + 8 < len(run.truth_m):
                seen.append(any(est[k].mode_probabilities[1] > 0.5 for k in range(km + 1, km + 9)))
    assert np.mean(steady) >= 0.8, np.mean(steady)
    assert len(seen) >= 10 and np.mean(seen) >= 0.9, (len(seen), np.mean(seen))


def test_imm_rejects_every_outlier_of_a_faulty_sensor():
    """The paper's obstacle with 5 % of measurements 20 sigma off, pooled over 30 seeds (about 150
    outliers, some in bursts): the IMM gates on its most uncertain mode, and on the mixture right
    after a rejection; no outlier gets through (the gate, or the three-sample start test for one
    at the first detection) and hardly a good measurement is lost (3 in 3,000 on these seeds;
    gating on the most uncertain mode throughout let 2 outliers of bursts through)."""
    from flightsim.estimation import paper_case as pc

    m = motion(pc.SIGMA_M)
    through = lost = n_bad = 0
    for seed in range(30):
        run = pc.fly_obstacle(seed, 110, outliers=0.05)
        est, tr = pc.track_obstacle(run, m, n=100)  # the default track: the IMM from the first detection
        rej = np.array([k * TS in tr.discarded or (k in est and bool(est[k].report.rejected[0]))
                        for k in range(100)])
        bad = run.outlier[:100]
        through += int(np.sum(bad & ~rej))
        lost += int(np.sum(rej & ~bad))
        n_bad += int(bad.sum())
    assert n_bad >= 100 and through == 0, (n_bad, through)
    assert lost <= 10, lost  # at most 1 good measurement in 300


# --- sensor biases ---------------------------------------------------------------------

def _two_sensor_rms(seed, bias, cfg, sigma=5.0, n=80):
    run = truthsim.synthetic_run(seed, truthsim.TRUTH_MODELS[seed % 3], sigma, n=n, sensors=2,
                                 bias_m=np.array([[0.0, 0.0, 0.0], bias]))
    filt = SensorBiasFilter(cfg) if cfg is not None else None
    m = motion(sigma)
    est = truthsim.track_run(run, m, h_p=1, estimator="imm", bias=filt)
    err = np.array([m.S @ est[k].x_filt - run.truth_m[k] for k in est if k >= 20])
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))), filt


def test_a_single_sensors_bias_is_unobservable_and_reported_so():
    f = SensorBiasFilter()
    for k in range(10):
        f.update([meas(k * TS, [100.0 + k, 0.0, -400.0], 5.0, "uav1")])
    st = f.state()
    assert st.observability == {"uav1": "unobservable"}
    assert np.all(st.bias_m["uav1"] == 0.0) and np.allclose(st.sigma_m["uav1"], 30.0)
    ms = [meas(0.0, [1.0, 2.0, 3.0], 5.0, "uav1")]
    out, R = f.correct(ms)
    assert R is None and np.all(out[0].position_m == ms[0].position_m)  # nothing applied


def test_two_sensors_without_a_reference_see_only_their_difference():
    f = SensorBiasFilter(BiasConfig(prior_sigma_m=30.0))
    rng = np.random.default_rng(0)
    for k in range(60):
        p = np.array([10.0 * k, 0.0, -400.0])
        f.update([meas(k * TS, p + rng.normal(0, 5, 3), 5.0, "uav1"),
                  meas(k * TS, p + [30.0, 0.0, 0.0] + rng.normal(0, 5, 3), 5.0, "uav2")])
    st = f.state()
    assert st.observability == {"uav1": "relative", "uav2": "relative"}
    d = st.bias_m["uav2"] - st.bias_m["uav1"]
    assert abs(d[0] - 30.0) < 3.0 and np.all(np.abs(d[1:]) < 3.0)
    # the common part stays at its prior: each takes half (equal priors)
    assert st.bias_m["uav2"][0] == pytest.approx(15.0, abs=2.0) and st.sigma_m["uav1"][0] > 15.0


def test_a_30m_bias_next_to_a_reference_is_removed_and_no_bias_is_not_invented():
    """20 seeds, two sensors (5 m noise), ``uav1`` declared calibrated.

    * With 30 m on ``uav2`` the fused track's RMS position error is at most 1.2x the no-bias
      one in >= 18 of 20 seeds (the median ratio is about 1.0; the first samples carry the
      prior's 30 m until 20-odd differences have averaged it).
    * With no bias each estimate component is within 3 sigma of 0: per seed the three
      components all are with probability 0.992 if the filter is consistent, so >= 18 of
      20 seeds (a binomial tail of 1 %).
    """
    cfg = BiasConfig(source_sigma_m=(("uav1", 0.0),))
    ok_ratio, ok_zero = 0, 0
    for seed in range(20):
        rms_b, fb = _two_sensor_rms(seed, [30.0, -10.0, 5.0], cfg)
        rms_0, f0 = _two_sensor_rms(seed, [0.0, 0.0, 0.0], cfg)
        ok_ratio += rms_b <= 1.2 * rms_0
        st = f0.state()
        assert st.observability["uav2"] == "observable" and fb.state().observability["uav1"] == "reference"
        ok_zero += bool(np.all(np.abs(st.bias_m["uav2"]) <= 3.0 * st.sigma_m["uav2"]))
        np.testing.assert_allclose(fb.state().bias_m["uav2"], [30.0, -10.0, 5.0], atol=4.0 * 5.0 / math.sqrt(20))
    assert ok_ratio >= 18 and ok_zero >= 18, (ok_ratio, ok_zero)


def test_without_estimation_the_same_bias_would_spoil_the_track():
    """The bias test above can fail: uncorrected, 30 m on one of two sensors shifts the fused track ~15 m."""
    rms_b, _ = _two_sensor_rms(3, [30.0, -10.0, 5.0], None)
    rms_0, _ = _two_sensor_rms(3, [0.0, 0.0, 0.0], None)
    assert rms_b > 2.0 * rms_0


# --- tracks from the first detection ----------------------------------------------------

def test_first_detection_starts_a_track_and_an_outlier_is_left_out_by_the_three_sample_test():
    sigma = 2.0
    run = truthsim.synthetic_run(4, truthsim.TRUTH_MODELS[1], sigma, n=12)
    zs = run.meas_m[0].copy()
    zs[1] += [60.0, 0.0, 0.0]  # 30 sigma: a faulty sample right after the detection
    m = motion(sigma)
    for estimator in ("imm", "detector"):
        tr = Track(m, "o", estimator=estimator, start="first")
        est = [tr.step(k * TS, [meas(k * TS, zs[k], sigma)], h_p=10) for k in range(8)]
        assert all(e is not None for e in est)  # a prediction at every sample, from the first one
        assert [e.confirmed for e in est[:6]] == [False, False, False, False, True, True]
        assert tr.discarded == [0.0, TS]  # the triples holding sample 1 failed; 2, 3, 4 agreed
        # the first-detection prediction holds the truth 10 samples on (speed and heading unknown)
        e0 = est[0]
        err = run.truth_m[10] - e0.prediction.position_m[9]
        assert np.all(np.abs(err) <= 2.0 * np.sqrt(np.diag(e0.prediction.cov_m2[9])))
        np.testing.assert_allclose(m.S @ est[5].x_filt, run.truth_m[5], atol=4 * sigma)
    assert est[0].mode_probabilities == (1.0,) and len(Track(m, estimator="imm").imm_config.modes) == 2


def test_the_default_track_is_the_imm_from_the_first_detection_and_the_paper_options_remain():
    run = truthsim.synthetic_run(1, truthsim.TRUTH_MODELS[0], 5.0, n=8)
    m = motion()
    default = Track(m)
    paper = Track(m, estimator="ekf", start="three")
    for k in range(8):
        ms = [meas(k * TS, run.meas_m[0, k], 5.0)]
        e_d, e_p = default.step(k * TS, ms, 5), paper.step(k * TS, ms, 5)
        assert e_d is not None  # an estimate and a prediction from the sample of detection
        assert (e_p is None) == (k < 2)  # the paper's track: three samples to start
        assert e_d.confirmed == (k >= 2) and e_d.bias is None
    assert default.estimator == "imm" and default.start == "first"
    assert e_p.mode_probabilities == (1.0,) and e_p.mode_names == ("single",)
    assert e_d.mode_names == ("steady", "manoeuvre") and math.isclose(sum(e_d.mode_probabilities), 1.0)
    assert e_d.prediction.position_m.shape == (5, 3) and e_d.prediction.cov_m2.shape == (5, 3, 3)
    with pytest.raises(ValueError, match="estimator"):
        Track(m, estimator="kalman")
