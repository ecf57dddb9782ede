"""``flightsim campaign``: run, check and report Monte Carlo campaigns and parameter sweeps.

Three verbs (argparse cannot mix a positional campaign file with a ``report`` verb cleanly)::

    flightsim campaign run CAMPAIGN.toml --out DIR [--workers N | --scheduler ADDRESS] [--resume]
                           [--timeout-s T] [--plots]
    flightsim campaign check CAMPAIGN.toml
    flightsim campaign report DIR

``cli.py`` wires it in with ``campaign_cli.register(subparsers)``; ``python -m
flightsim.study.campaign_cli ...`` runs the same commands on their own.
"""

from __future__ import annotations

import argparse
import sys

from flightsim.errors import InputError, run_command

_FMT = argparse.ArgumentDefaultsHelpFormatter


def _load(path: str):
    from flightsim.study.campaign import load_campaign

    print(f"{path}: expanding and validating every run", file=sys.stderr)
    return load_campaign(path)


def _describe(c) -> str:
    axes = "; ".join(f"{a.path} x {len(a.values)}" for a in c.axes) or "no sweep"
    return (f"{c.name}: {len(c.runs)} runs = {len(c.bases)} scenario(s) x [{axes}] x {c.replicates} replicate(s), "
            f"seeds from SeedSequence({c.seed}) per {c.seed_scope}")


def _run(args: argparse.Namespace) -> int:
    from flightsim.study.campaign import run_campaign

    if args.workers is not None and args.scheduler is not None:
        raise InputError("flightsim campaign run", "--scheduler", "give either --workers or --scheduler, not both")
    c = _load(args.campaign)
    print(_describe(c))
    where = (f"the Dask scheduler at {args.scheduler}" if args.scheduler else "this process (serial)"
             if args.workers == 0 else f"a local Dask cluster of {args.workers or 'one worker per core'}")
    print(f"running on {where} -> {args.out}")
    res = run_campaign(c, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                       timeout_s=args.timeout_s, plots=args.plots, progress=not args.quiet)
    print(f"{res.n_runs} runs: {res.completed} completed, {res.timeout} timed out (mission duration), "
          f"{res.failed} failed, {res.resumed} taken from an earlier attempt; {res.wall_time_s:.1f} s -> "
          f"{res.out_dir / 'campaign.csv'}")
    for run_id, reason in res.failures[:20]:
        print(f"  failed {run_id}: {reason}  ({res.out_dir / 'runs' / run_id})")
    if len(res.failures) > 20:
        print(f"  ... and {len(res.failures) - 20} more (campaign.csv, column reason)")
    return 1 if res.failed else 0


def _check(args: argparse.Namespace) -> int:
    c = _load(args.campaign)
    print(f"{args.campaign}: ok ({_describe(c)})")
    return 0


def _report(args: argparse.Namespace) -> int:
    from flightsim.study.campaign_report import report

    rep = report(args.dir, plot=not args.no_plot)
    print(rep.text)
    return 0


def register(subparsers) -> None:
    """Add ``campaign`` (with its verbs ``run``, ``check``, ``report``) to the ``flightsim`` subparsers."""
    p = subparsers.add_parser(
        "campaign", help="Monte Carlo runs and parameter sweeps on Dask, with statistics and figures",
        formatter_class=_FMT,
        description="Expand a campaign file (base scenarios x [[sweep]] axes x replicates) into one run per "
        "combination, fly them on Dask and tabulate them; then report statistics per sweep point. "
        "Example: flightsim campaign run scenarios/campaigns/paper-monte-carlo.toml --out out/mc "
        "&& flightsim campaign report out/mc")
    verbs = p.add_subparsers(dest="campaign_command", required=True, metavar="{run,check,report}")

    r = verbs.add_parser(
        "run", help="fly every run of a campaign", formatter_class=_FMT,
        description="Validate every expanded scenario, then fly the runs into DIR/runs/<run_id>/ and write "
        "DIR/campaign.csv (one row per run, no wall-clock figures: the same for any number of workers), "
        "DIR/campaign-wall.csv and DIR/campaign.json. A run that raises, hangs past --timeout-s or kills its "
        "process is recorded as failed with the reason; the campaign goes on. Exit status 1 if any run failed. "
        "Example: flightsim campaign run scenarios/campaigns/paper-monte-carlo.toml --out out/mc --workers 2")
    r.add_argument("campaign", help="campaign file (TOML; format in scenarios/campaigns/README.md)")
    r.add_argument("--out", required=True, help="campaign folder to write")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="worker processes of a local Dask cluster (default: one per core); 0 runs serially in "
                   "this process (debugging; no --timeout-s)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler (tcp://host:port); its workers need flightsim "
                   "installed and DIR on a shared file system")
    r.add_argument("--resume", action="store_true",
                   help="continue a campaign in DIR: skip every run whose folder holds a finished run of the same "
                   "expanded scenario (by SHA-256); the finished table is the same as an uninterrupted one")
    r.add_argument("--timeout-s", type=float, default=None, help="wall-clock limit of one run [s]")
    r.add_argument("--plots", action="store_true", help="draw every run's figures (plan, 3-D, time)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_run)

    c = verbs.add_parser(
        "check", help="expand and validate a campaign without running it", formatter_class=_FMT,
        description="Expand a campaign file and validate every run's scenario; nothing is flown. "
        "Example: flightsim campaign check scenarios/campaigns/paper-monte-carlo.toml")
    c.add_argument("campaign", help="campaign file (TOML)")
    c.set_defaults(func=_check)

    rp = verbs.add_parser(
        "report", help="statistics and figures of a finished campaign", formatter_class=_FMT,
        description="Per sweep point: runs, % completed, collisions, mission time (mean, median, 5/95 % "
        "quantiles, bootstrap 95 % CI of the mean), minimum clearance and interception time per UAV, "
        "written to DIR/report.csv and drawn in DIR/report.png; lists the failed and extreme runs with their "
        "folders (replay them with flightsim plot DIR/runs/<run_id>). "
        "Example: flightsim campaign report out/mc")
    rp.add_argument("dir", help="a folder written by flightsim campaign run")
    rp.add_argument("--no-plot", action="store_true", help="skip report.png")
    rp.set_defaults(func=_report)


def main(argv: list[str] | None = None) -> int:
    """``python -m flightsim.study.campaign_cli``: the ``flightsim campaign`` commands on their own."""
    parser = argparse.ArgumentParser(prog="flightsim", description="flightsim campaign commands")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["campaign", *(sys.argv[1:] if argv is None else argv)])
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
