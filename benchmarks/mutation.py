"""Mutation testing of flightsim's core packages with mutmut 3's mutation operators.

    python benchmarks/mutation.py --sample 200 --seed 1      # a seeded sample (what the issue's score is)
    python benchmarks/mutation.py --list                     # count the mutants per file, run nothing
    python benchmarks/mutation.py --only flightsim/geometry/ellipsoid.py --sample 30
    # the same sample again, the survivors only, against the working tree's new tests:
    python benchmarks/mutation.py --sample 150 --seed 1 --rev REV --overlay-tests --resume run.json --json run2.json

What is mutated: every function and method of the files in :data:`TARGETS` (estimation,
planning, geometry, mission, identification, the NED/geodetic state conversion of
``flight/vehicle.py``, and the writers of every output file: ``mission/runner.py``'s
``MissionLog``, ``study/export.py``, ``estimation/trackfile.py``, ``flight/steptest.py``'s
``row``). The mutants are mutmut 3's (``mutmut.mutation.file_mutation.create_mutations``:
numbers, strings, names, operators, comparisons, arguments removed, ``and``/``or``,
assignments, ternaries ...), with mutmut's own exclusions: module-level code, type
annotations and decorated functions are not mutated, so the numba kernels
(``@njit``, ``geometry/_kernels.py``, ``planning/_kernels.py``) are not either; their
Python callers and the exact checks of their results (``tests/test_geometry.py``,
``tests/test_planner_sqp.py``) are.

Why not mutmut's runner: mutmut 3 rewrites every function of a file into a trampoline
that dispatches on an environment variable, and runs the whole suite under its own
import hooks. With this project that (a) runs the suite (minutes) per mutant unless its
coverage map is built first, which itself takes the whole suite under coverage, and (b)
leaves numba kernels and their callers recompiling per process. Here mutmut only
generates the mutants; each one is applied alone to one file of a private copy of the
tree (``git archive HEAD`` in ``--workdir``, never the working tree that others edit), and
only the tests that exercise that file (:data:`TESTS`, a file -> tests map) are run, with
``pytest -x -q -p no:cacheprovider``, one process at a time. A mutant is *killed* when
those tests fail (or time out: ``--timeout-factor`` times their unmutated time), and
*survives* when they pass.

Sampling: ``--sample N --seed S`` draws N mutants without replacement, uniformly over
all mutants of the selected files, with ``numpy.random.default_rng(S)``; the list of
sampled mutants (file, line, the diff) is printed first, so a run says what it sampled.

Tests the unmutated tree already fails (someone's work in progress at ``--rev``) are found by a
first run of each test set and deselected for it (named in the output).

Equivalent mutants (no program behaviour can tell them from the original) are listed with
their reasons in ``benchmarks/data/mutation_equivalents.toml``, identified by file,
function, the original line and the mutated line (not by line number: the files move on).
They are left out of the sample's score. The last line printed is ``mutation score S``
with ``S = killed / (killed + survived)`` over the non-equivalent sampled mutants.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import os
import pickle
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import libcst as cst
import numpy as np
from libcst.metadata import MetadataWrapper, PositionProvider
from mutmut.mutation.file_mutation import MutationVisitor
from mutmut.mutation.mutators import mutation_operators
from mutmut.mutation.pragma_handling import get_ignored_lines

ROOT = Path(__file__).resolve().parent.parent
MUTMUT_VERSION = importlib.metadata.version("mutmut")
#: Where the mutated files are read from: the private tree once it is built.
SRC = ROOT
EQUIVALENTS = ROOT / "benchmarks" / "data" / "mutation_equivalents.toml"

#: Files mutated, and the functions of each (None: every function and method; else qualified names).
TARGETS: dict[str, tuple[str, ...] | None] = {
    "flightsim/estimation/motion.py": None,
    "flightsim/estimation/ekf.py": None,
    "flightsim/estimation/track.py": None,
    "flightsim/estimation/prediction.py": None,
    "flightsim/estimation/noise.py": None,
    "flightsim/estimation/imm.py": None,
    "flightsim/estimation/bias.py": None,
    "flightsim/estimation/consistency.py": None,
    "flightsim/estimation/trackfile.py": None,
    "flightsim/planning/tcu.py": None,
    "flightsim/planning/problem.py": None,
    "flightsim/planning/mpc.py": None,
    "flightsim/planning/sqp.py": None,
    "flightsim/planning/uav_model.py": None,
    "flightsim/geometry/ellipsoid.py": None,
    "flightsim/mission/runner.py": None,
    "flightsim/mission/objects.py": None,
    "flightsim/mission/sensing.py": None,
    "flightsim/mission/scenario.py": None,
    "flightsim/mission/truth.py": None,
    "flightsim/identification/oe.py": None,
    "flightsim/identification/model.py": None,
    "flightsim/identification/identify.py": None,
    "flightsim/identification/data.py": None,
    "flightsim/identification/plan.py": None,
    "flightsim/flight/vehicle.py": ("ned_to_geodetic", "geodetic_to_ned", "Vehicle.state"),
    "flightsim/flight/steptest.py": ("row",),
    "flightsim/study/export.py": None,
}

_EST = ["tests/test_independent_estimation.py", "tests/test_estimation.py"]
_PLAN = ["tests/test_independent_planning.py", "tests/test_independent_geometry.py", "tests/test_planning.py",
         "tests/test_planner_sqp.py", "tests/test_peers.py", "tests/test_internal_model.py"]
_MISSION = ["tests/test_independent_outputs.py", "tests/test_mission.py", "tests/test_mission_manager.py",
            "tests/test_mission_faults.py", "tests/test_broadphase.py"]
_IDENT = ["tests/test_independent_identification.py", "tests/test_identification.py"]

#: File -> the tests that exercise it (paths relative to the repository), fastest and most specific first.
#: Kept to what a mutant of the file can change: a survivor costs the whole list's time (the slow
#: fuzz tests, ``test_fuzz.py``, and the IMM's, ``test_imm.py``, only where they are the direct tests).
TESTS: dict[str, list[str]] = {
    "flightsim/estimation/motion.py": _EST,
    "flightsim/estimation/ekf.py": _EST,
    "flightsim/estimation/track.py": _EST + ["tests/test_imm.py"],
    "flightsim/estimation/prediction.py": _EST,
    "flightsim/estimation/noise.py": _EST + ["tests/test_validation.py"],
    "flightsim/estimation/imm.py": ["tests/test_independent_estimation.py", "tests/test_imm.py"],
    "flightsim/estimation/bias.py": ["tests/test_imm.py"],
    "flightsim/estimation/consistency.py": _EST + ["tests/test_imm.py"],
    "flightsim/estimation/trackfile.py": _EST + ["tests/test_validation.py", "tests/test_outputs.py"],
    "flightsim/planning/tcu.py": _PLAN,
    "flightsim/planning/problem.py": _PLAN,
    "flightsim/planning/mpc.py": _PLAN,
    "flightsim/planning/sqp.py": _PLAN,
    "flightsim/planning/uav_model.py": _PLAN,
    "flightsim/geometry/ellipsoid.py": ["tests/test_independent_geometry.py", "tests/test_geometry.py",
                                        "tests/test_planning.py", "tests/test_mission.py"],
    "flightsim/mission/runner.py": _MISSION + ["tests/test_outputs.py"],
    "flightsim/mission/objects.py": _MISSION,
    "flightsim/mission/sensing.py": _MISSION,
    "flightsim/mission/scenario.py": ["tests/test_independent_scenario.py", "tests/test_validation.py",
                                      "tests/test_mission.py", "tests/test_mission_manager.py"],
    "flightsim/mission/truth.py": _MISSION + ["tests/test_estimation.py"],
    "flightsim/identification/oe.py": _IDENT,
    "flightsim/identification/model.py": _IDENT + ["tests/test_validation.py"],
    "flightsim/identification/identify.py": _IDENT + ["tests/test_validation.py"],
    "flightsim/identification/data.py": _IDENT + ["tests/test_validation.py"],
    "flightsim/identification/plan.py": _IDENT + ["tests/test_validation.py", "tests/test_shipped_models.py"],
    "flightsim/flight/vehicle.py": ["tests/test_independent_outputs.py", "tests/test_aircraft.py"],
    "flightsim/flight/steptest.py": ["tests/test_independent_outputs.py", "tests/test_identification.py"],
    "flightsim/study/export.py": ["tests/test_independent_outputs.py", "tests/test_outputs.py",
                                  "tests/test_validation.py"],
}


@dataclass(frozen=True)
class Mutant:
    path: str
    function: str
    index: int  # within the file, in mutmut's order
    line: int
    before: str  # the original line(s), stripped
    after: str  # the mutated line(s), stripped
    splice: tuple[int, int, str]  # the file's characters [a, b) replaced by this text

    @property
    def source(self) -> str:
        """The whole mutated file."""
        code = (SRC / self.path).read_text()
        a, b, text = self.splice
        return code[:a] + text + code[b:]

    @property
    def key(self) -> tuple[str, str, str, str]:
        return (self.path, self.function, self.before, self.after)

    def label(self) -> str:
        return f"{self.path}:{self.line} [{self.function}] {self.before!r} -> {self.after!r}"


def _qualified_names(module: cst.Module) -> dict[int, str]:
    """id(FunctionDef) -> qualified name (Class.method), for the top-level functions and methods."""
    names: dict[int, str] = {}

    def visit(body, prefix: str) -> None:
        for node in body:
            if isinstance(node, cst.FunctionDef):
                names[id(node)] = prefix + node.name.value
            elif isinstance(node, cst.ClassDef):
                visit(node.body.body, prefix + node.name.value + ".")

    visit(module.body, "")
    return names


def cached_mutants_of(path: str, functions: tuple[str, ...] | None, cache: Path) -> list[Mutant]:
    """:func:`mutants_of`, remembered in ``cache`` by the file's contents (generating them takes seconds per file)."""
    code = (SRC / path).read_text()
    digest = hashlib.sha256(repr((code, functions, MUTMUT_VERSION)).encode()).hexdigest()[:20]
    f = cache / f"{path.replace('/', '_')}-{digest}.pkl"
    if f.exists():
        return pickle.loads(f.read_bytes())
    out = mutants_of(path, functions)
    cache.mkdir(parents=True, exist_ok=True)
    f.write_bytes(pickle.dumps(out))
    return out


