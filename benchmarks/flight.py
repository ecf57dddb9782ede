"""Cost of the flight layer: 2 UAVs under the autopilot vs bare JSBSim stepping.

Both sides run in this process on the same machine state, so the ratio is what to
read (these machines are noisy; absolute times are not comparable across runs).

* flight: two :class:`flightsim.flight.vehicle.Vehicle` objects fly 220 s at 120 Hz,
  given new setpoints every 2 s (the TCU period of the paper), with the vehicle's ground/NaN
  checks (per step where the ground is within reach, else once per stretch:
  :meth:`~flightsim.flight.vehicle.Vehicle.advance`).
* bare: the same airframe definition *without* the autopilot system, loaded into two
  plain ``FGFDMExec`` objects at the same trim, and ``run()`` called the same number
  of times.

Prints ``flight ratio R`` (target for this layer: R <= 1.2).

The same two UAVs then fly the same schedule in weather
(:mod:`flightsim.flight.weather`): a steady wind with moderate turbulence (all inside
JSBSim), and a wind profile with gusts (the vehicle writes the wind at every step while
the profile applies or a gust blows). Prints ``weather ratio`` of each against the calm
autopilot flight.

    python benchmarks/flight.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import jsbsim

from flightsim.flight import aircraft
from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import Vehicle
from flightsim.flight.weather import Gust, Weather, turbulence

T_S = 220.0
RATE_HZ = 120.0
TCU_S = 2.0


def bare_fdms(vehicles: list[Vehicle]) -> list[jsbsim.FGFDMExec]:
    """Plain FDMs of the same airframe without the autopilot, at each vehicle's trim and FDM rate.

    The vehicles must be at their trim (just made or reset): the angle of attack and the controls
    are read from their state now, the position and speed from their initial condition."""
    src = aircraft.resolve("uav")
    tmp = Path(tempfile.mkdtemp(prefix="flightsim-bench-"))
    (tmp / "uav").mkdir()
    text = src.xml_path.read_text().replace(f'<system file="{aircraft.AUTOPILOT_SYSTEM}"/>', "")
    (tmp / "uav" / "uav.xml").write_text(text)
    out = []
    for v in vehicles:
        jsbsim.FGJSBBase().debug_lvl = 0
        f = jsbsim.FGFDMExec(None)
        f.set_debug_level(0)
        assert f.load_model_with_paths("uav", str(tmp), str(tmp / "uav" / "Engines"), str(src.systems_path))
        f.disable_output()
        f.set_dt(1.0 / v.rate_hz)  # the vehicle's own step: the same integration work per run()
        for p in ("ic/lat-geod-rad", "ic/long-gc-rad", "ic/h-sl-ft", "ic/psi-true-rad", "ic/vt-fps"):
            f[p] = v[p]
        f["ic/alpha-rad"] = v["aero/alpha-rad"]
        f["ic/beta-rad"] = v["aero/beta-rad"]
        for c in ("throttle", "elevator", "aileron", "rudder"):
            f[f"fcs/{c}-cmd-norm"] = v[f"fcs/{c}-cmd-norm"]
        f.run_ic()
        out.append(f)
    return out


def check_airborne(fdms: list[jsbsim.FGFDMExec]) -> None:
    """Refuse a bare baseline that did not fly: trimmed level, the airframe without its autopilot
    stays airborne for minutes (its spiral mode diverges slowly); one that reached the ground or a
    NaN state timed something else than a flight."""
    for f in fdms:
        agl = f["position/h-agl-ft"]
        if not (math.isfinite(agl) and agl > 100.0):
            raise SystemExit(f"bare baseline: an airframe ended at {agl:.0f} ft above ground, not in flight")


def fly_autopilot(vehicles: list[Vehicle]) -> float:
    for v in vehicles:
        v.reset(1)
    chunk = round(TCU_S * RATE_HZ)
    t0 = time.perf_counter()
    for k in range(round(T_S / TCU_S)):
        for i, v in enumerate(vehicles):
            # a slowly turning, climbing schedule like a TCU's
            v.set_setpoints(Setpoints(22.0 + 2.0 * math.sin(0.05 * k + i), 0.3 * math.sin(0.1 * k + i),
                                      -400.0 - 20.0 * math.sin(0.07 * k)))
            v.advance(chunk)
    return time.perf_counter() - t0


def fly_bare(fdms: list[jsbsim.FGFDMExec]) -> float:
    n = round(T_S * RATE_HZ)
    t0 = time.perf_counter()
    for f in fdms:
        run = f.run
        for _ in range(n):
            run()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    vehicles = [Vehicle("uav", [0.0, 200.0 * i, -400.0], 0.0, 22.0, seed=i + 1) for i in range(2)]
    flight, bare = [], []
    for _ in range(args.repeat):
        for v in vehicles:  # at their trim again: the last flight left them in its end state
            v.reset(1)
        fdms = bare_fdms(vehicles)
        bare.append(fly_bare(fdms))
        check_airborne(fdms)
        flight.append(fly_autopilot(vehicles))
    fb, bb = min(flight), min(bare)
    print(f"2 UAVs, {T_S:g} s at {RATE_HZ:g} Hz, best of {args.repeat}")
    print(f"autopilot flight  {fb * 1e3:8.1f} ms")
    print(f"bare run() calls  {bb * 1e3:8.1f} ms")
    print(f"flight ratio {fb / bb:.3f}")
    weathers = {
        "wind + moderate turbulence": Weather(wind_speed_mps=5.0, wind_from_deg=270.0,
                                              turbulence=turbulence("milspec", "moderate")),
        "wind profile + gusts": Weather(wind_profile=((-600.0, 8.0, 280.0), (-200.0, 3.0, 260.0)),
                                        gusts=tuple(Gust(50.0 * k, 150.0, 4.0, 90.0 * k) for k in range(4))),
    }
    for label, w in weathers.items():
        wv = [Vehicle("uav", [0.0, 200.0 * i, -400.0], 0.0, 22.0, seed=i + 1, weather=w, turbulence_seed=i + 1)
              for i in range(2)]
        best = min(fly_autopilot(wv) for _ in range(args.repeat))
        print(f"{label:28s} {best * 1e3:8.1f} ms  weather ratio {best / fb:.3f}")


if __name__ == "__main__":
    main()
