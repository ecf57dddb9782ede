"""The UAV's own prediction (eq. 24, issue 11): position updates, disturbance models, the plan record's
replay and planned setpoints, the bank-limited heading increments, the turned safety ellipsoid."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.geometry.ellipsoid import Ellipsoid, minkowski_outer, touch_scale
from flightsim.identification.model import load_model
from flightsim.planning.tcu import TCU, ObjectReport, TCUConfig, enlarged
from flightsim.planning.uav_model import (
    DisturbanceEstimate,
    DisturbanceObserver,
    InternalModel,
    MixtureObserver,
    WindObserver,
    motion_positions,
)

ROOT = Path(__file__).resolve().parents[1]
TS = 2.0
UAV = load_model(ROOT / "identification/uav.json")
CLASSES = {c: MotionModel(load_model(ROOT / f"identification/{c}.json", ts_s=TS), NoiseConfig(measurement_m=2.0))
           for c in ("target", "obstacle")}
PATH = np.tile([3000.0, 1500.0, -420.0], (10, 1))


def report(oid, cls, t, pos, radius):
    return ObjectReport(oid, cls, (Measurement(t, np.asarray(pos, float), np.eye(3) * 4.0),), Ellipsoid.sphere(radius))


# --- position update ------------------------------------------------------------------

def test_trapezoid_update_follows_the_continuous_motion_far_better_than_euler():
    # A continuous-time closed loop (the obstacle class's) flown at 2 s and, as the reference,
    # at 10 ms with Euler (the continuous motion); a turn and a speed change.
    cont = ROOT / "identification/obstacle.json"
    coarse, fine = load_model(cont, ts_s=TS), load_model(cont, ts_s=0.01)
    y0 = [16.0, 0.0, -400.0]
    ref = InternalModel(fine, [0, 0, -400], y0, "euler")
    ims = {u: InternalModel(coarse, [0, 0, -400], y0, u) for u in ("euler", "trapezoid")}
    err = {u: 0.0 for u in ims}
    for k in range(40):
        r = np.array([16.0 + 3.0 * (k >= 10), 0.9 * (k >= 5) - 1.4 * (k >= 25), -400.0])
        for _ in range(200):
            ref.advance(r)
        for u, im in ims.items():
            im.advance(r)
            err[u] = max(err[u], float(np.linalg.norm(im.position_m[:2] - ref.position_m[:2])))
    assert err["trapezoid"] < err["euler"] / 3.0
    assert err["trapezoid"] < 10.0


def test_unknown_position_update_and_disturbance_are_refused():
    with pytest.raises(ValueError, match="position_update"):
        TCUConfig(position_update="rk4")
    with pytest.raises(ValueError, match="disturbance"):
        TCUConfig(disturbance="kalman")
    with pytest.raises(ValueError, match="bank_limit"):
        TCUConfig(bank_limit_rad=math.radians(95.0))


@pytest.mark.parametrize("update", ["trapezoid", "euler"])
@pytest.mark.parametrize("disturbance", ["mixture", "wind", "ramp", "offset"])
def test_plan_record_conventions_on_an_exact_model(update, disturbance):
    """``uav_m[tau - 1]`` is the position at ``t + tau ts``; ``setpoints_plan`` are the setpoints that
    produce it; replay (t, tau=1) is ``uav_m[0]``; with an exact model every replay is exact."""
    cfg = TCUConfig(position_update=update, disturbance=disturbance)
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.3, cfg)
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.3, -400], update)
    recs, pos = [], {}
    for k in range(14):
        pos[k * TS] = truth.position_m.copy()
        before = (truth.x.copy(), truth.position_m.copy())
        rec = tcu.step(k * TS, truth.position_m.copy(), target_path_m=PATH + [0, -20.0 * k, 0])
        recs.append(rec)
        assert rec.problem.trapezoid == (update == "trapezoid")
        np.testing.assert_allclose(rec.setpoints_plan, rec.plan.R[np.minimum(np.arange(10), 4)])
        first = [p for p in rec.replay if p.tau == 1]
        assert len(first) == 1 and first[0].t_made_s == k * TS
        np.testing.assert_allclose(first[0].position_m, rec.uav_m[0], atol=1e-9)
        assert len(rec.replay) == min(k + 1, cfg.h_p)
        assert sorted(p.tau for p in rec.replay) == list(range(1, min(k + 1, cfg.h_p) + 1))
        truth.advance(tcu.internal.r_applied)
    pos[14 * TS] = truth.position_m.copy()
    # exact model, exact measurements: every replay predicts the truth
    for rec in recs:
        for p in rec.replay:
            np.testing.assert_allclose(p.position_m, pos[p.t_made_s + p.tau * TS], atol=1e-6)
        np.testing.assert_allclose(rec.disturbance_m, 0.0, atol=1e-6)
    # the last plan itself, flown as planned from the state it was made at, is where uav_m says
    rec = recs[-1]
    fly = InternalModel(UAV, [0, 0, -400], [22.0, 0.3, -400], update)
    fly.x, fly.position_m = before
    for tau in range(1, cfg.h_p + 1):
        fly.advance(rec.setpoints_plan[tau - 1])
        np.testing.assert_allclose(fly.position_m, rec.uav_m[tau - 1], atol=1e-6)


def _fly_in_wind(tcu, w_ne, n, path_fn, noise=0.0, seed=0):
    """Closed loop on a truth that is the internal model with its ground speed changed by a steady
    wind along track (the autopilot holds airspeed and course), measured with ``noise``.
    Returns the records and the truth positions by time."""
    rng = np.random.default_rng(seed)
    truth = InternalModel(UAV, tcu.internal.position_m, tcu.internal.outputs, "trapezoid")
    extra = np.zeros(2)
    pos, recs = {}, []
    w = np.array([0.0, *w_ne])
    for k in range(n):
        p = truth.position_m.copy()
        p[:2] += extra
        pos[k * TS] = p
        recs.append(tcu.step(k * TS, p + rng.normal(0.0, noise, 3), target_path_m=path_fn(k)))
        th0 = float(truth.outputs[1])
        truth.advance(tcu.internal.r_applied)
        th1 = float(truth.outputs[1])
        extra += TS * 0.5 * (WindObserver.regressor(th0) + WindObserver.regressor(th1)) @ w
    p = truth.position_m.copy()
    p[:2] += extra
    pos[n * TS] = p
    return recs, pos


def _replay_rms(recs, pos, tau):
    e = [np.linalg.norm(p.position_m - pos[p.t_made_s + p.tau * TS]) for r in recs for p in r.replay
         if p.tau == tau and p.t_made_s + p.tau * TS in pos]
    return float(np.sqrt(np.mean(np.square(e))))


def _circling(k):
    a = 0.08 * k  # a point the UAV chases around: it turns all the time
    return np.tile([1500.0 * math.cos(a), 1500.0 * math.sin(a), -400.0], (10, 1))


def test_wind_model_learns_a_steady_wind_that_the_offset_and_ramp_models_cannot_predict():
    w = (1.5, 5.0)  # [m/s] north, east: a wind blowing east-north-east
    out = {}
    for model in ("wind", "ramp", "offset", "mixture"):
        tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(disturbance=model))
        recs, pos = _fly_in_wind(tcu, w, 70, _circling, noise=2.0)
        out[model] = _replay_rms(recs[20:], pos, 10)
        if model == "wind":
            np.testing.assert_allclose(recs[-1].disturbance.wind_mps[1:], w, atol=0.4)
            # the plan's disturbance part is the along-track term: it turns with the planned track
            d = recs[-1].disturbance_m
            assert np.linalg.norm(d[-1, :2] - d[0, :2]) > 10.0
    assert out["wind"] < 10.0
    assert out["wind"] < 0.5 * min(out["ramp"], out["offset"])
    assert out["mixture"] < min(out["ramp"], out["offset"])


def test_wind_observer_alone_converges_on_a_turning_track():
    ob = WindObserver(TS, meas_noise_m=2.0)
    rng = np.random.default_rng(4)
    w = np.array([0.0, -3.0, 4.0])
    xi = np.zeros(2)
    th = [0.15 * k for k in range(81)]  # theta(k): a steady turn
    for k in range(80):
        est = ob.step(np.r_[xi + rng.normal(0, 2.0, 2), 0.0], None if k == 0 else (th[k - 1], th[k]))
        xi += TS * 0.5 * (WindObserver.regressor(th[k]) + WindObserver.regressor(th[k + 1])) @ w
    np.testing.assert_allclose(est.wind_mps[1:], w[1:], atol=0.3)
    assert est.wind_mps[0] == pytest.approx(0.0, abs=1e-3)  # no speed bias by default


def test_offset_observer_predicts_a_constant_and_ramp_a_drift():
    off = DisturbanceObserver(TS, model="offset")
    ramp = DisturbanceObserver(TS, model="ramp")
    for k in range(60):
        r = np.array([5.0, 2.0 * TS * k, 0.0])
        e_off, e_ramp = off.step(r), ramp.step(r)
    np.testing.assert_array_equal(e_off.rate_mps, 0.0)
    p = e_off.predict(10, TS)
    np.testing.assert_allclose(p[0], p[-1])
    np.testing.assert_allclose(e_ramp.rate_mps[1], 2.0, atol=0.05)


def test_mixture_weights_the_hypothesis_that_predicts_best():
    def run(residual):
        # equal priors: the likelihood alone decides (the prior has a test of its own)
        mix = MixtureObserver({"offset": DisturbanceObserver(TS, model="offset"),
                               "ramp": DisturbanceObserver(TS, model="ramp"), "wind": WindObserver(TS)}, TS, 10,
                              challenger_prior=1.0)
        rng = np.random.default_rng(1)
        th = np.cumsum([0.1 * math.sin(0.1 * k) for k in range(80)])
        for k in range(80):
            mix.step(residual(k) + rng.normal(0, 2.0, 3), None if k == 0 else (th[k - 1], th[k]))
        return mix.weights
    w = run(lambda k: np.array([8.0, -3.0, 1.0]))  # a constant offset: the ramp's drift is noise
    assert w["ramp"] < w["offset"]
    w = run(lambda k: np.array([0.0, 1.5 * TS * k, 0.0]))  # a drift no heading explains: the ramp
    assert w["ramp"] > max(w["offset"], w["wind"])


def test_mixture_starts_from_its_first_hypothesis_and_hands_over_only_to_a_clearly_better_one():
    def run(residual, prior, n=80):
        mix = MixtureObserver({"offset": DisturbanceObserver(TS, model="offset"),
                               "ramp": DisturbanceObserver(TS, model="ramp")}, TS, 10, challenger_prior=prior)
        first = dict(mix.weights)
        rng = np.random.default_rng(3)
        for k in range(n):
            mix.step(residual(k) + rng.normal(0, 2.0, 3), (0.0, 0.0))
        return first, mix.weights
    first, _ = run(lambda k: np.zeros(3), 0.05, n=0)
    assert first == pytest.approx({"offset": 1 / 1.05, "ramp": 0.05 / 1.05})
    first, _ = run(lambda k: np.zeros(3), 1.0, n=0)
    assert first == pytest.approx({"offset": 0.5, "ramp": 0.5})
    # a constant: the ramp's drift is noise, and the prior keeps it out of the blend
    _, w = run(lambda k: np.array([8.0, -3.0, 1.0]), 0.05)
    _, w_flat = run(lambda k: np.array([8.0, -3.0, 1.0]), 1.0)
    assert w["ramp"] < 0.05 and w["ramp"] < w_flat["ramp"]
    # a drift the offset cannot follow: the ramp takes over in spite of its prior
    _, w = run(lambda k: np.array([0.0, 1.5 * TS * k, 0.0]), 0.05)
    assert w["ramp"] > 0.9
    with pytest.raises(ValueError, match="challenger_prior"):
        MixtureObserver({"offset": DisturbanceObserver(TS, model="offset")}, TS, 10, challenger_prior=0.0)
    with pytest.raises(ValueError, match="mixture_challenger_prior"):
        TCUConfig(mixture_challenger_prior=1.5)


class _ReferenceMixture(MixtureObserver):
    """The mixture's scoring written the plain way, one replay at a time (the definition)."""

    def reset(self, seed=None):
        super().reset(seed)
        self._pending = {k: [] for k in self.observers}

    def step(self, residual_m, headings_rad=None):
        r = np.asarray(residual_m, dtype=float)
        if headings_rad is not None:
            H = WindObserver.regressor
            U = 0.5 * (H(headings_rad[0]) + H(headings_rad[1])) if self.trapezoid else H(headings_rad[0])
            scored = False
            for k, pend in self._pending.items():
                e2 = 0.0
                for p in pend:
                    p[1] += 1
                    if p[0].has_wind:
                        p[2] = p[2] + self.ts_s * (U @ p[0].wind_mps)
                    pred = p[0].additive(p[1], self.ts_s)
                    pred[:2] += p[2]
                    e2 += float(np.sum((pred - r) ** 2))
                    scored = True
                self._J[k] = self.memory * self._J[k] + e2
                self._pending[k] = [p for p in pend if p[1] < self.h_p]
            if scored:
                self._W = self.memory * self._W + 1.0
        ests = {k: ob.step(r, headings_rad) for k, ob in self.observers.items()}
        for k, e in ests.items():
            self._pending[k].append([e, 0, np.zeros(2)])
        if self._W > 0.0:
            inv = {k: self.prior[k] * (self._J[k] / self._W + 1e-9) ** -self.power for k in self._J}
            tot = sum(inv.values())
            self.weights = {k: v / tot for k, v in inv.items()}
        top = max(self.weights.values())
        kept = {k: v for k, v in self.weights.items() if v >= self.window * top}
        w = {k: v / sum(kept.values()) for k, v in kept.items()}
        return DisturbanceEstimate(sum(w[k] * ests[k].offset_m for k in w), sum(w[k] * ests[k].rate_mps for k in w),
                                   sum(w[k] * ests[k].wind_mps for k in w),
                                   path_m=sum(w[k] * ests[k].predict(self.h_p, self.ts_s) for k in w))


