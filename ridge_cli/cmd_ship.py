"""`ridge ship`: the ship through a built ridge, monolithic, co-simulated (fmpy) or in libcosim."""
from __future__ import annotations

from ridge_scenes import SCENE_DIR

import argparse
from pathlib import Path

from ridge_cli.cmd_build import add_checkpoint_arguments, add_run_knob_arguments
from ridge_cli.progress import add_quiet_argument


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "ship",
        help="ship through a ridge: monolithic reference, fmpy co-simulation or OSP/libcosim -> CSV",
        description=(
            "The scene's ship (rigid body, hydrostatic table, level-ice resistance, propeller "
            "at its self-propulsion rate) rams the built ridge, whose DEM force acts on the "
            "hull's convex subparts. --mode monolithic: all components in one process, the "
            "ship's equations advanced at every DEM step (the reference); cosim: the FMUs "
            "(`ridge fmus` + the ridge FMU) under the fmpy master with communication step "
            "--step, Gauss-Seidel (ship first) or Jacobi (--coupling), optional input "
            "extrapolation, or an error-controlled step (--tolerance); osp: the same FMUs in "
            "libcosim from a written OspSystemStructure.xml, fixed step, Jacobi. The run ends "
            "at ship.max_time or when the stern is ship.end_clearance past the ridge. CSV "
            "columns (SI): time, x, z, pitch, vx, vz (CG), ridge_fx, ridge_fz, ridge_my "
            "(ridge wrench on the ship, mean over the step), level_ice_fx, thrust, "
            "propeller_fx, open_water_fx, hydrostatics_fz, touching_pairs, dem_steps, "
            "max_overlap_fraction, dem_kinetic_energy. To look at the run (monolithic, "
            "cosim): --vtk DIR writes the rubble and the moving hull as a ParaView series, "
            "--views DIR bottom and side views at --view-times, at the minimum ship speed and "
            "at the end, --animation an animated bottom view. Writes only -o, --plot, --ssp, "
            "--vtk, --views, --animation and --checkpoint, atomically, all together; the "
            "output paths are checked before the run starts. A ridge file built for another ridge, or away "
            "from the ship's path, is refused unless --force. Ctrl-C stops at the next output "
            "row (monolithic; the checkpoint saved if one was asked for) or communication step "
            "(cosim, osp; nothing written) and exits with status 130."),
    )
    parser.add_argument("scene", type=Path, metavar="SCENE.toml", help="ship scene file")
    parser.add_argument("--ridge", type=Path, default=None, metavar="RIDGE.npz",
                        help="ridge file from `ridge build` (default: the ridge shipped for the "
                             "scene, scenes/ridges/<scene name>.npz, if there is one)")
    parser.add_argument("--force", action="store_true",
                        help="use a --ridge file even if it was built for another ridge (other "
                             "[ridge] values) or lies away from the ship's path")
    parser.add_argument("--mode", choices=("monolithic", "cosim", "osp"), default="monolithic",
                        help="monolithic (default), cosim (fmpy master) or osp (libcosim)")
    parser.add_argument("--step", type=float, default=None, metavar="H",
                        help="communication step in s (cosim, osp; default 0.01; with "
                             "--tolerance the first step)")
    parser.add_argument("--coupling", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                        help="cosim coupling (default gauss-seidel; osp is always jacobi)")
    parser.add_argument("--extrapolation", action="store_true",
                        help="cosim with jacobi: extrapolate each input linearly to the step end")
    parser.add_argument("--tolerance", type=float, default=None, metavar="TOL",
                        help="cosim: error-controlled step; local coupling error of the surge "
                             "velocity per unit time, relative to the arrival speed (e.g. 0.01)")
    parser.add_argument("--max-time", type=float, default=None, metavar="T",
                        help="stop after T s simulated (default ship.max_time)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.csv",
                        help="CSV file to write")
    parser.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                        help="also write a plot of surge velocity and ridge force against time")
    parser.add_argument("--fmu-dir", type=Path, default=None, metavar="DIR",
                        help="ridge_cosim/osp: build the FMUs into DIR and keep them (default: a "
                             "temporary folder)")
    add_run_knob_arguments(parser)
    parser.add_argument("--ssp", type=Path, default=None, metavar="OUT.ssp",
                        help="ridge_cosim/osp: also write the co-simulated system as an SSP 1.0 "
                             "archive (SystemStructure.ssd with the FMUs, their parameters "
                             "and connections) for SSP hosts such as ecos or OMSimulator")
    parser.add_argument("--ssp-master", choices=("jacobi", "gauss-seidel"), default=None,
                        help="with --ssp: the master the SSP is written for, its FMUs' settings "
                             "and annotation (default jacobi: ecos and OMSimulator step all "
                             "FMUs at once; gauss-seidel: the ship first, as this command's "
                             "default coupling); when it differs from --coupling the SSP "
                             "holds FMUs built for it, not the run's")
    look = parser.add_argument_group(
        "looking at the run (--mode monolithic or cosim; cosim reads the ridge FMU's state)")
    look.add_argument("--vtk", type=Path, default=None, metavar="DIR",
                      help="write the rubble (.vtp) and the hull's surface at its pose (.vtp) "
                           "as a ParaView series (<scene>_ship.pvd) to DIR")
    look.add_argument("--vtk-every", type=int, default=None, metavar="N",
                      help="steps between frames of --vtk and --animation: DEM steps "
                           "(monolithic; default the scene's output.vtk_every, or 2000 if "
                           "that is 0) or communication steps (cosim; default: as many as "
                           "make the same time); the first and the last step are frames too")
    look.add_argument("--views", type=Path, default=None, metavar="DIR",
                      help="draw side and bottom views (PNG, and views.json) into DIR: at "
                           "--view-times, at the minimum ship speed (min_speed.png) and at "
                           "the end (end.png)")
    look.add_argument("--view-times", default=None, metavar="T1,T2,...",
                      help="times in s for --views (t_<time>.png: the first output row at or "
                           "after each)")
    look.add_argument("--view-color", choices=("depth", "speed"), default=None,
                      help="colour the rubble in --views and --animation by the depth of "
                           "each piece below the waterline (default) or by its speed")
    look.add_argument("--animation", type=Path, default=None, metavar="OUT.gif|OUT.mp4",
                      help="an animation of the bottom view at the --vtk-every frames (.gif "
                           "needs imageio, .mp4 also imageio-ffmpeg)")
    look.add_argument("--animation-fps", type=float, default=None, metavar="F",
                      help="frames per second of --animation (default 5)")
    push = parser.add_argument_group("where the ridge pushes (issue 31 part 3)")
    push.add_argument("--loads", action="store_true",
                      help="add per hull part and per hull region (stern, midbody, shoulders, "
                           "bow at the scene's ship.region_bounds, each _bottom and _side) the "
                           "columns ridge_fx_<name>, ridge_fz_<name> (N, on the ship, mean "
                           "over the step) and covered_area_<name> (m^2, the contact law's "
                           "overlap area of the touching pieces) to the CSV, after the totals "
                           "(monolithic; cosim and osp: from the ridge FMU's loads_file)")
    push.add_argument("--maps", type=Path, default=None, metavar="DIR",
                      help="(implies --loads) write maps of the time-averaged contact pressure "
                           "and of the fraction of time each hull patch is covered, sampled "
                           "every 0.01 s of simulated time: <scene>_hull_maps.vtp (VTK cell "
                           "data mean_pressure Pa, covered_fraction, mean_normal_force N; body "
                           "frame) and <scene>_hull_maps.png (bottom and side) into DIR "
                           "(monolithic; cosim and osp: sampled inside the ridge FMU and read "
                           "from its maps_file)")
    add_checkpoint_arguments(parser, "the monolithic run", " (--mode monolithic only)")
    parser.add_argument("--allow-large", action="store_true",
                        help="lift the limit on time steps (1e8 DEM steps: ship.max_time / "
                             "the DEM step; 1e8 communication steps: ship.max_time / --step) "
                             "that otherwise refuses a run that cannot finish, before it "
                             "starts")
    add_quiet_argument(parser)
    parser.set_defaults(func=run)


