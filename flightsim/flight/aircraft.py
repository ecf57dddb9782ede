"""Finding, patching and vetting JSBSim aircraft definitions.

An aircraft name resolves to

* a folder of the project's ``aircraft/`` (``aircraft/NAME/NAME.xml``), loaded with
  the project's own engine and system folders and nothing from the installed
  jsbsim package; or
* an aircraft of the installed jsbsim package (``c172p``, say), loaded from a
  private copy of its XML into which the flightsim autopilot system is inserted,
  so that the package's files are never modified.

Either way the airframe's autopilot gains come from ``aircraft/NAME/autopilot.toml``.

JSBSim can abort the whole process when a model with a bad property is destroyed
(seen with jsbsim 1.3.3), so each aircraft is first loaded and flown for a moment
in a throw-away subprocess (:func:`vet`); only one that passes is used in-process.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import jsbsim

from flightsim.errors import AircraftError
from flightsim.resources import data_root

PROJECT_AIRCRAFT = data_root() / "aircraft"
AUTOPILOT_SYSTEM = "flightsim_autopilot"
SEARCH_ENV = "FLIGHTSIM_AIRCRAFT_PATH"


@dataclass(frozen=True, slots=True)
class AircraftSource:
    """Where JSBSim finds one aircraft.

    Attributes
    ----------
    name : str
        Model name (the XML file's stem).
    aircraft_path, engine_path, systems_path : Path
        The three JSBSim search folders to load it with.
    xml_path : Path
        The XML file JSBSim will read (a patched copy for jsbsim-package aircraft).
    gains_path : Path
        The airframe's ``autopilot.toml``.
    origin : str
        ``"project"`` or ``"jsbsim"``.
    """

    name: str
    aircraft_path: Path
    engine_path: Path
    systems_path: Path
    xml_path: Path
    gains_path: Path
    origin: str

    def digest(self) -> str:
        """Hash of every file that defines the aircraft, for caching the vetting."""
        h = hashlib.sha256(jsbsim.__version__.encode())
        folder = self.xml_path.parent
        for p in sorted(folder.rglob("*.xml")) + [self.gains_path, self.systems_path / f"{AUTOPILOT_SYSTEM}.xml"]:
            if p.is_file():
                h.update(str(p.relative_to(p.anchor)).encode())
                h.update(p.read_bytes())
        return h.hexdigest()


#: Properties an airframe must declare to be flown with a :class:`~flightsim.flight.weather.Mismatch`
#: (``aircraft/uav/uav.xml`` declares them in its "uav mismatch" system).
MISMATCH_PROPERTIES = ("mismatch/mass-scale", "mismatch/drag-scale", "mismatch/thrust-scale")


def missing_mismatch_property(source: AircraftSource) -> str | None:
    """The first property of :data:`MISMATCH_PROPERTIES` the aircraft does not declare; None if it declares all.

    A text check of the aircraft's XML and of the system files it names (XML comments
    ignored), so that a scenario is refused at validation, before anything runs; the
    vehicle checks JSBSim's property catalog again when it is built.
    """
    def text_of(path: Path) -> str:
        try:
            return re.sub(r"<!--.*?-->", "", path.read_text(encoding="utf-8", errors="replace"), flags=re.DOTALL)
        except OSError:
            return ""
    texts = [text_of(source.xml_path)]
    for name in re.findall(r"<system\s+file\s*=\s*[\"']([^\"']+)[\"']", texts[0]):
        stem = name if name.endswith(".xml") else f"{name}.xml"
        for folder in (source.xml_path.parent / "Systems", source.xml_path.parent, source.systems_path):
            if (folder / stem).is_file():
                texts.append(text_of(folder / stem))
                break
    both = "\n".join(texts)
    for prop in MISMATCH_PROPERTIES:
        if not re.search(rf">\s*{re.escape(prop)}\s*<", both):
            return prop
    return None


def search_dirs() -> list[Path]:
    """Project aircraft folders, those of ``$FLIGHTSIM_AIRCRAFT_PATH`` first."""
    extra = [Path(p) for p in os.environ.get(SEARCH_ENV, "").split(os.pathsep) if p]
    return extra + [PROJECT_AIRCRAFT]


def jsbsim_root() -> Path:
    return Path(jsbsim.get_default_root_dir())


def available() -> list[str]:
    """Names that :func:`resolve` accepts."""
    names = set()
    for d in search_dirs():
        if d.is_dir():
            names.update(p.name for p in d.iterdir() if (p / "autopilot.toml").is_file())
    return sorted(names)


def resolve(name: str) -> AircraftSource:
    """Resolve an aircraft name to the files JSBSim will load.

    Raises
    ------
    AircraftError
        Unknown name, missing gains file, or an XML file that is not an aircraft.
    """
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name or "") or len(name) > 200:
        shown = name if len(name or "") <= 60 else f"{name[:60]}..."
        raise AircraftError("aircraft", None, f"invalid aircraft name {shown!r}")
    for d in search_dirs():
        folder = d / name
        gains = folder / "autopilot.toml"
        xml = folder / f"{name}.xml"
        if xml.is_file():
            if not gains.is_file():
                raise AircraftError(str(folder), "autopilot.toml", "missing: every airframe needs its autopilot gains")
            _check_xml(xml)
            return AircraftSource(name, d, folder / "Engines", PROJECT_AIRCRAFT / "systems", xml, gains, "project")
        if gains.is_file():
            pkg_xml = jsbsim_root() / "aircraft" / name / f"{name}.xml"
            if not pkg_xml.is_file():
                raise AircraftError(str(folder), None, f"has autopilot gains but neither {xml.name} here "
                                    f"nor an aircraft {name!r} in the installed jsbsim package")
            return _patched_package_aircraft(name, str(pkg_xml), str(gains))
    raise AircraftError("aircraft", None, f"unknown aircraft {name!r} (available: {', '.join(available())})")


def _check_xml(xml: Path) -> None:
    """Cheap structural checks before JSBSim sees the file."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError as exc:
        raise AircraftError(str(xml), None, f"malformed XML: {exc}") from None
    if root.tag != "fdm_config":
        raise AircraftError(str(xml), None, f"root element is <{root.tag}>, expected <fdm_config>")
    for section in ("metrics", "mass_balance", "ground_reactions", "aerodynamics"):
        if root.find(section) is None:
            raise AircraftError(str(xml), section, "missing section: JSBSim needs it to fly the aircraft")
    systems = [s.get("file") for s in root.iter("system")]
    if AUTOPILOT_SYSTEM not in systems:
        raise AircraftError(str(xml), "system", f'must include <system file="{AUTOPILOT_SYSTEM}"/>')


