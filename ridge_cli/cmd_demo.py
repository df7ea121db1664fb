"""`ridge demo`: the embedded default job.

For now it generates one ridge's worth of rubble ice (1225 polygon pieces, the source study's
sample size, 20 mm thick) and writes its histogram figure and a CSV of the pieces.
"""
from __future__ import annotations

import argparse
from pathlib import Path

N_PIECES = 1225
THICKNESS = 0.02  # m


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="embedded default job: generate a ridge's rubble, write a histogram PNG and a CSV",
        description=(
            f"Generate {N_PIECES} polygon rubble-ice pieces, {THICKNESS * 1000:g} mm thick, and "
            "write OUTDIR/rubble_histogram.png (width, length, edge count against their "
            "distributions) and OUTDIR/rubble_pieces.csv (one row per piece: edges, AABB, "
            "volume, area and the inertia tensor about the centroid at unit density, body axes)."),
    )
    parser.add_argument("-o", "--outdir", type=Path, default=Path("ridge_demo_out"),
                        metavar="OUTDIR", help="output folder, created if missing "
                                               "(default ./ridge_demo_out)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="random seed, >= 0 (default 0)")
    parser.set_defaults(func=run)


def write_pieces_csv(rubble, path: Path) -> None:
    """One row per piece (SI units), written atomically."""
    import numpy as np

    from dem_core.atomic import atomic_path

    header = ("piece,n_edges,width_m,length_m,thickness_m,volume_m3,area_m2,"
              "ixx_m5,iyy_m5,izz_m5,ixy_m5,ixz_m5,iyz_m5")
    inertia = rubble.inertia
    table = np.column_stack([
        np.arange(len(rubble)), rubble.n_edges, rubble.aabb, rubble.volume, rubble.area,
        inertia[:, 0, 0], inertia[:, 1, 1], inertia[:, 2, 2],
        inertia[:, 0, 1], inertia[:, 0, 2], inertia[:, 1, 2]])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, table, delimiter=",", header=header, comments="",
                   fmt=["%d", "%d"] + ["%.10g"] * 11)


def run(args: argparse.Namespace) -> int:
    from dem_core import generate_rubble
    from ridge_cli.cmd_rubble import write_histogram

    if args.outdir.exists() and not args.outdir.is_dir():
        raise ValueError(f"-o/--outdir: {str(args.outdir)!r} exists and is not a folder")
    rubble = generate_rubble(N_PIECES, THICKNESS, shape="polygon", seed=args.seed)
    figure = args.outdir / "rubble_histogram.png"
    table = args.outdir / "rubble_pieces.csv"
    write_histogram(rubble, figure)
    write_pieces_csv(rubble, table)
    print(f"generated {len(rubble)} rubble pieces ({THICKNESS * 1000:g} mm thick, seed {args.seed})")
    print(f"wrote {figure}")
    print(f"wrote {table}")
    return 0
