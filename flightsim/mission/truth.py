"""Targets and obstacles as they really move: a continuous-time truth model or a JSBSim aircraft."""

from __future__ import annotations

import math

import numpy as np

from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import FLYING, Vehicle
from flightsim.geometry.ellipsoid import Body
from flightsim.identification.model import load_model
from flightsim.mission.objects import ModelFleet, ModelObject, discretize
from flightsim.mission.scenario import JSBSIM_PREFIX, ObjectSpec


class TruthObject:
    """A target or obstacle as it really moves: its truth model or a JSBSim aircraft, on its schedule."""

    def __init__(self, spec: ObjectSpec, fdm_rate_hz: float, ts_s: float, seed: int = 0,
                 systems: dict | None = None, fleets: dict | None = None, weather=None,
                 turbulence_seed: int | None = None) -> None:
        """``systems``: a cache of discretized truth models shared by the objects of one mission
        (path -> :func:`~flightsim.mission.objects.discretize` result), so that many objects of one
        model are discretized once. ``fleets``: truth model path -> :class:`ModelFleet` for models
        that several objects share; such an object is a member of its fleet, which the mission
        advances once for all of them (this object's :meth:`advance` then does nothing).
        ``weather``: a JSBSim object flies in it (with ``turbulence_seed``); a model object drifts
        with its steady wind when the mission calls :meth:`drift`."""
        self.spec = spec
        self.id, self.kind = spec.id, spec.kind
        self.dt_s = 1.0 / fdm_rate_hz
        first = spec.schedule[0]
        r0 = np.array([first.speed_mps, first.heading_rad, first.z_m])
        self.vehicle: Vehicle | None = None
        self.model: ModelObject | None = None
        self.fleet: ModelFleet | None = None
        self.slot = -1
        if spec.truth.startswith(JSBSIM_PREFIX):
            kw = {} if weather is None else {"weather": weather, "turbulence_seed": turbulence_seed}
            self.vehicle = Vehicle(spec.truth[len(JSBSIM_PREFIX):], spec.position_m, first.heading_rad, first.speed_mps,
                                   seed=seed, rate_hz=fdm_rate_hz, **kw)
            self.vehicle.set_setpoints(Setpoints(*r0))
        else:
            systems = {} if systems is None else systems
            system = systems.get(spec.truth)
            if system is None:
                m = load_model(spec.truth, ts_s=ts_s)
                system = systems[spec.truth] = discretize([ch.continuous for ch in m.channels], self.dt_s)
            fleet = (fleets or {}).get(spec.truth)
            if fleet is not None:
                self.fleet, self.slot = fleet, fleet.add(spec.position_m, r0)
            else:
                self.model = ModelObject(None, spec.position_m, r0, dt_s=self.dt_s, system=system)
        self._next = 1
        #: Displacement by the wind so far [m] and the wind now [m/s] (model objects that drift).
        self.drift_m = np.zeros(3)
        self._wind_mps = np.zeros(3)
        self._drifting = False  # a wind or a displacement so far (else the model's own state is the state)
        self.Q = spec.shape.shape()
        self.radii = spec.shape.radii
        self.body = Body.of(self.Q)

    def next_change_s(self) -> float:
        return self.spec.schedule[self._next].t_s if self._next < len(self.spec.schedule) else math.inf

    def apply_schedule(self, t_s: float) -> None:
        while self._next < len(self.spec.schedule) and self.spec.schedule[self._next].t_s <= t_s + 1e-9:
            c = self.spec.schedule[self._next]
            if self.vehicle is not None:
                self.vehicle.set_setpoints(Setpoints(c.speed_mps, c.heading_rad, c.z_m))
            elif self.fleet is not None:
                self.fleet.set_setpoints(self.slot, [c.speed_mps, c.heading_rad, c.z_m])
            else:
                self.model.set_setpoints([c.speed_mps, c.heading_rad, c.z_m])
            self._next += 1

    def advance(self, n_steps: int) -> str:
        if self.vehicle is not None:
            return self.vehicle.advance(n_steps)
        if self.model is not None:
            self.model.step_n(n_steps)
        return FLYING

    def advance_recording(self, n_steps: int, k: int) -> list[tuple[np.ndarray, float, float]]:
        """:meth:`advance` ``n_steps`` ``k`` times, and :meth:`state` after each (a model object of its
        own, not drifting: in one :meth:`~flightsim.mission.objects.ModelObject.step_record`)."""
        if self.model is not None and not self._drifting:
            return self.model.step_record(n_steps, k)
        out = []
        for _ in range(k):
            self.advance(n_steps)
            out.append(self.state())
        return out

    def drift(self, wind_mps: np.ndarray, duration_s: float) -> None:
        """A model object carried by the horizontal wind ``wind_mps`` (3,) for ``duration_s`` (JSBSim ones fly in it)."""
        if self.vehicle is None:
            w = np.array([wind_mps[0], wind_mps[1], 0.0])
            self.drift_m = self.drift_m + w * duration_s
            self._wind_mps = w
            self._drifting = bool(w.any() or self.drift_m.any())

    def state(self) -> tuple[np.ndarray, float, float]:
        """Position [m], horizontal speed over ground [m/s], course [rad]."""
        if self.vehicle is not None:
            s = self.vehicle.state()
            return s.position_m, s.speed_xy_mps, s.heading_rad
        if self.model is not None:
            pos, speed, heading = self.model.kinematics()
        else:
            P, speeds, headings = self.fleet.kinematics()
            pos, speed, heading = P[self.slot], speeds[self.slot], headings[self.slot]
        if not self._drifting:
            return pos, speed, heading
        vx = speed * math.cos(heading) + self._wind_mps[0]
        vy = speed * math.sin(heading) + self._wind_mps[1]
        return pos + self.drift_m, math.hypot(vx, vy), math.atan2(vy, vx)
