"""Sensing and communication rules (paper sections 4.1-4.2, Figs. 4 and 5), as pure functions.

* :func:`detects`: a UAV detects an object when its sensor ellipsoid, centred on it and
  turned with its heading, intersects the object's ellipsoid;
* :func:`links`: two UAVs communicate when each one's communication ellipsoid contains
  the other's centre;
* :func:`groups`: with cooperation, UAVs pass on everything they have (own and received),
  so a connected group shares all of it; without, each UAV is alone;
* :func:`shared`: what each UAV knows this sample: every measurement of its group. An
  obstacle that no UAV of the group senses is not in it: knowledge is lost when it has
  left all sensor ranges, and nothing is sent while no obstacle is known.
"""

from __future__ import annotations

import numpy as np

from flightsim.geometry.ellipsoid import Ellipsoid, intersects


def detects(uav_pos, uav_heading_rad: float, sensor: Ellipsoid, obj_pos, obj_Q: np.ndarray) -> bool:
    return intersects(uav_pos, sensor.shape(yaw_offset_rad=uav_heading_rad), obj_pos, obj_Q)


def links(ids: list[str], positions: list, headings: list[float], comms: list[Ellipsoid]) -> set[tuple[str, str]]:
    """Pairs ``(a, b)`` (in the order of ``ids``) whose communication ellipsoids hold each other's centre."""
    out = set()
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            if (comms[i].contains(positions[i], positions[j], headings[i])
                    and comms[j].contains(positions[j], positions[i], headings[j])):
                out.add((ids[i], ids[j]))
    return out


def groups(ids: list[str], pairs: set[tuple[str, str]], cooperation: bool) -> dict[str, frozenset[str]]:
    """The set of UAVs whose information reaches each UAV this sample."""
    g = {i: {i} for i in ids}
    if cooperation:
        changed = True
        while changed:  # connected components (a relay passes on what it received)
            changed = False
            for a, b in pairs:
                if g[a] != g[b]:
                    merged = g[a] | g[b]
                    for m in merged:
                        g[m] = merged
                    changed = True
    return {i: frozenset(v) for i, v in g.items()}


def shared(own: dict[str, dict], grp: dict[str, frozenset[str]]) -> dict[str, dict[str, list]]:
    """Per UAV, per object: the measurements of every UAV of its group (own first, then by id)."""
    out = {}
    for uid, members in grp.items():
        known: dict[str, list] = {}
        for m in [uid] + sorted(members - {uid}):
            for oid, meas in own[m].items():
                known.setdefault(oid, []).append(meas)
        out[uid] = dict(sorted(known.items()))
    return out
