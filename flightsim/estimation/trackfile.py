"""Recorded tracks in, estimates and predictions out (``flightsim track``).

Input CSV: ``t_s, x_m, y_m, z_m`` and optionally ``sigma_x_m, sigma_y_m, sigma_z_m``
(per-row standard deviations; otherwise the class's ``measurement_m``), and optionally
``heading_deg, sigma_heading_deg`` (a reported course over ground; its residual wraps). Times are
TCU samples (``t_0 + k ts``); a sample may be missing (a prediction step), and
several rows with the same ``t_s`` are several measurements of that sample, fused.

Output CSV, one row per sample and prediction step ``tau = 0..H``: the estimate of
the position at ``t_s + tau ts`` from the measurements up to and including ``t_s``
(``tau = 0`` is ``x(k|k)``, ``tau = 1`` the paper's ``x(k+1|k)``), its standard
deviations, and the estimated setpoints and outputs. ``nis`` is the normalized
innovation squared of the sample's measurement (the largest, if several);
``rejected`` counts the measurements gated out at that sample. The first sample of a
track only starts it (no row); a track not updated for ``max_gap_s`` is dropped and a
new one started from the next measurements.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from flightsim.errors import InputError
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.track import Estimate, Track
from flightsim.io.csvdata import finite_columns, read_csv

MEAS_COLUMNS = ("t_s", "x_m", "y_m", "z_m")
SIGMA_COLUMNS = ("sigma_x_m", "sigma_y_m", "sigma_z_m")
HEADING_COLUMNS = ("heading_deg", "sigma_heading_deg")
PRED_COLUMNS = ("t_s", "tau", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m", "r_speed_mps",
                "r_heading_deg", "r_z_m", "speed_mps", "heading_deg", "nis", "rejected")


def read_measurements(path: str | Path, ts_s: float, default_sigma_m: float) -> list[list[Measurement]]:
    """Measurements grouped per TCU sample, ``[]`` for a missing sample.

    Raises
    ------
    InputError
        Missing file or column, a non-finite value or non-positive sigma, time going
        backwards, or a time off the ``ts_s`` grid of the first row.
    """
    src = str(path)
    d = read_csv(path, MEAS_COLUMNS, "a track CSV")
    has_sigma = [c in d.columns for c in SIGMA_COLUMNS]
    if any(has_sigma) and not all(has_sigma):
        missing = SIGMA_COLUMNS[has_sigma.index(False)]
        raise InputError(src, missing, "give all three sigma columns or none")
    has_heading = [c in d.columns for c in HEADING_COLUMNS]
    if any(has_heading) and not all(has_heading):
        raise InputError(src, HEADING_COLUMNS[has_heading.index(False)], "give heading_deg with sigma_heading_deg")
    cols = MEAS_COLUMNS + (SIGMA_COLUMNS if all(has_sigma) else ()) + (HEADING_COLUMNS if all(has_heading) else ())
    v = finite_columns(d, cols, src)
    if all(has_heading) and np.any(v["sigma_heading_deg"] <= 0):
        raise InputError(src, "sigma_heading_deg", "must be > 0")
    for c in SIGMA_COLUMNS if all(has_sigma) else ():
        if np.any(v[c] <= 0):
            raise InputError(src, c, f"must be > 0 (data row {int(np.flatnonzero(v[c] <= 0)[0]) + 1})")
    t = v["t_s"]
    if t.size == 0:
        raise InputError(src, None, "no rows")
    if np.any(np.diff(t) < 0):
        i = int(np.flatnonzero(np.diff(t) < 0)[0])
        raise InputError(src, "t_s", f"time goes backwards at data row {i + 2} ({t[i]:g} s then {t[i + 1]:g} s)")
    k = (t - t[0]) / ts_s
    off = np.abs(k - np.round(k)) > 1e-6
    if np.any(off):
        i = int(np.flatnonzero(off)[0])
        raise InputError(src, "t_s", f"{t[i]:g} s (data row {i + 1}) is not on the {ts_s:g} s TCU grid from "
                         f"{t[0]:g} s")
    k = np.round(k).astype(int)
    samples: list[list[Measurement]] = [[] for _ in range(int(k[-1]) + 1)]
    for i in range(t.size):
        sig = ([v[c][i] for c in SIGMA_COLUMNS] if all(has_sigma) else [default_sigma_m] * 3)
        heading = ({"heading_rad": math.radians(v["heading_deg"][i]),
                    "heading_sigma_rad": math.radians(v["sigma_heading_deg"][i])} if all(has_heading) else {})
        samples[k[i]].append(Measurement(float(t[0] + k[i] * ts_s), np.array([v["x_m"][i], v["y_m"][i], v["z_m"][i]]),
                                         np.diag(np.square(sig)), f"{src}:{i + 1}", **heading))
    return samples


def _wrap_deg(a_rad: float) -> float:
    d = math.degrees(math.atan2(math.sin(a_rad), math.cos(a_rad)))
    return 180.0 if d == -180.0 else d


def estimate_rows(track: Track, est: Estimate) -> list[list[str]]:
    """The output rows of one sample (``tau = 0..h_p``)."""
    m = track.motion
    nis = [v for v in est.report.nis if math.isfinite(v)]
    nis_s = f"{max(nis):.6g}" if nis else ""
    rej = str(sum(est.report.rejected))
    states = [(est.x_filt, m.S @ est.P_filt @ m.S.T)]
    states += list(zip(est.prediction.states, est.prediction.cov_m2))
    rows = []
    for tau, (x, cov) in enumerate(states):
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        pos = m.S @ x
        vals = [f"{est.t_s:.6f}", str(tau), *(f"{p:.6f}" for p in pos), *(f"{s:.6f}" for s in sd),
                f"{x[m.i_r][0]:.6f}", f"{_wrap_deg(x[m.i_r][1]):.6f}", f"{x[m.i_r][2]:.6f}",
                f"{x[m.i_s]:.6f}", f"{_wrap_deg(x[m.i_theta]):.6f}", nis_s, rej]
        rows.append(vals)
    return rows


def run_track(samples: list[list[Measurement]], track: Track, horizon: int, out_csv: str | Path) -> dict:
    """Run ``track`` over the samples and write :data:`PRED_COLUMNS`; returns counts.

    A track dropped after a gap longer than ``max_gap_s`` is restarted from the next
    measurements (a new track: two samples to initialize).
    """
    t0 = samples[0][0].t_s
    ts = track.motion.ts_s
    n_rows = n_rej = n_meas = 0
    started = 1
    with open(out_csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(PRED_COLUMNS)
        for k, ms in enumerate(samples):
            n_meas += len(ms)
            if track.dropped and ms:
                track = Track(track.motion, track.object_id)
                started += 1
            est = track.step(t0 + k * ts, ms, h_p=horizon)
            if est is not None:
                n_rej += sum(est.report.rejected)
                for r in estimate_rows(track, est):
                    w.writerow(r)
                    n_rows += 1
    return {"rows": n_rows, "measurements": n_meas, "rejected": n_rej, "tracks": started, "samples": len(samples)}
