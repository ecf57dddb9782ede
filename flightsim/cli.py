"""The ``flightsim`` command line."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from flightsim.errors import InputError


def _steptest(args: argparse.Namespace) -> int:
    from flightsim.flight.steptest import load_plan, run_steptest

    plan = load_plan(args.plan)
    res = run_steptest(plan, args.out)
    if args.plot:
        from flightsim.study.plots import plot_steptest

        plot_steptest(args.out, args.plot, title=f"Step test of {plan.aircraft} ({plan.source})")
    print(f"{plan.aircraft}: {res.status} at t = {res.t_end_s:.1f} s, {res.rows} rows -> {args.out}")
    return 0 if res.status == "completed" else 1


def _identify(args: argparse.Namespace) -> int:
    from pathlib import Path

    import control
    import numpy as np

    from flightsim.identification.data import records_from
    from flightsim.identification.identify import HOLDOUT, identify
    from flightsim.identification.model import save_model

    out = Path(args.out)
    if args.plan:
        from flightsim.identification.plan import identify_plan, load_identification_plan

        if args.data or args.validate:
            raise InputError("flightsim identify", "--plan", "give either --plan or data files, not both")
        plan = load_identification_plan(args.plan)
        data_dir = Path(args.data_dir) if args.data_dir else out.parent / "data" / plan.name
        print(f"flying {len(plan.tests)} step tests of {plan.aircraft} ({plan.source})")
        model, _, est, val = identify_plan(plan, data_dir, relative_to=out.parent, ts_s=args.ts_s)
    else:
        if not args.data:
            raise InputError("flightsim identify", "DATA", "give step-test CSV files, or --plan PLAN.toml")
        ts_s = args.ts_s or 2.0
        est = records_from(args.data, ts_s)
        val = records_from(args.validate or [], ts_s)
        model, _ = identify(est, val or None, name=args.name or out.stem, airframe=args.airframe or "",
                                  max_order=args.max_order, max_delay=args.max_delay, relative_to=out.parent)
    save_model(model, out)
    print(f"{model.name}: G(z) at ts = {model.ts_s:g} s, {model.n_states} states -> {out}")
    for ch in model.channels:
        settle = control.step_info(ch.tf_delayed)["SettlingTime"]
        poles = ", ".join(f"{p:.3f}" for p in np.sort_complex(ch.poles))
        print(f"  {ch.name:8s} order {ch.order} delay {ch.delay}  poles [{poles}]  dc gain {ch.dc_gain:.4f}  "
              f"settling {settle:.0f} s  fit: estimation {ch.fit_estimation_pct:.2f} %, "
              f"validation {ch.fit_validation_pct:.2f} %")
    off = model.meta["provenance"]["off_grid_setpoint_changes"]
    if off:
        print(f"  note: {off} setpoint change(s) fall between TCU samples (they act as fractional delays)")
    if args.plot:
        from flightsim.study.plots import plot_identification

        segs = [(r, 0) for r in val] if val else [(r, round(r.n * (1.0 - HOLDOUT))) for r in est]
        plot_identification(model, est, segs, args.plot)
        print(f"  figure -> {args.plot}")
    return 0


def _track(args: argparse.Namespace) -> int:
    from flightsim.estimation.motion import MotionModel
    from flightsim.estimation.noise import NoiseConfig, load_noise
    from flightsim.estimation.track import Track
    from flightsim.identification.model import load_model
    from flightsim.estimation.trackfile import read_measurements, run_track

    if args.horizon < 1:
        raise InputError("flightsim track", "--horizon", f"must be >= 1, got {args.horizon}")
    noise = load_noise(args.noise) if args.noise else NoiseConfig()
    if args.sigma_m is not None:
        if not args.sigma_m > 0:
            raise InputError("flightsim track", "--sigma-m", f"must be > 0, got {args.sigma_m}")
        noise = replace(noise, measurement_m=args.sigma_m)
    model = load_model(args.model, ts_s=args.ts_s)
    samples = read_measurements(args.meas, model.ts_s, noise.measurement_m)
    res = run_track(samples, Track(MotionModel(model, noise), "track"), args.horizon, args.out)
    print(f"{args.meas}: {res['measurements']} measurements over {res['samples']} samples of {model.ts_s:g} s, "
          f"{res['rejected']} rejected, {res['tracks']} track(s) -> {res['rows']} rows in {args.out}")
    return 0


DEFAULT_SCENARIO = "scenarios/paper-case-2.toml"


def _scenario_path(arg: str | None) -> str:
    from flightsim.resources import default_scenario

    return arg if arg else str(default_scenario())


def _run(args: argparse.Namespace) -> int:
    from flightsim.mission.scenario import load_scenario
    from flightsim.mission.runner import Mission

    sc = load_scenario(_scenario_path(args.scenario))
    print(f"{sc.name}: {len(sc.uavs)} UAVs, {len(sc.obstacles)} obstacles, cooperation "
          f"{'on' if sc.cooperation else 'off'}, up to {sc.duration_s:g} s -> {args.out}")
    summary = Mission(sc).run(args.out, progress=not args.quiet)
    if not args.no_plots:
        from flightsim.study.mission_plots import plot_run

        print("figures: " + ", ".join(str(p) for p in plot_run(args.out)))
    times = ", ".join(f"{k} {v['intercept_time_s']}" for k, v in summary["uavs"].items())
    print(f"{summary['status']}: mission time {summary['mission_time_s']} s, collisions {summary['collisions']}, "
          f"intercepts: {times}; planner p95 {summary['planner']['solve_ms_p95']} ms, "
          f"fallbacks {summary['planner']['fallbacks']}; wall {summary['wall_time_s']} s")
    return {"completed": 0, "timeout": 0, "interrupted": 130, "failed": 1}[summary["status"]]


def _plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flightsim.study.mission_plots import plot_run

    if not (Path(args.run_dir) / "summary.json").is_file():
        raise InputError(args.run_dir, None, "not a run folder (no summary.json)")
    print("figures: " + ", ".join(str(p) for p in plot_run(args.run_dir)))
    return 0


def _compare(args: argparse.Namespace) -> int:
    from flightsim.study.compare import plot_overlay, run_rows, table, write_csv

    rows = [r for d in args.run_dirs for r in run_rows(d)]
    print(table(rows))
    if args.csv:
        write_csv(rows, args.csv)
        print(f"-> {args.csv}")
    if args.plot:
        plot_overlay(args.run_dirs, args.plot)
        print(f"-> {args.plot}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flightsim.study.export import write_acmi, write_kml

    d = Path(args.run_dir)
    if not (d / "summary.json").is_file():
        raise InputError(args.run_dir, None, "not a run folder (no summary.json)")
    origin = tuple(args.origin) if args.origin else None
    out = Path(args.out) if args.out else d / ("replay.acmi" if args.format == "acmi" else "paths.kml")
    if args.format == "acmi":
        n = write_acmi(d, out, origin)
        print(f"{n} frames -> {out}")
    else:
        write_kml(d, out, origin)
        print(f"-> {out}")
    return 0


def _validate(args: argparse.Namespace) -> int:
    from flightsim.mission.scenario import load_scenario

    sc = load_scenario(args.scenario)
    print(f"{args.scenario}: ok ({sc.name}: {len(sc.uavs)} UAVs, {len(sc.targets)} target, "
          f"{len(sc.obstacles)} obstacles, {sc.duration_s:g} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flightsim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("steptest", help="fly a setpoint schedule and write one CSV row per sample")
    p.add_argument("plan", help="step-test plan (TOML)")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--plot", help="also write a figure (PNG)")
    p.set_defaults(func=_steptest)
    p = sub.add_parser("identify", help="fit the closed-loop G(z) of speed, heading and altitude from step tests",
                       description="Fit each channel's discrete transfer function (order and delay chosen by "
                       "validation fit) and write a model file. Without --validate, the last 30 %% of each "
                       "record is held out for validation.")
    p.add_argument("data", nargs="*", help="estimation step-test CSVs (flightsim steptest format)")
    p.add_argument("--validate", nargs="+", metavar="CSV", help="validation step-test CSVs")
    p.add_argument("--plan", help="identification plan (TOML): fly its step tests in JSBSim first")
    p.add_argument("--out", required=True, help="model file to write (JSON)")
    p.add_argument("--ts-s", type=float, help="TCU sample period [s] (default: the plan's, else 2.0)")
    p.add_argument("--plot", help="also write a figure of measured and simulated outputs (PNG)")
    p.add_argument("--name", help="model name (default: the plan's, else the output file's stem)")
    p.add_argument("--airframe", help="airframe the data come from (data files only)")
    p.add_argument("--max-order", type=int, default=3, choices=(1, 2, 3), help="largest order tried (data files)")
    p.add_argument("--max-delay", type=int, default=2, choices=(0, 1, 2), help="largest delay tried (data files)")
    p.add_argument("--data-dir", help="where --plan writes its CSVs (default: data/NAME/ beside --out)")
    p.set_defaults(func=_identify)
    p = sub.add_parser("track", help="estimate and predict a recorded object track with the EKF",
                       description="Run the EKF of the paper's section 2 over a measured track and write, per "
                       "sample, the estimate and the predicted positions with their standard deviations.")
    p.add_argument("meas", help="measurements CSV: t_s, x_m, y_m, z_m [, sigma_x_m, sigma_y_m, sigma_z_m]")
    p.add_argument("--model", required=True, help="the object's model file (identification/NAME.json)")
    p.add_argument("--horizon", type=int, default=10, help="prediction steps h_p (default 10)")
    p.add_argument("--out", required=True, help="predictions CSV to write")
    p.add_argument("--noise", help="noise and gating settings of the object class (TOML)")
    p.add_argument("--sigma-m", type=float, help="measurement standard deviation for rows without sigma columns")
    p.add_argument("--ts-s", type=float, default=2.0, help="TCU period for a continuous-time model (default 2)")
    p.set_defaults(func=_track)
    p = sub.add_parser("run", help="fly a mission scenario (default: the paper's case 2)",
                       description="Run a cooperative mission with JSBSim UAVs and write trajectories.csv, "
                       "events.csv, summary.json and a copy of the scenario to --out.")
    p.add_argument("scenario", nargs="?", help=f"scenario file (TOML; default {DEFAULT_SCENARIO})")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the figures (plan.png, view3d.png, time.png)")
    p.set_defaults(func=_run)
    p = sub.add_parser("plot", help="draw a run's figures: plan view, 3-D view, time plots")
    p.add_argument("run_dir", help="a folder written by flightsim run")
    p.set_defaults(func=_plot)
    p = sub.add_parser("compare", help="tabulate and overlay several runs")
    p.add_argument("run_dirs", nargs="+", help="folders written by flightsim run")
    p.add_argument("--csv", help="also write the table as CSV")
    p.add_argument("--plot", help="also write an overlay of the plan views (PNG)")
    p.set_defaults(func=_compare)
    p = sub.add_parser("export", help="export a run for 3-D replay (Tacview ACMI) or a map (KML)")
    p.add_argument("run_dir", help="a folder written by flightsim run")
    p.add_argument("--format", choices=("acmi", "kml"), default="acmi")
    p.add_argument("--out", help="file to write (default: replay.acmi or paths.kml in the run folder)")
    p.add_argument("--origin", nargs=3, type=float, metavar=("LAT_DEG", "LON_DEG", "ALT_M"),
                   help="geodetic origin of the NED frame (default: the scenario's)")
    p.set_defaults(func=_export)
    p = sub.add_parser("validate", help="check a scenario file without running it")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.set_defaults(func=_validate)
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
