"""`ridge build`: ridge creation (source study §4.1) from a scene file to a ridge file."""
from __future__ import annotations

import argparse
from pathlib import Path

from ridge_cli.progress import add_quiet_argument


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "build",
        help="create a ridge (float-up and compaction to the keel profile) -> ridge file",
        description=(
            "Ridge creation: generates the scene's rubble (particle count from the keel "
            "profile and void fraction) and forms the keel by the scene's creation.method. "
            "mould (the default): the pieces are spread over the target profile, shrunk so "
            "none touches, grown to full size in about 1.5 s of simulated time inside walls "
            "of the profile's shape (level ice, the two side slopes, the keel bottom) with "
            "gravity and buoyancy off, then buoyant for 0.1 s, then the side walls withdraw "
            "for creation.reversal_duration. planes (the source study's §4.1): a grid spaced "
            "by d_max (eq. 44) below the level ice, float-up against the level-ice underside, "
            "compaction by two auxiliary planes tilted to the keel's side slopes until their "
            "distance at the waterline equals the ridge width, and reversal for "
            "creation.reversal_duration. Both then switch the creation's walls off (when the "
            "scene lists the effect freeze_bonds, after freezing a bond at every contact "
            "between two pieces: the bonds hold the keel's shape, break above "
            "ridge.freeze_bond_strength, and the intact ones go into the ridge file) and let the "
            "pack settle freely, in the world a ship or punch run starts from, until it is at "
            "rest (0.5-6 s; the file is what the structure meets), or end at "
            "creation.max_time. Prints the run's "
            "figures, the creation's own keel depth (the one the punch starts from), then the "
            "profile measured from the pieces' vertices against the target as `ridge inspect` "
            "does (with a WARNING line for every figure off by more than 5 %), and writes the ridge file (.npz, format-versioned, "
            "creation figures and the measured profile in its metadata). Writes only the files "
            "named by -o, --vtk and --checkpoint; nothing when the scene is invalid, and the "
            "ridge file and VTK frames are moved into place together at the end (nothing of "
            "them after a failure; the checkpoint stays so a rerun continues). A creation "
            "that ends at creation.max_time before the planes have reversed ended short of its "
            "target: it exits with status 1 and writes no ridge file unless --allow-short "
            "(with --checkpoint the final state is saved there, so rerunning with "
            "--allow-short writes it at once). Ctrl-C stops at the next check, saves the "
            "checkpoint if one was asked for and exits with status 130."),
    )
    parser.add_argument("scene", type=Path, metavar="SCENE.toml",
                        help="scene file (kind ridge or punch; its [ridge] and [creation])")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="RIDGE.npz",
                        help="ridge file to write (.npz)")
    add_checkpoint_arguments(parser, "the creation")
    add_common_arguments(parser)
    add_short_argument(parser)
    parser.set_defaults(func=run)


class ShortBuildError(RuntimeError):
    """The creation stopped at creation.max_time before finishing (no --allow-short)."""


def add_short_argument(parser) -> None:
    parser.add_argument("--allow-short", action="store_true",
                        help="accept a creation that stops at creation.max_time before the "
                             "planes have reversed (short of the target profile); without it "
                             "such a build exits with status 1 and writes no ridge")


def check_short(stats, args, what="ridge file") -> None:
    """ShortBuildError when the creation ended short of its target without --allow-short."""
    if stats["terminated_by"] == "reversal" or args.allow_short:
        return
    got, want = stats["keel_depth"], stats["target_keel_depth"]
    raise ShortBuildError(
        f"the creation ended short of its target: stopped at creation.max_time = "
        f"{stats['simulated_time']:.4g} s before the planes had reversed (keel depth {got:.4g} m, "
        f"target {want:.4g} m, {100 * (got - want) / want:+.1f} %); no {what} written; raise "
        f"creation.max_time, or pass --allow-short to keep it")


def add_checkpoint_arguments(parser, what: str, extra: str = "") -> None:
    """--checkpoint FILE / --checkpoint-every MIN for a long run (``what`` is saved)."""
    parser.add_argument("--checkpoint", type=Path, default=None, metavar="FILE.npz",
                        help=f"save the state of {what} to FILE every --checkpoint-every "
                             f"minutes; if FILE exists, continue from it (same inputs only)"
                             f"{extra}. FILE is removed once the output is written")
    parser.add_argument("--checkpoint-every", type=float, default=10.0, metavar="MIN",
                        help="minutes of wall time between checkpoints (default 10)")


