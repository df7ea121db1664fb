"""The DEM engine: ties world state, broad phase, force kernels and integrator together.

Usage::

    from dem_core.world import WorldBuilder
    from dem_core.simulation import Simulation, SimulationParameters

    world = builder.build()
    sim = Simulation(world, SimulationParameters(frac=0.1, normal_damping=0.2),
                     effects=("gravity", "buoyancy", "drag", "damping", "friction",
                              "cohesion", "ridge_contact"))
    sim.set_structure_motion(0, position=cg, velocity=v)   # prescribed motion (per call)
    sim.step(100)                                           # 100 steps of sim.dt
    force, moment = sim.structure_wrench(0)                 # last step, N and N m
    force_mean, moment_mean = sim.structure_wrench(0, mean=True)   # mean over the last call

One step (see :mod:`dem_core.integrate` for the scheme) is a fixed handful of numba kernel calls;
no Python loop runs over bodies or contacts. Each kernel group's wall time is accumulated in
:attr:`Simulation.timers` (seconds by name); :meth:`time_shares` gives fractions.

Effects (names shared with :data:`dem_core.scene.EFFECTS`): ``gravity``, ``buoyancy``, ``drag``,
``damping`` (γ_n and γ_t; absent = both 0), ``cohesion`` (absent = Y_coh 0), ``friction``
(absent = μ 0, no tangential force), ``ridge_contact`` (contacts between structures and bodies;
absent = structures pass through). Body-body and body-plane normal contact is always on.
Component-level effects (level_ice, propeller, hydrostatics, open_water_resistance) are accepted
and ignored here: they are not DEM forces (the level ice is a plane the scene adds).
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numba as nb
import numpy as np

from . import broadphase as bp
from . import forces as fk
from .effects import DEM_EFFECTS as _DEM_EFFECTS
from .effects import EFFECTS as _EFFECT_REGISTRY
from .contact_law import ContactLaw
from .effects import check_effects
from .errors import SimulationError
from .geometry import update_world_geometry
from .integrate import (advance_planes_kernel, advance_structures_kernel, kick_drift_kernel,
                        kick_kernel, stable_time_step)
from .overlap import make_batch_scratch
from .sleep import SleepCriterion, SleepState, any_plane_moving, awake_lists, sleep_step_kernel
from .threads import thread_tuner
from .world import World

__all__ = ["Simulation", "SimulationParameters", "DEM_EFFECTS", "KNOWN_EFFECTS"]

STANDARD_GRAVITY = 9.80665  # m/s^2, the guard's reference acceleration when gravity is off

#: the effects this engine evaluates, and every effect name (dem_core.effects, the registry)
DEM_EFFECTS = _DEM_EFFECTS
KNOWN_EFFECTS = tuple(_EFFECT_REGISTRY)


@dataclass
class SimulationParameters:
    """Engine parameters (SI). Defaults follow Tables 8/10 of the source where it gives them.

    frac: time-step fraction, dt = frac·sqrt(m_min/k_max) (Tables 8, 10: 0.1).
    dt: explicit time step in s; None = the rule above.
    gravity: (3,) m/s^2. water_density kg/m^3. water_level m (z of the free surface).
    drag_coefficient: C_d of eq. 16 (Tables 8/10 "viscous damping coefficient" 2.0).
    normal_damping: γ_n (eq. 8, Tables 8/10: 0.2). tangential_damping: γ_t (eq. 13: 0.2).
    tangential_stiffness_ratio: Y_t / Y, the tangential spring k_t = Y_t·Lc (assumed 0.25).
    cohesion_modulus: Y_coh in Pa, F_coh = Y_coh·A0 (eq. 9).
    lc_factor, lc_fixed: characteristic length rule, see :mod:`dem_core.contact_law`.
    max_overlap_fraction: guard, a dynamic body's total overlap volume (all its contacts, bodies
        and planes) / its own volume, above which the run stops with SimulationError.
    verlet_skin: m, AABB inflation of the pair list; None = 0.1 x the median dynamic body
        volume-equivalent radius.
    domain_radius: m, guard: a dynamic body whose centroid gets farther than this (max-norm)
        from the scene centre stops the run with SimulationError ("outside the scene domain");
        None = 100 m + 10 x the scene size (:meth:`Simulation.domain`).
    max_speed: m/s, guard: a dynamic body whose fastest point |v| + |omega| r_bound exceeds this
        stops the run ("speed beyond the loads"); None = 20 x the largest speed any load of the
        scene can give (:meth:`Simulation.speed_limit`).
    broadphase: "grid" (cell list) or "sap" (sweep and prune with temporal coherence).
    sleep_speed: m/s, sleeping bodies (:mod:`dem_core.sleep`): a body slower than this whose
        loads could not give it this speed within sleep_steps steps, touching only such
        bodies, stops being simulated until disturbed; 0 = off (the default; bit-identical to
        an engine without sleeping).
    sleep_steps: consecutive quiet steps before a body sleeps, and the window T = sleep_steps
        dt of the load criterion.
    contact_reuse: -, contact reuse tolerance epsilon (accuracy knob,
        :func:`dem_core.forces.pair_contact_reuse_kernel`): a touching pair whose contact
        point moved (relative to each other) less than epsilon times the overlap's depth
        V/A0, and turned less than that over its contact patch, since its last exact
        intersection takes its overlap to first order from that intersection; 0 = off (the
        default; every touching pair intersected exactly at every step).
    n_chunks: static work chunks of the parallel contact kernels (None = 8 x threads); the
        results do not depend on it or on the thread schedule.
    threads: numba threads of the kernels; None = chosen by timing steps every few thousand
        steps (:mod:`dem_core.threads`; cores shared with other work), unless NUMBA_NUM_THREADS
        is set or the process lowered numba's count before (then that count). Results do not
        depend on it.
    """

    frac: float = 0.1
    dt: float | None = None
    gravity: tuple = (0.0, 0.0, -9.81)
    water_density: float = 1000.0
    water_level: float = 0.0
    drag_coefficient: float = 2.0
    normal_damping: float = 0.2
    tangential_damping: float = 0.2
    tangential_stiffness_ratio: float = 0.25
    cohesion_modulus: float = 0.0
    lc_factor: float = 4.0
    lc_fixed: float = 0.0
    max_overlap_fraction: float = 0.5
    verlet_skin: float | None = None
    domain_radius: float | None = None
    max_speed: float | None = None
    broadphase: str = "grid"
    sleep_speed: float = 0.0
    sleep_steps: int = 50
    contact_reuse: float = 0.0
    n_chunks: int | None = None
    threads: int | None = None

    def validate(self):
        def nonneg(name, low_open=False):
            v = getattr(self, name)
            ok = (isinstance(v, (int, float)) and math.isfinite(v)
                  and (v > 0 if low_open else v >= 0))
            if not ok:
                raise ValueError(f"{name}: must be a finite number {'>' if low_open else '>='} 0, "
                                 f"got {v!r}")
        if not (isinstance(self.frac, (int, float)) and 0.0 < self.frac <= 1.0):
            raise ValueError(f"frac: must be in (0, 1], got {self.frac!r}")
        if self.dt is not None:
            nonneg("dt", low_open=True)
        for name in ("water_density", "drag_coefficient", "normal_damping", "tangential_damping",
                     "tangential_stiffness_ratio", "cohesion_modulus", "lc_fixed"):
            nonneg(name)
        nonneg("lc_factor", low_open=True)
        nonneg("max_overlap_fraction", low_open=True)
        for name in ("verlet_skin", "domain_radius", "max_speed"):
            if getattr(self, name) is not None:
                nonneg(name, low_open=True)
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity: expected 3 finite numbers in m/s^2, got {self.gravity!r}")
        if not math.isfinite(self.water_level):
            raise ValueError("water_level: must be finite (m)")
        if self.broadphase not in ("grid", "sap"):
            raise ValueError(f"broadphase: must be 'grid' or 'sap', got {self.broadphase!r}")
        if not (math.isfinite(self.sleep_speed) and self.sleep_speed >= 0.0):
            raise ValueError(f"sleep_speed: must be finite and >= 0 m/s (0 = off), got "
                             f"{self.sleep_speed!r}")
        if not (isinstance(self.contact_reuse, (int, float))
                and math.isfinite(self.contact_reuse) and 0.0 <= self.contact_reuse <= 1.0):
            raise ValueError(f"contact_reuse: must be in [0, 1] (0 = off), got "
                             f"{self.contact_reuse!r}")
        if int(self.sleep_steps) != self.sleep_steps or self.sleep_steps < 1:
            raise ValueError(f"sleep_steps: must be an integer >= 1, got {self.sleep_steps!r}")
        if self.threads is not None and (int(self.threads) != self.threads
                                         or not 1 <= self.threads <= nb.config.NUMBA_NUM_THREADS):
            raise ValueError(f"threads: must be an integer in [1, "
                             f"{nb.config.NUMBA_NUM_THREADS}] (NUMBA_NUM_THREADS), got "
                             f"{self.threads!r}")
        if self.n_chunks is not None and (int(self.n_chunks) != self.n_chunks or self.n_chunks < 1):
            raise ValueError(f"n_chunks: must be an integer >= 1, got {self.n_chunks!r}")


class Simulation:
    """Explicit DEM time stepping of a :class:`~dem_core.world.World`.

    The World's arrays are the live state (read them, or use :meth:`save_state` /
    :meth:`restore_state`). ``time`` s and ``step_count`` advance with :meth:`step`.
    """

    def __init__(self, world: World, params: SimulationParameters | None = None,
                 effects=DEM_EFFECTS, *, allow_large: bool = False):
        self.world = world
        self.params = params if params is not None else SimulationParameters()
        self.params.validate()
        effects = check_effects(effects)
        self.effects = frozenset(effects)
        w = world
        g = w.geometry
        self.time = 0.0
        self.step_count = 0
        self.timers: dict[str, float] = {}
        self._gravity = np.asarray(self.params.gravity, dtype=float)
        self._dynamic = w.dynamic_bodies
        self._kinematic_ids = w.kinematic_bodies
        if self._dynamic.size == 0:
            raise ValueError("world: needs at least one dynamic body")
        #: the DEM kernels and contact-law terms the listed effects enable (the registry)
        self._kernels = frozenset(k for e in self.effects for k in _EFFECT_REGISTRY[e].dem)
        has = self._kernels.__contains__
        self._gamma_n = self.params.normal_damping if has("contact_law.damping") else 0.0
        self._gamma_t = self.params.tangential_damping if has("contact_law.damping") else 0.0
        self._cohesion = self.params.cohesion_modulus if has("contact_law.cohesion") else 0.0
        self._law = ContactLaw(*(float(v) for v in (
            self._gamma_n, self._gamma_t, self.params.tangential_stiffness_ratio,
            self._cohesion, self.params.lc_factor, self.params.lc_fixed)))
        self._friction = w.friction if has("contact_law.friction") else np.zeros_like(w.friction)
        self._plane_friction = (w.plane_friction if has("contact_law.friction")
                                else np.zeros_like(w.plane_friction))
        young_max = float(max(np.max(w.young), np.max(w.plane_young, initial=0.0)))
        d = self._dynamic
        rule_dt = stable_time_step(
            self.params.frac, 1.0 / w.inverse_mass[d], w.young[d], w.max_face_area[d],
            w.lc_radius[d], self.params.lc_factor, self.params.lc_fixed,
            self.params.tangential_stiffness_ratio, young_max,
            w.young[self._kinematic_ids], w.max_face_area[self._kinematic_ids],
            w.lc_radius[self._kinematic_ids])
        if self.params.dt is not None:
            # an explicit step beyond sqrt(m/k) of the stiffest contact (frac > 1) is unstable:
            # bodies tunnel through each other and through planes (issue 19)
            limit = rule_dt / self.params.frac
            if float(self.params.dt) > limit:
                raise ValueError(f"dt: {self.params.dt:g} s exceeds the stability limit "
                                 f"sqrt(m/k) = {limit:.4g} s of the stiffest contact (frac = 1); "
                                 f"use dt <= {limit:.4g} s or dt = None (the rule)")
        self.dt = float(self.params.dt) if self.params.dt is not None else rule_dt
        from .limits import check_time_step
        # the floor is on the stability limit sqrt(m/k) itself (the moduli and masses), not on
        # frac: a tiny frac is an accuracy knob the run's step count refuses, naming it
        check_time_step(rule_dt / self.params.frac, float(np.max(w.young[d])), young_max,
                        float(np.min(1.0 / w.inverse_mass[d])), allow_large=allow_large)
        self._skin = (self.params.verlet_skin if self.params.verlet_skin is not None
                      else 0.1 * float(np.median(w.lc_radius[d])))
        self._thread_tuner = None
        if self.params.threads is None:
            if nb.get_num_threads() == nb.config.NUMBA_NUM_THREADS:  # not lowered by the caller
                self._thread_tuner = thread_tuner()
        n_chunks = self.params.n_chunks or 8 * nb.get_num_threads()
        self._scratch = make_batch_scratch(g, n_chunks)
        (self.world_vertices, self.world_face_normal, self.world_face_d,
         self.world_aabb) = g.world_arrays()
        n = w.n_bodies
        n_p = w.plane_normal.shape[0]
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self._ext_force = np.zeros((n, 3))
        self._ext_torque = np.zeros((n, 3))
        self.sub_volume = np.zeros(n)
        self.sub_centroid = np.zeros((n, 3))
        self._plane_spring = np.zeros((d.size, n_p, 3))
        self._plane_body_force = np.zeros((d.size, n_p, 3))
        self._plane_overlap = np.zeros(n)
        n_s = w.struct_position.shape[0]
        self._struct_force = np.zeros((n_s, 3))
        self._struct_moment = np.zeros((n_s, 3))
        self._struct_force_sum = np.zeros((n_s, 3))
        self._struct_moment_sum = np.zeros((n_s, 3))
        self._sum_steps = 0
        self._inflated = np.zeros((n, 6))
        self._ref_position = np.zeros((n, 3))
        self._ref_quaternion = np.zeros((n, 4))
        self._sap = bp.SweepAndPrune()
        self.rebuild_count = 0
        self._sleep_speed = float(self.params.sleep_speed)
        self._contact_reuse = float(self.params.contact_reuse)
        self.sleeping = np.zeros(n, dtype=np.bool_)   # dynamic bodies asleep (dem_core.sleep)
        self._quiet = np.zeros(n, dtype=np.bool_)
        self._quiet_steps = np.zeros(n, dtype=np.int64)
        self._blocked = np.zeros(n, dtype=np.bool_)
        self._frozen_ext_force = np.zeros((n, 3))      # body loads of sleeping bodies
        self._frozen_ext_torque = np.zeros((n, 3))
        self._awake = self._dynamic
        self._awake_slots = np.arange(d.size, dtype=np.int64)
        self._all_bodies = np.arange(n, dtype=np.int64)
        self._is_dynamic = np.zeros(n, dtype=np.bool_)
        self._is_dynamic[d] = True
        # with bodies asleep, per-body kernels skip what cannot have changed (see
        # _update_awake_lists); these flags make the next evaluation cover every body
        self._geometry_all = True   # world geometry (after a state edit or restore)
        self._sums_all = True       # gather and guard (also after a pair list rebuild)
        # structure contact accounting (track_structure_contacts): off, no per-pair record
        self._track = False
        self._part_of_body = np.full(n, -1, dtype=np.int64)
        self._part_of_body[self._kinematic_ids] = np.arange(self._kinematic_ids.size)
        self._region_x = np.zeros(0)
        self._bottom_cos = math.cos(math.radians(45.0))
        self.part_area = np.zeros(self._kinematic_ids.size)
        self.region_force = np.zeros((2, 3))
        self.region_area = np.zeros(2)
        self._set_pairs(np.empty(0, np.int64), np.empty(0, np.int64))
        self._place_structures(0.0)
        self._forces_valid = False
        self._init_guard_limits()
        self._guard()      # a body far outside the scene or faster than any load: refuse now

    # ------------------------------------------------------------------ internals
    def _init_guard_limits(self):
        """The scene domain and the speed reference of the energy guard (issue 19).

        Scene size L (m): the larger of twice the interquartile range of the dynamic centroids
        (the widest axis; robust to up to a quarter of stray bodies) and the farthest kinematic
        body from their median (the structure's reach), at least 1 m. Domain: |x - median|_max <= 100 m + 10 L.
        Speed reference: the largest of sqrt(2 |g| L) (a free fall across the scene; standard
        gravity when the scene has none), the initial
        speeds of the dynamic bodies and the prescribed speeds of structures and planes (updated
        at every :meth:`step` call); the limit is 20 x that reference: elastic contact, buoyancy
        and drag cannot speed a body up beyond the energy the loads put in, so a faster body is
        the mark of an unstable step (dt too large, a deep initial overlap of stiff bodies)."""
        w = self.world
        g = w.geometry
        d = self._dynamic
        pos = w.position[d]
        self._domain_centre = np.ascontiguousarray(np.median(pos, axis=0))
        spread = 2.0 * float(np.max(np.percentile(pos, 75, axis=0)
                                    - np.percentile(pos, 25, axis=0)))
        k = self._kinematic_ids
        reach = 0.0
        if k.size:
            reach = float(np.max(np.max(np.abs(w.position[k] - self._domain_centre), axis=1)
                                 + g.bounding_radius[k]))
        size = max(spread, reach, 1.0)
        self.scene_size = size
        self._domain_radius = (float(self.params.domain_radius)
                               if self.params.domain_radius is not None else 100.0 + 10.0 * size)
        # without gravity the free fall of standard gravity still sets the reference: a world at
        # rest with no weight (pieces created overlapping in a dry, weightless test) must not
        # get a speed limit of 0 m/s
        gravity = (float(np.linalg.norm(self._gravity)) if "gravity" in self.effects
                   else STANDARD_GRAVITY)
        speed0 = float(np.max(np.linalg.norm(w.velocity[d], axis=1)
                              + g.bounding_radius[d] * np.linalg.norm(w.omega_body[d], axis=1)))
        self._speed_floor = max(math.sqrt(2.0 * gravity * size), speed0)
        self._struct_reach = 0.0
        if k.size:
            self._struct_reach = float(np.max(
                np.linalg.norm(w.position[k] - w.struct_position[w.body_struct[k]], axis=1)
                + g.bounding_radius[k]))
        self._speed_limit = self.speed_limit()

    def speed_limit(self) -> float:
        """m/s: the guard's speed limit now (params.max_speed, or 20 x the speed reference of
        :meth:`_init_guard_limits` with the current prescribed speeds)."""
        if self.params.max_speed is not None:
            return float(self.params.max_speed)
        w = self.world
        ref = self._speed_floor
        if w.struct_velocity.shape[0]:
            ref = max(ref, float(np.max(np.linalg.norm(w.struct_velocity, axis=1)
                                        + self._struct_reach
                                        * np.linalg.norm(w.struct_omega, axis=1))))
        if w.plane_velocity.shape[0]:
            ref = max(ref, float(np.max(np.linalg.norm(w.plane_velocity, axis=1))))
        return 20.0 * ref

    def domain(self) -> tuple[np.ndarray, float]:
        """(centre (3,) m, radius m): the guard's scene domain, a cube |x - centre|_max <= r."""
        return self._domain_centre.copy(), self._domain_radius
    def _tick(self, name, t0):
        t1 = _time.perf_counter()
        self.timers[name] = self.timers.get(name, 0.0) + (t1 - t0)
        return t1

    def _place_structures(self, dt):
        w = self.world
        advance_structures_kernel(w.struct_position, w.struct_quaternion, w.struct_velocity,
                                  w.struct_omega, dt,
                                  (w.body_struct, w.body_rel_position, w.body_rel_quaternion),
                                  self._kinematic_ids, self._body_arrays())

    def _set_pairs(self, pa, pb, old_keys=None, old_spring=None):
        n = self.world.n_bodies
        self.pair_a = np.ascontiguousarray(pa, dtype=np.int64)
        self.pair_b = np.ascontiguousarray(pb, dtype=np.int64)
        m = self.pair_a.size
        keys = self.pair_a * n + self.pair_b
        spring = np.zeros((m, 3))
        separator = np.full(m, -1, dtype=np.int64)
        axis = np.zeros((m, 3))
        reuse_geometry = np.zeros((m if self._contact_reuse > 0.0 else 0, 15))
        self._reused = np.zeros(reuse_geometry.shape[0], dtype=np.bool_)
        if old_keys is not None and old_keys.size and m:
            idx = np.searchsorted(old_keys, keys)
            idx_c = np.minimum(idx, old_keys.size - 1)
            hit = old_keys[idx_c] == keys
            spring[hit] = old_spring[idx_c[hit]]
            separator[hit] = self._pair_separator[idx_c[hit]]
            axis[hit] = self._pair_axis[idx_c[hit]]
            if self._contact_reuse > 0.0:
                reuse_geometry[hit] = self._reuse_geometry[idx_c[hit]]
        pair_force = np.zeros((m, 3))
        torque_a = np.zeros((m, 3))
        torque_b = np.zeros((m, 3))
        volume = np.zeros(m)
        if old_keys is not None and old_keys.size and m and self.sleeping.any():
            # pairs between sleeping bodies are not narrow-phased: keep their last results
            old = idx_c[hit]
            pair_force[hit] = self.pair_force[old]
            torque_a[hit] = self._pair_torque_a[old]
            torque_b[hit] = self._pair_torque_b[old]
            volume[hit] = self.pair_volume[old]
        self._pair_keys = keys
        self.pair_spring = spring
        self._pair_separator = separator  # speed-up caches only: results do not depend on them
        self._pair_axis = axis
        self._reuse_geometry = reuse_geometry   # contact reuse references (results depend on it)
        self.pair_force = pair_force
        self._pair_torque_a = torque_a
        self._pair_torque_b = torque_b
        self.pair_volume = volume
        self._pair_contact = np.zeros((m if self._track else 0, 7))
        self._struct_pairs = (np.flatnonzero(self.world.kinematic[self.pair_a]
                                             | self.world.kinematic[self.pair_b])
                              if self._track else np.zeros(0, dtype=np.int64))
        # CSR: each body's pairs in increasing pair index (fixed summation order)
        owner = np.concatenate([self.pair_a, self.pair_b])
        pidx = np.concatenate([np.arange(m), np.arange(m)]).astype(np.int64)
        order = np.lexsort((pidx, owner))
        self._body_pair_index = np.ascontiguousarray(pidx[order])
        offset = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(owner, minlength=n), out=offset[1:])
        self._body_pair_offset = offset
        self._sums_all = True
        self._update_awake_lists()

    def _update_awake_lists(self):
        """Awake bodies, their slots and the pairs to narrow-phase, after the sleep state or
        the pair list changed; and the bodies per-body kernels must visit: those that move
        (not asleep: world geometry, the rebuild test) and those whose summed loads can change
        (not asleep, or in a narrow-phased pair: gather, guard). A sleeping body in no such
        pair has kept its pose, its frozen body loads and its pairs' results since the last
        evaluation, so recomputing it would give the same bits (after a pair list rebuild its
        sums are redone once, in the new pair order: _sums_all)."""
        if self.sleeping.any():
            self._awake, self._awake_slots, self._active_pairs = awake_lists(
                self._dynamic, self.sleeping, self.pair_a, self.pair_b)
            self._moving = np.flatnonzero(~self.sleeping)
            changing = ~self.sleeping
            changing[self.pair_a[self._active_pairs]] = True
            changing[self.pair_b[self._active_pairs]] = True
            self._changing = np.flatnonzero(changing)
            self._changing_dynamic = np.flatnonzero(changing & self._is_dynamic)
        else:
            self._awake = self._dynamic
            self._awake_slots = np.arange(self._dynamic.size, dtype=np.int64)
            self._active_pairs = np.arange(self.pair_a.size, dtype=np.int64)
            self._moving = self._changing = self._all_bodies
            self._changing_dynamic = self._dynamic

    def _rebuild(self):
        w = self.world
        bp.inflate_aabb(self.world_aabb, self._skin, self._inflated)
        if self.params.broadphase == "grid":
            pa, pb = bp.grid_pairs(self._inflated, w.kinematic)
        else:
            pa, pb = self._sap(self._inflated, w.kinematic)
        if "pair_contact_kernel.structure" not in self._kernels and self._kinematic_ids.size:
            keep = ~(w.kinematic[pa] | w.kinematic[pb])
            pa, pb = pa[keep], pb[keep]
        self._set_pairs(pa, pb, self._pair_keys, self.pair_spring)
        self._ref_position[...] = w.position
        self._ref_quaternion[...] = w.quaternion
        self.rebuild_count += 1

    def _update_geometry(self):
        w = self.world
        g = w.geometry
        bodies = self._all_bodies if self._geometry_all else self._moving
        self._geometry_all = False
        update_world_geometry(bodies, w.position, w.quaternion, g.vert_offset, g.vertices,
                              g.face_offset, g.face_normal, g.face_d, self.world_vertices,
                              self.world_face_normal, self.world_face_d, self.world_aabb)

    def _body_arrays(self):
        """The bodies' state and material as the kernels' :class:`~dem_core.forces.BodyArrays`
        (built at each use: the world's arrays may be replaced, e.g. by a checkpoint)."""
        w = self.world
        return fk.BodyArrays(w.position, w.velocity, w.quaternion, w.omega_body, w.inverse_mass,
                             w.young, self._friction, w.lc_radius)

    def _compute_forces(self, t0, spring_dt):
        """Geometry, pair list, all enabled force kernels, gather; returns the timer clock.

        spring_dt s: the time over which the tangential springs integrate the current sliding
        velocity (eq. 11): dt after a drift, 0 when the forces of an unchanged state are
        re-evaluated (after set_plane, set_structure_motion, refresh, or at the first step), so
        the spring history advances once per step and not once per evaluation."""
        w = self.world
        g = w.geometry
        p = self.params
        self._update_geometry()
        t0 = self._tick("geometry", t0)
        if self.rebuild_count == 0 or bp.needs_rebuild(self._moving, w.position, w.quaternion,
                                                       self._ref_position, self._ref_quaternion,
                                                       g.bounding_radius, self._skin):
            self._rebuild()
        t0 = self._tick("broadphase", t0)
        poly_c, masks_c, words_c, flags_c = self._scratch
        d = self._awake
        polyhedra = fk.Polyhedra(self.world_vertices, self.world_face_normal, self.world_face_d,
                                 g.face_offset, g.loop_offset, g.loop_vertex, g.vert_offset)
        bodies = self._body_arrays()
        pairs = fk.PairArrays(self.pair_spring, self.pair_force, self._pair_torque_a,
                              self._pair_torque_b, self.pair_volume, self._pair_separator,
                              self._pair_axis, self._pair_contact)
        if self._awake.size == self._dynamic.size:
            self._ext_force.fill(0.0)
            self._ext_torque.fill(0.0)
        else:  # sleeping bodies keep their last body loads (zero rows for the awake ones)
            np.copyto(self._ext_force, self._frozen_ext_force)
            np.copyto(self._ext_torque, self._frozen_ext_torque)
        if "gravity_kernel" in self._kernels:
            fk.gravity_kernel(d, self._gravity, w.inverse_mass, self._ext_force)
        if "submersion_kernel" in self._kernels:
            fk.submersion_kernel(d, p.water_level, polyhedra, g.bounding_radius, w.volume,
                                 poly_c, w.position, self.sub_volume, self.sub_centroid)
        if "buoyancy_kernel" in self._kernels:
            fk.buoyancy_kernel(d, p.water_density, self._gravity, w.position, self.sub_volume,
                               self.sub_centroid, self._ext_force, self._ext_torque)
        if "drag_kernel" in self._kernels:
            fk.drag_kernel(d, p.water_density, p.drag_coefficient, w.mean_area, w.volume,
                           self.sub_volume, w.inertia, bodies, self.dt, self._ext_force,
                           self._ext_torque)
        t0 = self._tick("body_forces", t0)
        law = self._law
        if w.plane_normal.shape[0]:
            fk.plane_contact_kernel(
                self._dynamic, self._awake_slots,
                fk.PlaneArrays(w.plane_normal, w.plane_offset, w.plane_velocity, w.plane_young,
                               self._plane_friction, w.plane_active),
                polyhedra, g.bounding_radius, poly_c, bodies, law, spring_dt,
                fk.PlaneContactArrays(self._plane_spring, self._ext_force, self._ext_torque,
                                      self._plane_body_force, self._plane_overlap))
        t0 = self._tick("planes", t0)
        if self.pair_a.size:
            scratch = fk.OverlapScratch(poly_c, masks_c, words_c, flags_c)
            if self._contact_reuse > 0.0:
                fk.pair_contact_reuse_kernel(
                    self._active_pairs, self.pair_a, self.pair_b, polyhedra, self.world_aabb,
                    scratch, bodies, w.is_rubble, law, spring_dt, pairs,
                    fk.ContactReuse(self._reuse_geometry, self._reused, self._contact_reuse))
            else:
                fk.pair_contact_kernel(
                    self._active_pairs, self.pair_a, self.pair_b, polyhedra, self.world_aabb,
                    scratch, bodies, w.is_rubble, law, spring_dt, pairs)
        t0 = self._tick("contacts", t0)
        fk.gather_kernel(self._all_bodies if self._sums_all else self._changing,
                         self._body_pair_offset, self._body_pair_index, self.pair_a,
                         self.pair_force, self._pair_torque_a, self._pair_torque_b,
                         self._ext_force, self._ext_torque, self.force, self.torque)
        if self._struct_force.shape[0]:
            fk.structure_wrench_kernel(self._kinematic_ids, w.body_struct, w.struct_position,
                                       w.position, self.force, self.torque, self._struct_force,
                                       self._struct_moment, self._struct_force_sum,
                                       self._struct_moment_sum)
        if self._track:
            fk.structure_contact_kernel(self._struct_pairs, self.pair_a, self.pair_b, pairs,
                                        self._part_of_body, w.body_struct, w.struct_position,
                                        w.struct_quaternion, self._region_x, self._bottom_cos,
                                        fk.StructureLoads(self.part_area, self.region_force,
                                                          self.region_area))
        self._forces_valid = True
        return self._tick("gather", t0)

    def _guard(self):
        w = self.world
        bodies = self._dynamic if self._sums_all else self._changing_dynamic
        self._sums_all = False
        code, body, value = fk.guard_kernel(
            bodies, self._body_arrays(), self._body_pair_offset, self._body_pair_index,
            self.pair_volume, self._plane_overlap, w.volume, w.geometry.bounding_radius,
            fk.GuardLimits(self.params.max_overlap_fraction, self._domain_centre,
                           self._domain_radius, self._speed_limit))
        if code == 0:
            return
        if code == 3:
            x, y, z = w.position[body]
            raise SimulationError(body, self.time, "outside the scene domain",
                                  f"its centroid ({x:.4g}, {y:.4g}, {z:.4g}) m is {value:.3g} m "
                                  f"from the scene centre, limit {self._domain_radius:.4g} m "
                                  "(SimulationParameters.domain_radius)")
        if code == 4:
            raise SimulationError(body, self.time, "speed beyond the loads",
                                  f"{value:.4g} m/s, limit {self._speed_limit:.4g} m/s = 20 x the "
                                  "fastest free fall, initial or prescribed speed of the scene: "
                                  "an unstable step (time step too large, stiff deep overlap); "
                                  "SimulationParameters.max_speed overrides it")
        if code == 1:
            raise SimulationError(body, self.time, "non-finite state",
                                  "position, velocity, angular velocity or orientation is NaN/inf")
        raise SimulationError(body, self.time, "deep overlap",
                              f"its overlap with other bodies and planes is {value:.3g} of its "
                              f"volume, limit {self.params.max_overlap_fraction:g}")

    # ------------------------------------------------------------------ public API
    def step(self, n: int = 1, *, allow_large: bool = False):
        """Advance ``n`` steps of ``dt``. Raises SimulationError if the state goes bad. More
        than :data:`dem_core.limits.MAX_STEPS` steps in one call are refused (RunLimitError,
        before any step) unless ``allow_large``."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer, float)) \
                or not math.isfinite(n) or int(n) != n or n < 0:
            raise ValueError(f"n: must be an integer >= 0, got {n!r}")
        from .limits import check_step_count
        check_step_count(n, f"step(n = {n!r})", allow_large=allow_large)
        t0 = _time.perf_counter()
        if not self._forces_valid:
            t0 = self._compute_forces(t0, 0.0)
            self._guard()
        self._struct_force_sum.fill(0.0)
        self._struct_moment_sum.fill(0.0)
        self._sum_steps = 0
        self._speed_limit = self.speed_limit()
        sleeping_on = self._sleep_speed > 0.0
        tuner = self._thread_tuner
        saved_threads = nb.get_num_threads()
        if self.params.threads is not None:
            nb.set_num_threads(int(self.params.threads))
        try:
            self._step_loop(int(n), tuner, sleeping_on, t0)
        finally:
            if nb.get_num_threads() != saved_threads:
                nb.set_num_threads(saved_threads)

    def _step_loop(self, n, tuner, sleeping_on, t0):
        w = self.world
        dt = self.dt
        for _ in range(n):
            if tuner is not None:
                tuner.before_step()
            kick_drift_kernel(self._awake, w.position, w.quaternion, w.velocity, w.omega_body,
                              w.inverse_mass, w.inertia, self.force, self.torque, dt)
            if self._kinematic_ids.size:
                self._place_structures(dt)
            if w.plane_normal.shape[0]:
                advance_planes_kernel(w.plane_normal, w.plane_offset, w.plane_velocity, dt)
            t0 = self._tick("integrate", t0)
            t0 = self._compute_forces(t0, dt)
            if sleeping_on:
                self._update_sleep()
                t0 = self._tick("sleep", t0)
            kick_kernel(self._awake, w.quaternion, w.velocity, w.omega_body, w.inverse_mass,
                        w.inertia, self.force, self.torque, dt)
            t0 = self._tick("integrate", t0)
            self.time += dt
            self.step_count += 1
            self._sum_steps += 1
            self._guard()
            t0 = self._tick("guard", t0)
            if tuner is not None:
                tuner.after_step()

    def _update_sleep(self):
        """Sleep and wake decisions at the step's forces, before its closing kick
        (:mod:`dem_core.sleep`)."""
        w = self.world
        d = self._dynamic
        if any_plane_moving(w.plane_active, w.plane_velocity):
            if self.sleeping.any():  # a moving plane: nothing sleeps
                self.wake_all()
            self._quiet_steps[d] = 0
            return
        changed = sleep_step_kernel(
            d, self._body_arrays(), w.inertia, w.geometry.bounding_radius,
            (self.force, self.torque), (self._ext_force, self._ext_torque),
            (self.pair_a, self.pair_b, self.pair_volume), w.kinematic,
            SleepCriterion(self._sleep_speed, self.params.sleep_steps * self.dt,
                           int(self.params.sleep_steps)),
            SleepState(self._quiet, self._blocked, self.sleeping, self._quiet_steps,
                       self._frozen_ext_force, self._frozen_ext_torque))
        if changed:
            self._update_awake_lists()

    def wake_all(self):
        """Wake every sleeping body (e.g. after editing the state by hand)."""
        if self.sleeping.any():
            self.sleeping[...] = False
            self._frozen_ext_force.fill(0.0)
            self._frozen_ext_torque.fill(0.0)
            self._quiet_steps.fill(0)
            self._update_awake_lists()

    @property
    def reused_pair_count(self) -> int:
        """Pairs whose overlap the last force evaluation took from contact reuse (0 when
        ``contact_reuse`` is off)."""
        if not self._reused.size:
            return 0
        return int(np.count_nonzero(self._reused[self._active_pairs]))

    @property
    def reuse_reference_count(self) -> int:
        """Pairs holding a contact reuse reference (touching at their last exact overlap)."""
        return int(np.count_nonzero(self._reuse_geometry[:, 0] > 0.0))

    @property
    def sleeping_count(self) -> int:
        """Number of dynamic bodies asleep now."""
        return int(np.count_nonzero(self.sleeping))

    @property
    def narrow_phase_pair_count(self) -> int:
        """Candidate pairs the narrow phase evaluates at the next step (all but those between
        two sleeping bodies)."""
        return int(self._active_pairs.size)

    def refresh(self):
        """Recompute forces at the current state (call after editing state arrays by hand;
        done automatically after restore_state and set_structure_motion). Wakes every
        sleeping body: hand-edited bodies must not keep frozen loads."""
        self.wake_all()
        self._forces_valid = False
        self._geometry_all = self._sums_all = True

    def set_structure_motion(self, structure: int, *, position=None, orientation=None,
                             velocity=None, angular_velocity=None, refresh: bool = True):
        """Prescribe the pose (m, quaternion wxyz) and velocity (m/s, rad/s world frame) of a
        structure; its parts move with this velocity during the next step() call.

        refresh=False keeps the forces of the current state instead of re-evaluating them at the
        new pose and velocity: for a caller that steers a structure along a path one step at a
        time, whose new pose is where the last step ended (up to round-off), so the next step
        starts from the forces already computed there (one force evaluation per step, not two).
        """
        w = self.world
        if not 0 <= structure < w.struct_position.shape[0]:
            raise ValueError(f"structure: index in [0, {w.struct_position.shape[0]}), got "
                             f"{structure!r}")
        checked = []        # every value checked before any is set (no half-set pose)
        for name, value, target, size in (("position", position, w.struct_position, 3),
                                          ("orientation", orientation, w.struct_quaternion, 4),
                                          ("velocity", velocity, w.struct_velocity, 3),
                                          ("angular_velocity", angular_velocity, w.struct_omega,
                                           3)):
            if value is None:
                continue
            v = np.asarray(value, dtype=float).reshape(-1)
            if v.shape != (size,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name}: expected {size} finite numbers, got {value!r}")
            if size == 4:
                norm = float(np.linalg.norm(v))
                # a zero quaternion has no rotation: normalising it gave a NaN pose (issue 33)
                if not norm > 1e-12:
                    raise ValueError(f"orientation: a quaternion (w, x, y, z) of norm {norm:.3g} "
                                     f"has no rotation; give a non-zero one, e.g. (1, 0, 0, 0)")
                v = v / norm
            checked.append((target, v))
        for target, v in checked:
            target[structure] = v
        self._place_structures(0.0)
        if refresh:
            self._forces_valid = False

    def structure_wrench(self, structure: int, mean: bool = False):
        """(force (3,) N, moment (3,) N m about the structure's pose point, world axes) exerted
        by the bodies on the structure: at the last step, or with ``mean`` averaged over the
        steps of the last step() call."""
        if mean:
            k = max(self._sum_steps, 1)
            return (self._struct_force_sum[structure] / k).copy(), \
                (self._struct_moment_sum[structure] / k).copy()
        return self._struct_force[structure].copy(), self._struct_moment[structure].copy()

    # ------------------------------------------------------- where the bodies push (issue 31)
    def track_structure_contacts(self, region_x=(), bottom_angle_deg: float = 45.0):
        """Switch on the structure contact accounting: from the next force evaluation on, the
        pair kernels keep each pair's contact area, centroid and normal (the contact law's own,
        :func:`dem_core.forces._pair_result`), and a serial kernel over the pairs with a
        structure part (:func:`dem_core.forces.structure_contact_kernel`) sums per part the
        contact area (:attr:`part_area`, m^2) and per region the force on the structure and
        the area (:attr:`region_force` (R, 3) N, :attr:`region_area` (R,) m^2). Regions:
        ``region_x`` (m, increasing interior bounds along the structure frame's x axis) cut
        the structure into len(region_x) + 1 stations, each split into bottom (index 2 i: the
        contact normal within ``bottom_angle_deg`` of the structure's z axis) and side (2 i +
        1). Off (the default) the kernels write no record and the run is bit-for-bit the one
        without it; on, the forces are the same bits too (it only reads them). The per-part
        forces need no switch: :meth:`structure_part_loads`."""
        bounds = np.asarray(region_x, dtype=float).reshape(-1)
        if not (np.all(np.isfinite(bounds)) and np.all(np.diff(bounds) > 0)):
            raise ValueError(f"region_x: increasing finite bounds in m, got {region_x!r}")
        if not (math.isfinite(bottom_angle_deg) and 0.0 <= bottom_angle_deg <= 90.0):
            raise ValueError(f"bottom_angle_deg: in [0, 90] deg, got {bottom_angle_deg!r}")
        self._region_x = np.ascontiguousarray(bounds)
        self._bottom_cos = math.cos(math.radians(float(bottom_angle_deg)))
        n_regions = 2 * (bounds.size + 1)
        self.region_force = np.zeros((n_regions, 3))
        self.region_area = np.zeros(n_regions)
        if not self._track:
            self._track = True
            m = self.pair_a.size
            self._pair_contact = np.zeros((m, 7))
            self._struct_pairs = np.flatnonzero(self.world.kinematic[self.pair_a]
                                                | self.world.kinematic[self.pair_b])

    def structure_part_loads(self):
        """(force (K, 3) N, world axes, exerted by the bodies on each structure part; contact
        area (K,) m^2 of each part, zeros unless :meth:`track_structure_contacts` is on) at
        the last step; K = the structure parts in the order they were added. The forces
        are the ones :meth:`structure_wrench` sums (the gathered pair forces on each part)."""
        return self.force[self._kinematic_ids].copy(), self.part_area.copy()

    def structure_contacts(self) -> dict:
        """The touching body-structure pairs at the last step (needs
        :meth:`track_structure_contacts`): ``part`` (C,) structure part index (order added),
        ``point`` (C, 3) m world contact centroid, ``normal`` (C, 3) unit, out of the part
        (towards the body it touches), ``area`` (C,) m^2
        the contact law's overlap area, ``force`` (C, 3) N on the part, world axes."""
        if not self._track:
            raise RuntimeError("structure_contacts: call track_structure_contacts() first")
        sp = self._struct_pairs
        c = self._pair_contact[sp]
        touching = c[:, 0] > 0.0
        sp, c = sp[touching], c[touching]
        a, b = self.pair_a[sp], self.pair_b[sp]
        ka, kb = self._part_of_body[a], self._part_of_body[b]
        keep = ~((ka >= 0) & (kb >= 0))
        sp, c, ka, kb = sp[keep], c[keep], ka[keep], kb[keep]
        on_b = kb >= 0
        sign = np.where(on_b, 1.0, -1.0)
        return {"part": np.where(on_b, kb, ka), "point": c[:, 1:4],
                "normal": c[:, 4:7] * -sign[:, None],
                "area": c[:, 0], "force": self.pair_force[sp] * sign[:, None]}

    def plane_reactions(self) -> np.ndarray:
        """(P,3) N: force the bodies exert on each plane at the last step (minus the sum of the
        plane's contact forces on the bodies)."""
        return -self._plane_body_force.sum(axis=0)

    def set_plane(self, plane: int, *, velocity=None, active=None, offset=None):
        """Change a plane's prescribed velocity (m/s), active flag, or offset d (m)."""
        w = self.world
        if not 0 <= plane < w.plane_normal.shape[0]:
            raise ValueError(f"plane: index in [0, {w.plane_normal.shape[0]}), got {plane!r}")
        if velocity is not None:
            w.plane_velocity[plane] = np.asarray(velocity, dtype=float)
        if active is not None:
            w.plane_active[plane] = bool(active)
        if offset is not None:
            w.plane_offset[plane] = float(offset)
        self._forces_valid = False

    def set_friction(self, body_friction=None, plane_friction=None):
        """Change the friction coefficients μ (-) of the bodies and/or the planes.

        body_friction: a number (every body) or an array of shape (n_bodies,); plane_friction: a
        number (every plane) or an array of shape (n_planes,); None leaves that set unchanged.
        Values must be finite and >= 0; invalid input raises ValueError and changes nothing.
        The values are written into ``world.friction`` / ``world.plane_friction`` (the scene's
        coefficients; a body pair uses the smaller of its two, a plane contact the plane's). While the ``friction`` effect is off
        the engine keeps computing with μ = 0: the new values are stored but do not enable it.
        They take effect at the next force evaluation, i.e. from the next step on; the forces
        of the current state are not recomputed (call refresh() for that).
        """
        w = self.world
        updates = []
        for name, value, target in (("body_friction", body_friction, w.friction),
                                    ("plane_friction", plane_friction, w.plane_friction)):
            if value is None:
                continue
            if isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name}: expected a number or an array of {target.shape[0]} "
                                 f"numbers >= 0, got {value!r}")
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: expected a number or an array of {target.shape[0]} "
                                 f"numbers >= 0, got {value!r}") from None
            if arr.ndim == 0:
                arr = np.full(target.shape, float(arr))
            if arr.shape != target.shape:
                raise ValueError(f"{name}: expected a number or an array of shape "
                                 f"{target.shape}, got shape {arr.shape}")
            if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
                raise ValueError(f"{name}: friction coefficients must be finite and >= 0, got "
                                 f"min {np.min(arr) if arr.size else 0.0!r}")
            updates.append((target, arr))
        for target, arr in updates:
            target[...] = arr       # in place: the engine reads these arrays (effect on)

    @property
    def contact_count(self) -> int:
        """Body-body pairs with positive overlap plus body-plane contacts, at the last step."""
        return int(np.count_nonzero(self.pair_volume > 0.0)
                   + np.count_nonzero(np.any(self._plane_body_force != 0.0, axis=2)))

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the dynamic bodies, J (the sleeping
        ones are at rest: only the awake ones are summed)."""
        w = self.world
        return float(fk.kinetic_energy_kernel(self._awake, w.inverse_mass, w.velocity, w.inertia,
                                              w.omega_body))

    def contact_summary(self) -> tuple[int, float]:
        """(body pairs with positive overlap, largest pair overlap volume / the smaller body's
        volume) at the last step."""
        touching, largest = fk.contact_summary_kernel(self.pair_a, self.pair_b, self.pair_volume,
                                                      self.world.volume)
        return int(touching), float(largest)

    def potential_energy(self) -> dict:
        """Gravitational and hydrostatic potential energy of the dynamic bodies, J.

        gravity = -Σ m g·x; buoyancy = ρ_w Σ V_sub g·(c_b - water_level ẑ) (its derivative is
        minus the buoyant force). Contact elastic energy is not included (zero when no body
        overlaps)."""
        w = self.world
        g = w.geometry
        d = self._dynamic
        m = 1.0 / w.inverse_mass[d]
        out = {"gravity": float(-np.sum(m * (w.position[d] @ self._gravity)))}
        self._update_geometry()
        polyhedra = fk.Polyhedra(self.world_vertices, self.world_face_normal, self.world_face_d,
                                 g.face_offset, g.loop_offset, g.loop_vertex, g.vert_offset)
        fk.submersion_kernel(d, self.params.water_level, polyhedra, g.bounding_radius, w.volume,
                             self._scratch[0], w.position, self.sub_volume, self.sub_centroid)
        rel = self.sub_centroid[d].copy()
        rel[:, 2] -= self.params.water_level
        buoy = self.params.water_density * np.sum(self.sub_volume[d] * (rel @ self._gravity))
        out["buoyancy"] = float(buoy) if "buoyancy" in self.effects else 0.0
        return out

    def time_shares(self) -> dict:
        """Fraction of the accumulated kernel wall time per kernel group."""
        total = sum(self.timers.values())
        return {k: (v / total if total > 0 else 0.0) for k, v in self.timers.items()}

    def save_state(self) -> dict:
        """Everything needed to continue the run bit-for-bit: world state arrays, time, contact
        history (pair keys and tangential springs, plane springs). Plain arrays (np.savez)."""
        state = self.world.state()
        state.update(time=np.float64(self.time), step_count=np.int64(self.step_count),
                     pair_a=self.pair_a.copy(), pair_b=self.pair_b.copy(),
                     pair_spring=self.pair_spring.copy(), plane_spring=self._plane_spring.copy(),
                     ref_position=self._ref_position.copy(),
                     ref_quaternion=self._ref_quaternion.copy(), dt=np.float64(self.dt),
                     force=self.force.copy(), torque=self.torque.copy(),
                     forces_valid=np.bool_(self._forces_valid))
        if self._contact_reuse > 0.0:
            state.update(reuse_geometry=self._reuse_geometry.copy())
        if self._sleep_speed > 0.0:
            state.update(sleeping=self.sleeping.copy(), quiet_steps=self._quiet_steps.copy(),
                         frozen_ext_force=self._frozen_ext_force.copy(),
                         frozen_ext_torque=self._frozen_ext_torque.copy(),
                         pair_force=self.pair_force.copy(),
                         pair_torque_a=self._pair_torque_a.copy(),
                         pair_torque_b=self._pair_torque_b.copy(),
                         pair_volume=self.pair_volume.copy(),
                         plane_body_force=self._plane_body_force.copy(),
                         plane_overlap=self._plane_overlap.copy())
        return state

    def restore_state(self, state: dict):
        """Inverse of :meth:`save_state` (same world layout)."""
        self.world.set_state(state)
        self._geometry_all = self._sums_all = True
        self.time = float(state["time"])
        self.step_count = int(state["step_count"])
        self._set_pairs(np.asarray(state["pair_a"]), np.asarray(state["pair_b"]))
        self.pair_spring[...] = state["pair_spring"]
        self._plane_spring[...] = state["plane_spring"]
        self._ref_position[...] = state["ref_position"]
        self._ref_quaternion[...] = state["ref_quaternion"]
        if self._contact_reuse > 0.0 and "reuse_geometry" in state:
            self._reuse_geometry[...] = state["reuse_geometry"]
        self.rebuild_count = max(self.rebuild_count, 1)
        # the saved forces belong to the saved state: reuse them, so the tangential springs are
        # not advanced twice and the continuation is bit-for-bit
        self.force[...] = state["force"]
        self.torque[...] = state["torque"]
        self._forces_valid = bool(state["forces_valid"])
        self.sleeping[...] = False
        self._frozen_ext_force.fill(0.0)
        self._frozen_ext_torque.fill(0.0)
        self._quiet_steps.fill(0)
        if self._sleep_speed > 0.0 and "sleeping" in state:
            # the forces of pairs between sleeping bodies are not recomputed: restore them
            self.sleeping[...] = state["sleeping"]
            self._quiet_steps[...] = state["quiet_steps"]
            self._frozen_ext_force[...] = state["frozen_ext_force"]
            self._frozen_ext_torque[...] = state["frozen_ext_torque"]
            self.pair_force[...] = state["pair_force"]
            self._pair_torque_a[...] = state["pair_torque_a"]
            self._pair_torque_b[...] = state["pair_torque_b"]
            self.pair_volume[...] = state["pair_volume"]
            self._plane_body_force[...] = state["plane_body_force"]
            self._plane_overlap[...] = state["plane_overlap"]
        self._update_awake_lists()
