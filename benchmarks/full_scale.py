"""Cost of a full-scale step (issue 14, "measure first"): a built ridge with its structure
moving through it, timed per DEM step.

For a ship scene the hull moves at the scene's initial velocity from a pose ``--advance`` m past
the scene's initial position (in the rubble); for a punch scene the punch descends at its speed
from ``--advance`` m below its start height. Prints one JSON line: ms per step, touching pairs,
pairs in the Verlet list (tested by the narrow phase), the share of each kernel group, how the
last step settled the listed pairs (boxes apart, a cached separating face, a separating axis
where no face separates, touching: the exact intersection, apart after the full test), and the
share of rubble bodies that moved less than ``--still`` m over the timed steps (candidates for
sleeping) and whose speed stayed below ``--still-speed`` m/s. ``--sleep-speed V`` turns
sleeping on (:mod:`dem_core.engine.sleep`) and adds the share of pieces asleep at the end and the
narrow-phased share of the pair list; give it with ``--warmup`` steps enough for the ridge to
fall asleep (the sleep window is 50 steps), and compare the ms per step with a run without.

``--checkpoint CKPT`` (punch scenes) starts from the state of a real punch run part way down
(`ridge punch --checkpoint CKPT`), the rubble as that run left it.

Usage::

    python benchmarks/full_scale.py scenes/ship_ridge.toml --ridge ridge_ship.npz --steps 400
    python benchmarks/full_scale.py scenes/punch_180.toml --ridge punch_180.npz --advance 0.05
    python benchmarks/full_scale.py scenes/punch_180.toml --ridge punch_180.npz \
        --checkpoint punch_ckpt.npz --sleep-speed 0.003 --warmup 200
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def _ship_simulation(scene, ridge, advance):
    from fmu_ridge.ridge_element import RidgeForceElement
    element = RidgeForceElement.from_scene(scene, ridge, sleep_speed=scene.ridge.sleep_speed,
                                           contact_reuse=scene.ridge.contact_reuse)
    x0, y0, z0 = scene.ship.initial_position
    vx = scene.ship.initial_velocity[0]
    element.set_inputs(hull__x=x0 + advance, hull__y=y0, hull__z=z0, hull__vx=vx)
    element.initialize(0.0)
    sim = element.sim
    sim.set_structure_motion(element.structure, velocity=(vx, 0.0, 0.0))
    return sim


def _punch_simulation(scene, ridge, advance):
    from dem_core.config.assembly import ridge_simulation
    from dem_core.punch import _punch_world, punch_schedule
    schedule = punch_schedule(scene, ridge)
    world, structure, _, _ = _punch_world(scene, ridge, schedule)
    sim = ridge_simulation(scene, world, ridge)
    pos = world.struct_position[structure].copy()
    pos[2] -= advance
    sim.set_structure_motion(structure, position=pos)
    return sim


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", type=Path)
    parser.add_argument("--ridge", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=300, help="timed DEM steps")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    parser.add_argument("--advance", type=float, default=0.3,
                        help="m the structure starts past its scene start (into the rubble)")
    parser.add_argument("--still", type=float, default=1e-4,
                        help="m: a body that moved less over the timed steps counts as still")
    parser.add_argument("--still-speed", type=float, default=1e-3, help="m/s, see --still")
    parser.add_argument("--preroll", type=float, default=0.0,
                        help="s: move the structure at its speed this long before the warm-up "
                             "(from --advance), so it is in the rubble with the rubble pushed "
                             "aside, not placed onto it")
    parser.add_argument("--sleep-speed", type=float, default=None,
                        help="m/s: sleeping on with this threshold (default: the scene's)")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="punch scenes: start from the state in this `ridge punch "
                             "--checkpoint` file (a real run, part way down) instead of "
                             "--advance/--preroll; its run's frac and sleep settings need not "
                             "be this run's (sleeping starts with every piece awake)")
    parser.add_argument("--contact-reuse", type=float, default=None,
                        help="contact reuse tolerance (default: the scene's ridge.contact_reuse)")
    args = parser.parse_args(argv)
    import dataclasses

    from dem_core.io.ridgefile import load_ridge
    from dem_core.config.scene import load_scene
    scene = load_scene(args.scene)
    if args.sleep_speed is not None:
        scene = dataclasses.replace(scene, ridge=dataclasses.replace(
            scene.ridge, sleep_speed=args.sleep_speed))
    if args.contact_reuse is not None:
        scene = dataclasses.replace(scene, ridge=dataclasses.replace(
            scene.ridge, contact_reuse=args.contact_reuse))
    ridge = load_ridge(args.ridge)
    if args.checkpoint is not None and scene.kind != "punch":
        parser.error("--checkpoint: punch scenes only (a ship run: --advance and --preroll)")
    sim = (_ship_simulation if scene.kind == "ship" else _punch_simulation)(
        scene, ridge, 0.0 if args.checkpoint is not None else args.advance)
    if args.checkpoint is not None:
        from dem_core.io.checkpoint import read_checkpoint
        state, _ = read_checkpoint(args.checkpoint, "punch")
        sim.restore_state(state)
    if args.preroll > 0.0:
        sim.step(int(round(args.preroll / sim.dt)))
    sim.step(args.warmup)
    w = sim.world
    dyn = w.dynamic_bodies
    start = w.position[dyn].copy()
    max_speed = np.zeros(dyn.size)
    sim.timers.clear()
    touching = []
    wall = time.perf_counter()
    for _ in range(args.steps):
        sim.step(1)
        touching.append(int(np.count_nonzero(sim.pair_volume > 0.0)))
        max_speed = np.maximum(max_speed, np.linalg.norm(w.velocity[dyn], axis=1))
    wall = time.perf_counter() - wall
    moved = np.linalg.norm(w.position[dyn] - start, axis=1)
    still = (moved < args.still) & (max_speed < args.still_speed)
    # how the last step settled the pairs of the list: boxes apart, a cached separating face,
    # touching (the exact intersection), or apart after the full test (no face separates them)
    aabb, pa, pb = sim.world_aabb, sim.pair_a, sim.pair_b
    boxes_meet = np.all((aabb[pa, :3] <= aabb[pb, 3:]) & (aabb[pb, :3] <= aabb[pa, 3:]), axis=1)
    apart = sim.pair_volume <= 0.0
    no_face = boxes_meet & apart & (sim._pair_separator < 0)
    axis = np.any(sim._pair_axis != 0.0, axis=1)
    settled_by = dict(boxes_apart=int(np.sum(~boxes_meet)),
                      separating_face=int(np.sum(boxes_meet & apart & (sim._pair_separator >= 0))),
                      separating_axis=int(np.sum(no_face & axis)),
                      touching=int(np.sum(~apart)),
                      full_test_apart=int(np.sum(no_face & ~axis)))
    where = {}
    if scene.kind == "punch":   # the base's depth below the waterline, m (as the punch CSV's)
        from dem_core.punch import punch_schedule
        schedule = punch_schedule(scene, ridge)
        offset = 0.0 if args.checkpoint is not None else args.advance
        where = dict(base_depth_m=round(offset - schedule.base_z(sim.time), 4))
    print(json.dumps(dict(
        scene=scene.name, pieces=int(dyn.size), dt=sim.dt, steps=args.steps,
        structure_time_s=round(sim.time, 4), **where,
        threads=int(os.environ.get("NUMBA_NUM_THREADS", "0")) or None,
        ms_per_step=round(1e3 * wall / args.steps, 3),
        particle_steps_per_s=round(dyn.size * args.steps / wall),
        touching_pairs=round(float(np.mean(touching)), 1),
        pairs_in_list=int(sim.pair_a.size),
        pairs_settled_by=settled_by,
        kernel_shares={k: round(v, 4) for k, v in sim.time_shares().items()},
        still_share=round(float(np.mean(still)), 4),
        sleep_speed=sim.params.sleep_speed, contact_reuse=sim.params.contact_reuse,
        reuse_share=round(sim.reuse_reference_count / max(sim.pair_a.size, 1), 4),
        asleep_share=round(sim.sleeping_count / dyn.size, 4),
        narrow_phased_share=round(sim.narrow_phase_pair_count / max(sim.pair_a.size, 1), 4),
        moved_median_m=float(np.median(moved)))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
