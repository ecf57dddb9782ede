"""The ``flightsim`` command line.

One error path: a problem with the user's input or files (the project's ``InputError``, or an
operating-system file error) prints ``flightsim: error: PATH: what is wrong`` and exits 2;
Ctrl-C exits 130; anything else is a bug and shows its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from flightsim import __version__
from flightsim.errors import InputError, run_command

DESCRIPTION = """\
Cooperative UAV target tracking and collision avoidance on JSBSim (Prevost et al. 2008).

A study, in order: fly step tests and identify each airframe's closed-loop G(z)
(steptest, identify), fly missions from scenario files (validate, run), then read the
run folders (plot, compare, export; campaign for many runs). `flightsim init DIR`
copies an example study to start from."""

EPILOG = """\
examples:
  flightsim run --out runs/paper-case-2            the default mission (paper case 2)
  flightsim init study && cd study && flightsim run scenarios/paper-case-1.toml --out r1
  flightsim SUBCOMMAND --help                      what each subcommand does"""


class _Help(argparse.RawDescriptionHelpFormatter):
    """Descriptions and examples kept as written; every real default shown (not None or off)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        h = action.help or ""
        if "%(default)" not in h and action.default not in (None, False, argparse.SUPPRESS) and action.option_strings:
            h += " (default: %(default)s)"
        return h


def _steptest(args: argparse.Namespace) -> int:
    from flightsim.flight.steptest import load_plan, run_steptest

    plan = load_plan(_data_file(args.plan))
    _check_output_file(args.out, "--out")
    res = run_steptest(plan, args.out)
    if args.plot:
        from flightsim.study.plots import plot_steptest

        plot_steptest(args.out, args.plot, title=f"Step test of {plan.aircraft} ({plan.source})")
    print(f"{plan.aircraft}: {res.status} at t = {res.t_end_s:.1f} s, {res.rows} rows -> {args.out}")
    return 0 if res.status == "completed" else 1


def _identify(args: argparse.Namespace) -> int:
    import control
    import numpy as np

    from flightsim.identification.data import records_from
    from flightsim.identification.identify import HOLDOUT, check_ts_s, identify
    from flightsim.identification.model import save_model

    if args.ts_s is not None:
        check_ts_s(args.ts_s)
    out = Path(args.out)
    _check_output_file(out, "--out")
    if args.plan:
        from flightsim.identification.plan import identify_plan, load_identification_plan

        if args.data or args.validate:
            raise InputError("flightsim identify", "--plan", "give either --plan or data files, not both")
        plan = load_identification_plan(_data_file(args.plan))
        data_dir = Path(args.data_dir) if args.data_dir else out.parent / "data" / plan.name
        print(f"flying {len(plan.tests)} step tests of {plan.aircraft} ({plan.source})")
        model, _, est, val = identify_plan(plan, data_dir, relative_to=out.parent, ts_s=args.ts_s, force=args.force)
    else:
        if not args.data:
            raise InputError("flightsim identify", "DATA", "give step-test CSV files, or --plan PLAN.toml")
        ts_s = args.ts_s if args.ts_s is not None else 2.0
        est = records_from(args.data, ts_s)
        val = records_from(args.validate or [], ts_s)
        model, _ = identify(est, val or None, name=args.name or out.stem, airframe=args.airframe or "",
                            max_order=args.max_order, max_delay=args.max_delay, relative_to=out.parent,
                            force=args.force)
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
    segs = [(r, 0) for r in val] if val else [(r, round(r.n * (1.0 - HOLDOUT))) for r in est]
    if args.reference:
        from flightsim.identification.model import load_model
        from flightsim.identification.reference import compare_models, table

        ref = load_model(_data_file(args.reference), ts_s=model.ts_s)
        print(table(compare_models(model, ref, segs), str(out), args.reference))
    if args.plot:
        from flightsim.study.plots import plot_identification

        plot_identification(model, est, segs, args.plot)
        print(f"  figure -> {args.plot}")
    return 0


