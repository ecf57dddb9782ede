"""The Python-float paths of the mission's logs, sensing and checks give numpy's numbers, bit for bit."""

import csv
import gc
import io
import math
from types import SimpleNamespace

import numpy as np

from flightsim.estimation.ekf import Measurement
from flightsim.geometry.ellipsoid import Body, Ellipsoid
from flightsim.mission import runner, sensing
from flightsim.mission.runfolder import csv_cells


def test_three_element_dot_is_the_sum_in_index_order():
    """PlanLog.reached's error norms: sqrt(a*a + b*b + c*c) for float(np.linalg.norm(d)) = sqrt(d.dot(d))."""
    rng = np.random.default_rng(11)
    for _ in range(20000):
        d = rng.normal(0.0, 10.0 ** rng.uniform(-3, 4), 3)
        a, b, c = d.tolist()
        assert d.dot(d) == a * a + b * b + c * c
        assert float(np.linalg.norm(d)) == math.sqrt(a * a + b * b + c * c)


def test_pair_distances_are_numpys():
    """links, detections and the block check: one distance as numpy computes a whole array of them."""
    rng = np.random.default_rng(12)
    for _ in range(300):
        p = rng.normal(0.0, 10.0 ** rng.uniform(0, 4), (int(rng.integers(2, 7)), 3))
        dist = np.sqrt(np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=2))
        d4 = np.sqrt(((p[None, :2, None, :] - p[None, None, :, :]) ** 2).sum(axis=3))[0]
        q = p.tolist()
        for i, (x, y, z) in enumerate(q):
            for j, (a, b, c) in enumerate(q):
                dx, dy, dz = x - a, y - b, z - c
                v = math.sqrt(dx * dx + dy * dy + dz * dz)
                assert v == dist[i, j]
                if i < 2:
                    assert v == d4[i, j]


def _comm(rng):
    if rng.random() < 0.5:
        return Ellipsoid(np.full(3, rng.uniform(50.0, 400.0)))
    return Ellipsoid(rng.uniform(50.0, 400.0, 3), np.array([0.0, 0.0, rng.uniform(-3, 3)]))


def test_links_small_path_is_the_array_path(monkeypatch):
    rng = np.random.default_rng(13)
    for k in range(400):
        n = int(rng.integers(2, 7)) if k < 300 else int(rng.integers(7, 9))  # up to SMALL_N UAVs
        ids = [f"u{k}" for k in range(n)]
        pos = list(rng.normal(0.0, 250.0, (n, 3)))
        heads = rng.uniform(-math.pi, math.pi, n).tolist()
        comms = [_comm(rng) for _ in range(n)]
        small = sensing.links(ids, pos, heads, comms)
        monkeypatch.setattr(sensing, "SMALL_N", 0)
        assert sensing.links(ids, pos, heads, comms) == small
        monkeypatch.setattr(sensing, "SMALL_N", 8)


def test_detections_on_lists_are_the_arrays():
    rng = np.random.default_rng(14)
    for _ in range(200):
        n, m = int(rng.integers(1, 4)), int(rng.integers(1, 5))
        pu, po = rng.normal(0.0, 300.0, (n, 3)), rng.normal(0.0, 300.0, (m, 3))
        dist = np.sqrt(((pu[:, None, :] - po[None, :, :]) ** 2).sum(axis=2))
        sensors = [_comm(rng) for _ in range(n)]
        bodies = [Body.of(_comm(rng).shape()) for _ in range(m)]
        heads = rng.uniform(-math.pi, math.pi, n).tolist()
        want = sensing.detections(pu, heads, sensors, po, bodies, dist)
        assert sensing.detections([tuple(r) for r in pu.tolist()], heads, sensors, po.tolist(), bodies,
                                  dist.tolist()) == want


def test_sphere_sensor_shortcut_decides_as_the_turned_shape():
    """detections' sphere-sensor shortcut: each decision body_intersects' on the turned shape, near the
    inscribed and bounding spheres too."""
    from flightsim.geometry.ellipsoid import body_intersects

    rng = np.random.default_rng(15)
    for _ in range(400):
        sensor = Ellipsoid(np.full(3, rng.uniform(100.0, 600.0)), np.array([0.0, 0.0, rng.uniform(-3, 3)]))
        obj = _comm(rng)
        body = Body.of(obj.shape())
        u = rng.normal(0.0, 100.0, 3)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        r = sensor.radii[0] + rng.choice([body.r_in, body.r_out]) + rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-9, 1)
        o = u + direction * r
        dist = np.sqrt(((u[None, None] - o[None, None]) ** 2).sum(axis=2))
        head = float(rng.uniform(-math.pi, math.pi))
        want = [0] if body_intersects(u, Body.of(sensor.shape(yaw_offset_rad=head)), o, body) else []
        assert sensing.detections(u[None], [head], [sensor], o[None], [body], dist) == [want]


