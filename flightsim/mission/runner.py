"""The coupled mission loop (paper sections 3-5): JSBSim UAVs, truth objects, sensing, links, TCUs.

Every TCU period ``ts_s``:

1. **sensing** (section 4.1, Fig. 4): an obstacle is detected by a UAV whose sensor
   ellipsoid (centred on it, turned with its heading) intersects the obstacle's
   ellipsoid, and is then measured with Gaussian noise (plus the sensor's bias, if any);
2. **communication** (Fig. 5): two UAVs are linked when each one's communication
   ellipsoid contains the other's centre; with cooperation on, every UAV sends one packet
   per link (its measurements, what it relays, its last plan) through the
   :class:`~flightsim.mission.comm.Network` (loss and latency per ``[comm]``), so a
   connected group shares every obstacle measurement and knowledge of an obstacle is lost
   only when it has left every sensor range of the group;
3. the mission manager (:mod:`flightsim.mission.manager`, section 3) measures every target,
   tracks it, and gives each TCU the target it must chase, or a loiter path once its work is
   done; each TCU plans (avoiding the obstacles it knows and the plans of its linked peers),
   and its setpoints go to its autopilot. Its own predicted path goes to the plan log.

Between samples JSBSim integrates every UAV at the FDM rate (in the scenario's weather) and
the truth objects move (drifting with the wind when asked). Interception (a UAV's safety
ellipsoid meets a target), collision (it meets an obstacle) and UAV-UAV contact are checked
at every FDM step whenever the two could be in contact within the next log interval; far
apart, the interval is integrated in one call, which cannot miss a contact because the gap
cannot close that fast. A UAV that nothing can come near for a while is flown through that
stretch on its own, its log instants recorded (``Mission._fly_sample``): the same states at the
same instants, with JSBSim's working set kept in the caches.

Rows are written as the run goes; the summary is written however the run ends.
"""

from __future__ import annotations

import functools
import gc
import math
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import NamedTuple

import numpy as np
from threadpoolctl import ThreadpoolController
from tqdm import tqdm

from flightsim.estimation.ekf import Measurement
from flightsim.estimation.motion import MotionModel
from flightsim.estimation.noise import NoiseConfig
from flightsim.estimation.track import Track
from flightsim.estimation.trackfile import PRED_COLUMNS, estimate_lines
from flightsim.estimation.trackpool import TrackPool, make_key
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import FLYING, Vehicle
from flightsim.geometry import _kernels as _gk
from flightsim.geometry.ellipsoid import Body, body_intersects, separation_bound, separation_bounds
from flightsim.identification.model import load_model
from flightsim.mission import _kernels as _mk
from flightsim.mission import sensing
from flightsim.mission.comm import Network, Packet, carry_forward, track_velocity
from flightsim.mission.manager import MissionManager, TargetView, UAVView
from flightsim.mission.objects import ModelFleet, discretize
from flightsim.mission.planlog import PLAN_COLUMNS, PlanLog
from flightsim.mission.runfolder import RUNNING, RunFolder, csv_cells
from flightsim.mission.scenario import JSBSIM_PREFIX, Scenario, UAVSpec
from flightsim.mission.truth import TruthObject
from flightsim.planning.mpc import OPTIMAL
from flightsim.planning.tcu import TCU, ObjectReport, TCUConfig

TRAJ_COLUMNS = ("t_s", "id", "kind", "x_m", "y_m", "z_m", "speed_xy_mps", "heading_deg", "r_speed_mps",
                "r_heading_deg", "r_z_m", "airspeed_mps", "roll_deg")
EVENT_COLUMNS = ("t_s", "event", "id", "other_id")
PREDICTION_COLUMNS = ("uav_id", "object_id") + PRED_COLUMNS
#: One row per measurement, however many TCUs received it (a group shares one measurement; rows per
#: receiver would grow as N^2 with the fleet): ``source`` measured it, ``received_by`` got it.
MEASUREMENT_COLUMNS = ("t_s", "object_id", "x_m", "y_m", "z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m", "source",
                       "received_by")


@functools.cache
def _versions_cached() -> tuple[tuple[str, str], ...]:
    out = []
    for pkg in ("flightsim", "jsbsim", "numpy", "scipy", "filterpy", "control", "numba"):
        try:
            out.append((pkg, metadata.version(pkg)))
        except metadata.PackageNotFoundError:
            out.append((pkg, "unknown"))
    return tuple(out)


def _versions() -> dict[str, str]:
    """The installed versions of flightsim and what it runs on (read once per process: each lookup
    scans the installed distributions)."""
    return dict(_versions_cached())


def _by_source(m: Measurement) -> tuple[str, float]:
    return m.source, m.t_s


def _wrap_deg(a_rad: float) -> float:
    d = math.degrees(math.atan2(math.sin(a_rad), math.cos(a_rad)))
    return 180.0 if d == -180.0 else d


class _Arrays(NamedTuple):
    """An instant's positions and distances as arrays (the broad phase's and the sample's input)."""

    pu: np.ndarray  # (N, 3) UAV positions [m]
    po: np.ndarray  # (M, 3) object positions [m]
    dist: np.ndarray  # (N, M) UAV-object centre distances [m]
    duu: np.ndarray  # (N, N) UAV-UAV centre distances [m]
    gap: np.ndarray  # (N, M) bounding-sphere gaps [m] (the clearance itself for two spheres)


class _Instant:
    """Everything the checks and logs of one instant read, computed once when time moves on.

    A small mission of spheres (:attr:`Mission.SMALL_PAIRS`) keeps its distances and gaps as Python
    floats (``small``: positions, (N, N + M) distances to every UAV then object, (N, M) gaps): its
    checks are then a few float operations, where numpy would pay its per-call overhead dozens of
    times an instant. ``arr`` (:class:`_Arrays`) is made from those very floats, so it holds the same
    numbers, and only when a check needs it (see :meth:`Mission._inst_arrays`).
    """

    __slots__ = ("arr", "ost", "small", "t_s", "ust")

    def __init__(self, t_s: float, ust: list, ost: list, small: tuple | None, arr: _Arrays | None) -> None:
        self.t_s = t_s
        self.ust = ust  # VehicleState per UAV
        self.ost = ost  # (position (3,) [m], speed [m/s], heading [rad]) per object
        self.small = small
        self.arr = arr


@dataclass
class UAVAgent:
    spec: UAVSpec
    vehicle: Vehicle
    tcu: TCU
    setpoints: np.ndarray
    intercept_s: float | None = None  # its last interception
    contact: set = field(default_factory=set)
    detected: set = field(default_factory=set)
    peak_bank_deg: float = 0.0  # up to its last interception (the loiter's apart)
    loiter_peak_bank_deg: float = 0.0
    loitering: bool = False  # its work is done: it holds a standoff circle
    loiter_since_s: float | None = None
    turn_sq: list = field(default_factory=lambda: [0.0, 0, 0.0, 0])  # sum of squared heading rates, count: mission, loiter
    last_heading: float | None = None
    biased: bool = False  # its sensor carries a bias
    plan_out: object | None = None  # its last PeerPlan, sent with the next packet
    peer_plans: dict = field(default_factory=dict)  # source -> the last PeerPlan received
    solve_ms: list = field(default_factory=list)
    fallbacks: int = 0
    safety_body: Body | None = None  # fixed when the safety ellipsoid is a sphere (turning does not change it)


class MissionLog:
    """The CSV logs of one run, written row by row into a :class:`RunFolder`."""

    def __init__(self, folder: RunFolder) -> None:
        #: trajectories.csv, its rows formatted by hand (one write per log instant: see Mission._traj_text).
        self._traj = folder.text("trajectories.csv", TRAJ_COLUMNS)
        self._events = folder.writer("events.csv", EVENT_COLUMNS)
        #: predictions.csv, its rows formatted by trackfile.estimate_lines (see predictions()).
        self._pred = folder.text("predictions.csv", PREDICTION_COLUMNS)
        #: measurements.csv, its rows formatted by hand (see measurements()).
        self._meas = folder.text("measurements.csv", MEASUREMENT_COLUMNS)
        #: object id -> its cell of measurements.csv with its comma (csv_cells).
        self._meas_cells: dict = {}
        #: plans.csv, its rows formatted by the plan log (see PlanLog._rows).
        self.plans = folder.text("plans.csv", PLAN_COLUMNS)
        self._folder = folder
        #: (id of an estimate, id of its motion model) -> (the estimate, its lines joined without the
        #: last newline), this sample's.
        self._rows_cache: dict = {}
        #: (UAV id, object id) -> their cells of predictions.csv with their commas (csv_cells), alone
        #: and after a newline.
        self._pred_cells: dict = {}

    def event(self, t_s: float, event: str, oid: str, other: str) -> None:
        self._events.writerow([f"{t_s:.3f}", event, oid, other])
        self._folder.flush()  # events are rare and say why a run ended: never lose one

    def trajectories(self, text: str) -> None:
        """Rows of ``trajectories.csv``, formatted (``\\n``-terminated lines)."""
        self._traj.write(text)

    def measurements(self, items, received_by: list[str]) -> None:
        """Measurements (object id, :class:`Measurement`), each once, with the UAVs whose TCUs received
        them (``received_by``, written space-separated), as the CSV writer would write their rows (the
        numbers need no quoting; the ids' cells are made by :func:`csv_cells`)."""
        cells, tails = self._meas_cells, {}
        rb = " ".join(received_by)
        rows = []
        for object_id, m in items:
            # Python floats (tolist) format as numpy's do; math.sqrt is np.sqrt (both correctly rounded; a
            # negative variance, which np.sqrt makes NaN, is NaN here too).
            x, y, z = np.asarray(m.position_m, dtype=float).tolist()
            sd = [math.sqrt(v) if v >= 0.0 else math.nan for v in np.diagonal(m.cov_m2).tolist()]
            oc = cells.get(object_id)
            if oc is None:
                oc = cells[object_id] = csv_cells(object_id)
            tail = tails.get(m.source)
            if tail is None:
                tail = tails[m.source] = csv_cells(m.source, rb)[:-1]
            rows.append("%.3f,%s%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%s\n" % (m.t_s, oc, x, y, z, *sd, tail))  # noqa: UP031
        self._meas.write("".join(rows))

    def new_sample(self) -> None:
        """A TCU sample begins: the rows of the last one's estimates are not needed again."""
        self._rows_cache.clear()

    def predictions(self, uav_id: str, estimates: dict) -> None:
        """One TCU's estimates and predictions of every object it tracks this sample.

        The TCUs of a group share their estimates (the track pool): each shared one is formatted
        once per sample, its lines joined, and its text reused for every TCU holding it, the TCU's
        cells put before each line by one ``str.replace`` (a line holds no newline but its last).
        """
        cache, cells = self._rows_cache, self._pred_cells
        parts = []
        for oid, (tr, est) in sorted(estimates.items()):
            key = (id(est), id(tr.motion))
            hit = cache.get(key)
            if hit is None or hit[0] is not est:
                hit = cache[key] = (est, "".join(estimate_lines(tr, est))[:-1])
            if hit[1]:
                pre = cells.get((uav_id, oid))
                if pre is None:
                    c = csv_cells(uav_id, oid)
                    pre = cells[uav_id, oid] = (c, "\n" + c)
                parts += (pre[0], hit[1].replace("\n", pre[1]), "\n")
        if parts:
            self._pred.write("".join(parts))


