"""`ridge demo`: the embedded default job — the small ship–ridge scene run monolithic and
co-simulated, compared.

The Table 9 ship (rigid body, hydrostatic table, fitted level-ice resistance, propeller at its
self-propulsion rate) pushes its bow into the shipped ridge of ``scenes/ship_small.toml``
(163 rubble pieces): once as the monolithic reference (one process, the ship advanced at every
DEM step) and once through FMUs under the fmpy master (Gauss–Seidel, communication step 0.01 s).
The monolithic run also records where the ridge pushes (the per-part columns of ``ridge ship
--loads``) and the rubble at its slowest output row (the snapshot of ``ridge ship --views``), from
which the bottom view at the minimum speed and the per-part force plot are drawn: no second DEM
run.
"""
from __future__ import annotations

from ridge_scenes import SCENE_DIR

import argparse
from pathlib import Path

SCENE = "ship_small"
STEP = 0.01  # s, communication step of the co-simulation
BOTTOM_VIEW = "bottom_view_min_speed.png"
PART_FORCES = "part_forces.png"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="embedded default job: the small ship-ridge scene, monolithic vs co-simulated "
             "(CSV + PNG)",
        description=(
            f"Run the shipped scene {SCENE} (Table 9 ship into a 163-piece ridge) monolithic "
            f"(the reference: all components in one process, ship advanced at every DEM step) "
            f"and co-simulated (the ship-component FMUs and the ridge FMU under the fmpy "
            f"master, Gauss-Seidel, communication step {STEP} s). Writes OUTDIR/"
            "ship_monolithic.csv, OUTDIR/ship_cosim.csv (columns as `ridge ship`) and "
            "OUTDIR/ship_demo.png (surge velocity and ridge force of both); from the "
            f"monolithic run (no second DEM run) also OUTDIR/{BOTTOM_VIEW} (the bottom view, "
            "seen from below, of the rubble under the hull at the output row of least surge "
            "speed, pieces coloured by depth, as min_speed.png of `ridge ship --views` without "
            f"the side view) and OUTDIR/{PART_FORCES} (ridge force fx on each hull part over "
            "time with the total, as `ridge ship --loads`; ship_monolithic.csv carries the "
            "per-part columns ridge_fx_<part>, ridge_fz_<part>, covered_area_<part> and the "
            "region columns after the totals). Prints the RMS difference of the surge "
            "velocity, both wall times, the minimum speed and its time, and the ridge fx per "
            "part at the end. Takes a few minutes on two cores (numba compiles its kernels on "
            "the first run)."),
    )
    parser.add_argument("-o", "--outdir", type=Path, default=Path("ridge_demo_out"),
                        metavar="OUTDIR", help="output folder, created if missing "
                                               "(default ./ridge_demo_out)")
    parser.add_argument("--max-time", type=float, default=None, metavar="T",
                        help="simulate only T s (default: the scene's ship.max_time, 6 s)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math
    import os
    import tempfile

    import numpy as np

    from ridge_cosim.ship_run import CSV_COLUMNS, run_ship, write_ship_csv
    from ridge_cosim.ship_views import ViewOptions
    from dem_core.config.scene import load_scene
    from ridge_cli.cmd_ship import shipped_ridge
    from ridge_cli.main import CliError
    from ridge_cli.progress import SimulationProgress
    from ridge_plots.ship import part_names_of, plot_part_forces, plot_ship

    outdir = args.outdir
    if outdir.exists() and not outdir.is_dir():
        raise CliError(f"-o/--outdir: {str(outdir)!r} exists and is not a folder")
    if args.max_time is not None and not (math.isfinite(args.max_time) and args.max_time > 0):
        raise CliError(f"--max-time: must be a time > 0 s, got {args.max_time}")
    scene_path = SCENE_DIR / f"{SCENE}.toml"
    scene = load_scene(scene_path)
    ridge = shipped_ridge(scene)
    end = scene.ship.max_time if args.max_time is None else min(args.max_time,
                                                                 scene.ship.max_time)
    outdir.mkdir(parents=True, exist_ok=True)
    if not os.access(outdir, os.W_OK):
        raise CliError(f"-o/--outdir: cannot write into {str(outdir)!r}")
    # the monolithic run's bottom view is drawn at its end into a staging folder in OUTDIR,
    # moved into place with the other outputs once both runs are done
    with tempfile.TemporaryDirectory(prefix=".ridge_demo_", dir=outdir) as stage:
        staged_bottom = Path(stage) / BOTTOM_VIEW
        results = {}
        for mode in ("monolithic", "cosim"):
            mono_run = mode == "monolithic"
            with SimulationProgress(end, quiet=args.quiet, desc=f"demo {mode}") as bar:
                results[mode] = run_ship(
                    scene, ridge, mode=mode, step=None if mono_run else STEP, max_time=end,
                    progress=bar, loads=mono_run,
                    views=ViewOptions(min_speed_bottom=staged_bottom) if mono_run else None)
        if not staged_bottom.is_file():
            raise CliError(f"the monolithic run drew no {BOTTOM_VIEW}")
        os.replace(staged_bottom, outdir / BOTTOM_VIEW)
    mono, cosim = results["monolithic"], results["cosim"]
    write_ship_csv(outdir / "ship_monolithic.csv",
                   mono.with_comment(f"ridge demo: {SCENE} monolithic (DEM step "
                                     f"{mono.info['dt']:.4g} s); SI units"))
    write_ship_csv(outdir / "ship_cosim.csv",
                   cosim.with_comment(f"ridge demo: {SCENE} co-simulated (fmpy, Gauss-Seidel, "
                                      f"H = {STEP} s); SI units"))
    # ship_demo.png compares the totals (three panels, as before); the parts have their own
    totals = {name: mono.columns[name] for name in CSV_COLUMNS if name in mono.columns}
    figure = plot_ship(outdir / "ship_demo.png",
                       {"monolithic": totals, f"co-simulation H = {STEP} s": cosim.columns},
                       title=f"{SCENE}: {mono.info['pieces']} pieces")
    parts = part_names_of(mono.columns)
    part_figure = plot_part_forces(
        outdir / PART_FORCES, mono.columns,
        title=f"{SCENE} monolithic: ridge force fx per hull part ({mono.info['pieces']} pieces)")
    reference = np.interp(cosim["time"], mono["time"], mono["vx"])
    rms = float(np.sqrt(np.mean((cosim["vx"] - reference) ** 2)))
    arrival = mono.info["arrival_speed"]
    print(f"{SCENE}: {mono.info['pieces']} pieces, {end:g} s; surge velocity RMS difference "
          f"co-simulation vs monolithic {rms:.3g} m/s ({100 * rms / arrival:.3g} % of the arrival "
          f"speed {arrival:.3g} m/s); wall time monolithic {mono.info['wall_time']:.1f} s, "
          f"co-simulation {cosim.info['wall_time']:.1f} s")
    print(f"monolithic: minimum surge speed {mono.info['min_speed']:.4g} m/s at "
          f"{mono.info['min_speed_time']:.3g} s (bottom view there: {outdir / BOTTOM_VIEW})")
    t_end = float(mono["time"][-1])
    fx_end = float(mono["ridge_fx"][-1])
    split = ", ".join(
        f"{name} {float(mono[f'ridge_fx_{name}'][-1]) + 0.0:.4g} N"
        + (f" ({100 * float(mono[f'ridge_fx_{name}'][-1]) / fx_end + 0.0:.0f} %)"
           if fx_end else "")
        for name in parts)
    print(f"monolithic: ridge fx at the end (t = {t_end:.3g} s) {fx_end:.4g} N: {split}")
    for name in ("ship_monolithic.csv", "ship_cosim.csv"):
        print(f"wrote {outdir / name}")
    print(f"wrote {figure}")
    print(f"wrote {outdir / BOTTOM_VIEW} (bottom view at the minimum speed)")
    print(f"wrote {part_figure} (ridge fx per hull part)")
    return 0
