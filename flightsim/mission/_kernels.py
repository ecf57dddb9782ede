"""Compiled loops of the mission's checks (numba): the held clearances of sphere-ellipsoid pairs settled.

:meth:`flightsim.mission.runner.Mission._settle` holds, instant by instant, the UAV-obstacle pairs
whose exact clearance could set a new minimum (a UAV's safety sphere against an ellipsoid, apart by
their separation bound); :func:`settle` then computes, per pair, the minimum the instant-by-instant
checks would have found and their last closest point, with the same kernel
(:func:`flightsim.geometry._kernels.sphere_distance`) on the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsim.geometry._kernels import sphere_distance


@njit(cache=True)
def settle(order, ii, jj, bound, q, pu, po, r1, w2, U2, m, start):
    """Settle held pairs: ``m[i, j]`` and ``start[i, j]`` (updated in place) as the checks of every held
    instant in turn would leave them.

    Entry ``e`` held pair ``(ii[e], jj[e])`` at instant ``q[e]`` with its separation bound ``bound[e]``
    (> 0), the UAV's centre ``pu[e]`` (3,) and the obstacle's ``po[e]``; ``order`` sorts the entries by
    pair, then by ascending bound. The checks computed a held pair's clearance at an instant when its
    bound was below the minimum so far (``np.minimum`` of the clearances computed), and wrote the
    sphere's point nearest the ellipsoid into ``start``. Every such instant is held (an entry's bound
    is below the minimum held since: ``m`` only moves when settled), and no other instant can lower
    the minimum (its clearance is at least its bound, at least a computed clearance), so:

    * the minimum: the held clearances in ascending bound while the bound is below the minimum so
      far (a clearance is at least its bound: the rest cannot lower it), the same minimum;
    * the last instant computed: the latest whose bound is below that minimum (after it, the
      minimum stood, and no later instant's bound was below it; it, computed, has its bound below
      the minimum or equal to its own clearance, the new minimum), its point recomputed.

    A bound equal to the minimum, or a NaN clearance, leaves the second ambiguous: the pair's held
    instants are then checked in time order, as the checks did.
    """
    n = order.shape[0]
    s = 0
    while s < n:
        i, j = ii[order[s]], jj[order[s]]
        e = s + 1
        while e < n and ii[order[e]] == i and jj[order[e]] == j:
            e += 1
        m0 = m[i, j]
        mm = m0
        replay = False
        for k in range(s, e):
            o = order[k]
            if not bound[o] < mm:
                break
            c, _ = sphere_distance(pu[o], r1[i], po[o], w2[j], U2[j])
            if math.isnan(c):
                replay = True
                break
            mm = min(mm, c)
        last = -1
        if not replay:
            for k in range(s, e):
                o = order[k]
                if bound[o] < mm and (last < 0 or q[o] > q[last]):
                    last = o
            for k in range(s, e):
                o = order[k]
                if bound[o] == mm and (last < 0 or q[o] > q[last]):
                    replay = True
        if replay:
            seg = order[s:e]
            mm = m0
            for o in seg[np.argsort(q[seg], kind="mergesort")]:
                if bound[o] < mm:
                    c, x = sphere_distance(pu[o], r1[i], po[o], w2[j], U2[j])
                    mm = c if (math.isnan(c) or c < mm) else mm  # np.minimum: a NaN wins
                    start[i, j, 0] = x[0]
                    start[i, j, 1] = x[1]
                    start[i, j, 2] = x[2]
        elif last >= 0:
            _, x = sphere_distance(pu[last], r1[i], po[last], w2[j], U2[j])
            start[i, j, 0] = x[0]
            start[i, j, 1] = x[1]
            start[i, j, 2] = x[2]
        m[i, j] = mm
        s = e
