"""The Python-float paths of the mission's logs, sensing and checks give numpy's numbers, bit for bit."""

import math

import numpy as np

from flightsim.geometry.ellipsoid import Body, Ellipsoid
from flightsim.mission import sensing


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
    for _ in range(300):
        n = int(rng.integers(2, 7))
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