@contextmanager
def _signals_as_interrupt():
    """SIGTERM and SIGHUP (what a batch system or a closed terminal sends) end the run like Ctrl-C.

    Handlers can only be set from the main thread; elsewhere (a Dask worker thread) the
    process's own handling stays.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


@contextmanager
def _frozen_heap():
    """The objects alive when the loop starts (the FDMs, models, tracks: most of a fleet's heap) kept
    out of the garbage collector's passes until it ends (``gc.freeze``): each full pass would walk
    them all again, for nothing (they stay alive through the run). Cyclic garbage made during the
    run is collected as before. A heap someone else froze is left as it is."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@functools.cache
def _blas() -> ThreadpoolController:
    """The process's BLAS libraries (threadpoolctl), found at the first mission: finding them costs
    about 1.5 ms, a limit on the found ones 20 us (numpy and SciPy, whose BLAS the compiled kernels
    call too, are loaded by then)."""
    return ThreadpoolController()


def _one_blas_thread():
    """A context in which BLAS runs on one thread: small matrices only, where threads would cost
    more in hand-offs than they save, and with another process on the machine far more (issue 13)."""
    return _blas().limit(limits=1)


def _tcu_config(sc: Scenario, u: UAVSpec) -> TCUConfig:
    base = TCUConfig()
    p = sc.planner
    kw = {k: v for k, v in (("h_c", p.h_c), ("h_p", p.h_p), ("lam", p.lam), ("k1", p.k1), ("k2", p.k2),
                             ("dr_max", p.dr_max)) if v is not None}
    extra = {}
    fields_ = base.__dataclass_fields__
    if "track_options" in fields_:
        extra["track_options"] = sc.estimation.track_options()
    if "bank_limit_rad" in fields_:
        extra["bank_limit_rad"] = u.bank_limit_rad
    for key in ("disturbance", "position_update"):
        if getattr(p, key) is not None and key in fields_:
            extra[key] = getattr(p, key)
    return TCUConfig(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, **kw, **extra,
                        "safety": u.safety, "sensor": u.sensor,
                        "speed_range_mps": p.speed_range_mps or u.speed_range_mps,
                        "z_range_m": (u.z_range_m[0], u.z_range_m[1]),
                        "position_noise_m": float(np.mean(sc.sigma_m))})


