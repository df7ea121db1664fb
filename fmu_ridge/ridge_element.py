"""The ridge as a force element: ship state in, the ridge's wrench on the ship out.

:class:`RidgeForceElement` is a :class:`models.component.Component` like the other force
elements (input connector ``hull``: the ship CG's ``RigidBodyState``; output connector ``force``:
the ``Wrench`` on the ship, force in world axes and moment about the CG). It owns a
``dem_core.Simulation`` of a built ridge (the ridge file's rubble, the scene's static planes)
with the hull's convex subparts as one prescribed-motion structure whose pose point is the CG.
The same class runs in the monolithic system (one DEM step per system step) and inside the ridge
FMU (``fmu_ridge.build``), where a communication step holds many DEM steps.

One step ``step(t, H)``:

* ``n = ceil(H / dt_max)`` DEM steps of ``dt = H / n`` (dt_max: the engine's stable step of the
  scene, ``frac`` and ``max_dem_dt`` parameters), so the DEM lands exactly on ``t + H``; a step
  with ``n`` above the parameter ``max_dem_steps`` (default 1e8, the CLI's run limit
  ``dem_core.engine.limits.MAX_STEPS``) is refused at once.
* Hull motion over the step, parameter ``motion``:

  - ``"hermite"`` (default; Gauss–Seidel masters that step the ship first): the input is the
    hull state at the step END, ``t + H``. The hull moves on the cubic Hermite curve between
    the state it ended the last step in (pose and velocity) and the input state; position and
    the Tait–Bryan angles are interpolated, angle rates from the angular velocity. The pose at
    every communication point is exactly the master's, and the velocity is continuous.
  - ``"constant_velocity"`` (Jacobi masters, where every FMU sees the inputs of the step
    START): the hull is placed at the input pose at ``t`` and moves with the input velocity and
    angular velocity over the step.

  Each DEM step moves the hull along the chord between consecutive points of that path (the
  engine's structures move with a constant velocity per step), so the end of each DEM step is on
  the path exactly.
* Outputs: ``force`` = impulse / H (the mean over the DEM steps of the wrench at each step's
  end; exchanging it keeps the momentum the ridge gives the ship exact), ``force_end`` = the
  wrench at ``t + H``, and diagnostics: ``touching_pairs`` (body pairs with positive overlap,
  hull parts included), ``max_overlap_fraction`` (largest pair overlap volume / the smaller
  body's volume), ``dem_steps`` (DEM steps since initialisation), ``dem_kinetic_energy`` (J, of
  the rubble), ``dem_dt`` (s, the DEM step of the last communication step).
* Where the ridge pushes (issue 31 part 3; parameter ``loads`` = 1, or a ``loads_file``):
  per hull part and per hull region (:mod:`models.hull_loads`: stern, parallel midbody,
  shoulders, bow at the scene's ``ship.region_bounds``, each bottom and side) the ridge force
  fx, fz (N, world axes, on the ship) and the covered area (m^2, the contact law's overlap
  area of the touching pieces), means over the step like ``force``, from the contact pairs the
  DEM resolves (``Simulation.track_structure_contacts``): :attr:`load_columns`,
  :attr:`load_values`. ``loads_file`` (the FMU's way out: the part count is the hull's, known
  only when the scene is read) writes them as a CSV, ``time`` and those columns, one row at
  initialisation and one per step, to that path (relative: the FMU process's working folder).
  Off (default) nothing of it is computed and the run is bit-for-bit the same.
* Maps of where the ridge pushes (parameter ``maps`` = 1, or a ``maps_file``; implies
  ``loads``): :class:`models.hull_maps.HullMaps` (:attr:`maps`) samples the same contact pairs
  at initialisation and after every ``maps_every`` DEM steps (counted from initialisation; 0 =
  every ``MAPS_PERIOD`` = 0.01 s of simulated time, round(0.01 s / the DEM step): one sample
  costs about 0.6 ms, so sampling every DEM step would cost a third of the run, and the contacts
  last far longer than 0.01 s), into the time-averaged contact pressure and covered
  fraction per patch of the hull's surface. ``maps_file`` (the FMU's way out) is an npz of the
  patches and the sums (:meth:`models.hull_maps.HullMaps.save`), written at initialisation and
  rewritten after every step that took a sample, so it holds the whole run once the last step
  returns (the FMU calls no component method at fmi2Terminate). The sums are part of the state
  (:meth:`get_state`) and go back with a refused step.
* A step that fails (non-finite input, h <= 0, a time that is not the element's time, a hull
  CG outside the engine's scene domain or a hull point faster than ``MAX_SPEED`` = 100 m/s,
  more DEM steps than ``max_dem_steps``, or the engine's guard: non-finite state, deep
  overlap) returns False and leaves the element exactly at its state before the step (the
  reason, naming the input, is in :attr:`refusal_reason`); a master may retry with a smaller
  step.

The outputs depend on the DEM's history, not algebraically on the inputs: no direct
feedthrough (``direct_feedthrough = False``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import ClassVar

import numpy as np

from models.component import (MAX_SPEED, RIGID_BODY_STATE, WRENCH, Component, Parameter, Port,
                              Variable)

__all__ = ["ENGINE_SETTINGS", "MOTIONS", "RidgeForceElement", "dem_time_step", "euler_rates",
           "ridge_world"]

#: Hull motion rules inside a communication step (module docstring).
MOTIONS = ("hermite", "constant_velocity")

_POSE = ("x", "y", "z", "roll", "pitch", "yaw")
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")
_WRENCH_NAMES = ("fx", "fy", "fz", "mx", "my", "mz")

#: The engine settings the element takes as parameters (dem_core.config.scene.ENGINE_SETTINGS; not
#: imported here: the dem_core package imports numba, which the class definition does not need).
ENGINE_SETTINGS = ("frac", "sleep_speed", "contact_reuse")

#: Default time between samples of the hull maps, s (parameter ``maps_every`` = 0).
MAPS_PERIOD = 0.01

#: Default of ``max_dem_steps``: the CLI's run limit, ``dem_core.engine.limits.MAX_STEPS`` (not imported
#: here: the dem_core package imports numba, which the class definition does not need).
MAX_STEPS = 100_000_000


def _scalar(name, unit, description, low=-math.inf, high=math.inf):
    return Port(name, Variable(name, unit, description, low=low, high=high), "output", description)


def euler_rates(angles, omega) -> np.ndarray:
    """Rates (roll', pitch', yaw') rad/s of Tait–Bryan z-y-x angles (roll, pitch, yaw) rad for a
    world angular velocity omega (rad/s): omega = yaw' z + pitch' Rz y + roll' Rz Ry x."""
    _, pitch, yaw = angles
    wx, wy, wz = omega
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp = math.cos(pitch)
    if abs(cp) < 1e-9:
        raise ValueError("pitch = ±90°: Tait–Bryan angle rates are undefined (gimbal lock)")
    roll_rate = (cy * wx + sy * wy) / cp
    return np.array([roll_rate, -sy * wx + cy * wy, wz + math.sin(pitch) * roll_rate])


def _hermite(p0, v0, p1, v1, h, s):
    """Cubic Hermite point at s in [0, h] between (p0, v0) at 0 and (p1, v1) at h."""
    u = s / h
    h00 = (1 + 2 * u) * (1 - u) ** 2
    h10 = u * (1 - u) ** 2
    h01 = u * u * (3 - 2 * u)
    h11 = u * u * (u - 1)
    return h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1


def _rotation_vector(q_from, q_to) -> np.ndarray:
    """Rotation vector (axis × angle, rad, world frame) of q_to ⊗ q_from⁻¹ (wxyz)."""
    w0, x0, y0, z0 = q_from
    w1, x1, y1, z1 = q_to
    # q_to ⊗ conj(q_from)
    w = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0
    x = -w1 * x0 + x1 * w0 - y1 * z0 + z1 * y0
    y = -w1 * y0 + x1 * z0 + y1 * w0 - z1 * x0
    z = -w1 * z0 - x1 * y0 + y1 * x0 + z1 * w0
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s == 0.0:
        return np.zeros(3)
    angle = 2.0 * math.atan2(s, w)
    return np.array([x, y, z]) * (angle / s)


def ridge_world(scene, ridge, hull):
    """The DEM world of the ridge element: the ridge file's rubble and the scene's static
    planes (:func:`dem_core.config.assembly.ridge_world_builder`) with the hull's convex parts as one
    prescribed-motion structure at the ship's initial CG; returns (world, structure index,
    planes)."""
    from dem_core.config.assembly import ridge_world_builder
    builder, planes = ridge_world_builder(scene, ridge)
    x0, y0, z0 = scene.ship.initial_position
    structure = builder.add_structure(
        [part.vertices for part in hull.parts], position=(x0, y0, z0),
        young_modulus=scene.ship.young_modulus, friction=scene.ship.friction_coefficient,
        name="hull", part_labels=[
            f"ship hull part {k} ({part.name!r}" + (f", {part.file}" if part.file else "")
            + ")" for k, part in enumerate(hull.parts)])
    return builder.build(), structure, planes


def dem_time_step(scene, world, max_dem_dt: float = 0.0) -> float:
    """The DEM time step the ridge element takes (:attr:`RidgeForceElement.dem_dt_max`) for a
    scene (its engine settings) and the element's world (:func:`ridge_world`), without building
    the engine: the stability rule of :func:`dem_core.engine.integrate.stable_time_step` over the
    world's bodies and the hull's parts, as :class:`dem_core.engine.simulation.Simulation` takes it,
    bounded by ``max_dem_dt`` (0 = none)."""
    from dem_core.config.assembly import simulation_parameters
    from dem_core.engine.integrate import stable_time_step
    p = simulation_parameters(scene)
    w = world
    d, k = w.dynamic_bodies, w.kinematic_bodies
    young_max = float(max(np.max(w.young), np.max(w.plane_young, initial=0.0)))
    dt = stable_time_step(p.frac, 1.0 / w.inverse_mass[d], w.young[d], w.max_face_area[d],
                          w.lc_radius[d], p.lc_factor, p.lc_fixed, p.tangential_stiffness_ratio,
                          young_max, w.young[k], w.max_face_area[k], w.lc_radius[k])
    dt = float(p.dt) if p.dt is not None else dt
    return dt if max_dem_dt <= 0 else min(dt, max_dem_dt)


class RidgeForceElement(Component):
    """DEM ridge force element (module docstring). Build it from files with the parameters, or
    from objects with :meth:`from_scene`."""

    owns_state = False
    direct_feedthrough: ClassVar[bool] = False
    resource_parameters: ClassVar[tuple[str, ...]] = ("scene_file", "ridge_file", "hull_dir")
    description = "DEM ice ridge: ship state in, ridge force and moment on the ship out"
    ports = (
        Port("hull", RIGID_BODY_STATE, "input",
             "ship CG state (hermite: at the step end; constant_velocity: at the step start)"),
        Port("force", WRENCH, "output", "ridge wrench on the ship, mean over the step (impulse/H)"),
        Port("force_end", WRENCH, "output", "ridge wrench on the ship at the step end"),
        _scalar("touching_pairs", "1", "body pairs with positive overlap at the step end", 0.0),
        _scalar("max_overlap_fraction", "1",
                "largest pair overlap volume / the smaller body's volume, step end", 0.0, 1.0),
        _scalar("dem_steps", "1", "DEM steps taken since initialisation", 0.0),
        _scalar("dem_kinetic_energy", "J", "kinetic energy of the rubble at the step end", 0.0),
        _scalar("dem_dt", "s", "DEM time step of the last communication step", 0.0),
    )
    parameters = (
        Parameter("scene_file", "", "", "ship scene TOML (its [ridge], [water] and [ship] "
                  "sections); a relative path is read from the FMU's resources", type=str),
        Parameter("ridge_file", "", "", "built ridge .npz (ridge build); relative: resources",
                  type=str),
        Parameter("hull_dir", "", "", "folder of the hull's convex OBJ parts with "
                  "hull_parts.txt; empty = the scene's hull", type=str),
        Parameter("motion", "hermite", "", "hull motion in a step: 'hermite' (input = state at "
                  "the step end) or 'constant_velocity' (input = state at the step start)",
                  type=str),
        # the engine settings (dem_core.config.scene.ENGINE_SETTINGS): the ridge FMU's start values
        # are its scene's (fmu_ridge.build); not given = the scene's; a value given replaces
        # the scene's, checked by the scene's field spec (dem_core.config.scene.with_engine_settings)
        Parameter("frac", 0.1, "1", "DEM time-step fraction, dt = frac sqrt(m/k) (the scene's "
                  "ridge.frac: 0 < frac <= 1)", low=0.0, high=1.0),
        Parameter("sleep_speed", 0.0, "m/s", "sleeping pieces (dem_core.engine.sleep): speed "
                  "threshold, 0 = off (the scene's ridge.sleep_speed)", low=0.0, high=1.0),
        Parameter("contact_reuse", 0.0, "1", "contact reuse tolerance (fraction of a contact's "
                  "overlap depth, dem_core.engine.forces.pair_contact_reuse_kernel), 0 = off (the "
                  "scene's ridge.contact_reuse)", low=0.0, high=1.0),
        Parameter("max_dem_dt", 0.0, "s", "upper bound of the DEM time step; 0 = none",
                  low=0.0, high=1.0),
        Parameter("check_ridge", 1, "1", "1: refuse (at instantiation) a ridge_file built for "
                  "another ridge than scene_file's, or away from the ship's path "
                  "(dem_core.io.ridgefile.check_ridge_for_scene); 0: use it anyway (ridge ship "
                  "--force)", low=0, high=1, type=int),
        Parameter("max_dem_steps", MAX_STEPS, "1", "most DEM steps one communication step may "
                  "take: a longer step is refused (the FMU answers fmi2Discard) before any DEM "
                  "step is taken; default the run limit of the CLI (dem_core.engine.limits.MAX_STEPS)",
                  low=1, high=2**31 - 1, type=int),
        Parameter("loads", 0, "1", "1: per hull part and region ridge force and covered area "
                  "(fmu_ridge.ridge_element: where the ridge pushes); 0: off", low=0, high=1,
                  type=int),
        Parameter("loads_file", "", "", "write the per-part and per-region loads (implies "
                  "loads = 1) as a CSV to this path, a row per step (relative: the working "
                  "folder); empty = none", type=str),
        Parameter("maps", 0, "1", "1: sample the maps of contact pressure and cover on the "
                  "hull (models.hull_maps; implies loads = 1); 0: off", low=0, high=1, type=int),
        Parameter("maps_every", 0, "1", "DEM steps between samples of the maps; 0 = every "
                  "0.01 s of simulated time", low=0, high=2**31 - 1, type=int),
        Parameter("maps_file", "", "", "write the maps' patches and sums (implies maps = 1) as "
                  "an npz to this path, rewritten after each step that took a sample "
                  "(relative: the working folder); empty = none", type=str),
    )

    def __init__(self, **params):
        super().__init__(**params)
        #: the engine settings given (the others are the scene's)
        self._settings = {name: self.p[name] for name in ENGINE_SETTINGS if name in params}
        if self.p["motion"] not in MOTIONS:
            raise ValueError(f"parameter 'motion' = {self.p['motion']!r} must be one of "
                             f"{list(MOTIONS)}")
        self._objects = None  # (scene, ridge, hull) given by from_scene
        self._world = None    # (world, structure, planes) given by from_scene
        self.sim = None
        self.refusal_reason: str | None = None
        # a refused step leaves the state as it was before the step (a snapshot per step); a
        # caller that stops at a refusal (the monolithic system, one DEM step per step) may
        # switch it off, and the state after a refusal is then the failed step's
        self.restore_on_refusal = True
        self.loads_on = False
        self.load_columns: list[str] = []
        self.load_values = np.zeros(0)
        self.maps = None      # models.hull_maps.HullMaps with maps on
        self._maps_restored = False

    @classmethod
    def from_scene(cls, scene, ridge, hull=None, *, world=None,
                   **params) -> "RidgeForceElement":
        """The element for a loaded ``scene`` (dem_core.config.scene.Scene of kind ship), ``ridge``
        (dem_core.io.ridgefile.RidgeData) and ``hull`` (models.hull.Hull; None = the scene's).
        ``world``: its DEM world built before, (world, structure, planes) of
        :func:`ridge_world` for the same scene, ridge and hull (the engine runs on it)."""
        element = cls(**params)
        element._objects = (scene, ridge, hull)
        element._world = world
        return element

    def engine_scene(self, scene):
        """``scene`` with the engine settings given as parameters (the others its own)."""
        from dem_core.config.scene import with_engine_settings
        return with_engine_settings(scene, **self._settings)

    # -- set-up ----------------------------------------------------------------------------
    def _load(self):
        if self._objects is not None:
            scene, ridge, hull = self._objects
        else:
            from dem_core.io.ridgefile import load_ridge
            import models.ship_scene  # noqa: F401 (registers [ship] with the scene loader)
            from dem_core.config.scene import load_scene
            for name in ("scene_file", "ridge_file"):
                if not self.p[name]:
                    raise ValueError(f"parameter {name!r} is empty: the ridge element needs a "
                                     f"ship scene and a built ridge file")
                if not Path(self.p[name]).is_file():
                    raise ValueError(f"parameter {name!r}: file {self.p[name]!r} not found")
            scene = load_scene(self.p["scene_file"])
            ridge = load_ridge(self.p["ridge_file"])
            hull = None
            if int(self.p["check_ridge"]) and scene.ship is not None:
                # the FMU's own files: an edited resources/scene.toml, or a ridge_file of
                # another scene, is refused here rather than stepped silently
                from dem_core.io.ridgefile import check_ridge_for_scene
                check_ridge_for_scene(scene, ridge, f"parameter ridge_file {self.p['ridge_file']!r}"
                                      f" (for scene_file {self.p['scene_file']!r}; parameter "
                                      f"check_ridge = 0 uses it anyway)")
        if scene.ship is None:
            raise ValueError(f"scene {scene.name!r} is of kind {scene.kind!r}; the ridge element "
                             f"needs a ship scene ([ship] section)")
        if hull is None:
            from models.hull import load_hull
            from models.scene_hull import scene_hull
            hull = load_hull(self.p["hull_dir"]) if self.p["hull_dir"] else scene_hull(scene.ship)
        return scene, ridge, hull

    def prepare(self) -> None:
        """Build the DEM world and engine (done by :meth:`initialize` if not called before);
        after it :attr:`dem_dt_max` is known."""
        if self.sim is not None:
            return
        from dem_core.config.assembly import ridge_simulation

        scene, ridge, hull = self._load()
        scene = self.engine_scene(scene)
        world, self.structure, self.planes = (self._world if self._world is not None
                                              else ridge_world(scene, ridge, hull))
        self._world = None
        sim = ridge_simulation(scene, world, ridge)
        self.dem_dt_max = sim.dt if self.p["max_dem_dt"] <= 0 else min(sim.dt, self.p["max_dem_dt"])
        # the hull's farthest point from its CG (the pose point): the fastest-point check
        self.hull_reach = max(float(np.max(np.linalg.norm(part.vertices, axis=1)))
                              for part in hull.parts)
        self.scene, self.ridge_data, self.hull = scene, ridge, hull
        self.sim = sim
        if int(self.p["maps"]) or self.p["maps_file"]:
            from models.hull_maps import HullMaps
            self.maps = HullMaps(hull)
            self.maps_every = int(self.p["maps_every"]) or max(
                1, round(MAPS_PERIOD / self.dem_dt_max))
        self.loads_on = bool(int(self.p["loads"]) or self.p["loads_file"]
                             or self.maps is not None)
        if self.loads_on:
            from models.hull_loads import load_columns, region_x
            ship = scene.ship
            # the design waterline in the body frame: the water surface (world z = 0) at the
            # initial CG height
            bounds = region_x(hull, -float(ship.initial_position[2]), ship.region_bounds)
            sim.track_structure_contacts(bounds, float(ship.region_bottom_angle_deg))
            self.region_bounds_x = bounds
            self.load_columns = load_columns(hull)
            self.load_values = np.zeros(len(self.load_columns))
        self._initial_state = sim.save_state()

    def initialize(self, t0: float = 0.0) -> None:
        super().initialize(t0)
        self.prepare()
        sim = self.sim
        sim.restore_state(self._initial_state)
        sim.dt = self.dem_dt_max
        pose, twist = self._input_state()
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))):
            raise ValueError("RidgeForceElement: the hull input state at t0 must be finite")
        problem = self._input_problem(pose, twist)
        if problem:
            raise ValueError(f"RidgeForceElement: the hull input state at t0: {problem}")
        self._place(pose, twist, refresh=True)
        from dem_core.engine.errors import SimulationError
        try:
            sim.step(0)  # forces of the initial state
            self.initial_problem = None
        except SimulationError as exc:
            # Hosts may read outputs before they set the inputs (libcosim's initialisation
            # does), i.e. at a hull pose of 0 inside the ridge: report the forces of that pose
            # and let the first step's guard refuse it if the master never moves the hull.
            self.initial_problem = str(exc)
        self._end_pose, self._end_twist = pose, twist
        force, moment = sim.structure_wrench(self.structure)
        wrench = np.concatenate([force, moment])
        self._write_outputs(wrench, wrench)
        self.refusal_reason = None
        if self.loads_on:
            self.load_values = self._loads_now()
            if self.p["loads_file"]:
                with open(self.p["loads_file"], "w", encoding="utf-8") as fh:
                    fh.write(",".join(["time"] + self.load_columns) + "\n")
                self._write_loads_row()
        if self.maps is not None:
            self.maps.reset()
            self.maps.observe(sim, self.structure)      # the initial contacts: a sample
            if self.p["maps_file"]:
                self.maps.save(self.p["maps_file"])

    def _loads_now(self) -> np.ndarray:
        """The loads at the last DEM step, in :attr:`load_columns` order (fx N, fz N, area m^2
        per part, then per region)."""
        sim = self.sim
        force, area = sim.structure_part_loads()
        k = area.size
        out = np.empty((k + sim.region_area.size, 3))
        out[:k, 0] = force[:, 0]
        out[:k, 1] = force[:, 2]
        out[:k, 2] = area
        out[k:, 0] = sim.region_force[:, 0]
        out[k:, 1] = sim.region_force[:, 2]
        out[k:, 2] = sim.region_area
        return out.reshape(-1)

    def _write_loads_row(self) -> None:
        with open(self.p["loads_file"], "a", encoding="utf-8") as fh:
            fh.write(",".join(f"{v:.10g}" for v in [self.time, *self.load_values]) + "\n")

    # -- stepping --------------------------------------------------------------------------
    def _input_state(self):
        v = self.values
        pose = np.array([v[f"hull.{k}"] for k in _POSE])
        twist = np.array([v[f"hull.{k}"] for k in _TWIST])
        return pose, twist

    def _place(self, pose, twist, *, refresh, chord=None):
        from dem_core.engine.quaternion import quaternion_from_euler_zyx
        q = quaternion_from_euler_zyx(pose[3], pose[4], pose[5])
        velocity, omega = (twist[:3], twist[3:]) if chord is None else chord
        self.sim.set_structure_motion(self.structure, position=pose[:3], orientation=q,
                                      velocity=velocity, angular_velocity=omega, refresh=refresh)
        return q

    def _input_problem(self, pose, twist) -> str | None:
        """Why a hull state (finite) is beyond what the DEM can take, naming the input: the CG
        outside the engine's scene domain (its guard's cube), or the hull's fastest point,
        |v| + |omega| r (r: the hull's reach from its CG), faster than MAX_SPEED."""
        centre, radius = self.sim.domain()
        for i, axis in enumerate("xyz"):
            if abs(pose[i] - centre[i]) > radius:
                return (f"hull.{axis} = {pose[i]:.6g} m is outside the scene domain "
                        f"[{centre[i] - radius:.4g}, {centre[i] + radius:.4g}] m")
        speed = float(np.linalg.norm(twist[:3]) + np.linalg.norm(twist[3:]) * self.hull_reach)
        if speed > MAX_SPEED:
            return (f"the hull's fastest point would move at {speed:.4g} m/s (hull.vx, vy, vz = "
                    f"{twist[0]:.4g}, {twist[1]:.4g}, {twist[2]:.4g} m/s; hull.wx, wy, wz = "
                    f"{twist[3]:.4g}, {twist[4]:.4g}, {twist[5]:.4g} rad/s at up to "
                    f"{self.hull_reach:.3g} m from the CG), above {MAX_SPEED:g} m/s")
        return None

    def _refuse(self, reason: str) -> bool:
        self.refusal_reason = reason
        return False

    def step(self, t: float, dt: float) -> bool:
        self.refusal_reason = None
        if self.sim is None:
            return self._refuse("step before initialize")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            return self._refuse(f"communication step h = {dt!r} s must be finite and > 0")
        if not (math.isfinite(t) and abs(t - self.time) <= 1e-9 * max(1.0, abs(self.time))):
            return self._refuse(f"step from t = {t!r} s, but the element is at t = {self.time!r} s "
                                f"(steps must follow each other; roll back with the FMU state)")
        pose_in, twist_in = self._input_state()
        if not (np.all(np.isfinite(pose_in)) and np.all(np.isfinite(twist_in))):
            return self._refuse("non-finite hull input state (pose or velocity NaN/inf)")
        problem = self._input_problem(pose_in, twist_in)
        if problem:
            return self._refuse(problem)
        if self.p["motion"] == "hermite":
            p0, v0, p1, v1 = self._end_pose, self._end_twist, pose_in, twist_in
        else:
            p0, v0 = pose_in, twist_in
            p1 = np.concatenate([pose_in[:3] + twist_in[:3] * dt,
                                 pose_in[3:] + euler_rates(pose_in[3:], twist_in[3:]) * dt])
            v1 = twist_in
        try:
            rate0 = euler_rates(p0[3:], v0[3:])
            rate1 = euler_rates(p1[3:], v1[3:])
        except ValueError as exc:
            return self._refuse(str(exc))
        steps = dt / self.dem_dt_max * (1.0 - 1e-12)
        if not steps <= self.p["max_dem_steps"]:  # before anything moves: instant, state kept
            return self._refuse(
                f"communication step h = {dt!r} s needs {math.ceil(steps):.4g} DEM steps of at "
                f"most {self.dem_dt_max:.4g} s, more than max_dem_steps = "
                f"{self.p['max_dem_steps']:,}; take smaller communication steps (or raise the "
                f"parameter max_dem_steps)")
        n = max(1, math.ceil(steps))
        sub = dt / n
        sim, maps = self.sim, self.maps
        before = sim.save_state() if self.restore_on_refusal else None
        samples = maps.samples if maps is not None else 0
        if maps is not None and self.restore_on_refusal:
            maps.checkpoint()       # a refused step puts the sums back (_roll_back)
        previous_dt = sim.dt
        sim.dt = sub
        impulse = np.zeros(6)
        loads = np.zeros(len(self.load_columns)) if self.loads_on else None
        # path points: position and angles as cubic Hermite curves in s in [0, dt]
        q0 = np.concatenate([p0[:3], p0[3:]])
        d0 = np.concatenate([v0[:3], rate0])
        d1 = np.concatenate([v1[:3], rate1])
        point = q0
        from dem_core.engine.errors import SimulationError
        from dem_core.engine.quaternion import quaternion_from_euler_zyx
        quat = quaternion_from_euler_zyx(*point[3:])
        try:
            for k in range(n):
                nxt = p1 if k == n - 1 else _hermite(q0, d0, p1, d1, dt, (k + 1) * sub)
                quat_next = quaternion_from_euler_zyx(*nxt[3:])
                velocity = (nxt[:3] - point[:3]) / sub
                omega = _rotation_vector(quat, quat_next) / sub
                # the first DEM step starts where the last one ended unless the input moved it
                refresh = k == 0 and not np.array_equal(point, self._end_pose)
                sim.set_structure_motion(self.structure, position=point[:3], orientation=quat,
                                         velocity=velocity, angular_velocity=omega,
                                         refresh=refresh)
                sim.step(1)
                force, moment = sim.structure_wrench(self.structure)
                impulse[:3] += force * sub
                impulse[3:] += moment * sub
                if loads is not None:
                    loads += self._loads_now() * sub
                if maps is not None and sim.step_count % self.maps_every == 0:
                    maps.observe(sim, self.structure)
                point, quat = nxt, quat_next
        except SimulationError as exc:
            self._roll_back(before, previous_dt)
            return self._refuse(f"DEM step failed: {exc}")
        end = np.concatenate([force, moment])
        mean = impulse / dt
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(end))):
            self._roll_back(before, previous_dt)
            return self._refuse("the ridge wrench is not finite")
        # the structure keeps the input velocity at rest between steps (state = master's)
        sim.set_structure_motion(self.structure, velocity=v1[:3], angular_velocity=v1[3:],
                                 refresh=False)
        self._end_pose, self._end_twist = p1.copy(), v1.copy()
        self.time = t + dt
        self._write_outputs(mean, end)
        if loads is not None:
            self.load_values = loads / dt
            if self.p["loads_file"]:
                self._write_loads_row()
        if maps is not None:
            maps.commit()
        if maps is not None and self.p["maps_file"] and (maps.samples != samples
                                                        or self._maps_restored):
            maps.save(self.p["maps_file"])      # the file: the sums of this state
            self._maps_restored = False
        return True

    def _roll_back(self, before, previous_dt) -> None:
        if before is not None:
            self.sim.restore_state(before)
        if self.maps is not None:
            self.maps.rollback()
        self.sim.dt = previous_dt

    # -- outputs and state -----------------------------------------------------------------
    def _write_outputs(self, mean, end) -> None:
        v = self.values
        for i, name in enumerate(_WRENCH_NAMES):
            v[f"force.{name}"] = float(mean[i])
            v[f"force_end.{name}"] = float(end[i])
        sim = self.sim
        touching, largest = sim.contact_summary()
        v["touching_pairs"] = float(touching)
        v["max_overlap_fraction"] = largest
        v["dem_steps"] = float(sim.step_count)
        v["dem_kinetic_energy"] = sim.kinetic_energy()
        v["dem_dt"] = float(sim.dt)

    def get_state(self) -> dict:
        """Complete state (plain arrays and numbers): the DEM engine's state (bodies, tangential
        springs, pair list, forces, time), the hull's end pose and velocity, the outputs, time."""
        if self.sim is None:
            raise RuntimeError("RidgeForceElement.get_state: not initialised")
        state = {f"sim.{k}": np.array(v) for k, v in self.sim.save_state().items()}
        state["element.end_pose"] = self._end_pose.copy()
        state["element.end_twist"] = self._end_twist.copy()
        state["element.values"] = np.array([self.values[k] for k in sorted(self.values)])
        state["element.time"] = float(self.time)
        state["element.dem_dt"] = float(self.sim.dt)
        if self.maps is not None:
            state.update({f"maps.{k}": v for k, v in self.maps.state().items()})
        return state

    def set_state(self, state: dict) -> None:
        self.prepare()
        sim_state = {k[4:]: np.asarray(v) for k, v in state.items() if k.startswith("sim.")}
        self.sim.restore_state(sim_state)
        self.sim.dt = float(state["element.dem_dt"])
        self._end_pose = np.array(state["element.end_pose"], dtype=float)
        self._end_twist = np.array(state["element.end_twist"], dtype=float)
        for key, value in zip(sorted(self.values), np.asarray(state["element.values"])):
            self.values[key] = float(value)
        self.time = float(state["element.time"])
        if self.maps is not None:
            if "maps.samples" not in state:
                raise ValueError("the state has no hull maps' sums, and this element samples "
                                 "them (parameter maps or maps_file): a state of another "
                                 "element")
            self.maps.set_state({k[5:]: v for k, v in state.items() if k.startswith("maps.")})
            self._maps_restored = True     # the next step rewrites maps_file with these sums
        self.refusal_reason = None
