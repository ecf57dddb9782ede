"""One colour per object kind, shared by every mission figure (plan, 3-D, time, compare).

UAVs take the colours of ``UAV_COLORS`` in the order they are listed (the scenario's order,
which is also the order of ``trajectories.csv``); every target is ``TARGET_COLOR`` and every
obstacle ``OBSTACLE_COLOR``, whatever the figure.
"""

from __future__ import annotations

from collections.abc import Iterable

UAV_COLORS = ("C0", "C1", "C2", "C4", "C5", "C6", "C8", "C9")
TARGET_COLOR = "C3"
OBSTACLE_COLOR = "0.35"
KIND_COLORS = {"target": TARGET_COLOR, "obstacle": OBSTACLE_COLOR}


def object_colors(objects: Iterable[tuple[str, str]]) -> dict[str, str]:
    """``{id: colour}`` for ``(id, kind)`` pairs in order; kind is ``uav``, ``target`` or ``obstacle``."""
    out: dict[str, str] = {}
    n_uav = 0
    for oid, kind in objects:
        if oid in out:
            continue
        if kind == "uav":
            out[oid] = UAV_COLORS[n_uav % len(UAV_COLORS)]
            n_uav += 1
        else:
            out[oid] = KIND_COLORS.get(kind, OBSTACLE_COLOR)
    return out


def scenario_colors(sc) -> dict[str, str]:
    """``{id: colour}`` of a :class:`~flightsim.mission.scenario.Scenario`'s objects."""
    return object_colors([(u.id, "uav") for u in sc.uavs] + [(o.id, o.kind) for o in sc.targets + sc.obstacles])


def trajectory_colors(traj) -> dict[str, str]:
    """``{id: colour}`` from a ``trajectories.csv`` frame (its ``id`` and ``kind`` columns, in order)."""
    pairs = traj[["id", "kind"]].drop_duplicates(subset="id")
    return object_colors(zip(pairs.id, pairs.kind))