@pytest.mark.parametrize("h_p,trapezoid,prior,wind_first", [(10, True, 0.05, False), (5, False, 1.0, True),
                                                             (20, True, 0.3, False), (1, True, 0.05, True)])
def test_mixture_scores_exactly_as_its_definition(h_p, trapezoid, prior, wind_first):
    """The batched scoring of MixtureObserver.step gives, bit for bit, what scoring one
    replay at a time gives: the weights, J and every part of the estimate."""
    def hyps():
        d = {"offset": DisturbanceObserver(TS, model="offset"), "ramp": DisturbanceObserver(TS, model="ramp"),
             "gust": DisturbanceObserver(TS, model="gust"), "wind": WindObserver(TS, trapezoid=trapezoid)}
        order = ["wind", "offset", "ramp", "gust"] if wind_first else ["offset", "ramp", "wind", "gust"]
        return {k: d[k] for k in order}
    fast = MixtureObserver(hyps(), TS, h_p, trapezoid, challenger_prior=prior)
    ref = _ReferenceMixture(hyps(), TS, h_p, trapezoid, challenger_prior=prior)
    rng = np.random.default_rng(h_p)
    th = np.cumsum(rng.normal(0, 0.15, 60))
    for k in range(60):
        r = np.array([4.0 + 0.1 * k, 2.0 * math.sin(0.2 * k), 0.5]) + rng.normal(0, 2.0, 3)
        heads = None if k in (0, 30) else (th[k - 1], th[k])
        a, b = fast.step(r, heads), ref.step(r, heads)
        for f in ("offset_m", "rate_mps", "wind_mps", "path_m"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert fast.weights == ref.weights and fast._J == ref._J and fast._W == ref._W


# --- eq. 32: heading increments the airframe can fly -------------------------------------

def test_bank_limit_bounds_the_heading_increment():
    bank = math.radians(30.0)
    base = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig())
    np.testing.assert_allclose(base.dr_max()[1], math.radians(30.0))
    cfg = TCUConfig(bank_limit_rad=bank, speed_range_mps=(17.0, 32.0))
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, cfg)
    want = 9.80665 * math.tan(bank) / 32.0 * TS  # at the top of the speed range: 20.3 deg per sample
    assert tcu.dr_max()[1] == pytest.approx(want)
    assert math.degrees(want) < 30.0
    truth = InternalModel(UAV, [0, 0, -400], [22.0, 0.0, -400])
    behind = np.tile([-3000.0, 10.0, -400.0], (10, 1))  # a target behind: turn as hard as allowed
    steps = []
    for k in range(6):
        rec = tcu.step(k * TS, truth.position_m.copy(), target_path_m=behind)
        assert rec.problem.dr_hi[1] == pytest.approx(want)
        steps.append(np.abs(rec.problem.increments(rec.plan.R.reshape(-1))[:, 1]).max())
        truth.advance(tcu.internal.r_applied)
    assert max(steps) <= want + 1e-9
    assert max(steps) > 0.9 * want  # and it is the bound that binds
    # a gentle bound of a slow airframe is left alone
    slow = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(bank_limit_rad=math.radians(60.0),
                                                                  speed_range_mps=(17.0, 24.0)))
    np.testing.assert_allclose(slow.dr_max()[1], math.radians(30.0))


