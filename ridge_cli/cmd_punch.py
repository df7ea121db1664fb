"""`ridge punch`: punch test through a ridge (source study §4.2, eq. 45) -> CSV (+ plot)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ridge_cli.cmd_build import (add_checkpoint_arguments, add_common_arguments,
                                 add_run_knob_arguments, add_short_argument, check_common,
                                 checkpoint_options, load_scene_checked)

#: the engine settings (dem_core.config.scene.ENGINE_SETTINGS) by the option that sets them
ENGINE_OPTIONS = {"frac": "--frac", "sleep_speed": "--sleep-speed",
                  "contact_reuse": "--contact-reuse"}


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "punch",
        help="punch test through a ridge, minus the open-water run (eq. 45) -> CSV",
        description=(
            "Punch test (source study §4.2): the scene's cylinder (a facet_count-gon prism of "
            "the cylinder's cross-section area, Table 7 mass) is lowered at punch.speed from "
            "punch.start_height above the level ice until its base is "
            "punch.stop_depth_below_keel below the keel; the same descent in open water is "
            "subtracted (eq. 45). Without --ridge the ridge is built first (as `ridge build`). "
            "CSV columns: time (s), depth (m, punch base below the waterline, positive down), "
            "force (N, load of the punch on its rod, positive downward: weight - buoyancy - "
            "ridge contact - drag), force_open_water (N, same in open water), force_net = "
            "force - force_open_water (N, negative while the ridge resists), resistance = "
            "-force_net (N), force_contact (N, upward contact force of the rubble), buoyancy "
            "(N). Each row is the mean over output.csv_every steps. Writes only the files "
            "named by -o, --plot, --vtk and --checkpoint; nothing when an input is invalid; "
            "the CSV, plot and VTK frames are moved into place together at the end (none of "
            "them after a failure; the checkpoint stays so a rerun continues). "
            "--seed applies to the ridge built here and is refused together with --ridge. A ridge "
            "file built for a scene whose [ridge] (or water density, gravity) differs from "
            "this scene's, or whose pieces lie nowhere near the punch axis (also a ridge built "
            "here: punch.position_x/y outside it), is refused unless --force. Ctrl-C stops "
            "at the next output row, saves the checkpoint if one was asked for and exits with "
            "status 130."),
    )
    parser.add_argument("scene", type=Path, metavar="SCENE.toml", help="punch scene file")
    parser.add_argument("--ridge", type=Path, default=None, metavar="RIDGE.npz",
                        help="ridge file from `ridge build` (default: build the ridge first)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.csv",
                        help="CSV file to write")
    parser.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                        help="also write a plot of force and ridge resistance against depth "
                             "(.png/.pdf/.svg)")
    add_checkpoint_arguments(parser, "the punch run",
                             " (the ridge build is not checkpointed here: build it with `ridge "
                             "build --checkpoint` and pass --ridge)")
    add_common_arguments(parser)
    add_short_argument(parser)
    parser.add_argument("--force", action="store_true",
                        help="punch a --ridge file even if it was built for another ridge "
                             "(other [ridge] values) or lies away from the punch axis")
    add_run_knob_arguments(parser, "; the punch run only: a ridge built here keeps the scene's")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from dem_core.punch import run_punch, write_punch_csv
    from dem_core.config.scene import with_engine_settings
    from dem_core.io.ridgefile import load_ridge
    from ridge_cli.cmd_build import build, summary, vtk_interval
    from ridge_cli.main import CliError
    from ridge_cli.outputs import Outputs
    from ridge_cli.progress import SimulationProgress
    from ridge_plots.punch import plot_punch

    check_common(args)
    if args.output.suffix.lower() != ".csv":
        raise CliError(f"-o/--output: the punch output is a .csv file, got {str(args.output)!r}")
    if args.plot is not None and args.plot.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise CliError(f"--plot: figure file must end in .png, .pdf or .svg, got "
                       f"{str(args.plot)!r}")
    settings = engine_settings(args)
    checkpoint, interval, resuming = checkpoint_options(args)
    scene = load_scene_checked(args.scene, ("punch",))
    if args.ridge is not None:
        ridge = load_ridge(args.ridge)          # RidgeFileError (ValueError) -> exit 2
        if args.seed is not None:
            raise CliError("--seed: only applies when the ridge is built here (no --ridge); "
                           f"{args.ridge} was built with seed {ridge.metadata.get('seed')}")
        if not args.force:
            from dem_core.io.ridgefile import check_ridge_for_scene
            check_ridge_for_scene(scene, ridge, args.ridge)   # RidgeMismatchError -> exit 2
    with Outputs() as out:
        csv_tmp = out.file(args.output, "-o/--output")
        plot_tmp = out.file(args.plot, "--plot") if args.plot is not None else None
        vtk_tmp = out.folder(args.vtk, "--vtk") if args.vtk is not None else None
        if checkpoint is not None:
            out.reserve(checkpoint, "--checkpoint")
        if args.ridge is None:
            from ridge_cli.cmd_build import check_short
            built = build(scene, args, label="build", vtk_dir=vtk_tmp)
            if not args.quiet:
                print(summary(built.stats), file=sys.stderr)
            check_short(built.stats, args, what="punch output")
            from dem_core.io.ridgefile import RidgeData, check_ridge_for_scene
            ridge = RidgeData(arrays=built.arrays, metadata=built.metadata)
            if not args.force:          # the punch axis must meet the rubble
                check_ridge_for_scene(scene, ridge, "the ridge built here")
        # the engine settings, after the ridge checks and any build here
        scene = with_engine_settings(scene, **settings)
        from dem_core.punch import punch_schedule
        schedule = punch_schedule(scene, ridge)
        every = vtk_interval(args, scene)
        series = None
        if every:
            from dem_core.io.vtk import VtkSeries
            series = VtkSeries(vtk_tmp, f"{scene.name}_punch")
        if resuming and not args.quiet:
            print(f"continuing from checkpoint {checkpoint}", file=sys.stderr)
        from dem_core.engine.limits import deferred_interrupt
        with deferred_interrupt(), \
                SimulationProgress(schedule.end_time, quiet=args.quiet, desc="punch") as bar:
            result = run_punch(scene, ridge, progress=bar, vtk_series=series, vtk_every=every,
                               checkpoint=checkpoint, checkpoint_interval=interval,
                               allow_large=args.allow_large)
        comment = (f"ridge punch {scene.name}: force = load on the rod, positive down (N); "
                   f"force_net = force - force_open_water (eq. 45); depth of the base below the "
                   f"waterline (m); keel depth {schedule.keel_depth:.4g} m")
        write_punch_csv(csv_tmp, result.with_comment(comment))
        if plot_tmp is not None:
            plot_punch(plot_tmp, result, title=scene.name, keel_depth=schedule.keel_depth)
        out.commit()
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    if not args.quiet:
        c = result.columns
        peak = float(c["resistance"].max()) if c["resistance"].size else 0.0
        print(f"{result.info['n_particles']} pieces, {result.info['steps']} steps, "
              f"{result.info['wall_time']:.1f} s wall; peak ridge resistance {peak:.4g} N")
        print(f"wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def engine_settings(args) -> dict:
    """The engine settings of --frac / --sleep-speed / --contact-reuse ({ridge field: value},
    those given), checked by the scene's field specs
    (:func:`dem_core.config.scene.check_engine_settings`, before any scene is read); CliError (exit 2)
    naming the option, with the field spec's problem and range."""
    from dem_core.config.scene import SceneError, check_engine_settings
    from ridge_cli.main import CliError
    settings = {}
    for name, option in ENGINE_OPTIONS.items():
        try:
            settings.update(check_engine_settings(**{name: getattr(args, name)}))
        except SceneError as exc:   # the [ridge] field's problem and range, named as typed
            raise CliError(f"{option}: {exc.detail}") from None
    return settings
