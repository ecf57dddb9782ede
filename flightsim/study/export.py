"""Replay exports of a run: Tacview ACMI 2.x text, and KML (``flightsim export RUN_DIR``).

Positions go from the scenario's local NED frame to geodetic coordinates at an origin
(latitude, longitude, altitude; default: Universite Laval, Quebec City, where the paper
was written, at sea level) with pymap3d on the WGS-84 ellipsoid, not by hand.

ACMI: one object per UAV, target and obstacle (hex ids from 1), declared with its name,
type, colour and size in the first frame; then one ``#t`` frame per log sample with
``T=lon|lat|alt|roll|pitch|yaw`` (degrees, metres) per object.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d

from flightsim.errors import InputError
from flightsim.io.fields import validate_origin
from flightsim.mission.scenario import DEFAULT_ORIGIN
from flightsim.study.mission_plots import load_run

#: How an origin given on the command line is named in errors.
ORIGIN_FIELDS = ("--origin LAT_DEG", "--origin LON_DEG", "--origin ALT_M")


def check_origin(origin, source: str = "flightsim export", fields: tuple[str, str, str] = ORIGIN_FIELDS
                 ) -> tuple[float, float, float] | None:
    """``origin`` (lat [deg], lon [deg], alt [m]) validated like a scenario's ``[origin]``; None stays None.

    Uses :func:`flightsim.io.fields.validate_origin`: finite, latitude in [-90, 90], longitude in
    [-180, 180], altitude in [-500, 10000] m. An :class:`~flightsim.errors.InputError` names
    ``source`` and the field.
    """
    if origin is None:
        return None
    values = tuple(origin)
    if len(values) != 3:
        raise InputError(source, "--origin", f"expected 3 numbers (LAT_DEG LON_DEG ALT_M), got {len(values)}")
    return validate_origin(*values, source, fields)


def geodetic(x_m, y_m, z_m, origin=DEFAULT_ORIGIN):
    """NED [m] at ``origin`` (lat, lon [deg], alt [m]) to latitude, longitude [deg], altitude [m]."""
    return pymap3d.ned2geodetic(x_m, y_m, z_m, *origin)


def to_ned(lat_deg, lon_deg, alt_m, origin=DEFAULT_ORIGIN):
    return pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, *origin)


def _objects(traj: pd.DataFrame, sc) -> list[tuple[str, str, str, float]]:
    sizes = {u.id: 2.0 * float(np.max(u.safety.semi_axes_m)) for u in sc.uavs}
    sizes.update({o.id: 2.0 * float(np.max(o.shape.semi_axes_m)) for o in sc.targets + sc.obstacles})
    out = []
    for oid, g in traj.groupby("id", sort=False):
        out.append((oid, g.kind.iloc[0], f"{len(out) + 1:x}", sizes.get(oid, 1.0)))
    return out


def write_acmi(run_dir, path, origin=None) -> int:
    """Write the ACMI file at ``origin`` (default: the scenario's, checked by :func:`check_origin`); returns the
    number of frames."""
    origin = check_origin(origin)
    traj, _, summary, sc = load_run(run_dir)
    origin = origin or sc.origin
    objs = _objects(traj, sc)
    kinds = {"uav": ("Air+FixedWing", "Blue"), "target": ("Ground+Vehicle", "Red"), "obstacle": ("Misc+Shrapnel", "Grey")}
    ref = _dt.datetime(2008, 7, 6, 12, 0, 0, tzinfo=_dt.UTC)  # the paper's IFAC World Congress, a fixed epoch
    lines = ["FileType=text/acmi/tacview", "FileVersion=2.1",
             f"0,ReferenceTime={ref.strftime('%Y-%m-%dT%H:%M:%SZ')}",
             f"0,Title=flightsim {summary['scenario']} (seed {summary['seed']})",
             f"0,Comments=NED origin lat {origin[0]} lon {origin[1]} alt {origin[2]} m"]
    by_t = {t: g.set_index("id") for t, g in traj.groupby("t_s", sort=True)}
    n = 0
    for i, (t, g) in enumerate(by_t.items()):
        lines.append(f"#{t:.3f}")
        for oid, kind, hid, size in objs:
            if oid not in g.index:
                continue
            r = g.loc[oid]
            lat, lon, alt = geodetic(r.x_m, r.y_m, r.z_m, origin)
            roll = r.roll_deg if kind == "uav" and not pd.isna(r.roll_deg) else 0.0
            line = f"{hid},T={lon:.8f}|{lat:.8f}|{alt:.3f}|{roll:.2f}|0.00|{r.heading_deg:.2f}"
            if i == 0:
                typ, color = kinds[kind]
                line += f",Name={oid},Type={typ},Color={color},Width={size:g},Length={size:g},Height={size:g}"
            lines.append(line)
        n += 1
    Path(path).write_text("\n".join(lines) + "\n")
    return n


def parse_acmi(path) -> dict:
    """Read back a file written by :func:`write_acmi`: header, names, frames of ``{hex id: (lon, lat, alt)}``."""
    header, names, frames = {}, {}, []
    for line in Path(path).read_text().splitlines():
        if line.startswith("#"):
            frames.append((float(line[1:]), {}))
        elif line.startswith("0,") or "=" in line.split(",")[0]:
            key, _, val = line.partition("=") if not line.startswith("0,") else line[2:].partition("=")
            header[key] = val
        else:
            hid, rest = line.split(",", 1)
            props = dict(p.split("=", 1) for p in rest.split(","))
            lon, lat, alt = (float(v) for v in props["T"].split("|")[:3])
            frames[-1][1][hid] = (lon, lat, alt)
            if "Name" in props:
                names[hid] = props["Name"]
    return {"header": header, "names": names, "frames": frames}


def write_kml(run_dir, path, origin=None) -> None:
    """A KML document with one absolute-altitude line per object (``origin`` checked by :func:`check_origin`)."""
    origin = check_origin(origin)
    traj, _, summary, sc = load_run(run_dir)
    origin = origin or sc.origin
    colors = {"uav": "ffff0000", "target": "ff0000ff", "obstacle": "ff808080"}  # aabbggrr
    marks = []
    for oid, kind, _, _ in _objects(traj, sc):
        g = traj[traj.id == oid]
        lat, lon, alt = geodetic(g.x_m.to_numpy(), g.y_m.to_numpy(), g.z_m.to_numpy(), origin)
        coords = " ".join(f"{lo:.8f},{la:.8f},{al:.2f}" for lo, la, al in zip(lon, lat, alt))
        marks.append(f"""  <Placemark><name>{oid} ({kind})</name>
    <Style><LineStyle><color>{colors[kind]}</color><width>2</width></LineStyle></Style>
    <LineString><altitudeMode>absolute</altitudeMode><coordinates>{coords}</coordinates></LineString>
  </Placemark>""")
    Path(path).write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2">
<Document><name>flightsim {summary['scenario']}</name>
{chr(10).join(marks)}
</Document>
</kml>
""")
