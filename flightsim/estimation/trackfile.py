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
``rejected`` counts the measurements gated out at that sample; ``p_mode_<name>``
(:data:`MODE_COLUMNS`) are the IMM's mode probabilities at the sample, empty for a
single-model estimator. The first sample of a
track only starts it (no row); a track not updated for ``max_gap_s`` is dropped and a
new one started from the next measurements.

Several objects: a file with an ``object_id`` column (the run's own ``measurements.csv``, which
also has ``uav_id``: the rows of several UAVs at one sample are several measurements of it) holds
one track per object, each tracked separately (:func:`read_object_measurements`,
:func:`run_tracks`, or :func:`track_file` for the whole command); its output has ``object_id`` as
its first column. :func:`read_measurements` is the single-object reader and refuses such a file
rather than merging its objects into one track.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from flightsim.errors import InputError
from flightsim.estimation.ekf import Measurement
from flightsim.estimation.imm import MODE_NAMES
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.estimation.track import Estimate, Track
from flightsim.identification.model import ObjectModel
from flightsim.io.csvdata import finite_columns, read_csv
from flightsim.io.fields import refuse_overwrite

MEAS_COLUMNS = ("t_s", "x_m", "y_m", "z_m")
SIGMA_COLUMNS = ("sigma_x_m", "sigma_y_m", "sigma_z_m")
HEADING_COLUMNS = ("heading_deg", "sigma_heading_deg")
OBJECT_COLUMN = "object_id"
#: Longest span of a track file [TCU samples]: about 4.6 days at the paper's ts = 2 s, far beyond any
#: mission (at most a day, ``duration_s``), and a bound on the memory of the per-sample lists (a time of
#: 1e12 s on the last row would otherwise ask for half a trillion of them).
MAX_SAMPLES = 200_000
#: Longest prediction horizon ``--horizon`` [samples]: the planner's own bound on ``h_p`` (60, two
#: minutes at ts = 2 s); beyond it the predicted covariance is wider than any sensor range, and each
#: sample writes ``H + 1`` rows (100,000 wrote 664 MB before it was stopped).
MAX_HORIZON = 60
#: One column per IMM mode name (:data:`flightsim.estimation.imm.MODE_NAMES`): ``P(mode at k | Z^k)`` of
#: the sample's estimate, the same on each of its rows ``tau = 0..h_p``; empty for a single-model
#: estimator ("detector", "ekf") or a mode the track's IMM does not have.
MODE_COLUMNS = tuple(f"p_mode_{name}" for name in MODE_NAMES)
PRED_COLUMNS = ("t_s", "tau", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m", "r_speed_mps",
                "r_heading_deg", "r_z_m", "speed_mps", "heading_deg", "nis", "rejected") + MODE_COLUMNS


def check_horizon(horizon: int, source: str = "flightsim track", field: str = "--horizon") -> int:
    """``horizon`` if it is an integer in ``[1, MAX_HORIZON]``; else :class:`InputError`."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)):
        raise InputError(source, field, f"expected an integer, got {horizon!r}")
    if not 1 <= horizon <= MAX_HORIZON:
        raise InputError(source, field, f"must be within [1, {MAX_HORIZON}] samples, got {horizon}")
    return int(horizon)


def _check_period(ts_s: float, default_sigma_m: float, src: str) -> None:
    if not (isinstance(ts_s, (int, float)) and math.isfinite(ts_s) and ts_s > 0.0):
        raise InputError(src, "ts_s", f"the TCU period must be finite and > 0, got {ts_s!r}")
    if not (isinstance(default_sigma_m, (int, float)) and math.isfinite(default_sigma_m) and default_sigma_m > 0.0):
        raise InputError(src, "sigma_m", f"the default measurement sigma must be finite and > 0, got "
                         f"{default_sigma_m!r}")


def _object_ids(d, src: str) -> np.ndarray | None:
    if OBJECT_COLUMN not in d.columns:
        return None
    col = d[OBJECT_COLUMN]
    ids = col.astype(str).str.strip().to_numpy(dtype=object)
    bad = np.flatnonzero(col.isna().to_numpy() | (ids == ""))
    if bad.size:
        raise InputError(src, OBJECT_COLUMN, f"empty object id on data row {bad[0] + 1}")
    return ids


def _read(path: str | Path, ts_s: float, default_sigma_m: float
          ) -> tuple[np.ndarray | None, np.ndarray, list[Measurement]]:
    """Object ids (None without the column), TCU sample indices from the file's first row, measurements."""
    src = str(path)
    _check_period(ts_s, default_sigma_m, src)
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
    ids = _object_ids(d, src)
    t = v["t_s"]
    if t.size == 0:
        raise InputError(src, None, "no rows")
    if np.any(np.diff(t) < 0):
        i = int(np.flatnonzero(np.diff(t) < 0)[0])
        raise InputError(src, "t_s", f"time goes backwards at data row {i + 2} ({t[i]:g} s then {t[i + 1]:g} s)")
    span = (float(t[-1]) - float(t[0])) / ts_s
    if not span <= MAX_SAMPLES:  # also catches an overflow to inf
        raise InputError(src, "t_s", f"spans {t[-1] - t[0]:g} s, more than {MAX_SAMPLES} samples of {ts_s:g} s")
    k = (t - t[0]) / ts_s
    off = np.abs(k - np.round(k)) > 1e-6
    if np.any(off):
        i = int(np.flatnonzero(off)[0])
        raise InputError(src, "t_s", f"{t[i]:g} s (data row {i + 1}) is not on the {ts_s:g} s TCU grid from "
                         f"{t[0]:g} s")
    k = np.round(k).astype(int)
    meas = []
    for i in range(t.size):
        sig = ([v[c][i] for c in SIGMA_COLUMNS] if all(has_sigma) else [default_sigma_m] * 3)
        heading = ({"heading_rad": math.radians(v["heading_deg"][i]),
                    "heading_sigma_rad": math.radians(v["sigma_heading_deg"][i])} if all(has_heading) else {})
        meas.append(Measurement(float(t[0] + k[i] * ts_s), np.array([v["x_m"][i], v["y_m"][i], v["z_m"][i]]),
                                np.diag(np.square(sig)), f"{src}:{i + 1}", **heading))
    return ids, k, meas


