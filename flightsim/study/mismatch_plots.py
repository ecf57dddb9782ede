"""``mismatch.png``: how far each UAV's own predicted path (eq. 24) was from where JSBSim took it.

Left: the 3-D error against tau (RMS solid, 95th percentile dashed), as planned and as
replayed (the internal model and disturbance estimate driven by the setpoints actually
applied: model mismatch alone, see :mod:`flightsim.mission.planlog`). Right: the error at
the end of the horizon over the mission, by the time the prediction was made.

Read from ``plans.csv`` of a run folder; a run with no reached plan rows draws an empty figure
that says so.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from flightsim.study.style import UAV_COLORS


def plan_errors(run_dir: str | Path) -> pd.DataFrame:
    """``plans.csv`` with the 3-D errors ``err_planned_m`` and ``err_replay_m`` (NaN where not reached)."""
    df = pd.read_csv(Path(run_dir) / "plans.csv")
    reached = df[["reached_x_m", "reached_y_m", "reached_z_m"]].to_numpy(dtype=float)
    planned = df[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    replay = df[["replay_x_m", "replay_y_m", "replay_z_m"]].to_numpy(dtype=float)
    df["err_planned_m"] = np.linalg.norm(planned - reached, axis=1)
    df["err_replay_m"] = np.linalg.norm(replay - reached, axis=1)
    return df


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a * a))) if a.size else np.nan


def _p95(a: np.ndarray) -> float:
    return float(np.percentile(a, 95)) if a.size else np.nan


def _stat(by_tau, tau: np.ndarray, col: str, f) -> np.ndarray:
    return np.array([f(by_tau.get_group(t)[col].dropna().to_numpy()) for t in tau])


def draw_mismatch(run_dir: str | Path, dpi: float = 90):
    """The figure and, per UAV, the arrays drawn: ``{uav: {"tau", "rms_planned", "rms_replay", "t_s", "end"}}``."""
    df = plan_errors(run_dir)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), dpi=dpi)
    out: dict = {}
    uavs = list(dict.fromkeys(df.uav_id))
    for k, uid in enumerate(uavs):
        g = df[df.uav_id == uid]
        col = UAV_COLORS[k % len(UAV_COLORS)]
        by_tau = g.groupby("tau")
        tau = np.array(sorted(g.tau.unique()))

        rp, rr = _stat(by_tau, tau, "err_planned_m", _rms), _stat(by_tau, tau, "err_replay_m", _rms)
        ax[0].plot(tau, rp, color=col, lw=1.6, label=f"{uid} as planned (RMS)")
        ax[0].plot(tau, _stat(by_tau, tau, "err_planned_m", _p95), color=col, lw=0.9, ls="--", label=f"{uid} as planned (p95)")
        ax[0].plot(tau, rr, color=col, lw=1.6, ls="-.", marker="o", ms=3, label=f"{uid} replay (RMS)")
        end = g[g.tau == tau.max()] if tau.size else g
        ax[1].plot(end.t_s, end.err_planned_m, color=col, lw=1.2, label=f"{uid} as planned")
        ax[1].plot(end.t_s, end.err_replay_m, color=col, lw=1.0, ls="-.", label=f"{uid} replay")
        out[uid] = {"tau": tau, "rms_planned": rp, "rms_replay": rr, "t_s": end.t_s.to_numpy(),
                    "end": end.err_planned_m.to_numpy()}
    h = int(df.tau.max()) if len(df) else 0
    ax[0].set_xlabel("tau [samples ahead]")
    ax[0].set_ylabel("3-D error of the UAV's own prediction [m]")
    ax[0].set_title("error against tau", fontsize=9)
    ax[1].set_xlabel("time the prediction was made [s]")
    ax[1].set_ylabel(f"error at tau = {h} [m]")
    ax[1].set_title(f"tau = {h} over the mission", fontsize=9)
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, loc="best")
    if not len(df) or not np.isfinite(df.err_planned_m).any():
        ax[0].text(0.5, 0.5, "no plan reached its predicted times", transform=ax[0].transAxes, ha="center")
    fig.suptitle("model mismatch: the plan's prediction of the UAV against JSBSim")
    fig.tight_layout()
    return fig, out


def plot_mismatch(run_dir: str | Path, png: str | Path, dpi: float = 90) -> dict:
    fig, out = draw_mismatch(run_dir, dpi)
    fig.savefig(png, dpi=dpi)
    plt.close(fig)
    return out
