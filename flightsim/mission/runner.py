"""The coupled mission loop (paper sections 3-5): JSBSim UAVs, truth objects, sensing, links, TCUs.

Every TCU period ``ts_s``:

1. **sensing** (section 4.1, Fig. 4): an obstacle is detected by a UAV whose sensor
   ellipsoid (centred on it, turned with its heading) intersects the obstacle's
   ellipsoid, and is then measured with Gaussian noise;
2. **communication** (Fig. 5): two UAVs are linked when each one's communication
   ellipsoid contains the other's centre; with cooperation on, the UAVs of a connected
   group share every obstacle measurement any of them has this sample (their own and
   what they receive), so knowledge of an obstacle is lost only when it has left every
   sensor range of the group;
3. the mission manager gives every TCU the target's measured position and shape
   (section 4.2); each TCU plans, and its setpoints go to its autopilot.

Between samples JSBSim integrates every UAV at the FDM rate and the truth objects move.
Interception (a UAV's safety ellipsoid meets the target) and collision (it meets an
obstacle) are checked at every FDM step whenever the two could be in contact within the
next log interval; far apart, the interval is integrated in one call, which cannot miss
a contact because the gap cannot close that fast.

Rows are written as the run goes; the summary is written however the run ends.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import FLYING, Vehicle
from flightsim.geometry.ellipsoid import clearance, intersects
from flightsim.identification.model import load_model
from flightsim.mission.scenario import JSBSIM_PREFIX, ObjectSpec, Scenario, UAVSpec
from flightsim.estimation.trackfile import PRED_COLUMNS, estimate_rows
from flightsim.mission import sensing
from flightsim.mission.objects import ModelObject
from flightsim.planning.mpc import OPTIMAL
from flightsim.planning.tcu import TCU, ObjectReport, TCUConfig

TRAJ_COLUMNS = ("t_s", "id", "kind", "x_m", "y_m", "z_m", "speed_xy_mps", "heading_deg", "r_speed_mps",
                "r_heading_deg", "r_z_m", "airspeed_mps", "roll_deg")
EVENT_COLUMNS = ("t_s", "event", "id", "other_id")
PREDICTION_COLUMNS = ("uav_id", "object_id") + PRED_COLUMNS
MEASUREMENT_COLUMNS = ("uav_id", "object_id", "t_s", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m",
                       "source")


def _wrap_deg(a_rad: float) -> float:
    d = math.degrees(math.atan2(math.sin(a_rad), math.cos(a_rad)))
    return 180.0 if d == -180.0 else d


class TruthObject:
    """A target or obstacle as it really moves: its truth model or a JSBSim aircraft, on its schedule."""

    def __init__(self, spec: ObjectSpec, fdm_rate_hz: float, ts_s: float, seed: int = 0) -> None:
        self.spec = spec
        self.id, self.kind = spec.id, spec.kind
        self.dt_s = 1.0 / fdm_rate_hz
        first = spec.schedule[0]
        r0 = np.array([first.speed_mps, first.heading_rad, first.z_m])
        self.vehicle: Vehicle | None = None
        self.model: ModelObject | None = None
        if spec.truth.startswith(JSBSIM_PREFIX):
            self.vehicle = Vehicle(spec.truth[len(JSBSIM_PREFIX):], spec.position_m, first.heading_rad, first.speed_mps,
                                   seed=seed, rate_hz=fdm_rate_hz)
            self.vehicle.set_setpoints(Setpoints(*r0))
        else:
            m = load_model(spec.truth, ts_s=ts_s)
            self.model = ModelObject([ch.continuous for ch in m.channels], spec.position_m, r0, dt_s=self.dt_s)
        self._next = 1
        self.Q = spec.shape.shape()
        self.radii = spec.shape.radii

    def next_change_s(self) -> float:
        return self.spec.schedule[self._next].t_s if self._next < len(self.spec.schedule) else math.inf

    def apply_schedule(self, t_s: float) -> None:
        while self._next < len(self.spec.schedule) and self.spec.schedule[self._next].t_s <= t_s + 1e-9:
            c = self.spec.schedule[self._next]
            if self.vehicle is not None:
                self.vehicle.set_setpoints(Setpoints(c.speed_mps, c.heading_rad, c.z_m))
            else:
                self.model.set_setpoints([c.speed_mps, c.heading_rad, c.z_m])
            self._next += 1

    def advance(self, n_steps: int) -> str:
        if self.vehicle is not None:
            return self.vehicle.advance(n_steps)
        self.model.advance(n_steps * self.dt_s)
        return FLYING

    def state(self) -> tuple[np.ndarray, float, float]:
        """Position [m], horizontal speed [m/s], heading [rad]."""
        if self.vehicle is not None:
            s = self.vehicle.state()
            return s.position_m, s.speed_xy_mps, s.heading_rad
        s = self.model.state()
        return s.position_m, s.speed_mps, s.heading_rad


@dataclass
class UAVAgent:
    spec: UAVSpec
    vehicle: Vehicle
    tcu: TCU
    setpoints: np.ndarray
    intercept_s: float | None = None
    contact: set = field(default_factory=set)
    detected: set = field(default_factory=set)
    min_clearance: dict = field(default_factory=dict)
    peak_bank_deg: float = 0.0
    solve_ms: list = field(default_factory=list)
    fallbacks: int = 0
    safety_Q: np.ndarray | None = None  # fixed when the safety ellipsoid is a sphere (turning does not change it)


def _tcu_config(sc: Scenario, u: UAVSpec) -> TCUConfig:
    base = TCUConfig()
    p = sc.planner
    kw = {k: v for k, v in (("h_c", p.h_c), ("h_p", p.h_p), ("lam", p.lam), ("k1", p.k1), ("k2", p.k2),
                             ("dr_max", p.dr_max)) if v is not None}
    return TCUConfig(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, **kw,
                        "safety": u.safety, "sensor": u.sensor,
                        "speed_range_mps": p.speed_range_mps or u.speed_range_mps,
                        "z_range_m": (u.z_range_m[0], u.z_range_m[1]),
                        "position_noise_m": float(np.mean(sc.sigma_m))})


class Mission:
    """One scenario, built and ready to run (``reset`` is the constructor: build a new one to rerun)."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.rng = np.random.default_rng(sc.seed)
        noise_default = NoiseConfig(measurement_m=float(np.mean(sc.sigma_m)))
        self.classes = {o.id: MotionModel(load_model(o.model, ts_s=sc.ts_s), o.noise or noise_default)
                        for o in sc.targets + sc.obstacles}
        self.objects = [TruthObject(o, sc.fdm_rate_hz, sc.ts_s, sc.seed) for o in sc.targets + sc.obstacles]
        self.target = self.objects[0]
        self.uavs = []
        for u in sc.uavs:
            v = Vehicle(u.aircraft, u.position_m, u.heading_rad, u.speed_mps, seed=sc.seed, rate_hz=sc.fdm_rate_hz)
            tcu = TCU(load_model(u.model, ts_s=sc.ts_s), self.classes, u.position_m, u.speed_mps, u.heading_rad,
                      _tcu_config(sc, u))
            self.uavs.append(UAVAgent(u, v, tcu, np.array([u.speed_mps, u.heading_rad, u.position_m[2]]),
                                      safety_Q=u.safety.shape() if u.safety.is_sphere else None))
        self.links: set[tuple[str, str]] = set()
        self.t_s = 0.0
        self.collisions = 0
        self._log: dict | None = None
        self._snap = None

    # --- states, read once per instant ---------------------------------------------

    def _states(self):
        """UAV states and object (position, speed, heading) now; cached until time moves on."""
        snap = self._snap
        if snap is None or snap[0] != self.t_s:
            snap = self._snap = (self.t_s, [a.vehicle.state() for a in self.uavs], [o.state() for o in self.objects])
        return snap[1], snap[2]

    # --- one TCU sample ----------------------------------------------------------

    def _measure(self, p: np.ndarray) -> np.ndarray:
        return p + self.rng.standard_normal(3) * self.sc.sigma_m

    def _sample(self, ev) -> None:
        sc, t = self.sc, self.t_s
        R = np.diag(np.square(self.sc.sigma_m))
        ust, ost_all = self._states()
        obs_state = {o.id: st for o, st in zip(self.objects[1:], ost_all[1:])}
        # Own detections and their measurements (Fig. 4).
        own: dict[str, dict[str, Measurement]] = {}
        for a, s in zip(self.uavs, ust):
            seen = {}
            for o in self.objects[1:]:
                pos = obs_state[o.id][0]
                if sensing.detects(s.position_m, s.heading_rad, a.spec.sensor, pos, o.Q):
                    seen[o.id] = Measurement(t, self._measure(pos), R, a.spec.id)
            for oid in sorted(set(seen) - a.detected):
                ev(t, "detect", a.spec.id, oid)
            for oid in sorted(a.detected - set(seen)):
                ev(t, "lose", a.spec.id, oid)
            a.detected = set(seen)
            own[a.spec.id] = seen
        # Links (Fig. 5) and what each UAV learns through them.
        ids = [a.spec.id for a in self.uavs]
        links = sensing.links(ids, [s.position_m for s in ust], [s.heading_rad for s in ust],
                              [a.spec.comm for a in self.uavs])
        for pair in sorted(links - self.links):
            ev(t, "link_up", *pair)
        for pair in sorted(self.links - links):
            ev(t, "link_down", *pair)
        self.links = links
        known = sensing.shared(own, sensing.groups(ids, links, sc.cooperation))
        shapes = {o.id: o.spec.shape for o in self.objects}
        tgt_pos = self.target.state()[0]
        tgt_meas = Measurement(t, self._measure(tgt_pos), R, "mission manager")
        target_report = ObjectReport(self.target.id, self.target.id, (tgt_meas,), self.target.spec.shape)
        for a, s in zip(self.uavs, ust):
            reports = [ObjectReport(oid, oid, tuple(ms), shapes[oid]) for oid, ms in known[a.spec.id].items()]
            rec = a.tcu.step(t, self._measure(s.position_m), target_report, reports)
            if self._log is not None:
                for rep in [target_report, *reports]:
                    for m in rep.measurements:
                        sd = np.sqrt(np.diag(m.cov_m2))
                        self._log["meas"].writerow([a.spec.id, rep.object_id, f"{m.t_s:.3f}",
                                                    *(f"{v:.6f}" for v in m.position_m), *(f"{v:.6f}" for v in sd),
                                                    m.source])
                for oid, (tr, est) in sorted(a.tcu.estimates.items()):
                    for row in estimate_rows(tr, est):
                        self._log["pred"].writerow([a.spec.id, oid, *row])
            a.solve_ms.append(rec.plan.solve_s * 1e3)
            if rec.plan.status != OPTIMAL:
                a.fallbacks += 1
                ev(t, rec.plan.status, a.spec.id, "")
            # The plan is inside the bounds up to round-off; the autopilot's envelope check is exact.
            lo_s, hi_s = a.spec.speed_range_mps
            lo_z, hi_z = a.spec.z_range_m
            sp = np.array([min(max(rec.setpoints[0], lo_s), hi_s), rec.setpoints[1],
                           min(max(rec.setpoints[2], lo_z), hi_z)])
            a.setpoints = sp
            a.vehicle.set_setpoints(Setpoints(*sp))

    # --- between samples -----------------------------------------------------------

    def _contacts(self, ev, t_s: float) -> None:
        """Interception and collision at this instant; min clearances and peak bank."""
        ust, ost_full = self._states()
        ost = [st[0] for st in ost_full]
        for a, s in zip(self.uavs, ust):
            Qa = a.safety_Q if a.safety_Q is not None else a.spec.safety.shape(yaw_offset_rad=s.heading_rad)
            ra = a.spec.safety.radii
            a.peak_bank_deg = max(a.peak_bank_deg, abs(math.degrees(s.roll_rad)))
            for o, pos in zip(self.objects, ost):
                touching = intersects(s.position_m, Qa, pos, o.Q, ra, o.radii)
                if o.kind == "obstacle":
                    c = clearance(s.position_m, Qa, pos, o.Q)
                    a.min_clearance[o.id] = min(a.min_clearance.get(o.id, math.inf), c)
                if touching and o.id not in a.contact:
                    if o.kind == "target":
                        if a.intercept_s is None:
                            a.intercept_s = t_s
                            ev(t_s, "intercept", a.spec.id, o.id)
                    else:
                        self.collisions += 1
                        ev(t_s, "collision", a.spec.id, o.id)
                    a.contact.add(o.id)
                elif not touching:
                    a.contact.discard(o.id)

    def _may_touch(self, horizon_s: float) -> bool:
        """Whether any UAV could reach any object's ellipsoid within ``horizon_s``."""
        ust, ost = self._states()
        for a, s in zip(self.uavs, ust):
            r_a = a.spec.safety.radii[1]
            v_a = math.sqrt(s.vn_mps**2 + s.ve_mps**2 + s.vd_mps**2)
            for o, (pos, v_o, _) in zip(self.objects, ost):
                if o.kind == "target" and a.intercept_s is not None:
                    continue  # intercepted once is enough: flying around it later needs no fine steps
                d = pos - s.position_m
                gap = math.sqrt(float(d @ d)) - r_a - o.radii[1]
                # speeds can grow within the interval: allow 10 m/s more for each
                if gap <= (v_a + v_o + 20.0) * horizon_s + 1.0:
                    return True
        return False

    def _advance(self, n_steps: int, ev) -> str:
        """Integrate ``n_steps`` FDM steps; returns a vehicle status other than flying, or FLYING."""
        dt = 1.0 / self.sc.fdm_rate_hz
        done = 0
        fine = self._may_touch(n_steps * dt)
        while done < n_steps:
            # Split at the next scheduled setpoint change of any object.
            nxt = min(o.next_change_s() for o in self.objects)
            to_change = max(1, math.ceil((nxt - self.t_s) / dt - 1e-9)) if math.isfinite(nxt) else n_steps
            chunk = 1 if fine else min(n_steps - done, to_change)
            for a in self.uavs:
                st = a.vehicle.advance(chunk)
                if st != FLYING:
                    ev(self.t_s + chunk * dt, "vehicle_failure", a.spec.id, st)
                    return st
            for o in self.objects:
                st = o.advance(chunk)
                if st != FLYING:
                    ev(self.t_s + chunk * dt, "vehicle_failure", o.id, st)
                    return st
            done += chunk
            self.t_s = round((self.t_s + chunk * dt) * self.sc.fdm_rate_hz) / self.sc.fdm_rate_hz
            for o in self.objects:
                o.apply_schedule(self.t_s)
            if fine or done == n_steps:
                self._contacts(ev, self.t_s)
        return FLYING

    # --- logging and the whole run ---------------------------------------------------

    def _rows(self) -> list[list[str]]:
        rows = []
        t = f"{self.t_s:.3f}"
        ust, ost = self._states()
        for a, s in zip(self.uavs, ust):
            r = a.setpoints
            rows.append([t, a.spec.id, "uav", *(f"{v:.3f}" for v in s.position_m), f"{s.speed_xy_mps:.3f}",
                         f"{math.degrees(s.heading_rad):.3f}", f"{r[0]:.3f}", f"{_wrap_deg(r[1]):.3f}", f"{r[2]:.3f}",
                         f"{s.airspeed_mps:.3f}", f"{math.degrees(s.roll_rad):.3f}"])
        for o, (pos, spd, hd) in zip(self.objects, ost):
            rows.append([t, o.id, o.kind, *(f"{v:.3f}" for v in pos), f"{spd:.3f}", f"{_wrap_deg(hd):.3f}",
                         "", "", "", "", ""])
        return rows

    def run(self, out_dir: str | Path, progress: bool = True) -> dict:
        """Fly the scenario; writes ``trajectories.csv``, ``events.csv``, ``summary.json`` and the scenario."""
        sc = self.sc
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / Path(sc.source).name).write_text(sc.text)
        wall0 = time.perf_counter()
        status = "timeout"
        steps_ts = round(sc.ts_s * sc.fdm_rate_hz)
        steps_log = round(sc.log_dt_s * sc.fdm_rate_hz)
        n_samples = math.ceil(sc.duration_s / sc.ts_s - 1e-9)
        mission_time = None
        with open(out / "trajectories.csv", "w", newline="") as ft, open(out / "events.csv", "w", newline="") as fe, \
                open(out / "predictions.csv", "w", newline="") as fp, open(out / "measurements.csv", "w",
                                                                              newline="") as fm:
            wt, we = csv.writer(ft), csv.writer(fe)
            wt.writerow(TRAJ_COLUMNS)
            we.writerow(EVENT_COLUMNS)
            self._log = {"pred": csv.writer(fp), "meas": csv.writer(fm)}
            self._log["pred"].writerow(PREDICTION_COLUMNS)
            self._log["meas"].writerow(MEASUREMENT_COLUMNS)

            def ev(t_s, event, oid, other):
                we.writerow([f"{t_s:.3f}", event, oid, other])
                fe.flush()

            try:
                self._contacts(ev, 0.0)
                for k in range(n_samples):
                    self._sample(ev)
                    for _ in range(steps_ts // steps_log):
                        wt.writerows(self._rows())
                        st = self._advance(steps_log, ev)
                        if st != FLYING:
                            status = "failed"
                            break
                    ft.flush()
                    fp.flush()
                    fm.flush()
                    if status == "failed":
                        break
                    if progress:
                        _progress(k + 1, n_samples, self.t_s)
                    if all(a.intercept_s is not None for a in self.uavs):
                        status = "completed"
                        mission_time = round(max(a.intercept_s for a in self.uavs), 3)
                        break
                wt.writerows(self._rows())
            except KeyboardInterrupt:
                status = "interrupted"
            except Exception as exc:  # keep the rows and say what happened, then let it surface
                status = "failed"
                ev(self.t_s, "error", type(exc).__name__, str(exc).replace("\n", " ")[:200])
                raise
            finally:
                if progress:
                    sys.stderr.write("\n")
                summary = self._summary(status, mission_time, time.perf_counter() - wall0)
                (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def _summary(self, status: str, mission_time: float | None, wall_s: float) -> dict:
        all_ms = np.concatenate([np.asarray(a.solve_ms) for a in self.uavs]) if self.uavs else np.zeros(0)

        def pct(q):
            return round(float(np.percentile(all_ms, q)), 3) if all_ms.size else None

        versions = {}
        for pkg in ("flightsim", "jsbsim", "numpy", "scipy", "filterpy", "control", "numba"):
            try:
                versions[pkg] = metadata.version(pkg)
            except metadata.PackageNotFoundError:
                versions[pkg] = "unknown"
        return {
            "scenario": self.sc.name, "scenario_file": Path(self.sc.source).name, "seed": self.sc.seed,
            "status": status, "ts_s": self.sc.ts_s, "h_p": self.uavs[0].tcu.config.h_p if self.uavs else None,
            "mission_time_s": mission_time, "collisions": self.collisions,
            "uavs": {a.spec.id: {"intercept_time_s": None if a.intercept_s is None else round(a.intercept_s, 3),
                                 "min_clearance_m": {k: round(v, 3) for k, v in sorted(a.min_clearance.items())},
                                 "peak_bank_deg": round(a.peak_bank_deg, 2)} for a in self.uavs},
            "planner": {"solves": int(all_ms.size), "solve_ms_median": pct(50), "solve_ms_p95": pct(95),
                        "solve_ms_max": round(float(all_ms.max()), 3) if all_ms.size else None,
                        "fallbacks": int(sum(a.fallbacks for a in self.uavs))},
            "sim_time_s": round(self.t_s, 3), "wall_time_s": round(wall_s, 3), "versions": versions,
        }


def _progress(k: int, n: int, t_s: float) -> None:
    width = 30
    fill = int(width * k / n)
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {k}/{n} samples, t = {t_s:6.1f} s")
    sys.stderr.flush()