# --- the safety ellipsoid turned with the UAV ------------------------------------------------

def test_turned_safety_ellipsoid_gives_the_exact_contact_radius():
    """Issue 11: a [60, 10, 10] m safety ellipsoid heading east beside a 300 m sphere (east of it):
    contact at 360 m, where the unturned trace-minimal bound said 319 m."""
    safety = Ellipsoid(np.array([60.0, 10.0, 10.0]))
    east = np.array([0.0, 1.0, 0.0])
    Q_obs = Ellipsoid.sphere(300.0).shape()
    old = minkowski_outer(Q_obs, safety.shape())
    assert math.sqrt(east @ old @ east) == pytest.approx(318.8, abs=0.5)
    E = enlarged(Q_obs, safety.shape(yaw_offset_rad=math.pi / 2), east)[0]
    assert math.sqrt(east @ E @ east) == pytest.approx(360.0, abs=1e-6)
    # exact: the two ellipsoids with centres 360 m apart just touch, and E's boundary is there
    c_uav = np.zeros(3)
    assert touch_scale(c_uav, safety.shape(yaw_offset_rad=math.pi / 2), 360.0 * east, Q_obs) == pytest.approx(1.0,
                                                                                                          abs=1e-4)
    x = 360.0 * east
    assert x @ np.linalg.solve(E, x) == pytest.approx(1.0)
    # and the enlarged ellipsoid holds the Minkowski sum in every direction (an outer bound)
    rng = np.random.default_rng(0)
    Qs = safety.shape(yaw_offset_rad=math.pi / 2)
    for _ in range(200):
        l = rng.normal(size=3)
        l /= np.linalg.norm(l)
        assert math.sqrt(l @ E @ l) >= math.sqrt(l @ Q_obs @ l) + math.sqrt(l @ Qs @ l) - 1e-9
    # without a direction: the trace-minimal bound
    np.testing.assert_allclose(enlarged(Q_obs, safety.shape()), old)


