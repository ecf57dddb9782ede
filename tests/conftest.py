import math
import os

import pytest

try:  # a test dependency (tests/test_fuzz.py); the other tests run without it
    from hypothesis import settings
except ImportError:  # pragma: no cover
    settings = None

from flightsim.flight.autopilot import Setpoints
from flightsim.flight.vehicle import Vehicle

# Fuzzing (tests/test_fuzz.py): a fixed, derandomized budget in CI; more, and random, in the nightly profile
# (python benchmarks/fuzz.py). FLIGHTSIM_FUZZ_EXAMPLES overrides the number of examples per fuzz test.
_FUZZ_EXAMPLES = int(os.environ.get("FLIGHTSIM_FUZZ_EXAMPLES", "0"))
if settings is not None:
    settings.register_profile("ci", derandomize=True, max_examples=_FUZZ_EXAMPLES or 300, deadline=None,
                              database=None, print_blob=True)
    settings.register_profile("nightly", derandomize=False, max_examples=_FUZZ_EXAMPLES or 5000, deadline=None,
                              print_blob=True)
    settings.load_profile(os.environ.get("FLIGHTSIM_HYPOTHESIS_PROFILE", "ci"))

CRUISE = {"uav": 22.0, "c172p": 50.0}


@pytest.fixture(scope="session")
def vehicles():
    """One vehicle per airframe for the session; each test resets it."""
    made = {}

    def get(name: str) -> Vehicle:
        if name not in made:
            made[name] = Vehicle(name, [0.0, 0.0, -400.0], 0.0, CRUISE[name], seed=1)
        v = made[name]
        v.reset(1)
        return v

    return get


def fly(v: Vehicle, sp: Setpoints, duration_s: float, sample_s: float = 0.1):
    """Hold ``sp`` for ``duration_s``; return the sampled states."""
    v.set_setpoints(sp)
    n = round(sample_s * v.rate_hz)
    out = []
    for _ in range(round(duration_s / sample_s)):
        v.advance(n)
        out.append(v.state())
    return out


def settle_time(t, err, tol):
    """First time after which |err| stays within tol (inf if never)."""
    last_out = None
    for ti, e in zip(t, err):
        if abs(e) > tol:
            last_out = ti
    if last_out is None:
        return t[0]
    return math.inf if last_out == t[-1] else last_out