def shipped_ridge(scene) -> Path | None:
    """The ridge file shipped with the package for a shipped scene, if any."""
    path = SCENE_DIR / "ridges" / f"{scene.name}.npz"
    return path if path.is_file() else None


def check_output(path: Path, suffixes, flag: str) -> None:
    """Refuse an output path that cannot be written, before any work is done."""
    import os

    from ridge_cli.main import CliError
    if path.suffix.lower() not in suffixes:
        raise CliError(f"{flag}: expected a file ending in {' or '.join(suffixes)}, got "
                       f"{str(path)!r}")
    if path.is_dir():
        raise CliError(f"{flag}: {str(path)!r} is a folder")
    if (path.exists() or path.is_symlink()) and not path.is_file():
        # a named pipe, a socket, a device, a symbolic-link loop: not written over
        from dem_core.engine.errors import not_a_file
        what = not_a_file(path)
        if not what.startswith("a symbolic link to "):
            raise CliError(f"{flag}: {str(path)!r} is {what}; give a file name")
    parent = path.parent if str(path.parent) else Path(".")
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise CliError(f"{flag}: {str(path)!r} lies under {str(probe)!r}, which is a file")
    if not os.access(probe, os.W_OK):
        raise CliError(f"{flag}: cannot write into {str(probe)!r}")


