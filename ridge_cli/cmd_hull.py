"""`ridge hull`: a hull mesh checked, decomposed into convex parts, drawn and reported."""
from __future__ import annotations

import argparse
from pathlib import Path

AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: the keys of models.ship_scene.MESH_UNITS (not imported here: `ridge --help` stays quick)
UNITS = ("m", "cm", "mm", "in", "ft")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "hull",
        help="check a closed hull mesh, decompose it into convex parts, write VTK/PNG and a "
             "report",
        description=(
            "Reads one closed hull mesh (STL, OBJ, PLY, OFF, GLB: anything trimesh reads), "
            "checks it (finite, one body, closed, consistently wound, outward, no self-"
            "intersection: a refusal names the problem and the mend, and nothing is written), "
            "decomposes it into convex parts with CoACD (cached by the mesh's sha256 under "
            "$RIDGE_CACHE_DIR/hull_parts, default ~/.cache/ice-ridge-dem/hull_parts) and "
            "writes into DIR: parts.vtp (the parts, cell data 'part') and mesh.vtp (ParaView), "
            "parts.png (side, bottom and 3-D views), parts/ (the parts as convex OBJ files with "
            "hull_parts.txt: a hull folder a scene can name), report.txt and report.json (part "
            "count; volume and surface of the union of the parts against the mesh's; the "
            "largest distance of the parts' surface from the mesh and back). MESH may also be "
            "a ship scene whose ship.hull is a mesh: its hull_* fields, kg and subpart_count "
            "are used. Written together, atomically."),
    )
    parser.add_argument("mesh", type=Path, metavar="MESH",
                        help="hull mesh file, or a ship scene .toml with ship.hull = a mesh")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                        help="folder to write the parts, views and report into")
    parser.add_argument("--units", choices=UNITS, default=None,
                        help="length unit of the mesh's coordinates (default m)")
    parser.add_argument("--forward-axis", choices=AXES, default=None,
                        help="mesh axis to the bow (default +x)")
    parser.add_argument("--up-axis", choices=AXES, default=None, help="mesh axis up (default +z)")
    parser.add_argument("--cg", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                        help="the ship's CG in mesh coordinates: the parts are written in the "
                             "ship body frame (origin at the CG)")
    parser.add_argument("--waterline", type=float, default=None, metavar="Z",
                        help="design waterline height in mesh coordinates (along the up axis): "
                             "reports draft, displacement, waterline length and beam; with "
                             "--kg and no --cg it places the CG")
    parser.add_argument("--kg", type=float, default=None, metavar="M",
                        help="CG height above the keel in m (with --waterline, no --cg)")
    parser.add_argument("--concavity", type=float, default=None, metavar="C",
                        help="CoACD concavity threshold in [0.01, 1] (default 0.05; smaller = "
                             "more, closer parts)")
    parser.add_argument("--max-parts", type=int, default=None, metavar="N",
                        help="at most N convex parts (default: as many as --concavity gives)")
    parser.add_argument("-q", "--quiet", action="store_true", help="do not print the report")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ridge_cli.main import CliError
    from ridge_cli.outputs import Outputs

    if args.mesh.suffix.lower() == ".toml":
        given = [flag for flag, value in (("--units", args.units), ("--forward-axis",
                 args.forward_axis), ("--up-axis", args.up_axis), ("--cg", args.cg),
                 ("--waterline", args.waterline), ("--kg", args.kg),
                 ("--concavity", args.concavity), ("--max-parts", args.max_parts))
                 if value is not None]
        if given:
            raise CliError(f"{given[0]}: with a scene, the hull is described by its [ship] "
                           f"fields (ship.hull_*, kg, subpart_count); edit the scene instead")
        from models.hull_mesh import scene_mesh_hull
        from ridge_cli.cmd_build import load_scene_checked
        scene = load_scene_checked(args.mesh, ("ship",))
        ship = scene.ship
        if not (isinstance(ship.hull, Path) and ship.hull.is_file()):
            raise CliError(f"ship.hull: {str(ship.hull)!r} in {str(args.mesh)!r} is not a mesh "
                           f"file; `ridge hull` decomposes a mesh hull")
        hull, report = scene_mesh_hull(ship, with_report=True)
    else:
        if args.waterline is not None and args.cg is None and args.kg is None:
            raise CliError("--waterline without --cg places the CG above the centre of buoyancy "
                           "and needs --kg (its height above the keel)")
        from models.hull_mesh import mesh_hull
        hull, report = mesh_hull(args.mesh, units=args.units or "m",
                                 forward=args.forward_axis or "+x", up=args.up_axis or "+z",
                                 cg=args.cg, waterline=args.waterline, kg=args.kg,
                                 concavity=args.concavity, max_parts=args.max_parts,
                                 label=repr(str(args.mesh)))
    from models.hull_mesh import report_text, write_hull_outputs
    with Outputs() as out:       # everything together, or nothing
        folder = out.folder(args.output, "-o/--output")
        write_hull_outputs(hull, report, folder)
        out.commit()
    if not args.quiet:
        print(report_text(report), end="")
        print(f"wrote {args.output}/: parts.vtp, mesh.vtp, parts.png, parts/, report.txt, "
              f"report.json")
    return 0
