"""Table 8 punch tests (source study §4.2): run, project, or compare the 180 mm, 250 mm and 50 mm
rubble scenes.

    # plot existing punch CSVs side by side (ridge resistance -force_net against depth)
    python benchmarks/punch_table8.py compare punch_180.csv punch_250.csv punch_180_t50.csv \
        -o punch_table8.png

    # measure steps/s of ridge creation and punch for each Table 8 scene and project wall time
    python benchmarks/punch_table8.py project [--steps 200]

    # run everything through the CLI (ridge build + ridge punch) and then compare; hours:
    # rerun the same command after a stop, it continues (skips finished files, build and
    # punch checkpoints, one ridge for punch_180 and punch_250)
    python benchmarks/punch_table8.py run --out DIR

Prints figures; asserts nothing (speed lives here, not in the tests).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

SCENES = {"180 mm, 20 mm rubble": "punch_180.toml", "250 mm, 20 mm rubble": "punch_250.toml",
          "180 mm, 50 mm rubble": "punch_180_t50.toml"}


def compare(csvs, output, labels=None):
    from dem_core.punch import read_punch_csv
    from ridge_plots.punch import plot_punch_comparison
    labels = labels or [Path(c).stem for c in csvs]
    if len(labels) != len(csvs):
        raise SystemExit("--labels: give one label per CSV")
    curves = {label: read_punch_csv(c) for label, c in zip(labels, csvs)}
    plot_punch_comparison(output, curves, title="Punch tests, Table 8 ridge (eq. 45 net force)")
    for label, c in curves.items():
        res = -c["force_net"]
        print(f"{label:28s} rows {res.size:5d}  peak resistance {res.max():9.3f} N at depth "
              f"{c['depth'][res.argmax()]:.3f} m")
    print(f"wrote {output}")


def project(steps):

    import ridge_scenes
    from dem_core.punch import punch_schedule
    from dem_core.config.assembly import rubble_world_builder, scene_simulation
    from dem_core.ridge.profile import grid_placement
    from dem_core.rubble.shapes import generate_rubble
    from dem_core.config.scene import load_scene

    print("steps/s is measured on the initial grid, before the pieces touch: an upper bound. "
          "Packed ridges run ~10x slower (measured, punch_180_t50 on one thread: ~120 steps/s "
          "building, see the issue notes).")
    print(f"{'scene':22s} {'pieces':>7s} {'dt s':>9s} {'steps/s':>8s} {'build sim s':>11s} "
          f"{'build wall h':>12s} {'punch sim s':>11s} {'punch wall h':>12s}")
    for label, name in SCENES.items():
        sc = load_scene(ridge_scenes.scene_path(name))
        n = sc.particle_count()
        kw = sc.rubble_kwargs()
        rubble = generate_rubble(n, kw.pop("thickness"), **kw)
        pos, quat, grid = grid_placement(rubble, sc)
        wb, _ = rubble_world_builder(sc, rubble, pos, quat)
        r = sc.ridge
        sim = scene_simulation(sc, wb.build())
        sim.step(5)                                     # compile / warm caches
        t0 = time.perf_counter()
        sim.step(steps)
        rate = steps / (time.perf_counter() - t0)
        # creation estimate: float-up to rest (~ grid depth / 0.1 m/s) + plane travel
        # (~ slope x keel height at plane_speed) + reversal
        s = (r.width_waterline - r.keel_width) / (2 * r.keel_height)
        t_build = min(sc.creation.max_time, grid["grid_depth"] / 0.1 + s * r.keel_height
                      / sc.creation.plane_speed + sc.creation.reversal_duration)
        t_punch = punch_schedule(sc).end_time
        print(f"{name:22s} {n:7d} {sim.dt:9.3g} {rate:8.1f} {t_build:11.1f} "
              f"{t_build / sim.dt / rate / 3600:12.2f} {t_punch:11.1f} "
              f"{t_punch / sim.dt / rate / 3600:12.2f}")
        sys.stdout.flush()


def run_all(out: Path):
    """Build and punch every scene through the CLI; resumable: rerun the same command after a
    stop and it skips finished outputs, continues a build or punch from its checkpoint, builds a
    ridge once for the scenes that share it (punch_180 and punch_250: same ridge and seed)."""
    import ridge_scenes
    from dem_core.config.scene import load_scene
    out.mkdir(parents=True, exist_ok=True)
    csvs = []
    ridges = {}
    for label, name in SCENES.items():
        scene = ridge_scenes.scene_path(name)
        sc = load_scene(scene)
        stem = Path(name).stem
        key = repr((sc.ridge, sc.creation, sc.seed))
        ridge = ridges.setdefault(key, out / f"ridge_{stem}.npz")
        t0 = time.perf_counter()
        if not ridge.exists():
            subprocess.run(["ridge", "build", str(scene), "-o", str(ridge), "--checkpoint",
                            str(out / f"checkpoint_{ridge.stem}.npz")], check=True)
        t1 = time.perf_counter()
        csv = out / f"{stem}.csv"
        if not csv.exists():
            subprocess.run(["ridge", "punch", str(scene), "--ridge", str(ridge), "-o", str(csv),
                            "--plot", str(out / f"{stem}.png"), "--checkpoint",
                            str(out / f"checkpoint_{stem}.npz")], check=True)
        print(f"{name}: build {t1 - t0:.0f} s wall, punch {time.perf_counter() - t1:.0f} s wall "
              f"(0 = already done)")
        csvs.append(csv)
    compare(csvs, out / "punch_table8.png", list(SCENES))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    c = sub.add_parser("compare", help="plot several punch CSVs in one figure")
    c.add_argument("csv", nargs="+", type=Path)
    c.add_argument("-o", "--output", type=Path, default=Path("punch_table8.png"))
    c.add_argument("--labels", nargs="+", default=None)
    p = sub.add_parser("project", help="measure steps/s and project the wall time")
    p.add_argument("--steps", type=int, default=200)
    r = sub.add_parser("run", help="ridge build + ridge punch for the three scenes, then compare")
    r.add_argument("--out", type=Path, default=Path("punch_table8_out"))
    args = parser.parse_args(argv)
    if args.mode == "compare":
        compare(args.csv, args.output, args.labels)
    elif args.mode == "project":
        project(args.steps)
    else:
        run_all(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
