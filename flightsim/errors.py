"""Errors that name the file and field a user has to fix."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a scenario, plan, model or aircraft file, or an argument.

    The message is one line, ``SOURCE: FIELD: PROBLEM``, so the command line can print
    it as is and exit non-zero before anything runs.
    """

    def __init__(self, source: str, field: str | None, problem: str) -> None:
        self.source = str(source)
        self.field = field
        self.problem = problem
        where = f"{self.source}: {field}" if field else self.source
        super().__init__(f"{where}: {problem}")


class AircraftError(InputError):
    """An aircraft that cannot be found, loaded or flown by JSBSim."""
