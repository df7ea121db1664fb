"""The DEM engine: ties world state, broad phase, force kernels and integrator together.

Usage::

    from dem_core.engine.world import WorldBuilder
    from dem_core.engine.simulation import Simulation, SimulationParameters

    world = builder.build()
    sim = Simulation(world, SimulationParameters(frac=0.1, normal_damping=0.2),
                     effects=("gravity", "buoyancy", "drag", "damping", "friction",
                              "cohesion", "ridge_contact"))
    sim.set_structure_motion(0, position=cg, velocity=v)   # prescribed motion (per call)
    sim.step(100)                                           # 100 steps of sim.dt
    force, moment = sim.structure_wrench(0)                 # last step, N and N m
    force_mean, moment_mean = sim.structure_wrench(0, mean=True)   # mean over the last call

One step (see :mod:`dem_core.engine.integrate` for the scheme) is a fixed handful of numba kernel calls;
no Python loop runs over bodies or contacts. The engine is its state (the records of
:mod:`dem_core.engine.engine_state`) plus an ordered tuple of force terms (:mod:`dem_core.engine.force_terms`),
one per force an enabled effect switches on; an effect not listed builds no term. Each kernel
group's and each term's wall time is accumulated in :attr:`Simulation.timers` (seconds by
name); :meth:`time_shares` gives fractions.

Effects (names shared with :data:`dem_core.config.scene.EFFECTS`): ``gravity``, ``buoyancy``, ``drag``,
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

from dem_core.engine import forces as fk
from dem_core.engine.effects import DEM_EFFECTS as _DEM_EFFECTS
from dem_core.engine.effects import EFFECTS as _EFFECT_REGISTRY
from dem_core.engine.effects import check_effects, dem_kernels
from dem_core.engine.engine_state import (ActiveSets, BodyLoads, BodySets, BroadPhase, Guard, PairList, Shapes,
                                          StructureLoads)
from dem_core.engine.force_terms import (Evaluation, PlaneContactTerm, Submersion, build_force_terms,
                                         contact_setup)
from dem_core.engine.geometry import update_world_geometry
from dem_core.engine.integrate import (advance_planes_kernel, advance_structures_kernel, kick_drift_kernel,
                                       kick_kernel, stable_time_step)
from dem_core.engine.bonds import BondArrays, BondTerm, bond_world_state, bonds_from_points
from dem_core.engine.overlap import make_batch_scratch, overlap_batch_kernel
from dem_core.engine.sleep import Sleep
from dem_core.engine.threads import thread_tuner
from dem_core.engine.world import World

__all__ = ["Simulation", "SimulationParameters", "DEM_EFFECTS", "KNOWN_EFFECTS"]

STANDARD_GRAVITY = 9.80665  # m/s^2, the guard's reference acceleration when gravity is off

#: the effects this engine evaluates, and every effect name (dem_core.engine.effects, the registry)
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
    lc_factor, lc_fixed: characteristic length rule, see :mod:`dem_core.engine.contact_law`.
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
    sleep_speed: m/s, sleeping bodies (:mod:`dem_core.engine.sleep`): a body slower than this whose
        loads could not give it this speed within sleep_steps steps, touching only such
        bodies, stops being simulated until disturbed; 0 = off (the default; bit-identical to
        an engine without sleeping).
    sleep_steps: consecutive quiet steps before a body sleeps, and the window T = sleep_steps
        dt of the load criterion.
    contact_reuse: -, contact reuse tolerance epsilon (accuracy knob,
        :func:`dem_core.engine.forces.pair_contact_reuse_kernel`): a touching pair whose contact
        point moved (relative to each other) less than epsilon times the overlap's depth
        V/A0, and turned less than that over its contact patch, since its last exact
        intersection takes its overlap to first order from that intersection; 0 = off (the
        default; every touching pair intersected exactly at every step).
    n_chunks: static work chunks of the parallel contact kernels (None = 8 x threads); the
        results do not depend on it or on the thread schedule.
    threads: numba threads of the kernels; None = chosen by timing steps every few thousand
        steps (:mod:`dem_core.engine.threads`; cores shared with other work), unless NUMBA_NUM_THREADS
        is set or the process lowered numba's count before (then that count). Results do not
        depend on it.
    bond_strength: Pa, σ_b of the freeze bonds (effect ``freeze_bonds``,
        :mod:`dem_core.engine.bonds`): a bond breaks when its spring force exceeds σ_b x its area.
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
    bond_strength: float = 0.0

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
                     "tangential_stiffness_ratio", "cohesion_modulus", "lc_fixed",
                     "bond_strength"):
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
    """Explicit DEM time stepping of a :class:`~dem_core.engine.world.World`.

    The World's arrays are the live state (read them, or use :meth:`save_state` /
    :meth:`restore_state`). ``time`` s and ``step_count`` advance with :meth:`step`.

    The engine is its state, grouped in the records of :mod:`dem_core.engine.engine_state`, plus the
    ordered force terms (:mod:`dem_core.engine.force_terms`) the listed effects switch on; a force
    evaluation applies the terms in order, then gathers the pair forces onto the bodies.
    """

    def __init__(self, world: World, params: SimulationParameters | None = None,
                 effects=DEM_EFFECTS, *, allow_large: bool = False):
        self.world = world
        self.params = params if params is not None else SimulationParameters()
        self.params.validate()
        self.effects = frozenset(check_effects(effects))
        w = world
        self.time = 0.0
        self.step_count = 0
        self.timers: dict[str, float] = {}
        self._gravity = np.asarray(self.params.gravity, dtype=float)
        if w.dynamic_bodies.size == 0:
            raise ValueError("world: needs at least one dynamic body")
        self._bodies = bodies = BodySets.of(w)
        #: the DEM kernels and contact-law terms the listed effects enable (the registry)
        kernels = dem_kernels(self.effects)
        law, self._friction, plane_friction = contact_setup(kernels, self.params, w)
        self.dt = self._time_step(allow_large)
        self._thread_tuner = None
        if self.params.threads is None:
            if nb.get_num_threads() == nb.config.NUMBA_NUM_THREADS:  # not lowered by the caller
                self._thread_tuner = thread_tuner()
        n, d = w.n_bodies, bodies.dynamic
        n_chunks = self.params.n_chunks or 8 * nb.get_num_threads()
        self._shapes = Shapes.of(w.geometry, make_batch_scratch(w.geometry, n_chunks))
        self._loads = BodyLoads.zeros(n)
        self._planes = PlaneContactTerm(n, d.size, w.plane_normal.shape[0], plane_friction, law)
        self._sleep = Sleep(n, self.params.sleep_speed, self.params.sleep_steps)
        self._terms = build_force_terms(kernels, self.params, w, self._gravity, law,
                                        self._planes, self._sleep)
        self._structures = StructureLoads(w.struct_position.shape[0], bodies.kinematic.size)
        skin = (self.params.verlet_skin if self.params.verlet_skin is not None
                else 0.1 * float(np.median(w.lc_radius[d])))
        self._broad = BroadPhase(n, skin, self.params.broadphase,
                                 "pair_contact_kernel.structure" in kernels)
        self._active = ActiveSets.all_awake(bodies)
        self._pairs = None
        self._set_pairs(np.empty(0, np.int64), np.empty(0, np.int64))
        self._place_structures(0.0)
        self._forces_valid = False
        # without gravity the free fall of standard gravity still sets the guard's speed
        # reference: a world at rest with no weight must not get a speed limit of 0 m/s
        self._limits = Guard(w, self.params, float(np.linalg.norm(self._gravity))
                             if "gravity" in self.effects else STANDARD_GRAVITY)
        self._guard()      # a body far outside the scene or faster than any load: refuse now

    def _time_step(self, allow_large: bool) -> float:
        """dt s: params.dt (checked against the stability limit) or the rule's."""
        w, p = self.world, self.params
        d, k = self._bodies.dynamic, self._bodies.kinematic
        young_max = float(max(np.max(w.young), np.max(w.plane_young, initial=0.0)))
        rule_dt = stable_time_step(
            p.frac, 1.0 / w.inverse_mass[d], w.young[d], w.max_face_area[d], w.lc_radius[d],
            p.lc_factor, p.lc_fixed, p.tangential_stiffness_ratio, young_max, w.young[k],
            w.max_face_area[k], w.lc_radius[k])
        if p.dt is not None:
            # an explicit step beyond sqrt(m/k) of the stiffest contact (frac > 1) is unstable:
            # bodies tunnel through each other and through planes (issue 19)
            limit = rule_dt / p.frac
            if float(p.dt) > limit:
                raise ValueError(f"dt: {p.dt:g} s exceeds the stability limit "
                                 f"sqrt(m/k) = {limit:.4g} s of the stiffest contact (frac = 1); "
                                 f"use dt <= {limit:.4g} s or dt = None (the rule)")
        dt = float(p.dt) if p.dt is not None else rule_dt
        from dem_core.engine.limits import check_time_step
        # the floor is on the stability limit sqrt(m/k) itself (the moduli and masses), not on
        # frac: a tiny frac is an accuracy knob the run's step count refuses, naming it
        check_time_step(rule_dt / p.frac, float(np.max(w.young[d])), young_max,
                        float(np.min(1.0 / w.inverse_mass[d])), allow_large=allow_large)
        return dt

    # ------------------------------------------- read-only views (callers of the old names)
    force = property(lambda self: self._loads.force, doc="(B, 3) N net force, last step")
    torque = property(lambda self: self._loads.torque, doc="(B, 3) N m net torque, body axes")
    pair_a = property(lambda self: self._pairs.a, doc="(M,) first body of each candidate pair")
    pair_b = property(lambda self: self._pairs.b, doc="(M,) second body (a < b)")
    pair_spring = property(lambda self: self._pairs.arrays.spring, doc="(M, 3) tangential")
    pair_force = property(lambda self: self._pairs.arrays.force, doc="(M, 3) N on body b")
    pair_volume = property(lambda self: self._pairs.arrays.volume, doc="(M,) m^3 overlaps")
    _pair_separator = property(lambda self: self._pairs.arrays.separator)
    _pair_axis = property(lambda self: self._pairs.arrays.axis)
    sleeping = property(lambda self: self._sleep.state.sleeping, doc="(B,) bool asleep")
    rebuild_count = property(lambda self: self._broad.rebuild_count, doc="pair list builds")
    scene_size = property(lambda self: self._limits.scene_size, doc="m, the guard's L")
    part_area = property(lambda self: self._structures.part_area, doc="(K,) m^2 per part")
    region_force = property(lambda self: self._structures.region_force, doc="(R, 3) N")
    region_area = property(lambda self: self._structures.region_area, doc="(R,) m^2")
    world_vertices = property(lambda self: self._shapes.vertices)
    world_face_normal = property(lambda self: self._shapes.face_normal)
    world_face_d = property(lambda self: self._shapes.face_d)
    world_aabb = property(lambda self: self._shapes.aabb)
    _dynamic = property(lambda self: self._bodies.dynamic)
    _skin = property(lambda self: self._broad.skin)
    _inflated = property(lambda self: self._broad.inflated)
    _plane_spring = property(lambda self: self._planes.spring)

    @property
    def force_terms(self) -> tuple:
        """The force terms in the order they are applied (:mod:`dem_core.engine.force_terms`)."""
        return self._terms

    def _submersion(self):
        return next((t for t in self._terms if isinstance(t, Submersion)), None)

    @property
    def sub_volume(self) -> np.ndarray:
        """(B,) m^3 submerged volume of each body at the last evaluation (zeros when neither
        buoyancy nor drag is on)."""
        s = self._submersion()
        return s.volume if s is not None else np.zeros(self.world.n_bodies)

    @property
    def sub_centroid(self) -> np.ndarray:
        """(B, 3) m centroid of each body's submerged part (zeros: see sub_volume)."""
        s = self._submersion()
        return s.centroid if s is not None else np.zeros((self.world.n_bodies, 3))

    # ------------------------------------------------------------------ internals
    def speed_limit(self) -> float:
        """m/s: the guard's speed limit now (params.max_speed, or 20 x the speed reference of
        :class:`dem_core.engine.engine_state.Guard` with the current prescribed speeds)."""
        return self._limits.speed_limit(self.world)

    def domain(self) -> tuple[np.ndarray, float]:
        """(centre (3,) m, radius m): the guard's scene domain, a cube |x - centre|_max <= r."""
        return self._limits.centre.copy(), self._limits.radius

    def _tick(self, name, t0):
        t1 = _time.perf_counter()
        self.timers[name] = self.timers.get(name, 0.0) + (t1 - t0)
        return t1

    def _place_structures(self, dt):
        w = self.world
        advance_structures_kernel(w.struct_position, w.struct_quaternion, w.struct_velocity,
                                  w.struct_omega, dt,
                                  (w.body_struct, w.body_rel_position, w.body_rel_quaternion),
                                  self._bodies.kinematic, self._body_arrays())

    def _set_pairs(self, pa, pb, old: PairList | None = None):
        """A new pair list; pairs also in ``old`` keep their history (PairList.build)."""
        self._pairs = PairList.build(
            pa, pb, self.world.n_bodies, old, reuse=self.params.contact_reuse > 0.0,
            track=self._structures.track, kinematic=self.world.kinematic,
            keep_results=bool(self._sleep.state.sleeping.any()))
        self._active.sums_all = True
        self._update_awake_lists()

    def _update_awake_lists(self):
        """The bodies and pairs the kernels visit, after the sleep state or the pair list
        changed (:class:`dem_core.engine.engine_state.ActiveSets`)."""
        self._active.update(self._bodies, self._sleep.state.sleeping, self._pairs.a,
                            self._pairs.b)

    def _rebuild(self):
        pa, pb = self._broad.candidates(self._shapes.aabb, self.world)
        self._set_pairs(pa, pb, self._pairs)

    def _update_geometry(self):
        w = self.world
        g = w.geometry
        s = self._shapes
        bodies = self._bodies.all if self._active.geometry_all else self._active.moving
        self._active.geometry_all = False
        update_world_geometry(bodies, w.position, w.quaternion, g.vert_offset, g.vertices,
                              g.face_offset, g.face_normal, g.face_d, s.vertices, s.face_normal,
                              s.face_d, s.aabb)

    def _body_arrays(self):
        """The bodies' state and material as the kernels' :class:`~dem_core.engine.forces.BodyArrays`
        (built at each use: the world's arrays may be replaced, e.g. by a checkpoint)."""
        w = self.world
        return fk.BodyArrays(w.position, w.velocity, w.quaternion, w.omega_body, w.inverse_mass,
                             w.young, self._friction, w.lc_radius)

    def _compute_forces(self, t0, spring_dt):
        """Geometry, pair list, the force terms in order, gather; returns the timer clock.

        spring_dt s: the time over which the tangential springs integrate the current sliding
        velocity (eq. 11): dt after a drift, 0 when the forces of an unchanged state are
        re-evaluated (after set_plane, set_structure_motion, refresh, or at the first step), so
        the spring history advances once per step and not once per evaluation."""
        w = self.world
        active, loads = self._active, self._loads
        self._update_geometry()
        t0 = self._tick("geometry", t0)
        if self._broad.due(active.moving, w):
            self._rebuild()
        t0 = self._tick("broadphase", t0)
        if active.awake.size == self._bodies.dynamic.size:
            loads.ext_force.fill(0.0)
            loads.ext_torque.fill(0.0)
        else:  # sleeping bodies keep their last body loads (zero rows for the awake ones)
            np.copyto(loads.ext_force, self._sleep.state.frozen_ext_force)
            np.copyto(loads.ext_torque, self._sleep.state.frozen_ext_torque)
        ev = Evaluation(w, self._bodies.dynamic, active.awake, active.slots, active.active_pairs,
                        self._shapes, self._body_arrays(), spring_dt, self.dt, loads, self._pairs)
        for term in self._terms:
            term.apply(ev)
            t0 = self._tick(term.name, t0)
        self._gather()
        self._forces_valid = True
        return self._tick("gather", t0)

    def _gather(self):
        """The pair forces summed onto the bodies (fixed order) with their body loads; the
        structures' wrenches; the structure contact record when tracked."""
        w, p, s, loads = self.world, self._pairs, self._structures, self._loads
        pa = p.arrays
        fk.gather_kernel(self._bodies.all if self._active.sums_all else self._active.changing,
                         p.offset, p.index, p.a, pa.force, pa.torque_a, pa.torque_b,
                         loads.ext_force, loads.ext_torque, loads.force, loads.torque)
        if s.force.shape[0]:
            fk.structure_wrench_kernel(self._bodies.kinematic, w.body_struct, w.struct_position,
                                       w.position, loads.force, loads.torque, s.force, s.moment,
                                       s.force_sum, s.moment_sum)
        if s.track:
            fk.structure_contact_kernel(p.struct_pairs, p.a, p.b, pa, self._bodies.part_of_body,
                                        w.body_struct, w.struct_position, w.struct_quaternion,
                                        s.region_x, s.bottom_cos,
                                        fk.StructureLoads(s.part_area, s.region_force,
                                                          s.region_area))

    def _guard(self):
        active = self._active
        bodies = self._bodies.dynamic if active.sums_all else active.changing_dynamic
        active.sums_all = False
        self._limits.check(bodies, self.world, self._body_arrays(), self._pairs,
                           self._planes.overlap, self.time)

    # ------------------------------------------------------------------ public API
    def step(self, n: int = 1, *, allow_large: bool = False):
        """Advance ``n`` steps of ``dt``. Raises SimulationError if the state goes bad. More
        than :data:`dem_core.engine.limits.MAX_STEPS` steps in one call are refused (RunLimitError,
        before any step) unless ``allow_large``."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer, float)) \
                or not math.isfinite(n) or int(n) != n or n < 0:
            raise ValueError(f"n: must be an integer >= 0, got {n!r}")
        from dem_core.engine.limits import check_step_count
        check_step_count(n, f"step(n = {n!r})", allow_large=allow_large)
        t0 = _time.perf_counter()
        if not self._forces_valid:
            t0 = self._compute_forces(t0, 0.0)
            self._guard()
        self._structures.start_sums()
        self._limits.speed = self.speed_limit()
        sleeping_on = self._sleep.on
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
        loads, structures = self._loads, self._structures
        for _ in range(n):
            if tuner is not None:
                tuner.before_step()
            kick_drift_kernel(self._active.awake, w.position, w.quaternion, w.velocity,
                              w.omega_body, w.inverse_mass, w.inertia, loads.force, loads.torque,
                              dt)
            if self._bodies.kinematic.size:
                self._place_structures(dt)
            if w.plane_normal.shape[0]:
                advance_planes_kernel(w.plane_normal, w.plane_offset, w.plane_velocity, dt)
            t0 = self._tick("integrate", t0)
            t0 = self._compute_forces(t0, dt)
            if sleeping_on:
                if self._sleep.decide(w, self._bodies.dynamic, self._body_arrays(), loads,
                                      self._pairs, self.dt, self.bonds):
                    self._update_awake_lists()
                t0 = self._tick("sleep", t0)
            kick_kernel(self._active.awake, w.quaternion, w.velocity, w.omega_body,
                        w.inverse_mass, w.inertia, loads.force, loads.torque, dt)
            t0 = self._tick("integrate", t0)
            self.time += dt
            self.step_count += 1
            structures.sum_steps += 1
            self._guard()
            t0 = self._tick("guard", t0)
            if tuner is not None:
                tuner.after_step()

    def wake_all(self):
        """Wake every sleeping body (e.g. after editing the state by hand)."""
        if self._sleep.wake_all():
            self._update_awake_lists()

    @property
    def reused_pair_count(self) -> int:
        """Pairs whose overlap the last force evaluation took from contact reuse (0 when
        ``contact_reuse`` is off)."""
        if not self._pairs.reused.size:
            return 0
        return int(np.count_nonzero(self._pairs.reused[self._active.active_pairs]))

    @property
    def reuse_reference_count(self) -> int:
        """Pairs holding a contact reuse reference (touching at their last exact overlap)."""
        return int(np.count_nonzero(self._pairs.reuse_geometry[:, 0] > 0.0))

    @property
    def sleeping_count(self) -> int:
        """Number of dynamic bodies asleep now."""
        return int(np.count_nonzero(self._sleep.state.sleeping))

    @property
    def narrow_phase_pair_count(self) -> int:
        """Candidate pairs the narrow phase evaluates at the next step (all but those between
        two sleeping bodies)."""
        return int(self._active.active_pairs.size)

    def refresh(self):
        """Recompute forces at the current state (call after editing state arrays by hand;
        done automatically after restore_state and set_structure_motion). Wakes every
        sleeping body: hand-edited bodies must not keep frozen loads."""
        self.wake_all()
        self._forces_valid = False
        self._active.geometry_all = self._active.sums_all = True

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
        return self._structures.wrench(structure, mean)

    # ------------------------------------------------------- where the bodies push (issue 31)
    def track_structure_contacts(self, region_x=(), bottom_angle_deg: float = 45.0):
        """Switch on the structure contact accounting: from the next force evaluation on, the
        pair kernels keep each pair's contact area, centroid and normal (the contact law's own,
        :func:`dem_core.engine.forces._record_overlap`), and a serial kernel over the pairs with a
        structure part (:func:`dem_core.engine.forces.structure_contact_kernel`) sums per part the
        contact area (:attr:`part_area`, m^2) and per region the force on the structure and
        the area (:attr:`region_force` (R, 3) N, :attr:`region_area` (R,) m^2). Regions:
        ``region_x`` (m, increasing interior bounds along the structure frame's x axis) cut
        the structure into len(region_x) + 1 stations, each split into bottom (index 2 i: the
        contact normal within ``bottom_angle_deg`` of the structure's z axis) and side (2 i +
        1). Off (the default) the kernels write no record and the run is bit-for-bit the one
        without it; on, the forces are the same bits too (it only reads them). The per-part
        forces need no switch: :meth:`structure_part_loads`."""
        if self._structures.track_regions(region_x, bottom_angle_deg):
            self._pairs.start_tracking(self.world.kinematic)

    def structure_part_loads(self):
        """(force (K, 3) N, world axes, exerted by the bodies on each structure part; contact
        area (K,) m^2 of each part, zeros unless :meth:`track_structure_contacts` is on) at
        the last step; K = the structure parts in the order they were added. The forces
        are the ones :meth:`structure_wrench` sums (the gathered pair forces on each part)."""
        return self._loads.force[self._bodies.kinematic].copy(), self.part_area.copy()

    def structure_contacts(self) -> dict:
        """The touching body-structure pairs at the last step (needs
        :meth:`track_structure_contacts`): ``part`` (C,) structure part index (order added),
        ``point`` (C, 3) m world contact centroid, ``normal`` (C, 3) unit, out of the part
        (towards the body it touches), ``area`` (C,) m^2
        the contact law's overlap area, ``force`` (C, 3) N on the part, world axes."""
        if not self._structures.track:
            raise RuntimeError("structure_contacts: call track_structure_contacts() first")
        return self._structures.contacts(self._pairs, self._bodies.part_of_body)

    def plane_reactions(self) -> np.ndarray:
        """(P,3) N: force the bodies exert on each plane at the last step (minus the sum of the
        plane's contact forces on the bodies)."""
        return self._planes.reactions()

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
                   + np.count_nonzero(np.any(self._planes.body_force != 0.0, axis=2)))

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the dynamic bodies, J (the sleeping
        ones are at rest: only the awake ones are summed)."""
        w = self.world
        return float(fk.kinetic_energy_kernel(self._active.awake, w.inverse_mass, w.velocity,
                                              w.inertia, w.omega_body))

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
        d = self._bodies.dynamic
        m = 1.0 / w.inverse_mass[d]
        out = {"gravity": float(-np.sum(m * (w.position[d] @ self._gravity)))}
        self._update_geometry()
        # the submersion term's own arrays where buoyancy or drag is on, else scratch ones
        submersion = self._submersion() or Submersion(w.n_bodies, self.params.water_level)
        volume, centroid = submersion.volume, submersion.centroid
        submersion.compute(d, w, self._shapes, volume, centroid)
        rel = centroid[d].copy()
        rel[:, 2] -= self.params.water_level
        buoy = self.params.water_density * np.sum(volume[d] * (rel @ self._gravity))
        out["buoyancy"] = float(buoy) if "buoyancy" in self.effects else 0.0
        return out

    def time_shares(self) -> dict:
        """Fraction of the accumulated kernel wall time per kernel group: geometry,
        broadphase, each force term by its name (gravity, submersion, buoyancy, drag, planes,
        contacts: those the effects and the world switch on), gather, integrate, sleep, guard."""
        total = sum(self.timers.values())
        return {k: (v / total if total > 0 else 0.0) for k, v in self.timers.items()}

    # ------------------------------------------------------------------ freeze bonds
    def _bond_term(self):
        term = next((t for t in self._terms if isinstance(t, BondTerm)), None)
        if term is None:
            raise ValueError("freeze bonds: the effect 'freeze_bonds' is not listed")
        return term

    @property
    def bonds(self) -> BondArrays | None:
        """The freeze bonds (:class:`dem_core.engine.bonds.BondArrays`; None without the
        ``freeze_bonds`` effect)."""
        term = next((t for t in self._terms if isinstance(t, BondTerm)), None)
        return None if term is None else term.bonds

    @property
    def bond_counts(self) -> tuple[int, int]:
        """(intact, broken so far) freeze bonds; (0, 0) without the effect."""
        term = next((t for t in self._terms if isinstance(t, BondTerm)), None)
        return (0, 0) if term is None else (term.intact_count, term.broken)

    def form_bonds(self) -> int:
        """Freeze a bond (:mod:`dem_core.engine.bonds`) at the contact point of every touching
        pair of two dynamic rubble pieces now, with that contact's area; replaces any bonds
        held. Returns the number formed. The forces of the current state stay valid (a new
        bond pulls nothing)."""
        term = self._bond_term()
        if not self._forces_valid:
            self._compute_forces(_time.perf_counter(), 0.0)
            self._guard()
        w, p = self.world, self._pairs
        keep = (w.is_rubble[p.a] & w.is_rubble[p.b] & ~w.kinematic[p.a] & ~w.kinematic[p.b]
                & (p.arrays.volume > 0.0))
        pa, pb = p.a[keep], p.b[keep]
        volume, area = np.zeros(pa.size), np.zeros(pa.size)
        centroid, normal = np.zeros((pa.size, 3)), np.zeros((pa.size, 3))
        overlap_batch_kernel(pa, pb, self._shapes.polyhedra, self._shapes.scratch,
                             (volume, centroid, normal, area))
        ok = (volume > 0.0) & (area > 0.0)
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (int(np.count_nonzero(ok)), 1))
        term.bonds = bonds_from_points(pa[ok], pb[ok], centroid[ok], centroid[ok], identity,
                                       area[ok], w.position, w.quaternion)
        term.broken = 0
        return int(np.count_nonzero(ok))

    def set_bonds(self, body_a, body_b, point_a, point_b, area, rotation=None):
        """Hold these intact bonds (a ridge file's): bodies (K,), their anchors' world points
        (K, 3) m on each body at the current state, areas (K,) m^2, b's rotation relative to a
        since each formed (K, 4) world frame (None: none). ValueError when a bond
        names a body out of range, not a dynamic rubble piece, or twice the same body, or
        when an area is not > 0."""
        term = self._bond_term()
        w = self.world
        body_a, body_b = np.asarray(body_a, np.int64), np.asarray(body_b, np.int64)
        area = np.asarray(area, dtype=float)
        n = w.n_bodies
        if body_a.shape != body_b.shape or body_a.shape != area.shape or body_a.ndim != 1:
            raise ValueError("bonds: body_a, body_b and area must have one shape (K,)")
        for name, body in (("body_a", body_a), ("body_b", body_b)):
            if body.size and (body.min() < 0 or body.max() >= n):
                raise ValueError(f"bonds: {name} must index the world's {n} bodies")
            if body.size and not np.all(w.is_rubble[body] & ~w.kinematic[body]):
                raise ValueError(f"bonds: {name} must name dynamic rubble pieces")
        if np.any(body_a == body_b):
            raise ValueError("bonds: a bond joins two different bodies")
        if not np.all(np.isfinite(area) & (area > 0.0)):
            raise ValueError("bonds: every area must be finite and > 0 m^2")
        if rotation is None:
            rotation = np.tile([1.0, 0.0, 0.0, 0.0], (body_a.size, 1))
        rotation = np.asarray(rotation, dtype=float)
        if rotation.shape != (body_a.size, 4) or not np.allclose(
                np.linalg.norm(rotation, axis=1), 1.0, rtol=0, atol=1e-9):
            raise ValueError("bonds: rotation must hold one unit quaternion (w, x, y, z) per bond")
        term.bonds = bonds_from_points(body_a, body_b, point_a, point_b, rotation, area,
                                       w.position, w.quaternion)
        term.broken = 0
        self._forces_valid = False

    def bond_points(self):
        """The intact bonds as :meth:`set_bonds` takes them back: (body_a, body_b, point_a,
        point_b, area, rotation), the anchors (K, 3) m and relative rotations (K, 4) in the
        world now."""
        b = self._bond_term().bonds
        keep = b.intact
        point_a, point_b, rotation = bond_world_state(b, self.world.position,
                                                      self.world.quaternion)
        return (b.body_a[keep], b.body_b[keep], point_a[keep], point_b[keep], b.area[keep],
                rotation[keep])

    def save_state(self) -> dict:
        """Everything needed to continue the run bit-for-bit: world state arrays, time, contact
        history (pair keys and tangential springs, plane springs). Plain arrays (np.savez)."""
        p, pa, broad, planes, sleep = (self._pairs, self._pairs.arrays, self._broad,
                                       self._planes, self._sleep)
        state = self.world.state()
        state.update(time=np.float64(self.time), step_count=np.int64(self.step_count),
                     pair_a=p.a.copy(), pair_b=p.b.copy(), pair_spring=pa.spring.copy(),
                     plane_spring=planes.spring.copy(),
                     ref_position=broad.ref_position.copy(),
                     ref_quaternion=broad.ref_quaternion.copy(), dt=np.float64(self.dt),
                     force=self._loads.force.copy(), torque=self._loads.torque.copy(),
                     forces_valid=np.bool_(self._forces_valid))
        if self.params.contact_reuse > 0.0:
            state.update(reuse_geometry=p.reuse_geometry.copy())
        bonds = self.bonds
        if bonds is not None:
            state.update({f"bond_{k}": np.array(v, copy=True) for k, v in bonds._asdict().items()},
                         bonds_broken=np.int64(self.bond_counts[1]))
        if sleep.on:
            state.update(sleep.saved(), pair_force=pa.force.copy(),
                         pair_torque_a=pa.torque_a.copy(), pair_torque_b=pa.torque_b.copy(), pair_volume=pa.volume.copy(),
                         plane_body_force=planes.body_force.copy(),
                         plane_overlap=planes.overlap.copy())
        return state

    def restore_state(self, state: dict):
        """Inverse of :meth:`save_state` (same world layout)."""
        self.world.set_state(state)
        self._active.geometry_all = self._active.sums_all = True
        self.time = float(state["time"])
        self.step_count = int(state["step_count"])
        self._set_pairs(np.asarray(state["pair_a"]), np.asarray(state["pair_b"]))
        p, pa, broad, planes, sleep = (self._pairs, self._pairs.arrays, self._broad,
                                       self._planes, self._sleep)
        pa.spring[...] = state["pair_spring"]
        planes.spring[...] = state["plane_spring"]
        broad.ref_position[...] = state["ref_position"]
        broad.ref_quaternion[...] = state["ref_quaternion"]
        if self.params.contact_reuse > 0.0 and "reuse_geometry" in state:
            p.reuse_geometry[...] = state["reuse_geometry"]
        if self.bonds is not None and "bond_body_a" in state:
            term = self._bond_term()
            term.bonds = BondArrays(*(np.array(state[f"bond_{k}"], copy=True)
                                      for k in BondArrays._fields))
            term.broken = int(state["bonds_broken"])
        broad.rebuild_count = max(broad.rebuild_count, 1)
        # the saved forces belong to the saved state: reuse them, so the tangential springs are
        # not advanced twice and the continuation is bit-for-bit
        self._loads.force[...] = state["force"]
        self._loads.torque[...] = state["torque"]
        self._forces_valid = bool(state["forces_valid"])
        if sleep.restore(state):
            # the forces of pairs between sleeping bodies are not recomputed: restore them
            for name in ("force", "torque_a", "torque_b", "volume"):
                getattr(pa, name)[...] = state["pair_" + name]
            planes.body_force[...] = state["plane_body_force"]
            planes.overlap[...] = state["plane_overlap"]
        self._update_awake_lists()