def mutants_of(path: str, functions: tuple[str, ...] | None) -> list[Mutant]:
    """mutmut's mutants of the functions of ``path`` (as :func:`mutmut...create_mutations` makes them), each
    rendered as the whole mutated file by splicing the mutated node's code over the original's."""
    code = (SRC / path).read_text()
    wrapper = MetadataWrapper(cst.parse_module(code))
    visitor = MutationVisitor(mutation_operators, get_ignored_lines(path, code, wrapper, None), None)
    wrapper.visit(visitor)
    module = wrapper.module
    positions = wrapper.resolve(PositionProvider)
    names = _qualified_names(module)
    lines = code.splitlines(keepends=True)
    starts = np.concatenate([[0], np.cumsum([len(s) for s in lines])]).astype(int)
    out = []
    for i, m in enumerate(visitor.mutations):
        fn = m.contained_by_top_level_function
        if not isinstance(fn, cst.FunctionDef):  # module-level code, class bodies: mutmut leaves them too
            continue
        name = names.get(id(fn), fn.name.value)
        if functions is not None and name not in functions:
            continue
        pos = positions[m.original_node]
        a = starts[pos.start.line - 1] + pos.start.column
        b = starts[pos.end.line - 1] + pos.end.column
        original = module.code_for_node(m.original_node)
        if code[a:b] != original:  # a node whose position does not span its code: render the whole module
            new = module.deep_replace(m.original_node, m.mutated_node).code
            splice = (0, len(code), new)
        else:
            splice = (a, b, module.code_for_node(m.mutated_node))
            new = code[:a] + splice[2] + code[b:]
        if new == code:
            continue
        old_l, new_l = code.splitlines(), new.splitlines()
        k = 0
        while k < min(len(old_l), len(new_l)) and old_l[k] == new_l[k]:
            k += 1
        e = 0
        while e < min(len(old_l), len(new_l)) - k and old_l[-1 - e] == new_l[-1 - e]:
            e += 1
        before = " / ".join(s.strip() for s in old_l[k:len(old_l) - e])
        after = " / ".join(s.strip() for s in new_l[k:len(new_l) - e])
        out.append(Mutant(path, name, i, k + 1, before, after, splice))
    return out