def test_tcu_enlargement_turns_the_safety_ellipsoid_with_the_heading():
    safety = Ellipsoid(np.array([60.0, 10.0, 10.0]))
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, math.pi / 2, TCUConfig(safety=safety, sensor=Ellipsoid.sphere(4000.0)))
    obs = np.array([0.0, 3000.0, -400.0])  # straight ahead, east, far enough not to turn the UAV yet
    recs = []
    for k in range(4):
        recs.append(tcu.step(k * TS, tcu.internal.position_m.copy(), obstacles=[report("o", "obstacle", k * TS, obs,
                                                                                       300.0)],
                             target_path_m=np.tile([0.0, 8000.0, -400.0], (10, 1))))
    rec = recs[-1]
    assert "o" in rec.obstacles and rec.problem.obstacles
    E = rec.problem.obstacles[0].M_m2 - rec.obstacles["o"].cov_m2
    east = np.array([0.0, 1.0, 0.0])
    radius = np.sqrt(np.einsum("i,tij,j->t", east, E, east))
    np.testing.assert_allclose(radius, 360.0, atol=0.5)  # the UAV heads east, the obstacle ahead
    north = np.array([1.0, 0.0, 0.0])
    assert np.all(np.sqrt(np.einsum("i,tij,j->t", north, E, north)) > 310.0 - 1e-6)  # an outer bound across
    # the unturned ellipsoid would have been 319 m along the track (the issue's figure)
    assert abs(radius[0] - 318.8) > 40.0