def view_options(args, scene, end):
    """The --vtk/--views/--animation options as a ViewOptions (None when none is given), with
    every misuse refused in one line naming the option (CliError) before the run."""
    from ridge_cosim.ship_views import DEFAULT_FPS, ViewOptions, parse_view_times
    from ridge_cli.main import CliError
    wanted = [flag for flag, value in (("--vtk", args.vtk), ("--views", args.views),
                                       ("--animation", args.animation)) if value is not None]
    needs = [("--vtk-every", args.vtk_every, args.vtk is not None or args.animation is not None,
              "--vtk DIR or --animation OUT"),
             ("--view-times", args.view_times, args.views is not None, "--views DIR"),
             ("--view-color", args.view_color,
              args.views is not None or args.animation is not None,
              "--views DIR or --animation OUT"),
             ("--animation-fps", args.animation_fps, args.animation is not None,
              "--animation OUT")]
    for flag, value, ok, what in needs:
        if value is not None and not ok:
            raise CliError(f"{flag}: needs {what}")
    if not wanted:
        return None
    if args.mode == "osp":
        raise CliError(f"{wanted[0]}: not with --mode osp (libcosim gives no access to the "
                       f"ridge FMU's state); use --mode cosim or monolithic")
    if "ridge_contact" not in scene.effects:
        raise CliError(f"{wanted[0]}: scene {scene.name!r} lists no ridge_contact, so there is "
                       f"no rubble to show")
    if args.animation is not None:
        check_output(args.animation, (".gif", ".mp4"), "--animation")
    try:
        options = ViewOptions(
            every=args.vtk_every, view_times=parse_view_times(args.view_times)
            if args.view_times is not None else (), color=args.view_color or "depth",
            fps=DEFAULT_FPS if args.animation_fps is None else args.animation_fps,
            vtk_dir=args.vtk, views_dir=args.views, animation=args.animation)
        options.check(end)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return options