def load_equivalents(path: Path = EQUIVALENTS) -> dict[tuple[str, str, str, str], str]:
    if not path.exists():
        return {}
    data = tomllib.loads(path.read_text())
    return {(e["file"], e["function"], e["before"], e["after"]): e["reason"] for e in data.get("mutant", [])}


def make_tree(workdir: Path, rev: str) -> Path:
    """A private copy of the repository at ``rev`` (the tracked files only) in ``workdir/tree``."""
    tree = workdir / "tree"
    if tree.exists():
        shutil.rmtree(tree)
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return tree


def run_tests(tree: Path, tests: list[str], timeout_s: float, deselect: tuple[str, ...] = (),
              stop_first: bool = True) -> tuple[str, float, str]:
    """``("pass" | "fail" | "timeout", seconds, output)`` of one pytest process on ``tests`` in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    present = [t for t in tests if (tree / t).exists()]
    cmd = [sys.executable, "-m", "pytest", *(["-x"] if stop_first else []), "-q", "-p", "no:cacheprovider",
           "-o", "addopts=", "-rf", *present, *(f"--deselect={d}" for d in deselect)]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s,
                           check=False)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0, ""
    dt = time.monotonic() - t0
    return ("pass" if r.returncode == 0 else "fail"), dt, r.stdout


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sample", type=int, default=0, help="number of mutants drawn at random (0: all)")
    ap.add_argument("--seed", type=int, default=1, help="seed of numpy's Generator for the sample")
    ap.add_argument("--only", nargs="*", default=None, help="restrict to these files (repository paths)")
    ap.add_argument("--rev", default="HEAD", help="the revision the mutants are applied to (git archive)")
    ap.add_argument("--workdir", default="/tmp/flightsim-mutation", help="where the private tree is built")
    ap.add_argument("--overlay-tests", action="store_true",
                    help="copy tests/test_independent_*.py and tests/test_pinned_*.py of the working tree into the "
                         "private tree (new tests against the code of --rev; with --resume, the same sample)")
    ap.add_argument("--timeout-factor", type=float, default=3.0)
    ap.add_argument("--list", action="store_true", help="count the mutants, run nothing")
    ap.add_argument("--json", default=None, help="write the per-mutant results here")
    ap.add_argument("--resume", default=None,
                    help="a --json of an earlier run of the same sample: its killed mutants stay killed (tests are only "
                         "ever added), the others are run again")
    ap.add_argument("--include-equivalent", action="store_true",
                    help="run the listed equivalent mutants too (to check that they still survive)")
    args = ap.parse_args(argv)

    global SRC
    workdir = Path(args.workdir)
    tree = make_tree(workdir, args.rev)
    SRC = tree
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.rev], check=True,
                            capture_output=True, text=True).stdout.strip()
    print(f"code at {args.rev} ({commit})")
    if args.overlay_tests:
        for pattern in ("test_independent_*.py", "test_pinned_*.py"):
            for f in sorted((ROOT / "tests").glob(pattern)):
                shutil.copy2(f, tree / "tests" / f.name)
                print(f"tests overlaid from the working tree: tests/{f.name}")
    files = args.only or list(TARGETS)
    unknown = [f for f in files if f not in TARGETS]
    if unknown:
        ap.error(f"not a mutation target: {', '.join(unknown)}")
    per_file = {f: cached_mutants_of(f, TARGETS[f], Path(args.workdir) / "mutants") for f in files}
    everything = [m for f in files for m in per_file[f]]
    equivalents = load_equivalents()
    for f in files:
        n_eq = sum(m.key in equivalents for m in per_file[f])
        print(f"{f}: {len(per_file[f])} mutants ({n_eq} listed as equivalent)")
    print(f"total: {len(everything)} mutants in {len(files)} files")
    if args.list:
        return 0

    if args.sample and args.sample < len(everything):
        rng = np.random.default_rng(args.seed)
        pick = np.sort(rng.choice(len(everything), size=args.sample, replace=False))
        sample = [everything[i] for i in pick]
        print(f"sampled {len(sample)} of {len(everything)} mutants (numpy default_rng({args.seed}), "
              "uniform without replacement)")
    else:
        sample = everything
        print(f"running all {len(sample)} mutants")
    for m in sample:
        print(f"  {m.label()}")

    earlier = {}
    if args.resume and Path(args.resume).exists():
        earlier = {r["mutant"]: r for r in json.loads(Path(args.resume).read_text())
                   if r["status"].startswith("killed")}
    baselines: dict[tuple[str, ...], float] = {}
    deselected: dict[tuple[str, ...], tuple[str, ...]] = {}
    results = []
    killed = survived = skipped = 0
    t_start = time.monotonic()
    for j, m in enumerate(sample, 1):
        if m.key in equivalents and not args.include_equivalent:
            print(f"[{j}/{len(sample)}] equivalent  {m.label()}  ({equivalents[m.key]})", flush=True)
            skipped += 1
            results.append({"mutant": m.label(), "status": "equivalent"})
            continue
        if m.label() in earlier:
            killed += 1
            results.append(earlier[m.label()])
            print(f"[{j}/{len(sample)}] killed    (earlier run)  {m.label()}", flush=True)
            continue
        tests = TESTS[m.path]
        tkey = tuple(tests)
        if tkey not in baselines:
            status, dt, out = run_tests(tree, tests, timeout_s=3600, stop_first=False)
            failing = tuple(line.split()[1] for line in out.splitlines() if line.startswith("FAILED "))
            if status != "pass":
                # Tests the unmutated tree already fails (someone's work in progress) cannot tell a
                # mutant: left out of this set, and said so.
                if not failing:
                    print(f"the unmutated tree fails {' '.join(tests)} ({status}): fix that first", file=sys.stderr)
                    return 2
                print(f"the unmutated tree fails {len(failing)} test(s), left out: {' '.join(failing)}", flush=True)
                status, dt, _ = run_tests(tree, tests, timeout_s=3600, deselect=failing)
                if status != "pass":
                    print(f"the unmutated tree still fails {' '.join(tests)}: fix that first", file=sys.stderr)
                    return 2
            baselines[tkey] = dt
            deselected[tkey] = failing
            print(f"baseline {dt:.1f} s: {' '.join(tests)}", flush=True)
        target = tree / m.path
        original = target.read_text()
        try:
            target.write_text(m.source)
            status, dt, _ = run_tests(tree, tests, timeout_s=max(60.0, args.timeout_factor * baselines[tkey]),
                                      deselect=deselected[tkey])
        finally:
            target.write_text(original)
        verdict = "survived" if status == "pass" else "killed"
        if m.key in equivalents:
            verdict = "equivalent" if status == "pass" else "killed (listed as equivalent!)"
            skipped += 1
        elif status == "pass":
            survived += 1
        else:
            killed += 1
        results.append({"mutant": m.label(), "file": m.path, "function": m.function, "line": m.line,
                        "before": m.before, "after": m.after, "status": verdict, "tests": status,
                        "seconds": round(dt, 1)})
        print(f"[{j}/{len(sample)}] {verdict:<9} {dt:6.1f} s  {m.label()}", flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    surv = [r for r in results if r["status"] == "survived"]
    print(f"\n{killed} killed, {survived} survived, {skipped} equivalent (not scored) of {len(sample)} sampled "
          f"mutants ({len(everything)} in total); {time.monotonic() - t_start:.0f} s")
    for r in surv:
        print(f"  survived: {r['mutant']}")
    scored = killed + survived
    print(f"mutation score {killed / scored if scored else float('nan'):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
