"""Step tests: fly a setpoint schedule and log one CSV row per output sample.

Plan format (TOML)::

    aircraft = "uav"      # a folder of aircraft/ or an aircraft of the installed jsbsim
    rate_hz = 120         # FDM rate
    sample_s = 0.1        # CSV row spacing
    duration_s = 120
    seed = 1
    [initial]
    speed_mps = 22.0
    heading_deg = 0.0
    z_m = -400.0
    [[step]]              # any subset of the three setpoints, from t_s on
    t_s = 10.0
    speed_mps = 25.0
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from flightsim.flight import aircraft as aircraft_mod
from flightsim.flight.autopilot import Setpoints, load_gains
from flightsim.flight.vehicle import FLYING, Vehicle, VehicleState
from flightsim.io.fields import Table, load_toml

COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "speed_xy_mps", "heading_deg", "r_speed_mps", "r_heading_deg", "r_z_m",
    "airspeed_mps", "roll_deg", "pitch_deg", "throttle_norm",
)


@dataclass(frozen=True, slots=True)
class Step:
    """A setpoint change at ``t_s``; ``None`` keeps the previous value."""

    t_s: float
    speed_mps: float | None = None
    heading_rad: float | None = None
    z_m: float | None = None

    def apply(self, sp: Setpoints) -> Setpoints:
        return Setpoints(
            sp.speed_mps if self.speed_mps is None else self.speed_mps,
            sp.heading_rad if self.heading_rad is None else self.heading_rad,
            sp.z_m if self.z_m is None else self.z_m,
        )


@dataclass(frozen=True, slots=True)
class StepPlan:
    """A validated step-test plan (SI units, radians)."""

    source: str
    aircraft: str
    rate_hz: float
    sample_s: float
    duration_s: float
    seed: int
    initial: Setpoints
    steps: tuple[Step, ...]


def _setpoint_fields(t: Table, required: bool) -> dict:
    out = {}
    for key, conv, name in (("speed_mps", float, "speed_mps"), ("heading_deg", math.radians, "heading_rad"),
                            ("z_m", float, "z_m")):
        if required or t.has(key):
            lo, hi = {"speed_mps": (0.0, 400.0), "heading_deg": (-360.0, 360.0), "z_m": (-20000.0, 0.0)}[key]
            out[name] = conv(t.number(key, required=True, min=lo, max=hi))
    return out


def load_plan(path: str | Path) -> StepPlan:
    """Read and validate a step-test plan; every error names the file and field."""
    src = str(path)
    top = Table(load_toml(path), src)
    plan = plan_from_table(top)
    top.done()
    return plan


def plan_from_table(t: Table, *, aircraft: str | None = None, rate_hz: float | None = None,
                    sample_s: float | None = None, seed: int | None = None) -> StepPlan:
    """A step-test plan from one TOML table (a plan file, or one test of an identification plan).

    Keyword arguments are defaults inherited from an enclosing file; a field of ``t`` overrides them.
    Leaves ``t`` open so that the caller can read more keys before :meth:`Table.done`.
    """
    src = t.source
    name = t.string("aircraft", aircraft)
    rate_hz = t.number("rate_hz", rate_hz if rate_hz is not None else 120.0, min=20.0, max=2000.0)
    sample_s = t.number("sample_s", sample_s if sample_s is not None else 0.1, min=0.0, min_exclusive=True,
                        max=60.0)
    duration_s = t.number("duration_s", required=True, min=0.0, min_exclusive=True, max=86400.0)
    seed = t.integer("seed", seed if seed is not None else 1, min=0)
    ini = t.table("initial")
    initial = Setpoints(**_setpoint_fields(ini, required=True))
    ini.done()
    steps = []
    for st in t.tables("step"):
        fields = _setpoint_fields(st, required=False)
        t_s = st.number("t_s", required=True, min=0.0, max=duration_s)
        if not fields:
            raise st.error(None, "a step needs at least one of speed_mps, heading_deg, z_m")
        st.done()
        steps.append(Step(t_s, **fields))
    if round(sample_s * rate_hz) < 1 or abs(sample_s * rate_hz - round(sample_s * rate_hz)) > 1e-6:
        raise t.error("sample_s", f"must be a whole number of FDM steps (1/{rate_hz:g} s)")
    if any(b.t_s < a.t_s for a, b in itertools.pairwise(steps)):
        raise t.error("step", "steps must be in time order")
    # The envelope check needs the airframe's gains: resolve (not fly) it here, so a
    # plan with a bad setpoint fails before anything is flown.
    try:
        source = aircraft_mod.resolve(name)
    except OSError as exc:  # found by the fuzzing: a name too long for the file system escapes Path.is_file
        raise t.error("aircraft", f"not a usable aircraft name ({exc.strerror or exc})") from None
    envelope = load_gains(source.gains_path).envelope
    where = f"{src}: {t.prefix}." if t.prefix else f"{src}: "
    sp = initial
    envelope.check(sp, f"{where}initial")
    for i, step in enumerate(steps):
        sp = step.apply(sp)
        envelope.check(sp, f"{where}step[{i}]")
    return StepPlan(src, name, rate_hz, sample_s, duration_s, seed, initial, tuple(steps))


def row(state: VehicleState, sp: Setpoints) -> list[str]:
    """One CSV row in :data:`COLUMNS` order."""
    vals = (state.t_s, state.x_m, state.y_m, state.z_m, state.speed_xy_mps, math.degrees(state.heading_rad),
            sp.speed_mps, math.degrees(math.atan2(math.sin(sp.heading_rad), math.cos(sp.heading_rad))), sp.z_m,
            state.airspeed_mps, math.degrees(state.roll_rad), math.degrees(state.pitch_rad), state.throttle_norm)
    return [f"{v:.6f}" for v in vals]


@dataclass(frozen=True, slots=True)
class StepTestResult:
    status: str  # "completed", or the vehicle status that ended the run
    rows: int
    t_end_s: float


def run_steptest(plan: StepPlan, out_csv: str | Path, vehicle: Vehicle | None = None) -> StepTestResult:
    """Fly ``plan`` and write its CSV, row by row, so that a failed run keeps its rows.

    Parameters
    ----------
    plan : StepPlan
    out_csv : path
        Output file (columns :data:`COLUMNS`).
    vehicle : Vehicle, optional
        An already built vehicle for ``plan.aircraft`` (it is reset); built if absent.
    """
    v = vehicle or Vehicle(plan.aircraft, [0.0, 0.0, plan.initial.z_m], plan.initial.heading_rad,
                           plan.initial.speed_mps, seed=plan.seed, rate_hz=plan.rate_hz)
    if vehicle is not None:
        v.reset(plan.seed)
    steps_per_sample = round(plan.sample_s * plan.rate_hz)
    n_samples = math.floor(plan.duration_s / plan.sample_s + 1e-9)
    pending = list(plan.steps)
    sp = plan.initial
    n = 0
    with open(out_csv, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for k in range(n_samples + 1):
            t = k * plan.sample_s
            while pending and pending[0].t_s <= t + 1e-9:
                sp = pending.pop(0).apply(sp)
                v.set_setpoints(sp)
            w.writerow(row(v.state(), sp))
            n += 1
            if k == n_samples or v.advance(steps_per_sample) != FLYING:
                break
        fh.flush()
    status = "completed" if v.status == FLYING else v.status
    return StepTestResult(status, n, v.t_s)

