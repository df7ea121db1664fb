"""The DEM engine's state, grouped in a few records (issue 30 part 6).

:class:`dem_core.engine.simulation.Simulation` is this state plus the ordered force terms of
:mod:`dem_core.engine.force_terms`. Each record holds one concern's arrays:

- :class:`BodySets`: which bodies are dynamic or structure parts (fixed for a world);
- :class:`ActiveSets`: the bodies and pairs the kernels visit now (they shrink while bodies
  sleep, :mod:`dem_core.engine.sleep`), and the flags that make the next evaluation visit all;
- :class:`BodyLoads`: net loads and the body loads (gravity, water, planes) of each body;
- :class:`Shapes`: the bodies' world-frame geometry and the narrow phase's scratch;
- :class:`PairList`: the broad phase's candidate pairs with their contact history and results;
- :class:`BroadPhase`: the Verlet list's skin, reference poses and candidate search;
- :class:`StructureLoads`: what the bodies exert on the structures (wrench, per part, region);
- :class:`Guard`: the energy guard's domain and speed limit, and its check.

Records only hold arrays and rebuild them; the numba kernels are those of
:mod:`dem_core.engine.forces`, :mod:`dem_core.engine.broadphase` and :mod:`dem_core.engine.geometry`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dem_core.engine import broadphase as bp
from dem_core.engine import forces as fk
from dem_core.engine.errors import SimulationError
from dem_core.engine.sleep import awake_lists

__all__ = ["BodySets", "ActiveSets", "BodyLoads", "Shapes", "PairList", "BroadPhase",
           "StructureLoads", "Guard"]


@dataclass(eq=False)
class BodySets:
    """dynamic, kinematic (structure parts), all (B,) int64 body indices; is_dynamic (B,) bool;
    part_of_body (B,) the structure part index of each body (-1: not a part)."""
    dynamic: np.ndarray
    kinematic: np.ndarray
    all: np.ndarray
    is_dynamic: np.ndarray
    part_of_body: np.ndarray

    @classmethod
    def of(cls, world) -> "BodySets":
        n = world.n_bodies
        dynamic, kinematic = world.dynamic_bodies, world.kinematic_bodies
        is_dynamic = np.zeros(n, dtype=np.bool_)
        is_dynamic[dynamic] = True
        part_of_body = np.full(n, -1, dtype=np.int64)
        part_of_body[kinematic] = np.arange(kinematic.size)
        return cls(dynamic, kinematic, np.arange(n, dtype=np.int64), is_dynamic, part_of_body)


@dataclass(eq=False)
class ActiveSets:
    """The bodies and pairs the kernels visit: awake (dynamic, not asleep) and their slots in
    the dynamic list; active_pairs (pairs not between two sleeping bodies, narrow-phased);
    moving (not asleep: world geometry, rebuild test); changing (whose summed loads can change:
    gather), changing_dynamic (guard). geometry_all / sums_all: the next evaluation covers every
    body (after a state edit or restore / a pair list rebuild)."""
    awake: np.ndarray
    slots: np.ndarray
    active_pairs: np.ndarray
    moving: np.ndarray
    changing: np.ndarray
    changing_dynamic: np.ndarray
    geometry_all: bool = True
    sums_all: bool = True

    @classmethod
    def all_awake(cls, bodies: BodySets) -> "ActiveSets":
        d = bodies.dynamic
        return cls(d, np.arange(d.size, dtype=np.int64), np.zeros(0, dtype=np.int64),
                   bodies.all, bodies.all, d)

    def update(self, bodies: BodySets, sleeping, pair_a, pair_b):
        """After the sleep state or the pair list changed. A sleeping body in no narrow-phased
        pair has kept its pose, its frozen body loads and its pairs' results since the last
        evaluation, so recomputing it would give the same bits."""
        if sleeping.any():
            self.awake, self.slots, self.active_pairs = awake_lists(
                bodies.dynamic, sleeping, pair_a, pair_b)
            self.moving = np.flatnonzero(~sleeping)
            changing = ~sleeping
            changing[pair_a[self.active_pairs]] = True
            changing[pair_b[self.active_pairs]] = True
            self.changing = np.flatnonzero(changing)
            self.changing_dynamic = np.flatnonzero(changing & bodies.is_dynamic)
        else:
            self.awake = bodies.dynamic
            self.slots = np.arange(bodies.dynamic.size, dtype=np.int64)
            self.active_pairs = np.arange(pair_a.size, dtype=np.int64)
            self.moving = self.changing = bodies.all
            self.changing_dynamic = bodies.dynamic


@dataclass(eq=False)
class BodyLoads:
    """(B, 3) each: force, torque the net loads (N, N m, torque in body axes as the kernels
    use it); ext_force, ext_torque the body loads (gravity, water, planes) before the pair
    forces are gathered."""
    force: np.ndarray
    torque: np.ndarray
    ext_force: np.ndarray
    ext_torque: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "BodyLoads":
        return cls(*(np.zeros((n, 3)) for _ in range(4)))


@dataclass(eq=False)
class Shapes:
    """The bodies' world-frame shapes (updated in place by dem_core.engine.geometry): vertices,
    face_normal, face_d, aabb; polyhedra the kernels' view of them with the world's
    topology; scratch the narrow phase's per-chunk buffers (dem_core.engine.overlap)."""
    vertices: np.ndarray
    face_normal: np.ndarray
    face_d: np.ndarray
    aabb: np.ndarray
    polyhedra: fk.Polyhedra
    scratch: tuple

    @classmethod
    def of(cls, geometry, scratch) -> "Shapes":
        vertices, face_normal, face_d, aabb = geometry.world_arrays()
        g = geometry
        return cls(vertices, face_normal, face_d, aabb,
                   fk.Polyhedra(vertices, face_normal, face_d, g.face_offset, g.loop_offset,
                                g.loop_vertex, g.vert_offset), scratch)


