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


def read_text(path: str | Path) -> str:
    """A UTF-8 text file's contents; a missing, unreadable or binary file is an :class:`InputError`."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(str(p), None, "file not found") from None
    except IsADirectoryError:
        raise InputError(str(p), None, "is a folder, not a file") from None
    except PermissionError:
        raise InputError(str(p), None, "permission denied") from None
    except UnicodeDecodeError as exc:
        raise InputError(str(p), None, f"not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(str(p), None, exc.strerror or str(exc)) from None


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text read from ``source``, turning syntax errors into :class:`InputError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, None, f"not valid TOML: {exc}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax and file errors into :class:`InputError`."""
    return parse_toml(read_text(path), str(path))


def load_json(path: str | Path) -> dict[str, Any]:
    """Parse a JSON file whose top level is an object, as :class:`InputError` on failure."""
    p = Path(path)
    text = read_text(p)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(str(p), None, f"not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(str(p), None, "expected a JSON object at the top level")
    return data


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
        return InputError(self.source, self.name(key) if key else (self.prefix or None), problem)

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
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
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
            raise self.error(key, f"expected an integer, got {value!r}")
        if min is not None and value < min:
            raise self.error(key, f"must be >= {min}, got {value}")
        if max is not None and value > max:
            raise self.error(key, f"must be <= {max}, got {value}")
        return value

    def string(self, key: str, default: str | None = None, *, required: bool = False) -> str:
        value = self._get(key, default, required or default is None)
        if not isinstance(value, str) or not value.strip():
            raise self.error(key, f"expected a non-empty string, got {value!r}")
        return value

    def boolean(self, key: str, default: bool | None = None, *, required: bool = False) -> bool:
        value = self._get(key, default, required or default is None)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def numbers(self, key: str, *, required: bool = True, min_len: int = 1) -> list[float]:
        """A non-empty list of finite numbers."""
        value = self._get(key, None, required)
        if value is None:
            return []
        if not isinstance(value, list) or len(value) < min_len:
            raise self.error(key, f"expected a list of at least {min_len} number(s), got {value!r}")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise self.error(f"{key}[{i}]", f"expected a finite number, got {v!r}")
            out.append(float(v))
        return out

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
