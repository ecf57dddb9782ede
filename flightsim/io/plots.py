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
