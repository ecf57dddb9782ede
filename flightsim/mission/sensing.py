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

import math

import numpy as np

from flightsim.geometry.ellipsoid import Body, Ellipsoid, body_intersects, intersects


def detects(uav_pos, uav_heading_rad: float, sensor: Ellipsoid, obj_pos, obj_Q: np.ndarray) -> bool:
    return intersects(uav_pos, sensor.shape(yaw_offset_rad=uav_heading_rad), obj_pos, obj_Q)


#: Relative margin of :func:`detections`' sphere-sensor shortcut (the turned shape's radii differ from
#: the sphere's by ~1e-15 relative).
_MARGIN = 1e-9


def detections(uav_pos_m: np.ndarray, headings_rad, sensors: list[Ellipsoid], obj_pos_m: np.ndarray,
               bodies: list[Body], dist_m: np.ndarray) -> list[list[int]]:
    """Per UAV, the indices of the objects it detects (the rule of :func:`detects`, for a whole fleet).

    Parameters
    ----------
    uav_pos_m : ndarray, shape (N, 3)
    headings_rad : sequence of N floats
    sensors : N sensor ellipsoids
    obj_pos_m : ndarray, shape (M, 3)
    bodies : M object shapes
    dist_m : ndarray, shape (N, M), or N lists of M floats
        Centre distances. Bounding spheres settle every pair farther apart than the sensor's
        and the object's largest semi-axes; only the rest get the exact test. As lists (a small
        mission's floats, with the positions as sequences), the pairs are settled on Python floats:
        the same sums and comparisons, without numpy's per-call overhead.
    """
    pu, po = uav_pos_m, obj_pos_m  # what the shortcut reads: Python floats (the same numbers) for arrays
    if isinstance(dist_m, np.ndarray):
        r_sensor = np.array([e.radii[1] for e in sensors]).reshape(-1, 1)
        r_obj = np.array([b.r_out for b in bodies]).reshape(1, -1)
        cand = zip(*(k.tolist() for k in np.nonzero(dist_m <= r_sensor + r_obj)))
        pu, po = np.asarray(uav_pos_m).tolist(), np.asarray(obj_pos_m).tolist()
    else:
        r_s = [e.radii[1] for e in sensors]
        r_o = [b.r_out for b in bodies]
        cand = [(i, j) for i, (row, r) in enumerate(zip(dist_m, r_s)) for j, (d, q) in enumerate(zip(row, r_o))
                if d <= r + q]
    out: list[list[int]] = [[] for _ in sensors]
    sensor_bodies: dict[int, Body] = {}
    radii = [e.radii for e in sensors]
    for i, j in cand:
        r_in, r_out = radii[i]
        if r_in == r_out:  # a sphere sensor: its turned shape's radii are r_in to ~1e-15
            # Well inside the inscribed spheres, or beyond the bounding ones, by a margin far wider than
            # the turned shape's round-off: body_intersects decides so, without the shape (R Q R^T, eigh).
            (x, y, z), (a, b, c) = pu[i], po[j]
            dx, dy, dz = a - x, b - y, c - z
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            if dist <= (r_in + bodies[j].r_in) * (1.0 - _MARGIN):
                out[i].append(j)
                continue
            if dist > (r_out + bodies[j].r_out) * (1.0 + _MARGIN):
                continue
        sb = sensor_bodies.get(i)
        if sb is None:
            sb = sensor_bodies[i] = Body.of(sensors[i].shape(yaw_offset_rad=headings_rad[i]))
        if body_intersects(uav_pos_m[i], sb, obj_pos_m[j], bodies[j]):
            out[i].append(j)
    return out


def links(ids: list[str], positions: list, headings: list[float], comms: list[Ellipsoid]) -> set[tuple[str, str]]:
    """Pairs ``(a, b)`` (in the order of ``ids``) whose communication ellipsoids hold each other's centre.

    All pair distances at once; a pair within both inscribed spheres is linked and one beyond
    either bounding sphere is not, so the exact containment test runs only in between.
    """
    n = len(ids)
    if n < 2:
        return set()
    if n <= SMALL_N:
        return _links_small(ids, positions, headings, comms)
    p = np.asarray(positions, dtype=float).reshape(n, 3)
    dist = np.sqrt(np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=2))
    r_in = np.array([c.radii[0] for c in comms])
    r_out = np.array([c.radii[1] for c in comms])
    out = set()
    ii, jj = np.nonzero(np.triu((dist <= r_out[:, None]) & (dist <= r_out[None, :]), k=1))
    d = dist[ii, jj]
    # each pair's inscribed-sphere tests at once (the same comparisons), the exact test in Python
    for i, j, in_i, in_j in zip(ii.tolist(), jj.tolist(), (d <= r_in[ii]).tolist(), (d <= r_in[jj]).tolist()):
        if (in_i or comms[i].contains(p[i], p[j], headings[i])) and (
                in_j or comms[j].contains(p[j], p[i], headings[j])):
            out.add((ids[i], ids[j]))
    return out


#: Up to this many UAVs, :func:`links` works on Python floats (a few pairs: numpy's per-call overhead
#: would be most of its cost). The same numbers: see :func:`_links_small`.
SMALL_N = 8


def _links_small(ids: list[str], positions: list, headings: list[float], comms: list[Ellipsoid]) -> set[tuple[str, str]]:
    """:func:`links` pair by pair on Python floats: each distance is numpy's (differences, squared as
    ``x * x``, summed in index order, one square root), so every test decides as there."""
    p = [q.tolist() if isinstance(q, np.ndarray) else [float(v) for v in q] for q in positions]
    radii = [c.radii for c in comms]
    out = set()
    n = len(ids)
    for i in range(n):
        xi, yi, zi = p[i]
        r_in_i, r_out_i = radii[i]
        for j in range(i + 1, n):
            xj, yj, zj = p[j]
            dx, dy, dz = xi - xj, yi - yj, zi - zj
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            r_in_j, r_out_j = radii[j]
            if d <= r_out_i and d <= r_out_j and (d <= r_in_i or comms[i].contains(p[i], p[j], headings[i])) and (
                    d <= r_in_j or comms[j].contains(p[j], p[i], headings[j])):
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
