"""Mission figures from a run folder (``flightsim plot RUN_DIR``).

* ``plan.png``: the plan view in the manner of the paper's Figs. 7 and 8 (x north up,
  y east right, equal aspect): every path, the objects' extents to scale (the horizontal
  projection of each ellipsoid) and the UAVs' sensor ranges at the snapshot times the run
  reached, their communication ranges too when the scenario cooperates; detections and
  interceptions marked. Labels are placed so that they overlap neither each other nor the
  marks (:class:`LabelPlacer`);
* ``view3d.png``: the same paths in 3-D (altitude up) with the objects' ellipsoids at the
  run's last sample, at true scale or with the vertical exaggeration stated on the axis;
* ``time.png``: distance to the target, clearance to each obstacle, setpoints against
  outputs (heading unwrapped, the setpoint on the output's branch), the EKF's predicted
  sigma at the end of the horizon, and, when ``predictions.csv`` carries them (an IMM's
  ``p_mode_<name>`` columns), the mode probabilities of each track.

Every colour comes from :mod:`flightsim.study.style` (one per object kind, UAVs in order).
Each ``plot_*`` function returns the arrays it plotted, so that tests can compare them with
the CSVs; each ``draw_*`` function returns the open Figure and those facts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Ellipse
from matplotlib.text import Text

from flightsim.geometry.ellipsoid import clearance, rotation
from flightsim.mission.scenario import Scenario, load_scenario
from flightsim.study.style import scenario_colors

SNAPSHOTS_S = (80.0, 120.0, 200.0)
DPI = 100


def load_run(run_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, dict, Scenario]:
    d = Path(run_dir)
    summary = json.loads((d / "summary.json").read_text())
    return (pd.read_csv(d / "trajectories.csv"), pd.read_csv(d / "events.csv", keep_default_na=False), summary,
            load_scenario(d / summary["scenario_file"]))


def snapshot_times(traj: pd.DataFrame, snapshots=SNAPSHOTS_S) -> tuple[list[float], float]:
    """The requested snapshot times the run reached (logged at or after them), and the run's last logged time.

    A run that ended before every requested time gets one snapshot at its last sample.
    """
    t_end = float(traj.t_s.max()) if len(traj) else 0.0
    reached = [float(t) for t in snapshots if float(t) <= t_end + 1e-9]
    return (reached or [t_end]), t_end


def _rows_at(traj: pd.DataFrame, t: float) -> pd.DataFrame:
    """Each object's logged row nearest to ``t``."""
    i = (traj.t_s - t).abs().groupby(traj.id, sort=False).idxmin()
    return traj.loc[i.to_numpy()]


def ellipse_xy(Q: np.ndarray) -> tuple[float, float, float]:
    """Width, height [m] and angle [deg] of the horizontal projection of ``Q`` in plan axes (east right, north up).

    The projection of ``{p : p^T Q^-1 p <= 1}`` on the x-y plane is the ellipse of the block ``Q[:2, :2]``.
    """
    M = np.array([[Q[1, 1], Q[1, 0]], [Q[0, 1], Q[0, 0]]])  # (east, north) order
    w, v = np.linalg.eigh(M)
    major = v[:, 1]
    return 2.0 * math.sqrt(max(w[1], 0.0)), 2.0 * math.sqrt(max(w[0], 0.0)), math.degrees(math.atan2(major[1],
                                                                                                     major[0]))


def draw_extent(ax, center_xy, Q, color, ls="-", lw=1.0, alpha=1.0, fill=False, gid=None) -> Ellipse:
    """The horizontal projection of the ellipsoid ``Q`` centred at ``center_xy = (x north, y east)``."""
    width, height, angle = ellipse_xy(Q)
    e = Ellipse((center_xy[1], center_xy[0]), width, height, angle=angle, fill=fill, ec=color,
                fc=color if fill else "none", ls=ls, lw=lw, alpha=alpha)
    if gid:
        e.set_gid(gid)
    ax.add_patch(e)
    return e