@dataclass(eq=False)
class PairList:
    """The candidate pairs a < b (M,) of the broad phase, keys a n + b; arrays the kernels'
    :class:`~dem_core.engine.forces.PairArrays` (tangential springs, forces, overlap volumes,
    speed-up caches, the structure contact record when tracked); reuse_geometry (M, 15) the
    contact reuse references (M = 0 with reuse off), reused (M,) bool; struct_pairs the pairs
    with a structure part (tracked only); index, offset the CSR of each body's pairs in
    increasing pair index (the fixed summation order of the gather)."""
    a: np.ndarray
    b: np.ndarray
    keys: np.ndarray
    arrays: fk.PairArrays
    reuse_geometry: np.ndarray
    reused: np.ndarray
    struct_pairs: np.ndarray
    index: np.ndarray
    offset: np.ndarray

    @classmethod
    def build(cls, pa, pb, n: int, old: "PairList | None", *, reuse: bool, track: bool,
              kinematic, keep_results: bool) -> "PairList":
        """The pair list (pa, pb) over n bodies; pairs also in ``old`` keep their contact
        history (springs, caches, reuse references) and with ``keep_results`` (bodies asleep:
        pairs between sleeping bodies are not narrow-phased) their last results."""
        a = np.ascontiguousarray(pa, dtype=np.int64)
        b = np.ascontiguousarray(pb, dtype=np.int64)
        m = a.size
        keys = a * n + b
        spring, axis = np.zeros((m, 3)), np.zeros((m, 3))
        separator = np.full(m, -1, dtype=np.int64)
        reuse_geometry = np.zeros((m if reuse else 0, 15))
        reused = np.zeros(reuse_geometry.shape[0], dtype=np.bool_)
        force, torque_a, torque_b, volume = (np.zeros((m, 3)), np.zeros((m, 3)),
                                             np.zeros((m, 3)), np.zeros(m))
        if old is not None and old.keys.size and m:
            idx = np.searchsorted(old.keys, keys)
            idx_c = np.minimum(idx, old.keys.size - 1)
            hit = old.keys[idx_c] == keys
            was = idx_c[hit]
            spring[hit] = old.arrays.spring[was]
            separator[hit] = old.arrays.separator[was]
            axis[hit] = old.arrays.axis[was]
            if reuse:
                reuse_geometry[hit] = old.reuse_geometry[was]
            if keep_results:
                force[hit] = old.arrays.force[was]
                torque_a[hit] = old.arrays.torque_a[was]
                torque_b[hit] = old.arrays.torque_b[was]
                volume[hit] = old.arrays.volume[was]
        contact = np.zeros((m if track else 0, 7))
        struct_pairs = (np.flatnonzero(kinematic[a] | kinematic[b]) if track
                        else np.zeros(0, dtype=np.int64))
        owner = np.concatenate([a, b])
        pidx = np.concatenate([np.arange(m), np.arange(m)]).astype(np.int64)
        order = np.lexsort((pidx, owner))
        offset = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(owner, minlength=n), out=offset[1:])
        arrays = fk.PairArrays(spring, force, torque_a, torque_b, volume, separator, axis,
                               contact)
        return cls(a, b, keys, arrays, reuse_geometry, reused, struct_pairs,
                   np.ascontiguousarray(pidx[order]), offset)

    def start_tracking(self, kinematic):
        """Give the pairs a structure contact record (track_structure_contacts)."""
        self.arrays = self.arrays._replace(contact=np.zeros((self.a.size, 7)))
        self.struct_pairs = np.flatnonzero(kinematic[self.a] | kinematic[self.b])


