"""Step-test records, sampled as the trajectory control unit sees them.

A step-test CSV (the ``flightsim steptest`` format, whatever produced it) is read,
checked, and sampled at the TCU period ``ts_s``:

* outputs ``[s, theta, z]`` are taken as instantaneous samples at ``t_k = t_0 + k ts``,
  not averages: the TCU gets a snapshot of the object's position each period, and
  the EKF's measurement equation (paper eq. 15) is a snapshot;
* setpoints are the values in force from ``t_k`` on, held over the period (the TCU
  changes its setpoints only at sample instants, a zero-order hold);
* the grid phase ``t_0`` is put on the first setpoint change, so that a plan whose
  steps are on a ``ts`` grid is sampled exactly; a change off that grid is counted
  and reported, because it acts as a fractional delay no discrete model can hold.

Heading is unwrapped (continuous through +-180 deg), and the heading setpoint is put
on the branch within 180 deg of the current heading, as the autopilot does when it
takes the short way round.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsim.errors import InputError
from flightsim.io.csvdata import finite_columns, read_csv
from flightsim.io.fields import read_bytes

#: Input and output columns of a step-test CSV, per channel (speed, heading, altitude).
INPUT_COLUMNS = ("r_speed_mps", "r_heading_deg", "r_z_m")
OUTPUT_COLUMNS = ("speed_xy_mps", "heading_deg", "z_m")
#: Names used for the channels inside the model (SI units, radians).
INPUT_NAMES = ("r_speed_mps", "r_heading_rad", "r_z_m")
OUTPUT_NAMES = ("speed_mps", "heading_rad", "z_m")
CHANNELS = ("speed", "heading", "altitude")


@dataclass(frozen=True, slots=True)
class Record:
    """One step test sampled at ``ts_s``.

    Attributes
    ----------
    source : str
        File the record came from.
    sha256 : str
        Hash of that file's bytes (provenance).
    ts_s : float
        Sample period [s].
    t_s : ndarray, shape (N,)
        Sample instants [s].
    u : ndarray, shape (N, 3)
        Setpoints held from each instant: speed [m/s], heading [rad, unwrapped], z [m].
    y : ndarray, shape (N, 3)
        Outputs at each instant: horizontal speed [m/s], course [rad, unwrapped], z [m].
    off_grid_changes : int
        Setpoint changes that fall between TCU samples.
    """

    source: str
    sha256: str
    ts_s: float
    t_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    off_grid_changes: int

    @property
    def n(self) -> int:
        return len(self.t_s)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def read_steptest_csv(path: str | Path, ts_s: float) -> Record:
    """Read a step-test CSV and sample it at ``ts_s``.

    Raises
    ------
    InputError
        Missing file or column, non-numeric or non-finite values, time not strictly
        increasing, a sample period the CSV cannot supply, or fewer than two samples.
    """
    src = str(path)
    need = ("t_s",) + INPUT_COLUMNS + OUTPUT_COLUMNS
    raw = read_bytes(path)  # read once: the hash is of the bytes that were parsed
    d = read_csv(path, need, "a step-test CSV", raw=raw)
    cols = finite_columns(d, need, src)
    t = cols["t_s"]
    if t.size < 2:
        raise InputError(src, None, "fewer than two rows")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        i = int(np.flatnonzero(dt <= 0.0)[0])
        raise InputError(src, "t_s", f"time is not strictly increasing at data row {i + 2} "
                         f"({t[i]:g} s then {t[i + 1]:g} s)")
    if not ts_s > 0.0 or not math.isfinite(ts_s):
        raise InputError(src, "ts_s", f"sample period must be > 0, got {ts_s}")
    spacing = float(np.median(dt))
    if ts_s < spacing * (1.0 - 1e-6):
        raise InputError(src, "t_s", f"rows are {spacing:g} s apart; cannot sample at ts_s = {ts_s:g} s")

    # Unwrap the logged course, then put the heading setpoint within 180 deg of it.
    y_head = np.unwrap(np.radians(cols["heading_deg"]))
    r_head = y_head + _wrap(np.radians(cols["r_heading_deg"]) - y_head)
    u_all = np.column_stack([cols["r_speed_mps"], r_head, cols["r_z_m"]])
    y_all = np.column_stack([cols["speed_xy_mps"], y_head, cols["z_m"]])

    # A change is where any setpoint moves by more than round-off of the CSV text;
    # heading is compared wrapped, so that the branch choice above is not a change.
    du = np.abs(np.diff(u_all, axis=0))
    du[:, 1] = np.abs(_wrap(np.diff(np.radians(cols["r_heading_deg"]))))
    change_rows = np.flatnonzero(np.any(du > 1e-5, axis=1)) + 1
    t0 = t[0] if change_rows.size == 0 else t[0] + math.fmod(t[change_rows[0]] - t[0], ts_s)
    # Every sample instant needs a logged row near it (ts_s >= the row spacing), so a span of more
    # samples than rows is a gap; checked before the grid is built (found by the fuzzing: a first row
    # at t = -8.6e9 s asked numpy for a 32 GB grid).
    n_grid = (t[-1] - t0) / ts_s
    if not n_grid <= 2 * t.size + 2:
        raise InputError(src, "t_s", f"the log spans {t[-1] - t[0]:g} s but has only {t.size} rows (a gap in the log)")
    grid = np.arange(t0, t[-1] + 1e-9 * ts_s, ts_s)
    # Nearest logged row at each instant: a snapshot, not an interpolation across a step.
    idx = np.clip(np.searchsorted(t, grid - 0.5 * spacing), 0, len(t) - 1)
    off = np.abs(t[idx] - grid) > 0.5 * spacing + 1e-9
    if np.any(off):
        k = int(np.flatnonzero(off)[0])
        raise InputError(src, "t_s", f"no row near t = {grid[k]:g} s (a gap in the log)")
    phase = np.fmod(t[change_rows] - t0, ts_s) if change_rows.size else np.zeros(0)
    off_grid = int(np.sum(np.minimum(phase, ts_s - phase) > 0.5 * spacing + 1e-9))
    if grid.size < 2:
        raise InputError(src, "t_s", f"the log spans less than one sample period ({ts_s:g} s)")
    # The row logged at t_k carries the setpoint applied at t_k, i.e. the one held over [t_k, t_k + ts).
    return Record(src, hashlib.sha256(raw).hexdigest(), float(ts_s), grid, u_all[idx].copy(), y_all[idx].copy(),
                  off_grid)


def records_from(paths: list[str | Path], ts_s: float) -> list[Record]:
    """Read several step-test CSVs (see :func:`read_steptest_csv`)."""
    return [read_steptest_csv(p, ts_s) for p in paths]
