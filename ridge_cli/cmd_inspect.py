"""`ridge inspect`: the achieved keel profile of a ridge file against its scene's target."""
from __future__ import annotations

from ridge_scenes import SCENE_DIR

import argparse
from pathlib import Path


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "inspect",
        help="measure a ridge file's keel profile (from the pieces' vertices) against its target",
        description=(
            "Measures the keel profile of a ridge file from its pieces' vertices alone "
            "(dem_core.ridge.measure: each convex piece sampled on a regular grid, --cell wide): "
            "keel depth (95th percentile over 5 cm y-bins of the deepest ice in the central "
            "strip), widths under the ice (at the middle of the top rubble layer, half a rubble "
            "thickness below the ice underside) and at 1/4, 1/2, 3/4 of the target keel depth "
            "(where the y-averaged ice fraction crosses half the target solid fraction), "
            "porosity inside the built envelope and inside the target profile, centre offset, "
            "RMS shape error (the distance between the built and target outlines, normal to "
            "them) in % of keel height, and the measured ice volume against the "
            "pieces'. Prints them as a table against the target with a WARNING line naming "
            "every figure off by more than 5 % (centre: 2 cm). The target is the scene the "
            "ridge was built for (the scene settings in its metadata; for a file without them "
            "the shipped scenes/<name>.toml), or --scene, which is refused when its ridge "
            "differs from the file's unless --force. Works on any ridge file, also one built "
            "before this measurement existed; two last lines say whether the pack was at rest "
            "when the file was written and how many freeze bonds the file holds (and whether "
            "the scene simulates them). Writes only --plot (atomically)."),
    )
    parser.add_argument("ridge", type=Path, metavar="RIDGE.npz", help="ridge file")
    parser.add_argument("--scene", type=Path, default=None, metavar="SCENE.toml",
                        help="scene whose [ridge] is the target (default: the scene the ridge "
                             "file was built for)")
    parser.add_argument("--force", action="store_true",
                        help="measure against --scene even if its ridge differs from the one "
                             "the file was built for")
    parser.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                        help="also draw the cross-section (x-z ice fraction, target outline, "
                             "built envelope) and the plan view (depth of the deepest ice)")
    parser.add_argument("--cell", type=float, default=None, metavar="M",
                        help="grid cell of the measurement in m (default 0.005; keel_height/200 "
                             "for keels deeper than 1 m)")
    parser.set_defaults(func=run)


def _settings_scene(settings):
    """The Scene stored in a ridge file's metadata (``scene_settings``), or None."""
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import SceneError, parse_scene

    def clean(value):
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items() if v is not None}
        return value
    if not isinstance(settings, dict):
        return None
    data = clean({k: v for k, v in settings.items() if k != "source"})
    try:
        return parse_scene(data)
    except (SceneError, TypeError, ValueError):
        return None


def scene_for_ridge(ridge, where, scene_path=None, force=False):
    """The target scene of ``ridge`` (a RidgeData read from ``where``): ``scene_path`` checked
    against the file (RidgeMismatchError unless ``force``), else the scene in its metadata, else
    the shipped scene of its name; CliError when there is none."""
    from dem_core.io.ridgefile import check_ridge_for_scene
    from ridge_cli.cmd_build import load_scene_checked
    from ridge_cli.main import CliError
    if scene_path is not None:
        scene = load_scene_checked(scene_path, ("ridge", "punch", "ship"))
        if not force:
            check_ridge_for_scene(scene, ridge, where)
        return scene
    scene = _settings_scene(ridge.metadata.get("scene_settings"))
    if scene is not None:
        return scene
    name = ridge.metadata.get("scene", "")
    shipped = SCENE_DIR / f"{name}.toml"
    if name and shipped.is_file():
        scene = load_scene_checked(shipped, ("ridge", "punch", "ship"))
        check_ridge_for_scene(scene, ridge, where)
        return scene
    raise CliError(f"{where}: ridge file of scene {name!r} holds no scene settings and no "
                   f"scene of that name ships; pass --scene SCENE.toml")


def rest_note(creation: dict, ridge_path, scene) -> str:
    """One line on whether the file's pack was at rest when written (the creation's free
    settling, dem_core.ridge.creation): what a structure run meets is the file's state only
    then."""
    from ridge_cli.cmd_build import settling_text
    settling = settling_text(creation)
    if settling is None:
        return ("NOTE: written before creations ended at rest: the file holds the moment the "
                "creation's walls let go, and its keel relaxes once a ship or punch run starts "
                f"(`python benchmarks/ridge_relax.py {ridge_path} SCENE.toml` measures how; "
                f"`ridge build` of scene {scene.name!r} today ends at rest)")
    return f"when written: {settling}"


def bonds_note(ridge, scene) -> str:
    """One line on the file's freeze bonds (its arrays, dem_core.engine.bonds) and whether the
    scene that runs it simulates them."""
    if "bond_area" not in ridge.arrays:
        return ("freeze bonds: none in the file (its keel is held by contact and friction "
                "alone)")
    n = int(ridge.arrays["bond_area"].shape[0])
    per_piece = 2.0 * n / max(ridge.n_bodies, 1)
    if scene.scene.has("freeze_bonds"):
        return (f"freeze bonds: {n} in the file ({per_piece:.2f} per piece), simulated by "
                f"scene {scene.name!r} at strength {scene.ridge.freeze_bond_strength:g} Pa")
    return (f"freeze bonds: {n} in the file ({per_piece:.2f} per piece); WARNING: scene "
            f"{scene.name!r} does not list 'freeze_bonds', so a run of it ignores them")


def run(args: argparse.Namespace) -> int:
    import math

    from dem_core.ridge.measure import format_profile_report, measure_ridge
    from dem_core.io.ridgefile import load_ridge
    from ridge_cli.cmd_ship import check_output
    from ridge_cli.main import CliError
    from ridge_plots.profile import plot_profile

    if args.cell is not None and not (math.isfinite(args.cell) and args.cell > 0):
        raise CliError(f"--cell: must be a length > 0 m, got {args.cell}")
    if args.plot is not None:
        check_output(args.plot, (".png",), "--plot")
    ridge = load_ridge(args.ridge)              # RidgeFileError (ValueError): exit 2
    if args.force and args.scene is None:
        raise CliError("--force: only with --scene")
    scene = scene_for_ridge(ridge, args.ridge, args.scene, args.force)
    measured = measure_ridge(ridge, scene, cell=args.cell)
    title = (f"{args.ridge}: {ridge.n_bodies} pieces, scene {scene.name!r}, seed "
             f"{ridge.metadata.get('seed', '?')}")
    print(format_profile_report(measured.report, title=title))
    print(rest_note(ridge.metadata.get("creation", {}), args.ridge, scene))
    print(bonds_note(ridge, scene))
    if args.plot is not None:
        plot_profile(args.plot, measured, scene.ridge, scene.water.density,
                     title=f"{Path(args.ridge).name} ({scene.name})")
        print(f"wrote {args.plot}")
    return 0
