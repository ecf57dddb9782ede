"""Other UAVs' plans as moving obstacles (inter-UAV avoidance, issue 14; Boivin et al. 2008).

Linked UAVs exchange their eq. 24 predictions (:meth:`flightsim.planning.tcu.TCU.broadcast`),
each with a variance per step from the sender's own measured mismatch; a TCU adds
every plan it receives to its collision criterion (eq. 27) as a moving obstacle
(:meth:`flightsim.planning.tcu.TCU.step`, ``peers``). A plan made ``l`` samples ago
(link latency) is first shifted onto this sample's horizon by :func:`shift_plan` (once per plan
and lag, for all its receivers: :meth:`PeerPlan.shifted`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightsim.geometry.ellipsoid import Ellipsoid
from flightsim.planning import _kernels


@dataclass(frozen=True, slots=True)
class PeerPlan:
    """What one UAV sends its linked peers each sample (SI units, NED, radians).

    A plan is made once and read by every peer that receives it (issue 13: 63 of them in a
    64-UAV fleet), so its arrays are checked and copied into read-only float arrays when it
    is made, and its shifts onto a receiver's horizon (:meth:`shifted`) are kept.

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

    Raises
    ------
    ValueError
        If the variances or headings are not one per position.
    """

    uav_id: str
    t_s: float
    positions_m: np.ndarray
    cov_m2: np.ndarray
    safety: Ellipsoid = field(default_factory=lambda: Ellipsoid.sphere(10.0))
    heading_rad: np.ndarray | None = None
    #: :meth:`shifted` per (lag, ts, h_p); not an argument.
    _shifts: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        P = _frozen(self.positions_m, (-1, 3))
        C = _frozen(self.cov_m2, (-1, 3, 3))
        if C.shape[0] != P.shape[0]:
            raise ValueError(f"peer {self.uav_id!r}: {C.shape[0]} variances for {P.shape[0]} positions")
        object.__setattr__(self, "positions_m", P)
        object.__setattr__(self, "cov_m2", C)
        if self.heading_rad is not None:
            H = _frozen(self.heading_rad, (-1,))
            if H.shape[0] != P.shape[0]:
                raise ValueError(f"peer {self.uav_id!r}: {H.shape[0]} headings for {P.shape[0]} positions")
            object.__setattr__(self, "heading_rad", H)

    def headings(self) -> np.ndarray:
        """``heading_rad``, or where it is None the direction of each planned displacement (the first
        step's for the first), shape (h,)."""
        if self.heading_rad is not None:
            return self.heading_rad
        P = self.positions_m
        h = P.shape[0]
        d = np.diff(P, axis=0, prepend=P[:1]) if h > 1 else np.zeros((1, 3))
        if h > 1:
            d[0] = d[1]
        return np.arctan2(d[:, 1], d[:, 0])

    def shifted(self, t_s: float, ts_s: float, h_p: int) -> Shifted | None:
        """This plan on the horizon of the sample at ``t_s`` (:func:`shift_plan`), kept per lag: every
        receiver of one sample asks for the same. None for a plan from the future or entirely elapsed."""
        lag = round((t_s - self.t_s) / ts_s)
        if lag < 0 or lag >= self.positions_m.shape[0]:
            return None
        key = (lag, ts_s, h_p)
        out = self._shifts.get(key)
        if out is None:
            out = self._shifts[key] = _shift(self, lag, ts_s, h_p)
        return out


def _frozen(a, shape: tuple[int, ...]) -> np.ndarray:
    """A read-only float copy of ``a`` in ``shape``."""
    out = np.array(a, dtype=float).reshape(shape)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, slots=True)
class Shifted:
    """One peer plan on a receiver's horizon (:meth:`PeerPlan.shifted`), read-only arrays.

    Attributes
    ----------
    positions_m : ndarray, shape (h_p, 3)
    cov_m2 : ndarray, shape (h_p, 3, 3)
    heading_rad : ndarray, shape (h_p,)
    step_m : ndarray, shape (h_p, 3)
        The displacement over each step, ``positions_m[t] - positions_m[t - 1]``, the first
        extrapolated back one step (zero for h_p = 1): the peer's part of the relative motion
        of :func:`swept`.
    packed : ndarray, shape (h_p, 15)
        Per step ``[position (3), step (3), variance (9, row by row)]``: the other arrays are views
        of it (a receiver stacks one array per peer, not three).
    """

    positions_m: np.ndarray
    cov_m2: np.ndarray
    heading_rad: np.ndarray
    step_m: np.ndarray
    packed: np.ndarray


