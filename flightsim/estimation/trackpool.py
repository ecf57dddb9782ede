"""Tracks shared by the TCUs whose histories are identical (issue 13: cooperation without N^2).

With cooperation every UAV of a linked group receives the same measurements of an obstacle,
so their tracks of it (same model, same options, same measurements since the same start)
compute the same numbers: with 64 UAVs in a group, 64 identical gates and fused updates per
obstacle and sample. The simulated system stays decentralized: each UAV's result must be
what its own filter would compute. A :class:`TrackPool` gives exactly that, computed once:

* every TCU's track of an object is a **key**: the chain of what it was given, sample by
  sample (the previous key, the sample time, the horizon and the identities of the
  measurement objects, in the order given);
* the first TCU to present a (previous key, sample, measurements) triple steps the track;
  every other TCU presenting the same triple gets the same :class:`Track` and estimate;
* a TCU whose measurements differ from those of the other holders of its previous key steps
  a copy (copy on write), so that the others keep theirs.

Two TCUs share a track only if their inputs were identical objects in identical order (the
mission passes every group member the same measurement objects, sorted by source), so the
shared result is, bit for bit, the one each would have computed alone.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.track import Estimate, Track


def make_key(object_id: str, object_class: str, motion: MotionModel, options: dict) -> tuple:
    """What identifies a new track (the ``make_key`` of :meth:`TrackPool.step`): object, class, the
    very motion model and the track options. Every caller that should share a new track builds it
    here (the TCUs and the mission manager), so that equal tracks get equal keys."""
    # every TCU calls this on every sample, mostly with no options: their repr without the sort
    return (object_id, object_class, id(motion), repr(sorted(options.items())) if options else "[]")


class TrackPool:
    """The tracks of one mission, shared between TCUs while their histories agree."""

    def __init__(self) -> None:
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # deterministic: seed kept for the component API
        self._tracks: dict[int, Track] = {}
        self._refs: dict[int, int] = {}
        self._memo: dict[tuple, tuple[int, Estimate | None]] = {}
        self._t: float | None = None
        self._ids = itertools.count(1)
        #: Track steps computed and steps served from another TCU's computation.
        self.computed = 0
        self.shared = 0

    def track(self, key: int) -> Track:
        return self._tracks[key]

    def release(self, key: int | None) -> None:
        """A TCU no longer holds ``key`` (its track was dropped or forgotten)."""
        if key is None:
            return
        n = self._refs.get(key, 0) - 1
        if n <= 0:
            self._refs.pop(key, None)
            self._tracks.pop(key, None)
        else:
            self._refs[key] = n

    def step(self, key: int | None, t_s: float, measurements: list[Measurement], h_p: int,
             make: Callable[[], Track], make_key: tuple = ()) -> tuple[int, Estimate | None]:
        """Advance the track held as ``key`` (None: a new one from ``make()``) to ``t_s``.

        Returns the new key and the estimate (what :meth:`Track.step` returns). ``make_key``
        identifies what ``make`` builds (model and options), so that only equal new tracks
        are shared.
        """
        if t_s != self._t:
            self._memo.clear()
            self._t = t_s
        # map(id, ...): a group's TCUs present each obstacle's measurements, a dozen or more, on every
        # sample, and a generator costs a call per measurement
        sig = (key, make_key if key is None else (), t_s, h_p, tuple(map(id, measurements)))
        hit = self._memo.get(sig)
        if hit is not None:  # the common case by far: all but the first TCU of a group
            self._refs[hit[0]] += 1
            self.release(key)
            self.shared += 1
            return hit
        if key is None:
            tr = make()
        else:
            tr = self._tracks[key]
            if self._refs[key] > 1:  # others hold it still: step a copy (sharing its arrays, Track.fork)
                tr = tr.fork()
            self.release(key)
        est = tr.step(t_s, measurements, h_p)  # Track.step copies the list it is given
        self.computed += 1
        new = next(self._ids)
        self._tracks[new] = tr
        self._refs[new] = 1
        self._memo[sig] = (new, est)
        return new, est
