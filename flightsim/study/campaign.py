"""Campaigns: Monte Carlo runs and parameter sweeps over scenarios (``flightsim campaign run``).

A campaign file (TOML, format in ``scenarios/campaigns/README.md``) names one or more base
scenarios, ``[[sweep]]`` axes over scenario fields by dotted path, and ``replicates`` seeds
per sweep point. :func:`load_campaign` expands the Cartesian product (base scenario x axes
x replicates) into one scenario text per run, derives every run's seed from the campaign
seed with :class:`numpy.random.SeedSequence`, and validates every expanded scenario with
:func:`~flightsim.mission.scenario.load_scenario` before anything runs.

:func:`run_campaign` flies the runs serially in this process (``workers=0``), on a Dask
``LocalCluster`` or on an existing Dask cluster (see :mod:`flightsim.study.campaign_worker`
for how each run is isolated), then writes::

    DIR/campaign.json       the expanded plan: parameters, seeds, scenario hashes, versions
    DIR/campaign.csv        one row per run, sorted by run id, no wall-clock figures
    DIR/campaign-wall.csv   the wall-clock figures of the same runs (they differ run to run)
    DIR/runs/<run_id>/      the normal run outputs, and campaign-run.json (hash, status, reason)
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import time
import tomllib
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from flightsim.errors import InputError
from flightsim.io.fields import Table, load_toml
from flightsim.mission.scenario import load_scenario
from flightsim.resources import find_file
from flightsim.study.campaign_worker import BLAS_ENV, FAULT_ENV, MARKER

#: How many seconds ``--scheduler ADDRESS`` waits for the scheduler before it is an error.
CONNECT_TIMEOUT_S = 10.0
#: The status of a run that finished its own way; only these are skipped by ``--resume``.
FINAL_STATUSES = ("completed", "timeout")
SEED_SCOPES = ("run", "replicate")

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


# ---------------------------------------------------------------------------------------------
# Records


@dataclass(frozen=True, slots=True)
class Axis:
    """One ``[[sweep]]`` axis: a dotted scenario path and the values it takes."""

    path: str
    values: tuple


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run of a campaign: its expanded scenario text and where it comes from."""

    run_id: str
    index: int
    scenario: str  # the base scenario's name
    base_path: str  # the base scenario file (relative model paths are looked up beside it)
    params: tuple  # ((axis path, value as given in the campaign file), ...)
    replicate: int
    seed: int
    text: str  # the expanded scenario (TOML)
    sha256: str  # of ``text``: --resume compares it with the run folder's


@dataclass(frozen=True, slots=True)
class Campaign:
    source: str
    name: str
    seed: int
    seed_scope: str
    replicates: int
    bases: tuple[str, ...]  # base scenario files, resolved
    axes: tuple[Axis, ...]
    runs: tuple[RunSpec, ...]
    uav_ids: tuple[str, ...]  # every UAV id of the base scenarios, in order of appearance


@dataclass(frozen=True, slots=True)
class CampaignResult:
    out_dir: Path
    n_runs: int
    completed: int
    timeout: int
    failed: int
    resumed: int
    wall_time_s: float
    failures: tuple[tuple[str, str], ...] = field(default=())  # (run_id, reason)


# ---------------------------------------------------------------------------------------------
# A small exact TOML writer for the value types of a scenario


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _string(k)