def checkpoint_options(args):
    """Validate the checkpoint options; returns (path or None, interval s, resuming)."""
    import math

    from ridge_cli.main import CliError
    if not (math.isfinite(args.checkpoint_every) and args.checkpoint_every > 0):
        raise CliError(f"--checkpoint-every: minutes must be a finite number > 0, got "
                       f"{args.checkpoint_every!r}")
    if args.checkpoint is None:
        return None, 0.0, False
    if args.checkpoint.suffix.lower() != ".npz":
        raise CliError(f"--checkpoint: the checkpoint is an .npz file, got "
                       f"{str(args.checkpoint)!r}")
    resuming = args.checkpoint.exists()
    if resuming and args.vtk is not None:
        raise CliError(f"--vtk: cannot be combined with continuing from the checkpoint "
                       f"{args.checkpoint} (the VTK series would restart); run without --vtk")
    return args.checkpoint, 60.0 * args.checkpoint_every, resuming


def add_run_knob_arguments(parser, note: str = "") -> None:
    """--frac, --sleep-speed and --contact-reuse (the accuracy knobs of one run), shared by
    punch and ship; ``note`` ends their help texts."""
    parser.add_argument("--frac", type=float, default=None, metavar="F",
                        help="DEM time-step fraction instead of the scene's ridge.frac "
                             "(dt = F sqrt(m/k), 0 < F <= 1; an accuracy knob, see `ridge study "
                             "accuracy --knobs frac`)" + note)
    parser.add_argument("--sleep-speed", type=float, default=None, metavar="V",
                        help="m/s: sleeping rubble pieces with this threshold instead of the "
                             "scene's ridge.sleep_speed (0 = off, at most 1; an accuracy knob, "
                             "see `ridge study accuracy --knobs sleep`)" + note)
    parser.add_argument("--contact-reuse", type=float, default=None, metavar="E",
                        help="contact reuse tolerance instead of the scene's "
                             "ridge.contact_reuse: a touching pair that moved less than E times "
                             "its overlap depth since its last exact intersection takes its "
                             "overlap to first order from it (0 = off, at most 1; an accuracy "
                             "knob)" + note)


def add_common_arguments(parser) -> None:
    """--seed, --vtk/--vtk-every, -q shared by build and punch."""
    parser.add_argument("--seed", type=int, default=None, metavar="N",
                        help="random seed >= 0 overriding scene.seed (rubble shapes, placement); "
                             "the same seed gives the same ridge")
    parser.add_argument("--orientation", choices=("aligned", "random"), default="aligned",
                        help="initial orientation of the pieces on the grid when the ridge is "
                             "built: aligned = flat, cells d_max x d_max x max thickness "
                             "(default); random = uniform random, cells d_max in x, y and z "
                             "(eq. 44 as written; a ~d_max/t times deeper grid)")
    parser.add_argument("--vtk", type=Path, default=None, metavar="DIR",
                        help="write VTK frames (.vtp + a .pvd time series for ParaView) to DIR")
    parser.add_argument("--vtk-every", type=int, default=None, metavar="N",
                        help="steps between VTK frames (default: the scene's output.vtk_every, "
                             "or 1000 if that is 0); needs --vtk")
    parser.add_argument("--allow-large", action="store_true",
                        help="lift the limits on pieces (1,000,000), time steps (1e8) and "
                             "estimated memory (half the machine's) that otherwise refuse a run "
                             "that cannot finish or fit, before anything is allocated")
    add_quiet_argument(parser)


def check_common(args) -> int:
    """Validate --seed / --vtk-every; returns the VTK interval in steps (0 = no VTK)."""
    from ridge_cli.main import CliError
    if args.seed is not None and args.seed < 0:
        raise CliError(f"--seed: must be an integer >= 0, got {args.seed}")
    if args.vtk_every is not None:
        if args.vtk is None:
            raise CliError("--vtk-every: needs --vtk DIR")
        if args.vtk_every < 1:
            raise CliError(f"--vtk-every: must be an integer >= 1 (steps), got {args.vtk_every}")
    return 0


def vtk_interval(args, scene) -> int:
    if args.vtk is None:
        return 0
    if args.vtk_every is not None:
        return args.vtk_every
    return scene.output.vtk_every or 1000


def load_scene_checked(path, kinds):
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import load_scene
    from ridge_cli.main import CliError
    scene = load_scene(path)
    if scene.kind not in kinds:
        raise CliError(f"scene.kind: {scene.kind!r} in {str(path)!r}; this command needs "
                       f"{' or '.join(repr(k) for k in kinds)}")
    return scene