def run(args: argparse.Namespace) -> int:
    from ridge_cosim.ship_run import run_ship
    from dem_core.io.ridgefile import load_ridge
    from ridge_cli.cmd_build import load_scene_checked
    from ridge_cli.main import CliError
    from ridge_cli.progress import SimulationProgress

    checkpoint, interval, resuming, settings = _check_options(args)
    scene = load_scene_checked(args.scene, ("ship",))
    if (args.loads or args.maps is not None) and "ridge_contact" not in scene.effects:
        raise CliError(f"{'--maps' if args.maps is not None else '--loads'}: scene "
                       f"{scene.name!r} lists no ridge_contact, so nothing pushes on the hull")
    ridge = args.ridge if args.ridge is not None else shipped_ridge(scene)
    if ridge is None and "ridge_contact" in scene.effects:
        raise CliError(f"--ridge: the scene lists ridge_contact and no ridge ships for "
                       f"{scene.name!r}; build one with `ridge build {args.scene} -o RIDGE.npz`")
    if ridge is not None:
        ridge_data = load_ridge(ridge)  # refuses a damaged file before the run
        if not args.force:
            from dem_core.io.ridgefile import check_ridge_for_scene
            check_ridge_for_scene(scene, ridge_data, ridge)   # another scene's ridge: exit 2
    end = scene.ship.max_time if args.max_time is None else min(args.max_time,
                                                                 scene.ship.max_time)
    views = view_options(args, scene, end)
    from dem_core.config.scene import with_engine_settings
    # the scene every backend runs: its engine settings as --frac / --sleep-speed /
    # --contact-reuse give them (after the ridge checks: the ridge is the scene's)
    scene = with_engine_settings(scene, **settings)
    coupling = "jacobi" if args.mode == "osp" else args.coupling
    import tempfile

    from ridge_cli.outputs import Outputs
    with tempfile.TemporaryDirectory(prefix="ridge_ship_fmus_") as fmu_work, Outputs() as out:
        # every output staged before the run (the VTK frames are written as it goes), moved
        # into place together once all are written
        staged = {"csv": out.file(args.output, "-o/--output"),
                  "plot": out.file(args.plot, "--plot") if args.plot is not None else None,
                  "ssp": out.file(args.ssp, "--ssp") if args.ssp is not None else None}
        if views is not None:
            if args.vtk is not None:
                views.vtk_dir = out.folder(args.vtk, "--vtk")
            if args.views is not None:
                views.views_dir = out.folder(args.views, "--views")
            if args.animation is not None:
                views.animation = out.file(args.animation, "--animation")
        maps_dir = out.folder(args.maps, "--maps") if args.maps is not None else None
        fmus = ssp_fmus = None
        ssp_master = args.ssp_master or "jacobi"
        if args.ssp is not None:   # the FMUs of the run are the ones the SSP holds ...
            from ridge_cosim.ship_run import build_ship_fmus
            fmus = build_ship_fmus(scene, ridge, args.fmu_dir or Path(fmu_work),
                                   coupling=coupling, extrapolation=args.extrapolation)
            ssp_fmus = fmus
            if ssp_master != coupling:   # ... unless it is written for another master
                ssp_fmus = build_ship_fmus(scene, ridge, Path(fmu_work) / f"ssp_{ssp_master}",
                                           coupling=ssp_master)
        # Ctrl-C is taken at the next output row (monolithic: the checkpoint saved there) or
        # the next communication step (co-simulation)
        from dem_core.engine.limits import deferred_interrupt
        with deferred_interrupt(), SimulationProgress(end, quiet=args.quiet,
                                                      desc=f"ship {args.mode}") as bar:
            result = run_ship(scene, ridge, mode=args.mode, step=args.step, coupling=coupling,
                              extrapolation=args.extrapolation, tolerance=args.tolerance,
                              max_time=args.max_time, progress=bar, fmu_dir=args.fmu_dir,
                              fmus=fmus, checkpoint=checkpoint, checkpoint_interval=interval,
                              allow_large=args.allow_large, views=views, force=args.force,
                              loads=args.loads, maps=maps_dir)
        _write_outputs(args, scene, result, coupling, end, staged,
                       ssp=(ssp_master, ssp_fmus, args.extrapolation and ssp_master == coupling))
        out.commit()
    _report(args, result, checkpoint, resuming, ssp_master, end)
    return 0


def _check_options(args):
    """The option checks that need no scene; returns checkpoint_options(args)."""
    from ridge_cli.cmd_build import checkpoint_options
    from ridge_cli.cmd_punch import engine_settings
    from ridge_cli.main import CliError

    settings = engine_settings(args)
    import math
    if args.max_time is not None and not (math.isfinite(args.max_time) and args.max_time > 0):
        raise CliError(f"--max-time: must be a finite number > 0 s, got {args.max_time}")
    check_output(args.output, (".csv",), "-o/--output")
    if args.plot is not None:
        check_output(args.plot, (".png", ".pdf", ".svg"), "--plot")
    if args.mode == "monolithic" and (args.step is not None or args.tolerance is not None):
        raise CliError("--step/--tolerance: only for --mode cosim or osp (the monolithic run "
                       "steps with the DEM time step)")
    if args.mode == "osp" and (args.tolerance is not None or args.extrapolation
                               or args.coupling != "gauss-seidel"):
        raise CliError("--mode osp: fixed step, Jacobi; --coupling/--extrapolation/--tolerance "
                       "are for --mode cosim")
    if args.ssp is not None:
        if args.mode == "monolithic":
            raise CliError("--ssp: only for --mode cosim or osp (the FMUs it holds)")
        check_output(args.ssp, (".ssp",), "--ssp")
    if args.ssp_master is not None and args.ssp is None:
        raise CliError("--ssp-master: only with --ssp")
    if args.extrapolation and args.coupling != "jacobi":
        raise CliError("--extrapolation: only with --coupling jacobi")
    checkpoint, interval, resuming = checkpoint_options(args)
    if checkpoint is not None and args.mode != "monolithic":
        raise CliError("--checkpoint: only for --mode monolithic (a co-simulation restarts)")
    if resuming and (args.views is not None or args.animation is not None):
        raise CliError(f"{'--views' if args.views is not None else '--animation'}: cannot be "
                       f"combined with continuing from the checkpoint {checkpoint} (the run "
                       f"before it is not in the views); run without it")
    if resuming and (args.loads or args.maps is not None):
        raise CliError(f"{'--maps' if args.maps is not None else '--loads'}: cannot be "
                       f"combined with continuing from the checkpoint {checkpoint} (the rows "
                       f"before it have no loads); run without it")
    return checkpoint, interval, resuming, settings


