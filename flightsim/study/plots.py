"""Figures. Matplotlib runs headless (Agg); every axis carries its unit."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd


def plot_steptest(csv_path: str | Path, png_path: str | Path, title: str = "") -> None:
    """Setpoints against outputs of a step test, with roll and throttle."""
    d = pd.read_csv(csv_path)
    fig, ax = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    pairs = [("speed_xy_mps", "r_speed_mps", "horizontal speed [m/s]"),
             ("heading_deg", "r_heading_deg", "heading [deg]"),
             ("z_m", "r_z_m", "z (NED, down) [m]")]
    for a, (y, r, label) in zip(ax, pairs):
        a.plot(d.t_s, d[r], "k--", lw=1, label="setpoint")
        a.plot(d.t_s, d[y], lw=1.5, label="output")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
        a.legend(loc="best")
    ax[0].plot(d.t_s, d.airspeed_mps, lw=1, alpha=0.7, label="airspeed")
    ax[0].legend(loc="best")
    ax[2].invert_yaxis()  # up is up
    ax[3].plot(d.t_s, d.roll_deg, label="roll")
    ax[3].plot(d.t_s, d.pitch_deg, label="pitch")
    ax[3].set_ylabel("attitude [deg]")
    ax[3].legend(loc="best")
    ax[3].grid(alpha=0.3)
    ax[4].plot(d.t_s, d.throttle_norm)
    ax[4].set_ylabel("throttle [0-1]")
    ax[4].set_xlabel("time [s]")
    ax[4].grid(alpha=0.3)
    fig.suptitle(title or f"Step test: {Path(csv_path).name}")
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


def draw_identification(model, estimation, validation, title: str = "", dpi: float = 80):
    """Measured against simulated outputs, one column per record (each with its own axes); returns the Figure.

    Records flown at different trims (e.g. -400 m and -800 m) get their own altitude and heading
    scales, so that each record's steps can be judged; column widths follow the records' lengths.
    Parameters as :func:`plot_identification`. Axes carry gids ``"<channel>:<role>:<i>"``.
    """
    import numpy as np

    scale = (1.0, 180.0 / np.pi, -1.0)  # altitude up: -z
    labels = ("horizontal speed [m/s]", "heading [deg]", "altitude [m]")
    names = ("speed", "heading", "altitude")
    cols = [("estimation", rec, 0, i) for i, rec in enumerate(estimation)]
    cols += [("validation", rec, start, i) for i, (rec, start) in enumerate(validation)]
    fits = {"estimation": [ch.fit_estimation_pct for ch in model.channels],
            "validation": [ch.fit_validation_pct for ch in model.channels]}
    widths = [max(float(rec.t_s[-1] - rec.t_s[0]), 1.0) for _, rec, _, _ in cols]
    fig, ax = plt.subplots(3, len(cols), figsize=(min(3.0 + 3.0 * len(cols), 18.0), 7.0), sharex="col",
                           squeeze=False, gridspec_kw={"width_ratios": widths}, dpi=dpi)
    for j, (role, rec, start, i) in enumerate(cols):
        t = rec.t_s - rec.t_s[0]
        for c, ch in enumerate(model.channels):
            a = ax[c][j]
            a.set_gid(f"{names[c]}:{role}:{i}")
            sim = ch.simulate(rec.u[:, c])
            first = i == 0
            a.step(t, rec.u[:, c] * scale[c], where="post", color="0.6", lw=0.8,
                   label="setpoint" if first and c == 0 and j == 0 else None)
            a.plot(t, rec.y[:, c] * scale[c], "o-", ms=2.0, lw=1.0, color="C0",
                   label="measured (sampled at ts)" if first and c == 0 and j == 0 else None)
            a.plot(t[start:], sim[start:] * scale[c], "--", lw=1.3, color="C3",
                   label="model (from the first setpoint's steady state)" if first and c == 0 and j == 0 else None)
            if start:
                a.axvline(t[start], color="k", lw=0.6, ls=":")
            if j == 0:
                a.set_ylabel(labels[c])
            a.grid(alpha=0.3)
            if first:
                n = len(estimation) if role == "estimation" else len(validation)
                a.set_title(f"fit {fits[role][c]:.1f} % ({n} record{'s' if n != 1 else ''})",
                            loc="right", fontsize=7, color="C3")
            a.tick_params(labelsize=8)
        ax[2][j].set_xlabel("time in record [s]", fontsize=9)
        src = Path(rec.source).stem
        ax[0][j].set_title(f"{role}: {src}" + (f" (scored from {t[start]:g} s)" if start else ""), fontsize=8,
                           loc="left")
    fig.suptitle(title or f"Identified closed-loop model {model.name} at ts = {model.ts_s:g} s"
                 " (one column per record, each on its own scale)")
    h, lab = ax[0][0].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def plot_identification(model, estimation, validation, png_path: str | Path, title: str = "",
                        dpi: float = 80) -> None:
    """Measured against simulated outputs per channel and per record, over estimation and validation data.

    Parameters
    ----------
    model : ObjectModel
        The identified model; each channel is simulated from the steady state of its first setpoint.
    estimation : list of Record
    validation : list of (Record, start)
        Validation records and the sample their scoring starts at (0 for whole records).
    """
    fig = draw_identification(model, estimation, validation, title, dpi)
    fig.savefig(png_path, dpi=dpi)
    plt.close(fig)
