"""Identification plans: the estimation and validation step tests of one airframe.

Plan format (TOML)::

    name = "uav"              # model name (the file identification/<name>.json)
    aircraft = "uav"
    description = "..."
    ts_s = 2.0                # TCU period the model is identified at
    rate_hz = 120             # defaults for every test below
    sample_s = 0.1
    max_order = 3
    max_delay = 2

    [[estimation]]            # one or more step tests (flightsim steptest plans, inline)
    name = "est-cruise"       # its CSV: <data_dir>/<name>.csv
    duration_s = 400
    [estimation.initial]
    speed_mps = 22.0
    heading_deg = 0.0
    z_m = -400.0
    [[estimation.step]]
    t_s = 10.0
    speed_mps = 25.0

    [[validation]]            # same form; data the fit never sees
    ...

Steps should fall on the ``ts_s`` grid (the TCU changes setpoints only then); one
that does not is counted in the model's provenance.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from flightsim.errors import InputError
from flightsim.flight.steptest import StepPlan, plan_from_table, run_steptest
from flightsim.io.fields import Table, decode_text, parse_toml, read_bytes

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True, slots=True)
class Test:
    name: str
    role: str  # "estimation" or "validation"
    plan: StepPlan


@dataclass(frozen=True, slots=True)
class IdentificationPlan:
    source: str
    sha256: str
    name: str
    aircraft: str
    description: str
    ts_s: float
    max_order: int
    max_delay: int
    tests: tuple[Test, ...]

    def role(self, role: str) -> list[Test]:
        return [t for t in self.tests if t.role == role]


def load_identification_plan(path: str | Path) -> IdentificationPlan:
    """Read and validate an identification plan; every error names the file and field."""
    src = str(path)
    raw = read_bytes(path)  # read once: the hash is of the bytes that were parsed
    top = Table(parse_toml(decode_text(raw, src), src), src)
    name = top.string("name", required=True)
    if not _NAME.match(name):
        raise top.error("name", f"use letters, digits, '-', '_' or '.', got {name!r}")
    aircraft = top.string("aircraft", required=True)
    description = top.string("description", "") if top.has("description") else ""
    ts_s = top.number("ts_s", 2.0, min=0.0, min_exclusive=True, max=60.0)
    rate_hz = top.number("rate_hz", 120.0, min=20.0, max=2000.0)
    sample_s = top.number("sample_s", 0.1, min=0.0, min_exclusive=True, max=60.0)
    max_order = top.integer("max_order", 3, min=1, max=3)
    max_delay = top.integer("max_delay", 2, min=0, max=2)
    if sample_s > ts_s:
        raise top.error("sample_s", f"log rows ({sample_s:g} s) must be at least as frequent as ts_s ({ts_s:g} s)")
    tests = []
    seen = set()
    for role in ("estimation", "validation"):
        tables = top.tables(role, required=True)
        if not tables:
            raise top.error(role, "needs at least one step test")
        for i, t in enumerate(tables):
            tname = t.string("name", required=True)
            if not _NAME.match(tname) or tname in seen:
                raise t.error("name", f"must be unique and use letters, digits, '-', '_' or '.', got {tname!r}")
            seen.add(tname)
            plan = plan_from_table(t, aircraft=aircraft, rate_hz=rate_hz, sample_s=sample_s, seed=1 + i)
            if plan.aircraft != aircraft:
                raise t.error("aircraft", f"all tests fly the plan's aircraft ({aircraft})")
            t.done()
            tests.append(Test(tname, role, plan))
    top.done()
    sha = hashlib.sha256(raw).hexdigest()
    return IdentificationPlan(src, sha, name, aircraft, description, ts_s, max_order, max_delay, tuple(tests))


def fly(plan: IdentificationPlan, data_dir: str | Path, log=print) -> dict[str, list[Path]]:
    """Fly every test of ``plan`` in JSBSim and write ``<data_dir>/<test>.csv``.

    Returns the CSV paths by role. A test that ends early (ground contact, a
    non-finite state) is an error: a truncated record would bias the fit.
    """
    out = Path(data_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, list[Path]] = {"estimation": [], "validation": []}
    for test in plan.tests:
        p = test.plan
        csv = out / f"{test.name}.csv"
        # A fresh FDM per test (run_steptest builds it): each test starts from its own trim.
        res = run_steptest(p, csv)
        log(f"  {test.role:10s} {test.name}: {res.status}, {p.duration_s:g} s -> {csv}")
        if res.status != "completed":
            raise InputError(plan.source, f"{test.role}.{test.name}", f"the step test ended early: {res.status} "
                             f"at t = {res.t_end_s:.1f} s")
        paths[test.role].append(csv)
    return paths


def identify_plan(plan: IdentificationPlan, data_dir: str | Path, relative_to: str | Path | None = None,
                  ts_s: float | None = None, log=print, force: bool = False):
    """Fly ``plan`` (:func:`fly`), then identify its model from the CSVs it wrote.

    Returns ``(model, results, estimation_records, validation_records)``; see
    :func:`flightsim.identification.identify.identify` (``force`` keeps implausible channels).
    ``ts_s`` (None: the plan's) must be finite and > 0, checked before anything is flown.
    """
    from flightsim.identification.data import records_from
    from flightsim.identification.identify import check_ts_s, identify

    # ts_s = 0 is an error, not "the plan's period" (issue 16: --ts-s 0 silently became 2 s)
    ts = plan.ts_s if ts_s is None else check_ts_s(ts_s)
    paths = fly(plan, data_dir, log=log)
    est, val = records_from(paths["estimation"], ts), records_from(paths["validation"], ts)
    model, results = identify(est, val, name=plan.name, airframe=plan.aircraft, description=plan.description,
                              max_order=plan.max_order, max_delay=plan.max_delay,
                              provenance={"plan": {"file": Path(plan.source).as_posix(), "sha256": plan.sha256}},
                              relative_to=relative_to, force=force)
    return model, results, est, val
