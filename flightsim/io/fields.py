"""Strict reading of TOML (and JSON) tables: every key known, typed, finite and in range.

A :class:`Table` wraps one TOML table and records which keys were read, so that
:meth:`Table.done` can reject any key nobody asked for (a typo) with the file and
dotted field name in the message.
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from flightsim.errors import InputError


def read_bytes(path: str | Path) -> bytes:
    """A file's bytes; a missing, unreadable or folder path is an :class:`InputError`."""
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise InputError(str(p), None, "file not found") from None
    except IsADirectoryError:
        raise InputError(str(p), None, "is a folder, not a file") from None
    except PermissionError:
        raise InputError(str(p), None, "permission denied") from None
    except OSError as exc:
        raise InputError(str(p), None, exc.strerror or str(exc)) from None
    except ValueError as exc:  # a path the OS cannot represent (an embedded NUL byte)
        raise InputError(repr(str(p)), None, f"not a usable file name: {exc}") from None


def decode_text(raw: bytes, source: str) -> str:
    """UTF-8 bytes as text with universal newlines (what ``Path.read_text`` gives); else :class:`InputError`."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(source, None, f"not UTF-8 text (byte {exc.start})") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_text(path: str | Path) -> str:
    """A UTF-8 text file's contents; a missing, unreadable or binary file is an :class:`InputError`."""
    return decode_text(read_bytes(path), str(path))