def _track(args: argparse.Namespace) -> int:
    from flightsim.estimation.noise import NoiseConfig, load_noise
    from flightsim.estimation.trackfile import check_horizon, track_file
    from flightsim.identification.model import load_model

    check_horizon(args.horizon)
    noise = load_noise(args.noise) if args.noise else NoiseConfig()
    if args.sigma_m is not None:
        if not args.sigma_m > 0:
            raise InputError("flightsim track", "--sigma-m", f"must be > 0, got {args.sigma_m}")
        noise = replace(noise, measurement_m=args.sigma_m)
    _check_output_file(args.out, "--out", inputs=[args.meas, args.model, args.noise])
    model = load_model(_data_file(args.model), ts_s=args.ts_s)
    res = track_file(args.meas, args.out, model, noise, horizon=args.horizon, object_id=args.object)
    objects = res.get("objects")
    what = f"{len(objects)} object(s), " if objects else ""
    print(f"{args.meas}: {what}{res['measurements']} measurements over {res['samples']} samples of {model.ts_s:g} s, "
          f"{res['rejected']} rejected, {res['tracks']} track(s) -> {res['rows']} rows in {args.out}")
    return 0


def _data_file(arg: str | None) -> str | None:
    """A data file named on the command line: as given, else in the packaged data (a model file
    named ``identification/NAME.json`` works from any folder, as in a scenario)."""
    from flightsim.resources import find_file

    if arg is None:
        return None
    found = find_file(arg)
    return str(found) if found is not None else arg


def _check_output_file(out: str | Path, option: str, inputs=()) -> None:
    """Before any work: refuse an output file that would overwrite an input or cannot be written,
    and create its folder (as ``run --out`` does)."""
    p = Path(out)
    if p.is_dir():
        raise InputError(str(p), None, f"{option} names a folder; give a file name")
    for i in inputs:
        if i is not None and Path(i).exists() and p.exists() and p.resolve() == Path(i).resolve():
            raise InputError(str(p), None, f"{option} is also an input file: it would be overwritten")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(p), None, f"{option}: cannot create its folder {p.parent}: {exc.strerror or exc}") from None


def _run(args: argparse.Namespace) -> int:
    from flightsim.mission.runner import Mission
    from flightsim.mission.scenario import load_scenario
    from flightsim.resources import default_scenario

    sc = load_scenario(args.scenario or default_scenario())
    print(f"{sc.name}: {len(sc.uavs)} UAVs, {len(sc.targets)} target(s), {len(sc.obstacles)} obstacles, cooperation "
          f"{'on' if sc.cooperation else 'off'}, up to {sc.duration_s:g} s -> {args.out}")
    summary = Mission(sc).run(args.out, progress=not args.quiet, overwrite=args.overwrite)
    if not args.no_plots:
        from flightsim.study.mission_plots import plot_run

        print("figures: " + ", ".join(str(p) for p in plot_run(args.out)))
    if len(sc.targets) == 1:
        times = ", ".join(f"{k} {v['intercept_time_s']}" for k, v in summary["uavs"].items())
    else:
        times = ", ".join(f"{k} " + (" ".join(f"{tid}@{ts}" for tid, ts in v["interceptions"]) or "none")
                          for k, v in summary["uavs"].items())
    print(f"{summary['status']}: mission time {summary['mission_time_s']} s, collisions {summary['collisions']}, "
          f"UAV-UAV {summary['uav_collisions']}, intercepts: {times}; planner p95 {summary['planner']['solve_ms_p95']} ms, "
          f"fallbacks {summary['planner']['fallbacks']}; wall {summary['wall_time_s']} s")
    return {"completed": 0, "timeout": 0, "interrupted": 130, "failed": 1}[summary["status"]]


def _run_folder(path: str) -> Path:
    """A folder written by ``flightsim run`` (complete or not); says so when it is incomplete."""
    from flightsim.mission.runfolder import RUN_MARKERS

    d = Path(path)
    if not d.is_dir():
        raise InputError(path, None, "not a folder" if d.exists() else "folder not found")
    if not any((d / m).is_file() for m in RUN_MARKERS):
        raise InputError(path, None, "not a run folder (no summary.json or trajectories.csv)")
    note = _incomplete(d)
    if note:
        print(f"{path}: incomplete run ({note}); showing what it wrote", file=sys.stderr)
    return d


def _incomplete(d: Path) -> str | None:
    import json

    s = d / "summary.json"
    if not s.is_file():
        return "no summary.json: the run was killed before it started writing one"
    try:
        status = json.loads(s.read_text()).get("status")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        return "summary.json is unreadable"
    if status == "running":
        return "the run was killed while flying"
    if status == "interrupted":
        return "the run was interrupted"
    return None


def _plot(args: argparse.Namespace) -> int:
    from flightsim.study.mission_plots import plot_run

    d = _run_folder(args.run_dir)
    print("figures: " + ", ".join(str(p) for p in plot_run(d)))
    return 0


