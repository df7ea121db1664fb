"""Ridge creation (source study §4.1): rubble placed on a grid, floated up against the level ice,
compacted by two auxiliary planes to the trapezoid keel profile; the result is a ridge file.

In parts (the procedure is described where it is done):

- :mod:`dem_core.ridge.profile`: the rubble of a creation, its grid placement (steps 1-2) and the
  achieved profile measured on a built ridge (keel depth, widths, porosity; measured figures);
- :mod:`dem_core.ridge.creation`: the creation loop (steps 3-6: planes, float-up, compaction,
  reversal) as a state dataclass and a step function;
- :mod:`dem_core.config.assembly`: the scene-to-engine assembly shared with the punch and ship runs
  (engine parameters, effects, static planes, the rubble world);
- :mod:`dem_core.ridge.measure`: the achieved profile measured again from the pieces' vertices
  alone, independent of the creation's statistics (metadata ``profile``; ``ridge inspect``).

This module drives the loop (:func:`build_ridge`: progress, VTK frames, checkpoints, Ctrl-C) and
writes the ridge file; it keeps the names other modules import from it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

# re-exported: modules, tests and the CLI import these names from here (their homes: assembly,
# ridge_creation, ridge_profile)
from dem_core.config.assembly import (TimeStepWarning, add_static_planes, cohesion_modulus,  # noqa: F401
                                      dem_effects, simulation_parameters, warn_sliver)
from dem_core.ridge.creation import (_STALL_TIME, _report_expected_end, creation_checkpoint,  # noqa: F401
                                     creation_done, creation_init, creation_restore, creation_stats,
                                     creation_step, mould_planned_end)
from dem_core.io.atomic import json_clean as _json_clean
from dem_core.ridge.profile import (ORIENTATIONS, creation_rubble, grid_placement,  # noqa: F401
                                    ridge_profile_statistics)
from dem_core.io.ridgefile import save_ridge
from dem_core.config.scene import Scene
from dem_core.engine.world import World

__all__ = ["RidgeBuild", "build_ridge", "grid_placement", "measured_profile", "ridge_arrays",
           "ridge_profile_statistics", "simulation_parameters", "save_built_ridge",
           "ORIENTATIONS"]


@dataclass
class RidgeBuild:
    """Outcome of :func:`build_ridge`: the live ``world`` / ``sim`` and the figures."""

    world: World
    sim: object
    stats: dict
    metadata: dict
    arrays: dict = field(default_factory=dict)


def build_ridge(scene: Scene, *, seed: int | None = None, orientation: str = "aligned",
                max_time: float | None = None, progress=None, vtk_series=None,
                vtk_every: int = 0, n_particles: int | None = None, log=None,
                checkpoint=None, checkpoint_interval: float = 600.0,
                allow_large: bool = False) -> RidgeBuild:
    """Run the ridge creation of ``scene`` (module docstring); returns a :class:`RidgeBuild`.

    seed: overrides scene.seed (rubble shapes and random orientations). max_time s: overrides
    creation.max_time. progress: a :class:`ridge_cli.progress.SimulationProgress` (or None).
    vtk_series: a :class:`dem_core.io.vtk.VtkSeries` written every ``vtk_every`` steps (0 = never).
    n_particles: override of the particle count (tests); None = scene.particle_count().
    log: optional callable(str) told about each phase change.
    checkpoint: path of a checkpoint file (:mod:`dem_core.io.checkpoint`): if it exists the
    creation continues from it (bit for bit the same run; CheckpointError if it belongs to other
    inputs); the state is saved there every ``checkpoint_interval`` s of wall time. The caller
    removes it once the ridge file is written.
    allow_large: lift the limits of :mod:`dem_core.engine.limits` (pieces, steps, memory), which
    otherwise refuse a creation that cannot finish or fit (RunLimitError, before allocating).
    Inside :func:`dem_core.engine.limits.deferred_interrupt`, Ctrl-C stops the creation at the next
    check (every few steps) with :class:`dem_core.engine.limits.RunInterrupted`, after saving the
    checkpoint when one is asked for. Non-finite profile statistics raise SimulationError.
    """
    from dem_core.io.checkpoint import LongRun, fingerprint

    wall_start = time.perf_counter()
    creation, state = creation_init(scene, seed=seed, orientation=orientation, max_time=max_time,
                                    n_particles=n_particles, allow_large=allow_large, log=log)
    c, r = scene.creation, scene.ridge
    key = None if checkpoint is None else fingerprint(
        "ridge build", scene, creation.seed, orientation, creation.max_time, n_particles)
    long_run = LongRun(checkpoint, "ridge build", key, checkpoint_interval,
                       save_state=lambda: (creation.sim.save_state(), creation_checkpoint(
                           creation, state, long_run.wall_time())), wall_start=wall_start)
    saved = long_run.resume()
    resumed = saved is not None
    if resumed:
        state = creation_restore(creation, *saved)
        if progress is not None and hasattr(progress, "continued_from"):
            progress.continued_from(creation.sim.time, creation.sim.step_count)
        if log:
            log(f"t = {creation.sim.time:.3f} s: continuing from checkpoint {checkpoint} "
                f"(phase {state.phase})")
    closing_seen = None     # (t, distance) of this process's first compaction check (progress)
    frames = vtk_series is not None and vtk_every > 0

    def write_vtk():
        if vtk_series is None:
            return
        g = creation.world.geometry
        vtk_series.write_frame(creation.sim.time, particles=dict(
            vertices=g.vertices, vert_offset=g.vert_offset, triangles=g.triangles,
            tri_offset=g.tri_offset, position=creation.world.position, quaternion=creation.world.quaternion,
            velocity=creation.world.velocity))

    def observe(state):      # after the engine steps, before the phase check
        if frames and creation.sim.step_count % vtk_every == 0 and creation.sim.step_count != state.last_vtk:
            write_vtk()
            state.last_vtk = creation.sim.step_count
        if progress is not None:
            progress.update(creation.sim.time, creation.sim.step_count)

    if not resumed:
        write_vtk()
    while not creation_done(creation, state):
        cap = vtk_every - creation.sim.step_count % vtk_every if frames else 0
        state = creation_step(creation, state, step_cap=cap, observe=observe)
        if state.terminated_by is not None:
            break
        if (progress is not None and hasattr(progress, "expect_end")
                and state.phase in ("grow", "settle")):
            progress.expect_end(mould_planned_end(scene))
        elif progress is not None and hasattr(progress, "expect_end"):
            closing_seen = _report_expected_end(progress, state.phase, creation.sim.time, state.t_reverse,
                                                c.reversal_duration,
                                                creation.waterline_distance(),
                                                r.width_waterline, 2.0 * c.plane_speed,
                                                closing_seen, state.t_stalled,
                                                state.t_fill)
        long_run.check(creation.sim.time)
    if state.terminated_by is None:
        long_run.save()   # a short creation: a rerun accepting it finishes at once
    creation.set_friction(1.0)
    if vtk_series is not None and state.last_vtk != creation.sim.step_count:
        write_vtk()

    stats = creation_stats(creation, state, long_run.wall_time())
    metadata = dict(scene=scene.name, seed=int(creation.seed), creation=_json_clean(stats),
                    scene_settings=_json_clean(scene.to_dict()))
    result = RidgeBuild(world=creation.world, sim=creation.sim, stats=stats, metadata=metadata)
    result.arrays = ridge_arrays(creation.world, creation.sim, creation.rubble)
    metadata["profile"] = measured_profile(result.arrays, scene, log=log)
    return result


def measured_profile(arrays, scene: Scene, log=None) -> dict:
    """The achieved profile measured from the pieces' vertices (:mod:`dem_core.ridge.measure`,
    independent of the creation's statistics), JSON-ready, for the ridge file's metadata
    (``profile``); a measurement that fails is recorded as ``{"error": ...}`` so the built ridge
    is still written."""
    from dem_core.ridge.measure import measure_ridge
    try:
        return _json_clean(measure_ridge(arrays, scene).report)
    except (ValueError, ArithmeticError, IndexError, MemoryError) as exc:
        if log:
            log(f"the profile measurement failed: {type(exc).__name__}: {exc}")
        return {"error": f"{type(exc).__name__}: {exc}"}


def ridge_arrays(world: World, sim, rubble=None) -> dict:
    """The ridge-file arrays (dem_core.io.ridgefile.REQUIRED_ARRAYS + some optional) of the rubble."""
    idx = np.flatnonzero(world.is_rubble)
    if idx.size != world.n_bodies or not np.array_equal(idx, np.arange(idx.size)):
        raise ValueError("world: a ridge file holds rubble only, bodies 0..N-1")
    g = world.geometry
    mass = 1.0 / world.inverse_mass[idx]
    arrays = dict(
        position=world.position.copy(), quaternion=world.quaternion.copy(),
        velocity=world.velocity.copy(), angular_velocity=world.omega_world(),
        mass=mass, inertia=world.inertia.copy(), vert_offset=g.vert_offset.copy(),
        vertices=g.vertices.copy(), tri_offset=g.tri_offset.copy(),
        triangles=g.triangles.copy(), density=world.density.copy(),
        young_modulus=world.young.copy())
    if sim is not None and sim.step_count > 0:   # forces of the last step's state
        arrays["acceleration"] = sim.force[idx] / mass[:, None]
    if sim is not None and sim.bonds is not None:   # the intact freeze bonds
        body_a, body_b, point_a, point_b, area, rotation = sim.bond_points()
        arrays.update(bond_body=np.stack([body_a, body_b], axis=1),
                      bond_point=np.stack([point_a, point_b], axis=1), bond_area=area,
                      bond_rotation=rotation)
    if rubble is not None:
        arrays["n_edges"] = np.asarray(rubble.n_edges, dtype=np.int64)
        arrays["aabb"] = np.asarray(rubble.aabb, dtype=float)
    return arrays


def save_built_ridge(path, build: RidgeBuild):
    """Write ``build`` as a ridge file (atomic); returns the path."""
    return save_ridge(path, build.arrays, build.metadata)
