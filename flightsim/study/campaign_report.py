"""Statistics and figures of a finished campaign (``flightsim campaign report DIR``).

Per sweep point (base scenario x swept values): runs, % completed, collisions, mission
time over the completed runs (mean, median, 5/95 % quantiles and a bootstrap 95 %
confidence interval of the mean, seeded so that the report is the same every time), the
smallest clearance and each UAV's interception time. Written as ``DIR/report.csv``, drawn
in ``DIR/report.png`` and summed up in ``DIR/report.txt``, which also lists the failed runs
and the extreme ones (longest mission, smallest clearance) with their folders.

With two or more base scenarios, runs are also paired by sweep values and replicate, and
each scenario's mission time is compared with the first's (``paper-case-2`` against
``paper-case-1``: is cooperation shorter in every pair, by how much).
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from flightsim.errors import InputError

#: Seed of the bootstrap resampling: the report of a campaign is the same every time.
BOOTSTRAP_SEED = 20080101
BOOTSTRAP_RESAMPLES = 4999


@dataclass(frozen=True, slots=True)
class Report:
    table: pd.DataFrame  # report.csv
    pairs: pd.DataFrame  # paired comparisons of the base scenarios (empty with one scenario)
    text: str  # report.txt
    figure: Path | None


def _ci_mean(x: np.ndarray) -> tuple[float, float]:
    """Bootstrap 95 % CI of the mean (BCa, percentile if BCa is degenerate); NaN below two values."""
    from scipy.stats import bootstrap

    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = bootstrap((x,), np.mean, confidence_level=0.95, n_resamples=BOOTSTRAP_RESAMPLES, method=method,
                            rng=np.random.default_rng(BOOTSTRAP_SEED))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(lo) and math.isfinite(hi):
            return lo, hi
    return math.nan, math.nan


def _r(v: float, nd: int = 3) -> float:
    return round(float(v), nd) if v is not None and math.isfinite(v) else math.nan


def load_campaign_dir(d: Path) -> tuple[dict, pd.DataFrame]:
    for name in ("campaign.json", "campaign.csv"):
        if not (d / name).is_file():
            raise InputError(str(d), None, f"not a campaign folder (no {name}; write one with flightsim campaign run)")
    try:
        plan = json.loads((d / "campaign.json").read_text())
    except ValueError as exc:
        raise InputError(str(d / "campaign.json"), None, f"not valid JSON: {exc}") from None
    axes = [a["path"] for a in plan["axes"]]
    # The swept values are labels here: read them as text, exactly as campaign.csv wrote them.
    df = pd.read_csv(d / "campaign.csv", dtype={**{a: str for a in axes}, "scenario": str, "run_id": str,
                                                 "status": str, "reason": str}, keep_default_na=False,
                     na_values={c: [""] for c in ("mission_time_s", "collisions")})
    for c in df.columns:
        if c.endswith(("_s", "_m", "_deg")) or c in ("collisions", "uav_collisions"):
            df[c] = pd.to_numeric(df[c], errors="coerce")
    return plan, df


def _point_label(keys: tuple, axes: list[str]) -> str:
    parts = [str(keys[0])] + [f"{a.split('.')[-1]}={v}" for a, v in zip(axes, keys[1:])]
    return " ".join(parts)


def point_table(plan: dict, df: pd.DataFrame) -> pd.DataFrame:
    axes = [a["path"] for a in plan["axes"]]
    uavs = plan["uav_ids"]
    rows = []
    for keys, g in df.groupby(["scenario", *axes], sort=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        done = g[g.status == "completed"]
        t = done.mission_time_s.dropna().to_numpy(float)
        lo, hi = _ci_mean(t)
        clear_cols = [f"{u}_min_clearance_m" for u in uavs if f"{u}_min_clearance_m" in g]
        clear = g[clear_cols].min(axis=1).dropna().to_numpy(float) if clear_cols else np.zeros(0)
        row = {"scenario": keys[0], **dict(zip(axes, keys[1:])), "n_runs": len(g),
               "completed_pct": _r(100.0 * len(done) / len(g), 2),
               "timeout": int((g.status == "timeout").sum()), "failed": int((g.status == "failed").sum()),
               "collisions": int(g.collisions.fillna(0).sum()),
               "runs_with_collisions": int((g.collisions.fillna(0) > 0).sum())}
        if "uav_collisions" in g:
            row["uav_collisions"] = int(g.uav_collisions.fillna(0).sum())
        row.update({
            "mission_time_mean_s": _r(t.mean()) if t.size else math.nan,
            "mission_time_ci95_low_s": _r(lo), "mission_time_ci95_high_s": _r(hi),
            "mission_time_median_s": _r(np.median(t)) if t.size else math.nan,
            "mission_time_p05_s": _r(np.quantile(t, 0.05)) if t.size else math.nan,
            "mission_time_p95_s": _r(np.quantile(t, 0.95)) if t.size else math.nan,
            "min_clearance_min_m": _r(clear.min()) if clear.size else math.nan,
            "min_clearance_median_m": _r(np.median(clear)) if clear.size else math.nan,
        })
        for u in uavs:
            it = g.get(f"{u}_intercept_time_s")
            it = it.dropna().to_numpy(float) if it is not None else np.zeros(0)
            cl = g.get(f"{u}_min_clearance_m")
            cl = cl.dropna().to_numpy(float) if cl is not None else np.zeros(0)
            row[f"{u}_intercept_time_mean_s"] = _r(it.mean()) if it.size else math.nan
            row[f"{u}_intercept_time_max_s"] = _r(it.max()) if it.size else math.nan
            row[f"{u}_min_clearance_min_m"] = _r(cl.min()) if cl.size else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _pair_diffs(plan: dict, df: pd.DataFrame) -> list[tuple[str, str, tuple, int, np.ndarray]]:
    """(scenario, reference, swept values, pairs, mission-time differences of the pairs both completed)."""
    axes = [a["path"] for a in plan["axes"]]
    scen = list(dict.fromkeys(df.scenario))
    out = []
    if len(scen) < 2:
        return out
    key = [*axes, "replicate"]
    ref = df[df.scenario == scen[0]].set_index(key)
    for other in scen[1:]:
        o = df[df.scenario == other].set_index(key)
        j = ref[["mission_time_s", "status"]].merge(o[["mission_time_s", "status"]], how="inner", left_index=True,
                                                    right_index=True, suffixes=("_ref", "_other"))
        j = j.reset_index()
        for keys, g in (j.groupby(axes, sort=False) if axes else [((), j)]):
            keys = keys if isinstance(keys, tuple) else (keys,)
            both = g[(g.status_ref == "completed") & (g.status_other == "completed")]
            out.append((other, scen[0], keys, len(g),
                        (both.mission_time_s_other - both.mission_time_s_ref).to_numpy(float)))
    return out


def paired(plan: dict, df: pd.DataFrame) -> pd.DataFrame:
    """Each later base scenario against the first, pair by pair (same swept values, same replicate)."""
    axes = [a["path"] for a in plan["axes"]]
    diffs = _pair_diffs(plan, df)
    rows = []
    for other in dict.fromkeys(x[0] for x in diffs):
        mine = [x for x in diffs if x[0] == other]
        total = ("all",) * len(axes), sum(x[3] for x in mine), np.concatenate([x[4] for x in mine])
        for keys, n, diff in ([total] if axes else []) + [(x[2], x[3], x[4]) for x in mine]:
            lo, hi = _ci_mean(diff)
            rows.append({"scenario": other, "against": mine[0][1], **dict(zip(axes, keys)), "pairs": n,
                         "pairs_both_completed": len(diff), "shorter": int((diff < 0).sum()),
                         "equal": int((diff == 0).sum()), "longer": int((diff > 0).sum()),
                         "difference_mean_s": _r(diff.mean()) if diff.size else math.nan,
                         "difference_ci95_low_s": _r(lo), "difference_ci95_high_s": _r(hi),
                         "difference_min_s": _r(diff.min()) if diff.size else math.nan,
                         "difference_max_s": _r(diff.max()) if diff.size else math.nan})
    return pd.DataFrame(rows)


def _figure(plan: dict, df: pd.DataFrame, table: pd.DataFrame, pairs: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = [a["path"] for a in plan["axes"]]
    uavs = plan["uav_ids"]
    groups = list(df.groupby(["scenario", *axes], sort=False))
    labels = [_point_label(k if isinstance(k, tuple) else (k,), axes).replace(" ", "\n") for k, _ in groups]
    w = max(3.6, 0.75 * len(groups) + 1.2)  # room for each sweep point's label
    if pairs.empty:
        fig, ax = plt.subplots(1, 3, figsize=(3 * w, 3.8), dpi=90)
    else:  # 2 x 2: the paired differences get a panel as wide as the others
        fig, axs = plt.subplots(2, 2, figsize=(2 * w, 7.2), dpi=90)
        ax = axs.ravel()
    pos = np.arange(1, len(groups) + 1)
    times = [g[g.status == "completed"].mission_time_s.dropna().to_numpy(float) for _, g in groups]
    clear_cols = [f"{u}_min_clearance_m" for u in uavs]
    clears = [g[[c for c in clear_cols if c in g]].min(axis=1).dropna().to_numpy(float) for _, g in groups]
    for a, data, title, unit in ((ax[0], times, "Mission time (completed runs)", "s"),
                                 (ax[1], clears, "Smallest clearance to an obstacle", "m")):
        shown = [d if d.size else np.array([np.nan]) for d in data]
        a.boxplot(shown, positions=pos, widths=0.6, showfliers=True, flierprops={"markersize": 3})
        a.set_xticks(pos, labels, fontsize=7)
        a.set_title(title, fontsize=9)
        a.set_ylabel(unit)
        a.grid(axis="y", alpha=0.3)
    ax[1].axhline(0.0, color="C3", lw=0.8)
    ok = table.completed_pct.to_numpy() * table.n_runs.to_numpy() / 100.0
    ax[2].bar(pos, ok, color="C2", label="completed")
    ax[2].bar(pos, table.timeout, bottom=ok, color="C1", label="timeout")
    ax[2].bar(pos, table.failed, bottom=ok + table.timeout, color="C3", label="failed")
    coll = table.runs_with_collisions.to_numpy()
    for p, c, n in zip(pos, coll, table.n_runs):
        ax[2].text(p, n, f"{c} coll." if c else "0 coll.", ha="center", va="bottom", fontsize=7)
    ax[2].set_xticks(pos, labels, fontsize=7)
    ax[2].set_title("Runs by outcome (collisions above)", fontsize=9)
    ax[2].set_ylim(0, 1.3 * max(table.n_runs))
    ax[2].legend(fontsize=7, loc="upper center", ncol=3, frameon=False)
    diffs = _pair_diffs(plan, df)
    if diffs:
        data = [x[4] if x[4].size else np.array([np.nan]) for x in diffs]
        lab = ["\n".join([x[0], *(f"{a.split('.')[-1]}={v}" for a, v in zip(axes, x[2]))]) for x in diffs]
        pp = np.arange(1, len(data) + 1)
        ax[3].boxplot(data, positions=pp, widths=0.6, flierprops={"markersize": 3})
        ax[3].axhline(0.0, color="0.3", lw=0.8)
        ax[3].set_xticks(pp, lab, fontsize=7)
        ax[3].set_ylabel("s")
        ax[3].set_title(f"Paired mission time minus {diffs[0][1]}'s", fontsize=9)
        ax[3].grid(axis="y", alpha=0.3)
    fig.suptitle(f"Campaign {plan['name']}: {len(df)} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.1f}"
    return str(v)


def report(run_dir: str | Path, plot: bool = True, n_extreme: int = 3) -> Report:
    """Write ``report.csv``, ``report.txt`` and (with ``plot``) ``report.png`` into a campaign folder."""
    d = Path(run_dir)
    plan, df = load_campaign_dir(d)
    axes = [a["path"] for a in plan["axes"]]
    table = point_table(plan, df)
    table.to_csv(d / "report.csv", index=False, lineterminator="\n")
    pairs = paired(plan, df)
    if not pairs.empty:
        pairs.to_csv(d / "report-pairs.csv", index=False, lineterminator="\n")
    lines = [f"campaign {plan['name']}: {len(df)} runs in {d}",
             (f"{(df.status == 'completed').sum()} completed, {(df.status == 'timeout').sum()} timeout, "
             f"{(df.status == 'failed').sum()} failed; collisions {int(df.collisions.fillna(0).sum())} in "
             f"{int((df.collisions.fillna(0) > 0).sum())} run(s)"), ""]
    head = ["point", "n", "done%", "coll", "mean_s", "ci95_s", "median_s", "p05-p95_s", "min_clear_m"]
    body = []
    for _, r in table.iterrows():
        label = _point_label((r.scenario, *(r[a] for a in axes)), axes)
        body.append([label, _fmt(r.n_runs), _fmt(r.completed_pct), _fmt(r.collisions), _fmt(r.mission_time_mean_s),
                     f"[{_fmt(r.mission_time_ci95_low_s)}, {_fmt(r.mission_time_ci95_high_s)}]",
                     _fmt(r.mission_time_median_s), f"{_fmt(r.mission_time_p05_s)}-{_fmt(r.mission_time_p95_s)}",
                     _fmt(r.min_clearance_min_m)])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    if not pairs.empty:
        lines += ["", "paired by sweep values and replicate (both runs completed):"]
        for _, p in pairs.iterrows():
            where = ", ".join(f"{a} = {p[a]}" for a in axes if p[a] != "all") or "all"
            lines.append(f"  {p.scenario} vs {p.against} ({where}): shorter in {p.shorter}/{p.pairs_both_completed} "
                         f"(of {p.pairs} pairs), "
                         f"longer in {p.longer}, mean difference {_fmt(p.difference_mean_s)} s "
                         f"[{_fmt(p.difference_ci95_low_s)}, {_fmt(p.difference_ci95_high_s)}], range "
                         f"{_fmt(p.difference_min_s)} to {_fmt(p.difference_max_s)} s")
    failed = df[df.status == "failed"]
    lines += ["", f"failed runs: {len(failed)}"]
    lines += [f"  {r.run_id} ({r.scenario}): {r.reason}  -> {d / 'runs' / r.run_id}" for _, r in failed.iterrows()]
    lines += ["", f"extreme runs (replay with flightsim plot {d / 'runs'}/<run_id>):"]
    clear_cols = [f"{u}_min_clearance_m" for u in plan["uav_ids"] if f"{u}_min_clearance_m" in df]
    dfc = df.assign(_clear=df[clear_cols].min(axis=1) if clear_cols else np.nan)
    for keys, g in dfc.groupby(["scenario", *axes], sort=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        label = _point_label(keys, axes)
        done = g[g.status == "completed"].dropna(subset=["mission_time_s"])
        for _, r in done.sort_values(["mission_time_s", "run_id"], ascending=[False, True]).head(n_extreme).iterrows():
            lines.append(f"  {label}: longest mission {r.mission_time_s:.1f} s  {d / 'runs' / r.run_id}")
        for _, r in g.dropna(subset=["_clear"]).sort_values(["_clear", "run_id"]).head(n_extreme).iterrows():
            lines.append(f"  {label}: smallest clearance {r._clear:.1f} m  {d / 'runs' / r.run_id}")
    fig = _figure(plan, df, table, pairs, d / "report.png") if plot else None
    lines += ["", f"-> {d / 'report.csv'}" + (f", {fig}" if fig else "")]
    text = "\n".join(lines)
    (d / "report.txt").write_text(text + "\n")
    return Report(table, pairs, text, fig)
