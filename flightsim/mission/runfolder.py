"""A run folder: one mission's outputs, owned by one process, never mixed with another run's.

* The folder is locked for the whole run (``fcntl.flock`` on ``.flightsim.lock``): a second
  run into it fails at once, and the lock dies with its process, so a killed run never leaves
  a stale lock behind.
* A folder that already holds files is refused unless ``overwrite``; overwriting first removes
  everything a previous run left there (figures, exports and scenario copy included), and is
  refused for a folder that does not look like a run folder, so a mistyped ``--out`` cannot
  empty someone's home directory.
* ``summary.json`` is written when the run starts (status ``running``) and again however it
  ends, so a run killed with SIGKILL still leaves a folder the study tools can read and call
  incomplete.
* CSV files are written with ``\\n`` line ends, row by row, flushed every TCU sample.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
import shutil
from pathlib import Path
from typing import IO, Self

from flightsim.errors import InputError

LOCK_NAME = ".flightsim.lock"
#: Files whose presence marks a folder as written by ``flightsim run``.
RUN_MARKERS = ("summary.json", "trajectories.csv", "events.csv")
RUNNING = "running"


def csv_cells(*fields: str) -> str:
    """``fields`` as the CSV writer of :meth:`RunFolder.writer` puts them in a row, each followed by
    its comma (quoted where the CSV rules say), for rows formatted by hand with constant cells."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(["", *fields, ""])
    return buf.getvalue()[1:-2] + ","


class RunFolder:
    """Exclusive, clean ownership of ``out_dir`` for one run; use as a context manager.

    Parameters
    ----------
    out_dir : str or Path
        The folder; created if missing.
    overwrite : bool
        Remove a previous run's files first instead of refusing a non-empty folder.
    """

    def __init__(self, out_dir: str | Path, overwrite: bool = False) -> None:
        self.path = Path(out_dir)
        self.overwrite = overwrite
        self._lock: IO | None = None
        self._files: dict[str, IO] = {}

    def __enter__(self) -> Self:
        d = self.path
        if d.exists() and not d.is_dir():
            raise InputError(str(d), None, "exists and is not a folder")
        try:
            d.mkdir(parents=True, exist_ok=True)
            self._lock = open(d / LOCK_NAME, "a")
        except PermissionError:
            raise InputError(str(d), None, "permission denied: cannot write into this folder") from None
        except OSError as exc:
            raise InputError(str(d), None, f"cannot write into this folder: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            self._lock = None
            raise InputError(str(d), None, "another flightsim run is writing into this folder") from None
        try:
            self._clear()
        except BaseException:
            self._release()
            raise
        return self

    def _clear(self) -> None:
        entries = [p for p in self.path.iterdir() if p.name != LOCK_NAME]
        if not entries:
            return
        if not self.overwrite:
            raise InputError(str(self.path), None, f"not empty ({len(entries)} entries): choose another folder, "
                             "or give --overwrite to replace the previous run")
        if not any((self.path / m).is_file() for m in RUN_MARKERS):
            raise InputError(str(self.path), None, "not empty and not a run folder: refusing to overwrite it")
        for p in entries:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()

    def writer(self, name: str, columns: tuple[str, ...]):
        """A CSV writer on ``name`` (``\\n`` line ends) with its header written."""
        f = open(self.path / name, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed in __exit__
        self._files[name] = f
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        return w

    def text(self, name: str, columns: tuple[str, ...]) -> IO:
        """``name`` opened for rows the caller formats itself (``\\n`` line ends, see :func:`csv_cells`),
        with its header written as :meth:`writer` writes it."""
        self.writer(name, columns)
        return self._files[name]

    def flush(self) -> None:
        for f in self._files.values():
            f.flush()

    def write_text(self, name: str, text: str) -> None:
        (self.path / name).write_text(text, encoding="utf-8")

    def write_json(self, name: str, data: dict) -> None:
        # Written beside and renamed, so a reader never sees half a summary.
        tmp = self.path / f".{name}.tmp"
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, self.path / name)

    def _release(self) -> None:
        if self._lock is not None:
            # The lock file stays: unlinking it would let a run that opened the old file and one
            # that creates a new one both hold "the" lock.
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def __exit__(self, *exc) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()
        self._release()
