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


#: A triple not known (yet): NaN cells, written empty. Shared, never changed (rows are replaced).
_NAN3 = [math.nan] * 3
#: The cells of a triple not known.
_EMPTY3 = ",,"
#: One row of plans.csv whose first 12 numbers are all finite, in one "%" (UP031): the text of
#: :func:`_triple`'s first four calls at a fraction of the cost; the reached cells, the same in
#: every plan reaching that sample, come formatted (once per sample).
_ROW = "%s%d," + ",".join(["%.3f"] * 12) + ",%s\n"


def _rows_of(a, h: int) -> list[list[float]]:
    """``a`` (h, 3) as rows of Python floats (the float64 values: they format as numpy's do), NaN
    rows for None."""
    if a is None:
        return [_NAN3] * h
    return np.asarray(a, dtype=float).reshape(h, 3).tolist()


_F64 = np.dtype(np.float64)


def _floats3(v) -> list[float]:
    """A position (3,) as Python floats (the float64 values)."""
    if type(v) is np.ndarray and v.dtype == _F64 and v.ndim == 1:
        return v.tolist()
    return np.asarray(v, dtype=float).reshape(3).tolist()


class _Pending:
    """One sample's plan waiting for its positions: rows of Python floats per tau (NaN rows where
    a triple is not known), so that the checks and rows run on floats, not on 3-element arrays."""

    __slots__ = ("dist_m", "h", "pred_m", "reached_txt", "replay_m", "setp", "t_s")

    def __init__(self, t_s: float, pred_m: list, dist_m: list, setp: list) -> None:
        self.t_s = t_s
        self.h = len(pred_m)
        self.pred_m = pred_m  # h rows [x, y, z]
        self.dist_m = dist_m  # h rows
        self.setp = setp  # h rows
        self.replay_m = [_NAN3] * self.h  # NaN until known
        self.reached_txt = [_EMPTY3] * self.h  # the reached position's cells (_triple), empty until reached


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
        pred = np.asarray(rec.uav_m, dtype=float)
        h = pred.shape[0]
        pend = self._pending.setdefault(uav_id, {})
        if uav_id not in self._err:
            self._err[uav_id] = {"as_planned": [[] for _ in range(h)], "replay": [[] for _ in range(h)]}
        pend[_key(t_s)] = _Pending(t_s, pred.tolist(), _rows_of(getattr(rec, "disturbance_m", None), h),
                                   _rows_of(getattr(rec, "setpoints_plan", None), h))
        for rp in getattr(rec, "replay", ()):
            p = pend.get(_key(rp.t_made_s))
            if p is not None and 1 <= rp.tau <= h:
                p.replay_m[rp.tau - 1] = _floats3(rp.position_m)

    def reached(self, t_s: float, positions: dict[str, np.ndarray]) -> None:
        """The JSBSim positions at the sample ``t_s``: they complete the rows predicted for it."""
        ts, isfinite, sqrt = self.ts_s, math.isfinite, math.sqrt
        for uid, pend in self._pending.items():
            pos = positions.get(uid)
            if pos is None:
                continue
            pos = _floats3(pos)
            x, y, z = pos
            txt = _triple(pos)  # the cells of every row reaching this sample
            e = self._err[uid]
            planned, replayed = e["as_planned"], e["replay"]
            for p in pend.values():
                tau = round((t_s - p.t_s) / ts)
                if 1 <= tau <= p.h and abs(p.t_s + tau * ts - t_s) < 1e-6:
                    i = tau - 1
                    p.reached_txt[i] = txt
                    # float(np.linalg.norm(d)) to the last bit: its sqrt(d.dot(d)), and a 3-element dot
                    # is the sum in index order (test_mission_fast_logs pins it)
                    a, b, c = p.pred_m[i]
                    a, b, c = a - x, b - y, c - z
                    planned[i].append(sqrt(a * a + b * b + c * c))
                    a, b, c = p.replay_m[i]
                    if isfinite(a) and isfinite(b) and isfinite(c):
                        a, b, c = a - x, b - y, c - z
                        replayed[i].append(sqrt(a * a + b * b + c * c))
        self._flush(t_s)

    def _flush(self, t_s: float | None) -> None:
        """Write every plan whose last position is reached (all of them when ``t_s`` is None)."""
        lines = []
        for uid, pend in self._pending.items():
            done = [k for k, p in pend.items() if t_s is None or p.t_s + p.h * self.ts_s <= t_s + 1e-6]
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
        head = f"{uid_cell}{p.t_s:.3f},"
        isfinite = math.isfinite
        for i, (pred, dist, s, rep, rch) in enumerate(zip(p.pred_m, p.dist_m, p.setp, p.replay_m, p.reached_txt), 1):
            hd = s[1]
            if isfinite(hd):
                hd = _wrap_deg(hd)
            v = (*pred, *dist, s[0], hd, s[2], *rep)
            # all 12 finite (a NaN or an infinity makes the sum so; an overflow only takes the slow path)
            if isfinite(sum(v)):
                lines.append(_ROW % (head, i, *v, rch))
            else:
                lines.append(f"{head}{i},{_triple(pred)},{_triple(dist)},{_triple([s[0], hd, s[2]])},"
                             f"{_triple(rep)},{rch}\n")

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
