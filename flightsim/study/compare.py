"""Side-by-side numbers of several runs (``flightsim compare RUN_DIR ...``).

Per run: status, mission time, each UAV's interception time, minimum clearance to each
obstacle, collisions, planner statistics, and path smoothness: peak bank and the RMS of
the heading rate (from ``trajectories.csv``, heading unwrapped, rate by differences).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd

from flightsim.errors import InputError

COLUMNS = ("run", "scenario", "status", "mission_time_s", "collisions", "uav_id", "intercept_time_s",
           "min_clearance_m", "peak_bank_deg", "heading_rate_rms_dps", "solves", "solve_ms_median", "solve_ms_p95",
           "solve_ms_max", "fallbacks")


def run_rows(run_dir: str | Path) -> list[dict]:
    """One row per UAV of a run."""
    d = Path(run_dir)
    if not (d / "summary.json").is_file():
        raise InputError(str(d), None, "not a run folder (no summary.json)")
    s = json.loads((d / "summary.json").read_text())
    traj = pd.read_csv(d / "trajectories.csv")
    rows = []
    for uid, u in s["uavs"].items():
        g = traj[traj.id == uid]
        hd = np.unwrap(np.radians(g.heading_deg.to_numpy()))
        rate = np.degrees(np.diff(hd) / np.diff(g.t_s.to_numpy())) if len(g) > 1 else np.zeros(1)
        rows.append({
            "run": d.name, "scenario": s["scenario"], "status": s["status"], "mission_time_s": s["mission_time_s"],
            "collisions": s["collisions"], "uav_id": uid, "intercept_time_s": u["intercept_time_s"],
            "min_clearance_m": min(u["min_clearance_m"].values()) if u["min_clearance_m"] else None,
            "peak_bank_deg": u["peak_bank_deg"],
            "heading_rate_rms_dps": round(float(np.sqrt(np.mean(rate**2))), 3),
            **{k: s["planner"][k] for k in ("solves", "solve_ms_median", "solve_ms_p95", "solve_ms_max", "fallbacks")},
        })
    return rows


def table(rows: list[dict]) -> str:
    """A fixed-width text table of ``rows``."""
    def fmt(v):
        if v is None:
            return "-"
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    cells = [[fmt(r[c]) for c in COLUMNS] for r in rows]
    widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(COLUMNS)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(COLUMNS, widths))]
    lines += ["  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def write_csv(rows: list[dict], path: str | Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def plot_overlay(run_dirs: list[str | Path], png: str | Path) -> None:
    """Plan views of several runs on one set of axes (one line style per run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 8.5))
    styles = ["-", "--", ":", "-."]
    for i, d in enumerate(run_dirs):
        traj = pd.read_csv(Path(d) / "trajectories.csv")
        for j, (oid, g) in enumerate(traj.groupby("id", sort=False)):
            ax.plot(g.y_m, g.x_m, ls=styles[i % len(styles)], color=f"C{j}", label=f"{Path(d).name}: {oid}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    ax.set_title("plan views of " + ", ".join(Path(d).name for d in run_dirs))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
