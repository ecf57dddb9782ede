"""Nightly fuzzing: every loader of tests/test_fuzz.py with many more, random examples than CI.

CI runs the ``ci`` Hypothesis profile (derandomized, 300 examples per fuzz test: 3,300 generated
inputs, about 45 s on a shared 2-core machine). This runs the ``nightly`` profile: new random
documents each time (5,000 per test by default, roughly 15 minutes); a failure prints the
falsifying document and a ``@reproduce_failure`` blob to replay it.

    python benchmarks/fuzz.py [--examples N] [-k EXPR]

The same as ``FLIGHTSIM_HYPOTHESIS_PROFILE=nightly FLIGHTSIM_FUZZ_EXAMPLES=N pytest tests/test_fuzz.py``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=5000, help="examples per fuzz test (default 5000)")
    ap.add_argument("-k", default=None, help="only the fuzz tests matching this pytest expression")
    args = ap.parse_args()
    if args.examples < 1:
        ap.error("--examples must be >= 1")
    env = dict(os.environ, FLIGHTSIM_HYPOTHESIS_PROFILE="nightly", FLIGHTSIM_FUZZ_EXAMPLES=str(args.examples))
    cmd = [sys.executable, "-m", "pytest", str(ROOT / "tests" / "test_fuzz.py"), "-q", "-p", "no:cacheprovider",
           "--hypothesis-show-statistics"]
    if args.k:
        cmd += ["-k", args.k]
    return subprocess.call(cmd, cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main())
