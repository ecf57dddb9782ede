"""Where the project's data live: the aircraft, the model database and the example scenarios.

In a source checkout (an editable install) they are the repository's top-level folders
``aircraft/``, ``identification/`` and ``scenarios/``; a wheel carries copies of the same
folders as package data under ``flightsim/_data/`` (``setup.py`` maps them in at build
time). :func:`data_root` returns whichever this installation has, so nothing else needs to
know how the package was installed.

A file named in a scenario is looked up, in this order (:func:`find_file`):

1. the path as given (absolute, or relative to the current folder);
2. relative to the folder of the file that names it (the scenario's folder);
3. relative to :func:`data_root` (the packaged data), so ``identification/uav.json``
   works from any folder.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

DATA_FOLDERS = ("aircraft", "identification", "scenarios")


@cache
def data_root() -> Path:
    """Folder holding ``aircraft/``, ``identification/`` and ``scenarios/``."""
    here = Path(__file__).resolve().parent
    packaged = here / "_data"
    if (packaged / "scenarios").is_dir():
        return packaged
    return here.parent  # a source checkout


def find_file(raw: str | Path, base: Path | None = None) -> Path | None:
    """The first existing file among ``raw``, ``base / raw`` and ``data_root() / raw``; None if none is."""
    try:
        p = Path(raw)
    except TypeError:
        return None
    cands = [p] if p.is_absolute() else [p, *([base / p] if base is not None else []), data_root() / p]
    for c in cands:
        try:
            if c.is_file():
                return c
        except (OSError, ValueError):  # a name too long for the file system, or with a NUL: no such file
            continue
    return None


def default_scenario() -> Path:
    """The default mission: the paper's test case 2."""
    return data_root() / "scenarios" / "paper-case-2.toml"