# --- target paths and track options ------------------------------------------------------------

def test_a_given_target_path_is_tracked_without_a_track():
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig())
    path = np.array([[1000.0 + 10 * t, 500.0, -400.0] for t in range(10)])
    rec = tcu.step(0.0, np.array([0.0, 0.0, -400.0]), target=report("t", "target", 0.0, [9000, 0, -400], 50),
                   target_path_m=path)
    np.testing.assert_array_equal(rec.target_m, path)
    np.testing.assert_array_equal(rec.problem.target_m, path)
    assert "t" not in tcu.tracks  # the reported target was not tracked
    assert rec.plan.terms["j_tgt"] > 0.0
    with pytest.raises(ValueError, match="target_path_m"):
        tcu.step(2.0, np.array([40.0, 0.0, -400.0]), target_path_m=path[:5])
    # and it steers: a path to the east turns the UAV east
    for k in range(1, 6):
        rec = tcu.step(k * TS, tcu.internal.position_m.copy(), target_path_m=np.tile([0.0, 3000.0, -400.0], (10, 1)))
    assert rec.setpoints[1] > math.radians(40.0)


def test_track_options_reach_every_track():
    tcu = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(track_options={"estimator": "ekf"}))
    tcu.step(0.0, np.array([0.0, 0.0, -400.0]), target=report("t", "target", 0.0, [2000, 0, -400], 50),
             obstacles=[report("o", "obstacle", 0.0, [400, 100, -400], 100)])
    assert {tr.estimator for tr in tcu.tracks.values()} == {"ekf"} and set(tcu.tracks) == {"t", "o"}
    bad = TCU(UAV, CLASSES, [0, 0, -400], 22.0, 0.0, TCUConfig(track_options={"estimator": "magic"}))
    with pytest.raises(ValueError, match="estimator"):
        bad.step(0.0, np.array([0.0, 0.0, -400.0]), target=report("t", "target", 0.0, [2000, 0, -400], 50))


