"""Punch test (source study §4.2, Tables 7-8, eq. 45): a cylinder lowered at constant speed
through a built ridge, and the same descent in open water subtracted.

Set-up (choices the source leaves open are marked "assumed"):

- The punch is a convex prism with ``punch.facet_count`` side facets (Fig. 37 mesh), base
  centred on (position_x, position_y). Its polygon radius is chosen so that the polygon's area
  equals the cylinder's, pi r^2 (assumed: the displaced volume, hence buoyancy, is that of the
  Table 7 cylinder for any facet count). It is a kinematic structure of the DEM (prescribed
  motion, Young's modulus punch.young_modulus, friction punch.friction_coefficient).
- Motion: the base starts ``start_height`` above the level-ice top surface (z = h (1 - rho_i /
  rho_w)) and moves down at ``punch.speed``; the run ends when the base is
  ``stop_depth_below_keel`` below the keel bottom (the keel depth recorded in the ridge file by
  the creation; the scene's keel_height if absent), or at punch.max_time.
- "Consolidated layer absent" (Table 8 experiment): there is no layer the punch must break and
  no freeze bond (only the Table 8 cohesion Y_coh A0, Y_coh = cohesion_coefficient x Y =
  9.09 Pa, dem_core.config.assembly.cohesion_modulus). Planes act on rubble only, never on the
  punch. When the scene lists ``level_ice``, the level-ice underside plane of the creation
  stays (assumed: it stands for the surrounding level ice, holds the keel's net buoyancy exactly
  as in the built ridge, and keeps displaced rubble from rising above the ice underside);
  without ``level_ice`` the rubble floats against the free surface, held by buoyancy alone.
  The ridge-length end walls (y = 0, y = length) stay (the basin walls); the auxiliary creation
  planes are gone.
- Force (one convention for every column, N, vertical): ``force`` is the load the punch puts on
  its rod, positive DOWNWARD (a load cell's reading: in open water it is weight minus buoyancy),

      force = m g - B(depth) - F_contact,z - F_drag,z

  where F_contact,z is the vertical DEM contact force of the rubble on the punch (z up; the
  engine's structure wrench), B = rho_w g V_submerged (V from clipping the punch mesh at z = 0)
  and F_drag,z = +1/2 rho_w C_d A v^2 (upward, opposing the descent, water.drag_coefficient,
  base area A, only once the base is wet, only if the scene lists ``drag``). The rod force that
  holds the prescribed motion is -force (z up).
- Open water (eq. 45): the same descent with no rubble; then F_contact = 0, so it needs no DEM:
  force_open_water = m g - B - F_drag, evaluated on the same schedule of output times and
  interpolated (linear in depth) at the ridge run's depths.
- force_net = force - force_open_water = -F_contact,z (+ any drag difference, zero here):
  NEGATIVE while the ridge resists the punch. ``resistance`` = -force_net (the ridge's upward
  resistance, positive) is written too, and plotted.
- Each CSV row is one output interval of ``output.csv_every`` steps: force is the mean over
  those steps, time and depth are the means of the same steps (depth of the punch base below
  the waterline, positive down, m).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dem_core.config.assembly import ridge_simulation, ridge_world_builder, warn_sliver
from dem_core.io.results import RunResult, read_result_csv, write_result_csv
from dem_core.io.ridgefile import RidgeData
from dem_core.config.scene import Scene

__all__ = ["CSV_COLUMNS", "punch_prism", "punch_schedule", "open_water_force",
           "net_force_columns", "read_punch_checkpoint", "punch_fingerprint", "run_punch",
           "write_punch_csv", "read_punch_csv"]

CSV_COLUMNS = ("time", "depth", "force", "force_open_water", "force_net", "resistance",
               "force_contact", "buoyancy")


def punch_prism(diameter: float, height: float, facet_count: int) -> np.ndarray:
    """Vertices (2k, 3) m of the punch prism in its frame: base centred at the origin (z = 0),
    top at z = height; polygon area = pi (diameter/2)^2 (equal-area polygon)."""
    if not (math.isfinite(diameter) and diameter > 0):
        raise ValueError(f"diameter: must be > 0 m, got {diameter!r}")
    if not (math.isfinite(height) and height > 0):
        raise ValueError(f"height: must be > 0 m, got {height!r}")
    if int(facet_count) != facet_count or facet_count < 3:
        raise ValueError(f"facet_count: must be an integer >= 3, got {facet_count!r}")
    k = int(facet_count)
    r = 0.5 * diameter
    r_poly = r * math.sqrt(2.0 * math.pi / (k * math.sin(2.0 * math.pi / k)))
    phi = 2.0 * math.pi * np.arange(k) / k
    ring = np.column_stack([r_poly * np.cos(phi), r_poly * np.sin(phi)])
    return np.vstack([np.column_stack([ring, np.zeros(k)]),
                      np.column_stack([ring, np.full(k, height)])])


def _submerged_volume(vertices_local: np.ndarray, base_z: float, water_level: float = 0.0):
    """Submerged volume (m^3) of the punch prism with its base at z = base_z, from clipping the
    mesh at the free surface (dem_core.engine.overlap.halfspace_clip_kernel)."""
    from dem_core.engine.geometry import pack_polyhedra
    from dem_core.engine.overlap import halfspace_clip_kernel, make_overlap_scratch
    geom = _PRISM_CACHE.get(id(vertices_local))
    if geom is None or geom[0] is not vertices_local:
        g = pack_polyhedra([vertices_local])
        poly = make_overlap_scratch(g)[0]
        geom = (vertices_local, g, poly)
        _PRISM_CACHE.clear()
        _PRISM_CACHE[id(vertices_local)] = geom
    _, g, poly = geom
    # the pack keeps the given coordinates; clip in the prism frame at z = water - base_z
    vol, *_ = halfspace_clip_kernel(0, np.array([0.0, 0.0, 1.0]), water_level - base_z,
                                    g.vertices, g.face_normal, g.face_d, g.face_offset,
                                    g.loop_offset, g.loop_vertex, g.vert_offset, poly)
    return float(vol)


_PRISM_CACHE: dict = {}


@dataclass
class PunchSchedule:
    """Prescribed descent: base z(t) = start_z - speed t, for t in [0, end_time] (s, m)."""

    start_z: float
    speed: float
    end_depth: float
    end_time: float
    keel_depth: float

    def base_z(self, t):
        """Height of the base (m, z up; negative below the waterline) at time(s) t (s)."""
        return self.start_z - self.speed * t


def punch_schedule(scene: Scene, ridge: RidgeData | None = None) -> PunchSchedule:
    """Start height, end depth and duration of the descent (module docstring)."""
    p, r = scene.punch, scene.ridge
    if p is None:
        raise ValueError("scene.kind: a punch run needs a punch scene ([punch] section)")
    keel = r.keel_height
    if ridge is not None:
        keel = float((ridge.metadata.get("creation") or {}).get("keel_depth") or keel)
    ice_top = r.level_ice_thickness * (1.0 - r.ice_density / scene.water.density)
    start_z = ice_top + p.start_height
    end_depth = keel + p.stop_depth_below_keel
    if p.height <= end_depth:
        raise ValueError(f"punch.height: {p.height:g} m would be fully submerged at the end depth "
                         f"{end_depth:g} m (keel depth {keel:g} m + punch.stop_depth_below_keel)")
    end_time = (start_z + end_depth) / p.speed
    if p.max_time is not None:
        end_time = min(end_time, p.max_time)
    return PunchSchedule(start_z=start_z, speed=p.speed, end_depth=end_depth,
                         end_time=end_time, keel_depth=keel)


def _hydro_force(scene: Scene, vertices_local, base_z: float) -> tuple[float, float]:
    """(buoyancy B, drag F_drag,z) in N, both upward, on the descending punch."""
    p = scene.punch
    rho, g = scene.water.density, scene.scene.gravity
    buoyancy = rho * g * _submerged_volume(vertices_local, base_z) if scene.scene.has(
        "buoyancy") else 0.0
    drag = 0.0
    if scene.scene.has("drag") and base_z < 0.0:
        area = math.pi * (0.5 * p.diameter) ** 2
        drag = 0.5 * rho * scene.water.drag_coefficient * area * p.speed ** 2
    return buoyancy, drag


def _weight(scene: Scene) -> float:
    return scene.punch.mass * scene.scene.gravity if scene.scene.has("gravity") else 0.0


def open_water_force(scene: Scene, times, schedule: PunchSchedule | None = None):
    """Open-water run on the given output times: (depth (n,), force (n,)) in m and N."""
    schedule = punch_schedule(scene) if schedule is None else schedule
    p = scene.punch
    verts = punch_prism(p.diameter, p.height, p.facet_count)
    times = np.asarray(times, dtype=float)
    depth = -schedule.base_z(times)
    force = np.empty_like(depth)
    weight = _weight(scene)
    for i, d in enumerate(depth):
        b, f_d = _hydro_force(scene, verts, -d)
        force[i] = weight - b - f_d
    return depth, force


def _punch_world(scene: Scene, ridge: RidgeData, schedule: PunchSchedule):
    p, r = scene.punch, scene.ridge
    builder, planes = ridge_world_builder(scene, ridge)
    x = r.center_x if p.position_x is None else p.position_x
    y = 0.5 * r.length if p.position_y is None else p.position_y
    verts = punch_prism(p.diameter, p.height, p.facet_count)
    structure = builder.add_structure([verts], position=(x, y, schedule.start_z),
                                      young_modulus=p.young_modulus,
                                      friction=p.friction_coefficient,
                                      velocity=(0.0, 0.0, -p.speed), name="punch")
    return builder.build(), structure, planes, verts


_ROWS = ("time", "depth", "force_contact", "buoyancy", "drag", "force")


def punch_fingerprint(scene: Scene, ridge: RidgeData) -> str:
    """sha256 of the punch run's inputs (every scene value, every ridge array): a checkpoint is
    continued only by the same run."""
    from dem_core.io.checkpoint import fingerprint
    return fingerprint("punch", scene, *(ridge.arrays[k] for k in sorted(ridge.arrays)))


def net_force_columns(scene: Scene, schedule: PunchSchedule, rows: dict) -> dict:
    """The CSV columns (:data:`CSV_COLUMNS`) from a run's rows (time s, depth m, force N, ...):
    adds the open-water run's force on the same output times (eq. 45: same descent, no rubble),
    force_net = force - force_open_water and resistance = -force_net (N)."""
    columns = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    ow_depth, ow_force = open_water_force(scene, columns["time"], schedule)
    order = np.argsort(ow_depth)
    columns["force_open_water"] = np.interp(columns["depth"], ow_depth[order], ow_force[order])
    columns["force_net"] = columns["force"] - columns["force_open_water"]
    columns["resistance"] = -columns["force_net"]
    return columns


def read_punch_checkpoint(path, scene: Scene) -> dict:
    """The CSV columns of the rows a punch run's checkpoint holds so far (a run still going,
    or one stopped part way): the curve up to the depth reached, as :func:`read_punch_csv`
    gives a finished run's. Raises CheckpointError naming the file when it is not a readable
    punch checkpoint. The inputs' fingerprint is not checked: ``scene`` only supplies the
    open-water run (give the run's own scene)."""
    from dem_core.io.checkpoint import read_checkpoint
    _, run = read_checkpoint(path, "punch")
    return net_force_columns(scene, punch_schedule(scene), {k: run[k] for k in _ROWS})


def run_punch(scene: Scene, ridge: RidgeData, *, progress=None, vtk_series=None,
              vtk_every: int = 0, max_time: float | None = None, checkpoint=None,
              checkpoint_interval: float = 600.0, allow_large: bool = False) -> RunResult:
    """Run the punch test of ``scene`` through ``ridge`` (module docstring); returns the rows
    (:data:`CSV_COLUMNS` and drag, N) and the run figures in ``info``. max_time s: optional
    cap below the schedule's end time (tests).

    checkpoint: path of a checkpoint file (:mod:`dem_core.io.checkpoint`). If it exists the run
    continues from it (bit for bit the same run; CheckpointError if it belongs to other inputs);
    the state is saved there every ``checkpoint_interval`` s of wall time (at an output row) and
    at the end. The caller removes it once the results are safely written.

    allow_large lifts the step limit of :mod:`dem_core.engine.limits` (RunLimitError before the run);
    inside :func:`dem_core.engine.limits.deferred_interrupt` Ctrl-C stops the run at the next output
    row with :class:`dem_core.engine.limits.RunInterrupted`, after saving the checkpoint (if any).
    Non-finite output rows raise SimulationError.
    """
    from dem_core.io.checkpoint import LongRun
    from dem_core.engine.errors import SimulationError
    from dem_core.engine.limits import check_steps

    long_run = LongRun(checkpoint, "punch",
                       punch_fingerprint(scene, ridge) if checkpoint is not None else None,
                       checkpoint_interval, save_state=lambda: (
                           sim.save_state(),
                           {k: np.asarray(v, dtype=float) for k, v in rows.items()}))
    schedule = punch_schedule(scene, ridge)
    end_time = schedule.end_time if max_time is None else min(schedule.end_time, max_time)
    world, s, planes, verts = _punch_world(scene, ridge, schedule)
    sim = ridge_simulation(scene, world, ridge)
    dt = sim.dt
    check_steps(end_time, dt, "the punch run (travel / punch.speed)", allow_large=allow_large)
    warn_sliver(sim)
    every = scene.output.csv_every
    weight = _weight(scene)
    g = world.geometry
    punch_body = int(world.kinematic_bodies[0])
    rows = {k: [] for k in _ROWS}
    resumed_from = None
    saved = long_run.resume()
    if saved is not None:
        sim.restore_state(saved[0])
        rows = {k: [float(x) for x in saved[1][k]] for k in _ROWS}
        resumed_from = sim.time
        if progress is not None and hasattr(progress, "continued_from"):
            progress.continued_from(sim.time, sim.step_count)

    def write_vtk():
        if vtk_series is None:
            return
        dyn = world.dynamic_bodies
        v0, v1 = g.vert_offset[punch_body], g.vert_offset[punch_body + 1]
        t0, t1 = g.tri_offset[punch_body], g.tri_offset[punch_body + 1]
        from dem_core.io.vtk import rotate_to_world
        pv = rotate_to_world(g.vertices[v0:v1], np.array([0, v1 - v0]),
                             world.position[punch_body:punch_body + 1],
                             world.quaternion[punch_body:punch_body + 1])
        # rubble bodies are 0..n-1 (added first); the punch is the last body
        n = dyn.size
        vtk_series.write_frame(sim.time, particles=dict(
            vertices=g.vertices[:g.vert_offset[n]], vert_offset=g.vert_offset[:n + 1],
            triangles=g.triangles[:g.tri_offset[n]], tri_offset=g.tri_offset[:n + 1],
            position=world.position[:n], quaternion=world.quaternion[:n],
            velocity=world.velocity[:n]),
            structures={"punch": (pv, g.triangles[t0:t1] - v0)})

    if resumed_from is None:
        write_vtk()
    next_vtk = None
    if vtk_every > 0:
        next_vtk = (sim.step_count // vtk_every + 1) * vtk_every
    total_steps = int(math.floor(end_time / dt + 1e-9))
    while sim.step_count < total_steps:
        n_steps = min(every, total_steps - sim.step_count)
        t_before = sim.time
        sim.step(n_steps)
        force, _ = sim.structure_wrench(s, mean=True)
        t_mean = t_before + 0.5 * (n_steps + 1) * dt     # mean time of the steps' end states
        base_z = schedule.base_z(t_mean)
        b, f_d = _hydro_force(scene, verts, base_z)
        rows["time"].append(t_mean)
        rows["depth"].append(-base_z)
        rows["force_contact"].append(float(force[2]))
        rows["buoyancy"].append(b)
        rows["drag"].append(f_d)
        rows["force"].append(weight - b - f_d - float(force[2]))
        if progress is not None:
            progress.update(sim.time, sim.step_count)
        if next_vtk is not None and sim.step_count >= next_vtk:
            write_vtk()
            next_vtk += vtk_every
        long_run.check(sim.time)
    long_run.save()
    columns = net_force_columns(scene, schedule, rows)
    for name, values in columns.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise SimulationError(punch_body, float(columns["time"][bad[0]]) if
                                  np.isfinite(columns["time"][bad[0]]) else sim.time,
                                  "non-finite output", f"column {name} = {values[bad[0]]} in "
                                  f"row {int(bad[0])}")
    info = dict(scene=scene.name, dt=dt, steps=sim.step_count, simulated_time=sim.time,
                n_particles=int(world.dynamic_bodies.size), keel_depth=schedule.keel_depth,
                start_z=schedule.start_z, end_depth=schedule.end_depth,
                wall_time=long_run.wall_time(), weight=weight,
                resumed_from=resumed_from,
                planes=sorted(planes), time_shares=sim.time_shares())
    return RunResult(columns, info)


def write_punch_csv(path, result: RunResult):
    """Write the punch CSV (columns :data:`CSV_COLUMNS`, SI units, 10 significant digits,
    ``result.comment`` as the header) atomically; returns the path."""
    return write_result_csv(path, result, CSV_COLUMNS)


def read_punch_csv(path) -> RunResult:
    """A punch CSV's columns (:func:`dem_core.io.results.read_result_csv`); ValueError naming
    the file unless it has the columns depth and force_net."""
    return read_result_csv(path, ("depth", "force_net"), what="punch CSV")