class LabelPlacer:
    """Deterministic placement of point labels that keeps clear of each other and of marks.

    Labels are queued with :meth:`add` and placed by :meth:`place` once the axes' layout is
    final (it draws the canvas). Each label tries offsets on rings around its point, nearest
    first, and takes the one that overlaps least: other labels and every labelled point count
    heavily, leaving the axes heavily, the points of ``avoid`` lightly. A label moved off its
    first ring gets a thin leader line.
    """

    RINGS_PT = (5.0, 12.0, 22.0, 34.0, 48.0)
    DIRECTIONS = ((1, 1), (1, -1), (-1, 1), (-1, -1), (1, 0), (-1, 0), (0, 1), (0, -1))

    def __init__(self, ax, avoid_xy: np.ndarray | None = None, marker_pt: float = 4.0):
        self.ax = ax
        self.avoid = np.zeros((0, 2)) if avoid_xy is None else np.asarray(avoid_xy, dtype=float).reshape(-1, 2)
        self.marker_pt = marker_pt
        self.queue: list[tuple[str, tuple[float, float], dict]] = []

    def add(self, text: str, xy, **kw) -> None:
        self.queue.append((text, (float(xy[0]), float(xy[1])), kw))

    def place(self) -> list:
        ax, fig = self.ax, self.ax.figure
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        px = fig.dpi / 72.0
        to_px = ax.transData.transform
        axbox = ax.get_window_extent(r)
        anchors = to_px(np.array([xy for _, xy, _ in self.queue])) if self.queue else np.zeros((0, 2))
        avoid = to_px(self.avoid) if len(self.avoid) else np.zeros((0, 2))
        m = self.marker_pt * px
        placed_boxes: list[tuple[float, float, float, float]] = []
        texts = []
        for k, (text, xy, kw) in enumerate(self.queue):
            t = ax.annotate(text, xy, xytext=(0, 0), textcoords="offset points", **kw)
            t.set_in_layout(False)
            bb = Text.get_window_extent(t, r)
            w, h = bb.width, bb.height
            ax0, ay0 = anchors[k]
            best = None
            for ring, rad in enumerate(self.RINGS_PT):
                for ux, uy in self.DIRECTIONS:
                    n = math.hypot(ux, uy)
                    dx, dy = rad * px * ux / n, rad * px * uy / n
                    x0 = ax0 + dx - (w if ux < 0 else (w / 2 if ux == 0 else 0.0))
                    y0 = ay0 + dy - (h if uy < 0 else (h / 2 if uy == 0 else 0.0))
                    box = (x0, y0, x0 + w, y0 + h)
                    score = 0.05 * ring
                    for b in placed_boxes:
                        score += 1000.0 * _overlap(box, b) / (w * h)
                    if len(anchors):
                        inside = ((anchors[:, 0] > box[0] - m) & (anchors[:, 0] < box[2] + m)
                                  & (anchors[:, 1] > box[1] - m) & (anchors[:, 1] < box[3] + m))
                        score += 500.0 * int(inside.sum())
                    if len(avoid):
                        inside = ((avoid[:, 0] > box[0]) & (avoid[:, 0] < box[2])
                                  & (avoid[:, 1] > box[1]) & (avoid[:, 1] < box[3]))
                        score += 0.2 * int(inside.sum())
                    outside = (w * h - _overlap(box, (axbox.x0, axbox.y0, axbox.x1, axbox.y1))) / (w * h)
                    score += 2000.0 * outside
                    if best is None or score < best[0] - 1e-9:
                        best = (score, ring, dx, dy, ux, uy, box)
                if best[0] < 0.05 * (ring + 1):  # nothing in the way on this ring: the nearest wins
                    break
            _, ring, dx, dy, ux, uy, box = best
            t.remove()
            relpos = (0.0 if ux > 0 else (1.0 if ux < 0 else 0.5), 0.0 if uy > 0 else (1.0 if uy < 0 else 0.5))
            arrow = {"arrowstyle": "-", "lw": 0.5, "color": kw.get("color", "0.3"), "shrinkA": 0, "shrinkB": 2, "relpos": relpos}
            t = ax.annotate(text, xy, xytext=(dx / px, dy / px), textcoords="offset points",
                            ha="left" if ux > 0 else ("right" if ux < 0 else "center"),
                            va="bottom" if uy > 0 else ("top" if uy < 0 else "center"),
                            arrowprops=arrow if ring > 0 else None, **kw)
            t.set_in_layout(False)
            placed_boxes.append(box)
            texts.append(t)
        return texts


def _overlap(a, b) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h if w > 0 and h > 0 else 0.0


