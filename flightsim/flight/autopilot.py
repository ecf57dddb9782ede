"""Autopilot gains per airframe, and the setpoints the autopilot holds.

The loops themselves run inside JSBSim (``aircraft/systems/flightsim_autopilot.xml``)
at the full FDM rate; this module reads an airframe's ``autopilot.toml``, checks it,
and turns it into the ``ap/gain/*`` and ``ap/limit/*`` property values that system
reads, converting SI to JSBSim's feet here and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from flightsim.errors import InputError
from flightsim.io.fields import Table, load_toml
from flightsim.units import FT_PER_M, M_PER_FT


@dataclass(frozen=True, slots=True)
class Setpoints:
    """The three setpoints of the motion model (paper Fig. 1).

    Attributes
    ----------
    speed_mps : float
        Horizontal speed setpoint r_s, m/s. Held as true airspeed in calm air (equal
        in level flight), and as horizontal ground speed in weather, with the airspeed
        kept within the airframe's envelope (where it cannot be, e.g. a tailwind
        stronger than the margin above the lowest airspeed, the ground speed is the
        envelope's airspeed plus the wind along the track).
    heading_rad : float
        Horizontal heading (course over ground) setpoint r_theta, rad from north,
        clockwise (NED). Held as the direction of the horizontal ground velocity,
        so in a wind the aircraft crabs and its track, not its nose, points there.
    z_m : float
        Altitude setpoint r_z as NED z, m (negative up).
    """

    speed_mps: float
    heading_rad: float
    z_m: float


@dataclass(frozen=True, slots=True)
class Envelope:
    """Setpoints the autopilot accepts for one airframe (SI, NED z)."""

    speed_min_mps: float
    speed_max_mps: float
    z_min_m: float  # highest allowed altitude setpoint (most negative z)
    z_max_m: float  # lowest allowed altitude setpoint

    def check(self, sp: Setpoints, source: str = "setpoint") -> None:
        """Raise :class:`InputError` for a NaN or out-of-envelope setpoint."""
        for name, value in (("speed_mps", sp.speed_mps), ("heading_rad", sp.heading_rad), ("z_m", sp.z_m)):
            if not math.isfinite(value):
                raise InputError(source, name, f"must be finite, got {value}")
        if not self.speed_min_mps <= sp.speed_mps <= self.speed_max_mps:
            raise InputError(source, "speed_mps", f"{sp.speed_mps:g} outside the airframe's "
                             f"[{self.speed_min_mps:g}, {self.speed_max_mps:g}] m/s")
        if not self.z_min_m <= sp.z_m <= self.z_max_m:
            raise InputError(source, "z_m", f"{sp.z_m:g} outside the airframe's "
                             f"[{self.z_min_m:g}, {self.z_max_m:g}] m (NED z, negative up)")


@dataclass(frozen=True, slots=True)
class AutopilotGains:
    """Gains and limits of one airframe's autopilot, SI units.

    Each field maps to one ``ap/gain/*`` or ``ap/limit/*`` property of the JSBSim
    system; see the system file for the loop structure.
    """

    envelope: Envelope
    speed_kp_per_mps: float
    speed_ki_per_m: float
    altitude_kp_per_s: float
    climb_max_mps: float
    sink_max_mps: float
    climb_kp_rad_per_mps: float
    climb_ki_rad_per_m: float
    turn_pitch_ff_rad: float
    pitch_up_max_rad: float
    pitch_down_max_rad: float
    pitch_kp_per_rad: float
    pitch_ki_per_rad_s: float
    pitch_kq_s: float
    course_kp_per_s: float
    course_ki_per_s2: float
    turn_rate_max_rps: float
    bank_max_rad: float
    bank_rate_max_rps: float
    roll_kp_per_rad: float
    roll_kd_s: float
    yaw_kbeta_per_rad: float
    yaw_kr_s: float

    def properties(self) -> dict[str, float]:
        """Property values for the JSBSim system, in its units (ft, ft/s, rad)."""
        return {
            "ap/gain/speed-kp": self.speed_kp_per_mps * M_PER_FT,
            "ap/gain/speed-ki": self.speed_ki_per_m * M_PER_FT,
            "ap/limit/airspeed-min-fps": self.envelope.speed_min_mps * FT_PER_M,
            "ap/limit/airspeed-max-fps": self.envelope.speed_max_mps * FT_PER_M,
            "ap/gain/altitude-kp": self.altitude_kp_per_s,
            "ap/limit/climb-fps": self.climb_max_mps * FT_PER_M,
            "ap/limit/sink-fps": self.sink_max_mps * FT_PER_M,
            "ap/gain/climb-kp": self.climb_kp_rad_per_mps * M_PER_FT,
            "ap/gain/climb-ki": self.climb_ki_rad_per_m * M_PER_FT,
            "ap/gain/turn-pitch-ff": self.turn_pitch_ff_rad,
            "ap/limit/pitch-up-rad": self.pitch_up_max_rad,
            "ap/limit/pitch-down-rad": self.pitch_down_max_rad,
            "ap/gain/pitch-kp": self.pitch_kp_per_rad,
            "ap/gain/pitch-ki": self.pitch_ki_per_rad_s,
            "ap/gain/pitch-kq": self.pitch_kq_s,
            "ap/gain/course-kp": self.course_kp_per_s,
            "ap/gain/course-ki": self.course_ki_per_s2,
            "ap/limit/turn-rate-rps": self.turn_rate_max_rps,
            "ap/limit/bank-rad": self.bank_max_rad,
            "ap/limit/bank-rate-rps": self.bank_rate_max_rps,
            "ap/gain/roll-kp": self.roll_kp_per_rad,
            "ap/gain/roll-kd": self.roll_kd_s,
            "ap/gain/yaw-kbeta": self.yaw_kbeta_per_rad,
            "ap/gain/yaw-kr": self.yaw_kr_s,
        }


def load_gains(path: str | Path) -> AutopilotGains:
    """Read and validate an airframe's ``autopilot.toml``."""
    src = str(path)
    top = Table(load_toml(path), src)
    env = top.table("envelope")
    envelope = Envelope(
        speed_min_mps=env.number("speed_min_mps", required=True, min=0.0, min_exclusive=True),
        speed_max_mps=env.number("speed_max_mps", required=True, min=0.0, min_exclusive=True),
        z_min_m=env.number("z_min_m", required=True, max=0.0),
        z_max_m=env.number("z_max_m", required=True, max=0.0),
    )
    env.done()
    if envelope.speed_min_mps >= envelope.speed_max_mps:
        raise InputError(src, "envelope.speed_max_mps", "must exceed speed_min_mps")
    if envelope.z_min_m >= envelope.z_max_m:
        raise InputError(src, "envelope.z_max_m", "must exceed z_min_m")

    pos = {"min": 0.0}
    sp, alt, crs = top.table("speed"), top.table("altitude"), top.table("course")
    gains = AutopilotGains(
        envelope=envelope,
        speed_kp_per_mps=sp.number("kp_per_mps", required=True, **pos),
        speed_ki_per_m=sp.number("ki_per_m", required=True, **pos),
        altitude_kp_per_s=alt.number("kp_per_s", required=True, **pos),
        climb_max_mps=alt.number("climb_max_mps", required=True, **pos),
        sink_max_mps=alt.number("sink_max_mps", required=True, **pos),
        climb_kp_rad_per_mps=alt.number("climb_kp_rad_per_mps", required=True, **pos),
        climb_ki_rad_per_m=alt.number("climb_ki_rad_per_m", required=True, **pos),
        turn_pitch_ff_rad=alt.number("turn_pitch_ff_rad", required=True, **pos),
        pitch_up_max_rad=math.radians(alt.number("pitch_up_max_deg", required=True, min=0.0, max=45.0)),
        pitch_down_max_rad=math.radians(alt.number("pitch_down_max_deg", required=True, min=0.0, max=45.0)),
        pitch_kp_per_rad=alt.number("pitch_kp_per_rad", required=True, **pos),
        pitch_ki_per_rad_s=alt.number("pitch_ki_per_rad_s", required=True, **pos),
        pitch_kq_s=alt.number("pitch_kq_s", required=True, **pos),
        course_kp_per_s=crs.number("kp_per_s", required=True, **pos),
        course_ki_per_s2=crs.number("ki_per_s2", required=True, **pos),
        turn_rate_max_rps=math.radians(crs.number("turn_rate_max_dps", required=True, min=0.5, max=90.0)),
        bank_max_rad=math.radians(crs.number("bank_max_deg", required=True, min=1.0, max=60.0)),
        bank_rate_max_rps=math.radians(crs.number("bank_rate_max_dps", required=True, min=1.0, max=180.0)),
        roll_kp_per_rad=crs.number("roll_kp_per_rad", required=True, **pos),
        roll_kd_s=crs.number("roll_kd_s", required=True, **pos),
        yaw_kbeta_per_rad=crs.number("yaw_kbeta_per_rad", required=True, **pos),
        yaw_kr_s=crs.number("yaw_kr_s", required=True, **pos),
    )
    for t in (sp, alt, crs, top):
        t.done()
    return gains
