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


def plot_identification(model, estimation, validation, png_path: str | Path, title: str = "") -> None:
    """Measured against simulated outputs per channel, over estimation and validation data.

    Parameters
    ----------
    model : ObjectModel
        The identified model; each channel is simulated from the steady state of its first setpoint.
    estimation : list of Record
    validation : list of (Record, start)
        Validation records and the sample their scoring starts at (0 for whole records).
    """
    import numpy as np

    scale = (1.0, 180.0 / np.pi, 1.0)
    labels = ("horizontal speed [m/s]", "heading [deg]", "z (NED, down) [m]")
    fig, ax = plt.subplots(3, 2, figsize=(13, 9), sharex="col", squeeze=False)
    for col, (what, segs, fits) in enumerate((
        ("estimation", [(r, 0) for r in estimation], [ch.fit_estimation_pct for ch in model.channels]),
        ("validation", list(validation), [ch.fit_validation_pct for ch in model.channels]),
    )):
        for c, ch in enumerate(model.channels):
            a = ax[c][col]
            t0 = 0.0
            for i, (rec, start) in enumerate(segs):
                t = rec.t_s - rec.t_s[0] + t0
                sim = ch.simulate(rec.u[:, c])
                a.step(t, rec.u[:, c] * scale[c], where="post", color="0.6", lw=0.8,
                       label="setpoint" if i == 0 else None)
                a.plot(t, rec.y[:, c] * scale[c], "o-", ms=2.5, lw=1.0, color="C0",
                       label="measured (sampled at ts)" if i == 0 else None)
                a.plot(t[start:], sim[start:] * scale[c], "--", lw=1.4, color="C3",
                       label=f"model, fit {fits[c]:.1f} %" if i == 0 else None)
                if start:
                    a.axvline(t[start], color="k", lw=0.6, ls=":")
                t0 = t[-1] + model.ts_s
                if i + 1 < len(segs):
                    a.axvline(t0 - 0.5 * model.ts_s, color="0.3", lw=0.8)
            a.set_ylabel(labels[c])
            a.grid(alpha=0.3)
            a.legend(loc="best", fontsize=8)
            if c == 2:
                a.invert_yaxis()  # up is up
                a.set_xlabel(f"{what} records, end to end [s]")
        ax[0][col].set_title(f"{what} ({len(segs)} record{'s' if len(segs) != 1 else ''})")
    fig.suptitle(title or f"Identified closed-loop model {model.name} at ts = {model.ts_s:g} s")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