def _samples(k: np.ndarray, meas: list[Measurement]) -> list[list[Measurement]]:
    """Measurements per TCU sample from the first one's (``k`` sorted), ``[]`` for a missing sample."""
    k0 = int(k[0])
    samples: list[list[Measurement]] = [[] for _ in range(int(k[-1]) - k0 + 1)]
    for ki, m in zip(k, meas):
        samples[int(ki) - k0].append(m)
    return samples


def read_measurements(path: str | Path, ts_s: float, default_sigma_m: float) -> list[list[Measurement]]:
    """Measurements of one object grouped per TCU sample, ``[]`` for a missing sample.

    Raises
    ------
    InputError
        Missing file or column, a non-finite value or non-positive sigma, time going
        backwards, a time off the ``ts_s`` grid of the first row, a span of more than
        :data:`MAX_SAMPLES`, or several objects in the file (see :func:`read_object_measurements`).
    """
    ids, k, meas = _read(path, ts_s, default_sigma_m)
    if ids is not None and len(set(ids)) > 1:
        names = sorted(set(ids))
        raise InputError(str(path), OBJECT_COLUMN, f"{len(names)} objects ({', '.join(names[:5])}"
                         f"{', ...' if len(names) > 5 else ''}): track each separately (read_object_measurements, "
                         "or pick one)")
    return _samples(k, meas)


def read_object_measurements(path: str | Path, ts_s: float, default_sigma_m: float,
                             object_id: str | None = None) -> dict[str, list[list[Measurement]]]:
    """Per object, its measurements grouped per TCU sample from its own first one.

    Parameters
    ----------
    path : path
        A track CSV; with an ``object_id`` column, one track per object (a ``uav_id`` column, as
        in a run's ``measurements.csv``, is ignored: the rows of several UAVs at one sample are
        several measurements of it, fused).
    ts_s : float
        TCU period [s]; every time is on its grid from the file's first row.
    default_sigma_m : float
        Measurement standard deviation [m] for a file without sigma columns.
    object_id : str, optional
        Keep only this object (an error if the file has none of that id).

    Returns
    -------
    dict
        ``{object_id: samples}`` in order of first appearance; ``{"": samples}`` for a file
        without an ``object_id`` column.
    """
    ids, k, meas = _read(path, ts_s, default_sigma_m)
    if ids is None:
        if object_id is not None:
            raise InputError(str(path), OBJECT_COLUMN, f"no such column, so no object {object_id!r} to pick")
        return {"": _samples(k, meas)}
    order = list(dict.fromkeys(ids))
    if object_id is not None:
        if object_id not in order:
            raise InputError(str(path), OBJECT_COLUMN, f"no object {object_id!r} (the file has "
                             f"{', '.join(order[:10])}{', ...' if len(order) > 10 else ''})")
        order = [object_id]
    out = {}
    for oid in order:
        rows = np.flatnonzero(ids == oid)
        out[oid] = _samples(k[rows], [meas[i] for i in rows])
    return out


def _wrap_deg(a_rad: float) -> float:
    d = math.degrees(math.atan2(math.sin(a_rad), math.cos(a_rad)))
    return 180.0 if d == -180.0 else d


def estimate_rows(track: Track, est: Estimate) -> list[list[str]]:
    """The output rows of one sample (``tau = 0..h_p``): the cells of :func:`estimate_lines`."""
    return [line[:-1].split(",") for line in estimate_lines(track, est)]


