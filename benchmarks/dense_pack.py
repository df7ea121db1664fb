"""Throughput of the DEM engine on a dense, keel-like pack of rubble.

    python benchmarks/dense_pack.py --n 2000 --steps 200 [--dry] [--settle S] [--repeat 3]
        [--seed 0] [--layer-gap 0]

N rubble pieces (20 mm thick, dem_core.generate_rubble) are shelf-packed without overlap in a
box whose footprint grows with N (constant pack depth, so the cost per particle is comparable
across N), the layers face to face (--layer-gap m apart, default 0). Wet (default): the box is
full of water under a lid, the level-ice underside plane at z = 0; buoyancy presses the pieces
up into a dense pack 0.12 m (six layers) deep. --dry: the same pieces are dropped on the floor
of a dry box (gravity, walls, no water), packed 0.06 m (three layers) deep: dry, the pack
carries its full weight, ten times the net buoyancy of the wet pack, and with Table 8's soft
Y = 90.9 kPa six dry layers crush small pieces wedged under big tilted ones past the guard's
overlap limit (measured at N = 500, 1000 and 2000: stopped at t = 0.08-0.12 s; three layers
settle at N = 500 to 4000). --pack-depth overrides either. Source Table 8 ice parameters.

The settling (--settle seconds of simulated time; default 0.3 s wet: the pack has then about 2
touching pairs per piece, up from 1.5 as placed, 2.1 after 1 s; default 1 s dry: at 0.3 s the
dry pile is still falling, at 1 s it rests with 2.4 pairs per piece) and numba compilation are
excluded from the timing; then --repeat blocks of --steps steps of the packed state are timed.
Prints one JSON line with n, steps, wall_s and particle_steps_per_s of the median block (best
and worst too), contacts, and the per-kernel time shares.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

if __name__ == "__main__" and "--tuner" not in sys.argv:  # the figures are for 2 cores; never
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")  # change an importer's environment (numba
    # re-reads its config); --tuner leaves the count to dem_core.threads (NUMBA_NUM_THREADS unset)

import numba as nb  # noqa: E402

from dem_core import generate_rubble  # noqa: E402
from dem_core.engine.simulation import Simulation, SimulationParameters  # noqa: E402
from dem_core.engine.world import WorldBuilder  # noqa: E402

THICKNESS = 0.02          # m
ICE_DENSITY = 900.0       # kg/m^3, Table 8
YOUNG = 90900.0           # Pa, Table 8
FRICTION = 1.0            # Table 8
PACK_DEPTH = 0.12         # m of shelf-packed layers, wet pack
DRY_PACK_DEPTH = 0.06     # m, dry pack (see the module docstring)
GAP = 0.001               # m between neighbours in a layer at placement
SETTLE_WET = 0.3          # s of settling before the timing, wet pack
SETTLE_DRY = 1.0          # s, dry pack (see the module docstring)


def shelf_positions(aabb, side, z_first, dz, direction):
    """Place AABBs (n,3) row by row in a side x side footprint, layer after layer (no overlap).

    Layer k is at z_first + direction * k * dz. Returns centroid positions (n,3) — the rubble
    centroid is the origin of its AABB-centred frame only approximately, so the rows use the
    full AABB extents plus GAP as spacing."""
    n = len(aabb)
    pos = np.empty((n, 3))
    x = y = 0.0
    row_depth = 0.0
    layer = 0
    for i in range(n):
        w, l = aabb[i, 0] + GAP, aabb[i, 1] + GAP
        if x + w > side:
            x = 0.0
            y += row_depth
            row_depth = 0.0
        if y + l > side:
            x = y = 0.0
            row_depth = 0.0
            layer += 1
        pos[i] = (x + w / 2 - side / 2, y + l / 2 - side / 2, z_first + direction * layer * dz)
        x += w
        row_depth = max(row_depth, l)
    return pos


def default_pack_depth(dry):
    """m: DRY_PACK_DEPTH for the dry pack, PACK_DEPTH for the wet one (module docstring)."""
    return DRY_PACK_DEPTH if dry else PACK_DEPTH


def build(n, dry, seed, broadphase="grid", layer_gap=0.0, pack_depth=None):
    """The dense_pack scene as a Simulation (see the module docstring).

    layer_gap (m, >= 0): clearance added between consecutive shelf layers, which are then
    THICKNESS + layer_gap apart, and between the first layer and the floor (dry) or the
    level-ice underside (wet). The default 0 places the layers exactly face to face, touching
    each other and the floor / underside (dense_pack's own benchmark); a small gap avoids that
    degenerate start for codes whose polyhedra intersection cannot handle exactly coplanar
    touching faces (benchmarks/yade_compare.py).
    pack_depth (m, >= THICKNESS, None = PACK_DEPTH wet, DRY_PACK_DEPTH dry): depth of the
    shelf-packed layers; the footprint follows from it."""
    if not layer_gap >= 0.0:
        raise ValueError(f"layer_gap must be >= 0, got {layer_gap!r}")
    if pack_depth is None:
        pack_depth = default_pack_depth(dry)
    if not (np.isfinite(pack_depth) and pack_depth >= THICKNESS):
        raise ValueError(f"pack_depth must be a finite depth >= {THICKNESS} m, got {pack_depth!r}")
    rubble = generate_rubble(n, THICKNESS, seed=seed)
    footprint = np.sum(rubble.aabb[:, 0] * rubble.aabb[:, 1]) * (THICKNESS + GAP) / pack_depth
    side = float(np.sqrt(footprint / 0.7))  # shelf packing fills ~70 % of each layer
    # the AABB of a centred piece is not centred on the centroid: shift by the AABB centre
    centre = np.array([0.5 * (rubble.flat_vertices[a:b].min(0) + rubble.flat_vertices[a:b].max(0))
                       for a, b in zip(rubble.vert_offset[:-1], rubble.vert_offset[1:])])
    # layer_gap = 0: layers placed face to face (touching), the pack is dense from the start;
    # layer_gap > 0: every layer (the first one too, off the floor / underside) that far apart
    dz = THICKNESS + layer_gap
    z_first = THICKNESS / 2 + layer_gap
    if dry:
        pos = shelf_positions(rubble.aabb, side, z_first, dz, +1.0)
    else:
        pos = shelf_positions(rubble.aabb, side, -z_first, dz, -1.0)
    pos -= centre
    wb = WorldBuilder()
    wb.add_rubble(rubble, pos, density=ICE_DENSITY, young_modulus=YOUNG, friction=FRICTION)
    if dry:
        wb.add_plane(normal=(0, 0, 1), point=(0, 0, 0), young_modulus=YOUNG, friction=FRICTION)
    else:
        wb.add_plane(normal=(0, 0, -1), point=(0, 0, 0), young_modulus=YOUNG, friction=FRICTION)
        wb.add_plane(normal=(0, 0, 1), point=(0, 0, -2.0), young_modulus=YOUNG,
                     friction=FRICTION)
    half = side / 2 + 0.01
    for nx, ny in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        wb.add_plane(normal=(nx, ny, 0), point=(-nx * half, -ny * half, 0),
                     young_modulus=YOUNG, friction=FRICTION)
    world = wb.build()
    effects = ("gravity", "damping", "friction", "cohesion") if dry else \
        ("gravity", "buoyancy", "drag", "damping", "friction", "cohesion")
    params = SimulationParameters(frac=0.1, normal_damping=0.2, tangential_damping=0.2,
                                  drag_coefficient=2.0, cohesion_modulus=1e-4 * YOUNG,
                                  broadphase=broadphase)
    return Simulation(world, params, effects=effects)


def time_broadphases(sim, repeats=10):
    """Wall time (ms) of one pair-list build on the current inflated AABBs, per method (the
    sweep and prune is warm: its order from the previous call is reused, as in a run)."""
    from dem_core.engine import broadphase as bp

    aabb = sim._inflated
    passive = sim.world.kinematic
    sap = bp.SweepAndPrune()
    out = {}
    methods = (("grid", lambda: bp.grid_pairs(aabb, passive)), ("sap", lambda: sap(aabb, passive)))
    for name, fn in methods:
        fn()
        t0 = time.perf_counter()
        for _ in range(repeats):
            pa, _ = fn()
        out[name] = round(1e3 * (time.perf_counter() - t0) / repeats, 3)
        out[name + "_pairs"] = int(pa.size)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="number of rubble pieces (>= 2)")
    ap.add_argument("--steps", type=int, default=200, help="timed steps (>= 1)")
    ap.add_argument("--settle", type=float, default=None,
                    help=f"settling time, s (untimed; default {SETTLE_WET} wet, {SETTLE_DRY} dry)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed blocks of --steps steps each; the median block is reported "
                         "(best and worst too: this VM's speed drifts by up to +-20 %% "
                         "within minutes)")
    ap.add_argument("--dry", action="store_true", help="dry box, pieces dropped on the floor")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layer-gap", type=float, default=0.0,
                    help="m between shelf layers (and the first layer and floor/underside)")
    ap.add_argument("--pack-depth", type=float, default=None,
                    help=f"m of shelf-packed layers (default {PACK_DEPTH} wet, {DRY_PACK_DEPTH} "
                         "dry; >= the 0.02 m thickness)")
    ap.add_argument("--alternate-threads", default=None, metavar="N1,N2,...",
                    help="time the --repeat blocks at each listed thread count in turn on the "
                         "same state (e.g. 2,1: one block at 2 threads, one at 1, ...), so the "
                         "counts see the same pack and the same VM drift; reports each count's "
                         "median rate")
    ap.add_argument("--tuner", action="store_true",
                    help="leave the thread count to the engine's tuner (dem_core.engine.threads; "
                         "needs NUMBA_NUM_THREADS unset) instead of 2 threads")
    ap.add_argument("--broadphase", choices=("grid", "sap"), default="grid",
                    help="broad-phase method used by the run (both are timed at the end)")
    args = ap.parse_args(argv)
    if (args.n < 2 or args.steps < 1 or not (args.settle is None or args.settle >= 0)
            or not args.layer_gap >= 0
            or args.repeat < 1
            or not (args.pack_depth is None or args.pack_depth >= THICKNESS)):
        ap.error("need --n >= 2, --steps >= 1, --settle >= 0, --layer-gap >= 0, --repeat >= 1, "
                 f"--pack-depth >= {THICKNESS}")
    counts = None
    if args.alternate_threads:
        try:
            counts = [int(c) for c in args.alternate_threads.split(",")]
        except ValueError:
            counts = []
        if not counts or min(counts) < 1 or max(counts) > nb.config.NUMBA_NUM_THREADS:
            ap.error(f"--alternate-threads: thread counts between 1 and "
                     f"{nb.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS), comma-separated")
    t_build = time.perf_counter()
    pack_depth = args.pack_depth if args.pack_depth is not None else default_pack_depth(args.dry)
    sim = build(args.n, args.dry, args.seed, args.broadphase, layer_gap=args.layer_gap,
                pack_depth=pack_depth)
    t_build = time.perf_counter() - t_build
    t0 = time.perf_counter()
    sim.step(2)  # compile / load the kernels
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    settle = args.settle if args.settle is not None else (SETTLE_DRY if args.dry else SETTLE_WET)
    sim.step(max(int(settle / sim.dt), 0))
    t_settle = time.perf_counter() - t0
    sim.timers.clear()
    rebuilds0 = sim.rebuild_count
    walls = []
    by_count = {c: [] for c in counts or ()}
    for _ in range(args.repeat):
        for c in counts or (None,):
            if c is not None:
                nb.set_num_threads(c)
            t0 = time.perf_counter()
            sim.step(args.steps)
            (by_count[c] if c is not None else walls).append(time.perf_counter() - t0)
    if counts:
        walls = [w for ws in by_count.values() for w in ws]
    wall = float(np.median(walls))
    out = {
        "n": args.n,
        "steps": args.steps,
        "repeat": args.repeat,
        "wall_s": round(wall, 4),
        "particle_steps_per_s": round(args.n * args.steps / wall),
        "particle_steps_per_s_best": round(args.n * args.steps / min(walls)),
        "particle_steps_per_s_worst": round(args.n * args.steps / max(walls)),
        "contacts": sim.contact_count,
        "candidate_pairs": int(sim.pair_a.size),
        "rebuilds": sim.rebuild_count - rebuilds0,
        "dt": sim.dt,
        "kinetic_energy_J": sim.kinetic_energy(),
        "dry": args.dry,
        "pack_depth": pack_depth,
        "build_s": round(t_build, 2),
        "compile_s": round(t_compile, 2),
        "settle": settle,
        "settle_s": round(t_settle, 2),
        "shares": {k: round(v, 3) for k, v in sorted(sim.time_shares().items())},
        "broadphase_ms": time_broadphases(sim),
    }
    if counts:  # per thread count, blocks interleaved on the same state
        out["particle_steps_per_s_by_threads"] = {
            str(c): round(args.n * args.steps / float(np.median(ws))) for c, ws in by_count.items()}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
