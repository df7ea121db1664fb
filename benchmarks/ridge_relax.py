"""How a built ridge changes once nothing but the structure run's own boundaries holds it.

    python benchmarks/ridge_relax.py RIDGE.npz SCENE.toml [--time 2.0] [--every 0.5]
        [--length L] [-o OUT.csv]

A ridge file is written at the end of its creation, after the pack has settled at rest with
the creation's own walls off (:mod:`dem_core.ridge.creation`, "Free settling"; a file built
before that ends with the walls still holding it). A structure run (`ridge ship`, `ridge punch`) starts from the file's state in a world
with only the level-ice underside (when the scene lists ``level_ice``) and the two end walls
(:func:`dem_core.config.assembly.ridge_world_builder`), under the scene's DEM effects. This
runs exactly that world with no structure for ``--time`` s and measures the profile from the
pieces' vertices (:func:`dem_core.ridge.measure.measure_profile`) at the start and every
``--every`` s: what the ship or the punch meets by the time it arrives, against what the file's
report says. ``--length`` m: the ridge length of the scene (for the acceptance slices, which
are the scene's cross-section at a shorter length, e.g. 0.6 for the Table 10 slice).
Prints one row per time: keel depth, the widths, both porosities (errors in % against the
target), RMS shape error (% of keel height) and the ice fraction in the target's lowest bands.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

FIGURES = ("keel_depth", "width_ice_underside", "width_quarter_depth", "width_half_depth",
           "width_three_quarter_depth", "porosity_envelope", "porosity_target")
LABELS = ("depth", "w ice", "w 1/4", "w 1/2", "w 3/4", "por env", "por tgt")


def relax(ridge_path, scene_path, duration: float, every: float, length: float | None = None):
    """[(t s, report)] of the ridge run freely (module docstring) for ``duration`` s, measured at
    t = 0 and every ``every`` s."""
    import models.ship_scene  # noqa: F401 (a ship scene's [ship] sections)
    from dem_core.config.assembly import ridge_simulation, ridge_world_builder
    from dem_core.config.scene import load_scene
    from dem_core.io.ridgefile import load_ridge
    from dem_core.ridge.measure import measure_profile
    scene = load_scene(scene_path)
    if length is not None:
        scene = dataclasses.replace(scene, ridge=dataclasses.replace(scene.ridge, length=length))
    ridge = load_ridge(ridge_path)
    builder, _ = ridge_world_builder(scene, ridge)
    world = builder.build()
    sim = ridge_simulation(scene, world, ridge)
    g = world.geometry      # the world's body frames (principal axes), not the file's

    def measured():
        state = sim.world.state()
        arrays = dict(position=state["position"], quaternion=state["quaternion"],
                      vertices=g.vertices, vert_offset=g.vert_offset, triangles=g.triangles,
                      tri_offset=g.tri_offset)
        return measure_profile(arrays, scene.ridge, scene.water.density).report

    rows = [(0.0, measured())]
    steps = max(1, int(round(every / sim.dt)))
    while sim.time < duration - 0.5 * sim.dt:
        sim.step(min(steps, max(1, int(round((duration - sim.time) / sim.dt)))))
        rows.append((sim.time, measured()))
    return rows


def _row(t: float, report: dict) -> dict:
    row = {"time": round(t, 4)}
    for key in FIGURES:
        row[key] = report[key]["error_pct"]
    row["rms_shape_error"] = report["rms_shape_error"]["achieved"]
    bands = report["fraction_in_target_by_depth"][-3:]
    row["lowest_bands"] = " ".join(f"{100 * a:.1f}-{100 * b:.1f}cm:"
                                   + ("-" if f is None else f"{f:.2f}") for a, b, f in bands)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ridge", type=Path, metavar="RIDGE.npz")
    parser.add_argument("scene", type=Path, metavar="SCENE.toml")
    parser.add_argument("--time", type=float, default=2.0, help="s run freely (default 2)")
    parser.add_argument("--every", type=float, default=0.5, help="s between measurements")
    parser.add_argument("--length", type=float, default=None,
                        help="m, the ridge length (an acceptance slice: 0.6)")
    parser.add_argument("-o", "--output", type=Path, default=None, help="CSV of the rows")
    args = parser.parse_args(argv)
    for name in ("time", "every"):
        value = getattr(args, name)
        if not (value > 0 and np.isfinite(value)):
            parser.error(f"--{name}: must be a number > 0 s, got {value!r}")
    if args.length is not None and not (args.length > 0 and np.isfinite(args.length)):
        parser.error(f"--length: must be a number > 0 m, got {args.length!r}")
    for path, what in ((args.ridge, "RIDGE.npz"), (args.scene, "SCENE.toml")):
        if not path.is_file():
            parser.error(f"{what}: no file {str(path)!r}")
    t0 = time.perf_counter()
    rows = [_row(t, rep) for t, rep in relax(args.ridge, args.scene, args.time, args.every,
                                               args.length)]
    print(f"{'t s':>6s} " + " ".join(f"{label:>8s}" for label in LABELS)
          + f" {'RMS':>6s}  ice fraction in the lowest bands of the target")
    for row in rows:
        print(f"{row['time']:6.2f} " + " ".join(
            "       -" if row[k] is None else f"{row[k]:+7.1f}%" for k in FIGURES)
            + f" {row['rms_shape_error']:5.1f}%  {row['lowest_bands']}")
    print(f"({time.perf_counter() - t0:.0f} s wall)")
    if args.output is not None:
        from dem_core.io.atomic import atomic_path
        with atomic_path(args.output) as tmp:
            with open(tmp, "w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
        print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