class _Folder:
    """A stand-in run folder keeping each file's text in memory."""

    def __init__(self):
        self.files = {}

    def writer(self, name, columns):
        f = self.files[name] = io.StringIO()
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        return w

    def text(self, name, columns):
        self.writer(name, columns)
        return self.files[name]


def test_measurement_rows_are_the_csv_writers():
    """MissionLog.measurements formats by hand what csv.writer writes, quoting included."""
    rng = np.random.default_rng(15)
    folder = _Folder()
    log = runner.MissionLog(folder)
    want = io.StringIO()
    w = csv.writer(want, lineterminator="\n")
    w.writerow(runner.MEASUREMENT_COLUMNS)
    ids = ["obs1", "o,2", 'o"3', "o 4", "o\n5", ""]
    for _ in range(300):
        src = str(rng.choice(["u1", "u,2", 'u"3', "mission manager"]))
        items = []
        for _ in range(int(rng.integers(1, 4))):
            cov = rng.normal(0.0, 3.0, (3, 3))
            cov = cov @ cov.T if rng.random() < 0.8 else cov  # a negative variance now and then: NaN
            p = rng.normal(0.0, 10.0 ** rng.uniform(-3, 4), 3)
            if rng.random() < 0.05:
                p[int(rng.integers(3))] = rng.choice([np.inf, -np.inf, np.nan])
            items.append((str(rng.choice(ids)), Measurement(float(rng.integers(0, 10**5)) / 7.0, p, cov, src)))
        received = [str(rng.choice(["u1", "u,2", 'u"3', "u 9"])) for _ in range(int(rng.integers(0, 4)))]
        log.measurements(items, received)
        for oid, m in items:
            with np.errstate(invalid="ignore"):
                sd = np.sqrt(np.diagonal(m.cov_m2))
            w.writerow([f"{m.t_s:.3f}", oid, *(f"{v:.6f}" for v in (*m.position_m, *sd)), m.source, " ".join(received)])
    assert folder.files["measurements.csv"].getvalue() == want.getvalue()


def test_prediction_rows_are_each_line_after_the_uavs_cells(monkeypatch):
    """MissionLog.predictions: an estimate's joined lines with the UAV's cells put in by str.replace are
    its lines each after those cells (as csv_cells makes them), for every UAV sharing the estimate."""
    lines = {}
    monkeypatch.setattr(runner, "estimate_lines", lambda tr, est: lines[id(est)])
    rng = np.random.default_rng(16)
    folder = _Folder()
    log = runner.MissionLog(folder)
    want = []
    keep = []  # every estimate stays alive: its id is its key
    for _ in range(30):
        log.new_sample()
        ests = {}
        for oid in ["obs1", "o,2", 'o"3']:
            est = SimpleNamespace()
            keep.append(est)
            lines[id(est)] = [f"{rng.normal():.6f},{k},{rng.normal():.6f},,\n" for k in range(int(rng.integers(0, 4)))]
            ests[oid] = (SimpleNamespace(motion=object()), est)
        for uid in ["u1", "u,2", 'u"3', "u\n4"]:
            log.predictions(uid, ests)
            for oid, (_, est) in sorted(ests.items()):
                want += [csv_cells(uid, oid) + line for line in lines[id(est)]]
    header = folder.files["predictions.csv"].getvalue().split("\n", 1)[0] + "\n"
    assert folder.files["predictions.csv"].getvalue() == header + "".join(want)


def test_the_loop_freezes_the_heap_only_when_no_one_else_has():
    assert gc.get_freeze_count() == 0
    with runner._frozen_heap():
        assert gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0
    gc.freeze()
    try:
        n = gc.get_freeze_count()
        with runner._frozen_heap():
            assert gc.get_freeze_count() == n
        assert gc.get_freeze_count() == n
    finally:
        gc.unfreeze()