class Mission:
    """One scenario, built and ready to run (``reset`` is the constructor: build a new one to rerun)."""

    #: Up to this many UAV-UAV and UAV-object pairs (N (N + M)), a mission of spheres checks its
    #: instants on Python floats (see :class:`_Instant`); beyond, numpy's arrays are the cheaper.
    SMALL_PAIRS = 24

    def __init__(self, sc: Scenario) -> None:
        with _one_blas_thread():
            self._build(sc)

    def _build(self, sc: Scenario) -> None:
        self.sc = sc
        self.rng = np.random.default_rng(sc.seed)
        noise_default = NoiseConfig(measurement_m=float(np.mean(sc.sigma_m)))
        # One motion model per (model file, noise settings): many objects of one class share it.
        motion: dict = {}

        def motion_model(o):
            key = (str(o.model), o.noise)
            if key not in motion:
                motion[key] = MotionModel(load_model(o.model, ts_s=sc.ts_s), o.noise or noise_default)
            return motion[key]

        self.classes = {o.id: motion_model(o) for o in sc.targets + sc.obstacles}
        systems: dict = {}
        specs = sc.targets + sc.obstacles
        # Objects that share a truth model move as one fleet (one call per interval for all of them).
        shared = [t for t in dict.fromkeys(o.truth for o in specs if not o.truth.startswith(JSBSIM_PREFIX))
                  if sum(o.truth == t for o in specs) > 1]
        dt = 1.0 / sc.fdm_rate_hz
        for t in shared:
            systems[t] = discretize([ch.continuous for ch in load_model(t, ts_s=sc.ts_s).channels], dt)
        self._fleets = {t: ModelFleet(systems[t], dt) for t in shared}
        self.objects = [TruthObject(o, sc.fdm_rate_hz, sc.ts_s, sc.seed, systems, self._fleets,
                                    **self._vehicle_kw(k + len(sc.uavs))) for k, o in enumerate(specs)]
        self.targets = [o for o in self.objects if o.kind == "target"]
        #: Per UAV then object, its id and kind cells of trajectories.csv (see _traj_text).
        self._traj_cells = [csv_cells(u.id, "uav") for u in sc.uavs] + [csv_cells(o.id, o.kind) for o in self.objects]
        #: An instant's rows of trajectories.csv as one "%" format, its id and kind cells in it (see _traj_text).
        self._traj_fmt = "".join(
            [f"%s,{pre.replace('%', '%%')}%.3f,%.3f,%.3f,%.3f,%.3f,%s,%.3f,%.3f\n" for pre in self._traj_cells[:len(sc.uavs)]]
            + [f"%s,{pre.replace('%', '%%')}%.3f,%.3f,%s,%s,%.3f,,,,,\n" for pre in self._traj_cells[len(sc.uavs):]])
        #: Per object, its last altitude and speed and their cells (they often stay the same: formatted once).
        self._traj_last = [[math.nan, "", math.nan, ""] for _ in self.objects]
        #: Per UAV, (its setpoints array, their cells of trajectories.csv): see _traj_text.
        self._sp_cells: list[tuple[np.ndarray, str] | None] = [None] * len(sc.uavs)
        #: The objects that step themselves (a fleet's members move with their fleet).
        self._stepped = [o for o in self.objects if o.fleet is None]
        #: The earliest scheduled setpoint change of any object [s] (inf: none left).
        self._next_change_s = min((o.next_change_s() for o in self.objects), default=math.inf)
        self.uavs = []
        #: The TCUs' tracks, computed once where their inputs are identical (a group's shared measurements).
        self.track_pool = TrackPool()
        for k, u in enumerate(sc.uavs):
            v = Vehicle(u.aircraft, u.position_m, u.heading_rad, u.speed_mps, seed=sc.seed, rate_hz=sc.fdm_rate_hz,
                        **self._vehicle_kw(k), **({"mismatch": u.mismatch} if u.mismatch is not None else {}))
            tcu = TCU(load_model(u.model, ts_s=sc.ts_s), self.classes, u.position_m, u.speed_mps, u.heading_rad,
                      _tcu_config(sc, u), uav_id=u.id, pool=self.track_pool)
            self.uavs.append(UAVAgent(u, v, tcu, np.array([u.speed_mps, u.heading_rad, u.position_m[2]]),
                                      safety_body=Body.of(u.safety.shape()) if u.safety.is_sphere else None,
                                      biased=bool(np.any(u.sensor_bias_m != 0.0))))
        self.links: set[tuple[str, str]] = set()
        ms = sc.mission
        self.manager = MissionManager(ms.policy, [u.id for u in sc.uavs], [o.id for o in self.targets], ms.order,
                                      ms.loiter_radius_m, ms.loiter_point_m,
                                      {u.id: u.targets for u in sc.uavs if u.targets is not None})
        # The manager's own track of each target (section 3: it gives the TCUs the target's measurements),
        # held in the track pool: a TCU chasing the target is given the very measurement the manager
        # tracks, so its track (default options, the same horizon) is the manager's, computed once.
        #: target id -> its track's key in the pool (None before the first sample).
        self._target_keys: dict[str, int | None] = {o.id: None for o in self.targets}
        self._target_views: dict[str, TargetView] = {}
        self.network = Network(sc.comm, sc.seed, sc.ts_s)
        self._rank = {u.id: k for k, u in enumerate(sc.uavs)}
        #: (UAV, object) -> the last sensor-bias estimate of that UAV's track of the object.
        self._bias: dict = {}
        self._drift = sc.weather is not None and getattr(sc.weather, "drift_objects", False)
        #: Per fleet, its members' (object index, slot): their states are read from the fleet at once
        #: (see _object_states). None when the objects drift (each object's state then says where it is).
        self._fleet_members = None if self._drift else [
            (f, [(k, o.slot) for k, o in enumerate(self.objects) if o.fleet is f]) for f in self._fleets.values()]
        #: The objects whose states are read one by one (every object when they drift).
        self._solo = [(k, o) for k, o in enumerate(self.objects) if o.fleet is None or self._fleet_members is None]
        self.plan_log = PlanLog(None, sc.ts_s)
        self.t_s = 0.0
        self.collisions = 0
        self.log: MissionLog | None = None
        self._inst: _Instant | None = None
        # Shapes classified once: bounding radii, sphere pairs, obstacle columns.
        self._r_uav = np.array([u.safety.radii[1] for u in sc.uavs])
        self._r_obj = np.array([o.body.r_out for o in self.objects])
        self._obstacle = np.array([o.kind == "obstacle" for o in self.objects], dtype=bool)
        self._sphere_pair = (np.array([u.safety.is_sphere for u in sc.uavs])[:, None]
                             & np.array([o.body.sphere is not None for o in self.objects])[None, :])
        self._both_spheres = self._sphere_pair.copy()
        self._sphere_pair &= self._obstacle[None, :]
        self._all_spheres = bool(self._both_spheres.all())
        #: (N, M) UAV-obstacle pairs of which one is not a sphere (their clearance is computed).
        self._ellipsoid_obstacle = ~self._sphere_pair & self._obstacle[None, :]
        self._any_ellipsoid_obstacle = bool(self._ellipsoid_obstacle.any())
        #: (N, M) UAV-target pairs whose contact no longer matters.
        self._settled = np.zeros((len(self.uavs), len(self.objects)), dtype=bool)
        #: (N, M) smallest clearance so far, UAV safety ellipsoid to obstacle [m] (inf for targets).
        self._min_clear = np.full((len(self.uavs), len(self.objects)), math.inf)
        self._index = {o.id: j for j, o in enumerate(self.objects)}
        #: The obstacles' indices, their bodies, and the UAVs' sensors (what sensing reads every sample).
        self._obs_l = np.nonzero(self._obstacle)[0].tolist()
        self._obs_bodies = [self.objects[j].body for j in self._obs_l]
        self._sensors = [a.spec.sensor for a in self.uavs]
        n = len(self.uavs)
        self._uu_pairs = np.triu(np.ones((n, n), dtype=bool), k=1)
        self._uu_ij = np.nonzero(self._uu_pairs)
        #: (N, N) sums of the UAVs' bounding radii [m] (their safety spheres' contact distance).
        self._r_uu = self._r_uav[:, None] + self._r_uav[None, :]
        #: (N, N) smallest centre distance so far between two UAVs [m] (upper triangle).
        self._min_sep = np.full((n, n), math.inf)
        #: (N, N) this instant's UAV pairs close enough for their safety ellipsoids to meet (written
        #: only in the upper triangle: the rest stays False).
        self._uu_cand = np.zeros((n, n), dtype=bool)
        # The radii as a column and a row: the gaps subtract them in this order, every instant.
        self._r_uav_col, self._r_uav_row = self._r_uav[:, None], self._r_uav[None, :]
        self._r_obj_row = self._r_obj[None, :]
        m = len(self.objects)
        #: The instant's checks on Python floats (see _Instant): every pair a sphere pair, and few pairs.
        self._small = self._all_spheres and n * (n + m) <= self.SMALL_PAIRS
        self._r_uav_l, self._r_obj_l = self._r_uav.tolist(), self._r_obj.tolist()
        self._sphere_pair_l = self._sphere_pair.tolist()
        #: Upper-triangle UAV pairs (i, j, sum of their bounding radii [m]), in np.nonzero's order.
        self._uu_l = [(i, j, float(self._r_uu[i, j])) for i, j in zip(*(k.tolist() for k in self._uu_ij))]
        self._uav_contact: set[tuple[int, int]] = set()
        self.uav_collisions = 0
        #: UAV index -> its states at this sample's log instants, for the UAVs flown through the sample
        #: ahead of the rest (_fly_sample); empty between samples.
        self._flown_ahead: dict[int, list] = {}
        self._ahead_t0_s, self._ahead_n = 0.0, 0
        #: The objects' states at the block's log instants when they are flown ahead too (_fly_block), else None.
        self._objects_ahead: list | None = None
        #: The UAVs flown with the objects, log interval by log interval (all but those flown ahead).
        self._all_uavs = list(self.uavs)
        self._flown = self._all_uavs
        #: Per UAV, the bound of its acceleration the fly-ahead test assumes (see _busy) [m/s^2].
        self._a_uav = np.array([9.80665 * (math.tan(u.bank_limit_rad) + 1.0) for u in sc.uavs])
        self._a_uav_l = self._a_uav.tolist()
        self._Q_uav = np.array([u.safety.shape() for u in sc.uavs]).reshape(-1, 3, 3)
        self._Q_obj = np.array([o.Q for o in self.objects]).reshape(-1, 3, 3)
        self._w_obj = np.array([o.body.w for o in self.objects]).reshape(-1, 3)
        self._U_obj = np.ascontiguousarray(np.array([o.body.U for o in self.objects]).reshape(-1, 3, 3))
        bu = [Body.of(Q) for Q in self._Q_uav]
        self._w_uav = np.array([b.w for b in bu]).reshape(-1, 3)
        self._U_uav = np.ascontiguousarray(np.array([b.U for b in bu]).reshape(-1, 3, 3))
        self._uav_spheres_all = all(a.safety_body is not None for a in self.uavs)
        #: Per UAV, its safety sphere's radius (closed-form distances), or -1 for an ellipsoid.
        self._r_sphere_uav = np.array([-1.0 if a.safety_body is None or a.safety_body.sphere is None
                                       else a.safety_body.sphere for a in self.uavs], dtype=float)
        #: (N, M, 3) last closest point on each UAV's safety ellipsoid to each object (NaN: none yet).
        self._closest = np.full((len(self.uavs), len(self.objects), 3), np.nan)
        #: Clearances held (see _settle): every UAV a sphere (of positive radius), some obstacle not.
        self._lazy = (self.LAZY_CLEARANCES and self._any_ellipsoid_obstacle and self._uav_spheres_all
                      and bool(np.all(self._r_sphere_uav > 0.0)))
        #: The instants' held pairs since the last settling: (instant, UAV rows, object columns, their
        #: separation bounds [m], the instant's UAV (N, 3) and object (M, 3) positions [m]).
        self._held: list[tuple] = []
        self._q = 0  # the checks' instants counted (the held entries' time order)
        #: (N, M) the instant up to which each pair's held entries are settled.
        self._settled_q = np.zeros((len(self.uavs), len(self.objects)), dtype=np.int64)

    def _vehicle_kw(self, k: int) -> dict:
        """Weather for the ``k``-th JSBSim vehicle, with a turbulence seed of its own (JSBSim's default
        seed is the same for every instance: every aircraft would meet the same gusts)."""
        w = self.sc.weather
        if w is None:
            return {}
        seed = int(np.random.SeedSequence([self.sc.seed, 0x7475726B, k]).generate_state(1)[0] & 0x7FFFFFFF)
        return {"weather": w, "turbulence_seed": seed}

    # --- states, read once per instant ---------------------------------------------

    def _states(self):
        """UAV states and object (position, speed, heading) now; read once per instant."""
        inst = self._instant()
        return inst.ust, inst.ost

    def _object_states(self) -> list:
        """Every object's :meth:`TruthObject.state` now, a fleet's members from its kinematics at once
        (what their own calls return: the fleet's position rows, speeds and headings)."""
        members = self._fleet_members
        if members is None:
            return [o.state() for o in self.objects]
        ost: list = [None] * len(self.objects)
        for k, o in self._solo:
            ost[k] = o.state()
        for f, slots in members:
            P, speeds, headings = f.kinematics()
            rows = list(zip(P, speeds, headings))  # P row by row: its read-only views, as P[slot]
            for k, slot in slots:
                ost[k] = rows[slot]
        return ost

    def _read_states(self) -> tuple[list, list]:
        if not self._flown_ahead:
            return [a.vehicle.state() for a in self.uavs], self._object_states()
        # The UAVs flown through the sample ahead (see _fly_sample) are read from their records: at
        # a log instant, the state there; between log instants (fine steps, where none of their
        # pairs is checked) the next log instant's.
        k = min(math.ceil((self.t_s - self._ahead_t0_s) / self.sc.log_dt_s - 1e-6), self._ahead_n) - 1
        if k < 0:  # the sample's first instant is read before any UAV is flown ahead
            raise RuntimeError(f"states at t = {self.t_s:g} s read after UAVs were flown ahead")
        ahead = self._flown_ahead
        ost = self._object_states() if self._objects_ahead is None else self._objects_ahead[k]
        return [a.vehicle.state() if i not in ahead else ahead[i][k] for i, a in enumerate(self.uavs)], ost

    def _instant(self) -> _Instant:
        """This instant's states, positions, distances and gaps (see :class:`_Instant`), computed
        once per instant: the contact checks, the broad phase, the logs and the sample all read them."""
        inst = self._inst
        if inst is not None and inst.t_s == self.t_s:
            return inst
        ust, ost = self._read_states()
        if not self._small:
            inst = self._inst = _Instant(self.t_s, ust, ost, None, self._arrays_of(ust, ost))
            return inst
        # The arithmetic of _arrays_of, entry by entry: x - a, squared as x * x, summed in index
        # order (numpy's order for three terms) and rounded once by the square root; the gaps
        # subtract the two radii in turn. So every float is the array's.
        n = len(ust)
        P = [(s.x_m, s.y_m, s.z_m) for s in ust] + [st[0].tolist() for st in ost]
        d_l = []
        for x, y, z in P[:n]:
            row = []
            for a, b, c in P:
                dx, dy, dz = x - a, y - b, z - c
                row.append(math.sqrt(dx * dx + dy * dy + dz * dz))
            d_l.append(row)
        ro = self._r_obj_l
        gap_l = [[(d - r) - q for d, q in zip(row[n:], ro)] for row, r in zip(d_l, self._r_uav_l)]
        inst = self._inst = _Instant(self.t_s, ust, ost, (P, d_l, gap_l), None)
        return inst

    def _arrays_of(self, ust: list, ost: list) -> _Arrays:
        pu = np.array([(s.x_m, s.y_m, s.z_m) for s in ust], dtype=float).reshape(-1, 3)
        po = np.array([st[0] for st in ost]).reshape(-1, 3)
        # UAV-UAV and UAV-object distances and the gaps in one compiled pass, with numpy's arithmetic
        # (sqrt(((pu[:, None] - P[None]) ** 2).sum(axis=2)), then (dist - r_uav) - r_obj): each entry
        # is computed alone, so the numbers are those of separate passes.
        n, m = len(ust), len(ost)
        d = np.empty((n, n + m))
        gap = np.empty((n, m))
        _gk.centre_distances(pu, np.concatenate((pu, po)), self._r_uav, self._r_obj, d, gap)
        return _Arrays(pu, po, d[:, n:], d[:, :n], gap)

    def _inst_arrays(self, inst: _Instant) -> _Arrays:
        """The instant's :class:`_Arrays` (made from its Python floats the first time, for a small mission)."""
        if inst.arr is None:
            P, d_l, gap_l = inst.small
            n, k = len(inst.ust), len(P)
            d = np.array(d_l, dtype=float).reshape(n, k)
            inst.arr = _Arrays(np.array(P[:n], dtype=float).reshape(-1, 3), np.array(P[n:], dtype=float).reshape(-1, 3),
                               d[:, n:], d[:, :n], np.array(gap_l, dtype=float).reshape(n, k - n))
        return inst.arr

    # --- one TCU sample ----------------------------------------------------------

    def _measure(self, p: np.ndarray) -> np.ndarray:
        return p + self.rng.standard_normal(3) * self.sc.sigma_m

    def _sample(self) -> None:
        sc, t = self.sc, self.t_s
        R = np.diag(np.square(self.sc.sigma_m))
        inst = self._instant()
        ust = inst.ust
        obs = self._obs_l
        if inst.small is not None:  # a small mission: its Python floats (the arrays' numbers)
            P, d_l, _ = inst.small
            n = len(ust)
            pu, po_obs, dist_obs = P[:n], [P[n + j] for j in obs], [[row[n + j] for j in obs] for row in d_l]
        else:
            pu, po, dist = self._arrays()
            po_obs, dist_obs = po[obs], dist[:, obs]
        # Own detections and their measurements (Fig. 4), each sensor with its own bias.
        seen_idx = sensing.detections(pu, [s.heading_rad for s in ust], self._sensors, po_obs,
                                      self._obs_bodies, dist_obs)
        own: dict[str, dict[str, Measurement]] = {}
        for a, idx in zip(self.uavs, seen_idx):
            seen = {}
            for k in idx:
                o = self.objects[obs[k]]
                z = self._measure(po_obs[k])
                if a.biased:
                    z = z + a.spec.sensor_bias_m
                seen[o.id] = Measurement(t, z, R, a.spec.id)
            for oid in sorted(set(seen) - a.detected):
                self._event(t, "detect", a.spec.id, oid)
            for oid in sorted(a.detected - set(seen)):
                self._event(t, "lose", a.spec.id, oid)
            a.detected = set(seen)
            own[a.spec.id] = seen
        # Links (Fig. 5) and what each UAV receives through them; without cooperation nothing is
        # sent, so there are no links to report.
        ids = [a.spec.id for a in self.uavs]
        links = (sensing.links(ids, [s.position_m for s in ust], [s.heading_rad for s in ust],
                               [a.spec.comm for a in self.uavs]) if sc.cooperation else set())
        for pair in sorted(links - self.links):
            self._event(t, "link_up", *pair)
        for pair in sorted(self.links - links):
            self._event(t, "link_down", *pair)
        self.links = links
        packets = {a.spec.id: Packet(a.spec.id, t, own[a.spec.id], a.plan_out) for a in self.uavs}
        arrived = self.network.step(t, ids, links, packets)
        shapes = {o.id: o.spec.shape for o in self.objects}
        # The mission manager measures every target, keeps its own track of each and picks the TCUs' targets.
        tgt_reports = {}
        for o in self.targets:
            m = Measurement(t, self._measure(o.state()[0]), R, "mission manager")
            tgt_reports[o.id] = ObjectReport(o.id, o.id, (m,), o.spec.shape)
        self._manage(t, ust, tgt_reports)
        if self.log is not None:  # a target's measurement reaches the TCUs chasing it
            for o in self.targets:
                self.log.measurements([(o.id, tgt_reports[o.id].measurements[0])],
                                      [u for u in ids if self.manager.assigned[u] == o.id and not self.manager.done(u)])
        if self.log is not None:
            for a in self.uavs:  # each measurement once, with the UAVs it reaches (its own and its group)
                if own[a.spec.id]:
                    self.log.measurements(own[a.spec.id].items(), [a.spec.id, *self.network.reached.get(a.spec.id, ())])
        avoid = sc.mission.avoid_uavs
        if self.log is not None:
            self.log.new_sample()
        #: The reports of one set of this sample's packets (own and received, by source): every UAV
        #: of a group receiving them all gets the same list, built once.
        same_reports: dict[tuple, list] = {}
        mutual, rank = sc.mission.uav_priority == "mutual", self._rank
        # Without latency every packet that arrives is of this sample.
        all_now = self.network.config.latency_samples == 0
        for a, s in zip(self.uavs, ust):
            uid = a.spec.id
            got = arrived[uid]
            if avoid:  # the plans of direct neighbours (of higher priority unless mutual), the last one per source
                r_u = rank[uid]
                a.peer_plans.update([(d.packet.source, d.packet.plan) for d in got if d.hops == 1 and d.packet.plan
                                     is not None and (mutual or rank[d.packet.source] < r_u)])
            # Packets of this sample only (no late one to carry forward): the reports depend on
            # which sources they come from, nothing else.
            key = (tuple(sorted([uid, *[d.packet.source for d in got]]))
                   if all_now or all(d.packet.t_s >= t for d in got) else None)
            reports = same_reports.get(key) if key is not None else None
            if reports is None:
                known: dict[str, list] = {oid: [m] for oid, m in own[uid].items()}
                for d in got:
                    for oid, m in d.packet.measurements.items():
                        known.setdefault(oid, []).append(m if m.t_s >= t else self._forward(a, oid, m, t))
                # Sorted by source (then time), the same order for every UAV of a group: identical inputs
                # give identical tracks, which the track pool computes once (issue 13).
                reports = [ObjectReport(oid, oid, tuple(sorted(ms, key=_by_source)), shapes[oid])
                           for oid, ms in sorted(known.items())]
                if key is not None:
                    same_reports[key] = reports
            kw = {}
            if avoid and a.peer_plans:
                h_p = a.tcu.config.h_p
                a.peer_plans = {k: v for k, v in a.peer_plans.items() if t - v.t_s < (h_p - 0.5) * sc.ts_s}
                kw["peers"] = tuple(a.peer_plans[k] for k in sorted(a.peer_plans))
            tid = self.manager.assigned[uid]
            if self.manager.done(uid):
                self._start_loiter(a, t)
                kw["target_path_m"] = self._loiter_path(a, s)
                target = None
            else:
                target = tgt_reports[tid]
            rec = a.tcu.step(t, self._measure(s.position_m), target, reports, **kw)
            if self.log is not None:
                self.log.predictions(uid, a.tcu.estimates)
            for oid, (_, est) in a.tcu.estimates.items():
                if est.bias is not None and est.bias.bias_m:
                    self._bias[(uid, oid)] = est.bias
            self.plan_log.add(uid, t, rec)
            if avoid and sc.cooperation and hasattr(a.tcu, "broadcast"):
                a.plan_out = a.tcu.broadcast(rec)
            a.solve_ms.append(rec.plan.solve_s * 1e3)
            if rec.plan.status != OPTIMAL:
                a.fallbacks += 1
                self._event(t, rec.plan.status, uid, "")
            # The plan is inside the bounds up to round-off; the autopilot's envelope check is exact.
            lo_s, hi_s = a.spec.speed_range_mps
            lo_z, hi_z = a.spec.z_range_m
            sp = np.array([min(max(rec.setpoints[0], lo_s), hi_s), rec.setpoints[1],
                           min(max(rec.setpoints[2], lo_z), hi_z)])
            sp.flags.writeable = False  # replaced, never changed in place: _traj_text formats it once
            a.setpoints = sp
            a.vehicle.set_setpoints(Setpoints(*sp))

    def _forward(self, a: UAVAgent, oid: str, m: Measurement, t_s: float) -> Measurement:
        """A late measurement moved to this sample with the receiving TCU's own track of the object."""
        tr = a.tcu.tracks.get(oid)
        vel = track_velocity(tr) if tr is not None else None
        env = self.classes[oid].model.envelope
        bound = env.speed_max_mps if env is not None else 50.0
        return carry_forward(m, t_s, None if vel is None else vel[0], None if vel is None else vel[1], bound,
                             self.classes[oid].noise.accel_allowance_mps2)

    def _manage(self, t_s: float, ust, reports: dict[str, ObjectReport]) -> None:
        """The manager's target tracks and its choice of targets (events ``assign``)."""
        h_p = max(a.tcu.config.h_p for a in self.uavs)
        views = {}
        pool = self.track_pool
        for o in self.targets:
            m = reports[o.id].measurements[0]
            oid, motion = o.id, self.classes[o.id]
            # The make key a TCU gives its own track of this target (its class is its id in a mission's
            # reports; the manager's track has the default options), so that the two are shared.
            key, est = pool.step(self._target_keys[oid], t_s, [m], h_p, functools.partial(Track, motion, oid),
                                 make_key(oid, oid, motion, {}))
            self._target_keys[oid] = key
            if est is None or not est.confirmed:
                pos, vel = m.position_m, np.zeros(3)
                path = np.repeat(pos[None], h_p, axis=0)
            else:
                tr = pool.track(key)
                v = track_velocity(tr)
                vel = v[0] if v is not None else np.zeros(3)
                pos = tr.motion.S @ est.x_filt
                path = est.prediction.position_m
            views[o.id] = TargetView(o.id, np.asarray(pos, dtype=float), vel, path, float(o.body.r_out))
        self._target_views = views
        for uid, tid in self.manager.step(t_s, self._uav_views(ust), views):
            self._event(t_s, "assign", uid, tid or "")

    def _uav_views(self, ust) -> list[UAVView]:
        return [UAVView(a.spec.id, np.asarray(s.position_m, dtype=float), np.array([s.vn_mps, s.ve_mps, s.vd_mps]),
                        a.spec.speed_range_mps[1] if self.sc.planner.speed_range_mps is None
                        else self.sc.planner.speed_range_mps[1], a.spec.bank_limit_rad, float(a.spec.safety.radii[1]))
                for a, s in zip(self.uavs, ust)]

    def _start_loiter(self, a: UAVAgent, t_s: float) -> None:
        if not a.loitering:
            a.loitering = True
            a.loiter_since_s = t_s
            self._event(t_s, "loiter", a.spec.id, self.manager.last_target(a.spec.id) or "")

    def _loiter_path(self, a: UAVAgent, s) -> np.ndarray:
        u = UAVView(
            a.spec.id, np.asarray(s.position_m, dtype=float), np.array([s.vn_mps, s.ve_mps, s.vd_mps]),
            float(a.tcu.config.speed_range_mps[1]), a.spec.bank_limit_rad, float(a.spec.safety.radii[1]))
        lo, hi = a.tcu.config.speed_range_mps
        speed = min(max(s.speed_xy_mps, lo), hi)
        return self.manager.loiter_path(u, self._target_views, speed, a.tcu.config.h_p, self.sc.ts_s)

    # --- between samples -----------------------------------------------------------

    def _arrays(self):
        """Positions now: UAVs (N, 3) [m], objects (M, 3) [m], and the (N, M) centre distances [m]."""
        arr = self._inst_arrays(self._instant())
        return arr.pu, arr.po, arr.dist

    def _uav_shapes(self, ust) -> np.ndarray:
        """(N, 3, 3) safety shape matrices now (turned with each UAV's heading unless a sphere) [m^2]."""
        if self._uav_spheres_all:
            return self._Q_uav  # read only
        Qs = self._Q_uav.copy()
        for i, a in enumerate(self.uavs):
            if a.safety_body is None:
                Qs[i] = a.spec.safety.shape(yaw_offset_rad=ust[i].heading_rad)
        return Qs

    def _contacts(self, t_s: float, near: np.ndarray | None = None) -> None:
        """Interception and collision at this instant; min clearances and peak bank.

        Broad phase first: the gap along each pair's centre line (:func:`separation_bound`) is a
        lower bound of its clearance, so the exact ellipsoid tests run only for pairs that may
        touch, and the exact clearance only where it could beat the pair's minimum so far (warm
        started from the pair's last closest point). ``near`` (N, M) limits the instant's checks
        to those pairs (the fine steps between log samples, where only pairs that could touch
        need looking at).
        """
        inst = self._instant()
        self._peak_banks(inst.ust)
        if near is not None and not near.any():
            return
        if near is None and inst.small is not None and self._small_contacts(inst.small[2]):
            return
        live = near  # None: every pair
        arr = self._inst_arrays(inst)
        pu, po, gap = arr.pu, arr.po, arr.gap  # sphere pairs: closed form, to the last bit
        # The bound is +inf outside ``live``, so no test below picks a pair that is not live.
        Qu = None
        if self._all_spheres:  # every bound is a sphere gap: no shapes needed
            bound = gap if near is None else np.where(near, gap, np.inf)
        else:
            Qu = self._uav_shapes(inst.ust)
            if live is None:  # every pair, in one compiled pass (no gathered shapes)
                bound = separation_bounds(pu, Qu, po, self._Q_obj)
                sp = self._both_spheres
            else:
                ii, jj = np.nonzero(live)
                bound = np.full(gap.shape, np.inf)
                bound[ii, jj] = separation_bound(pu[ii], Qu[ii], po[jj], self._Q_obj[jj])
                sp = live & self._both_spheres
            bound[sp] = gap[sp]
        # Sphere pairs: the bound is the clearance itself. One masked call: where the bound is
        # not below the minimum (or is NaN) fmin keeps the minimum, as the comparison would.
        np.fmin(self._min_clear, bound, out=self._min_clear, where=self._sphere_pair)
        # Ellipsoid pairs where the exact clearance could set a new minimum, and pairs that may touch.
        maybe = bound <= 0.0
        any_maybe = bool(maybe.any())
        bodies: dict[int, Body] = {}
        if self._any_ellipsoid_obstacle:
            ei, ej = np.nonzero(self._ellipsoid_obstacle & (bound < self._min_clear))
            if self._lazy and ei.size:
                ei, ej = self._hold(ei, ej, bound, pu, po)
            if ei.size:  # one compiled call for every pair that needs its exact clearance
                Qu = self._uav_shapes(inst.ust) if Qu is None else Qu
                wu, Uu = self._w_uav, self._U_uav
                if not self._uav_spheres_all:
                    wu, Uu = wu.copy(), Uu.copy()
                    for i in set(ei.tolist()):
                        b = self._body(i, Qu, bodies)
                        wu[i], Uu[i] = b.w, b.U
                c = _gk.clearances_from(ei, ej, pu, Qu, wu, Uu, po, self._Q_obj, self._w_obj, self._U_obj,
                                        self._closest, bound[ei, ej] > 0.0, self._r_sphere_uav)
                self._min_clear[ei, ej] = np.minimum(self._min_clear[ei, ej], c)
        if any_maybe:
            Qu = self._uav_shapes(inst.ust) if Qu is None else Qu
            for i, j in zip(*np.nonzero(maybe)):
                a, o = self.uavs[i], self.objects[j]
                touching = body_intersects(pu[i], self._body(i, Qu, bodies), po[j], o.body)
                if touching and o.id not in a.contact:
                    if o.kind == "target":
                        if self.manager.record(a.spec.id, o.id, t_s):
                            a.intercept_s = t_s
                            self._event(t_s, "intercept", a.spec.id, o.id)
                            self._settled[i, j] = True
                            if self.manager.policy == "assign":
                                self._settled[:, j] = True
                    else:
                        self.collisions += 1
                        self._event(t_s, "collision", a.spec.id, o.id)
                    a.contact.add(o.id)
                elif not touching:
                    a.contact.discard(o.id)
        for i, a in enumerate(self.uavs):  # pairs the broad phase put apart are not touching
            if a.contact:
                a.contact = {oid for oid in a.contact
                             if maybe[i, self._index[oid]] or not (live is None or live[i, self._index[oid]])}

    #: Sphere-ellipsoid clearances held and settled later (see _settle); False: computed at once.
    LAZY_CLEARANCES = True
    #: Held instants are settled at least this often (bounds the memory they hold).
    SETTLE_EVERY = 24

    def _hold(self, ei: np.ndarray, ej: np.ndarray, bound: np.ndarray, pu: np.ndarray,
              po: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hold this instant's candidate pairs ``(ei, ej)`` that their ``bound`` puts apart (see
        :meth:`_settle`) and return the others, whose exact test needs its warm start now: their held
        instants settled first, those whose bound is still below their minimum."""
        self._q += 1
        b = bound[ei, ej]
        apart = b > 0.0
        if apart.any():
            self._held.append((self._q, ei[apart], ej[apart], b[apart], pu, po))
        ei, ej = ei[~apart], ej[~apart]
        if ei.size:
            self._settle(ei, ej)
            self._settled_q[ei, ej] = self._q
            still = bound[ei, ej] < self._min_clear[ei, ej]
            ei, ej = ei[still], ej[still]
        if len(self._held) >= self.SETTLE_EVERY:
            self._settle()
        return ei, ej

    def _settle(self, ei: np.ndarray | None = None, ej: np.ndarray | None = None) -> None:
        """Settle the held clearances of the pairs ``(ei, ej)`` (every pair: None): their minimum so far
        and last closest point (``_min_clear``, ``_closest``) as the checks of every held instant in turn
        would leave them.

        A UAV's safety sphere and an ellipsoid apart by their separation bound have a clearance
        (:func:`~flightsim.geometry._kernels.sphere_distance`) that no warm start changes, so it need
        not be computed at the instant: the instants where it could set a new minimum are held, and
        settled (:func:`flightsim.mission._kernels.settle`) before the pair's exact test needs its
        warm start, every :attr:`SETTLE_EVERY` held instants and for the summary. An approaching pair,
        whose minimum falls every instant, then has the clearance of its few closest instants computed
        rather than of every one.
        """
        held = self._held
        if not held:
            return
        q = np.concatenate([np.full(len(h[1]), h[0], dtype=np.int64) for h in held])
        ii = np.concatenate([h[1] for h in held])
        jj = np.concatenate([h[2] for h in held])
        b = np.concatenate([h[3] for h in held])
        keep = q > self._settled_q[ii, jj]
        if ei is not None:
            pick = np.zeros(self._min_clear.shape, dtype=bool)
            pick[ei, ej] = True
            keep &= pick[ii, jj]
        else:
            self._held = []
        idx = np.nonzero(keep)[0]
        if idx.size:
            pu = np.concatenate([h[4][h[1]] for h in held])[idx]
            po = np.concatenate([h[5][h[2]] for h in held])[idx]
            ii, jj, b, q = ii[idx], jj[idx], b[idx], q[idx]
            order = np.lexsort((b, ii * self._min_clear.shape[1] + jj))
            _mk.settle(order, ii, jj, b, q, pu, po, self._r_sphere_uav, self._w_obj, self._U_obj,
                       self._min_clear, self._closest)

    def _peak_banks(self, ust: list) -> None:
        """Each UAV's peak bank so far, with its state now (the loiter's apart)."""
        for a, s in zip(self.uavs, ust):
            bank = abs(math.degrees(s.roll_rad))
            if a.loitering:
                a.loiter_peak_bank_deg = max(a.loiter_peak_bank_deg, bank)
            else:
                a.peak_bank_deg = max(a.peak_bank_deg, bank)

    def _small_contacts(self, gap_l: list) -> bool:
        """:meth:`_contacts` of every pair of a small mission of spheres on its Python floats, when no
        pair may touch (True); False leaves the instant to the arrays (a gap <= 0, or NaN), which
        redo the minima (the same) and decide the contacts."""
        mc = self._min_clear
        for i, (row, sp) in enumerate(zip(gap_l, self._sphere_pair_l)):
            for j, g in enumerate(row):
                if not g > 0.0:
                    return False
                if sp[j] and g < mc[i, j]:
                    mc[i, j] = g
        for a in self.uavs:  # no pair touching
            if a.contact:
                a.contact = set()
        return True

    def _body(self, i: int, Qu: np.ndarray, bodies: dict) -> Body:
        """UAV ``i``'s safety body now (``Qu``: :meth:`_uav_shapes`), made once per check in ``bodies``."""
        b = bodies.get(i)
        if b is None:
            a = self.uavs[i]
            b = bodies[i] = a.safety_body if a.safety_body is not None else Body.of(Qu[i])
        return b

    def _uav_contacts(self, t_s: float, near: np.ndarray | None = None) -> None:
        """UAV-UAV contact (their safety ellipsoids meet) and minimum separation (centre distance).

        Like :meth:`_contacts`: every pair at log samples, only ``near`` (N, N, upper triangle)
        pairs at the fine steps between them.
        """
        n = len(self.uavs)
        if n < 2:
            return
        inst = self._instant()
        if near is None and inst.small is not None:
            # every pair on the Python floats, while none is close enough to touch (else the arrays)
            d_l, ms = inst.small[1], self._min_sep
            for i, j, r in self._uu_l:
                d = d_l[i][j]
                if not d > r:
                    break
                ms[i, j] = min(ms[i, j], d)
            else:
                self._uav_contact = set()
                return
        arr = self._inst_arrays(inst)
        duu = arr.duu
        if near is None:
            # Every pair, in masked calls on the whole matrix (the rest of both stays inf / False):
            # the running minimum (fmin keeps the minimum where the distance is not below it, as the
            # comparison would), then the pairs close enough to touch, in the upper triangle's order.
            np.fmin(self._min_sep, duu, out=self._min_sep, where=self._uu_pairs)
            cand = np.less_equal(duu, self._r_uu, out=self._uu_cand, where=self._uu_pairs)
            if not cand.any():
                self._uav_contact = set()  # every pair checked, none touching
                return
            ii, jj = self._uu_ij
            ci, cj = np.nonzero(cand)
        else:
            ii, jj = np.nonzero(near)
            if ii.size == 0:
                return
            d = duu[ii, jj]
            old = self._min_sep[ii, jj]
            self._min_sep[ii, jj] = np.where(d < old, d, old)
            cand = d <= self._r_uu[ii, jj]
            ci, cj = ii[cand], jj[cand]
        ust, pu = inst.ust, arr.pu
        touching_now = set()
        for i, j in zip(ci, cj):
            a, b = self.uavs[i], self.uavs[j]
            ba, bb = (u.safety_body if u.safety_body is not None
                      else Body.of(u.spec.safety.shape(yaw_offset_rad=ust[k].heading_rad)) for u, k in ((a, i), (b, j)))
            if body_intersects(pu[i], ba, pu[j], bb):
                touching_now.add((i, j))
                if (i, j) not in self._uav_contact:
                    self.uav_collisions += 1
                    self._event(t_s, "uav_collision", *sorted((a.spec.id, b.spec.id)))
        if self._uav_contact:
            checked = set(zip(ii.tolist(), jj.tolist()))
            self._uav_contact = {p for p in self._uav_contact if p not in checked} | touching_now
        else:
            self._uav_contact = touching_now

    def _near_objects(self, inst: _Instant, v_u: list[float], horizon_s: float) -> np.ndarray | None:
        """(N, M) UAV-object pairs whose ellipsoids could meet within ``horizon_s`` (speeds ``v_u`` [m/s]
        of the UAVs), or None when none could (see :meth:`_near`)."""
        v_o = [st[1] for st in inst.ost]
        if not (v_u and v_o):
            return None
        # speeds can grow within the interval: allow 10 m/s more for each. Far apart (the common
        # case), the closest pair beyond the reach of the two fastest says at once that no pair is
        # near: the reach only grows with the speeds (rounding too), so the answer is the full test's.
        # (Every gap beyond it is the minimum beyond it, NaN included: a small mission's floats.)
        reach = (max(v_u) + max(v_o) + 20.0) * horizon_s + 1.0
        small = inst.small
        if (all(g > reach for row in small[2] for g in row) if small is not None
                else bool(self._inst_arrays(inst).gap.min() > reach)):
            return None
        vu, vo = np.array(v_u), np.array(v_o)
        near = self._inst_arrays(inst).gap <= (vu[:, None] + vo[None, :] + 20.0) * horizon_s + 1.0
        # A pair whose interception is recorded (visit-all), or a target someone intercepted (assign),
        # needs no fine steps: flying around it later changes nothing.
        near &= ~self._settled
        return near if near.any() else None

    def _near(self, horizon_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(N, M) UAV-object and (N, N) UAV-UAV pairs whose ellipsoids could meet within ``horizon_s``,
        or None when no pair could (the common case, told apart without building either array)."""
        inst = self._instant()
        ust, small = inst.ust, inst.small
        v_u = [math.sqrt(s.vn_mps**2 + s.ve_mps**2 + s.vd_mps**2) for s in ust]
        vmax_u = max(v_u, default=0.0)
        near = self._near_objects(inst, v_u, horizon_s)
        near_uu = None
        if len(v_u) > 1:
            reach = (vmax_u + vmax_u + 20.0) * horizon_s + 1.0
            ru = self._r_uav_l
            if small is not None:
                d_l = small[1]
                far = all((d_l[i][j] - ru[i]) - ru[j] > reach for i, j, _ in self._uu_l)
            else:
                gap_uu = self._inst_arrays(inst).duu - self._r_uav_col - self._r_uav_row
                # the closest pair of the upper triangle (a minimum: exact whichever way it is taken)
                far = bool(np.min(gap_uu, where=self._uu_pairs, initial=math.inf) > reach)
            if not far:
                vu = np.array(v_u)
                gap_uu = self._inst_arrays(inst).duu - self._r_uav_col - self._r_uav_row
                near_uu = (gap_uu <= (vu[:, None] + vu[None, :] + 20.0) * horizon_s + 1.0) & self._uu_pairs
                if not near_uu.any():
                    near_uu = None
        if near is None and near_uu is None:
            return None
        n = len(ust)
        return (np.zeros((n, len(inst.ost)), dtype=bool) if near is None else near,
                np.zeros((n, n), dtype=bool) if near_uu is None else near_uu)

    def _advance(self, n_steps: int) -> str:
        """Integrate ``n_steps`` FDM steps; returns a vehicle status other than flying, or FLYING."""
        rate = self.sc.fdm_rate_hz
        dt = 1.0 / rate
        done = 0
        # Every UAV flown ahead: the block's broad phase put every pair apart (see below).
        near = self._near(n_steps * dt) if len(self._flown_ahead) < len(self.uavs) else None
        if near is not None and self._flown_ahead:
            # The block's broad phase (_busy) put every pair of a UAV flown ahead apart for the whole
            # block (_fly_sample): its pairs need no fine steps, and its states between log instants
            # are not there to check.
            rows = list(self._flown_ahead)
            near = (near[0].copy(), near[1].copy())
            near[0][rows] = False
            near[1][rows] = False
            near[1][:, rows] = False
            if not (near[0].any() or near[1].any()):
                near = None
        fine = near is not None
        while done < n_steps:
            # Split at the next scheduled setpoint change of any object.
            nxt = self._next_change_s
            to_change = max(1, math.ceil((nxt - self.t_s) / dt - 1e-9)) if math.isfinite(nxt) else n_steps
            chunk = 1 if fine else min(n_steps - done, to_change)
            for a in self._flown:
                st = a.vehicle.advance(chunk)
                if st != FLYING:
                    self._event(self.t_s + chunk * dt, "vehicle_failure", a.spec.id, st)
                    return st
            for f in self._fleets.values():
                f.advance(chunk * dt)
            if self._drift:
                for o in self.objects:
                    o.drift(self.sc.weather.wind_ned_mps(self.t_s, o.state()[0][2]), chunk * dt)
            for o in self._stepped:
                st = o.advance(chunk)
                if st != FLYING:
                    self._event(self.t_s + chunk * dt, "vehicle_failure", o.id, st)
                    return st
            done += chunk
            self.t_s = t = round((self.t_s + chunk * dt) * rate) / rate
            if self._next_change_s <= t + 1e-9:  # some object's next setpoint is due (what apply_schedule tests)
                for o in self.objects:
                    o.apply_schedule(t)
                self._next_change_s = min((o.next_change_s() for o in self.objects), default=math.inf)
            if done == n_steps:
                self._contacts(t)
                self._uav_contacts(t)
            elif fine:
                self._contacts(t, near[0])
                self._uav_contacts(t, near[1])
        return FLYING

    #: UAVs are flown ahead of the rest (see :meth:`_fly_sample`) in blocks of at most this long [s];
    #: FLY_AHEAD False flies every UAV interval by interval (the same results: the tests compare).
    AHEAD_BLOCK_S = 1.0
    FLY_AHEAD = True

    def _fly_sample(self, steps_ts: int, steps_log: int) -> str:
        """Fly from one TCU sample to the next: log instants, contact checks, fine steps where near.

        The sample is flown in blocks of log intervals (:attr:`AHEAD_BLOCK_S`). A UAV that nothing
        could come near within a block (:meth:`_busy`) and that cannot reach the ground in it is
        flown through the block first, in one
        :meth:`~flightsim.flight.vehicle.Vehicle.advance_recording` (its setpoints are fixed until
        the next sample and nothing else acts on it), its states at the log instants recorded; the
        others are flown with the objects, log interval by log interval, with fine steps where a
        pair is near. The checks and logs read the same states at the same instants as if every
        UAV had been flown interval by interval: one JSBSim aircraft flown a long stretch alone
        keeps its working set in the caches, where aircraft taking turns every few steps (and the
        mission's Python work between the turns) evict each other's. (A UAV flown ahead is seen at
        the log instants only: at the fine steps of other pairs its record is the next log
        instant's, so its peak bank is that of its log instants.)

        Returns a vehicle status other than flying, or FLYING. A UAV flown ahead that stops flying
        ends the run in the log interval it stopped in, the others flown ahead having flown to
        the block's end (only a non-finite state can do that: the ground is out of its reach).
        """
        dt = 1.0 / self.sc.fdm_rate_hz
        n_log = steps_ts // steps_log
        per = max(k for k in range(1, n_log + 1) if n_log % k == 0 and k * steps_log * dt <= max(
            self.AHEAD_BLOCK_S, steps_log * dt) + 1e-9)
        self._log_instant()
        try:
            for b in range(n_log // per):
                if b:
                    self._log_instant()
                busy = self._busy(per * steps_log * dt) if self.FLY_AHEAD else [True] * len(self.uavs)
                ahead: dict[int, list] = {}
                failed = None
                for i, a in enumerate(self.uavs):
                    if busy[i] or not a.vehicle.ground_out_of_reach(per * steps_log * dt):
                        continue
                    rec = ahead[i] = a.vehicle.advance_recording(per * steps_log, steps_log)
                    if len(rec) < per:
                        failed = (len(rec), a)
                        break
                self._flown_ahead, self._ahead_t0_s, self._ahead_n = ahead, self.t_s, per
                self._flown = [a for i, a in enumerate(self.uavs) if i not in ahead]
                if failed is None and len(ahead) == len(self.uavs) and self._objects_can_fly_ahead(per * steps_log * dt):
                    self._fly_block(per, steps_log)
                    self._flown_ahead, self._flown = {}, self._all_uavs
                    continue
                for k in range(per):
                    if k:
                        self._log_instant()
                    if failed is not None and k == failed[0]:
                        st = failed[1].vehicle.status
                        self._event(self.t_s + steps_log * dt, "vehicle_failure", failed[1].spec.id, st)
                        return st
                    st = self._advance(steps_log)
                    if st != FLYING:
                        return st
                self._flown_ahead, self._flown = {}, self._all_uavs
        finally:
            self._flown_ahead, self._flown, self._objects_ahead = {}, self._all_uavs, None
        return FLYING

    def _objects_can_fly_ahead(self, duration_s: float) -> bool:
        """Whether the objects can be flown through the next ``duration_s`` ahead of the checks too: a
        small mission of model objects (no fleet, no drift, no JSBSim object) with no setpoint change due."""
        return (self._small and not self._fleets and not self._drift and all(o.model is not None for o in self.objects)
                and self._next_change_s > self.t_s + duration_s + 1e-9)

    def _fly_block(self, per: int, steps_log: int) -> None:
        """A block of ``per`` log intervals with every UAV flown ahead (:meth:`_fly_sample`): the objects
        are flown through it too, their states at the log instants recorded, and the block's checks made
        on all its instants at once when no pair could touch at any of them (every gap positive, every
        UAV pair beyond its contact distance): the running minima are minima over the block, and nothing
        else can happen. Otherwise each instant is checked as :meth:`_advance` would, on the records.
        The numbers are those of the instant-by-instant flight (:class:`_Instant`'s arithmetic, the
        objects' own steps).
        """
        rate = self.sc.fdm_rate_hz
        dt = 1.0 / rate
        n = len(self.uavs)
        times = []
        t = self.t_s
        for _ in range(per):  # what _advance does with no UAV to fly and no setpoint change due
            t = round((t + steps_log * dt) * rate) / rate
            times.append(t)
        recs = [o.advance_recording(steps_log, per) for o in self.objects]
        ost_rec = [[r[k] for r in recs] for k in range(per)]  # per instant, every object's state
        ust_rec = [[self._flown_ahead[i][k] for i in range(n)] for k in range(per)]
        block = self._block_minima(ust_rec, ost_rec)
        if block is None:
            self._objects_ahead = ost_rec
            for k in range(per):
                self.t_s = times[k]
                self._contacts(self.t_s)
                self._uav_contacts(self.t_s)
                if k < per - 1:
                    self._log_instant()
            self._objects_ahead = None
            return
        # The running minima: the block's (a minimum whichever way it is taken), where lower. No
        # minimum is NaN (fmin never makes one), so the comparison is np.fmin's.
        g_min, s_min = block
        mc, ms = self._min_clear, self._min_sep
        for i, (row, sp) in enumerate(zip(g_min, self._sphere_pair_l)):
            for j, g in enumerate(row):
                if sp[j] and g < mc[i, j]:
                    mc[i, j] = g
        for (i, j, _), d in zip(self._uu_l, s_min):
            ms[i, j] = min(ms[i, j], d)
        for a in self.uavs:  # no pair touching
            if a.contact:
                a.contact = set()
        self._uav_contact = set()
        for k in range(per):
            self.t_s = times[k]
            self._peak_banks(ust_rec[k])
            if k < per - 1:
                self._log_instant(ust_rec[k], ost_rec[k])

    def _block_minima(self, ust_rec: list, ost_rec: list) -> tuple[list, list] | None:
        """A block's (:meth:`_fly_block`) smallest UAV-object gaps (N lists of M) and UAV-pair distances
        (in ``_uu_l``'s order) over its instants, or None when a pair could touch at one of them (a gap
        not positive, a UAV pair not beyond its contact distance, or a NaN). Each number is
        :meth:`_instant`'s: the differences squared as ``x * x``, summed in index order, one square
        root, the two radii subtracted in turn (numpy's arithmetic for the same arrays)."""
        sqrt, inf = math.sqrt, math.inf
        r_u, r_o, uu = self._r_uav_l, self._r_obj_l, self._uu_l
        g_min = [[inf] * len(r_o) for _ in r_u]
        s_min = [inf] * len(uu)
        for ust, ost in zip(ust_rec, ost_rec):
            pu = [(s.x_m, s.y_m, s.z_m) for s in ust]
            po = [st[0].tolist() for st in ost]
            for (x, y, z), r, row in zip(pu, r_u, g_min):
                for j, ((a, b, c), q) in enumerate(zip(po, r_o)):
                    dx, dy, dz = x - a, y - b, z - c
                    g = (sqrt(dx * dx + dy * dy + dz * dz) - r) - q
                    if not g > 0.0:
                        return None
                    row[j] = min(row[j], g)
            for k, (i, j, r) in enumerate(uu):
                (x, y, z), (a, b, c) = pu[i], pu[j]
                dx, dy, dz = x - a, y - b, z - c
                d = sqrt(dx * dx + dy * dy + dz * dz)
                if not d > r:
                    return None
                s_min[k] = min(s_min[k], d)
        return g_min, s_min

    def _busy(self, horizon_s: float) -> list[bool]:
        """Per UAV, whether another UAV or an object could come near it within ``horizon_s``.

        UAV-object pairs by :meth:`_near`'s bound (speeds grow by at most 10 m/s each); UAV pairs
        by their relative motion: within ``T`` the relative position departs from its straight-line
        extrapolation by at most ``(a_i + a_j) T^2 / 2``, with ``a = g (tan(bank limit) + 1)``
        per UAV (the coordinated turn's acceleration at the bank limit, plus 1 g for speed and
        climb changes and gusts). So UAVs flying side by side, 60 m apart, are not near each other
        for the next second, where their speeds alone would say they are.
        """
        inst = self._instant()
        n = len(self.uavs)
        near = self._near_objects(inst, [math.sqrt(s.vn_mps**2 + s.ve_mps**2 + s.vd_mps**2) for s in inst.ust],
                                  horizon_s)
        busy = [False] * n if near is None else near.any(axis=1).tolist()
        if n > 1 and inst.small is not None:  # a few pairs: the same bound on Python floats
            d_l, ust, a_l, T = inst.small[1], inst.ust, self._a_uav_l, horizon_s
            for i, j, r in self._uu_l:
                si, sj = ust[i], ust[j]
                dn, de, dd = si.vn_mps - sj.vn_mps, si.ve_mps - sj.ve_mps, si.vd_mps - sj.vd_mps
                if d_l[i][j] - r <= math.sqrt(dn * dn + de * de + dd * dd) * T + 0.5 * (a_l[i] + a_l[j]) * T * T + 1.0:
                    busy[i] = busy[j] = True
        elif n > 1:
            arr = self._inst_arrays(inst)
            v = np.array([(s.vn_mps, s.ve_mps, s.vd_mps) for s in inst.ust])
            dv = v[:, None, :] - v[None, :, :]
            v_rel = np.sqrt(np.sum(dv * dv, axis=2))
            a = self._a_uav
            reach_uu = v_rel * horizon_s + 0.5 * (a[:, None] + a[None, :]) * horizon_s**2 + 1.0
            near_uu = ((arr.duu - self._r_uu) <= reach_uu) & self._uu_pairs
            if near_uu.any():
                b_uu = near_uu.any(axis=0) | near_uu.any(axis=1)
                busy = [x or bool(y) for x, y in zip(busy, b_uu)]
        return busy

    # --- logging and the whole run ---------------------------------------------------

    def _log_instant(self, ust: list | None = None, ost: list | None = None) -> None:
        """Trajectory rows and heading-rate statistics at a log instant (its states, or the instant's)."""
        if ust is None:
            ust, ost = self._states()
        dt = self.sc.log_dt_s
        for a, s in zip(self.uavs, ust):
            if a.last_heading is not None:
                rate = math.degrees(math.atan2(math.sin(s.heading_rad - a.last_heading),
                                               math.cos(s.heading_rad - a.last_heading))) / dt
                k = 2 if a.loitering else 0
                a.turn_sq[k] += rate * rate
                a.turn_sq[k + 1] += 1
            a.last_heading = s.heading_rad
        if self.log is not None:
            self.log.trajectories(self._traj_text(ust, ost))

    def _traj_text(self, ust: list, ost: list) -> str:
        """This instant's trajectory rows, one line per UAV and object, as the CSV writer would write
        them: the numbers need no quoting and the id and kind cells are made once (``_traj_cells``)."""
        t = f"{self.t_s:.3f}"
        sp_cells = self._sp_cells
        degrees = math.degrees
        vals: list = []
        # The values of the rows in order, formatted by one "%" (UP031) of the instant's format: the text
        # of one f"{v:.3f}" per cell, joined, at about half the cost.
        for k, (a, s) in enumerate(zip(self.uavs, ust)):
            # The setpoint cells change only when a sample gives the UAV a new setpoints array:
            # formatted once per array (held here, so its identity cannot be reused meanwhile).
            hit = sp_cells[k]
            if hit is None or hit[0] is not a.setpoints:
                r0, r1, r2 = a.setpoints.tolist()  # Python floats: they format as numpy's do, faster
                hit = sp_cells[k] = (a.setpoints, "%.3f,%.3f,%.3f" % (r0, _wrap_deg(r1), r2))  # noqa: UP031
            vals += (t, s.x_m, s.y_m, s.z_m, s.speed_xy_mps, degrees(s.heading_rad), hit[1], s.airspeed_mps,
                     degrees(s.roll_rad))
        for (pos, spd, hd), last in zip(ost, self._traj_last):
            x, y, z = pos.tolist()
            # a cell is reused only for the same nonzero value (0.0 and -0.0 are equal, their text is not)
            if z != last[0] or z == 0.0:
                last[0], last[1] = z, "%.3f" % z  # noqa: UP031
            if spd != last[2] or spd == 0.0:
                last[2], last[3] = spd, "%.3f" % spd  # noqa: UP031
            vals += (t, x, y, last[1], last[3], _wrap_deg(hd))
        return self._traj_fmt % tuple(vals)

    def _reached(self) -> None:
        """The plans' predicted positions for this instant, reached (when it is a TCU sample)."""
        k = self.t_s / self.sc.ts_s
        if abs(k - round(k)) < 1e-6:
            ust, _ = self._states()
            self.plan_log.reached(self.t_s, {a.spec.id: np.round(np.asarray(s.position_m, dtype=float), 3)
                                             for a, s in zip(self.uavs, ust)})

    def _event(self, t_s: float, event: str, oid: str, other: str) -> None:
        if self.log is not None:
            self.log.event(t_s, event, oid, other)

    #: The rows are flushed to the run folder at most this often [s of wall time] (and at the end,
    #: and an event at once): a reader or a killed run sees them this fresh, and a short mission
    #: is not slowed by a write per file per sample.
    FLUSH_EVERY_S = 1.0

    def run(self, out_dir: str | Path, progress: bool = True, overwrite: bool = False) -> dict:
        """Fly the scenario into the run folder ``out_dir`` and return the summary.

        Writes ``trajectories.csv``, ``events.csv``, ``predictions.csv``, ``measurements.csv``,
        ``summary.json`` and a copy of the scenario (see :mod:`flightsim.mission.runfolder` for
        the folder rules: locked, refused when not empty unless ``overwrite``). Ctrl-C, SIGTERM
        and SIGHUP end the run as ``interrupted`` with every row and the summary written; an
        exception ends it as ``failed`` (an ``error`` event says what) and is raised again.

        Parameters
        ----------
        out_dir : str or Path
            The run folder.
        progress : bool
            A progress bar on stderr (only when it is a terminal).
        overwrite : bool
            Replace a previous run in ``out_dir``.
        """
        sc = self.sc
        with RunFolder(out_dir, overwrite) as folder:
            folder.write_text(Path(sc.source).name, sc.text)
            folder.write_json("summary.json", self._summary(RUNNING, None, 0.0))
            self.log = MissionLog(folder)
            self.plan_log = PlanLog(self.log.plans, sc.ts_s)
            wall0 = flushed_s = time.perf_counter()
            status, mission_time, why = "timeout", None, None
            steps_ts = round(sc.ts_s * sc.fdm_rate_hz)
            steps_log = round(sc.log_dt_s * sc.fdm_rate_hz)
            n_samples = math.ceil(sc.duration_s / sc.ts_s - 1e-9)
            bar = tqdm(total=round(sc.duration_s, 3), unit="s", desc=sc.name, disable=None if progress else True,
                       bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
            try:
                with _signals_as_interrupt(), _one_blas_thread(), _frozen_heap():
                    self._contacts(0.0)
                    self._uav_contacts(0.0)
                    for _ in range(n_samples):
                        self._reached()
                        self._sample()
                        if self._fly_sample(steps_ts, steps_log) != FLYING:
                            status = "failed"
                        now = time.perf_counter()
                        if now - flushed_s >= self.FLUSH_EVERY_S:
                            folder.flush()
                            flushed_s = now
                        bar.update(round(self.t_s - bar.n, 3))
                        if status == "failed":
                            break
                        if self.manager.complete:
                            status = "completed"
                            mission_time = round(self.manager.complete_s, 3)
                            break
                    self._log_instant()
                    self._reached()
            except KeyboardInterrupt as exc:
                status, why = "interrupted", str(exc) or "SIGINT"
            except Exception as exc:  # keep the rows and say what happened, then let it surface
                status = "failed"
                self._event(self.t_s, "error", type(exc).__name__, str(exc).replace("\n", " ")[:200])
                raise
            finally:
                if status == "completed":  # the bar ends where the mission did
                    bar.total = bar.n
                    bar.refresh()
                bar.close()
                self.plan_log.close()
                summary = self._summary(status, mission_time, time.perf_counter() - wall0)
                if why is not None:
                    summary["interrupted_by"] = why
                folder.write_json("summary.json", summary)
                self.log = None
        return summary

    def _bias_summary(self) -> dict:
        """Per UAV and object, the last bias estimate of every sensor its track saw (and whether it is observable)."""
        out: dict = {}
        for (uid, oid), b in sorted(self._bias.items()):
            out.setdefault(uid, {})[oid] = {
                src: {"bias_m": [round(float(v), 3) for v in b.bias_m[src]],
                      "sigma_m": [round(float(v), 3) for v in b.sigma_m[src]], "observability": b.observability[src]}
                for src in sorted(b.bias_m)}
        return out

    def _uav_summary(self, i: int, a: UAVAgent) -> dict:
        def rms(k):
            n = a.turn_sq[k + 1]
            return round(math.sqrt(a.turn_sq[k] / n), 3) if n else None

        out = {"intercept_time_s": None if a.intercept_s is None else round(a.intercept_s, 3),
               "interceptions": [[tid, round(ts, 3)] for tid, ts in self.manager.interceptions[a.spec.id]],
               "min_clearance_m": {o.id: round(float(self._min_clear[i, j]), 3)
                                   for j, o in sorted(enumerate(self.objects), key=lambda jo: jo[1].id)
                                   if o.kind == "obstacle" and math.isfinite(self._min_clear[i, j])},
               "peak_bank_deg": round(a.peak_bank_deg, 2), "heading_rate_rms_dps": rms(0)}
        if a.loitering:
            out["loiter"] = {"since_s": round(a.loiter_since_s, 3), "peak_bank_deg": round(a.loiter_peak_bank_deg, 2),
                             "heading_rate_rms_dps": rms(2)}
        return out

    def _summary(self, status: str, mission_time: float | None, wall_s: float) -> dict:
        self._settle()
        all_ms = np.concatenate([np.asarray(a.solve_ms) for a in self.uavs]) if self.uavs else np.zeros(0)

        def pct(q):
            return round(float(np.percentile(all_ms, q)), 3) if all_ms.size else None

        versions = _versions()
        return {
            "scenario": self.sc.name, "scenario_file": Path(self.sc.source).name, "seed": self.sc.seed,
            "status": status, "ts_s": self.sc.ts_s, "h_p": self.uavs[0].tcu.config.h_p if self.uavs else None,
            "mission_time_s": mission_time, "collisions": self.collisions, "uav_collisions": self.uav_collisions,
            "min_uav_separation_m": {"/".join(sorted((a.spec.id, b.spec.id))): round(float(self._min_sep[i, j]), 3)
                                     for i, a in enumerate(self.uavs) for j, b in enumerate(self.uavs)
                                     if j > i and math.isfinite(self._min_sep[i, j])},
            "uavs": {a.spec.id: self._uav_summary(i, a) for i, a in enumerate(self.uavs)},
            "targets": {tid: {"intercepted_by": [[u, round(ts, 3)] for u, ts in by]}
                        for tid, by in self.manager.intercepted_by.items()},
            "policy": self.manager.policy,
            "comm": self.network.stats.as_dict(),
            "plan_error_m": self.plan_log.errors(),
            **({"sensor_bias": self._bias_summary()} if self._bias else {}),
            "planner": {"solves": int(all_ms.size), "solve_ms_median": pct(50), "solve_ms_p95": pct(95),
                        "solve_ms_max": round(float(all_ms.max()), 3) if all_ms.size else None,
                        "fallbacks": int(sum(a.fallbacks for a in self.uavs))},
            "sim_time_s": round(self.t_s, 3), "wall_time_s": round(wall_s, 3), "versions": versions,
        }
