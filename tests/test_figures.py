"""Figures that do not mislead: what the plan, 3-D, time, compare and identification figures draw.

Each test reads facts back from the drawn matplotlib Figure (artists tagged with gids, titles,
axis limits, label boxes) or from the arrays the drawing functions return.
"""

import math
import shutil
from itertools import combinations
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_rgba

from flightsim.geometry.ellipsoid import Ellipsoid
from flightsim.identification.data import Record
from flightsim.identification.model import load_model
from flightsim.mission.runner import Mission
from flightsim.mission.scenario import load_scenario
from flightsim.study import mission_plots as mp
from flightsim.study.compare import draw_overlay, plot_overlay
from flightsim.study.plots import draw_identification
from flightsim.study.style import OBSTACLE_COLOR, TARGET_COLOR, UAV_COLORS, scenario_colors

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Paper case 1 (no cooperation) and 2 (cooperation), flown once for the module (about 4 s),
    and a copy of case 2 cut at 100 s, as an interrupted run leaves it."""
    base = tmp_path_factory.mktemp("figruns")
    out = {}
    for c in (1, 2):
        d = base / f"case{c}"
        Mission(load_scenario(ROOT / f"scenarios/paper-case-{c}.toml")).run(d, progress=False)
        out[c] = d
    cut = base / "cut"
    shutil.copytree(out[2], cut)
    traj = pd.read_csv(cut / "trajectories.csv")
    traj[traj.t_s <= 100.0].to_csv(cut / "trajectories.csv", index=False)
    ev = pd.read_csv(cut / "events.csv", keep_default_na=False)
    ev[ev.t_s <= 100.0].to_csv(cut / "events.csv", index=False)
    out["cut"] = cut
    return out


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _patches(fig, gid_prefix):
    return [p for a in fig.axes for p in a.patches if (p.get_gid() or "").startswith(gid_prefix)]


def _line_color(fig, gid):
    lines = [ln for a in fig.axes for ln in a.lines if ln.get_gid() == gid]
    assert len(lines) == 1, gid
    return to_rgba(lines[0].get_color())


# --- snapshots ------------------------------------------------------------------------------------------------


def test_snapshots_only_at_times_the_run_reached(runs):
    traj = pd.read_csv(runs[2] / "trajectories.csv")
    shown, t_end = mp.snapshot_times(traj)
    assert t_end < 200.0 and shown == [80.0, 120.0]
    assert mp.snapshot_times(traj[traj.t_s <= 100.0]) == ([80.0], 100.0)
    assert mp.snapshot_times(traj[traj.t_s <= 60.0]) == ([60.0], 60.0)  # none reached: the last sample
    for run, want in ((runs[2], [80.0, 120.0]), (runs["cut"], [80.0])):
        fig, out = mp.draw_plan(run)
        title = fig.axes[0].get_title()
        assert out["snapshot_times"] == want
        assert {t for t, *_ in out["snapshots"]} == set(want)
        assert all(t <= out["t_end"] for t, *_ in out["snapshots"])
        assert "200" not in title.splitlines()[1].split("(")[0]  # only the drawn snapshots are listed
        assert "120" not in title or 120.0 in want
        # one sensor range per UAV and snapshot
        assert len(_patches(fig, "sensor-range")) == 2 * len(want)


# --- labels ---------------------------------------------------------------------------------------------------


def _overlap(a, b):
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w > 0.5 and h > 0.5


@pytest.mark.parametrize("case", [1, 2])
def test_plan_labels_do_not_collide(runs, case):
    fig, out = mp.draw_plan(runs[case])
    texts = out["labels"]
    assert any("intercepts" in t.get_text() for t in texts) and any(t.get_text() == "80 s" for t in texts)
    boxes = mp.label_boxes(fig, texts)
    clashes = [(texts[i].get_text(), texts[j].get_text()) for i, j in combinations(range(len(boxes)), 2)
               if _overlap(boxes[i], boxes[j])]
    assert not clashes
    # no label covers a labelled point (its own or another's)
    anchors = fig.axes[0].transData.transform(np.array([t.xy for t in texts]))
    for b in boxes:
        assert not np.any((anchors[:, 0] > b[0]) & (anchors[:, 0] < b[2]) & (anchors[:, 1] > b[1])
                          & (anchors[:, 1] < b[3]))
    axbox = fig.axes[0].get_window_extent()
    assert all(b[0] >= axbox.x0 - 1 and b[2] <= axbox.x1 + 1 and b[1] >= axbox.y0 - 1 and b[3] <= axbox.y1 + 1
               for b in boxes)


def test_label_placer_separates_labels_at_one_point():
    fig, ax = plt.subplots(figsize=(4, 4), dpi=80)
    ax.plot([0, 10], [0, 10])
    placer = mp.LabelPlacer(ax)
    for k in range(6):
        placer.add(f"label {k} at the same point", (5.0, 5.0), fontsize=7)
    boxes = mp.label_boxes(fig, placer.place())
    assert not [1 for a, b in combinations(boxes, 2) if _overlap(a, b)]


# --- headings -------------------------------------------------------------------------------------------------


def test_unwrap_heading_keeps_setpoint_on_the_output_branch():
    h, r = mp.unwrap_heading([170.0, 179.0, -179.0, -170.0], [175.0, -178.0, -175.0, 180.0])
    np.testing.assert_allclose(h, [170.0, 179.0, 181.0, 190.0])
    np.testing.assert_allclose(r, [175.0, 182.0, 185.0, 180.0])


def test_time_plot_heading_has_no_wrap_jumps(runs, tmp_path):
    traj = pd.read_csv(runs[2] / "trajectories.csv")
    raw = traj[traj.id == "uav1"].heading_deg.to_numpy()
    assert np.abs(np.diff(raw)).max() > 300.0  # the CSV does wrap: uav1 turns through south
    out = mp.plot_time(runs[2], tmp_path / "time.png")
    for uid, (t, h, r) in out["heading"].items():
        g = traj[traj.id == uid]
        np.testing.assert_array_equal(t, g.t_s.to_numpy())
        assert np.abs(np.diff(h)).max() < 30.0, uid  # a 0.1 s sample turns a few degrees, never 360
        assert np.abs(np.diff(r)).max() < 180.0, uid
        assert np.abs(r - h).max() <= 180.0
        # the same directions as logged
        np.testing.assert_allclose(np.mod(h - g.heading_deg.to_numpy() + 180, 360) - 180, 0.0, atol=1e-9)
        np.testing.assert_allclose(np.mod(r - g.r_heading_deg.to_numpy() + 180, 360) - 180, 0.0, atol=1e-9)
    # the heading panel plots those arrays
    fig, _ = mp.draw_time(runs[2])
    ax = fig.axes[3]
    ys = [ln.get_ydata() for ln in ax.lines if ln.get_label().startswith("uav")]
    assert ys and all(np.abs(np.diff(np.asarray(y, dtype=float))).max() < 180.0 for y in ys)
    assert out["sigma"]  # the predictions.csv panel is still drawn


# --- colours --------------------------------------------------------------------------------------------------


def test_one_colour_per_object_kind_in_every_figure(runs):
    sc = load_scenario(runs[2] / "paper-case-2.toml")
    colors = scenario_colors(sc)
    assert colors["target"] == TARGET_COLOR and colors["obstacle"] == OBSTACLE_COLOR
    assert [colors[u.id] for u in sc.uavs] == list(UAV_COLORS[:2])
    assert len({to_rgba(c) for c in colors.values()}) == len(colors)
    want = {k: to_rgba(c) for k, c in colors.items()}
    plan, _ = mp.draw_plan(runs[2])
    overlay, facts = draw_overlay([runs[1], runs[2]])
    view, _ = mp.draw_3d(runs[2])
    time, _ = mp.draw_time(runs[2])
    for oid, c in want.items():
        assert _line_color(plan, f"path:{oid}") == c, oid
        for run in ("case1", "case2"):
            assert _line_color(overlay, f"path:{run}:{oid}") == c, (run, oid)
        assert [to_rgba(ln.get_color()) for ln in view.axes[0].lines if ln.get_label() == oid] == [c], oid
    for u in sc.uavs:
        lines = [ln for ln in time.axes[0].lines if ln.get_label() == u.id]
        assert [to_rgba(ln.get_color()) for ln in lines] == [want[u.id]]
    assert facts["colors"]["case1"] == facts["colors"]["case2"] == colors


# --- 3-D view -------------------------------------------------------------------------------------------------


def test_3d_view_true_scale_with_ellipsoids(runs):
    sc = load_scenario(runs[2] / "paper-case-2.toml")
    fig, out = mp.draw_3d(runs[2])
    ax = fig.axes[0]
    traj = pd.read_csv(runs[2] / "trajectories.csv")
    alt = -traj.z_m.to_numpy()
    assert alt.max() - alt.min() < 10.0  # the paths alone span a few metres ...
    lo, hi = ax.get_zlim()
    assert hi - lo >= 600.0 - 1e-6  # ... the axis spans the obstacle's 600 m, not 3 m
    assert lo <= alt.min() and hi >= alt.max()
    assert out["exaggeration"] == 1.0 and "true scale" in ax.get_zlabel() and "true scale" in ax.get_title()
    spans = [ax.get_xlim()[1] - ax.get_xlim()[0], ax.get_ylim()[1] - ax.get_ylim()[0], hi - lo]
    box = ax.get_box_aspect()
    np.testing.assert_allclose(box / box[0], np.array(spans) / spans[0], rtol=1e-6)
    # one ellipsoid per object, at its last logged position, with its semi-axes
    assert set(out["ellipsoids"]) == {"target", "obstacle"}
    for o in sc.targets + sc.obstacles:
        E, N, A = out["ellipsoids"][o.id]
        last = traj[(traj.id == o.id)].iloc[-1]
        np.testing.assert_allclose([E.mean(), N.mean()], [last.y_m, last.x_m], atol=0.05 * o.shape.semi_axes_m[0])
        np.testing.assert_allclose(A.max() - A.min(), 2 * o.shape.semi_axes_m[2], rtol=1e-6)
    assert len([c for c in ax.collections if (c.get_gid() or "").startswith("ellipsoid:")]) == 2


def test_3d_view_states_its_vertical_exaggeration(runs):
    fig, out = mp.draw_3d(runs[2], max_box_ratio=1.0)  # ask for a tall box: the vertical must be stretched
    ax = fig.axes[0]
    k = out["exaggeration"]
    assert k > 1.0 and f"x{k:g}" in ax.get_zlabel() and f"x{k:g}" in ax.get_title()
    lo, hi = ax.get_zlim()
    box = ax.get_box_aspect()
    xspan = ax.get_xlim()[1] - ax.get_xlim()[0]
    np.testing.assert_allclose(box[2] / box[0], k * (hi - lo) / xspan, rtol=1e-6)


# --- communication --------------------------------------------------------------------------------------------


def test_no_communication_drawing_without_cooperation(runs):
    fig1, _ = mp.draw_plan(runs[1])
    assert not _patches(fig1, "comm-range")
    assert not [t for t in fig1.axes[0].get_legend().get_texts() if "communication" in t.get_text()]
    assert "no cooperation" in fig1.axes[0].get_title()
    fig2, out = mp.draw_plan(runs[2])
    assert len(_patches(fig2, "comm-range")) == 2 * len(out["snapshot_times"])
    assert [t for t in fig2.axes[0].get_legend().get_texts() if "communication" in t.get_text()]


# --- compare --------------------------------------------------------------------------------------------------


def test_compare_shows_obstacle_extents_and_time_marks(runs, tmp_path):
    fig, out = draw_overlay([runs[1], runs[2]])
    ticks = out["tick_times_s"]
    assert ticks and all(t > 0 for t in ticks) and np.allclose(np.diff(ticks), ticks[0])
    t_end = {r: float(pd.read_csv(runs[c] / "trajectories.csv").t_s.max()) for r, c in (("case1", 1), ("case2", 2))}
    for run in ("case1", "case2"):
        for uid in ("uav1", "uav2"):
            tt, xs, _ys = out["ticks"][(run, uid)]
            assert list(tt) == [t for t in ticks if t <= t_end[run]]
            g = pd.read_csv(runs[int(run[-1])] / "trajectories.csv")
            g = g[g.id == uid]
            for t, x in zip(tt, xs):
                assert x == g.x_m.to_numpy()[np.argmin(np.abs(g.t_s.to_numpy() - t))]
    # the obstacle moved the same way in both runs: its extent drawn once per mark
    sc = load_scenario(runs[2] / "paper-case-2.toml")
    ext = _patches(fig, "extent:")
    assert len(ext) == len([t for t in ticks if t <= max(t_end.values())]) == len(out["extents"])
    r = sc.obstacles[0].shape.semi_axes_m
    for p in ext:
        assert math.isclose(p.width, 2 * r[1]) and math.isclose(p.height, 2 * r[0])
    # time labels on the marks, none colliding
    texts = out["labels"]
    assert {t.get_text() for t in texts} >= {f"{t:g} s" for t in ticks[:3]}
    boxes = mp.label_boxes(fig, texts)
    assert not [1 for a, b in combinations(boxes, 2) if _overlap(a, b)]
    facts = plot_overlay([runs[1], runs[2]], tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 10_000 and "labels" not in facts


def test_extent_is_the_horizontal_projection_of_a_turned_ellipsoid():
    # 450 x 150 m in plan, turned 40 deg from north toward east: the long axis 50 deg above the east axis
    w, h, angle = mp.ellipse_xy(Ellipsoid(np.array([450.0, 150.0, 120.0]), np.radians([0.0, 0.0, 40.0])).shape())
    assert (round(w, 6), round(h, 6)) == (900.0, 300.0)
    assert math.isclose(angle % 180.0, 50.0)
    # pitched up 90 deg, the body z axis lies horizontal: the shadow is 120 m wide along north
    w, h, angle = mp.ellipse_xy(Ellipsoid(np.array([450.0, 150.0, 120.0]), np.radians([0.0, 90.0, 0.0])).shape())
    assert (round(w, 6), round(h, 6)) == (300.0, 240.0) and math.isclose(angle % 180.0, 0.0, abs_tol=1e-9)


# --- identification -------------------------------------------------------------------------------------------


def _record(name, z0, heading0):
    t = np.arange(0.0, 200.0, 2.0)
    u = np.column_stack([np.where(t < 50, 22.0, 25.0), np.full_like(t, math.radians(heading0)),
                         np.where(t < 100, z0, z0 - 20.0)])
    y = u + 0.1 * np.sin(t)[:, None]
    return Record(f"{name}.csv", "", 2.0, t, u, y, 0)


def test_identification_has_one_altitude_panel_per_record():
    model = load_model(ROOT / "identification/uav.json")
    est, val1, val2 = _record("est", -400.0, 0.0), _record("val", -400.0, 30.0), _record("trim", -800.0, -135.0)
    fig = draw_identification(model, [est], [(val1, 0), (val2, 0)])
    by_gid = {a.get_gid(): a for a in fig.axes if a.get_gid()}
    alt = [by_gid[f"altitude:{k}"] for k in ("estimation:0", "validation:0", "validation:1")]
    assert len({id(a) for a in alt}) == 3
    for a, rec in zip(alt, (est, val1, val2)):
        lo, hi = a.get_ylim()
        want = (-rec.u[:, 2].max(), -rec.u[:, 2].min())  # altitude up
        assert lo <= want[0] and hi >= want[1]
        assert hi - lo < 3 * (want[1] - want[0])  # each record on its own scale: the 20 m step fills it
    assert "trim" in fig.axes[2].get_title(loc="left")
