"""Side-by-side numbers of several runs (``flightsim compare RUN_DIR ...``).

Per run: status, mission time, each UAV's interception time, minimum clearance to each
obstacle, collisions, planner statistics, and path smoothness: peak bank and the RMS of
the heading rate (from ``trajectories.csv``, heading unwrapped, rate by differences).
The overlay figure (:func:`plot_overlay`) shares the mission figures' colours per object kind.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from flightsim.errors import InputError

COLUMNS = ("run", "scenario", "status", "mission_time_s", "collisions", "uav_collisions", "uav_id", "intercept_time_s",
           "min_clearance_m", "peak_bank_deg", "heading_rate_rms_dps", "loiter_peak_bank_deg", "solves", "solve_ms_median", "solve_ms_p95",
           "solve_ms_max", "fallbacks")


def run_rows(run_dir: str | Path) -> list[dict]:
    """One row per UAV of a run."""
    d = Path(run_dir)
    if not (d / "summary.json").is_file():
        raise InputError(str(d), None, "not a run folder (no summary.json)")
    s = json.loads((d / "summary.json").read_text())
    traj = None
    rows = []
    for uid, u in s["uavs"].items():
        rms = u.get("heading_rate_rms_dps")
        if rms is None:  # a run from before the summary carried it: the whole run from the trajectories
            if traj is None:
                traj = pd.read_csv(d / "trajectories.csv")
            g = traj[traj.id == uid]
            hd = np.unwrap(np.radians(g.heading_deg.to_numpy()))
            rate = np.degrees(np.diff(hd) / np.diff(g.t_s.to_numpy())) if len(g) > 1 else np.zeros(1)
            rms = round(float(np.sqrt(np.mean(rate**2))), 3)
        rows.append({
            "run": d.name, "scenario": s["scenario"], "status": s["status"], "mission_time_s": s["mission_time_s"],
            "collisions": s["collisions"], "uav_collisions": s.get("uav_collisions"), "uav_id": uid,
            "intercept_time_s": u["intercept_time_s"],
            "min_clearance_m": min(u["min_clearance_m"].values()) if u["min_clearance_m"] else None,
            # up to the UAV's last interception; its loiter apart (issue 14)
            "peak_bank_deg": u["peak_bank_deg"], "heading_rate_rms_dps": rms,
            "loiter_peak_bank_deg": (u.get("loiter") or {}).get("peak_bank_deg"),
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
        w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def tick_step(t_end_s: float, n: int = 5) -> float:
    """A round time step [s] giving about ``n`` marks over ``t_end_s``."""
    for step in (5.0, 10.0, 20.0, 25.0, 40.0, 50.0, 100.0, 200.0, 250.0, 500.0, 1000.0):
        if t_end_s / step <= n + 0.5:
            return step
    return float(np.ceil(t_end_s / n / 1000.0) * 1000.0)


def draw_overlay(run_dirs: list[str | Path], dpi: float = 100):
    """Plan views of several runs on one set of axes; returns ``(figure, facts)``.

    One line style and mark shape per run, one colour per object kind (:mod:`flightsim.study.style`).
    Every path carries marks at the same round times (``tick_times_s``); each obstacle's extent
    (the horizontal projection of its ellipsoid) is drawn at those times, once for runs in which it
    moved the same way. Facts: ``colors`` ``{run: {id: colour}}``, ``tick_times_s``, ``ticks``
    ``{(run, id): (times, x, y)}``, ``extents`` ``[(run, id, t, x, y)]`` and the placed ``labels``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from flightsim.study.mission_plots import LabelPlacer, _rows_at, draw_extent, load_run
    from flightsim.study.style import scenario_colors

    runs = []
    for d in run_dirs:
        traj, _, summary, sc = load_run(d)
        runs.append((Path(d).name, traj, summary, sc))
    t_max = max(float(r[1].t_s.max()) for r in runs)
    step = tick_step(t_max)
    ticks = [step * k for k in range(1, int(t_max // step) + 1)]
    fig, ax = plt.subplots(figsize=(8.5, 9.3), dpi=dpi)
    styles = ["-", "--", ":", "-."]
    marks = ["o", "s", "D", "v"]
    out = {"colors": {}, "tick_times_s": ticks, "ticks": {}, "extents": []}
    labels, seen_paths, avoid, labelled = [], [], [], []
    for i, (name, traj, summary, sc) in enumerate(runs):
        colors = scenario_colors(sc)
        out["colors"][name] = colors
        specs = {o.id: o for o in sc.targets + sc.obstacles}
        ls, mk = styles[i % len(styles)], marks[i % len(marks)]
        t_end = float(traj.t_s.max())
        at = [_rows_at(traj, t) for t in ticks if t <= t_end + 1e-9]
        for oid, g in traj.groupby("id", sort=False):
            kind = g.kind.iloc[0]
            c = colors[oid]
            xy = g[["x_m", "y_m"]].to_numpy()
            # an object that moved exactly as in an earlier run is drawn (and marked) once
            Q = specs[oid].shape.shape() if oid in specs else None
            same = any(oid == o and np.allclose(p[:len(xy)], xy[:len(p)], atol=0.5)
                       and (Q is None or np.allclose(Q, q)) for o, p, q in seen_paths)
            seen_paths.append((oid, xy, Q))
            ax.plot(g.y_m, g.x_m, ls=ls, color=c, lw=1.5 if kind == "uav" else 1.1, gid=f"path:{name}:{oid}")
            avoid.append(xy[:, ::-1][::5])
            if same:
                continue
            rows = [r[r.id == oid].iloc[0] for r in at if (r.id == oid).any()]
            tt = np.array([float(t) for t, r in zip(ticks, at) if (r.id == oid).any()])
            xs, ys = np.array([r.x_m for r in rows]), np.array([r.y_m for r in rows])
            out["ticks"][(name, oid)] = (tt, xs, ys)
            # the first run's marks filled, later runs' hollow and larger: marks at the same place stay visible
            ax.plot(ys, xs, mk, ls="none", ms=4 if i == 0 else 7, mfc=c if i == 0 else "none",
                    mec="k" if i == 0 else c, mew=0.5 if i == 0 else 1.2, gid=f"ticks:{name}:{oid}")
            for t, x, y in zip(tt, xs, ys):
                if kind == "obstacle":
                    draw_extent(ax, (x, y), specs[oid].shape.shape(), c, "-", 0.8, 0.12, True,
                                gid=f"extent:{name}:{oid}")
                    out["extents"].append((name, oid, t, x, y))
                if any(o == oid and t == t2 and math.hypot(x - x2, y - y2) < 5.0 for o, t2, x2, y2 in labelled):
                    continue  # the same object at the same place in an earlier run: labelled there
                labelled.append((oid, t, x, y))
                labels.append((f"{t:g} s", (y, x), c))
    handles = []
    first_colors = {}
    for _, traj, _, sc in runs:
        for oid, c in scenario_colors(sc).items():
            first_colors.setdefault(oid, (c, traj[traj.id == oid].kind.iloc[0] if (traj.id == oid).any() else ""))
    for oid, (c, kind) in first_colors.items():
        handles.append(Line2D([], [], color=c, lw=1.5, label=f"{oid} ({kind})"))
    for i, (name, _, summary, sc) in enumerate(runs):
        coop = "cooperation" if sc.cooperation else "no cooperation"
        handles.append(Line2D([], [], color="k", ls=styles[i % len(styles)], marker=marks[i % len(marks)],
                              ms=4 if i == 0 else 7, mfc="0.5" if i == 0 else "none",
                              label=f"{name}: {summary['scenario']}, {coop}, {summary['status']}"))
    handles.append(Line2D([], [], color="0.35", lw=6, alpha=0.25, label="obstacle extent at the marks"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    ax.set_title("plan views of " + ", ".join(r[0] for r in runs)
                 + f"\nmarks every {step:g} s on every path; obstacle extent (horizontal projection) at the marks")
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.07), fontsize=8, ncol=2, frameon=False)
    fig.tight_layout()
    placer = LabelPlacer(ax, np.concatenate(avoid) if avoid else None)
    for text, xy, c in labels:
        placer.add(text, xy, fontsize=6.5, color=c)
    out["labels"] = placer.place()
    return fig, out


def plot_overlay(run_dirs: list[str | Path], png: str | Path, dpi: float = 100) -> dict:
    """Draw :func:`draw_overlay` into ``png``; returns its facts (without the label artists)."""
    import matplotlib.pyplot as plt

    fig, out = draw_overlay(run_dirs, dpi)
    fig.savefig(png, dpi=dpi)
    plt.close(fig)
    out.pop("labels")
    return out
