"""Ridge-creation acceptance: does `ridge build` reach the profile the scene prescribes?

    python benchmarks/ridge_acceptance.py [--profiles triangle,trapezoid,steep_box]
        [--seeds 1,2,3] [--method mould|planes] [--jobs 2] [-o docs/ridge_acceptance]
        [--keep-ridges DIR | --from-ridges DIR]

Builds each acceptance profile for each seed and measures the result from the pieces' vertices
(:mod:`dem_core.ridge.measure`, not the builder's own statistics):

- ``triangle``: the Table 10 cross-section (scenes/ship_ridge.toml: 1.364 m wide, triangular
  keel 0.314 m deep, side slope s = 2.17 > mu = 1, 41.5 mm polygon rubble), 0.6 m long instead
  of 3.137 m (~230 pieces, minutes per build);
- ``trapezoid``: scenes/punch_small.toml (0.8 m wide, 0.30 m keel width, 0.25 m deep, s = 1,
  20 mm polygon rubble);
- ``steep_box``: scenes/acceptance/steep_box.toml (box plates, triangular keel, s = 1.8 > mu,
  seconds per build; the test suite builds it too).

``--method`` overrides the scenes' ``creation.method`` (default: theirs, "mould"). Prints one
table per profile (keel depth, widths under the ice (the top layer's middle) and at 1/4, 1/2,
3/4 depth,
porosity in the envelope and in the target, centre offset, RMS shape error as the outline's
normal distance; also the RMS of the rows' half-width misses and the width of the first row
under the ice) and writes
``OUT/acceptance.csv`` and ``OUT/acceptance.png`` (each build's cross-section against its
target outline). Exit 1 when a figure is off by more than 5 % (centre: 2 cm).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROFILES = ("triangle", "trapezoid", "steep_box")
SLICE_LENGTH = 0.6    # m, the Table 10 slice (the full ridge is 3.137 m long)
COLUMNS = ("keel_depth", "width_ice_underside", "width_quarter_depth", "width_half_depth",
           "width_three_quarter_depth", "porosity_envelope", "porosity_target",
           "centre_offset_centroid", "rms_shape_error", "rms_half_width_error",
           "width_first_row")


def acceptance_scene(profile: str, method: str | None = None):
    """The scene of an acceptance profile (module docstring), built by ``method`` (None: the
    scene's creation.method)."""
    scene = _profile_scene(profile)
    if method is None:
        return scene
    return dataclasses.replace(scene, creation=dataclasses.replace(scene.creation, method=method))


def _profile_scene(profile: str):
    from ridge_scenes import scene_path
    import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
    from dem_core.config.scene import load_scene
    if profile == "triangle":
        scene = load_scene(scene_path("ship_ridge.toml"))
        ridge = dataclasses.replace(scene.ridge, length=SLICE_LENGTH)
        return dataclasses.replace(scene, ridge=ridge)
    if profile == "trapezoid":
        return load_scene(scene_path("punch_small.toml"))
    if profile == "steep_box":
        return load_scene(scene_path("acceptance/steep_box.toml"))
    raise ValueError(f"--profiles: unknown profile {profile!r} (one of {', '.join(PROFILES)})")


def build_and_measure(profile: str, seed: int, method: str | None = None,
                      keep_dir: str | None = None):
    """(report, fraction map, wall s) of one build; its ridge file written into ``keep_dir``
    as PROFILE_SEED.npz when given."""
    from dem_core.ridge.builder import build_ridge, save_built_ridge
    from dem_core.ridge.measure import measure_ridge
    scene = acceptance_scene(profile, method)
    t0 = time.perf_counter()
    build = build_ridge(scene, seed=seed)
    wall = time.perf_counter() - t0
    if keep_dir is not None:
        save_built_ridge(Path(keep_dir) / f"{profile}_{seed}.npz", build)
    m = measure_ridge(build.arrays, scene)
    report = dict(m.report, wall_s=wall, steps=build.stats["steps"],
                  reversal_cause=build.stats["reversal_cause"],
                  simulated_time=build.stats["simulated_time"])
    return report, m.maps


def measure_kept(profile: str, seed: int, ridge_dir: str):
    """(report, fraction map) of the ridge file ``ridge_dir``/PROFILE_SEED.npz written by an
    earlier --keep-ridges run, measured again by this code; its build figures (steps, wall s,
    reversal) from the file's creation record."""
    from dem_core.io.ridgefile import load_ridge
    from dem_core.ridge.measure import measure_ridge
    data = load_ridge(Path(ridge_dir) / f"{profile}_{seed}.npz")
    stats = data.metadata.get("creation", {})
    m = measure_ridge(data, acceptance_scene(profile))
    report = dict(m.report, wall_s=stats.get("wall_time", float("nan")), steps=stats.get("steps"),
                  reversal_cause=stats.get("reversal_cause"),
                  simulated_time=stats.get("simulated_time"))
    return report, m.maps


def _row(profile, seed, report):
    row = dict(profile=profile, seed=seed, wall_s=round(report["wall_s"], 1),
               steps=report["steps"], reversal_cause=report["reversal_cause"])
    for key in COLUMNS:
        fig = report[key]
        row[key] = fig["achieved"]
        row[f"{key}_target"] = fig["target"]
        row[f"{key}_error"] = fig.get("error_pct", fig.get("error"))
    row["warnings"] = "; ".join(report["warnings"])
    return row


def _plot(path, results):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    profiles = sorted({p for p, _ in results}, key=PROFILES.index)
    seeds = sorted({s for _, s in results})
    fig, axes = plt.subplots(len(profiles), len(seeds), squeeze=False,
                             figsize=(4.2 * len(seeds), 2.6 * len(profiles)))
    for i, profile in enumerate(profiles):
        scene = acceptance_scene(profile)
        r = scene.ridge
        z_u = r.level_ice_underside(scene.water.density)
        for j, seed in enumerate(seeds):
            ax = axes[i, j]
            report, maps = results[(profile, seed)]
            ax.pcolormesh(maps.x_edges, maps.z_edges, maps.fraction_xz.T, vmin=0, vmax=1,
                          cmap="Blues")
            zs = np.linspace(z_u, -r.keel_height, 50)
            half = np.array([r.half_width_at(z) for z in zs])
            ax.plot(np.r_[r.center_x - half, (r.center_x + half)[::-1]], np.r_[zs, zs[::-1]],
                    "r-", lw=1)
            d = report["keel_depth"]
            ax.set_title(f"{profile} seed {seed}: depth {d['error_pct']:+.1f} %, porosity "
                         f"{report['porosity_envelope']['achieved']:.2f}", fontsize=8)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
    fig.suptitle("ice fraction (y-averaged) against the target outline (red)", fontsize=9)
    fig.tight_layout()
    from dem_core.io.atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    from dem_core.ridge.measure import format_profile_report
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profiles", default=",".join(PROFILES))
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--method", choices=("mould", "planes"), default=None,
                        help="creation.method of every build (default: the scenes', mould)")
    parser.add_argument("--jobs", type=int, default=1, help="builds at once (processes)")
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "ridge_acceptance"))
    ridges = parser.add_mutually_exclusive_group()
    ridges.add_argument("--keep-ridges", metavar="DIR", default=None,
                        help="also write each build's ridge file into DIR as PROFILE_SEED.npz")
    ridges.add_argument("--from-ridges", metavar="DIR", default=None,
                        help="build nothing: measure the ridge files DIR/PROFILE_SEED.npz of an "
                             "earlier --keep-ridges run again")
    args = parser.parse_args(argv)
    profiles = [p.strip() for p in args.profiles.split(",") if p.strip()]
    for p in profiles:
        acceptance_scene(p)      # an unknown name stops here, before any build
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds: comma-separated integers, got {args.seeds!r}")
    if args.jobs < 1:
        parser.error(f"--jobs: must be >= 1, got {args.jobs}")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.keep_ridges is not None:
        Path(args.keep_ridges).mkdir(parents=True, exist_ok=True)
    tasks = [(p, s) for p in profiles for s in seeds]
    results = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        if args.from_ridges is not None:
            futures = {task: pool.submit(measure_kept, *task, args.from_ridges) for task in tasks}
        else:
            futures = {task: pool.submit(build_and_measure, *task, args.method,
                                          args.keep_ridges) for task in tasks}
        for task, future in futures.items():
            results[task] = future.result()
            report = results[task][0]
            print(format_profile_report(report, title=f"== {task[0]} seed {task[1]}: "
                                        f"{report['steps']} steps, {report['wall_s']:.0f} s "
                                        f"wall, reversal on {report['reversal_cause']}"),
                  flush=True)
    rows = [_row(p, s, results[(p, s)][0]) for p, s in tasks]
    from dem_core.io.atomic import atomic_path
    with atomic_path(out / "acceptance.csv") as tmp:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    _plot(out / "acceptance.png", results)
    failed = [f"{r['profile']} seed {r['seed']}" for r in rows if r["warnings"]]
    print(f"wrote {out / 'acceptance.csv'} and {out / 'acceptance.png'}; "
          + (f"outside the tolerances: {', '.join(failed)}" if failed else
             "every build within 5 % (centre 2 cm)"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
