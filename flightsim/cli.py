"""The ``flightsim`` command line."""

from __future__ import annotations

import argparse
import sys

from flightsim.errors import InputError


def _steptest(args: argparse.Namespace) -> int:
    from flightsim.flight.steptest import load_plan, run_steptest

    plan = load_plan(args.plan)
    res = run_steptest(plan, args.out)
    if args.plot:
        from flightsim.io.plots import plot_steptest

        plot_steptest(args.out, args.plot, title=f"Step test of {plan.aircraft} ({plan.source})")
    print(f"{plan.aircraft}: {res.status} at t = {res.t_end_s:.1f} s, {res.rows} rows -> {args.out}")
    return 0 if res.status == "completed" else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flightsim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("steptest", help="fly a setpoint schedule and write one CSV row per sample")
    p.add_argument("plan", help="step-test plan (TOML)")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--plot", help="also write a figure (PNG)")
    p.set_defaults(func=_steptest)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"flightsim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flightsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
