"""``flightsim init DIR``: an example study in a folder the user owns.

The files a user edits are copied (scenarios, campaign files, step-test and identification
plans); the model database and the aircraft stay in the package, where a scenario's
``identification/...`` paths find them (:func:`flightsim.resources.find_file`), until the user
writes models of their own into the study.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from flightsim.errors import InputError
from flightsim.resources import data_root

#: (folder under the data root, glob) of what a study starts with.
EXAMPLES = (("scenarios", "**/*.toml"), ("scenarios", "**/README.md"), ("identification/plans", "*.toml"))


def init_study(dest: str | Path) -> list[Path]:
    """Copy the example study into ``dest`` (created; must be new or empty); returns the files, relative."""
    d = Path(dest)
    if d.exists() and (not d.is_dir() or any(d.iterdir())):
        raise InputError(str(d), None, "exists and is not an empty folder")
    root = data_root()
    files = sorted({p for folder, pattern in EXAMPLES for p in (root / folder).glob(pattern) if p.is_file()})
    try:
        for src in files:
            rel = src.relative_to(root)
            (d / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, d / rel)
    except PermissionError:
        raise InputError(str(d), None, "permission denied") from None
    return [p.relative_to(root) for p in files]