class BroadPhase:
    """The Verlet pair list's search: AABBs inflated by ``skin`` (m), rebuilt once a body moved
    or turned farther than the skin allows from its pose at the last rebuild (ref_position,
    ref_quaternion); ``method`` "grid" or "sap"; ``structures``: keep the pairs with a structure
    part (the ridge_contact effect)."""

    def __init__(self, n: int, skin: float, method: str, structures: bool):
        self.skin = skin
        self.method = method
        self.structures = structures
        self.inflated = np.zeros((n, 6))
        self.ref_position = np.zeros((n, 3))
        self.ref_quaternion = np.zeros((n, 4))
        self.sap = bp.SweepAndPrune()
        self.rebuild_count = 0

    def due(self, moving, world) -> bool:
        """Whether the pair list must be rebuilt now (never built, or a body moved too far)."""
        return self.rebuild_count == 0 or bp.needs_rebuild(
            moving, world.position, world.quaternion, self.ref_position, self.ref_quaternion,
            world.geometry.bounding_radius, self.skin)

    def candidates(self, aabb, world):
        """(pair_a, pair_b) of the new list; the current poses become the references."""
        bp.inflate_aabb(aabb, self.skin, self.inflated)
        if self.method == "grid":
            pa, pb = bp.grid_pairs(self.inflated, world.kinematic)
        else:
            pa, pb = self.sap(self.inflated, world.kinematic)
        if not self.structures and world.kinematic_bodies.size:
            keep = ~(world.kinematic[pa] | world.kinematic[pb])
            pa, pb = pa[keep], pb[keep]
        self.ref_position[...] = world.position
        self.ref_quaternion[...] = world.quaternion
        self.rebuild_count += 1
        return pa, pb


class StructureLoads:
    """What the bodies exert on the S structures: force, moment (S, 3) at the last step and
    their sums over the steps of the current step() call (sum_steps of them); with tracking
    (track_structure_contacts) the contact area per part (part_area (K,) m^2) and per region
    the force and area (region_force (R, 3), region_area (R,)), regions cut at region_x along
    the structure frame's x axis, bottom where the normal is within acos(bottom_cos) of z."""

    def __init__(self, n_structures: int, n_parts: int):
        self.force = np.zeros((n_structures, 3))
        self.moment = np.zeros((n_structures, 3))
        self.force_sum = np.zeros((n_structures, 3))
        self.moment_sum = np.zeros((n_structures, 3))
        self.sum_steps = 0
        self.track = False
        self.region_x = np.zeros(0)
        self.bottom_cos = math.cos(math.radians(45.0))
        self.part_area = np.zeros(n_parts)
        self.region_force = np.zeros((2, 3))
        self.region_area = np.zeros(2)

    def start_sums(self):
        self.force_sum.fill(0.0)
        self.moment_sum.fill(0.0)
        self.sum_steps = 0

    def wrench(self, structure: int, mean: bool):
        """(force (3,), moment (3,)) of the structure: last step, or the mean over the sums."""
        if mean:
            k = max(self.sum_steps, 1)
            return ((self.force_sum[structure] / k).copy(),
                    (self.moment_sum[structure] / k).copy())
        return self.force[structure].copy(), self.moment[structure].copy()

    def track_regions(self, region_x, bottom_angle_deg: float) -> bool:
        """Checked regions, zeroed region sums, tracking on; returns whether it just turned
        on (the pair list then needs its contact record)."""
        bounds = np.asarray(region_x, dtype=float).reshape(-1)
        if not (np.all(np.isfinite(bounds)) and np.all(np.diff(bounds) > 0)):
            raise ValueError(f"region_x: increasing finite bounds in m, got {region_x!r}")
        if not (math.isfinite(bottom_angle_deg) and 0.0 <= bottom_angle_deg <= 90.0):
            raise ValueError(f"bottom_angle_deg: in [0, 90] deg, got {bottom_angle_deg!r}")
        self.region_x = np.ascontiguousarray(bounds)
        self.bottom_cos = math.cos(math.radians(float(bottom_angle_deg)))
        n_regions = 2 * (bounds.size + 1)
        self.region_force = np.zeros((n_regions, 3))
        self.region_area = np.zeros(n_regions)
        started, self.track = not self.track, True
        return started

    @staticmethod
    def contacts(pairs: PairList, part_of_body) -> dict:
        """The touching body-structure pairs of the tracked record
        (:meth:`dem_core.engine.simulation.Simulation.structure_contacts`)."""
        sp = pairs.struct_pairs
        c = pairs.arrays.contact[sp]
        touching = c[:, 0] > 0.0
        sp, c = sp[touching], c[touching]
        ka, kb = part_of_body[pairs.a[sp]], part_of_body[pairs.b[sp]]
        keep = ~((ka >= 0) & (kb >= 0))
        sp, c, ka, kb = sp[keep], c[keep], ka[keep], kb[keep]
        on_b = kb >= 0
        sign = np.where(on_b, 1.0, -1.0)
        return {"part": np.where(on_b, kb, ka), "point": c[:, 1:4],
                "normal": c[:, 4:7] * -sign[:, None],
                "area": c[:, 0], "force": pairs.arrays.force[sp] * sign[:, None]}


