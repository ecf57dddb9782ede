"""What the mission loop's shortcuts (issue 13) must keep: the same numbers as the direct computations."""

from __future__ import annotations

import itertools

import numpy as np

from flightsim.geometry import _kernels as gk
from flightsim.geometry.ellipsoid import Body, Ellipsoid
from flightsim.mission.comm import CommConfig, Network, Packet


def _bfs(source: str, adj: dict[str, list[str]]) -> dict[str, int]:
    hops = {source: 0}
    frontier = [source]
    while frontier:
        nxt = []
        for u in frontier:
            for v in adj[u]:
                if v not in hops:
                    hops[v] = hops[u] + 1
                    nxt.append(v)
        frontier = nxt
    return hops


def test_network_hops_are_breadth_first_hops_from_every_source():
    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(1, 10))
        ids = [f"u{k}" for k in rng.permutation(n)]
        net = Network(CommConfig(), trial, 2.0)
        links = {(a, b) for a, b in itertools.combinations(ids, 2) if rng.random() < 0.3}
        adj = {i: [] for i in ids}
        for a, b in links:
            adj[a].append(b)
            adj[b].append(a)
        out = net.step(0.0, ids, links, {u: Packet(u, 0.0, {}) for u in ids})
        for src in ids:
            want = _bfs(src, adj)
            assert net.reached[src] == sorted(r for r in want if r != src)
            for r in ids:
                got = [d.hops for d in out[r] if d.packet.source == src]
                assert got == ([want[r]] if r in want and r != src else [])
        for r in ids:  # ordered by source
            assert [d.packet.source for d in out[r]] == sorted(d.packet.source for d in out[r])


def test_lossy_late_network_counts_and_orders_as_its_definition():
    rng = np.random.default_rng(4)
    ids = [f"u{k}" for k in range(7)]
    net = Network(CommConfig(loss=0.3, latency_samples=1), 5, 2.0)
    for k in range(8):
        links = {(a, b) for a, b in itertools.combinations(ids, 2) if rng.random() < 0.4}
        out = net.step(2.0 * k, ids, links, {u: Packet(u, 2.0 * k, {}) for u in ids})
        for r in ids:
            keys = [(d.packet.source, d.packet.t_s) for d in out[r]]
            assert keys == sorted(keys)
            assert all(d.packet.t_s == 2.0 * (k - d.hops) for d in out[r])  # one sample per hop
    s = net.stats
    assert s.delivered <= s.ideal_deliveries and s.lost <= s.sent


def test_sphere_distance_is_the_alternating_projections_minimum():
    rng = np.random.default_rng(0)
    sphere = Body.of(np.eye(3) * 100.0)
    for k in range(400):
        a = rng.uniform(40.0, 90.0)
        axes = [a, 0.55 * a, 0.55 * a] if k % 2 else [a, a, 0.45 * a]
        b = Body.of(Ellipsoid(np.array(axes), rng.uniform(-1.0, 1.0, 3)).shape())
        c2 = rng.uniform(-1500.0, 1500.0, 3)
        if np.linalg.norm(c2) < 200.0:
            continue
        c1 = np.zeros(3)
        d_alt, _ = gk.min_distance_from(c1, sphere.w, sphere.U, c2, b.w, b.U, c2)
        d, x = gk.sphere_distance(c1, 10.0, c2, b.w, b.U)
        assert abs(d - d_alt) < 1e-9
        assert abs(np.linalg.norm(x - c1) - 10.0) < 1e-9  # a point of the sphere
