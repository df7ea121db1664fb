"""`ridge fmu SCENE.toml --ridge RIDGE.npz -o Ridge.fmu`: the self-contained ridge FMU."""
from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fmu",
        help="build the self-contained ridge FMU (FMI 2.0 co-simulation) of a ship scene",
        description=(
            "Write an FMI 2.0 co-simulation FMU of the DEM ridge (fmu_ridge.ridge_element): "
            "input the ship CG state (hull.x ... hull.alpha_z), output the ridge wrench on the "
            "ship (force.*: mean over the communication step; force_end.*: at its end) and "
            "diagnostics. Its resources hold the scene (scene.toml), the ridge (ridge.npz) and "
            "the hull parts (hull/); the parameters scene_file, ridge_file and hull_dir may "
            "point elsewhere. canGetAndSetFMUstate and canSerializeFMUstate are true (the full "
            "DEM state). The hull inputs start at the scene's initial CG position and velocity; "
            "the DefaultExperiment is the scene's ship.max_time at 0.01 s. The FMU runs Python: "
            "it imports the ice-ridge-dem package from the environment that built it (see "
            "docs/design.md, section 'FMUs in other hosts'; --embed-code: it carries the project's "
            "code). The FMU is checked with fmpy's "
            "validation; exit status 1 if it has a problem. A ridge file built for another "
            "ridge, or away from the ship's path, is refused (exit 2) unless --force."),
    )
    parser.add_argument("scene", type=Path, metavar="SCENE.toml", help="ship scene file")
    parser.add_argument("--ridge", type=Path, default=None, metavar="RIDGE.npz",
                        help="ridge file (default: the ridge shipped for the scene, if any)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="Ridge.fmu",
                        help="FMU file to write (written atomically)")
    parser.add_argument("--model-identifier", default="Ridge", metavar="NAME",
                        help="FMI model identifier (default Ridge)")
    parser.add_argument("--force", action="store_true",
                        help="pack a --ridge file even if it was built for another ridge "
                             "(other [ridge] values) or lies away from the ship's path")
    parser.add_argument("--embed-code", action="store_true",
                        help="carry the project's code (models, dem_core, fmu_ridge) in the "
                             "FMU's resources, first on its sys.path: it then runs where numpy, "
                             "numba and scipy are installed, without this source tree")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import re

    from fmpy.validation import validate_fmu

    from fmu_ridge.build import build_ridge_fmu
    from ridge_cli.cmd_build import load_scene_checked
    from ridge_cli.cmd_ship import check_output, shipped_ridge
    from ridge_cli.main import CliError

    check_output(args.output, (".fmu",), "-o/--output")
    if not re.fullmatch(r"[A-Za-z_]\w*", args.model_identifier):
        raise CliError(f"--model-identifier: {args.model_identifier!r} must be a C identifier")
    scene = load_scene_checked(args.scene, ("ship",))
    ridge = args.ridge if args.ridge is not None else shipped_ridge(scene)
    if ridge is None:
        raise CliError(f"--ridge: no ridge ships for {scene.name!r}; build one with "
                       f"`ridge build {args.scene} -o RIDGE.npz`")
    from dem_core.io.ridgefile import check_ridge_for_scene, load_ridge
    ridge_data = load_ridge(ridge)      # a damaged file refused before packing
    if not args.force:      # another scene's ridge: exit 2, as in `ridge ship`
        check_ridge_for_scene(scene, ridge_data, ridge)
    path = build_ridge_fmu(args.scene, ridge, args.output,
                           model_identifier=args.model_identifier,
                           embed_code=getattr(args, "embed_code", False))
    problems = list(validate_fmu(str(path)))
    for problem in problems:
        print(f"{path}: {problem}")
    print(f"wrote {path}" + ("" if not problems else f" ({len(problems)} problem(s))"))
    return 1 if problems else 0