def label_boxes(fig, texts) -> list[tuple[float, float, float, float]]:
    """Display boxes of ``texts`` as drawn (for checks that labels do not overlap)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    return [tuple(Text.get_window_extent(t, r).extents) for t in texts]  # the text, not its leader line


def draw_plan(run_dir, snapshots=SNAPSHOTS_S, dpi: float = DPI):
    """The plan view; returns ``(figure, facts)`` (facts as :func:`plot_plan`'s, plus ``labels`` and ``t_end``)."""
    traj, events, summary, sc = load_run(run_dir)
    colors = scenario_colors(sc)
    fig, ax = plt.subplots(figsize=(8.5, 9.3), dpi=dpi)
    shown, t_end = snapshot_times(traj, snapshots)
    out = {"paths": {}, "snapshots": [], "snapshot_times": shown, "t_end": t_end}
    for oid, g in traj.groupby("id", sort=False):
        c = colors[oid]
        kind = g.kind.iloc[0]
        ax.plot(g.y_m, g.x_m, color=c, lw=1.6 if kind == "uav" else 1.2, ls="-" if kind == "uav" else "--",
                label=f"{oid} ({kind})", gid=f"path:{oid}")
        ax.plot(g.y_m.iloc[0], g.x_m.iloc[0], "o", color=c, ms=4)
        out["paths"][oid] = (g.x_m.to_numpy(), g.y_m.to_numpy())
    specs = {o.id: o for o in sc.targets + sc.obstacles}
    uspecs = {u.id: u for u in sc.uavs}
    labels = []  # (text, (east, north), colour)
    for ts in shown:
        for _, r in _rows_at(traj, ts).iterrows():
            c = colors[r.id]
            if r.kind == "uav":
                u = uspecs[r.id]
                yaw = math.radians(r.heading_deg)
                draw_extent(ax, (r.x_m, r.y_m), u.sensor.shape(yaw), c, ":", 0.8, gid="sensor-range")
                if sc.cooperation:
                    draw_extent(ax, (r.x_m, r.y_m), u.comm.shape(yaw), c, (0, (1, 4)), 0.6, alpha=0.6,
                                gid="comm-range")
                ax.plot(r.y_m, r.x_m, "^", color=c, ms=6)
            else:
                sp = specs[r.id]
                draw_extent(ax, (r.x_m, r.y_m), sp.shape.shape(), c, "-", 1.0, 0.25, True, gid=f"extent:{r.id}")
            labels.append((f"{ts:g} s", (r.y_m, r.x_m), c))
            out["snapshots"].append((ts, r.id, r.x_m, r.y_m))
    for _, e in events.iterrows():
        if e.event not in ("detect", "intercept", "collision"):
            continue
        g = traj[traj.id == e["id"]]
        i = int(np.argmin(np.abs(g.t_s.to_numpy() - float(e.t_s))))
        row = g.iloc[i]
        marker = {"detect": "x", "intercept": "*", "collision": "X"}[e.event]
        ax.plot(row.y_m, row.x_m, marker, color="k", ms=9 if marker == "*" else 7)
        word = {"detect": "detects", "intercept": "intercepts", "collision": "collides with"}[e.event]
        labels.append((f"{e['id']} {word} {e.other_id} {float(e.t_s):.0f} s", (row.y_m, row.x_m), "k"))
    ax.plot([], [], "x", color="k", label="detection (UAV position)")
    ax.plot([], [], "*", color="k", label="interception")
    ax.plot([], [], "^", color="0.3", ls="none", label="UAV at snapshot")
    ax.plot([], [], ":", color="0.3", label="sensor range at snapshot")
    if sc.cooperation:
        ax.plot([], [], ls=(0, (1, 4)), color="0.3", label="communication range at snapshot")
    ax.fill([], [], color="0.35", alpha=0.25, label="object extent at snapshot (horizontal projection)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    mt = summary.get("mission_time_s")
    missed = [t for t in snapshots if float(t) > t_end + 1e-9]
    if len(shown) == 1 and not [t for t in snapshots if float(t) <= t_end + 1e-9]:
        snap = f"snapshot at the last sample, {t_end:g} s (the run ended before {min(snapshots):g} s)"
    else:
        snap = f"snapshots at {', '.join(f'{t:g}' for t in shown)} s"
        if missed:
            snap += f" (the run ended at {t_end:g} s)"
    ax.set_title(f"{summary['scenario']}: {summary['status']}"
                 + (f", mission time {mt:.1f} s" if mt is not None else "")
                 + f", collisions {summary['collisions']}"
                 + ("" if sc.cooperation else ", no cooperation") + f"\n{snap}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), fontsize=8, ncol=3, frameon=False)
    fig.tight_layout()
    avoid = np.concatenate([np.column_stack([y, x]) for x, y in out["paths"].values()]) if out["paths"] else None
    placer = LabelPlacer(ax, avoid[::5] if avoid is not None else None)
    for text, xy, c in labels:
        placer.add(text, xy, fontsize=7, color=c)
    out["labels"] = placer.place()
    return fig, out


def plot_plan(run_dir, png, snapshots=SNAPSHOTS_S, dpi: float = DPI) -> dict:
    fig, out = draw_plan(run_dir, snapshots, dpi)
    fig.savefig(png, dpi=dpi)
    plt.close(fig)
    out.pop("labels")
    return out


def _nice_at_most(v: float) -> float:
    """The largest of 1, 2, 5, 10, 20, 50, ... not above ``v`` (1 when ``v`` < 1)."""
    if v < 1.0:
        return 1.0
    e = 10 ** math.floor(math.log10(v))
    for m in (5, 2, 1):
        if m * e <= v:
            return float(m * e)
    return float(e)


def ellipsoid_surface(center_ned, ellipsoid, n: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(east, north, altitude)`` grids of an ellipsoid's surface (for 3-D wireframes)."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 2 * n + 1), np.linspace(0, np.pi, n + 1))
    s = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    p = s * np.asarray(ellipsoid.semi_axes_m, dtype=float) @ rotation(ellipsoid.euler_rad).T + np.asarray(center_ned)
    return p[..., 1], p[..., 0], -p[..., 2]


def draw_3d(run_dir, dpi: float = DPI, max_box_ratio: float = 0.12):
    """The 3-D view; returns ``(figure, facts)``.

    Facts: ``paths`` ``{id: (x, y, altitude)}``, ``ellipsoids`` ``{id: (east, north, altitude) grids}``
    (each object at the run's last sample, ``t_ellipsoids_s``), ``limits`` ``{"east"|"north"|"altitude":
    (lo, hi)}`` [m], ``exaggeration`` (the vertical scale over the horizontal one, 1 for true scale) and
    ``box_aspect`` as set. The vertical is exaggerated, by a round factor stated on the axis, only when at
    true scale the box would be flatter than ``max_box_ratio`` of its horizontal span.
    """
    traj, _, summary, sc = load_run(run_dir)
    colors = scenario_colors(sc)
    fig = plt.figure(figsize=(8, 6), dpi=dpi)
    ax = fig.add_axes((0.0, -0.02, 0.9, 0.94), projection="3d")
    out = {"paths": {}, "ellipsoids": {}}
    pts = []
    for oid, g in traj.groupby("id", sort=False):
        ax.plot(g.y_m, g.x_m, -g.z_m, color=colors[oid], label=oid, lw=1.4 if g.kind.iloc[0] == "uav" else 1.0)
        out["paths"][oid] = (g.x_m.to_numpy(), g.y_m.to_numpy(), -g.z_m.to_numpy())
        pts.append(np.column_stack([g.y_m, g.x_m, -g.z_m]))
    t_last = float(traj.t_s.max())
    last = _rows_at(traj, t_last)
    for o in sc.targets + sc.obstacles:
        r = last[last.id == o.id]
        if r.empty:
            continue
        E, N, A = ellipsoid_surface([r.x_m.iloc[0], r.y_m.iloc[0], r.z_m.iloc[0]], o.shape)
        ax.plot_wireframe(E, N, A, color=colors[o.id], lw=0.4, alpha=0.5, rstride=2, cstride=2,
                          gid=f"ellipsoid:{o.id}")
        out["ellipsoids"][o.id] = (E, N, A)
        pts.append(np.column_stack([E.ravel(), N.ravel(), A.ravel()]))
    out["t_ellipsoids_s"] = t_last
    P = np.concatenate(pts)
    lo, hi = P.min(axis=0), P.max(axis=0)
    span_h = max(hi[0] - lo[0], hi[1] - lo[1], 1.0)
    mid = 0.5 * (lo + hi)
    span_z = max(hi[2] - lo[2], 1.0)
    exag = _nice_at_most(max_box_ratio * span_h / span_z)
    limits = {"east": (lo[0], hi[0]), "north": (lo[1], hi[1]), "altitude": (mid[2] - span_z / 2, mid[2] + span_z / 2)}
    ax.set_xlim(*limits["east"])
    ax.set_ylim(*limits["north"])
    ax.set_zlim(*limits["altitude"])
    box = (hi[0] - lo[0], hi[1] - lo[1], span_z * exag)
    ax.set_box_aspect(box, zoom=1.15)
    ax.zaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
    ax.view_init(elev=25, azim=-60)
    ax.set_xlabel("y, east [m]")
    ax.set_ylabel("x, north [m]")
    ax.set_zlabel("altitude [m]" + (f"\n(vertical x{exag:g})" if exag != 1 else "\n(true scale)"), labelpad=8)
    scale = f"vertical scale exaggerated x{exag:g}" if exag != 1 else "true scale"
    ax.set_title(f"{summary['scenario']}: paths in 3-D ({scale}),\nellipsoids at the last sample, t = {t_last:g} s",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.06, 0.98))
    out.update(limits=limits, exaggeration=exag, box_aspect=box)
    return fig, out


def plot_3d(run_dir, png, dpi: float = DPI) -> dict:
    """Draw ``view3d.png``; returns ``{id: (x, y, altitude)}`` of the plotted paths."""
    fig, out = draw_3d(run_dir, dpi)
    fig.savefig(png, dpi=dpi)
    plt.close(fig)
    return out["paths"]


def distances(traj: pd.DataFrame, sc: Scenario) -> tuple[dict, dict]:
    """Per (UAV, target): centre distance, and per (UAV, obstacle): surface clearance, at every log sample."""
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
                dist[(u.id, oid)] = (gu.t_s.to_numpy()[:n], np.linalg.norm(pu[:n] - po[:n], axis=1))
            else:
                Qo = o.shape.shape()
                clear[(u.id, oid)] = (gu.t_s.to_numpy()[:n],
                                      np.array([clearance(pu[i], Qu, po[i], Qo) for i in range(n)]))
    return dist, clear


def unwrap_heading(heading_deg, setpoint_deg) -> tuple[np.ndarray, np.ndarray]:
    """Heading unwrapped (continuous, deg) and its setpoint on the same branch (within 180 deg of it).

    Both series are then free of the +/-180 deg wrap, and a setpoint is drawn beside the output
    it commands instead of 360 deg away from it.
    """
    h = np.degrees(np.unwrap(np.radians(np.asarray(heading_deg, dtype=float))))
    r = np.asarray(setpoint_deg, dtype=float)
    return h, h + (np.mod(r - h + 180.0, 360.0) - 180.0)


def draw_time(run_dir, dpi: float = 90):
    """The time plots; returns ``(figure, facts)`` (facts as :func:`plot_time`'s)."""
    traj, _, summary, sc = load_run(run_dir)
    colors = scenario_colors(sc)
    pred_path = Path(run_dir) / "predictions.csv"
    pred = pd.read_csv(pred_path) if pred_path.is_file() else None
    # IMM mode probabilities (p_mode_<name> columns, empty for a single-model estimator): a panel of their own
    mode_cols = [] if pred is None else [c for c in pred.columns if c.startswith("p_mode_") and pred[c].notna().any()]
    n_ax = 7 if mode_cols else 6
    fig, ax = plt.subplots(n_ax, 1, figsize=(10, 16 + 2.5 * (n_ax - 6)), sharex=True, dpi=dpi)
    dist, clear = distances(traj, sc)
    tgt = sc.targets[0]
    target_ls = {o.id: ls for o, ls in zip(sc.targets, ["-", "--", "-.", ":"] * len(sc.targets))}
    for (uid, tid), (t, d) in dist.items():
        ax[0].plot(t, d, color=colors[uid], ls=target_ls[tid], label=uid if len(sc.targets) == 1 else f"{uid} to {tid}")
    thr = float(max(np.max(o.shape.semi_axes_m) for o in sc.targets) + max(np.max(u.safety.semi_axes_m)
                                                                             for u in sc.uavs))
    ax[0].axhline(thr, color="k", lw=0.8, ls="--", label="interception (radii)")
    ax[0].set_ylabel(f"distance to {tgt.id} [m]" if len(sc.targets) == 1 else "distance to target [m]")
    ax[0].set_yscale("log")  # the approach and the interception on one axis
    ax[0].set_ylim(bottom=0.25 * thr)
    obstacle_ls = {o.id: ls for o, ls in zip(sc.obstacles, ["-", "--", "-.", ":"] * len(sc.obstacles))}
    for (uid, oid), (t, c) in clear.items():
        ax[1].plot(t, c, color=colors[uid], ls=obstacle_ls[oid], label=f"{uid} to {oid}")
    ax[1].axhline(0.0, color="k", lw=0.8, ls="--", label="contact")
    ax[1].set_ylabel("clearance to obstacle [m]")
    out = {"distance": dist, "clearance": clear, "sigma": {}, "heading": {}, "modes": {}}
    panels = (("speed_xy_mps", "r_speed_mps", "horizontal speed [m/s]"),
              ("heading_deg", "r_heading_deg", "heading, unwrapped [deg]"),
              ("z_m", "r_z_m", "altitude [m]"))
    for a, (y, r, lab) in zip(ax[2:5], panels):
        for u in sc.uavs:
            g = traj[traj.id == u.id]
            c = colors[u.id]
            if y == "heading_deg":
                yv, rv = unwrap_heading(g[y], g[r])
                out["heading"][u.id] = (g.t_s.to_numpy(), yv, rv)
            elif y == "z_m":
                yv, rv = -g[y].to_numpy(), -g[r].to_numpy()
            else:
                yv, rv = g[y].to_numpy(), g[r].to_numpy()
            a.plot(g.t_s, yv, color=c, label=f"{u.id} output")
            a.step(g.t_s, rv, where="post", color=c, lw=0.8, ls="--", label=f"{u.id} setpoint")
        a.set_ylabel(lab)
    if out["heading"]:
        lo = min(min(np.nanmin(h), np.nanmin(r)) for _, h, r in out["heading"].values())
        hi = max(max(np.nanmax(h), np.nanmax(r)) for _, h, r in out["heading"].values())
        if hi - lo > 300.0:  # several turns: mark the whole turns so that one direction reads the same
            for k in range(int(np.ceil(lo / 360.0)), int(np.floor(hi / 360.0)) + 1):
                ax[3].axhline(360.0 * k, color="0.6", lw=0.6, ls=":")
        if lo < -180.0 or hi > 180.0:
            ax[3].set_title("unwrapped: a turn through south keeps going (+/-360 deg is the same direction)",
                            fontsize=8, loc="left")
    if pred is not None and len(pred):
        hp = int(pred.tau.max())
        last = pred[pred.tau == hp]
        for (uid, oid), g in last.groupby(["uav_id", "object_id"]):
            s = np.hypot(g.sigma_x_m, g.sigma_y_m)
            ax[5].plot(g.t_s, s, color=colors.get(uid, "0.3"), ls="-" if oid in target_ls else ":",
                       label=f"{uid}: {oid}")
            out["sigma"][(uid, oid)] = (g.t_s.to_numpy(), s.to_numpy())
        ax[5].set_ylabel(f"predicted horizontal sigma\n{hp} steps ahead [m]")
        ax[5].set_title("UAVs that share the same measurements have the same tracks: their lines overlap",
                        fontsize=8, loc="left")
    if mode_cols:
        now = pred[pred.tau == 0]
        mode_ls = dict(zip(mode_cols, ["-", "--", "-.", ":"] * len(mode_cols)))
        for (uid, oid), g in now.groupby(["uav_id", "object_id"]):
            for c in mode_cols:
                if g[c].notna().any():
                    ax[6].plot(g.t_s, g[c], color=colors.get(uid, "0.3"), ls=mode_ls[c], lw=1.0,
                               label=f"{uid}: {oid}, {c[len('p_mode_'):]}")
                    out["modes"][(uid, oid, c[len("p_mode_"):])] = (g.t_s.to_numpy(), g[c].to_numpy())
        ax[6].set_ylim(-0.03, 1.03)
        ax[6].set_ylabel("IMM mode probability")
    ax[-1].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle(f"{summary['scenario']}: {summary['status']}" + ("" if sc.cooperation else ", no cooperation"))
    fig.tight_layout()
    return fig, out


def plot_time(run_dir, png, dpi: float = 90) -> dict:
    fig, out = draw_time(run_dir, dpi)
    fig.savefig(png, dpi=dpi)
    plt.close(fig)
    return out


def plot_run(run_dir) -> list[Path]:
    """Every figure into the run folder (``mismatch.png`` when the run logged its plans)."""
    from flightsim.study.mismatch_plots import plot_mismatch

    d = Path(run_dir)
    outs = [d / "plan.png", d / "view3d.png", d / "time.png"]
    plot_plan(d, outs[0])
    plot_3d(d, outs[1])
    plot_time(d, outs[2])
    if (d / "plans.csv").is_file():
        outs.append(d / "mismatch.png")
        plot_mismatch(d, outs[-1])
    return outs
