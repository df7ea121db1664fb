"""`ridge rubble`: generate rubble ice and plot its size and edge-count histograms."""
from __future__ import annotations

import argparse
from pathlib import Path

FIGURE_FORMATS = ("png", "pdf", "svg")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "rubble",
        help="generate rubble-ice pieces and plot width/length/edge histograms",
        description=(
            "Generate N rubble-ice pieces (source study §3.3-3.4) and write one figure with "
            "histograms of the AABB width, length and edge count (polygon shape) or width, "
            "length and thickness (box shape), each against the distribution it is drawn from. "
            "Writes only the figure named by -o."),
    )
    parser.add_argument("--n", type=int, default=1225, metavar="N",
                        help="number of pieces, >= 1 (default 1225, the source study's sample)")
    parser.add_argument("--thickness", type=float, default=0.02, metavar="T",
                        help="rubble thickness in m, > 0 (default 0.02)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="random seed, >= 0; the same seed gives the same pieces (default 0)")
    parser.add_argument("--shape", choices=("polygon", "box"), default="polygon",
                        help="polygon: beta-distributed convex prisms (default); box: legacy "
                             "cuboids, length +-50 %%, width +-10 %%, thickness +-5 %%")
    parser.add_argument("--box-length", type=float, default=None, metavar="L",
                        help="box shape only: nominal length (y) in m (default 0.08)")
    parser.add_argument("--box-width", type=float, default=None, metavar="W",
                        help="box shape only: nominal width (x) in m (default 0.08)")
    parser.add_argument("-o", "--output", type=Path, default=Path("rubble.png"), metavar="FIG",
                        help="figure file, .png/.pdf/.svg (default rubble.png)")
    parser.add_argument("--allow-large", action="store_true",
                        help="lift the limits on the piece count (1,000,000) and the estimated "
                             "memory (half the machine's)")
    parser.set_defaults(func=run)


def figure_format(path: Path) -> str:
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"-o/--output: figure file must end in "
                         f"{', '.join('.' + f for f in FIGURE_FORMATS)}, got {str(path)!r}")
    return fmt


def rubble_params(args: argparse.Namespace) -> dict:
    params = {}
    for name in ("box_length", "box_width"):
        value = getattr(args, name, None)
        if value is not None:
            if args.shape != "box":
                raise ValueError(f"--{name.replace('_', '-')}: only applies to --shape box")
            params[name] = value
    return params


def write_histogram(rubble, path: Path) -> None:
    """Histogram figure of a RubbleSet against its source distributions, written atomically."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy import stats

    from dem_core.io.atomic import atomic_path

    fmt = figure_format(path)
    p = rubble.params
    n = len(rubble)
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    mm = 1000.0
    if rubble.shape == "polygon":
        panels = [(0, "AABB width x", p["width_beta"]), (1, "AABB length y", p["length_beta"])]
        for ax, (column, label, (a, b)) in zip(axes[:2], panels):
            values = rubble.aabb[:, column]
            ax.hist(values * mm, bins="auto", density=True, color="#9ecae1", edgecolor="#3182bd",
                    label=f"generated (n={n})")
            grid = np.linspace(0, max(values.max(), stats.beta(a, b).ppf(0.999)), 400)
            ax.plot(grid * mm, stats.beta.pdf(grid, a, b) / mm, "k-",
                    label=f"Beta({a:g}, {b:g}) pdf")
            ax.axvline(np.median(values) * mm, color="#e6550d", ls="--",
                       label=f"sample median {np.median(values) * mm:.1f} mm")
            ax.set_xlabel(f"{label} [mm]")
            ax.set_ylabel("probability density [1/mm]")
            ax.legend(fontsize=8)
        lo, hi = p["edge_range"]
        a, b = p["edges_beta"]
        scale = p["edges_scale"]
        edges = np.arange(lo, hi + 1)
        upper = np.append(stats.beta.cdf((edges[:-1] + 0.5) / scale, a, b), 1.0)
        pmf = upper - np.insert(upper[:-1], 0, 0.0)
        counts = np.array([(rubble.n_edges == k).sum() for k in edges])
        ax = axes[2]
        ax.bar(edges, counts / max(n, 1), width=0.6, color="#9ecae1", edgecolor="#3182bd",
               label=f"generated (n={n})")
        ax.plot(edges, pmf, "ko", label=f"round({scale:g}·Beta({a:g}, {b:g})), clamped [{lo}, {hi}]")
        ax.set_xticks(edges)
        ax.set_ylim(0, 1.3 * max(pmf.max(), counts.max() / max(n, 1)))  # room for the legend
        ax.set_xlabel("number of edges")
        ax.set_ylabel("fraction of pieces")
        ax.legend(fontsize=8)
    else:
        panels = [(0, "width x", p["box_width"], p["box_width_variation"]),
                  (1, "length y", p["box_length"], p["box_length_variation"]),
                  (2, "thickness z", rubble.thickness, p["box_thickness_variation"])]
        for ax, (column, label, nominal, spread) in zip(axes, panels):
            values = rubble.aabb[:, column]
            ax.hist(values * mm, bins="auto", density=True, color="#9ecae1", edgecolor="#3182bd",
                    label=f"generated (n={n})")
            low, high = nominal * (1 - spread), nominal * (1 + spread)
            ax.plot(np.array([low, low, high, high]) * mm,
                    np.array([0, 1, 1, 0]) / ((high - low) * mm if high > low else 1.0), "k-",
                    label=f"uniform {nominal * mm:g} mm ± {spread * 100:g} %")
            ax.set_xlabel(f"box {label} [mm]")
            ax.set_ylabel("probability density [1/mm]")
            ax.legend(fontsize=8)
    fig.suptitle(f"Rubble ice, shape={rubble.shape}, thickness {rubble.thickness * mm:g} mm, "
                 f"seed {rubble.seed}")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=110)


def run(args: argparse.Namespace) -> int:
    from dem_core import generate_rubble

    from dem_core.engine.limits import check_pieces
    from ridge_cli.outputs import check_output_path

    if args.n < 1:
        raise ValueError(f"--n: must be >= 1 (number of pieces), got {args.n}")
    check_pieces(args.n, "--n", allow_large=args.allow_large)
    if not (args.thickness > 0 and args.thickness < float("inf")):
        raise ValueError(f"--thickness: must be a finite number > 0 (m), got {args.thickness}")
    figure_format(args.output)
    check_output_path(args.output, "-o/--output")
    rubble = generate_rubble(args.n, args.thickness, shape=args.shape, seed=args.seed,
                             **rubble_params(args))
    write_histogram(rubble, args.output)
    print(f"wrote {args.output} ({len(rubble)} {args.shape} pieces, seed {args.seed})")
    return 0