def _string(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _inline(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # the shortest text that parses back to the same double
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_inline(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__} {v!r}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _write_table(doc: dict, prefix: str, lines: list[str]) -> None:
    # Plain keys first: after a [header] every key belongs to that table until the next header.
    for k, v in doc.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_inline(v)}")
    for k, v in doc.items():
        name = f"{prefix}.{_key(k)}" if prefix else _key(k)
        if isinstance(v, dict):
            lines.append("")
            lines.append(f"[{name}]")
            _write_table(v, name, lines)
        elif _is_table_array(v):
            for item in v:
                lines.append("")
                lines.append(f"[[{name}]]")
                _write_table(item, name, lines)


def dumps_toml(doc: dict, header: str = "") -> str:
    """TOML text of a parsed TOML document (tables, arrays of tables, strings, numbers, bools, arrays).

    The text is parsed back and compared with ``doc``, so a value this writer cannot represent
    exactly is an error here rather than a silently different scenario.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    _write_table(doc, "", lines)
    text = "\n".join(lines).lstrip("\n") + "\n"
    if tomllib.loads(text) != doc:
        raise ValueError("the TOML writer did not round-trip this document")
    return text


# ---------------------------------------------------------------------------------------------
# Dotted paths


def parse_path(path: str) -> list[tuple[str, int | None]]:
    """``"uav[1].position_m"`` -> ``[("uav", 1), ("position_m", None)]``; a malformed path is a ValueError."""
    segs = []
    for part in path.split("."):
        m = _SEGMENT.match(part)
        if not m:
            raise ValueError(f"malformed dotted path {path!r} (expected e.g. measurement.sigma_m or uav[1].position_m)")
        segs.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return segs


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, dict):
        return "a table"
    if _is_table_array(v):
        return "an array of tables"
    if isinstance(v, list):
        return "an array"
    return type(v).__name__


def set_path(doc: dict, path: str, value: Any) -> Any:
    """Set ``path`` in the parsed scenario ``doc`` (in place); returns the value as set.

    Missing tables on the way are created (``planner.k1`` in a scenario without ``[planner]``);
    an index must exist. A number set into a field that holds an array of numbers is repeated
    to the array's length (``measurement.sigma_m = 5.0`` -> ``[5.0, 5.0, 5.0]``). A value of
    another kind than the field's (a string for a number, ...) is a ValueError. A field that
    does not exist at all is left to the scenario's validation, which knows every field.
    """
    segs = parse_path(path)
    node: Any = doc
    for depth, (name, idx) in enumerate(segs[:-1]):
        where = ".".join(p for p in path.split(".")[:depth + 1])
        if idx is None:
            if name not in node:
                node[name] = {}
            node = node[name]
            if not isinstance(node, dict):
                raise ValueError(f"{where} is {_kind(node)}, not a table")
        else:
            arr = node.get(name)
            if not _is_table_array(arr):
                raise ValueError(f"{name} is not an array of tables in the base scenario")
            if idx >= len(arr):
                raise ValueError(f"{where}: the base scenario has {len(arr)} [[{name}]] table(s) (indices from 0)")
            node = arr[idx]
    name, idx = segs[-1]
    if idx is not None:  # one element of an array: uav[0].position_m[2]
        arr = node.get(name)
        if not isinstance(arr, list) or _is_table_array(arr):
            raise ValueError(f"{path}: {name} is not an array of values in the base scenario")
        if idx >= len(arr):
            raise ValueError(f"{path}: the array has {len(arr)} element(s) (indices from 0)")
        old = arr[idx]
        if _kind(old) != _kind(value):
            raise ValueError(f"{path} is {_kind(old)} in the base scenario, got {_kind(value)} {value!r}")
        arr[idx] = value
        return value
    if name in node:
        old = node[name]
        if (isinstance(old, list) and old and all(_kind(x) == "a number" for x in old)
                and _kind(value) == "a number"):
            value = [value] * len(old)  # broadcast a scalar to the vector (sigma_m = 5.0 -> [5, 5, 5])
        if _kind(old) != _kind(value):
            raise ValueError(f"{path} is {_kind(old)} in the base scenario, got {_kind(value)} {value!r}")
    node[name] = value
    return value


# ---------------------------------------------------------------------------------------------
# The campaign file


def _axis(t: Table, seen: set[str]) -> Axis:
    path = t.string("path", required=True).strip()
    try:
        segs = parse_path(path)
    except ValueError as exc:
        raise t.error("path", str(exc)) from None
    if segs[0][0] == "seed" and len(segs) == 1:
        raise t.error("path", "the seed is not swept: every run's seed is derived from the campaign seed "
                      "(use replicates)")
    if path in seen:
        raise t.error("path", f"duplicate axis {path!r} (each field is swept by one axis)")
    seen.add(path)
    has_values, has_range = t.has("values"), t.has("range")
    if has_values == has_range:
        raise t.error(None, "give either values = [...] or range = {start, stop, num}")
    if has_values:
        values = t._get("values", None, True)  # any TOML values: checked against the scenario's fields
        if not isinstance(values, list):
            raise t.error("values", f"expected a list of values, got {values!r}")
        if not values:
            raise t.error("values", "empty sweep: give at least one value")
        for j, v in enumerate(values):
            if isinstance(v, dict) or _is_table_array(v):
                raise t.error(f"values[{j}]", "a swept value is a number, boolean, string or array, not a table")
            if isinstance(v, float) and not math.isfinite(v):
                raise t.error(f"values[{j}]", f"must be finite, got {v}")
    else:
        r = t.table("range")
        start = r.number("start", required=True)
        stop = r.number("stop", required=True)
        num = r.integer("num", required=True, min=1, max=100000)
        r.done()
        values = [float(x) for x in np.linspace(start, stop, num)]
        if isinstance(r.data["start"], int) and isinstance(r.data["stop"], int) and all(v.is_integer() for v in values):
            values = [int(v) for v in values]  # an integer field (h_p, h_c) swept over whole numbers
    t.done()
    return Axis(path, tuple(values))


def _fmt_value(v: Any) -> str:
    """A swept value in the CSV and in messages: repr for floats, TOML-like for the rest."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v)


def _derive_seed(ss: np.random.SeedSequence) -> int:
    # 63 bits: a TOML integer is a signed 64-bit number.
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def load_campaign(path: str | Path) -> Campaign:
    """Read a campaign file, expand every run and validate every expanded scenario; nothing runs.

    Validation loads every model file of every run (tens of ms a run), with single-threaded BLAS:
    on a busy machine multithreaded BLAS makes those tiny matrix exponentials several times slower.

    Raises
    ------
    InputError
        Naming the campaign file and the field; for a sweep value the base scenario rejects,
        naming the axis, the value and the scenario's own message.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _load_campaign(path)


def _load_campaign(path: str | Path) -> Campaign:
    src = str(path)
    top = Table(load_toml(path), src)
    folder = Path(path).resolve().parent
    name = top.string("name", required=True)
    seed = top.integer("seed", required=True, min=0)
    replicates = top.integer("replicates", 1, min=1, max=1_000_000)
    seed_scope = top.string("seed_scope", "run")
    if seed_scope not in SEED_SCOPES:
        raise top.error("seed_scope", f"expected one of {', '.join(SEED_SCOPES)}, got {seed_scope!r}")
    raw_bases = top._get("scenarios", None, True)
    if not isinstance(raw_bases, list) or not raw_bases or not all(isinstance(b, str) and b.strip() for b in raw_bases):
        raise top.error("scenarios", f"expected a non-empty list of scenario files, got {raw_bases!r}")
    seen: set[str] = set()
    axes = tuple(_axis(t, seen) for t in top.tables("sweep"))
    top.done()

    bases, docs, names, uav_ids = [], [], [], []
    for i, raw in enumerate(raw_bases):
        found = find_file(raw, base=folder)
        if found is None:
            raise InputError(src, f"scenarios[{i}]", f"file not found: {raw} (looked as given, beside the campaign "
                             "and in the packaged data)")
        found = found.resolve()
        try:
            sc = load_scenario(found)
        except InputError as exc:
            raise InputError(src, f"scenarios[{i}]", f"invalid base scenario: {exc}") from None
        if sc.name in names:
            raise InputError(src, f"scenarios[{i}]", f"two base scenarios are named {sc.name!r}")
        bases.append(str(found))
        docs.append(tomllib.loads(sc.text))
        names.append(sc.name)
        uav_ids += [u.id for u in sc.uavs if u.id not in uav_ids]

    def expand(doc: dict, assignments) -> dict:
        d = json.loads(json.dumps(doc))  # a deep copy of plain TOML data
        for ax, v in assignments:
            set_path(d, ax.path, v)
        return d

    # Each axis value alone first, so that an error names the one axis and value at fault.
    for b, (base, doc) in enumerate(zip(bases, docs)):
        for a, ax in enumerate(axes):
            for j, v in enumerate(ax.values):
                where = f"sweep[{a}] ({ax.path}) values[{j}] = {_fmt_value(v)}"
                try:
                    d = expand(doc, [(ax, v)])
                    load_scenario(base, dumps_toml(d))
                except ValueError as exc:  # InputError is a ValueError
                    raise InputError(src, where, f"{names[b]}: {exc}") from None

    points = list(itertools.product(*(ax.values for ax in axes)))
    n_runs = len(bases) * len(points) * replicates
    children = np.random.SeedSequence(seed).spawn(n_runs if seed_scope == "run" else replicates)
    width = max(4, len(str(n_runs - 1)))
    runs = []
    for b, (base, doc) in enumerate(zip(bases, docs)):
        for point in points:
            assignments = list(zip(axes, point))
            d = expand(doc, assignments)
            for r in range(replicates):
                i = len(runs)
                run_seed = _derive_seed(children[i if seed_scope == "run" else r])
                d["seed"] = run_seed
                run_id = f"r{i:0{width}d}"
                params = tuple((ax.path, v) for ax, v in assignments)
                desc = ", ".join(f"{p} = {_fmt_value(v)}" for p, v in params) or "no sweep"
                text = dumps_toml(d, f"campaign {name}, run {run_id}: {Path(base).name}, {desc}, replicate {r}, "
                                  f"seed {run_seed}")
                try:
                    load_scenario(base, text)
                except InputError as exc:
                    raise InputError(src, f"sweep point {desc}", f"{names[b]}: {exc}") from None
                runs.append(RunSpec(run_id, i, names[b], base, params, r, run_seed, text,
                                    hashlib.sha256(text.encode()).hexdigest()))
    return Campaign(src, name, seed, seed_scope, replicates, tuple(bases), axes, tuple(runs), tuple(uav_ids))


# ---------------------------------------------------------------------------------------------
# Rows and files


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("flightsim", "jsbsim", "numpy", "scipy", "dask", "distributed"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def plan_json(c: Campaign) -> dict:
    """The expanded plan written as ``campaign.json`` (no wall-clock data: it is the same every time)."""
    return {
        "name": c.name, "campaign_file": Path(c.source).name, "seed": c.seed, "seed_scope": c.seed_scope,
        "replicates": c.replicates, "scenarios": [Path(b).name for b in c.bases],
        "axes": [{"path": a.path, "values": list(a.values)} for a in c.axes],
        "uav_ids": list(c.uav_ids), "versions": _versions(),
        "runs": [{"run_id": r.run_id, "scenario": r.scenario, "params": {p: v for p, v in r.params},
                  "replicate": r.replicate, "seed": r.seed, "scenario_sha256": r.sha256} for r in c.runs],
    }


SUMMARY_KNOWN = {"scenario", "scenario_file", "seed", "status", "ts_s", "h_p", "mission_time_s", "collisions", "uavs",
                 "planner", "sim_time_s", "wall_time_s", "versions", "policy", "targets", "comm", "plan_error_m",
                 "min_uav_separation_m"}


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _extra_keys(results: dict[str, dict]) -> list[str]:
    """Scalar summary keys this module does not know yet (``uav_collisions``, ...): kept as columns."""
    keys = set()
    for res in results.values():
        for k, v in (res.get("summary") or {}).items():
            if k not in SUMMARY_KNOWN and isinstance(v, (int, float, str)) and not isinstance(v, bool):
                keys.add(k)
    return sorted(keys)


def _derived(s: dict) -> list:
    """Scalars the table derives from nested summary fields (:data:`DERIVED`)."""
    sep = s.get("min_uav_separation_m") or {}
    pe = s.get("plan_error_m") or {}
    ends = [v["replay"]["rms"][-1] for v in pe.values() if v.get("replay", {}).get("rms") and
            v["replay"]["rms"][-1] is not None]
    comm = s.get("comm") or {}
    return [min(sep.values()) if sep else None, max(ends) if ends else None, comm.get("cooperation_kept")]


#: Columns from nested summary fields: the closest two UAVs came (centres) [m], the worst UAV's replay
#: plan error at tau = h_p (RMS) [m], and the share of a fault-free network's deliveries made.
DERIVED = ("min_uav_separation_m", "replay_error_end_rms_m", "comm_cooperation_kept")


def table_rows(c: Campaign, results: dict[str, dict]) -> tuple[list[str], list[list[str]], list[str], list[list[str]]]:
    """``campaign.csv`` and ``campaign-wall.csv`` as (header, rows) pairs, rows sorted by run id."""
    extra = _extra_keys(results)
    per_uav = [f"{u}_{k}" for u in c.uav_ids for k in ("intercept_time_s", "min_clearance_m", "peak_bank_deg")]
    header = (["run_id", "scenario", *(a.path for a in c.axes), "replicate", "seed", "status", "reason",
               "mission_time_s", "collisions", *extra, *DERIVED, "sim_time_s", "planner_solves", "planner_fallbacks", *per_uav])
    wall_header = ["run_id", "wall_time_s", "task_wall_s", "planner_solve_ms_median", "planner_solve_ms_p95",
                   "planner_solve_ms_max", "resumed"]
    rows, wall = [], []
    for r in sorted(c.runs, key=lambda r: r.run_id):
        res = results.get(r.run_id) or {"status": "failed", "reason": "no result (the campaign was interrupted)"}
        s = res.get("summary") or {}
        pl = s.get("planner") or {}
        uavs = s.get("uavs") or {}
        cells = [r.run_id, r.scenario, *(_fmt_value(v) for _, v in r.params), r.replicate, r.seed, res["status"],
                 res.get("reason", ""), s.get("mission_time_s"), s.get("collisions"), *(s.get(k) for k in extra),
                 *_derived(s), s.get("sim_time_s"), pl.get("solves"), pl.get("fallbacks")]
        for u in c.uav_ids:
            us = uavs.get(u) or {}
            clear = us.get("min_clearance_m") or {}
            cells += [us.get("intercept_time_s"), min(clear.values()) if clear else None, us.get("peak_bank_deg")]
        rows.append([_cell(x) for x in cells])
        wall.append([_cell(x) for x in (r.run_id, s.get("wall_time_s"), res.get("task_wall_s"),
                                        pl.get("solve_ms_median"), pl.get("solve_ms_p95"), pl.get("solve_ms_max"),
                                        int(bool(res.get("resumed"))))])
    return header, rows, wall_header, wall


def _write_csv(path: Path, header: list[str], rows: list[list[str]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)  # a reader never sees half a table


def _resumable(run_dir: Path, sha256: str) -> dict | None:
    """The run folder's result if it holds a complete run of exactly this scenario, else None."""
    try:
        marker = json.loads((run_dir / MARKER).read_text())
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if (marker.get("scenario_sha256") != sha256 or marker.get("status") not in FINAL_STATUSES
            or summary.get("status") != marker.get("status")):
        return None
    return {"status": summary["status"], "reason": marker.get("reason", ""), "summary": summary,
            "task_wall_s": marker.get("task_wall_s"), "resumed": True}


def _payload(c: Campaign, r: RunSpec, out: Path, plots: bool) -> dict:
    return {"run_id": r.run_id, "text": r.text, "base_path": r.base_path, "sha256": r.sha256,
            "out_dir": str((out / "runs" / r.run_id).resolve()), "plots": plots}


# ---------------------------------------------------------------------------------------------
# Running


def _local_cluster(n_workers: int):
    from distributed import LocalCluster

    env = dict(BLAS_ENV)
    # The test-only fault hook (see campaign_worker) must reach the worker processes.
    if FAULT_ENV in os.environ:
        env[FAULT_ENV] = os.environ[FAULT_ENV]
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                        env=env)


