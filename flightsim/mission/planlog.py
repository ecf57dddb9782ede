"""The plan log (issue 11): every UAV's own predicted path (eq. 24) against where JSBSim took it.

Each TCU sample ``t`` a UAV's plan predicts its position at ``t + tau ts``, tau = 1..h_p
(``PlanRecord.uav_m``: the internal model on the planned setpoints plus the predicted
disturbance). Two predictions are compared with the JSBSim position reached:

* **as planned**: the eq. 24 prediction as solved (re-planning changes the setpoints later,
  so this error mixes model mismatch and the plan's own changes);
* **replay**: the internal model and disturbance estimate of sample ``t`` driven by the
  setpoints actually applied since (``PlanRecord.replay``): model mismatch alone.

A row of ``plans.csv`` (one per UAV, sample and tau) is written once its position has been
reached, so the file is complete row by row as the run goes; rows whose time the run did not
reach are written at the end with the reached columns empty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsim.mission.runfolder import csv_cells

PLAN_COLUMNS = ("uav_id", "t_s", "tau", "x_m", "y_m", "z_m", "dist_x_m", "dist_y_m", "dist_z_m", "r_speed_mps",
                "r_heading_deg", "r_z_m", "replay_x_m", "replay_y_m", "replay_z_m", "reached_x_m", "reached_y_m",
                "reached_z_m")


def _wrap_deg(a_rad: float) -> float:
    d = math.degrees(math.atan2(math.sin(a_rad), math.cos(a_rad)))
    return 180.0 if d == -180.0 else d


def _triple(v: list[float]) -> str:
    """Three cells of ``plans.csv``: each value to the millimetre, empty where it is not finite."""
    a, b, c = v
    # "%" rather than f-strings (UP031): the same text, and for three values in one call about half
    # the cost of three format specifiers (these rows are most of the plan log's time).
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
        return "%.3f,%.3f,%.3f" % (a, b, c)  # noqa: UP031
    return ",".join(f"{x:.3f}" if math.isfinite(x) else "" for x in v)


def _key(t_s: float) -> int:
    """A sample time as an integer key (milliseconds): times are sums of ``ts`` and must match exactly."""
    return round(t_s * 1000.0)


@dataclass
class _Pending:
    t_s: float
    pred_m: np.ndarray  # (h_p, 3)
    dist_m: np.ndarray  # (h_p, 3)
    setp: np.ndarray  # (h_p, 3)
    replay_m: np.ndarray  # (h_p, 3), NaN until known
    reached_m: np.ndarray = field(default=None)  # (h_p, 3), NaN until reached


class PlanLog:
    """Plans waiting for their positions, the ``plans.csv`` rows and the error statistics.

    Parameters
    ----------
    out : text stream or None
        ``plans.csv``, its header written (:meth:`RunFolder.text
        <flightsim.mission.runfolder.RunFolder.text>`): the rows are formatted here as the CSV
        writer would write them, one write per sample. None: statistics only.
    ts_s : float
        TCU period [s].
    """

    def __init__(self, out, ts_s: float) -> None:
        self._out = out
        #: Per UAV, its id cell of plans.csv with its comma (see _rows).
        self._uid_cells: dict[str, str] = {}
        self.ts_s = ts_s
        self._pending: dict[str, dict[int, _Pending]] = {}
        #: Per UAV, per tau: lists of 3-D errors [m] (as planned, replay).
        self._err: dict[str, dict[str, list[list[float]]]] = {}

    def add(self, uav_id: str, t_s: float, rec) -> None:
        """This sample's plan of one UAV, and the replay points it completed."""
        h = rec.uav_m.shape[0]
        pend = self._pending.setdefault(uav_id, {})
        if uav_id not in self._err:
            self._err[uav_id] = {"as_planned": [[] for _ in range(h)], "replay": [[] for _ in range(h)]}
        dist = getattr(rec, "disturbance_m", None)
        setp = getattr(rec, "setpoints_plan", None)
        pend[_key(t_s)] = _Pending(t_s, np.array(rec.uav_m, dtype=float),
                                   np.full((h, 3), np.nan) if dist is None else np.array(dist, dtype=float),
                                   np.full((h, 3), np.nan) if setp is None else np.array(setp, dtype=float),
                                   np.full((h, 3), np.nan), np.full((h, 3), np.nan))
        for rp in getattr(rec, "replay", ()):
            p = pend.get(_key(rp.t_made_s))
            if p is not None and 1 <= rp.tau <= h:
                p.replay_m[rp.tau - 1] = rp.position_m

    def reached(self, t_s: float, positions: dict[str, np.ndarray]) -> None:
        """The JSBSim positions at the sample ``t_s``: they complete the rows predicted for it."""
        ts, isfinite, sqrt = self.ts_s, math.isfinite, math.sqrt
        for uid, pend in self._pending.items():
            pos = positions.get(uid)
            if pos is None:
                continue
            e = self._err[uid]
            planned, replayed = e["as_planned"], e["replay"]
            for p in pend.values():
                tau = round((t_s - p.t_s) / ts)
                if 1 <= tau <= p.pred_m.shape[0] and abs(p.t_s + tau * ts - t_s) < 1e-6:
                    i = tau - 1
                    p.reached_m[i] = pos
                    d = p.pred_m[i] - pos
                    # float(np.linalg.norm(d)) to the last bit (its sqrt(d.dot(d))), without its overhead
                    planned[i].append(sqrt(d.dot(d)))
                    replay = p.replay_m[i]
                    a, b, c = replay.tolist()
                    if isfinite(a) and isfinite(b) and isfinite(c):
                        d = replay - pos
                        replayed[i].append(sqrt(d.dot(d)))
        self._flush(t_s)

    def _flush(self, t_s: float | None) -> None:
        """Write every plan whose last position is reached (all of them when ``t_s`` is None)."""
        lines = []
        for uid, pend in self._pending.items():
            done = [k for k, p in pend.items() if t_s is None or p.t_s + p.pred_m.shape[0] * self.ts_s <= t_s + 1e-6]
            for k in sorted(done):
                p = pend.pop(k)
                if self._out is not None:
                    cell = self._uid_cells.get(uid)
                    if cell is None:
                        cell = self._uid_cells[uid] = csv_cells(uid)
                    self._rows(cell, p, lines)
        if lines:
            self._out.write("".join(lines))

    def close(self) -> None:
        """The run ended: write the plans still waiting (their unreached positions empty)."""
        self._flush(None)

    @staticmethod
    def _rows(uid_cell: str, p: _Pending, lines: list[str]) -> None:
        """Append the plan's rows to ``lines``: ``\\n``-terminated, as the CSV writer writes them (the
        numbers need no quoting; ``uid_cell`` is the id's cell and its comma, :func:`csv_cells`)."""
        t = f"{p.t_s:.3f}"
        # Python floats (tolist) format as numpy's do, at a fraction of the cost per value.
        for i, (pred, dist, s, rep, rch) in enumerate(zip(p.pred_m.tolist(), p.dist_m.tolist(), p.setp.tolist(),
                                                         p.replay_m.tolist(), p.reached_m.tolist())):
            s = [s[0], _wrap_deg(s[1]) if math.isfinite(s[1]) else s[1], s[2]]
            lines.append(f"{uid_cell}{t},{i + 1},{_triple(pred)},{_triple(dist)},{_triple(s)},{_triple(rep)},"
                         f"{_triple(rch)}\n")

    def errors(self) -> dict:
        """``summary.json`` ``plan_error_m``: per UAV and kind, ``rms``/``p95``/``max`` lists indexed by tau - 1."""
        out = {}
        for uid, kinds in sorted(self._err.items()):
            out[uid] = {}
            for kind, per_tau in kinds.items():
                stats = {"rms": [], "p95": [], "max": [], "n": []}
                for errs in per_tau:
                    a = np.asarray(errs)
                    ok = a.size > 0
                    stats["rms"].append(round(float(np.sqrt(np.mean(a * a))), 3) if ok else None)
                    stats["p95"].append(round(float(np.percentile(a, 95)), 3) if ok else None)
                    stats["max"].append(round(float(a.max()), 3) if ok else None)
                    stats["n"].append(int(a.size))
                out[uid][kind] = stats
        return out