#: Growth of the standard deviation of a peer's position where its plan is extrapolated
#: past its end (after latency) [m/s].
EXTRAPOLATION_SIGMA_MPS = 2.0


def shift_plan(peer: PeerPlan, t_s: float, ts_s: float, h_p: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``peer``'s plan on the horizon of the sample at ``t_s``: positions (h_p, 3), variances
    (h_p, 3, 3) and headings (h_p,) at ``t_s + tau ts``, tau = 1..h_p (read-only arrays).

    The ``l = round((t_s - peer.t_s) / ts)`` steps already elapsed are dropped; past its
    end the plan is extrapolated at its last velocity (its last two points), the variance
    held and grown by ``(EXTRAPOLATION_SIGMA_MPS * extra time)^2`` per axis. Returns None
    for a plan from the future or one entirely elapsed (``l >= h``).
    """
    s = peer.shifted(t_s, ts_s, h_p)
    return None if s is None else (s.positions_m, s.cov_m2, s.heading_rad)


def _shift(peer: PeerPlan, lag: int, ts_s: float, h_p: int) -> Shifted:
    """:func:`shift_plan` for a lag in ``[0, h)``, with the steps of :class:`Shifted` (compiled:
    :func:`flightsim.planning._kernels.shifted_plan`, the numbers of its numpy form in ``tests/test_tcu_fast.py``)."""
    H = peer.headings()
    inside = np.minimum(np.arange(lag, lag + h_p), H.shape[0] - 1)  # index into the peer's arrays of each tau
    hd = H[inside]  # a copy (fancy indexing)
    packed = _kernels.shifted_plan(peer.positions_m, peer.cov_m2, lag, h_p, EXTRAPOLATION_SIGMA_MPS * ts_s)
    for a in (packed, hd):
        a.flags.writeable = False
    return Shifted(packed[:, 0:3], packed[:, 6:15].reshape(h_p, 3, 3), hd, packed[:, 3:6], packed)


def shift_plans(peers, t_s: float, ts_s: float, h_p: int
                ) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """:func:`shift_plan` of many plans at once, stacked (the same numbers).

    Returns ``(kept, positions (K, h_p, 3), variances (K, h_p, 3, 3), headings (K, h_p))``
    with ``kept`` the indices into ``peers`` of the K plans neither from the future nor
    entirely elapsed, in order.
    """
    kept, shifts = [], []
    for i, peer in enumerate(peers):
        s = peer.shifted(t_s, ts_s, h_p)
        if s is not None:
            kept.append(i)
            shifts.append(s)
    if not kept:
        return kept, np.zeros((0, h_p, 3)), np.zeros((0, h_p, 3, 3)), np.zeros((0, h_p))
    return (kept, np.stack([s.positions_m for s in shifts]), np.stack([s.cov_m2 for s in shifts]),
            np.stack([s.heading_rad for s in shifts]))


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
    q = quarter_square(d)
    go = q > 1e-12
    p = np.sqrt(np.trace(E, axis1=-2, axis2=-1) / np.where(go, q, 1.0))
    a = np.where(go, 1.0 + 1.0 / np.where(go, p, 1.0), 1.0)
    b = np.where(go, (1.0 + p) * 0.25, 0.0)
    return a[..., None, None] * E + b[..., None, None] * (d[..., :, None] * d[..., None, :])


def quarter_square(d: np.ndarray) -> np.ndarray:
    """``|d|^2 / 4`` of each displacement (..., 3), as ``0.25 (d @ d)`` rounds it (a BLAS dot product:
    the compiled sweep, :func:`flightsim.planning._kernels.swept_variances`, takes it from here)."""
    return 0.25 * (d[..., None, :] @ d[..., :, None])[..., 0, 0]