def _report(args, result, checkpoint, resuming, ssp_master, end) -> None:
    """After the outputs are in place: the checkpoint removed, the run's lines on stderr and
    the files written on stdout."""
    import sys

    info = result.info
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    if resuming and not args.quiet:
        print(f"continued from checkpoint {checkpoint}", file=sys.stderr)
    if not args.quiet:
        print(f"{'passed the ridge' if info['passed'] else 'did not pass the ridge'} in "
              f"{result.columns['time'][-1]:.3g} s; arrival {info['arrival_speed']:.4g} m/s, "
              f"minimum {info['min_speed']:.4g} m/s at {info['min_speed_time']:.3g} s; "
              f"{info['wall_time']:.1f} s wall", file=sys.stderr)
        seen = info.get("views")
        if seen is not None:
            text = f"{seen['frames']} frames, every {seen['steps_between_frames']} steps"
            if "views" in seen:
                text += f"; {len(seen['views'])} views"
            parts = ", ".join(f"{what} {seen[key]:.1f} s" for what, key in (
                ("VTK", "vtk_s"), ("views", "views_s"), ("animation", "animation_s"))
                if seen.get(key))
            print(f"views: {text}; drawn in {seen.get('wall_s', 0.0):.1f} s wall"
                  + (f" ({parts})" if parts else ""), file=sys.stderr)
            for missing in seen.get("views_missing", []):
                print(f"--view-times: {missing:g} s not drawn: the run ended at "
                      f"{result.columns['time'][-1]:.4g} s", file=sys.stderr)
        if info.get("maps"):
            m = info["maps"]
            print(f"maps: {m['patches']} hull patches, {m['samples']} samples; largest mean "
                  f"pressure {m['max_mean_pressure']:.4g} Pa", file=sys.stderr)
        written = [str(p) for p in (args.output, args.plot, args.ssp, args.vtk, args.views,
                                    args.animation, args.maps) if p is not None]
        print("wrote " + " and ".join(written))
        if args.ssp is not None:
            from ridge_cosim.osp import ecos_command
            print(f"run the SSP in ecos with its parameter set: "
                  f"{ecos_command(args.ssp, info['step'], end)}", file=sys.stderr)
            print(f"the SSP is written for a {ssp_master} master"
                  + (" (ecos and OMSimulator)" if ssp_master == "jacobi" else
                     " (ship first); ecos and OMSimulator step Jacobi: for them leave out "
                     "--ssp-master"), file=sys.stderr)


def _write_outputs(args, scene, result, coupling, end, staged, *, ssp) -> None:
    """The CSV, the plot and the SSP into their staged temporaries (``staged``); ``ssp``:
    (the master it is written for, the FMUs it holds, input extrapolation on)."""
    ssp_master, ssp_fmus, extrapolation = ssp
    from ridge_cosim.ship_run import write_ship_csv
    from ridge_plots.ship import plot_ship
    info = result.info
    comment = (f"ridge ship {scene.name} --mode {args.mode}"
               + (f" --step {info.get('step')} --coupling {coupling}" if args.mode != "monolithic"
                  else f" (DEM step {info.get('dt', 0):.4g} s)")
               + "; SI units; ridge_* = ridge wrench on the ship (world axes, about the CG)")
    write_ship_csv(staged["csv"], result.with_comment(comment))
    if staged["plot"] is not None:
        plot_ship(staged["plot"], {args.mode: result.columns}, title=f"{scene.name} ({args.mode})")
    if staged["ssp"] is not None:
        from ridge_cosim.osp import write_ssp
        from ridge_cosim.ship_run import ship_network
        # the scene's system, its engine settings (the run's) among the ridge's parameters
        network = ship_network(scene, ssp_fmus, coupling=ssp_master, extrapolation=extrapolation)
        write_ssp(network, staged["ssp"], name=scene.name, stop_time=end, step=info.get("step"),
                  coupling=ssp_master, extrapolation=extrapolation)
