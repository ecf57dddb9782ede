"""Reading data CSVs strictly: a missing file or column, or a bad value, names the file and column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from flightsim.errors import InputError


def read_csv(path: str | Path, required: tuple[str, ...], what: str) -> pd.DataFrame:
    """Parse ``path`` and check that it has the ``required`` columns (``what`` names the format)."""
    src = str(path)
    if not Path(path).is_file():
        raise InputError(src, None, "file not found")
    try:
        d = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(src, None, f"not a readable CSV: {exc}") from None
    for c in required:
        if c not in d.columns:
            raise InputError(src, c, f"missing column ({what} needs {', '.join(required)})")
    return d


def finite_columns(d: pd.DataFrame, columns: tuple[str, ...], source: str) -> dict[str, np.ndarray]:
    """The ``columns`` as float arrays; a non-numeric or non-finite cell is an error naming its row."""
    out = {}
    for c in columns:
        a = pd.to_numeric(d[c], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(source, c, f"non-numeric or non-finite value on data row {bad[0] + 1}")
        out[c] = a
    return out