def one_line(message: object) -> str:
    """``message`` with its line breaks and runs of blanks made single spaces (errors are one line)."""
    return " ".join(str(message).split())


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text read from ``source``, turning syntax errors into :class:`InputError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, None, f"not valid TOML: {one_line(exc)}") from None
    except RecursionError:
        raise InputError(source, None, "not valid TOML: nested too deeply") from None
    except ValueError as exc:  # tomllib lets int()'s digit limit through (an integer of > 4300 digits)
        raise InputError(source, None, f"not valid TOML: {one_line(exc)}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax and file errors into :class:`InputError`."""
    return parse_toml(read_text(path), str(path))


def load_json(path: str | Path) -> dict[str, Any]:
    """Parse a JSON file whose top level is an object, as :class:`InputError` on failure."""
    p = Path(path)
    text = read_text(p)
    try:
        data = json.loads(text)
    except RecursionError:
        raise InputError(str(p), None, "not valid JSON: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and int()'s digit limit (an integer of > 4300 digits)
        raise InputError(str(p), None, f"not valid JSON: {one_line(exc)}") from None
    if not isinstance(data, dict):
        raise InputError(str(p), None, "expected a JSON object at the top level")
    return data


def _float(value: float) -> float:
    """``float(value)``, infinite for an integer beyond the float range (TOML and JSON integers are unbounded)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: a whole table or a 4000-digit number is no error message."""
    r = repr(value)
    return r if len(r) <= limit else r[:limit - 3] + "..."


class Table:
    """One TOML table of a file, read key by key.

    Parameters
    ----------
    data : dict
        The parsed table.
    source : str
        File name used in error messages.
    prefix : str
        Dotted path of this table inside the file ("" for the top level).
    """

    def __init__(self, data: dict[str, Any], source: str, prefix: str = "") -> None:
        if not isinstance(data, dict):
            raise InputError(source, prefix or None, "expected a table")
        self.data = data
        self.source = source
        self.prefix = prefix
        self._read: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str | None, problem: str) -> InputError:
        # A quoted TOML or JSON key may hold a line break: the message stays one line.
        field = self.name(key) if key else (self.prefix or None)
        return InputError(self.source, one_line(field) if field else None, one_line(problem))

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any, required: bool) -> Any:
        self._read.add(key)
        if key not in self.data:
            if required:
                near = difflib.get_close_matches(key, [str(k) for k in self.data], n=1, cutoff=0.75)
                hint = f" ({near[0]!r} is there: a typo?)" if near else ""
                raise self.error(key, f"missing required field{hint}")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        required: bool = False,
        min: float | None = None,
        max: float | None = None,
        min_exclusive: bool = False,
    ) -> float:
        """A finite float within ``[min, max]`` (``(min, max]`` if ``min_exclusive``)."""
        value = self._get(key, default, required or default is None)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number, got {_short(value)}")
        value = _float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if min is not None and (value < min or (min_exclusive and value == min)):
            op = ">" if min_exclusive else ">="
            raise self.error(key, f"must be {op} {min:g}, got {value:g}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max:g}, got {value:g}")
        return value

    def integer(self, key: str, default: int | None = None, *, required: bool = False,
                min: int | None = None, max: int | None = None) -> int:
        value = self._get(key, default, required or default is None)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_short(value)}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {_short(value)}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {_short(value)}")
        return value

    def string(self, key: str, default: str | None = None, *, required: bool = False) -> str:
        value = self._get(key, default, required or default is None)
        if not isinstance(value, str) or not value.strip():
            raise self.error(key, f"expected a non-empty string, got {_short(value)}")
        return value

    def boolean(self, key: str, default: bool | None = None, *, required: bool = False) -> bool:
        value = self._get(key, default, required or default is None)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_short(value)}")
        return value

    def numbers(self, key: str, *, required: bool = True, min_len: int = 1) -> list[float]:
        """A non-empty list of finite numbers."""
        value = self._get(key, None, required)
        if value is None:
            return []
        if not isinstance(value, list) or len(value) < min_len:
            raise self.error(key, f"expected a list of at least {min_len} number(s), got {_short(value)}")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(_float(v)):
                raise self.error(f"{key}[{i}]", f"expected a finite number, got {_short(v)}")
            out.append(float(v))
        return out

    def strings(self, key: str, *, required: bool = True, min_len: int = 1, unique: bool = True,
                choices: list[str] | None = None, what: str = "object") -> list[str]:
        """A list of at least ``min_len`` ids (strings) of ``what``; with ``unique``, none twice; with ``choices``,
        each one of them."""
        value = self._get(key, None, required)
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error(key, f"expected a list of {what} ids, got {_short(value)}")
        if len(value) < min_len:
            size = "non-empty list" if min_len == 1 else f"list of at least {min_len}"
            raise self.error(key, f"expected a {size} of {what} ids, got {_short(value)}")
        for i, v in enumerate(value):
            if not isinstance(v, str):
                raise self.error(f"{key}[{i}]", f"expected a string, got {_short(v)}")
            if choices is not None and v not in choices:
                raise self.error(f"{key}[{i}]", f"unknown {what} {v!r} ({what}s: {', '.join(choices)})")
            if unique and v in value[:i]:
                raise self.error(f"{key}[{i}]", f"{v!r} is listed twice")
        return list(value)

    def mapping(self, key: str, *, required: bool = False) -> dict[str, Any] | None:
        """A sub-table taken as it is (free-form metadata, not checked further)."""
        value = self._get(key, None, required)
        if value is not None and not isinstance(value, dict):
            raise self.error(key, "expected a table")
        return value

    def table(self, key: str, *, required: bool = True) -> Table:
        value = self._get(key, {}, required)
        if not isinstance(value, dict):
            raise self.error(key, "expected a table")
        return Table(value, self.source, self.name(key))

    def tables(self, key: str, *, required: bool = False) -> list[Table]:
        """An array of tables (``[[key]]``)."""
        value = self._get(key, [], required)
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [Table(v, self.source, f"{self.name(key)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        """Reject keys that were never read: they are typos or unsupported."""
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            raise self.error(unknown[0], f"unknown field (known here: {', '.join(sorted(self._read))})")


#: Geodetic origin of a NED frame (a scenario's ``[origin]``, ``flightsim export --origin``): latitude and
#: longitude [deg] on their whole ranges (beyond them a position wraps over a pole or the antimeridian), and
#: the altitude above the WGS-84 ellipsoid [m] from below the lowest land (Dead Sea shore, about -430 m) to
#: 10 km (above the highest ground; higher, the NED frame's flat-earth mission area is meaningless).
ORIGIN_RANGES = {"lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0), "alt_m": (-500.0, 10000.0)}


def validate_origin(lat_deg: Any, lon_deg: Any, alt_m: Any, source: str,
                    fields: tuple[str, str, str] = ("origin.lat_deg", "origin.lon_deg", "origin.alt_m"),
                    ) -> tuple[float, float, float]:
    """A geodetic origin checked against :data:`ORIGIN_RANGES`: finite numbers within range.

    Parameters
    ----------
    lat_deg, lon_deg, alt_m
        The three values as given (numbers are checked for type too).
    source : str
        The file or command named in an error.
    fields : tuple of 3 str
        How each value is named in an error (``("--origin LAT_DEG", ...)`` on a command line).

    Returns
    -------
    (lat_deg, lon_deg, alt_m) as floats.

    Raises
    ------
    InputError
        ``SOURCE: FIELD: PROBLEM`` for a non-number, NaN, infinity or out-of-range value.
    """
    out = []
    for value, field, (lo, hi) in zip((lat_deg, lon_deg, alt_m), fields, ORIGIN_RANGES.values()):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(source, field, f"expected a number, got {_short(value)}")
        v = _float(value)
        if not math.isfinite(v):
            raise InputError(source, field, f"must be finite, got {v}")
        if not lo <= v <= hi:
            raise InputError(source, field, f"must be within [{lo:g}, {hi:g}], got {v:g}")
        out.append(v)
    return out[0], out[1], out[2]


def refuse_overwrite(out: str | Path, inputs: Any, source: str, field: str = "--out") -> None:
    """Refuse an output path that is one of the ``inputs`` (the same file by any spelling or link).

    Writing the output would destroy the input it is computed from, before it is read whole.

    Raises
    ------
    InputError
        Naming ``source`` and ``field``.
    """
    o = Path(out)
    for i in inputs:
        if i is None:
            continue
        p = Path(i)
        same = o.resolve() == p.resolve()
        if not same and o.exists() and p.exists():
            try:
                same = o.samefile(p)
            except OSError:
                same = False
        if same:
            raise InputError(source, field, f"{o} is also an input ({p}): writing it would destroy the input")