def build(scene, args, *, label="build", checkpoint=None, checkpoint_interval=600.0,
          vtk_dir=None):
    """Run the creation with a progress bar; returns the RidgeBuild. vtk_dir: where the VTK
    frames go (the staged folder of --vtk)."""
    import sys

    from dem_core.engine.limits import deferred_interrupt
    from dem_core.ridge.builder import build_ridge
    from dem_core.io.vtk import VtkSeries
    from ridge_cli.progress import SimulationProgress

    every = vtk_interval(args, scene)
    series = VtkSeries(vtk_dir if vtk_dir is not None else args.vtk,
                       f"{scene.name}_build") if every else None
    log = None if args.quiet else (lambda msg: print(f"{label}: {msg}", file=sys.stderr))
    with deferred_interrupt(), \
            SimulationProgress(scene.creation.max_time, quiet=args.quiet, desc=label) as bar:
        result = build_ridge(scene, seed=args.seed, orientation=args.orientation,
                             progress=bar, vtk_series=series, vtk_every=every, log=log,
                             checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
                             allow_large=args.allow_large)
    return result


def settling_text(stats) -> str | None:
    """How the creation's free settling ended (creation figures: its time, at rest or not, the
    last P95 speed against the rest threshold); None for a file built before it existed."""
    if stats.get("free_settle_time") is None:
        return None
    rest = "at rest" if stats["at_rest"] else "WARNING: NOT at rest (the settling's cap)"
    text = (f"settled freely for {stats['free_settle_time']:.2f} s with the creation's walls "
            f"off: {rest}, P95 speed {1e3 * stats['final_p95_speed']:.3g} mm/s (rest below "
            f"{1e3 * stats['rest_speed']:.3g} mm/s)")
    if stats.get("freeze_bonds_formed") is not None:
        t_bonds = stats.get("freeze_bonds_time")
        when = ("as the walls went" if t_bonds is None or stats.get("method") != "mould"
                else f"at t = {t_bonds:.2f} s, the pieces at full size in the mould")
        text += (f"; {stats['freeze_bonds_formed']} freeze bonds formed {when}, "
                 f"{stats['freeze_bonds_intact']} intact at the end (strength "
                 f"{stats['freeze_bond_strength']:g} Pa)")
    return text


def summary(stats) -> str:
    """The build's run figures and, on one line, the creation's own profile figures (metadata
    ``creation``: the lowest vertices of the central pieces, side lines through bands one
    thickness deep; the punch schedule starts from this keel depth). The profile against the
    target is the measured one printed after it (:func:`profile_text`), not these."""
    lines = [f"{stats['n_particles']} pieces, {stats['steps']} steps of {stats['dt']:.3g} s, "
             f"{stats['simulated_time']:.3g} s simulated, {stats['wall_time']:.1f} s wall, "
             f"ended by {stats['terminated_by']}"]
    settling = settling_text(stats)
    if settling is not None:
        lines.append(f"  {settling}")
    lines.append(f"  the creation's own figures (the punch starts from this keel depth): keel "
                 f"depth {stats['keel_depth']:.4g} m, width at ice underside "
                 f"{stats['width_ice_underside']:.4g} m, at the bottom {stats['keel_width']:.4g} "
                 f"m, porosity {stats['porosity']:.3g}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from dem_core.ridge.builder import save_built_ridge
    from ridge_cli.main import CliError
    from ridge_cli.outputs import Outputs

    check_common(args)
    if args.output.suffix != ".npz":
        raise CliError(f"-o/--output: a ridge file ends in .npz, got {str(args.output)!r}")
    checkpoint, interval, resuming = checkpoint_options(args)
    if checkpoint is not None and checkpoint.resolve() == args.output.resolve():
        raise CliError("--checkpoint: must be another file than -o/--output")
    scene = load_scene_checked(args.scene, ("ridge", "punch", "ship"))
    with Outputs() as out:
        ridge_tmp = out.file(args.output, "-o/--output")
        vtk_tmp = out.folder(args.vtk, "--vtk") if args.vtk is not None else None
        if checkpoint is not None:
            out.reserve(checkpoint, "--checkpoint")
        if resuming and not args.quiet:
            import sys
            print(f"continuing from checkpoint {checkpoint}", file=sys.stderr)
        result = build(scene, args, checkpoint=checkpoint, checkpoint_interval=interval,
                       vtk_dir=vtk_tmp)
        check_short(result.stats, args)
        save_built_ridge(ridge_tmp, result)
        out.commit()
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    if not args.quiet:
        print(summary(result.stats))
        print(profile_text(result.metadata.get("profile")))
        print(f"wrote {args.output}")
    return 0


def profile_text(profile) -> str:
    """The measured profile (metadata ``profile``, dem_core.ridge.measure) as its table."""
    from dem_core.ridge.measure import format_profile_report
    if not profile or "error" in profile:
        why = (profile or {}).get("error", "not measured")
        return f"profile measured from the pieces' vertices: none ({why})"
    return format_profile_report(profile, title="profile measured from the pieces' vertices "
                                                "(also in the ridge file's metadata, 'profile'):")

