"""Reading data CSVs strictly: a missing file or column, or a bad value, names the file and column."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from flightsim.errors import InputError
from flightsim.io.fields import decode_text, one_line, read_bytes


def read_csv(path: str | Path, required: tuple[str, ...], what: str, raw: bytes | None = None) -> pd.DataFrame:
    """Parse ``path`` and check that it has the ``required`` columns (``what`` names the format).

    ``raw``: the file's bytes, if the caller has read them already (to hash them). File-system
    errors and non-UTF-8 text are :class:`InputError` (:func:`flightsim.io.fields.read_bytes`).
    """
    src = str(path)
    text = decode_text(read_bytes(path) if raw is None else raw, src)
    try:
        d = pd.read_csv(io.StringIO(text))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, csv.Error, ValueError, OverflowError) as exc:
        raise InputError(src, None, f"not a readable CSV: {one_line(exc)}") from None
    for c in required:
        if c not in d.columns:
            raise InputError(src, c, f"missing column ({what} needs {', '.join(required)})")
    return d


def _to_float(cell: object) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def finite_columns(d: pd.DataFrame, columns: tuple[str, ...], source: str) -> dict[str, np.ndarray]:
    """The ``columns`` as float arrays; a non-numeric or non-finite cell is an error naming its row."""
    out = {}
    for c in columns:
        col = d[c]
        if isinstance(col, pd.DataFrame):  # two columns of that name
            raise InputError(source, c, "more than one column of that name")
        try:
            a = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
        except (TypeError, ValueError, OverflowError):  # e.g. integers beyond the float range
            a = np.array([_to_float(v) for v in col], dtype=float)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(source, c, f"non-numeric or non-finite value on data row {bad[0] + 1}")
        out[c] = a
    return out