def estimate_lines(track: Track, est: Estimate) -> list[str]:
    """The output rows of one sample (``tau = 0..h_p``) as ``\\n``-terminated CSV lines.

    What the CSV writer writes from :func:`estimate_rows` (no cell is quoted: numbers and empty
    cells only), so a caller may write them as they are, after cells of its own.
    """
    m = track.motion
    nis = [v for v in est.report.nis if math.isfinite(v)]
    nis_s = f"{max(nis):.6g}" if nis else ""
    rej = str(sum(est.report.rejected))
    probs = dict(zip(est.mode_names, est.mode_probabilities)) if len(est.mode_names) > 1 else {}
    # the cells every row of the sample ends with, joined once
    tail = ",".join([nis_s, rej, *(f"{probs[n]:.6f}" if n in probs else "" for n in MODE_NAMES)])
    # Every sample tau = 0..h_p at once: S selects state components (one 1 per row), so S @ x is
    # exactly x's entries whatever the order of the products, and the rows read Python floats
    # (tolist), which format as numpy's do at a fraction of the cost.
    X = np.vstack([est.x_filt[None, :], est.prediction.states])
    cov = np.concatenate([(m.S @ est.P_filt @ m.S.T)[None], est.prediction.cov_m2])
    pos = (X @ m.S.T).tolist()
    sd = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0)).tolist()
    r0 = m.i_r.start
    rest = X[:, [r0, r0 + 1, r0 + 2, m.i_s, m.i_theta]].tolist()
    t = f"{est.t_s:.6f}"
    # One "%" per row (UP031): the text of one f"{v:.6f}" per cell at about two thirds of the cost.
    return ["%s,%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%s\n"  # noqa: UP031
            % (t, tau, p[0], p[1], p[2], s[0], s[1], s[2], rs, _wrap_deg(rth), rz, sp, _wrap_deg(th), tail)
            for tau, (p, s, (rs, rth, rz, sp, th)) in enumerate(zip(pos, sd, rest))]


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
        w = csv.writer(fh, lineterminator="\n")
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


def run_tracks(groups: dict[str, list[list[Measurement]]], motion: MotionModel, horizon: int,
               out_csv: str | Path) -> dict:
    """Track each object of ``groups`` separately (one motion model) and write ``object_id`` + :data:`PRED_COLUMNS`.

    Returns the counts of :func:`run_track` summed, and ``objects``: the counts per object.
    """
    per: dict[str, dict] = {}
    n_rows = 0
    with open(out_csv, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow((OBJECT_COLUMN,) + PRED_COLUMNS)
        for oid, samples in groups.items():
            track = Track(motion, oid)
            counts = {"rows": 0, "measurements": 0, "rejected": 0, "tracks": 1, "samples": len(samples)}
            t0, ts = samples[0][0].t_s, motion.ts_s
            for k, ms in enumerate(samples):
                counts["measurements"] += len(ms)
                if track.dropped and ms:
                    track = Track(motion, oid)
                    counts["tracks"] += 1
                est = track.step(t0 + k * ts, ms, h_p=horizon)
                if est is not None:
                    counts["rejected"] += sum(est.report.rejected)
                    for r in estimate_rows(track, est):
                        w.writerow([oid, *r])
                        counts["rows"] += 1
            per[oid] = counts
            n_rows += counts["rows"]
    total = {key: sum(c[key] for c in per.values()) for key in ("rows", "measurements", "rejected", "tracks")}
    total["samples"] = max((c["samples"] for c in per.values()), default=0)
    total["objects"] = per
    return total


def track_file(meas_path: str | Path, out_csv: str | Path, model: ObjectModel, noise: NoiseConfig,
               horizon: int = 10, object_id: str | None = None, source: str = "flightsim track") -> dict:
    """The whole ``flightsim track``: check, read, track each object, write.

    Parameters
    ----------
    meas_path : path
        Track CSV (one object, or several with ``object_id``).
    out_csv : path
        Output; refused if it is the input or the model file (:func:`flightsim.io.fields.refuse_overwrite`).
    model : ObjectModel
        The objects' class model at the TCU period (``model.source`` is protected too).
    noise : NoiseConfig
    horizon : int
        Prediction steps, within ``[1, MAX_HORIZON]`` (:func:`check_horizon`).
    object_id : str, optional
        Track only this object.
    source : str
        How the command is named in errors (``--horizon``, ``--out`` are the fields).

    Returns
    -------
    dict
        Counts (:func:`run_tracks`, or :func:`run_track` for a file without ``object_id``, whose
        output keeps the one-object columns :data:`PRED_COLUMNS`).
    """
    horizon = check_horizon(horizon, source)
    refuse_overwrite(out_csv, [meas_path, model.source or None], source, "--out")
    groups = read_object_measurements(meas_path, model.ts_s, noise.measurement_m, object_id)
    motion = MotionModel(model, noise)
    if list(groups) == [""]:
        return run_track(groups[""], Track(motion, "track"), horizon, out_csv)
    return run_tracks(groups, motion, horizon, out_csv)
