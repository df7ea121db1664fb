"""The ship run of a scene (``ridge ship``): the Table 9 ship through a built ridge, run
monolithic (the reference), co-simulated with FMUs by the fmpy master, or by OSP's libcosim.

Every mode runs the same system, described once from the scene
(:func:`ridge_cosim.ship_system.describe_ship_system`: instances, parameters, connections, inputs;
the scene carries the engine settings, :func:`dem_core.config.scene.with_engine_settings`);
:func:`run_ship` chooses the backend:

* ``monolithic``: one :class:`models.system.System` whose step is the DEM time step; the ship's
  equations advance at every DEM step with that step's ridge wrench (no FMU boundary).
* ``cosim``: the ship-component FMUs (``ridge fmus``) and the ridge FMU (``ridge fmu``) under
  :class:`ridge_cosim.master.Network`, communication step ``step``, Gauss–Seidel (ship first: the
  force elements see the ship state at the step end; the ridge FMU moves the hull on a cubic
  Hermite between the step's end states) or Jacobi (everyone sees the step-start values; the
  ridge FMU moves the hull with the step-start velocity, or, with ``extrapolation``, on a Hermite
  to the linearly extrapolated end state), or an error-controlled step (``tolerance``).
* ``osp``: the same FMUs in libcosim from an ``OspSystemStructure.xml`` (:mod:`ridge_cosim.osp`),
  fixed step, Jacobi (libcosim's fixed-step algorithm).

The run ends at ``ship.max_time`` or once the CG reaches the x at which the stern is
``ship.end_clearance`` past the ridge (:func:`ridge_cosim.ship_system.ship_end_x`), whichever first.
The options come in records (:class:`RunOptions`, :class:`CouplingOptions`,
:class:`OutputOptions`, :func:`run_ship_with`); :func:`run_ship` takes them as keywords.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dem_core.io.results import RunResult, read_result_csv, write_result_csv
from ridge_plots.ship import part_names_of  # noqa: F401 (re-exported: the loads' column names)

from .ship_system import (COMPONENT_PATHS, describe_ship_system,  # noqa: F401 (re-exported)
                          monolithic_system, ridge_motion, scene_table_file, ship_effects,
                          ship_end_x)

__all__ = ["CSV_COLUMNS", "MODES", "CouplingOptions", "OutputOptions", "RunOptions",
           "part_names_of", "run_ship",
           "run_ship_with", "write_ship_csv", "read_ship_csv"]

MODES = ("monolithic", "cosim", "osp")
COUPLINGS = ("gauss-seidel", "jacobi")

#: CSV column -> (component instance, signal); SI units.
SIGNALS = {
    "x": ("ship", "state.x"), "z": ("ship", "state.z"), "pitch": ("ship", "state.pitch"),
    "vx": ("ship", "state.vx"), "vz": ("ship", "state.vz"),
    "ridge_fx": ("ridge", "force.fx"), "ridge_fz": ("ridge", "force.fz"),
    "ridge_my": ("ridge", "force.my"), "level_ice_fx": ("level_ice", "force.fx"),
    "thrust": ("propeller", "thrust"), "propeller_fx": ("propeller", "force.fx"),
    "open_water_fx": ("open_water", "force.fx"), "hydrostatics_fz": ("hydrostatics", "force.fz"),
    "touching_pairs": ("ridge", "touching_pairs"), "dem_steps": ("ridge", "dem_steps"),
    "max_overlap_fraction": ("ridge", "max_overlap_fraction"),
    "dem_kinetic_energy": ("ridge", "dem_kinetic_energy"),
}
#: Columns every ship CSV has (SPEC §3); a component the scene lacks gives zeros.
CSV_COLUMNS = ("time",) + tuple(SIGNALS)


def _ridge_path(ridge, work: Path) -> Path:
    if isinstance(ridge, (str, Path)):
        return Path(ridge)
    from dem_core.io.ridgefile import save_ridge
    path = work / "ridge.npz"
    meta = {k: v for k, v in ridge.metadata.items() if k not in ("code_version", "checksum")}
    meta.setdefault("scene", "unknown")
    meta.setdefault("seed", 0)
    save_ridge(path, dict(ridge.arrays), meta)
    return path


def _load_ridge(ridge):
    if isinstance(ridge, (str, Path)):
        from dem_core.io.ridgefile import load_ridge
        return load_ridge(ridge)
    return ridge


def _columns_from(results: dict, present: set, n: int) -> dict:
    columns = {"time": np.asarray(results["time"], dtype=float)}
    for column, (instance, signal) in SIGNALS.items():
        key = f"{instance}.{signal}"
        columns[column] = (np.asarray(results[key], dtype=float) if instance in present
                           else np.zeros(n))
    return columns


def _truncate(columns: dict, end_x: float) -> dict:
    """Cut the rows after the first one at which the CG reached end_x."""
    past = np.flatnonzero(columns["x"] >= end_x)
    if past.size:
        k = past[0] + 1
        return {key: value[:k] for key, value in columns.items()}
    return columns


@dataclass(frozen=True)
class CouplingOptions:
    """How the FMUs are coupled (cosim, osp): communication ``step`` s (None = 0.01 s; with
    ``tolerance`` the first step), ``coupling`` (gauss-seidel or jacobi; osp: jacobi),
    ``extrapolation`` (Jacobi: inputs extrapolated to the step end), ``tolerance`` (an
    error-controlled step, :class:`ridge_cosim.master.Network`)."""

    step: float | None = None
    coupling: str = "gauss-seidel"
    extrapolation: bool = False
    tolerance: float | None = None


@dataclass(frozen=True)
class OutputOptions:
    """What a run writes besides the totals: monolithic rows every ``output_every`` DEM steps
    (None = ``output.csv_every``), ``views`` (:class:`ridge_cosim.ship_views.ViewOptions`),
    ``loads`` (the per-part and per-region columns), ``maps`` (a folder for the hull maps;
    implies ``loads``)."""

    output_every: int | None = None
    views: object = None
    loads: bool = False
    maps: object = None

    @property
    def wants_loads(self) -> bool:
        return self.loads or self.maps is not None

    @property
    def loads_option(self) -> str:
        """The option that asked for the loads, as the user typed it."""
        return "--maps" if self.maps is not None else "--loads"


@dataclass(frozen=True)
class RunOptions:
    """How a run goes: ``max_time`` s (caps ``ship.max_time``), ``progress`` (an object with
    ``update(sim_time, steps)``), ``checkpoint`` file and ``checkpoint_interval`` s
    (monolithic), ``allow_large`` (lift the step limits), ``force`` (the ridge FMU uses its
    ridge file even if built for another ridge), ``fmu_dir`` (where the FMUs are built) or
    ``fmus`` ({instance: FMU path} built before)."""

    max_time: float | None = None
    progress: object = None
    checkpoint: object = None
    checkpoint_interval: float = 600.0
    allow_large: bool = False
    force: bool = False
    fmu_dir: object = None
    fmus: dict | None = None


@dataclass(frozen=True)
class _Run:
    """What run_ship works out before a backend runs: the system, its end, the options."""

    system: object            # ridge_cosim.ship_system.ShipSystem
    ridge: object
    mode: str
    end_time: float
    end_x: float
    hull: object
    run: RunOptions
    coupling: CouplingOptions
    output: OutputOptions

    @property
    def scene(self):
        return self.system.scene

    @property
    def has_ridge(self) -> bool:
        return "ridge" in self.system.components


_RECORDS = {cls: tuple(f.name for f in dataclasses.fields(cls))
            for cls in (CouplingOptions, OutputOptions, RunOptions)}


def run_ship(scene, ridge=None, *, mode: str = "monolithic", **keywords) -> RunResult:
    """Run the ship scene (module docstring). ``ridge``: a ridge file path or RidgeData (needed
    when the scene lists ``ridge_contact``). The keywords are the fields of the option records
    (:func:`run_ship_with` takes the records): :class:`CouplingOptions` (``step``,
    ``coupling``, ``extrapolation``, ``tolerance``), :class:`OutputOptions`
    (``output_every``, ``views``, ``loads``, ``maps``), :class:`RunOptions` (``max_time``,
    ``progress``, ``checkpoint``, ``checkpoint_interval``, ``allow_large``, ``force``,
    ``fmu_dir``, ``fmus``), and the engine settings ``frac``, ``sleep_speed``,
    ``contact_reuse`` (None = the scene's ``ridge.*``), which make the scene with those
    settings (:func:`dem_core.config.scene.with_engine_settings`, checked by the scene's field specs)
    that every backend runs."""
    from dem_core.config.scene import ENGINE_SETTINGS, with_engine_settings
    unknown = sorted(set(keywords) - set(ENGINE_SETTINGS)
                     - {name for names in _RECORDS.values() for name in names})
    if unknown:
        raise TypeError(f"run_ship: unexpected keyword argument(s) {unknown}")
    records = {cls: cls(**{k: keywords[k] for k in names if k in keywords})
               for cls, names in _RECORDS.items()}
    settings = {k: keywords[k] for k in ENGINE_SETTINGS if keywords.get(k) is not None}
    for name, value in settings.items():   # numbers, not strings that look like them
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: must be a number, got {value!r}")
    scene = with_engine_settings(scene, **settings)
    return run_ship_with(scene, ridge, mode, records[RunOptions], records[CouplingOptions],
                         records[OutputOptions])


def run_ship_with(scene, ridge, mode: str, run: RunOptions, coupling: CouplingOptions,
                  output: OutputOptions) -> RunResult:
    """:func:`run_ship` with its option records; ``scene`` carries the engine settings to run
    with. Builds the system once (:func:`ridge_cosim.ship_system.describe_ship_system`) and runs it
    in the backend ``mode``: monolithic (one process), cosim (the fmpy master) or osp
    (libcosim). A run of more DEM steps than :data:`dem_core.engine.limits.MAX_STEPS`, or of more
    communication steps (ship.max_time / ``step``; with ``tolerance`` / (``step`` / 1024)), is
    refused before it starts (RunLimitError) unless ``allow_large``. ``loads``: where the ridge
    pushes (issue 31 part 3), the columns :func:`models.hull_loads.load_columns` after the
    totals: monolithic from the ridge element, cosim and osp from the ridge FMU's
    ``loads_file``; ``maps``: the hull maps (:mod:`models.hull_maps`), monolithic in the
    process, cosim and osp inside the ridge FMU, which writes them to its ``maps_file``, read
    back here. ``views`` (monolithic and cosim) is written by the end of the run, what it wrote
    in ``info["views"]``."""
    plan = _plan(scene, ridge, mode, run, coupling, output)
    wall0 = _time.perf_counter()
    if mode == "monolithic":
        columns, info = _run_monolithic(plan)
    else:
        columns, info = _run_cosimulation(plan)
    columns = _truncate(columns, plan.end_x)
    if ridge is not None and plan.has_ridge:
        info.setdefault("pieces", _load_ridge(ridge).n_bodies)
    info.update(scene=scene.name, mode=mode, end_x=plan.end_x, end_time=plan.end_time,
                wall_time=_time.perf_counter() - wall0,
                passed=bool(columns["x"][-1] >= plan.end_x))
    vx = columns["vx"]
    k = int(np.argmin(vx))
    info.update(arrival_speed=float(vx[0]), min_speed=float(vx[k]),
                min_speed_time=float(columns["time"][k]), final_speed=float(vx[-1]))
    return RunResult(columns, info)


def _plan(scene, ridge, mode, run: RunOptions, coupling: CouplingOptions,
          output: OutputOptions) -> _Run:
    """The checks before a run, and the system it runs (one description for every backend)."""
    if mode not in MODES:
        raise ValueError(f"mode: {mode!r} must be one of {', '.join(MODES)}")
    if coupling.coupling not in COUPLINGS:
        raise ValueError(f"coupling: {coupling.coupling!r} must be one of {', '.join(COUPLINGS)}")
    if scene.ship is None:
        raise ValueError(f"scene.kind: {scene.kind!r}; a ship run needs a ship scene")
    effects = ship_effects(scene)
    if "ridge" in effects and ridge is None:
        raise ValueError("ridge: the scene lists ridge_contact; give its built ridge file "
                         "(ridge build SCENE.toml -o RIDGE.npz)")
    max_time = run.max_time
    end_time = scene.ship.max_time if max_time is None else min(max_time, scene.ship.max_time)
    if not (math.isfinite(end_time) and end_time > 0):
        raise ValueError(f"max_time = {max_time!r} s must be > 0")
    if mode != "monolithic":
        coupling = _checked_coupling(mode, coupling, end_time, run.allow_large)
    from models.scene_hull import scene_hull
    hull = scene_hull(scene.ship)
    end_x = ship_end_x(scene, hull)
    views = output.views
    if views is not None and not views.wanted:
        output = dataclasses.replace(output, views=None)
        views = None
    if views is not None:
        if mode == "osp":
            raise ValueError("--vtk/--views/--animation: not with mode osp (libcosim gives no "
                             "access to the ridge FMU's state); use mode cosim or monolithic")
        if "ridge" not in effects:
            raise ValueError(f"--vtk/--views/--animation: scene {scene.name!r} lists no "
                             f"ridge_contact, so there is no rubble to show")
        views.check(end_time)
    if output.wants_loads and "ridge" not in effects:
        raise ValueError(f"--loads/--maps: scene {scene.name!r} lists no ridge_contact, so "
                         f"nothing pushes on the hull")
    system = describe_ship_system(scene, coupling=coupling.coupling,
                                  extrapolation=coupling.extrapolation)
    return _Run(system, ridge, mode, end_time, end_x, hull, run, coupling, output)


def _checked_coupling(mode, coupling: CouplingOptions, end_time, allow_large) -> CouplingOptions:
    """The coupling a co-simulation runs (osp: fixed-step Jacobi; the default step 0.01 s),
    its communication steps checked against the run limit."""
    if mode == "osp":
        coupling = dataclasses.replace(coupling, coupling="jacobi", extrapolation=False)
    step = 0.01 if coupling.step is None else float(coupling.step)
    if not (math.isfinite(step) and 0 < step <= end_time):
        raise ValueError(f"--step = {step!r} s must be in (0, {end_time}]")
    tolerance = coupling.tolerance
    if not allow_large:
        # the communication steps count against the same limit as the DEM steps: with
        # --tolerance the step may shrink to --step / 1024 (ridge_cosim.master.Network.run)
        from dem_core.engine.limits import check_steps
        smallest = step / 1024 if tolerance is not None else step
        check_steps(end_time, smallest,
                    "--step (communication steps: ship.max_time / --step"
                    + (" x 1024, the smallest step --tolerance may take)"
                       if tolerance is not None else ")"),
                    kind="communication steps",
                    hint="take a larger --step (or a shorter --max-time)")
    return dataclasses.replace(coupling, step=step)


def _loads_columns(path, times) -> dict:
    """The ridge FMU's loads file (fmu_ridge.ridge_element, parameter loads_file) on the run's
    rows: for each row time the file's last row at that time (a step the master retried after
    restoring the FMU's state is written again; the last one is the one kept)."""
    data = dict(read_result_csv(path, ("time",), what="the ridge FMU's loads file"))
    t = data.pop("time")
    last = {}
    for i, ti in enumerate(t):
        last[round(float(ti), 9)] = i
    rows = np.array([last.get(round(float(ti), 9), -1) for ti in times])
    return {name: np.where(rows >= 0, values[np.maximum(rows, 0)], np.nan)
            for name, values in data.items()}


def _system_state(system) -> dict:
    state = {"system.time": np.float64(system.time)}
    for name, component in system.components.items():
        for key, value in component.get_state().items():
            state[f"{name}.{key}"] = value
    return state


def _set_system_state(system, state: dict) -> None:
    system.time = float(state["system.time"])
    for name, component in system.components.items():
        prefix = f"{name}."
        component.set_state({k[len(prefix):]: v for k, v in state.items()
                             if k.startswith(prefix)})


def initial_overlap(scene, hull, ridge_data, shift: float = 0.0):
    """Where the hull at its start pose (ship.initial_position, level) cuts into the ridge:
    ``(part index, part name, depth m, retreat m)`` of the hull part a rubble corner lies
    deepest in (depth: that corner's distance inside the part), retreat: how far the ship must
    move back (-x) for no rubble corner to lie inside that part (it may then lie in the part
    behind: :func:`clearing_retreat`); None when none does. ``shift`` m: the ship moved by
    that much along x first."""
    from dem_core.engine.quaternion import quaternion_to_matrix
    p0 = np.asarray(scene.ship.initial_position, dtype=float) + np.array([shift, 0.0, 0.0])
    off = ridge_data.arrays["vert_offset"]
    verts = ridge_data.arrays["vertices"]
    corners = np.empty_like(verts)
    for i in range(ridge_data.n_bodies):
        r = quaternion_to_matrix(ridge_data.arrays["quaternion"][i])
        corners[off[i]:off[i + 1]] = verts[off[i]:off[i + 1]] @ r.T + \
            ridge_data.arrays["position"][i]
    worst, retreat = None, 0.0
    for k, part in enumerate(hull.parts):
        v = part.vertices + p0
        tri = part.triangles
        n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
        norm = np.linalg.norm(n, axis=1)
        keep = norm > 0
        n = n[keep] / norm[keep, None]
        d = np.einsum("ij,ij->i", n, v[tri[keep, 0]])
        lo, hi = v.min(axis=0), v.max(axis=0)
        near = corners[np.all((corners >= lo) & (corners <= hi), axis=1)]
        if near.size == 0:
            continue
        gap = d[None, :] - near @ n.T            # > 0 inside each plane
        inside = np.all(gap > 0, axis=1)
        if not np.any(inside):
            continue
        depth = gap[inside].min(axis=1)          # distance to the nearest face
        j = int(np.argmax(depth))
        if worst is None or depth[j] > worst[2]:
            worst = (k, part.name, float(depth[j]))
        # moving the ship by -s moves each corner by +s relative to the part: it leaves
        # through the first face ahead of it (n_x > 0)
        ahead = n[:, 0] > 1e-12
        if np.any(ahead):
            s_exit = (gap[inside][:, ahead] / n[ahead, 0]).min(axis=1)
            retreat = max(retreat, float(s_exit.max()))
        else:   # pragma: no cover - a closed part has a face ahead
            retreat = max(retreat, float(hi[0] - lo[0]))
    return None if worst is None else (*worst, retreat)


def _refuse_initial_overlap(scene, hull, ridge_data, engine_message: str) -> None:
    """A ship that starts inside the ridge: one line naming the hull part, the depth and how
    far to move the ship (ValueError: the CLI's exit 2), instead of the first step's refusal."""
    found = initial_overlap(scene, hull, ridge_data)
    x0 = scene.ship.initial_position[0]
    where = ", ".join(f"{c:g}" for c in scene.ship.initial_position)
    if found is None:
        raise ValueError(f"ship.initial_position = ({where}) m: the ship starts in the ridge "
                         f"(engine at t = 0: {engine_message}); move it back (x below {x0:g} m)")
    k, name, depth, _ = found
    retreat = clearing_retreat(scene, hull, ridge_data)
    move = retreat + scene.ridge.rubble_thickness      # one piece thickness of margin
    raise ValueError(
        f"ship.initial_position = ({where}) m: the hull starts cutting into the ridge: hull "
        f"part {k} ({name!r}) holds a rubble corner {depth:.3g} m deep; move the ship back at "
        f"least {retreat:.3g} m, e.g. ship.initial_position x = {x0 - move:.4g} m (engine at "
        f"t = 0: {engine_message})")


def clearing_retreat(scene, hull, ridge_data, max_rounds: int = 100) -> float:
    """How far (m) the ship must move back (-x) from its start for no rubble corner to lie in
    any hull part (a corner leaving one part may enter the part behind: repeated)."""
    total = 0.0
    for _ in range(max_rounds):
        found = initial_overlap(scene, hull, ridge_data, shift=-total)
        if found is None:
            break
        total += found[3] + 1e-6
    return total


def _check_start_pose(scene, element) -> None:
    """The ridge element at the ship's start pose (before the FMUs): a deep overlap there is
    refused naming the hull part (:func:`_refuse_initial_overlap`)."""
    x, y, z = scene.ship.initial_position
    vx, vy, vz = scene.ship.initial_velocity
    for key, value in zip(("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy",
                           "wz"), (x, y, z, 0.0, 0.0, 0.0, vx, vy, vz, 0.0, 0.0, 0.0)):
        element.values[f"hull.{key}"] = float(value)
    element.initialize(0.0)
    if element.initial_problem:
        _refuse_initial_overlap(scene, element.hull, element.ridge_data, element.initial_problem)


def _check_dem_steps(end_time: float, dem_dt: float, allow_large: bool) -> None:
    from dem_core.engine.limits import check_steps
    check_steps(end_time, dem_dt, "the ship run (ship.max_time / the DEM step)",
                allow_large=allow_large)


def _default_frame_steps(scene) -> int:
    from .ship_views import DEFAULT_FRAME_STEPS
    return int(scene.output.vtk_every or DEFAULT_FRAME_STEPS)


def _recorder(views, scene, element, every):
    from .ship_views import ShipRecorder
    return ShipRecorder(views, scene, element.hull, element.sim.world,
                        element.ridge_data.n_bodies, element.structure, every)


#: the world arrays a recorder reads (dem_core.engine.world.World fields)
_VIEW_STATE = ("position", "quaternion", "velocity", "struct_position", "struct_quaternion")


def _fmu_world_state(data: bytes, world) -> dict:
    """The DEM world arrays in a serialized ridge FMU state (its npz archive: the element's
    state under ``c.sim.*``), checked against the in-process world of the same scene."""
    import io
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        state = {name: archive[f"c.sim.{name}"] for name in _VIEW_STATE}
    for name in _VIEW_STATE:
        if state[name].shape != getattr(world, name).shape:
            raise ValueError(f"the ridge FMU's state has {name} of shape {state[name].shape}, "
                             f"the scene's world {getattr(world, name).shape}: another ridge")
    return state


def _cosim_checks(plan: _Run):
    """Before the FMUs run: the ridge FMU's DEM steps against the run limit (its DEM step from
    the scene and the world, :func:`fmu_ridge.ridge_element.dem_time_step`, no engine built),
    the ship's start pose (an engine only where the hull's box meets the rubble's) and the
    views' recorder (the same world as the FMU's); returns the recorder or None."""
    if not plan.has_ridge:
        return None
    from fmu_ridge.ridge_element import dem_time_step, ridge_world
    scene, ridge_data = plan.scene, _load_ridge(plan.ridge)
    world, structure, planes = ridge_world(scene, ridge_data, plan.hull)
    dem_dt = dem_time_step(scene, world)
    if not plan.run.allow_large:
        _check_dem_steps(plan.end_time, dem_dt, False)
    if _hull_meets_rubble(scene, plan.hull, ridge_data):
        # the engine's guard at the start pose, on this world (as the FMU's at t = 0)
        element = _ridge_element(plan, world=(world, structure, planes))
        _check_start_pose(scene, element)
        del element
    views = plan.output.views
    if views is None:
        return None
    every = views.every or max(1, round(_default_frame_steps(scene) * dem_dt
                                        / plan.coupling.step))
    from .ship_views import ShipRecorder
    return ShipRecorder(views, scene, plan.hull, world, ridge_data.n_bodies, structure, every)


def _hull_meets_rubble(scene, hull, ridge_data) -> bool:
    """Whether the hull's bounding box at the start pose overlaps the rubble's (each piece's
    bounding sphere); False: no piece can touch the hull at t = 0."""
    p0 = np.asarray(scene.ship.initial_position, dtype=float)
    verts = np.concatenate([part.vertices for part in hull.parts]) + p0
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    a = ridge_data.arrays
    off, v = a["vert_offset"], a["vertices"]
    reach = np.array([np.linalg.norm(v[off[i]:off[i + 1]], axis=1).max()
                      for i in range(ridge_data.n_bodies)])
    pos = a["position"]
    near = np.all((pos + reach[:, None] >= lo) & (pos - reach[:, None] <= hi), axis=1)
    return bool(np.any(near))


def _run_cosimulation(plan: _Run):
    """The FMU backends (cosim: the fmpy master; osp: libcosim) over the FMUs of the system;
    the ridge FMU writes its loads and maps to files (its ``loads_file``, ``maps_file``), read
    back here."""
    import tempfile
    recorder = _cosim_checks(plan)
    extra = {"check_ridge": 0} if plan.run.force else {}
    output = plan.output
    with tempfile.TemporaryDirectory(prefix="ridge_loads_") as loads_dir:
        loads_file = Path(loads_dir) / "ridge_loads.csv"
        maps_file = Path(loads_dir) / "ridge_maps.npz"
        if output.wants_loads:
            extra["loads_file"] = str(loads_file)
        if output.maps is not None:      # the ridge FMU samples them and writes them there
            extra["maps_file"] = str(maps_file)
        columns, info = _run_fmus(plan, extra, recorder)
        if output.wants_loads:
            columns.update(_loads_columns(loads_file, columns["time"]))
        if output.maps is not None:
            from models.hull_maps import HullMaps
            info["maps"] = HullMaps.load(maps_file).write(output.maps, plan.scene.name)
    if recorder is not None:
        info["views"] = recorder.write()
    return columns, info


def _ridge_element(plan: _Run, **params):
    """The in-process ridge element of the system (its parameters: the description's, the
    scene's engine settings among them), its DEM prepared and its steps checked."""
    from fmu_ridge.ridge_element import RidgeForceElement
    element = RidgeForceElement.from_scene(plan.scene, _load_ridge(plan.ridge),
                                           **plan.system.parameters["ridge"], **params)
    element.prepare()
    _check_dem_steps(plan.end_time, element.dem_dt_max, plan.run.allow_large)
    return element


def _run_monolithic(plan: _Run):
    from dem_core.io.checkpoint import fingerprint
    scene, run, output = plan.scene, plan.run, plan.output
    ridge_data = _load_ridge(plan.ridge) if plan.ridge is not None else None
    flags = {}
    if output.wants_loads:
        flags["loads"] = 1
    if output.maps is not None:
        flags["maps"] = 1
    element = _ridge_element(plan, **flags) if plan.has_ridge else None
    system = monolithic_system(scene, element, h=None if element is not None else 0.01,
                               description=plan.system)
    present = set(system.components)
    recorded = [f"{i}.{s}" for i, s in SIGNALS.values() if i in present]
    system.record(recorded)
    system.initialize(0.0)
    if element is not None and element.initial_problem and run.checkpoint is None:
        _refuse_initial_overlap(scene, element.hull, ridge_data, element.initial_problem)
    every = max(1, int(output.output_every or scene.output.csv_every))
    recorder = world_state = None
    if output.views is not None:
        recorder = _recorder(output.views, scene, element,
                             output.views.every or _default_frame_steps(scene))
        world = element.sim.world

        def world_state():
            return {name: getattr(world, name) for name in _VIEW_STATE}
    key = None
    if run.checkpoint is not None:
        arrays = [ridge_data.arrays[name] for name in sorted(ridge_data.arrays)] if ridge_data \
            else []
        key = fingerprint("ship", scene, every, sorted(flags.items()), *arrays)
    loop = _MonolithicLoop(system, element, recorder, world_state, every, key, plan)
    k = loop.run()
    results = RunResult.from_rows(["time"] + recorded, loop.samples)
    columns = _columns_from(results, present, len(loop.samples))
    if loop.load_rows is not None:
        table = np.asarray(loop.load_rows, dtype=float)
        columns.update({name: table[:, i] for i, name in enumerate(element.load_columns)})
    info = dict(steps=k, dt=system.h, components=sorted(present),
                resumed_from_step=loop.k0 or None, wall_before_resume=loop.wall_before)
    if output.maps is not None:      # sampled by the element every 0.01 s
        info["maps"] = element.maps.write(output.maps, scene.name)
    if element is not None:
        info.update(dem_dt=element.dem_dt_max, pieces=int(element.sim.world.dynamic_bodies.size),
                    dem_time_shares=element.sim.time_shares())
    if recorder is not None:
        info["views"] = recorder.write()
    return columns, info


class _MonolithicLoop:
    """The monolithic run's steps: rows every ``every`` DEM steps, the checkpoint through
    :class:`dem_core.io.checkpoint.LongRun` (continued bit for bit, saved every
    ``checkpoint_interval`` s of wall time, at Ctrl-C and at the end), the views' frames and
    the loads' rows."""

    def __init__(self, system, element, recorder, world_state, every, key, plan: _Run):
        from dem_core.io.checkpoint import LongRun
        self.system, self.element, self.recorder = system, element, recorder
        self.world_state, self.every, self.key = world_state, every, key
        self.plan, self.run_options = plan, plan.run
        self.checkpoint = plan.run.checkpoint
        self.samples = [system.sample()]
        self.k = self.k0 = 0
        self.long_run = LongRun(self.checkpoint, "ship", key, plan.run.checkpoint_interval,
                                save_state=self._state)
        resumed = self.long_run.resume()
        if resumed is not None:
            self._resume(*resumed)
        if recorder is not None:
            recorder.observe(0, system.time, system.components["ship"]["state.vx"], True,
                             False, world_state)
        loads_on = element is not None and element.loads_on
        self.load_rows = [element.load_values.copy()] if loads_on else None
        if loads_on and self.k0:
            raise ValueError(f"--loads/--maps: cannot be combined with continuing from the "
                             f"checkpoint {self.checkpoint} (the rows before it have no "
                             f"loads); run without them")

    @property
    def wall_before(self) -> float:
        """s of wall time of the processes before this one (0 on a fresh run)."""
        return self.long_run.wall_before

    def _state(self):
        return _system_state(self.system), {"samples": np.asarray(self.samples, dtype=float),
                                            "steps": np.int64(self.k)}

    def _resume(self, state, run) -> None:
        _set_system_state(self.system, state)
        self.samples = [list(row) for row in np.asarray(run["samples"], dtype=float)]
        self.k = self.k0 = int(run["steps"])
        if self.k0 % self.every and len(self.samples) > 1:
            self.samples.pop()  # the end row of the shorter run, off the output grid
        progress = self.run_options.progress
        if progress is not None and hasattr(progress, "continued_from"):
            progress.continued_from(self.system.time, self.k0)
        if self.recorder is not None:
            raise ValueError(f"--vtk/--views/--animation: cannot be combined with "
                             f"continuing from the checkpoint {self.checkpoint} (the frames "
                             f"before it are gone); run without them")

    def run(self) -> int:
        """Step to the end (or the end x); returns the step count."""
        system, element, recorder = self.system, self.element, self.recorder
        progress = self.run_options.progress
        total = int(math.floor(self.plan.end_time / system.h + 1e-9))
        end_x, every = self.plan.end_x, self.every
        ship = system.components["ship"]
        done = ship["state.x"] >= end_x
        while self.k < total and not done:
            self.k += 1
            k = self.k
            system.do_step(record=False)
            done = ship["state.x"] >= end_x
            row = k % every == 0 or k == total or done
            if recorder is not None:
                recorder.observe(k, system.time, ship["state.vx"], row, k == total or done,
                                 self.world_state)
            if row:
                self.samples.append(system.sample())
                if self.load_rows is not None:
                    self.load_rows.append(element.load_values.copy())
                # the periodic save; at Ctrl-C (inside dem_core.engine.limits.deferred_interrupt) the
                # save and RunInterrupted
                self.long_run.check(system.time)
            if progress is not None and (k % 50 == 0 or done or k == total):
                progress.update(system.time, k)
        self.long_run.save()
        return self.k


def ship_scales(scene) -> dict:
    """Velocity scales of the ship's monitored states (error control, instability watch): the
    arrival speed for surge and heave, the arrival speed over the half length for pitch."""
    speed = max(abs(scene.ship.initial_velocity[0]), 0.05)
    return {"ship.state.vx": speed, "ship.state.vz": speed,
            "ship.state.wy": speed / (0.5 * scene.ship.waterline_length)}


#: resource name of a scene's own hydrostatic table inside its Hydrostatics FMU
SCENE_TABLE_RESOURCE = "hydrostatics_scene.npz"


def fmu_table_key(fmu_path) -> str:
    """:attr:`models.hydrostatics.HydrostaticTable.key` of the table a Hydrostatics FMU carries
    (its ``table_file`` start value, inside its resources); "" when it names none there."""
    import zipfile

    from fmpy import read_model_description

    from models.hydrostatics import HydrostaticTable
    md = read_model_description(str(fmu_path))
    start = next((v.start for v in md.modelVariables if v.name == "table_file"), "") or ""
    with zipfile.ZipFile(fmu_path) as archive:
        name = f"resources/{start}"
        if not start or name not in archive.namelist():
            return ""
        with tempfile.TemporaryDirectory(prefix="ridge_table_") as work:
            target = Path(work) / Path(start).name
            target.write_bytes(archive.read(name))
            return HydrostaticTable.load(target).key


def check_hydrostatics_fmu(scene, fmu_path) -> None:
    """Refuse a Hydrostatics FMU whose table is not the scene's own (another hull or grid:
    the ship would float on another hull's buoyancy)."""
    from models.scene_hull import scene_table
    want = scene_table(scene.ship)[0].key
    if fmu_table_key(fmu_path) != want:
        raise ValueError(f"the Hydrostatics FMU {str(fmu_path)!r} carries the hydrostatic table of "
                         f"another hull or grid than scene {scene.name!r}'s; build the FMUs for "
                         f"this scene (ridge_cosim.ship_run.build_ship_fmus)")


def build_ship_fmus(scene, ridge_path, out_dir, *, coupling: str = "gauss-seidel",
                    extrapolation: bool = False, system=None) -> dict:
    """Build the FMUs the scene's system needs into ``out_dir``: {instance: FMU path}. The
    Hydrostatics FMU carries the scene's own hydrostatic table
    (:func:`ridge_cosim.ship_system.scene_table_file`). Every FMU's start values are the values
    the system (``system``, default :func:`ridge_cosim.ship_system.describe_ship_system` of the
    scene for ``coupling``/``extrapolation``) sets on it: the scene's parameters, the coupling
    options ``input_extrapolation`` and the ridge's ``motion``, the propeller's rate ``n``, the
    ridge's engine settings (the scene's ``ridge.frac``, ``sleep_speed``, ``contact_reuse``),
    so a host that applies no parameter set runs the scene as the network does."""
    from models.fmu_adapter import build_fmu
    if system is None:
        system = describe_ship_system(scene, coupling=coupling, extrapolation=extrapolation)
    out_dir = Path(out_dir)
    paths = {}
    for name, component in system.components.items():
        values = system.fmu_parameters(name)
        if name == "ridge":
            from fmu_ridge.build import build_ridge_fmu
            if scene.source is None:
                raise ValueError("scene: a co-simulation with the ridge FMU needs the scene's "
                                 "file (load it with dem_core.config.scene.load_scene)")
            paths["ridge"] = build_ridge_fmu(scene, ridge_path, out_dir / "Ridge.fmu",
                                             motion=values["motion"])
            continue
        table_file = scene_table_file(scene) if name == "hydrostatics" else ""
        if table_file:   # the scene's own table, carried in the FMU's resources
            with tempfile.TemporaryDirectory(prefix="ridge_hydrostatics_") as work:
                packed = Path(work) / SCENE_TABLE_RESOURCE
                shutil.copyfile(table_file, packed)
                paths[name] = build_fmu(component, out_dir, resources=[packed],
                                        parameter_defaults={**values,
                                                            "table_file": SCENE_TABLE_RESOURCE})
            continue
        # the Table 9 table (hydrostatics): precomputed into the FMU at build time
        inputs = {signal.partition(".")[2]: value for signal, value in system.inputs.items()
                  if signal.partition(".")[0] == name}
        paths[name] = build_fmu(component, out_dir, parameter_defaults=values,
                                **({"input_start": inputs} if inputs else {}))
    return paths


def ship_network(scene, fmu_paths: dict, *, coupling: str = "gauss-seidel",
                 extrapolation: bool = False):
    """The scene's system (:func:`ridge_cosim.ship_system.describe_ship_system`) as a
    :class:`ridge_cosim.master.Network` over the FMUs, with the FMU options the coupling needs
    (:meth:`ridge_cosim.ship_system.ShipSystem.network`)."""
    return describe_ship_system(scene, coupling=coupling,
                                extrapolation=extrapolation).network(fmu_paths)


def _fmu_paths(plan: _Run, work: Path):
    """{instance: FMU path} of the run (built into ``fmu_dir`` or ``work``, or given) and the
    seconds it took."""
    t_build = _time.perf_counter()
    run = plan.run
    if run.fmus is not None:
        paths = dict(run.fmus)
        if "hydrostatics" in paths:
            check_hydrostatics_fmu(plan.scene, paths["hydrostatics"])
    else:
        ridge_path = _ridge_path(plan.ridge, work) if plan.ridge is not None else None
        out = Path(run.fmu_dir) if run.fmu_dir is not None else work / "fmus"
        paths = build_ship_fmus(plan.scene, ridge_path, out, system=plan.system)
    return paths, _time.perf_counter() - t_build


def _run_fmus(plan: _Run, ridge_parameters: dict, recorder=None):
    from dem_core.engine.limits import RunInterrupted, interrupt_requested
    system, coupling = plan.system, plan.coupling
    with tempfile.TemporaryDirectory(prefix="ridge_ship_") as work:
        work = Path(work)
        paths, build_s = _fmu_paths(plan, work)
        net = system.network(paths, ridge_parameters)
        present = set(net.instances)
        recorded = [f"{i}.{s}" for i, s in SIGNALS.values() if i in present]
        counter = {"n": 0}
        progress = plan.run.progress

        def report(t):
            counter["n"] += 1
            counter["t"] = t
            if progress is not None:
                progress.update(t, counter["n"])
            # Ctrl-C inside dem_core.engine.limits.deferred_interrupt: taken between communication
            # steps, where the master frees its FMUs (an exception inside an FMU's call would
            # make it fmi2Fatal instead); a co-simulation has no checkpoint
            if interrupt_requested():
                raise RunInterrupted(t, None)

        def stop(row):
            return row.get("ship.state.x", -math.inf) >= plan.end_x
        if plan.mode == "osp":
            from .osp import run_osp
            results, stats = run_osp(net, coupling.step, plan.end_time, recorded, work / "osp",
                                     progress=report, stop=stop)
        else:
            net.record(recorded)
            results = _run_master(plan, net, report, stop, recorder, counter)
            stats = net.statistics
    n = len(results["time"])
    columns = _columns_from(results, present, n)
    info = dict(step=coupling.step, coupling=coupling.coupling,
                extrapolation=coupling.extrapolation, tolerance=coupling.tolerance,
                fmu_build_s=build_s, components=sorted(present), ridge_motion=system.motion,
                **stats)
    if "ridge" in present and n:
        info["dem_steps"] = int(columns["dem_steps"][-1])
    return columns, info


def _run_master(plan: _Run, net, report, stop, recorder, counter):
    """The network under the fmpy master (:meth:`ridge_cosim.master.Network.run`)."""
    from dem_core.engine.limits import RunInterrupted, interrupt_requested

    from .master import CosimError
    scene, coupling, end_time, end_x = plan.scene, plan.coupling, plan.end_time, plan.end_x
    monitor = ship_scales(scene)
    watch = dict(monitor, **{"ship.state.z": 0.1 * scene.ship.hull_depth,
                             "ship.state.pitch": 0.01})
    observer = None
    if recorder is not None:
        world = recorder.world
        t_last = end_time - 1e-12 * max(1.0, abs(end_time))  # the master's last step

        def observer(t, steps, network):
            last = steps > 0 and (t >= t_last or network.value("ship.state.x") >= end_x)
            recorder.observe(steps, t, network.value("ship.state.vx"), True, last,
                             lambda: _fmu_world_state(network.serialized_state("ridge"),
                                                      world))
    try:
        return net.run(end_time, coupling.step, coupling=coupling.coupling,
                       extrapolation=coupling.extrapolation, tolerance=coupling.tolerance,
                       monitor=monitor if coupling.tolerance else None, progress=report,
                       stop=stop, watch=watch, observer=observer)
    except CosimError:
        # a second stop signal inside an FMU's call (they share this interpreter)
        # makes that FMU fatal: the run was interrupted, not broken
        if interrupt_requested():
            raise RunInterrupted(counter.get("t", 0.0), None) from None
        raise


def write_ship_csv(path, result: RunResult) -> Path:
    """Write the ship CSV atomically (SI units, 10 significant digits, ``result.comment`` as
    the header): :data:`CSV_COLUMNS`, then any further columns (the loads of --loads) in the
    order they came. Returns the path."""
    return write_result_csv(path, result, CSV_COLUMNS + tuple(c for c in result
                                                              if c not in CSV_COLUMNS))


def read_ship_csv(path) -> RunResult:
    """A ship CSV's columns (:func:`dem_core.io.results.read_result_csv`); ValueError naming
    the file unless it has the columns time, x and vx."""
    return read_result_csv(path, ("time", "x", "vx"), what="ship CSV")
