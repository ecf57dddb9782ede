"""The network's small-fleet path (Python lists) against its matrix path: the same loss draws,
hops, deliveries, order and counts, with and without faults."""

import itertools

import numpy as np
import pytest

from flightsim.mission.comm import CommConfig, Network, Packet


def _run(config: CommConfig, small_n: int, seed: int, n_max: int = 10, p_link: float = 0.35) -> list:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, n_max + 1))
    ids = [f"u{k}" for k in rng.permutation(n)]
    net = Network(config, seed, 2.0)
    net.SMALL_N = small_n
    seen = []
    for k in range(6):
        links = {(a, b) for a, b in itertools.combinations(ids, 2) if rng.random() < p_link}
        out = net.step(2.0 * k, ids, links, {u: Packet(u, 2.0 * k, {}) for u in ids})
        seen.append(({r: [(d.packet.source, d.packet.t_s, d.hops) for d in v] for r, v in out.items()},
                     dict(net.reached)))
    seen.append(net.stats.as_dict())
    return seen


@pytest.mark.parametrize("config", [CommConfig(), CommConfig(loss=0.3), CommConfig(latency_samples=1),
                                    CommConfig(loss=0.2, latency_samples=2)])
def test_small_path_is_the_matrix_path(config):
    for seed in range(40):
        assert _run(config, 100, seed) == _run(config, 0, seed)


@pytest.mark.parametrize("config", [CommConfig(), CommConfig(loss=0.3), CommConfig(latency_samples=1)])
def test_fleet_matrix_path_is_the_small_path(config):
    """Fleets (up to 40 UAVs, sparse links: many hops) through the matrix path's gathered deliveries."""
    for seed in range(12):
        assert _run(config, 100, seed, 40, 0.08) == _run(config, 0, seed, 40, 0.08)