@cache
def _patched_package_aircraft(name: str, pkg_xml: str, gains: str) -> AircraftSource:
    """Copy a jsbsim-package aircraft with the autopilot inserted before its FCS.

    The autopilot must run before the airframe's own flight control channels, so
    that the surface commands it writes are used in the same FDM step.
    """
    text = Path(pkg_xml).read_text()
    marker = re.search(r"<(system|autopilot|flight_control)\b", text)
    if marker is None:
        marker = re.search(r"<aerodynamics\b", text)
    if marker is None:
        raise AircraftError(pkg_xml, None, "no <flight_control> or <aerodynamics> section to insert the autopilot before")
    patched = text[: marker.start()] + f'<system file="{AUTOPILOT_SYSTEM}"/>\n    ' + text[marker.start():]
    tmp = Path(tempfile.mkdtemp(prefix="flightsim-aircraft-"))
    folder = tmp / name
    (folder / "Systems").mkdir(parents=True)
    xml = folder / f"{name}.xml"
    xml.write_text(patched)
    system = PROJECT_AIRCRAFT / "systems" / f"{AUTOPILOT_SYSTEM}.xml"
    (folder / "Systems" / system.name).write_bytes(system.read_bytes())
    root = jsbsim_root()
    return AircraftSource(name, tmp, root / "engine", folder / "Systems", xml, Path(gains), "jsbsim")


_VETTED: dict[str, str] = {}


def vet(source: AircraftSource, timeout_s: float = 120.0) -> None:
    """Load and briefly fly ``source`` in a subprocess; raise if that fails.

    The subprocess runs :func:`flightsim.flight.vehicle.probe`, which builds a
    :class:`~flightsim.flight.vehicle.Vehicle`, trims it and flies two seconds. A
    crash there (including an abort when JSBSim destroys a bad model) cannot take
    the caller down. Results are cached per file contents for the process.
    """
    key = source.digest()
    if key in _VETTED:
        return
    env = dict(os.environ)
    env[SEARCH_ENV] = os.pathsep.join(str(d) for d in search_dirs())
    # The probe must import this very package, installed or not (a source checkout on sys.path).
    pkg_parent = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (pkg_parent, env.get("PYTHONPATH", "")) if p)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "flightsim.flight.vehicle", source.name],
            capture_output=True, text=True, timeout=timeout_s, env=env, cwd=tempfile.gettempdir(), check=False,
        )
    except subprocess.TimeoutExpired:
        raise AircraftError(str(source.xml_path), None, f"JSBSim did not load and fly it within {timeout_s:g} s") from None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("flightsim-probe:")]
    if proc.returncode != 0 or not lines or lines[-1] != "flightsim-probe: ok":
        reason = lines[-1].removeprefix("flightsim-probe: ") if lines else ""
        if not reason:
            tail = [ln for ln in (proc.stderr or "").splitlines() if ln.strip()]
            reason = tail[-1] if tail else "no message"
            if proc.returncode < 0:
                reason = f"JSBSim aborted (signal {-proc.returncode}): {reason}"
        raise AircraftError(str(source.xml_path), None, reason)
    _VETTED[key] = source.name


@cache
def output_dir() -> Path:
    """A private folder for any output file an aircraft definition asks JSBSim for."""
    return Path(tempfile.mkdtemp(prefix="flightsim-jsbsim-out-"))
