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


def run_command(func, args) -> int:
    """Run a command-line action with the one error path of every ``flightsim`` command.

    The project's :class:`InputError` and the operating system's file errors are the user's to
    fix: ``flightsim: error: PATH: what is wrong`` on stderr, exit 2. Ctrl-C exits 130. Anything
    else is a bug and keeps its traceback (exit 1).
    """
    import sys

    try:
        return func(args)
    except InputError as exc:
        print(f"flightsim: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = exc.filename if exc.filename is not None else "flightsim"
        print(f"flightsim: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flightsim: interrupted", file=sys.stderr)
        return 130