def connect(address: str, timeout_s: float = CONNECT_TIMEOUT_S):
    """A Dask client of the scheduler at ``address``; an unreachable one is an InputError after ``timeout_s``."""
    from distributed import Client

    try:
        return Client(address, timeout=f"{timeout_s:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        problem = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError("--scheduler", address, f"cannot reach a Dask scheduler within {timeout_s:g} s "
                         f"({problem})") from None


def run_campaign(campaign: Campaign, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                 client=None, resume: bool = False, timeout_s: float | None = None, plots: bool = False,
                 progress: bool = True) -> CampaignResult:
    """Fly every run of ``campaign`` and write the campaign's files into ``out_dir``.

    Parameters
    ----------
    workers : int, optional
        0: serially in this process (debugging, the determinism test); N > 0: a Dask
        ``LocalCluster`` of N single-threaded worker processes; None: one per core.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``) instead of a local cluster.
    client : distributed.Client, optional
        An existing client to use (the benchmark keeps one cluster for several campaigns).
    resume : bool
        Skip runs whose folder holds a complete run of the same scenario text (by hash).
    timeout_s : float, optional
        Wall-clock limit of one run; a run over it is killed and recorded as failed.
    """
    from flightsim.study import campaign_worker as cw

    out = Path(out_dir)
    if workers is not None and workers < 0:
        raise InputError("--workers", None, f"must be >= 0, got {workers}")
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise InputError("--timeout-s", None, f"must be > 0, got {timeout_s}")
    serial = client is None and scheduler is None and workers == 0
    if serial and timeout_s is not None:
        raise InputError("--timeout-s", None, "needs worker processes to kill a run: not with --workers 0")
    if (out / "campaign.json").exists() and not resume:
        raise InputError(str(out), None, "already holds a campaign: pass --resume to continue it, or choose "
                         "another --out")
    own_client = None
    if not serial and client is None:
        # Connect (or start the cluster) before writing anything, so an unreachable scheduler leaves no trace.
        if scheduler is not None:
            own_client = client = connect(scheduler)
        else:
            from distributed import Client

            n = workers if workers is not None else (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                                     else os.cpu_count() or 1)
            cluster = _local_cluster(n)
            own_client = client = Client(cluster)
    t0 = time.perf_counter()
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
        (out / "campaign.json").write_text(json.dumps(plan_json(campaign), indent=2) + "\n")
        results: dict[str, dict] = {}
        todo = []
        for r in campaign.runs:
            done = _resumable(out / "runs" / r.run_id, r.sha256) if resume else None
            if done is not None:
                results[r.run_id] = done
            else:
                todo.append(r)
        from tqdm import tqdm

        bar = tqdm(total=len(campaign.runs), initial=len(results), unit="run", desc=campaign.name,
                   disable=not progress, dynamic_ncols=True)
        n_failed = 0

        def record(run_id: str, res: dict) -> None:
            nonlocal n_failed
            results[run_id] = res
            n_failed += res["status"] == "failed"
            bar.set_postfix_str(f"done {len(results)}, failed {n_failed}", refresh=False)
            bar.update(1)

        try:
            if serial:
                from threadpoolctl import threadpool_limits

                with threadpool_limits(1):  # the same single-threaded BLAS as the workers: same numbers
                    for r in todo:
                        record(r.run_id, cw.run_task(_payload(campaign, r, out, plots), None, isolate=False))
            else:
                from distributed import as_completed

                futures = {}
                for r in todo:
                    f = client.submit(cw.run_task, _payload(campaign, r, out, plots), timeout_s, True,
                                      key=f"flightsim-{campaign.name}-{r.run_id}-{r.sha256[:12]}", pure=False)
                    futures[f] = r.run_id
                for f in as_completed(futures):
                    try:
                        res = f.result()
                    except Exception as exc:  # noqa: BLE001 - fault isolation: the Dask worker itself died (KilledWorker) or the task was lost
                        res = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}".splitlines()[0][:300]}
                    record(futures[f], res)
        finally:
            bar.close()
        header, rows, wall_header, wall = table_rows(campaign, results)
        _write_csv(out / "campaign.csv", header, rows)
        _write_csv(out / "campaign-wall.csv", wall_header, wall)
    finally:
        if own_client is not None:
            cluster = own_client.cluster if scheduler is None else None
            own_client.close()
            if cluster is not None:
                cluster.close()
    statuses = [results[r.run_id]["status"] for r in campaign.runs]
    return CampaignResult(out, len(campaign.runs), statuses.count("completed"), statuses.count("timeout"),
                          statuses.count("failed"), sum(bool(res.get("resumed")) for res in results.values()),
                          time.perf_counter() - t0,
                          tuple((r.run_id, results[r.run_id].get("reason", "")) for r in campaign.runs
                                if results[r.run_id]["status"] == "failed"))
