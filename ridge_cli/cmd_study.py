"""`ridge study accuracy SCENE -o DIR`: what accuracy costs in time, knob by knob."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "study",
        help="accuracy study: error against wall time for each accuracy knob",
        description=(
            "`ridge study accuracy SCENE.toml -o DIR`: sweep each accuracy knob one at a time "
            "around the scene's settings (ship scenes: step = communication step of the "
            "Gauss-Seidel co-simulation, coupling = Jacobi / Jacobi with extrapolation / "
            "Gauss-Seidel / error-controlled, frac = DEM time-step fraction, sleep = sleep "
            "speed of the pieces (0 = off), reuse = contact reuse tolerance (0 = off); punch "
            "scenes: frac, sleep, reuse, speed = punch speed "
            "x2/x1/x0.5; both: shape = box / polygon rubble, the boxes as large as the "
            "polygon pieces on average (same mean plan area and volume), thickness = rubble "
            "thickness x1.5/x1.25/x1 of the scene's (fewer pieces when thicker); the "
            "reference of each knob is its last value), run every setting in parallel worker "
            "processes (one numba thread each), and measure its wall time and its errors "
            "against the finest setting of that knob (ship: surge-velocity curve RMS / "
            "arrival speed, minimum speed, its time, mean ridge force; punch: force-depth "
            "curve RMS / peak, peak, plateau). shape and thickness change the ridge: each of "
            "their settings is run on a ridge the study builds for it (as `ridge build` does, "
            "the scene's seed and creation) into DIR/ridges/<knob>=<value>.npz, once (the "
            "scene's own rubble: DIR/ridges/reference=scene.npz); a new ridge is a new random "
            "sample, so their errors include the sample-to-sample spread. Settings that are "
            "the same run (e.g. ship sleep 0 and the monolithic reference) are run once. "
            "Writes DIR/study.csv (one row per setting; build_s = the ridge's build time, "
            "apart from wall_s), DIR/<knob>.png (error against wall time, log axes, Pareto "
            "front) and DIR/runs/*.json (one per run; a rerun skips finished runs and built "
            "ridges, so an interrupted study resumes), and prints per knob the cheapest "
            "setting whose first error meets --tolerance, and the combined setting with its "
            "measured error and time."),
    )
    parser.add_argument("what", choices=("accuracy",), help="the study to run")
    parser.add_argument("scene", type=Path, metavar="SCENE.toml", help="ship or punch scene")
    parser.add_argument("--ridge", type=Path, default=None, metavar="RIDGE.npz",
                        help="built ridge of the knobs other than shape and thickness "
                             "(default: the one shipped for the scene, if any; not needed when "
                             "only shape and thickness are studied)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                        help="output folder (created; an existing study there is resumed)")
    parser.add_argument("--tolerance", type=float, default=0.01, metavar="T",
                        help="relative error the recommendation must meet (default 0.01)")
    parser.add_argument("--knobs", default=None, metavar="K1,K2",
                        help="comma-separated knobs (default: all of the scene's kind): "
                             "ship step, coupling, frac, sleep, reuse, shape, thickness; punch "
                             "frac, speed, sleep, reuse, shape, thickness")
    parser.add_argument("--max-time", type=float, default=None, metavar="T",
                        help="simulate only T s per run (ship: of the run; punch: at the base "
                             "speed)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="parallel runs (default: the machine's cores)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math
    import sys

    from tqdm import tqdm

    from ridge_cli.cmd_build import load_scene_checked
    from ridge_cli.cmd_ship import shipped_ridge
    from ridge_cli.main import CliError
    from ridge_studies.accuracy import ERRORS, RIDGE_KNOBS, plan_study, run_study

    if args.output.exists() and not args.output.is_dir():
        raise CliError(f"-o/--output: {str(args.output)!r} exists and is not a folder")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers: must be >= 1, got {args.workers}")
    if args.max_time is not None and not (math.isfinite(args.max_time) and args.max_time > 0):
        raise CliError(f"--max-time: must be > 0 s, got {args.max_time}")
    scene = load_scene_checked(args.scene, ("ship", "punch"))
    knobs = [k.strip() for k in args.knobs.split(",")] if args.knobs else None
    plan_study(scene, knobs)  # unknown knob: one line before anything runs
    ridge = args.ridge if args.ridge is not None else shipped_ridge(scene)
    ridge_knobs_only = knobs is not None and all(k in RIDGE_KNOBS for k in knobs)
    if ridge is None and not ridge_knobs_only:
        raise CliError(f"--ridge: no ridge ships for {scene.name!r}; build one with "
                       f"`ridge build {args.scene} -o RIDGE.npz`")
    bar = tqdm(total=None, desc="study runs", unit="run", disable=args.quiet, file=sys.stderr)

    building = []   # the ridges the workers are building now
    last = {"key": ""}

    def show():
        bar.set_postfix_str(f"building ridge {', '.join(building)}" if building
                            else last["key"])

    def progress(done, total, setting):
        bar.total = total
        last["key"] = setting.key
        bar.update(1)
        show()

    def activity(event, key, *values):
        if event == "runs":
            bar.total = values[0]
        elif event == "building":
            building.append(key)
        elif event == "built":
            if key in building:
                building.remove(key)
            bar.write(f"ridge {key} built in {values[0]:.1f} s", file=sys.stderr)
        show()
    try:
        result = run_study(args.scene, ridge, args.output, tolerance=args.tolerance,
                           knobs=knobs, max_time=args.max_time, workers=args.workers,
                           progress=progress, activity=None if args.quiet else activity)
    finally:
        bar.close()
    error = ERRORS[scene.kind][0]
    print(f"{result['ran']} run(s) made, {result['planned'] - result['ran']} found in "
          f"{args.output / 'runs'}")
    if result["built"]:
        print(f"{len(result['built'])} ridge(s) built in {args.output / 'ridges'}: "
              f"{', '.join(result['built'])}")
    if result["short_ridges"]:
        print(f"ridge study: warning: the ridge of {', '.join(result['short_ridges'])} ended at "
              "creation.max_time before the planes reversed (short of its target profile; "
              "column ridge_ended_by): raise creation.max_time for a like-for-like comparison",
              file=sys.stderr)
    for knob, rec in result["recommendation"].items():
        if rec is None:
            print(f"{knob}: no setting meets {error} <= {args.tolerance:g}")
        else:
            print(f"{knob}: cheapest within {error} <= {args.tolerance:g}: {rec['value']} "
                  f"({error} {rec['error']:.3g}, {rec['wall_s']:.1f} s)")
    combined = result["combined"]
    if combined is not None:
        errors = ", ".join(f"{k} {v:.3g}" for k, v in combined["errors"].items())
        print(f"combined {combined['choice']}: {errors} against {combined['reference']}; "
              f"{combined['wall_s']:.1f} s")
    print(f"wrote {args.output / 'study.csv'} and one PNG per knob")
    return 0
