"""Other UAVs' plans as moving obstacles (inter-UAV avoidance, issue 14; Boivin et al. 2008).

Linked UAVs exchange their eq. 24 predictions (:meth:`flightsim.planning.tcu.TCU.broadcast`),
each with a variance per step from the sender's own measured mismatch; a TCU adds
every plan it receives to its collision criterion (eq. 27) as a moving obstacle
(:meth:`flightsim.planning.tcu.TCU.step`, ``peers``). A plan made ``l`` samples ago
(link latency) is first shifted onto this sample's horizon by :func:`shift_plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightsim.geometry.ellipsoid import Ellipsoid


@dataclass(frozen=True, slots=True)
class PeerPlan:
    """What one UAV sends its linked peers each sample (SI units, NED, radians).

    Attributes
    ----------
    uav_id : str
        The sender.
    t_s : float
        When the plan was made (the sender's sample time) [s].
    positions_m : ndarray, shape (h, 3)
        Its predicted positions at ``t_s + tau ts``, tau = 1..h (eq. 24) [m].
    cov_m2 : ndarray, shape (h, 3, 3)
        Variance of each of those predictions [m^2] (the sender's measured mismatch, floored).
    safety : Ellipsoid
        The sender's safety ellipsoid (in its body frame: turned by ``heading_rad``).
    heading_rad : ndarray, shape (h,), optional
        Its planned heading at each of those times [rad, unwrapped]; None: the direction of
        its planned displacement (a sphere needs none).
    """

    uav_id: str
    t_s: float
    positions_m: np.ndarray
    cov_m2: np.ndarray
    safety: Ellipsoid = field(default_factory=lambda: Ellipsoid.sphere(10.0))
    heading_rad: np.ndarray | None = None


#: Growth of the standard deviation of a peer's position where its plan is extrapolated
#: past its end (after latency) [m/s].
EXTRAPOLATION_SIGMA_MPS = 2.0


def shift_plan(peer: PeerPlan, t_s: float, ts_s: float, h_p: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``peer``'s plan on the horizon of the sample at ``t_s``: positions (h_p, 3), variances
    (h_p, 3, 3) and headings (h_p,) at ``t_s + tau ts``, tau = 1..h_p.

    The ``l = round((t_s - peer.t_s) / ts)`` steps already elapsed are dropped; past its
    end the plan is extrapolated at its last velocity (its last two points), the variance
    held and grown by ``(EXTRAPOLATION_SIGMA_MPS * extra time)^2`` per axis. Returns None
    for a plan from the future or one entirely elapsed (``l >= h``).
    """
    lag = round((t_s - peer.t_s) / ts_s)
    P = np.asarray(peer.positions_m, dtype=float).reshape(-1, 3)
    C = np.asarray(peer.cov_m2, dtype=float).reshape(-1, 3, 3)
    h = P.shape[0]
    if lag < 0 or lag >= h or h == 0:
        return None
    if peer.heading_rad is not None:
        H = np.asarray(peer.heading_rad, dtype=float).reshape(-1)
    else:
        d = np.diff(P, axis=0, prepend=P[:1]) if h > 1 else np.zeros((1, 3))
        if h > 1:
            d[0] = d[1]
        H = np.arctan2(d[:, 1], d[:, 0])
    idx = lag + np.arange(1, h_p + 1) - 1  # index into the peer's arrays of each of our taus
    inside = np.minimum(idx, h - 1)
    pos, cov, hd = P[inside].copy(), C[inside].copy(), H[inside].copy()
    extra = idx - (h - 1)
    if np.any(extra > 0):
        v = (P[-1] - P[-2]) if h > 1 else np.zeros(3)
        k = np.maximum(extra, 0)[:, None]
        pos += k * v
        grow = (EXTRAPOLATION_SIGMA_MPS * ts_s * np.maximum(extra, 0)) ** 2
        cov += grow[:, None, None] * np.eye(3)[None]
    return pos, cov, hd


_F64 = np.dtype(np.float64)


def shift_plans(peers, t_s: float, ts_s: float, h_p: int
                ) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """:func:`shift_plan` of many plans at once (stacked arrays, the same numbers).

    Returns ``(kept, positions (K, h_p, 3), variances (K, h_p, 3, 3), headings (K, h_p))``
    with ``kept`` the indices into ``peers`` of the K plans neither from the future nor
    entirely elapsed, in order.
    """
    kept, Ps, Cs, Hs, lags, hs = [], [], [], [], [], []
    for i, peer in enumerate(peers):
        lag = round((t_s - peer.t_s) / ts_s)
        P = peer.positions_m
        if type(P) is not np.ndarray or P.dtype is not _F64 or P.ndim != 2 or P.shape[1] != 3:  # broadcast's: as is
            P = np.asarray(P, dtype=float).reshape(-1, 3)
        h = P.shape[0]
        if lag < 0 or lag >= h or h == 0:
            continue
        C = peer.cov_m2
        if type(C) is not np.ndarray or C.dtype is not _F64 or C.shape[1:] != (3, 3):
            C = np.asarray(C, dtype=float).reshape(-1, 3, 3)
        if C.shape[0] != h:
            raise ValueError(f"peer {peer.uav_id!r}: {C.shape[0]} variances for {h} positions")
        H = peer.heading_rad
        if H is not None:
            if type(H) is not np.ndarray or H.dtype is not _F64 or H.ndim != 1:
                H = np.asarray(H, dtype=float).reshape(-1)
            if H.shape[0] != h:
                raise ValueError(f"peer {peer.uav_id!r}: {H.shape[0]} headings for {h} positions")
        else:
            d = np.diff(P, axis=0, prepend=P[:1]) if h > 1 else np.zeros((1, 3))
            if h > 1:
                d[0] = d[1]
            H = np.arctan2(d[:, 1], d[:, 0])
        kept.append(i)
        Ps.append(P)
        Cs.append(C)
        Hs.append(H)
        lags.append(lag)
        hs.append(h)
    K = len(kept)
    if K == 0:
        return kept, np.zeros((0, h_p, 3)), np.zeros((0, h_p, 3, 3)), np.zeros((0, h_p))
    h = np.array(hs)
    off = np.concatenate([[0], np.cumsum(h)[:-1]])
    idx = np.array(lags)[:, None] + np.arange(h_p)[None, :]  # (K, h_p) index into each plan
    g = off[:, None] + np.minimum(idx, h[:, None] - 1)
    P = np.concatenate(Ps)
    pos, cov, hd = P[g], np.concatenate(Cs)[g], np.concatenate(Hs)[g]
    extra = idx - (h[:, None] - 1)
    if np.any(extra > 0):
        last = off + h - 1
        v = np.where((h > 1)[:, None], P[last] - P[np.maximum(last - 1, 0)], 0.0)  # (K, 3)
        k = np.maximum(extra, 0)[:, :, None]
        pos += k * v[:, None, :]
        grow = (EXTRAPOLATION_SIGMA_MPS * ts_s * np.maximum(extra, 0)) ** 2
        cov += grow[:, :, None, None] * np.eye(3)
    return kept, pos, cov, hd


def swept(E: np.ndarray, d: np.ndarray) -> np.ndarray:
    """An ellipsoid (shape matrices, (..., h, 3, 3)) holding each ``E[t]`` swept along ``+-d[t] / 2``.

    Plans are sampled every ``ts``: two UAVs closing head-on at 44 m/s move 88 m between
    samples, more than the 20 m of two safety spheres, so that a potential seen only at the
    samples could be stepped over. Each enlarged ellipsoid is widened to the trace-minimal
    outer bound (:func:`~flightsim.geometry.ellipsoid.minkowski_outer`) of its Minkowski sum
    with the segment of half the relative displacement per sample on either side (a
    degenerate ellipsoid ``d d^T / 4``); its trace is ``(sqrt(tr E) + |d| / 2)^2``.
    Any leading dimensions of ``E`` and ``d`` (..., h) are batched.
    """
    E = np.asarray(E, dtype=float)
    d = np.asarray(d, dtype=float)
    q = 0.25 * (d[..., None, :] @ d[..., :, None])[..., 0, 0]  # as d @ d, to the last bit
    go = q > 1e-12
    p = np.sqrt(np.trace(E, axis1=-2, axis2=-1) / np.where(go, q, 1.0))
    a = np.where(go, 1.0 + 1.0 / np.where(go, p, 1.0), 1.0)
    b = np.where(go, (1.0 + p) * 0.25, 0.0)
    return a[..., None, None] * E + b[..., None, None] * (d[..., :, None] * d[..., None, :])