def test_motion_positions_reference_matches_the_internal_model():
    for update in ("euler", "trapezoid"):
        im = InternalModel(UAV, [0, 0, -400], [22.0, 0.2, -400], update)
        y, p = [im.outputs.copy()], []
        for k in range(8):
            im.advance(np.array([24.0, 0.2 + 0.1 * k, -410.0]))
            y.append(im.outputs.copy())
            p.append(im.position_m[:2].copy())
        np.testing.assert_allclose(motion_positions(np.array(y), [0, 0, -400], TS, update == "trapezoid"), p,
                                   atol=1e-9)
    assert replace(TCUConfig(), position_update="euler").position_update == "euler"


def test_compiled_motion_positions_are_the_numpy_expression_to_the_bit():
    from flightsim.planning.uav_model import ground_velocity
    rng = np.random.default_rng(8)
    for trap in (False, True):
        for wind in (None, [0.4, -3.0, 2.5]):
            for n in (1, 2, 11) * 200:
                y = np.column_stack([rng.uniform(17, 32, n), rng.uniform(-7, 7, n), rng.uniform(-500, -300, n)])
                p0 = rng.normal(size=3) * 1e4
                v = np.array([ground_velocity(s, th, wind) for s, th in y[:, :2].tolist()]).reshape(-1, 2)
                step = 0.5 * (v[:-1] + v[1:]) if trap else v[:-1]
                want = p0[:2] + TS * np.cumsum(step, axis=0)
                got = motion_positions(y, p0, TS, trap, wind)
                assert got.shape == (n - 1, 2) and got.tobytes() == want.tobytes()
                with_z = motion_positions(y, p0, TS, trap, wind, with_z=True)
                assert with_z.tobytes() == np.column_stack([want, y[1:, 2]]).tobytes()


