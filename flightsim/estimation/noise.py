"""Noise covariances of one object class: ``W_nl``, ``W_l`` (eqs. 13-14) and ``V`` (eq. 15).

Defaults and why:

* ``setpoint_*`` (random walk of the unknown setpoints, eq. 8, per TCU sample): the
  setpoints of a target or obstacle are not known and change when its operator
  decides. A random walk whose standard deviation is a fraction of the largest
  likely change per sample lets the filter follow a new setpoint in a few samples
  without chasing noise: 0.3 m/s, 4 deg and 1 m per sample by default. Over the
  10-step horizon of the paper that is about 1 m/s, 13 deg and 3 m: the spread of
  the manoeuvres of the paper's objects (a 40 deg heading change) is covered once a
  manoeuvre is detected (below).
* ``loop_*`` (``omega_G``, eq. 9): perturbations of the object's own loops (gusts,
  model error of G). They enter where the setpoint enters, ``omega_G = B_G w``, so
  that they excite the loop as a disturbance does, not its internal coordinates
  at random: 0.3 m/s, 1.5 deg and 0.5 m per sample.
* ``linearization_m`` (``omega_n``, eq. 12): the error of the first-order Taylor
  motion equation over one period, of order ``ts s dtheta^2 / 2``: 0.5 m.
* ``measurement_m`` (``V``, eq. 15): the position sensor's standard deviation per axis
  when a measurement does not carry its own: 5 m.

Manoeuvres (adjustable process noise, Bar-Shalom et al. 2001, sec. 11.2): when the
fading sum of NIS (fading factor ``maneuver_fading``) exceeds its chi-square quantile
``maneuver_probability``, the setpoint random walk variance is multiplied by
``maneuver_inflation`` (9: three times the standard deviation) until the innovations
are consistent again. A setpoint change is a jump, not a walk: this lets the filter
follow one in a few samples without making it noisy the rest of the time.

Track start: three samples must agree with straight motion within
``accel_allowance_mps2`` (1 m/s^2) of acceleration before a track is initialized.
The same allowance decides whether two consecutive gated-out measurements agree with
each other (a manoeuvre: the gate reopens) or not (isolated outliers of a fault).

Gating: a measurement whose normalized innovation squared exceeds the chi-square
quantile ``gate_probability`` (3 degrees of freedom; 0.9999, NIS 21.1, about 4.6
sigma: a faulty sensor's 20-sigma outlier, NIS in the hundreds on an established
track, fails it even where a young track's prior is widest) is rejected. Rejections
that agree with each other are a manoeuvre, not a fault: two in a row on a smooth
path with the last used measurement, or ``gate_open_after`` in a row, reopen the
gate with the setpoint covariance multiplied by ``reopen_inflation`` (4: enough to follow the
turn that the rejections revealed; with 25, tracks of fast-turning objects, a second-order
heading at 0.5 rad/s, diverged in 14-21 of 40 seeded runs, speed estimate going negative,
against 0 of 40 with 4, which changes nothing on the paper's obstacle). A track not
updated for ``max_gap_s`` is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from flightsim.io.fields import Table, load_toml


@dataclass(frozen=True, slots=True)
class NoiseConfig:
    """Standard deviations per TCU sample (SI, radians) and track-management settings."""

    setpoint_speed_mps: float = 0.3
    setpoint_heading_rad: float = math.radians(4.0)
    setpoint_z_m: float = 1.0
    loop_speed_mps: float = 0.3
    loop_heading_rad: float = math.radians(1.5)
    loop_z_m: float = 0.5
    linearization_m: float = 0.5
    measurement_m: float = 5.0
    gate_probability: float = 0.9999
    gate_open_after: int = 3
    reopen_inflation: float = 4.0
    max_gap_s: float = 20.0
    maneuver_probability: float = 0.99
    maneuver_fading: float = 0.5
    maneuver_inflation: float = 9.0
    accel_allowance_mps2: float = 1.0


#: Upper bounds of the settings (lower bounds are in :func:`noise_from_table`). A standard deviation per TCU
#: sample beyond them is no longer a random walk of a vehicle's setpoints or a loop disturbance but a
#: teleport: 50 m/s, 180 deg and 500 m per sample, 1 km of linearization error or measurement noise (more
#: than the sensor ranges it is measured within). Inflations above 1e6 (a thousandfold standard deviation)
#: wipe the track's memory; a gap of an hour or 100 gate rejections in a row are not coasting but a lost
#: track; 100 m/s^2 (10 g) is beyond any airframe's manoeuvre.
LIMITS = {"speed_mps": 50.0, "heading_deg": 180.0, "z_m": 500.0, "position_m": 1000.0, "inflation": 1e6,
          "gap_s": 3600.0, "count": 100, "accel_mps2": 100.0}


def noise_from_table(t: Table) -> NoiseConfig:
    """Read a ``[noise]`` table (degrees in files, radians inside); absent keys keep the defaults."""
    d = NoiseConfig()
    L = LIMITS
    cfg = NoiseConfig(
        setpoint_speed_mps=t.number("setpoint_speed_mps", d.setpoint_speed_mps, min=0.0, max=L["speed_mps"]),
        setpoint_heading_rad=math.radians(t.number("setpoint_heading_deg", math.degrees(d.setpoint_heading_rad),
                                                   min=0.0, max=L["heading_deg"])),
        setpoint_z_m=t.number("setpoint_z_m", d.setpoint_z_m, min=0.0, max=L["z_m"]),
        loop_speed_mps=t.number("loop_speed_mps", d.loop_speed_mps, min=0.0, max=L["speed_mps"]),
        loop_heading_rad=math.radians(t.number("loop_heading_deg", math.degrees(d.loop_heading_rad), min=0.0,
                                               max=L["heading_deg"])),
        loop_z_m=t.number("loop_z_m", d.loop_z_m, min=0.0, max=L["z_m"]),
        linearization_m=t.number("linearization_m", d.linearization_m, min=0.0, max=L["position_m"]),
        measurement_m=t.number("measurement_m", d.measurement_m, min=0.0, min_exclusive=True, max=L["position_m"]),
        gate_probability=t.number("gate_probability", d.gate_probability, min=0.5, max=1.0),
        gate_open_after=t.integer("gate_open_after", d.gate_open_after, min=1, max=L["count"]),
        reopen_inflation=t.number("reopen_inflation", d.reopen_inflation, min=1.0, max=L["inflation"]),
        max_gap_s=t.number("max_gap_s", d.max_gap_s, min=0.0, min_exclusive=True, max=L["gap_s"]),
        maneuver_probability=t.number("maneuver_probability", d.maneuver_probability, min=0.5, max=1.0),
        maneuver_fading=t.number("maneuver_fading", d.maneuver_fading, min=0.0, max=0.95),
        maneuver_inflation=t.number("maneuver_inflation", d.maneuver_inflation, min=1.0, max=L["inflation"]),
        accel_allowance_mps2=t.number("accel_allowance_mps2", d.accel_allowance_mps2, min=0.0, max=L["accel_mps2"]),
    )
    # A sigma near zero makes the innovation covariance singular: at least 1 mm (the scenario's sigma_m bound).
    if cfg.measurement_m < 1e-3:
        raise t.error("measurement_m", f"must be >= 0.001 m, got {cfg.measurement_m:g}")
    t.done()
    return cfg


def load_noise(path: str | Path) -> NoiseConfig:
    """A TOML file whose top level (or ``[noise]`` table) holds :class:`NoiseConfig` fields."""
    top = Table(load_toml(path), str(path))
    if top.has("noise"):
        cfg = noise_from_table(top.table("noise"))
        top.done()
        return cfg
    return noise_from_table(top)
