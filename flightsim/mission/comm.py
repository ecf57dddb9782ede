"""The communication network between UAVs (paper section 4.2, Fig. 5), with packet loss and latency.

Each TCU sample every UAV sends one packet over each of its links: its own obstacle
measurements of the sample, what it relays, and its last plan (issue 14: inter-UAV
avoidance). The links are those of :func:`flightsim.mission.sensing.links`.

* **Relay**: with cooperation a UAV passes on what it receives, so a packet reaches every
  UAV connected to its source through links that are up (the paper's group sharing); a
  plan is only used by the source's direct neighbours (a far UAV's plan does not matter).
* **Loss**: every directed link drops its packet of a sample with probability ``loss``,
  one draw per directed link per sample (seeded: the scenario seed and a stream of its own,
  so the measurement noise is the same whatever the loss).
* **Latency**: each hop takes ``latency_samples`` TCU periods; a packet relayed over ``h``
  hops arrives ``h * latency_samples`` samples after it was sent, and its measurements keep
  their own time stamps (:func:`carry_forward` moves them to the receiving sample).

With ``loss = 0`` and ``latency_samples = 0`` a UAV receives exactly the measurements of its
connected group in the same sample (:func:`flightsim.mission.sensing.shared`'s order: its
own first, then by source id), which is what the paper describes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from flightsim.estimation.ekf import Measurement

#: Stream key of the network's random generator (beside the scenario seed).
_STREAM = 0x636F6D6D  # "comm"


@dataclass(frozen=True, slots=True)
class CommConfig:
    """Link faults.

    Attributes
    ----------
    loss : float
        Probability in [0, 1) that a directed link drops a sample's packet.
    latency_samples : int
        TCU periods each hop takes (0: the same sample).
    """

    loss: float = 0.0
    latency_samples: int = 0

    @property
    def ideal(self) -> bool:
        return self.loss == 0.0 and self.latency_samples == 0


@dataclass(frozen=True, slots=True)
class Packet:
    """What one UAV sends in one sample."""

    source: str
    t_s: float
    measurements: dict  # object id -> Measurement (the source's own)
    plan: object | None = None  # the source's PeerPlan, or None


@dataclass(frozen=True, slots=True)
class Delivery:
    """A packet as it reaches one UAV: after ``hops`` links, in the sample it arrives."""

    packet: Packet
    hops: int


@dataclass
class CommStats:
    """Counts over a run (``summary.json`` ``comm``)."""

    sent: int = 0  # packets put on a directed link
    lost: int = 0
    delivered: int = 0  # (packet, receiver) pairs delivered
    delivered_late: int = 0  # of them, after at least one sample
    ideal_deliveries: int = 0  # (packet, receiver) pairs a fault-free network would have delivered at once

    def as_dict(self) -> dict:
        kept = self.delivered / self.ideal_deliveries if self.ideal_deliveries else None
        return {"packets_sent": self.sent, "packets_lost": self.lost, "deliveries": self.delivered,
                "deliveries_late": self.delivered_late, "deliveries_without_faults": self.ideal_deliveries,
                "cooperation_kept": None if kept is None else round(kept, 4)}


class Network:
    """The links' behaviour over a run: loss draws, relay and a queue of late packets.

    Parameters
    ----------
    config : CommConfig
    seed : int
        The scenario seed (the loss stream is derived from it).
    ts_s : float
        The TCU period [s].
    """

    def __init__(self, config: CommConfig, seed: int, ts_s: float) -> None:
        self.config = config
        self.ts_s = ts_s
        self._seed = seed
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = seed
        self.rng = np.random.default_rng([self._seed, _STREAM])
        self._queue: deque[tuple[int, str, Delivery]] = deque()  # (arrival sample, receiver, delivery)
        self.stats = CommStats()
        self._k = 0
        #: Per source, the UAVs its last packet reaches (now or later), sorted.
        self.reached: dict[str, list[str]] = {}

    #: Up to this many UAVs, the links and hops are worked out on Python lists (a few pairs: numpy's
    #: per-call overhead would be most of the cost); beyond, as boolean matrices. The same hops.
    SMALL_N = 8

    def _draws(self, links: set[tuple[str, str]]) -> tuple[list[tuple[str, str]], list[bool]]:
        """The directed links sorted by id and whether each carries its packet this sample (one loss
        draw each, in that order), counted in the stats."""
        directed = sorted([(a, b) for a, b in links] + [(b, a) for a, b in links])
        if self.config.loss > 0.0 and directed:
            kept = (self.rng.random(len(directed)) >= self.config.loss).tolist()
        else:
            kept = [True] * len(directed)
        self.stats.sent += len(directed)
        self.stats.lost += kept.count(False)
        return directed, kept

    def _up(self, ids: list[str], links: set[tuple[str, str]]) -> np.ndarray:
        """(N, N) directed links (in the order of ``ids``) that carry their packet this sample (one
        loss draw each, in a fixed order: the directed links sorted by id; none without loss)."""
        idx = {u: k for k, u in enumerate(ids)}
        n = len(ids)
        up = np.zeros((n, n), dtype=bool)
        if self.config.loss == 0.0:  # no draws: every directed link carries (their order does not matter)
            self.stats.sent += 2 * len(links)
            if links:
                ij = np.array([(idx[a], idx[b]) for a, b in links]).T
                up[ij[0], ij[1]] = up[ij[1], ij[0]] = True
            return up
        directed, kept = self._draws(links)
        for (a, b), k in zip(directed, kept):
            if k:
                up[idx[a], idx[b]] = True
        return up

    @staticmethod
    def _hops(adj: np.ndarray) -> np.ndarray:
        """(N, N) hops from every UAV (rows) to every other its packet reaches, -1 where it does not
        (breadth first from all sources at once: frontier by frontier, as matrix products of 0/1
        floats, whose counts (at most N) are exact, by BLAS: several times integer products' speed)."""
        n = adj.shape[0]
        hops = np.full((n, n), -1, dtype=np.int64)
        np.fill_diagonal(hops, 0)
        seen = np.eye(n, dtype=bool)
        frontier = seen.copy()
        a = adj.astype(np.float64)
        h = 0
        while frontier.any():
            h += 1
            frontier = ((frontier.astype(np.float64) @ a) > 0.0) & ~seen
            hops[frontier] = h
            seen |= frontier
        return hops

    @staticmethod
    def _hops_lists(adj: list[list[int]]) -> list[list[int]]:
        """:meth:`_hops` of adjacency lists (``adj[i]``: the UAVs ``i``'s packet goes to), as lists:
        breadth first from each source in turn, the same hops."""
        n = len(adj)
        out = []
        for s in range(n):
            row = [-1] * n
            row[s] = 0
            frontier, h = [s], 0
            while frontier:
                h += 1
                nxt = []
                for u in frontier:
                    for v in adj[u]:
                        if row[v] < 0:
                            row[v] = h
                            nxt.append(v)
                frontier = nxt
            out.append(row)
        return out

    def _hops_now(self, ids: list[str], links: set[tuple[str, str]]) -> tuple[list[list[int]], list[list[int]]]:
        """This sample's hops over the links that carry their packet (the loss draws) and over every
        link (what a fault-free network would deliver), as lists (see :meth:`_hops`): the small path."""
        idx = {u: i for i, u in enumerate(ids)}
        directed, kept = self._draws(links)
        adj: list[list[int]] = [[] for _ in ids]
        for (a, b), k in zip(directed, kept):
            if k:
                adj[idx[a]].append(idx[b])
        got = self._hops_lists(adj)
        if self.config.loss > 0.0:
            full_l: list[list[int]] = [[] for _ in ids]
            for a, b in links:
                full_l[idx[a]].append(idx[b])
                full_l[idx[b]].append(idx[a])
            return got, self._hops_lists(full_l)
        return got, got

    def _hop_matrices(self, ids: list[str], links: set[tuple[str, str]]) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_hops_now` as (N, N) arrays: the matrix path (the same loss draws, in the same order)."""
        got = self._hops(self._up(ids, links))
        if self.config.loss > 0.0:
            idx = {u: i for i, u in enumerate(ids)}
            n = len(ids)
            full = np.zeros((n, n), dtype=bool)
            for a, b in links:
                full[idx[a], idx[b]] = full[idx[b], idx[a]] = True
            return got, self._hops(full)
        return got, got

    def step(self, t_s: float, ids: list[str], links: set[tuple[str, str]],
             packets: dict[str, Packet]) -> dict[str, list[Delivery]]:
        """Send this sample's packets and return, per UAV, what arrives now (ordered by source id).

        Parameters
        ----------
        t_s : float
            This sample [s].
        ids : list of str
            Every UAV.
        links : set of (str, str)
            The links of this sample.
        packets : dict
            Per UAV, its packet of this sample.
        """
        k = self._k
        self._k += 1
        out: dict[str, list[Delivery]] = {i: [] for i in ids}
        if len(ids) > self.SMALL_N:
            self._send_matrices(k, ids, links, packets, out)
        else:
            self._send_lists(k, ids, links, packets, out)
        if self.config.latency_samples == 0:
            # sources in id order, one packet each, all of this sample: already in the order below
            return out
        keep: deque = deque()
        for arrival, r, d in self._queue:
            if arrival <= k:
                out[r].append(d)
                self.stats.delivered += 1
                if d.packet.t_s < t_s:
                    self.stats.delivered_late += 1
            else:
                keep.append((arrival, r, d))
        self._queue = keep
        for v in out.values():
            v.sort(key=lambda d: (d.packet.source, d.packet.t_s))
        return out

    def _send_lists(self, k: int, ids: list[str], links: set[tuple[str, str]], packets: dict[str, Packet],
                    out: dict[str, list[Delivery]]) -> None:
        """:meth:`step`'s sending on Python lists (a few UAVs): each packet to the UAVs it reaches, into
        ``out`` when it arrives now (no latency), else into the queue."""
        lat = self.config.latency_samples
        idx = {u: i for i, u in enumerate(ids)}
        got, ideal = self._hops_now(ids, links)
        by_id = sorted(range(len(ids)), key=ids.__getitem__)  # receivers by id
        for src in sorted(packets):
            pk = packets[src]
            i = idx[src]
            self.stats.ideal_deliveries += sum(1 for h in ideal[i] if h > 0)
            row = got[i]
            recv = [r for r in by_id if row[r] > 0]
            self.reached[src] = [ids[r] for r in recv]
            if lat == 0:  # everything arrives now; one delivery per (packet, hops), shared by its receivers
                cache: dict[int, Delivery] = {}
                for r in recv:
                    h = row[r]
                    d = cache.get(h)
                    if d is None:
                        d = cache[h] = Delivery(pk, h)
                    out[ids[r]].append(d)
                self.stats.delivered += len(recv)
            else:
                for r in recv:
                    self._queue.append((k + row[r] * lat, ids[r], Delivery(pk, row[r])))

    def _send_matrices(self, k: int, ids: list[str], links: set[tuple[str, str]], packets: dict[str, Packet],
                       out: dict[str, list[Delivery]]) -> None:
        """:meth:`_send_lists` on the (N, N) hop matrices (a fleet): the same deliveries in the same
        order, each receiver's list sliced from one gather of shared deliveries rather than
        appended to pair by pair."""
        lat = self.config.latency_samples
        idx = {u: i for i, u in enumerate(ids)}
        got_a, ideal_a = self._hop_matrices(ids, links)
        order = sorted(packets)  # sources by id
        rows = [idx[s] for s in order]
        by_id = sorted(range(len(ids)), key=ids.__getitem__)  # receivers by id
        self.stats.ideal_deliveries += int(np.count_nonzero(ideal_a[rows] > 0))
        G = got_a[np.ix_(rows, by_id)]  # hops, sources by id (rows) to receivers by id (columns)
        reach = G > 0
        si, ri = np.nonzero(reach)  # by source, then receiver
        recv_ids = [ids[r] for r in by_id]
        names = [recv_ids[r] for r in ri.tolist()]
        ends = np.cumsum(np.count_nonzero(reach, axis=1)).tolist()
        start = 0
        for src, end in zip(order, ends):
            self.reached[src] = names[start:end]
            start = end
        if lat == 0:  # everything arrives now; one delivery per (packet, hops), shared by its receivers
            hmax = int(G.max(initial=0))
            shared = np.empty((len(order), hmax + 1), dtype=object)
            code = np.unique(si * (hmax + 1) + G[si, ri]).tolist()
            for c in code:
                s, h = divmod(c, hmax + 1)
                shared[s, h] = Delivery(packets[order[s]], h)
            rj, sj = np.nonzero(reach.T)  # by receiver, then source
            got = shared[sj, G[sj, rj]].tolist()
            start = 0
            for r, end in zip(recv_ids, np.cumsum(np.count_nonzero(reach, axis=0)).tolist()):
                out[r] += got[start:end]
                start = end
            self.stats.delivered += len(got)
        else:
            pks = [packets[s] for s in order]
            self._queue.extend((k + h * lat, names[n], Delivery(pks[s], h))
                               for n, (s, h) in enumerate(zip(si.tolist(), G[si, ri].tolist())))


def carry_forward(m: Measurement, t_s: float, velocity_mps: np.ndarray | None, velocity_cov: np.ndarray | None,
                  speed_bound_mps: float, accel_mps2: float = 1.0) -> Measurement:
    """A measurement taken at ``m.t_s`` moved to the sample ``t_s`` by the receiver's own prediction.

    The position moves by ``v dt`` (``dt = t_s - m.t_s``) with the receiving track's velocity
    estimate, and the covariance grows by ``dt^2 Cov(v)`` plus a manoeuvre allowance
    ``(a dt^2 / 2)^2`` per axis. With no track yet, the object could have gone anywhere
    within ``speed_bound_mps dt``: the position stays and the variance grows by that squared.

    Parameters
    ----------
    m : Measurement
    t_s : float
        The receiving sample [s].
    velocity_mps : ndarray, shape (3,), or None
    velocity_cov : ndarray, shape (3, 3), or None
        Its covariance [m^2/s^2].
    speed_bound_mps : float
    accel_mps2 : float
    """
    dt = t_s - m.t_s
    if dt <= 0.0:
        return m
    if velocity_mps is None:
        cov = m.cov_m2 + np.eye(3) * (speed_bound_mps * dt) ** 2
        return Measurement(t_s, np.asarray(m.position_m, dtype=float).copy(), cov, m.source)
    pos = np.asarray(m.position_m, dtype=float) + dt * np.asarray(velocity_mps, dtype=float)
    cov = m.cov_m2 + dt * dt * np.asarray(velocity_cov, dtype=float) + np.eye(3) * (0.5 * accel_mps2 * dt * dt) ** 2
    return Measurement(t_s, pos, cov, m.source)


def track_velocity(track) -> tuple[np.ndarray, np.ndarray] | None:
    """A track's velocity estimate (3,) and covariance (3, 3) from its speed and heading (first order)."""
    ekf = getattr(track, "ekf", None)
    if ekf is None:
        return None
    mm = track.motion
    x, P = ekf.x_filt, ekf.P_filt
    s, th = float(x[mm.i_s]), float(x[mm.i_theta])
    c, sn = math.cos(th), math.sin(th)
    v = np.array([s * c, s * sn, 0.0])
    J = np.zeros((3, mm.n))
    J[0, mm.i_s], J[0, mm.i_theta] = c, -s * sn
    J[1, mm.i_s], J[1, mm.i_theta] = sn, s * c
    return v, J @ P @ J.T