def test_track_regressor_is_the_regressors_mean_and_keeps_the_sign_of_a_zero_heading():
    from flightsim.planning.uav_model import WindObserver, track_regressor
    H = WindObserver.regressor
    for th0, th1 in ((0.3, 0.5), (0.3, 0.5), (2.0, -1.0)):
        np.testing.assert_array_equal(track_regressor(th0, th1, True), 0.5 * (H(th0) + H(th1)))
        np.testing.assert_array_equal(track_regressor(th0, th1, False), H(th0))
    assert not track_regressor(0.3, 0.5, True).flags.writeable
    a, b = track_regressor(0.0, 0.0, False), track_regressor(-0.0, -0.0, False)
    assert math.copysign(1.0, a[1, 0]) == 1.0 and math.copysign(1.0, b[1, 0]) == -1.0


def test_gust_model_extrapolates_a_drift_that_decays():
    ob = DisturbanceObserver(TS, model="gust", gust_sigma_mps=1.5, gust_time_s=10.0)
    ramp = DisturbanceObserver(TS, model="ramp")
    for k in range(40):
        r = np.array([0.0, 2.0 * TS * k, 0.0])
        e, e_ramp = ob.step(r), ramp.step(r)
    a = math.exp(-TS / 10.0)
    assert e.decay == pytest.approx(a)
    p = e.predict(10, TS)
    # offset + ts w sum_(j<tau) a^j: the drift's reach is bounded, the ramp's is not
    np.testing.assert_allclose(p[-1], e.offset_m + TS * e.rate_mps * (1 - a**10) / (1 - a))
    assert 0.0 < p[-1, 1] - e.offset_m[1] < e_ramp.predict(10, TS)[-1, 1] - e_ramp.offset_m[1]
    np.testing.assert_allclose(e.additive(3, TS), p[2])


def test_mixture_estimate_is_the_weighted_sum_of_its_hypotheses():
    obs = {"offset": DisturbanceObserver(TS, model="offset"), "gust": DisturbanceObserver(TS, model="gust"),
           "wind": WindObserver(TS)}
    twins = {"offset": DisturbanceObserver(TS, model="offset"), "gust": DisturbanceObserver(TS, model="gust"),
             "wind": WindObserver(TS)}
    mix = MixtureObserver(obs, TS, 10)
    rng = np.random.default_rng(2)
    th = np.cumsum(rng.normal(0, 0.1, 30))
    seen = []
    for k in range(30):
        r = np.array([3.0, 1.0 * TS * k, 0.5]) + rng.normal(0, 2.0, 3)
        seen.append(r)
        heads = None if k == 0 else (th[k - 1], th[k])
        est = mix.step(r, heads)
        each = {n: o.step(r, heads) for n, o in twins.items()}
    w = mix.weights
    assert sum(w.values()) == pytest.approx(1.0) and min(w.values()) > 0.0
    # the estimate blends the hypotheses within Occam's window (a quarter of the best weight)
    b = mix.blend
    assert set(b) == {n for n in w if w[n] >= 0.25 * max(w.values())} and sum(b.values()) == pytest.approx(1.0)
    np.testing.assert_allclose(est.predict(10, TS), sum(b[n] * each[n].predict(10, TS) for n in b))
    np.testing.assert_allclose(est.wind_mps, sum(b[n] * each[n].wind_mps for n in b))
    # window 0: every hypothesis, with its weight
    obs0 = {n: type(o)(TS) if n == "wind" else DisturbanceObserver(TS, model=n) for n, o in obs.items()}
    mix0 = MixtureObserver(obs0, TS, 10, window=0.0)
    for k, r in enumerate(seen):
        est0 = mix0.step(r, None if k == 0 else (th[k - 1], th[k]))
    assert mix0.blend == pytest.approx(mix0.weights)
    np.testing.assert_allclose(est0.predict(10, TS), sum(mix0.weights[n] * each[n].predict(10, TS) for n in each))
    with pytest.raises(ValueError, match="mixture_of"):
        TCUConfig(mixture_of=("offset", "mixture"))
    with pytest.raises(ValueError, match="mixture_of"):
        TCUConfig(mixture_of=())
