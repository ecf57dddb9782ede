"""Mission figures from a run folder (``flightsim plot RUN_DIR``).

* ``plan.png``: the plan view in the manner of the paper's Figs. 7 and 8 (x north up,
  y east right, equal aspect): every path, the objects' ellipsoids to scale and the
  UAVs' sensor and communication ranges at snapshot times, detections and
  interceptions marked;
* ``view3d.png``: the same paths in 3-D (altitude up);
* ``time.png``: distance to the target, clearance to each obstacle, setpoints against
  outputs, and the EKF's predicted sigma at the end of the horizon.

Each function returns the arrays it plotted, so that tests can compare them with the CSVs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Ellipse

from flightsim.geometry.ellipsoid import clearance
from flightsim.mission.scenario import Scenario, load_scenario

SNAPSHOTS_S = (80.0, 120.0, 200.0)
COLORS = {"uav": ("C0", "C1", "C2", "C4", "C5"), "target": "C3", "obstacle": "0.35"}


def load_run(run_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, dict, Scenario]:
    d = Path(run_dir)
    summary = json.loads((d / "summary.json").read_text())
    return (pd.read_csv(d / "trajectories.csv"), pd.read_csv(d / "events.csv", keep_default_na=False), summary,
            load_scenario(d / summary["scenario_file"]))


def _color(sc: Scenario, oid: str) -> str:
    ids = [u.id for u in sc.uavs]
    if oid in ids:
        return COLORS["uav"][ids.index(oid) % len(COLORS["uav"])]
    return COLORS["target"] if oid in [t.id for t in sc.targets] else COLORS["obstacle"]


def _ellipse(ax, center_xy, semi_axes, yaw_rad, color, ls="-", lw=1.0, alpha=1.0, fill=False):
    # Plan view: axes y (east) to the right, x (north) up; the horizontal section of the ellipsoid.
    angle = 90.0 - math.degrees(yaw_rad)
    e = Ellipse((center_xy[1], center_xy[0]), 2 * semi_axes[1], 2 * semi_axes[0], angle=angle - 90.0,
                fill=fill, ec=color, fc=color if fill else "none", ls=ls, lw=lw, alpha=alpha)
    ax.add_patch(e)


def plot_plan(run_dir, png, snapshots=SNAPSHOTS_S) -> dict:
    traj, events, summary, sc = load_run(run_dir)
    fig, ax = plt.subplots(figsize=(8.5, 8.5))
    out = {"paths": {}, "snapshots": []}
    for oid, g in traj.groupby("id", sort=False):
        c = _color(sc, oid)
        ax.plot(g.y_m, g.x_m, color=c, lw=1.6 if g.kind.iloc[0] == "uav" else 1.2,
                ls="-" if g.kind.iloc[0] == "uav" else "--", label=f"{oid} ({g.kind.iloc[0]})")
        ax.plot(g.y_m.iloc[0], g.x_m.iloc[0], "o", color=c, ms=4)
        out["paths"][oid] = (g.x_m.to_numpy(), g.y_m.to_numpy())
    specs = {o.id: o for o in sc.targets + sc.obstacles}
    uspecs = {u.id: u for u in sc.uavs}
    t_end = float(traj.t_s.max())
    for ts in snapshots:
        if ts > t_end + 1e-9:
            continue
        at = traj[np.isclose(traj.t_s, ts)]
        for _, r in at.iterrows():
            c = _color(sc, r.id)
            if r.kind == "uav":
                u = uspecs[r.id]
                _ellipse(ax, (r.x_m, r.y_m), u.sensor.semi_axes_m, math.radians(r.heading_deg), c, ":", 0.8)
                _ellipse(ax, (r.x_m, r.y_m), u.comm.semi_axes_m, math.radians(r.heading_deg), c, (0, (1, 4)), 0.6,
                         alpha=0.6)
                ax.plot(r.y_m, r.x_m, "^", color=c, ms=6)
            else:
                sp = specs[r.id]
                _ellipse(ax, (r.x_m, r.y_m), sp.shape.semi_axes_m, sp.shape.euler_rad[2], c, "-", 1.0, 0.25, True)
            ax.annotate(f"{ts:g} s", (r.y_m, r.x_m), textcoords="offset points", xytext=(4, 4), fontsize=7, color=c)
            out["snapshots"].append((ts, r.id, r.x_m, r.y_m))
    for _, e in events.iterrows():
        if e.event not in ("detect", "intercept", "collision"):
            continue
        g = traj[traj.id == e["id"]]
        i = int(np.argmin(np.abs(g.t_s.to_numpy() - float(e.t_s))))
        row = g.iloc[i]
        marker = {"detect": "x", "intercept": "*", "collision": "X"}[e.event]
        ax.plot(row.y_m, row.x_m, marker, color="k", ms=9 if marker == "*" else 7)
        ax.annotate(f"{e.event} {float(e.t_s):.0f} s", (row.y_m, row.x_m), textcoords="offset points",
                    xytext=(6, -10), fontsize=7)
    ax.plot([], [], "x", color="k", label="detection (UAV position)")
    ax.plot([], [], "*", color="k", label="interception")
    ax.plot([], [], ":", color="0.3", label="sensor range at snapshot")
    ax.plot([], [], ls=(0, (1, 4)), color="0.3", label="communication range")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    mt = summary.get("mission_time_s")
    ax.set_title(f"{summary['scenario']}: {summary['status']}"
                 + (f", mission time {mt:.1f} s" if mt is not None else "")
                 + f", collisions {summary['collisions']}\nsnapshots at {', '.join(f'{t:g}' for t in snapshots)} s")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return out


def plot_3d(run_dir, png) -> dict:
    traj, _, summary, sc = load_run(run_dir)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    out = {}
    for oid, g in traj.groupby("id", sort=False):
        ax.plot(g.y_m, g.x_m, -g.z_m, color=_color(sc, oid), label=oid)
        out[oid] = (g.x_m.to_numpy(), g.y_m.to_numpy(), -g.z_m.to_numpy())
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    ax.set_zlabel("altitude [m]")
    ax.set_title(f"{summary['scenario']}: paths in 3-D")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return out


def distances(traj: pd.DataFrame, sc: Scenario) -> tuple[dict, dict]:
    """Per UAV: centre distance to the target, and surface clearance to each obstacle, at every log sample."""
    objs = {o.id: o for o in sc.targets + sc.obstacles}
    dist, clear = {}, {}
    for u in sc.uavs:
        gu = traj[traj.id == u.id].reset_index(drop=True)
        pu = gu[["x_m", "y_m", "z_m"]].to_numpy()
        Qu = u.safety.shape()
        for oid, o in objs.items():
            go = traj[traj.id == oid].reset_index(drop=True)
            po = go[["x_m", "y_m", "z_m"]].to_numpy()
            n = min(len(pu), len(po))
            if o.kind == "target":
                dist[u.id] = (gu.t_s.to_numpy()[:n], np.linalg.norm(pu[:n] - po[:n], axis=1))
            else:
                Qo = o.shape.shape()
                clear[(u.id, oid)] = (gu.t_s.to_numpy()[:n],
                                      np.array([clearance(pu[i], Qu, po[i], Qo) for i in range(n)]))
    return dist, clear


def plot_time(run_dir, png) -> dict:
    traj, _, summary, sc = load_run(run_dir)
    pred_path = Path(run_dir) / "predictions.csv"
    pred = pd.read_csv(pred_path) if pred_path.is_file() else None
    fig, ax = plt.subplots(6, 1, figsize=(10, 16), sharex=True)
    dist, clear = distances(traj, sc)
    tgt = sc.targets[0]
    for uid, (t, d) in dist.items():
        ax[0].plot(t, d, color=_color(sc, uid), label=uid)
    thr = float(np.max(tgt.shape.semi_axes_m) + max(np.max(u.safety.semi_axes_m) for u in sc.uavs))
    ax[0].axhline(thr, color="k", lw=0.8, ls="--", label="interception (radii)")
    ax[0].set_ylabel("distance to target [m]")
    for (uid, oid), (t, c) in clear.items():
        ax[1].plot(t, c, color=_color(sc, uid), label=f"{uid} to {oid}")
    ax[1].axhline(0.0, color="k", lw=0.8, ls="--", label="contact")
    ax[1].set_ylabel("clearance to obstacle [m]")
    labels = (("speed_xy_mps", "r_speed_mps", "horizontal speed [m/s]", 1.0),
              ("heading_deg", "r_heading_deg", "heading [deg]", 1.0),
              ("z_m", "r_z_m", "altitude [m]", -1.0))
    for a, (y, r, lab, sgn) in zip(ax[2:5], labels):
        for u in sc.uavs:
            g = traj[traj.id == u.id]
            c = _color(sc, u.id)
            a.plot(g.t_s, sgn * g[y], color=c, label=f"{u.id} output")
            a.step(g.t_s, sgn * g[r], where="post", color=c, lw=0.8, ls="--", label=f"{u.id} setpoint")
        a.set_ylabel(lab)
    out = {"distance": dist, "clearance": clear, "sigma": {}}
    if pred is not None and len(pred):
        hp = int(pred.tau.max())
        last = pred[pred.tau == hp]
        for (uid, oid), g in last.groupby(["uav_id", "object_id"]):
            s = np.hypot(g.sigma_x_m, g.sigma_y_m)
            ax[5].plot(g.t_s, s, color=_color(sc, uid), ls="-" if oid == tgt.id else ":", label=f"{uid}: {oid}")
            out["sigma"][(uid, oid)] = (g.t_s.to_numpy(), s.to_numpy())
        ax[5].set_ylabel(f"predicted horizontal sigma\n{hp} steps ahead [m]")
        ax[5].set_title("UAVs that share the same measurements have the same tracks: their lines overlap",
                        fontsize=8, loc="left")
    ax[5].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle(f"{summary['scenario']}: {summary['status']}")
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return out


def plot_run(run_dir) -> list[Path]:
    """All three figures into the run folder."""
    d = Path(run_dir)
    outs = [d / "plan.png", d / "view3d.png", d / "time.png"]
    plot_plan(d, outs[0])
    plot_3d(d, outs[1])
    plot_time(d, outs[2])
    return outs
