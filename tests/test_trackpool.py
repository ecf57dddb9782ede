"""Tracks shared through a TrackPool give exactly what each TCU's own track would (issue 13)."""

from __future__ import annotations

import copy
import filecmp
import sys
from pathlib import Path

import numpy as np
import pytest

from flightsim.estimation.bias import BiasConfig
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.track import Track
from flightsim.estimation.trackpool import TrackPool
from flightsim.identification.model import load_model
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.resources import data_root

ROOT = Path(__file__).resolve().parents[1]


def _motion():
    return MotionModel(load_model(ROOT / "identification" / "obstacle.json", ts_s=2.0))


def test_shared_then_diverging_tracks_equal_private_ones():
    motion = _motion()
    rng = np.random.default_rng(4)
    pool = TrackPool()
    keys = {"a": None, "b": None, "c": None}
    private = {u: Track(motion, "o") for u in keys}
    R = np.eye(3) * 4.0
    for k in range(40):
        t = 2.0 * k
        truth = np.array([16.0 * t, 5.0 * t, -400.0])
        m1 = Measurement(t, truth + rng.normal(0, 2, 3), R, "a")
        m2 = Measurement(t, truth + rng.normal(0, 2, 3), R, "b")
        # a and b share everything; c loses b's measurement from sample 15 on (a lost link)
        given = {"a": [m1, m2], "b": [m1, m2], "c": [m1, m2] if k < 15 else [m1]}
        for u in ("a", "b", "c"):
            keys[u], est = pool.step(keys[u], t, given[u], 10, lambda: Track(motion, "o"), ("o",))
            ref = private[u].step(t, given[u], 10)
            assert (est is None) == (ref is None)
            if est is not None:
                assert np.array_equal(est.x_filt, ref.x_filt) and np.array_equal(est.P_filt, ref.P_filt)
                assert np.array_equal(est.prediction.cov_m2, ref.prediction.cov_m2)
        assert (keys["a"] == keys["b"]) and ((keys["c"] == keys["a"]) == (k < 15))
    # once a and b share a key it is computed once per sample; c's own from sample 15
    assert pool.computed == 15 + 2 * 25 and pool.shared == 40 * 3 - pool.computed
    for key in keys.values():
        pool.release(key)
    assert not pool._tracks and not pool._refs


@pytest.mark.parametrize("how", ["deepcopy", "fork"])
@pytest.mark.parametrize("options", [{}, {"estimator": "detector"}, {"bias": BiasConfig()}])
def test_a_copied_track_and_its_original_step_apart_as_private_tracks_do(options, how):
    """A deep copy shares a track's models and constants (Track.__deepcopy__), the pool's fork its
    arrays too (Track.fork): after the copy, the copy and the original each step bit for bit as a
    private track with the same history, through rejected outliers and a reopened gate (which
    widens P: on a copy of it, or the fork's original would see it)."""
    motion = _motion()
    rng = np.random.default_rng(11)
    R = np.eye(3) * 4.0

    def meas(t, src, offset=0.0):
        truth = np.array([16.0 * t, 5.0 * t + (0.0 if t < 40 else 10.0 * (t - 40) ** 1.5), -400.0])
        return Measurement(t, truth + rng.normal(0, 2, 3) + offset, R, src)

    history = [[meas(2.0 * k, "a"), meas(2.0 * k, "b")] for k in range(12)]
    # after the copy: one side gets two outliers, both a turn (from t = 40 s) that reopens the gate
    side = {u: [[meas(2.0 * k, "a", 200.0 if u == "x" and k in (13, 14) else 0.0)] for k in range(12, 40)]
            for u in ("x", "y")}
    shared = Track(motion, "o", **options)
    for ms in history:
        shared.step(ms[0].t_s, ms, 10)
    tracks = {"x": shared, "y": copy.deepcopy(shared) if how == "deepcopy" else shared.fork()}
    private = {u: Track(motion, "o", **options) for u in tracks}
    for u in tracks:
        for ms in history:
            private[u].step(ms[0].t_s, ms, 10)
    reopened = {"x": 0, "y": 0}
    for k in range(28):
        for u in ("x", "y"):
            ms = side[u][k]
            est, ref = tracks[u].step(ms[0].t_s, ms, 10), private[u].step(ms[0].t_s, ms, 10)
            assert (est is None) == (ref is None)
            if est is not None:
                for a, b in ((est.x_filt, ref.x_filt), (est.P_filt, ref.P_filt),
                             (est.prediction.cov_m2, ref.prediction.cov_m2)):
                    assert a.tobytes() == b.tobytes()
                assert est.report == ref.report and est.mode_probabilities == ref.mode_probabilities
                reopened[u] += est.report.reopened
    assert tracks["x"].ekf.rejected_total > tracks["y"].ekf.rejected_total > 0 and min(reopened.values()) > 0
    assert tracks["x"].motion is tracks["y"].motion


