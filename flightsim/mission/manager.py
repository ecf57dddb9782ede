"""The mission manager (paper section 3): which target each TCU is given, and what a UAV does when done.

Policies (``[mission] policy``):

* ``"visit-all"``: every UAV must intercept every target (or every target of its own list,
  ``[[uav]] targets``). Its next target is the one the scenario's ``order`` names next, or else the one of its remaining targets it can reach
  first (predicted interception time, :func:`intercept_time_s`); the choice is made again
  whenever the UAV intercepts a target (any target it touches on the way counts as visited).
* ``"assign"``: every target needs one interception, by any UAV. Free UAVs and open
  targets are matched by :func:`scipy.optimize.linear_sum_assignment` on the predicted
  interception times; with more targets than UAVs the rest wait. The match is made again
  when a target is intercepted or a UAV fails, and every sample a better offer (a new match
  that shortens the sum of predicted times by more than :data:`BETTER_OFFER` of it and
  :data:`BETTER_OFFER_S`) replaces the current one.

The mission is complete when the policy is satisfied. A UAV with nothing (left) to do
**loiters**: it is given a path on a standoff circle around its last target (its predicted
centre, so the circle moves with the target), or around ``loiter_point_m``, or, when it never
had a target, around where it was when it became idle. The circle's radius is the
scenario's, or twice the turn radius at the top of the UAV's speed range and its bank limit
(so the circle can be flown inside the bank limit), and never less than the target's
bounding radius plus twice the UAV's safety radius. The path point moves along the circle at
the UAV's speed, in the sense the UAV is already turning around the centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

G_MPS2 = 9.80665
#: A new assignment replaces the current one when it saves more than this share of the summed
#: predicted interception times ...
BETTER_OFFER = 0.1
#: ... and more than this [s] (hysteresis: noisy predictions must not make the UAVs swap back and forth).
BETTER_OFFER_S = 5.0
#: Predicted time of an interception that cannot happen (a target faster than the UAV, moving away).
NEVER_S = 1e6


def intercept_time_s(uav_m: np.ndarray, speed_mps: float, target_m: np.ndarray, target_v_mps: np.ndarray) -> float:
    """Earliest time a UAV flying straight at ``speed_mps`` meets a constant-velocity target [s].

    Solves ``|d + v t| = s t`` for the smallest ``t >= 0`` (``d`` the target's offset from the UAV);
    :data:`NEVER_S` when there is none.
    """
    d = np.asarray(target_m, dtype=float) - np.asarray(uav_m, dtype=float)
    v = np.asarray(target_v_mps, dtype=float)
    a = float(v @ v) - speed_mps * speed_mps
    b = 2.0 * float(d @ v)
    c = float(d @ d)
    if abs(a) < 1e-12:
        return c / -b if b < 0.0 else NEVER_S
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return NEVER_S
    roots = sorted(((-b - math.sqrt(disc)) / (2.0 * a), (-b + math.sqrt(disc)) / (2.0 * a)))
    for t in roots:
        if t >= 0.0:
            return t
    return NEVER_S


@dataclass(frozen=True, slots=True)
class TargetView:
    """What the manager knows of one target this sample (from its own track of the target)."""

    id: str
    position_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (3,)
    path_m: np.ndarray  # (h_p, 3) predicted centre over the horizon
    radius_m: float  # bounding radius


@dataclass(frozen=True, slots=True)
class UAVView:
    """What the manager knows of one UAV this sample."""

    id: str
    position_m: np.ndarray  # (3,)
    velocity_mps: np.ndarray  # (3,) over ground
    speed_max_mps: float
    bank_limit_rad: float
    safety_radius_m: float


class MissionManager:
    """Targets per UAV, interceptions, completion and loiter paths.

    Parameters
    ----------
    policy : str
        ``"visit-all"`` or ``"assign"``.
    uav_ids, target_ids : list of str
    order : tuple of str
        ``visit-all``: the order of the targets (empty: nearest predicted first).
    loiter_radius_m : float or None
    loiter_point_m : ndarray (3,) or None
    uav_targets : dict of str to tuple of str, optional
        ``visit-all``: the targets each UAV must intercept (a UAV not in it: all).
    """

    def __init__(self, policy: str, uav_ids: list[str], target_ids: list[str], order: tuple[str, ...] = (),
                 loiter_radius_m: float | None = None, loiter_point_m=None,
                 uav_targets: dict[str, tuple[str, ...]] | None = None) -> None:
        self.policy = policy
        self.uav_targets = dict(uav_targets or {})
        self.uav_ids = list(uav_ids)
        self.target_ids = list(target_ids)
        self.order = tuple(order)
        self.loiter_radius_m = loiter_radius_m
        self.loiter_point_m = None if loiter_point_m is None else np.asarray(loiter_point_m, dtype=float)
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        #: Per UAV, ``[(target id, t_s), ...]`` in order.
        self.interceptions: dict[str, list[tuple[str, float]]] = {u: [] for u in self.uav_ids}
        #: Per target, ``[(uav id, t_s), ...]``.
        self.intercepted_by: dict[str, list[tuple[str, float]]] = {t: [] for t in self.target_ids}
        self.assigned: dict[str, str | None] = {u: None for u in self.uav_ids}
        self.failed: set[str] = set()
        self._dirty = True
        self._idle_centre: dict[str, np.ndarray] = {}
        self.complete_s: float | None = None

    # --- what each UAV has left ------------------------------------------------------

    def remaining(self, uav_id: str) -> list[str]:
        """Targets this UAV still has to intercept (``assign``: open targets, whoever takes them)."""
        if self.policy == "visit-all":
            done = {t for t, _ in self.interceptions[uav_id]}
            mine = self.uav_targets.get(uav_id)
            return [t for t in (self.order or self.target_ids) if t not in done and (mine is None or t in mine)]
        return [t for t in self.target_ids if not self.intercepted_by[t]]

    def done(self, uav_id: str) -> bool:
        """Nothing left for this UAV: it loiters."""
        return uav_id in self.failed or self.assigned[uav_id] is None

    @property
    def complete(self) -> bool:
        if self.policy == "visit-all":
            return all(not self.remaining(u) for u in self.uav_ids if u not in self.failed)
        return all(self.intercepted_by[t] for t in self.target_ids)

    def last_target(self, uav_id: str) -> str | None:
        return self.interceptions[uav_id][-1][0] if self.interceptions[uav_id] else None

    # --- events ------------------------------------------------------------------

    def record(self, uav_id: str, target_id: str, t_s: float) -> bool:
        """A UAV's safety ellipsoid met a target; True when it counts: the first time for this pair, and
        under ``assign`` only the target's first interception (a later touch by another UAV is not one)."""
        if any(t == target_id for t, _ in self.interceptions[uav_id]):
            return False
        if self.policy == "assign" and self.intercepted_by[target_id]:
            return False
        self.interceptions[uav_id].append((target_id, t_s))
        self.intercepted_by[target_id].append((uav_id, t_s))
        self._dirty = True
        if self.complete and self.complete_s is None:
            self.complete_s = t_s
        return True

    def fail(self, uav_id: str) -> None:
        self.failed.add(uav_id)
        self._dirty = True

    # --- the choice of targets ---------------------------------------------------------

    @staticmethod
    def _cost(u: UAVView, t: TargetView) -> float:
        return intercept_time_s(u.position_m, u.speed_max_mps, t.position_m, t.velocity_mps)

    def step(self, t_s: float, uavs: list[UAVView], targets: dict[str, TargetView]) -> list[tuple[str, str | None]]:
        """Choose every UAV's target for this sample; returns the changes ``(uav id, target id or None)``."""
        before = dict(self.assigned)
        by_id = {u.id: u for u in uavs}
        if self.policy == "visit-all":
            for u in self.uav_ids:
                left = self.remaining(u) if u not in self.failed else []
                cur = self.assigned[u]
                if cur in left and not self._dirty:
                    continue
                if not left:
                    self.assigned[u] = None
                elif self.order:
                    self.assigned[u] = left[0]
                else:  # chosen at the start and again after interceptions only
                    self.assigned[u] = min(left, key=lambda tid: (self._cost(by_id[u], targets[tid]), tid))
        else:
            self._assign(by_id, targets)
        self._dirty = False
        changes = [(u, self.assigned[u]) for u in self.uav_ids if self.assigned[u] != before[u]]
        for u, tid in changes:
            if tid is None and u not in self._idle_centre and by_id.get(u) is not None:
                self._idle_centre[u] = by_id[u].position_m.copy()
        return changes

    def _assign(self, by_id: dict[str, UAVView], targets: dict[str, TargetView]) -> None:
        open_t = self.remaining(self.uav_ids[0]) if self.uav_ids else []
        free = [u for u in self.uav_ids if u not in self.failed]
        if not open_t or not free:
            for u in self.uav_ids:
                self.assigned[u] = None
            return
        C = np.array([[self._cost(by_id[u], targets[t]) for t in open_t] for u in free])
        rows, cols = linear_sum_assignment(C)
        new = {u: None for u in self.uav_ids}
        for r, c in zip(rows, cols):
            new[free[r]] = open_t[c]
        cur = [(u, self.assigned[u]) for u in free if self.assigned[u] is not None]
        keep = (not self._dirty and all(t in open_t for _, t in cur) and len({t for _, t in cur}) == len(cur)
                and len(cur) == min(len(free), len(open_t)))
        if keep:  # the current match stands unless the new one is a better offer
            cur_cost = float(sum(C[free.index(u), open_t.index(t)] for u, t in cur))
            new_cost = float(C[rows, cols].sum())
            if cur_cost - new_cost <= max(BETTER_OFFER * cur_cost, BETTER_OFFER_S):
                return
        self.assigned = new

    # --- loitering -------------------------------------------------------------------

    def loiter_radius(self, u: UAVView, target_radius_m: float = 0.0) -> float:
        if self.loiter_radius_m is not None:
            return self.loiter_radius_m
        turn = u.speed_max_mps**2 / (G_MPS2 * math.tan(max(u.bank_limit_rad, math.radians(5.0))))
        return max(2.0 * turn, target_radius_m + 2.0 * u.safety_radius_m)

    def loiter_path(self, u: UAVView, targets: dict[str, TargetView], speed_mps: float, h_p: int,
                    ts_s: float) -> np.ndarray:
        """The (h_p, 3) path a done UAV follows: a point on its standoff circle moving at ``speed_mps``."""
        radius_t = 0.0
        if self.loiter_point_m is not None:
            centre = np.repeat(self.loiter_point_m[None], h_p, axis=0)
        else:
            last = self.last_target(u.id)
            if last is not None and last in targets:
                centre = targets[last].path_m
                radius_t = targets[last].radius_m
            else:
                c0 = self._idle_centre.setdefault(u.id, u.position_m.copy())
                centre = np.repeat(c0[None], h_p, axis=0)
        R = max(self.loiter_radius(u, radius_t), 1.0)
        rel = u.position_m[:2] - centre[0, :2]
        phi0 = math.atan2(rel[1], rel[0])
        cross = rel[0] * u.velocity_mps[1] - rel[1] * u.velocity_mps[0]
        sense = 1.0 if cross >= 0.0 else -1.0
        tau = np.arange(1, h_p + 1)
        phi = phi0 + sense * speed_mps * tau * ts_s / R
        out = np.empty((h_p, 3))
        out[:, 0] = centre[:, 0] + R * np.cos(phi)
        out[:, 1] = centre[:, 1] + R * np.sin(phi)
        out[:, 2] = u.position_m[2]
        return out