class Guard:
    """The energy guard's limits (issue 19) and its check of the dynamic bodies.

    Scene size L (m): the larger of twice the interquartile range of the dynamic centroids
    (the widest axis; robust to up to a quarter of stray bodies) and the farthest kinematic
    body from their median (the structure's reach), at least 1 m. Domain: |x - median|_max <=
    100 m + 10 L. Speed reference: the largest of sqrt(2 |g| L) (a free fall across the scene;
    ``gravity`` m/s^2, standard gravity when the scene has none), the initial speeds of the
    dynamic bodies and the prescribed speeds of structures and planes (updated at every step()
    call); the limit is 20 x that reference: elastic contact, buoyancy and drag cannot speed a
    body up beyond the energy the loads put in, so a faster body is the mark of an unstable
    step (dt too large, a deep initial overlap of stiff bodies)."""

    def __init__(self, world, params, gravity: float):
        g = world.geometry
        d, k = world.dynamic_bodies, world.kinematic_bodies
        pos = world.position[d]
        self.params = params
        self.centre = np.ascontiguousarray(np.median(pos, axis=0))
        spread = 2.0 * float(np.max(np.percentile(pos, 75, axis=0)
                                    - np.percentile(pos, 25, axis=0)))
        reach = 0.0
        if k.size:
            reach = float(np.max(np.max(np.abs(world.position[k] - self.centre), axis=1)
                                 + g.bounding_radius[k]))
        self.scene_size = max(spread, reach, 1.0)
        self.radius = (float(params.domain_radius) if params.domain_radius is not None
                       else 100.0 + 10.0 * self.scene_size)
        speed0 = float(np.max(np.linalg.norm(world.velocity[d], axis=1)
                              + g.bounding_radius[d] * np.linalg.norm(world.omega_body[d],
                                                                      axis=1)))
        self.speed_floor = max(math.sqrt(2.0 * gravity * self.scene_size), speed0)
        self.struct_reach = 0.0
        if k.size:
            self.struct_reach = float(np.max(
                np.linalg.norm(world.position[k] - world.struct_position[world.body_struct[k]],
                               axis=1) + g.bounding_radius[k]))
        self.speed = self.speed_limit(world)

    def speed_limit(self, world) -> float:
        """m/s: params.max_speed, or 20 x the speed reference with the current prescribed
        speeds of the structures and planes."""
        if self.params.max_speed is not None:
            return float(self.params.max_speed)
        ref = self.speed_floor
        if world.struct_velocity.shape[0]:
            ref = max(ref, float(np.max(np.linalg.norm(world.struct_velocity, axis=1)
                                        + self.struct_reach
                                        * np.linalg.norm(world.struct_omega, axis=1))))
        if world.plane_velocity.shape[0]:
            ref = max(ref, float(np.max(np.linalg.norm(world.plane_velocity, axis=1))))
        return 20.0 * ref

    def check(self, bodies, world, body_arrays, pairs: PairList, plane_overlap, time: float):
        """SimulationError naming the first of ``bodies`` that is non-finite, overlaps too
        deeply, left the domain or is faster than the limit; None when all are sound."""
        code, body, value = fk.guard_kernel(
            bodies, body_arrays, pairs.offset, pairs.index, pairs.arrays.volume, plane_overlap,
            world.volume, world.geometry.bounding_radius,
            fk.GuardLimits(self.params.max_overlap_fraction, self.centre, self.radius,
                           self.speed))
        if code == 0:
            return
        if code == 3:
            x, y, z = world.position[body]
            raise SimulationError(body, time, "outside the scene domain",
                                  f"its centroid ({x:.4g}, {y:.4g}, {z:.4g}) m is {value:.3g} m "
                                  f"from the scene centre, limit {self.radius:.4g} m "
                                  "(SimulationParameters.domain_radius)")
        if code == 4:
            raise SimulationError(body, time, "speed beyond the loads",
                                  f"{value:.4g} m/s, limit {self.speed:.4g} m/s = 20 x the "
                                  "fastest free fall, initial or prescribed speed of the scene: "
                                  "an unstable step (time step too large, stiff deep overlap); "
                                  "SimulationParameters.max_speed overrides it")
        if code == 1:
            raise SimulationError(body, time, "non-finite state",
                                  "position, velocity, angular velocity or orientation is NaN/inf")
        raise SimulationError(body, time, "deep overlap",
                              f"its overlap with other bodies and planes is {value:.3g} of its "
                              f"volume, limit {self.params.max_overlap_fraction:g}")