def _state(obj, seen=None) -> list:
    """Everything an object holds, recursively, as comparable values (arrays as their bytes)."""
    seen = set() if seen is None else seen
    if isinstance(obj, np.ndarray):
        return [obj.dtype.str, obj.shape, obj.tobytes()]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return [obj]
    if id(obj) in seen:
        return ["seen"]
    seen.add(id(obj))
    if isinstance(obj, dict):
        return [[k, _state(v, seen)] for k, v in obj.items()]
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [type(obj).__name__] + [_state(v, seen) for v in (sorted(obj) if isinstance(obj, (set, frozenset)) else obj)]
    names = list(getattr(obj, "__dict__", {})) + [n for c in type(obj).__mro__ for n in getattr(c, "__slots__", ())]
    return [type(obj).__name__] + [[n, _state(getattr(obj, n), seen)] for n in names if hasattr(obj, n)]


@pytest.mark.parametrize("options", [{}, {"estimator": "detector"}, {"bias": BiasConfig()}])
def test_stepping_a_fork_leaves_its_original_as_it_was(options):
    """The pool forks a shared track on every sample (the first TCU to step it steps a fork): the
    fork shares the original's arrays, so a step must replace them, not write them, or the TCUs
    still holding the original would step a changed one. Forked on every sample through outliers
    (two sources, one with a burst of them) and a turn that reopens the gate."""
    motion = _motion()
    rng = np.random.default_rng(11)
    R = np.eye(3) * 4.0
    tr = Track(motion, "o", **options)
    rejected = reopened = 0
    for k in range(40):
        t = 2.0 * k
        truth = np.array([16.0 * t, 5.0 * t + (0.0 if t < 40 else 10.0 * (t - 40) ** 1.5), -400.0])
        ms = [Measurement(t, truth + rng.normal(0, 2, 3) + (200.0 if k in (13, 14) else 0.0), R, "a"),
              Measurement(t, truth + rng.normal(0, 2, 3), R, "b")]
        before = _state(tr)
        fork = tr.fork()
        est = fork.step(t, ms[:1] if 12 <= k < 16 else ms, 10)
        assert _state(tr) == before, k
        if est is not None:
            rejected += sum(est.report.rejected)
            reopened += est.report.reopened
        tr = fork
    assert rejected > 0 and reopened > 0


def test_a_fleet_flies_byte_identically_with_and_without_the_pool(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from scale import fleet_scenario
    finally:
        sys.path.pop(0)
    sc = load_scenario(data_root() / "scenarios" / "fleet.toml", fleet_scenario(8, 16, 1, 70.0))
    pools = []
    for d, use in (("pool", True), ("own", False)):
        m = Mission(sc)
        if not use:
            for a in m.uavs:
                a.tcu.pool = None
        m.run(tmp_path / d, progress=False)
        pools.append(m.track_pool)
    assert pools[0].shared > pools[0].computed > 0  # there was something to share
    for f in ("trajectories.csv", "predictions.csv", "plans.csv", "events.csv", "measurements.csv"):
        assert filecmp.cmp(tmp_path / "pool" / f, tmp_path / "own" / f, shallow=False), f


def test_the_managers_target_track_is_the_one_the_tcus_chase():
    # paper case 2: both TCUs are given the manager's measurement of the target each sample, so
    # their tracks of it are the manager's own, computed once in the pool (each the same numbers)
    sc = load_scenario(data_root() / "scenarios" / "paper-case-2.toml")
    m = Mission(sc)
    steps = round(sc.ts_s * sc.fdm_rate_hz)
    for _ in range(4):
        m._sample()
        m._advance(steps)
    key = m._target_keys["target"]
    assert all(a.tcu.tracks["target"] is m.track_pool.track(key) for a in m.uavs)
    assert m.track_pool.shared >= 2 * 4