def _compare(args: argparse.Namespace) -> int:
    from flightsim.study.compare import plot_overlay, run_rows, table, write_csv

    dirs = [_run_folder(d) for d in args.run_dirs]
    for opt in ("csv", "plot"):
        if getattr(args, opt):
            _check_output_file(getattr(args, opt), f"--{opt}")
    rows = [r for d in dirs for r in run_rows(d)]
    print(table(rows))
    if args.csv:
        write_csv(rows, args.csv)
        print(f"-> {args.csv}")
    if args.plot:
        plot_overlay(dirs, args.plot)
        print(f"-> {args.plot}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from flightsim.study.export import write_acmi, write_kml

    d = _run_folder(args.run_dir)
    origin = tuple(args.origin) if args.origin else None
    out = Path(args.out) if args.out else d / ("replay.acmi" if args.format == "acmi" else "paths.kml")
    _check_output_file(out, "--out")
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
    print(f"{args.scenario}: ok ({sc.name}: {len(sc.uavs)} UAVs, {len(sc.targets)} target(s), "
          f"{len(sc.obstacles)} obstacles, {sc.duration_s:g} s)")
    return 0


def _init(args: argparse.Namespace) -> int:
    from flightsim.study.init import init_study

    copied = init_study(args.dir)
    print(f"{len(copied)} files -> {args.dir}")
    for p in copied:
        print(f"  {p}")
    print(f"next: cd {args.dir} && flightsim run scenarios/paper-case-1.toml --out runs/paper-case-1")
    return 0


RUN_OUTPUTS = """\
outputs in --out (units in the column names; the same scenario and seed give byte-identical CSVs):
  trajectories.csv   every object every log_dt_s: position, speed, heading; UAVs also setpoints, airspeed, roll
  events.csv         detect, lose, link_up/down, assign, intercept, loiter, collision, uav_collision,
                     planner fallbacks, failures
  predictions.csv    every TCU's estimate and prediction of every object it knows, tau = 0..h_p
  measurements.csv   every measurement, once, with the UAVs it reached
  plans.csv          every UAV's own predicted path (eq. 24) per sample and tau, its replay, and the
                     position JSBSim reached
  summary.json       status, mission time, collisions, per-UAV interceptions, clearance, bank, loiter;
                     per target who intercepted it; link statistics; plan errors; planner stats
  SCENARIO.toml      a copy of the scenario
  plan.png, view3d.png, time.png, mismatch.png   the figures (unless --no-plots)

--out must be a new or empty folder: a folder holding a previous run is refused unless
--overwrite, which first removes everything that run left (figures and exports included).
A second run into a folder being written fails at once. Ctrl-C, SIGTERM and SIGHUP stop the
run as "interrupted" with its rows, summary and figures written.

examples:
  flightsim run --out runs/paper-case-2
  flightsim run scenarios/paper-case-1.toml --out runs/paper-case-1 --overwrite"""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightsim", description=DESCRIPTION, epilog=EPILOG, formatter_class=_Help)
    parser.add_argument("--version", action="version", version=f"flightsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")

    def add(name, help_, description, examples):
        return sub.add_parser(name, help=help_, description=f"{description}\n\nexamples:\n{examples}",
                              formatter_class=_Help)

    p = add("steptest", "fly a setpoint schedule in JSBSim and log it",
            "Fly a step-test plan (TOML: aircraft, initial trim, setpoint steps) under the autopilot\n"
            "and write one CSV row per sample_s: position, speed, heading, setpoints, attitude.",
            "  flightsim steptest identification/plans/uav-steptest.toml --out runs/step.csv --plot runs/step.png")
    p.add_argument("plan", help="step-test plan (TOML)")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--plot", help="also write a figure (PNG)")
    p.set_defaults(func=_steptest)

    p = add("identify", "fit the closed-loop G(z) of speed, heading and altitude from step tests",
            "Fit each channel's discrete transfer function (order and delay chosen by validation fit)\n"
            "and write a model file. Without --validate, the last 30 % of each record is held out.",
            "  flightsim identify --plan identification/plans/uav.toml --out runs/identification/uav.json\n"
            "  flightsim identify est.csv --validate val.csv --out runs/identification/mine.json --ts-s 2")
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
    p.add_argument("--reference", metavar="MODEL.json",
                   help="also score this model (e.g. the shipped identification/NAME.json) on the same validation data")
    p.add_argument("--force", action="store_true",
                   help="write a channel whose fit is implausible (validation fit or DC gain; see "
                   "flightsim.identification.identify) instead of refusing it")
    p.set_defaults(func=_identify)

    p = add("track", "estimate and predict a recorded object track with the EKF",
            "Run the EKF of the paper's section 2 over a measured track and write, per sample, the\n"
            "estimate and the predicted positions with their standard deviations.",
            "  flightsim track runs/paper-case-2/measurements.csv --model identification/obstacle.json \\\n"
            "      --horizon 10 --out runs/track.csv")
    p.add_argument("meas", help="measurements CSV: t_s, x_m, y_m, z_m [, sigma_x_m, sigma_y_m, sigma_z_m] "
                   "[, object_id]: with object_id (a run's measurements.csv) each object is tracked apart")
    p.add_argument("--model", required=True, help="the object's model file (identification/NAME.json)")
    p.add_argument("--horizon", type=int, default=10, help="prediction steps h_p")
    p.add_argument("--object", help="track only this object_id of a multi-object file")
    p.add_argument("--out", required=True, help="predictions CSV to write")
    p.add_argument("--noise", help="noise and gating settings of the object class (TOML)")
    p.add_argument("--sigma-m", type=float, help="measurement standard deviation for rows without sigma columns")
    p.add_argument("--ts-s", type=float, default=2.0, help="TCU period for a continuous-time model [s]")
    p.set_defaults(func=_track)

    p = sub.add_parser("run", help="fly a mission scenario (default: the paper's case 2)", formatter_class=_Help,
                       description="Run a cooperative mission: JSBSim flies the UAVs, each UAV's TCU tracks\n"
                       "the objects it senses or hears of and plans its autopilot setpoints.", epilog=RUN_OUTPUTS)
    p.add_argument("scenario", nargs="?", help="scenario file (TOML; default: the packaged paper-case-2.toml)")
    p.add_argument("--out", required=True, help="run folder (new or empty, or see --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the figures (plan.png, view3d.png, time.png, mismatch.png)")
    p.set_defaults(func=_run)

    p = add("plot", "draw a run's figures: plan view, 3-D view, time plots",
            "Redraw plan.png, view3d.png and time.png of a run folder (also of an interrupted or\n"
            "killed run, from the rows it wrote).", "  flightsim plot runs/paper-case-2")
    p.add_argument("run_dir", help="a folder written by flightsim run")
    p.set_defaults(func=_plot)

    p = add("compare", "tabulate and overlay several runs",
            "One row per run and UAV (status, mission and interception times, clearance, bank, heading\n"
            "rate), optionally as CSV, and an overlay of the plan views.",
            "  flightsim compare runs/paper-case-1 runs/paper-case-2 --csv runs/compare.csv --plot runs/compare.png")
    p.add_argument("run_dirs", nargs="+", help="folders written by flightsim run")
    p.add_argument("--csv", help="also write the table as CSV")
    p.add_argument("--plot", help="also write an overlay of the plan views (PNG)")
    p.set_defaults(func=_compare)

    p = add("export", "export a run for 3-D replay (Tacview ACMI) or a map (KML)",
            "Convert a run's NED paths to WGS-84 at the scenario's [origin] (or --origin) and write a\n"
            "Tacview ACMI replay or a KML file of the paths.",
            "  flightsim export runs/paper-case-2 --format kml\n"
            "  flightsim export runs/paper-case-2 --origin 46.78 -71.27 0 --out runs/replay.acmi")
    p.add_argument("run_dir", help="a folder written by flightsim run")
    p.add_argument("--format", choices=("acmi", "kml"), default="acmi",
                   help="acmi: Tacview replay of every object; kml: the paths on a map")
    p.add_argument("--out", help="file to write (default: replay.acmi or paths.kml in the run folder)")
    p.add_argument("--origin", nargs=3, type=float, metavar=("LAT_DEG", "LON_DEG", "ALT_M"),
                   help="geodetic origin of the NED frame (default: the scenario's)")
    p.set_defaults(func=_export)

    p = add("validate", "check a scenario file without running it",
            "Load and validate a scenario (fields, ranges, models, aircraft); nothing is flown.",
            "  flightsim validate scenarios/paper-case-1.toml")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.set_defaults(func=_validate)

    p = add("init", "copy an example study into a new folder",
            "Copy the example scenarios, step-test and identification plans and campaigns into DIR, a\n"
            "folder you own, to edit and run. Model files and aircraft are found in the package.",
            "  flightsim init study && cd study && flightsim run scenarios/paper-case-1.toml --out runs/c1")
    p.add_argument("dir", help="folder to create (must not exist or be empty)")
    p.set_defaults(func=_init)
    from flightsim.study import campaign_cli  # imports dask only when a campaign runs

    campaign_cli.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
