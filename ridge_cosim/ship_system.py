"""A ship scene's system: which components its effects call for, their parameters from the
scene, and the monolithic reference system (same classes, no FMU boundary).

Effects (scene names) → components (``models.system.assemble_ship_system`` names):
``hydrostatics`` → ``hydrostatics`` (with gravity), ``level_ice`` → ``level_ice`` (fitted or
Lindqvist, ``ship.level_ice_model``), ``open_water_resistance`` → ``open_water`` (only when listed:
the fitted level-ice curve already includes open water), ``propeller`` → ``propeller``, ``ridge_contact`` → ``ridge`` (the DEM
ridge, :class:`fmu_ridge.ridge_element.RidgeForceElement`). A scene without ``ridge_contact``
has no DEM at all.

:func:`describe_ship_system` builds the system once from the scene (:class:`ShipSystem`: its
instances and their component classes, parameters, connections and constant inputs, for a
coupling); each backend takes that description: the monolithic runner
(:func:`monolithic_system`), the fmpy master (:meth:`ShipSystem.network`, a
:class:`ridge_cosim.master.Network` over the FMUs), libcosim/OSP and the SSP writer
(:mod:`ridge_cosim.osp`, from that network), and the FMU builder (``ridge_cosim.ship_run.build_ship_fmus``:
the FMUs' start values).
"""
from __future__ import annotations

import math

from dataclasses import dataclass

import models.ship_scene  # noqa: F401 (registers the [ship] sections with the scene loader)
from models.system import EFFECT_COMPONENTS, HELD_WITHOUT_HYDROSTATICS, System

__all__ = ["COMPONENT_PATHS", "ShipSystem", "component_parameters", "describe_ship_system",
           "monolithic_system", "propeller_rate", "ridge_motion", "scene_table_file",
           "ship_effects", "ship_end_x"]

#: Ship component classes by instance name (FMU catalog paths); ``fitted`` and ``lindqvist``:
#: the ``level_ice`` instance's class by ``ship.level_ice_model``.
COMPONENT_PATHS = {
    "ship": "models.rigid_body:ShipRigidBody",
    "hydrostatics": "models.hydrostatics:Hydrostatics",
    "fitted": "models.level_ice:FittedIceResistance",
    "lindqvist": "models.level_ice:LevelIceResistance",
    "open_water": "models.open_water:OpenWaterResistance",
    "propeller": "models.propeller:Propeller",
    "ridge": "fmu_ridge.ridge_element:RidgeForceElement",
}
#: The force elements in the order they are added (and step, after the ship, Gauss-Seidel).
FORCE_ELEMENTS = ("hydrostatics", "level_ice", "open_water", "propeller", "ridge")

def ship_effects(scene) -> set[str]:
    """The ship-system effects (``models.system.SHIP_EFFECTS``, component instance names) a
    scene's effects call for, by :data:`models.system.EFFECT_COMPONENTS`; none for a scene
    that is not a ship scene (a punch scene's gravity or level ice builds no ship component)."""
    if scene.kind != "ship":
        return set()
    return {component for e in scene.effects for component in EFFECT_COMPONENTS.get(e, ())}


def scene_table_file(scene) -> str:
    """The hydrostatic table file of a ship scene: the table of the scene's own hull (a mesh
    hull: of its mesh) on the grid of its ``ship.hydrostatic_*`` fields, built once and cached
    (:func:`models.scene_hull.scene_table`); ``""`` when that is the Table 9 table (the
    shipped hull on the default grid: what an empty ``table_file`` means)."""
    from models.scene_hull import scene_table
    return scene_table(scene.ship)[1]


def component_parameters(scene, hydrostatic_table_file: str | None = None) -> dict:
    """Constructor parameters per component instance name, from the scene (SI units).
    ``hydrostatic_table_file``: the ``table_file`` of the hydrostatics (None: the scene's own,
    :func:`scene_table_file`, when the scene lists ``hydrostatics``)."""
    if hydrostatic_table_file is None:
        hydrostatic_table_file = (scene_table_file(scene) if "hydrostatics" in ship_effects(scene)
                                  else "")
    s, w, r = scene.ship, scene.water, scene.ridge
    g = scene.scene.gravity
    gyration = s.pitch_gyration_radius or 0.25 * s.waterline_length
    x0, y0, z0 = s.initial_position
    vx0, _, vz0 = s.initial_velocity
    params = {
        "ship": dict(mass=s.mass, added_mass_surge=s.surge_added_mass_fraction * s.mass,
                     gyration_radius_y=gyration, g=g, x0=x0, y0=y0, z0=z0, vx0=vx0, vz0=vz0),
        "hydrostatics": dict(rho_water=w.density, g=g, table_file=hydrostatic_table_file),
        "open_water": dict(form_factor=s.open_water_form_factor, length=s.waterline_length,
                           water_density=w.density,
                           curve_csv=str(s.open_water_curve) if s.open_water_curve else ""),
        "propeller": dict(diameter=s.propeller.diameter, pitch_ratio=s.propeller.pitch_ratio,
                          area_ratio=s.propeller.area_ratio, blades=s.propeller.blade_count,
                          wake_fraction=s.propeller.wake_fraction,
                          thrust_deduction=s.propeller.thrust_deduction, water_density=w.density,
                          curve_csv=str(s.propeller.curve) if s.propeller.curve else ""),
        "level_ice_model": s.level_ice_model,
    }
    if s.level_ice_model == "fitted":
        params["level_ice"] = dict(slope=s.level_ice_slope, intercept=s.level_ice_offset)
    else:
        draft = -(z0 - s.kg)
        params["level_ice"] = dict(
            length=s.waterline_length, beam=s.beam, draft=draft,
            stem_angle=math.radians(s.stem_angle_deg),
            entrance_angle=math.radians(s.entrance_angle_deg), ice_thickness=r.level_ice_thickness,
            bending_strength=r.bending_strength, ice_youngs_modulus=s.level_ice_young_modulus,
            ice_poisson_ratio=r.poisson_ratio, friction=s.friction_coefficient,
            water_density=w.density, ice_density=r.ice_density, g=g)
    if s.propeller.count != 1:
        raise ValueError(f"ship.propeller.count = {s.propeller.count}: the ship system has one "
                         f"propeller component; give the total thrust with one propeller")
    return params


def propeller_rate(scene, params: dict | None = None) -> float:
    """Propeller rate n [rev/s]: ``ship.propeller.rate``, or the self-propulsion rate at
    ``ship.propeller.self_propulsion_speed`` against the resistance of the scene's level-ice /
    open-water components at that speed (SPEC §2: T(1-t) = R(v))."""
    prop = scene.ship.propeller
    if prop.rate is not None:
        return float(prop.rate)
    speed = prop.self_propulsion_speed
    if speed is None:
        raise ValueError("ship.propeller: give rate or self_propulsion_speed")
    from models.level_ice import FittedIceResistance, LevelIceResistance
    from models.open_water import OpenWaterResistance
    from models.propeller import b_series_curve, load_open_water_csv, self_propulsion_rate
    params = params or component_parameters(scene, "")
    effects = ship_effects(scene)
    resistance = 0.0
    if "level_ice" in effects:
        cls = FittedIceResistance if params["level_ice_model"] == "fitted" else LevelIceResistance
        resistance += cls(**params["level_ice"]).resistance(speed)
    if "open_water" in effects:
        resistance += OpenWaterResistance(**params["open_water"]).resistance(speed)
    p = params["propeller"]
    curve = (load_open_water_csv(p["curve_csv"]) if p["curve_csv"]
             else b_series_curve(p["pitch_ratio"], p["area_ratio"], p["blades"]))
    return self_propulsion_rate(speed, resistance, p["diameter"], p["wake_fraction"],
                                p["thrust_deduction"], rho=p["water_density"], curve=curve)


def ship_end_x(scene, hull) -> float:
    """CG x [m] at which the run ends: the stern ``ship.end_clearance`` past the ridge's far
    waterline edge (§4.3)."""
    r = scene.ridge
    stern = min(float(p.vertices[:, 0].min()) for p in hull.parts)
    return r.center_x + 0.5 * r.width_waterline + scene.ship.end_clearance - stern


def ridge_motion(coupling: str, extrapolation: bool) -> str:
    """The ridge FMU's ``motion`` for a coupling: the inputs are step-end states under
    Gauss–Seidel (ship first) or extrapolated Jacobi, step-start states under plain Jacobi."""
    return "hermite" if coupling == "gauss-seidel" or extrapolation else "constant_velocity"


@dataclass(frozen=True)
class ShipSystem:
    """The ship system of a scene, built once (:func:`describe_ship_system`) and taken by every
    backend.

    ``components``: {instance: component class path}, the ship first, then the force elements
    in the order they are added. ``parameters``: {instance: {parameter: value}} that every
    backend sets (the scene's values, the ridge's engine settings and ``motion``; empty strings,
    the components' own defaults, left out). ``fmu_parameters`` adds the FMU options (the force
    elements' ``input_extrapolation``); ``local``: what only the in-process components are given
    (the hydrostatic table file, which the Hydrostatics FMU carries inside). ``connections``:
    (source signal, destination signal) variable by variable (``ship.state.x`` ->
    ``level_ice.hull.x``, ``level_ice.force.fx`` -> ``ship.level_ice.fx``); ``inputs``:
    {signal: constant value} (the propeller's rate)."""

    scene: object
    coupling: str
    extrapolation: bool
    components: dict
    parameters: dict
    fmu_options: dict
    local: dict
    connections: tuple
    inputs: dict

    @property
    def instances(self) -> tuple[str, ...]:
        return tuple(self.components)

    @property
    def motion(self) -> str:
        return ridge_motion(self.coupling, self.extrapolation)

    def fmu_parameters(self, name: str) -> dict:
        """The values set on instance ``name``'s FMU (also its start values when built)."""
        return {**self.parameters[name], **self.fmu_options.get(name, {})}

    def network(self, fmu_paths: dict, ridge_parameters: dict | None = None):
        """A :class:`ridge_cosim.master.Network` of this system over the FMUs ({instance: path}, one
        for every instance), with ``ridge_parameters`` set on the ridge FMU beside the
        description's (run options: loads_file, check_ridge, ...)."""
        from .master import Network
        missing = [name for name in self.components if name not in fmu_paths]
        if missing:
            raise ValueError(f"fmus: no FMU for the instance(s) {missing} of scene "
                             f"{self.scene.name!r}'s system (build them with "
                             f"ridge_cosim.ship_run.build_ship_fmus)")
        net = Network()
        for name in self.components:
            values = self.fmu_parameters(name)
            if name == "ridge" and ridge_parameters:
                values.update(ridge_parameters)
            net.add(name, fmu_paths[name], values)
        for source, destination in self.connections:
            net.connect(source, destination)
        for signal, value in self.inputs.items():
            net.set_input(signal, value)
        return net


def describe_ship_system(scene, *, coupling: str = "gauss-seidel",
                         extrapolation: bool = False) -> ShipSystem:
    """The scene's ship system (:class:`ShipSystem`) for ``coupling`` / ``extrapolation``: the
    one place that decides which components a scene has (:func:`ship_effects`), their
    parameters (:func:`component_parameters`; without hydrostatics the body's heave and pitch
    held and gravity off, :data:`models.system.HELD_WITHOUT_HYDROSTATICS`), the ridge's engine
    settings (the scene's [ridge] ``frac``, ``sleep_speed``, ``contact_reuse``: a scene with
    overridden settings, :func:`dem_core.config.scene.with_engine_settings`) and the FMU options the
    coupling needs: Gauss–Seidel (ship first) hands the force elements the state at the step
    end, so they evaluate it as it is (``input_extrapolation = false``) and the ridge moves the
    hull on a Hermite to it; Jacobi hands them the step-start state, which they extrapolate over
    the step (``input_extrapolation = true``, ridge ``motion = constant_velocity``), unless the
    master extrapolates the inputs to the step end itself (``extrapolation``)."""
    from dem_core.config.scene import ENGINE_SETTINGS
    from models.component import RIGID_BODY_STATE, WRENCH
    effects = ship_effects(scene)
    params = component_parameters(scene, "")     # the table: below (local) or in the FMU
    model = params.pop("level_ice_model")
    motion = ridge_motion(coupling, extrapolation)
    ship = dict(params["ship"])
    if "hydrostatics" not in effects:
        ship.update(HELD_WITHOUT_HYDROSTATICS)
    components, parameters, options = {"ship": COMPONENT_PATHS["ship"]}, {"ship": ship}, {}
    connections = []
    for name in FORCE_ELEMENTS:
        if name not in effects:
            continue
        components[name] = COMPONENT_PATHS[model if name == "level_ice" else name]
        if name == "ridge":
            parameters[name] = dict(motion=motion, **{k: getattr(scene.ridge, k)
                                                      for k in ENGINE_SETTINGS})
        else:
            parameters[name] = {k: v for k, v in params[name].items()
                                if not (isinstance(v, str) and v == "")}
            options[name] = {"input_extrapolation": motion == "constant_velocity"}
        connections += [(f"ship.state.{v.name}", f"{name}.hull.{v.name}")
                        for v in RIGID_BODY_STATE.variables]
        connections += [(f"{name}.force.{v.name}", f"ship.{name}.{v.name}")
                        for v in WRENCH.variables]
    local = {}
    if "hydrostatics" in effects:
        local["hydrostatics"] = {"table_file": scene_table_file(scene)}
    inputs = {"propeller.n": propeller_rate(scene)} if "propeller" in effects else {}
    return ShipSystem(scene=scene, coupling=coupling, extrapolation=extrapolation,
                      components=components, parameters=parameters, fmu_options=options,
                      local=local, connections=tuple(connections), inputs=inputs)


def _component_class(path: str):
    import importlib
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def monolithic_system(scene, ridge_element=None, *, h: float | None = None,
                      description: ShipSystem | None = None) -> System:
    """The monolithic reference: the scene's system (``description``, default
    :func:`describe_ship_system` of the scene, Gauss–Seidel) in one
    :class:`models.system.System` of the same component classes, no FMU boundary.

    With the DEM ridge (``ridge_element`` given, scene effect ``ridge_contact``) the step is the
    DEM's time step, so the ship's equations advance at every DEM step with that step's ridge
    wrench (no communication step). ``h`` [s] must then be left None; without a ridge it is the
    system step.
    """
    desc = description if description is not None else describe_ship_system(scene)
    if "ridge" in desc.components:
        if ridge_element is None:
            raise ValueError("the scene lists ridge_contact: pass the ridge element")
        if h is not None:
            raise ValueError("h: with the DEM ridge the monolithic step is the DEM step")
        ridge_element.prepare()
        # a refused step stops the monolithic run: no state snapshot at every DEM step
        ridge_element.restore_on_refusal = False
        h = ridge_element.dem_dt_max
    elif h is None:
        raise ValueError("h: give the system step [s] (no DEM ridge in this scene)")
    system = System(h)
    for name, path in desc.components.items():
        if name == "ridge":
            system.add(name, ridge_element)
        else:
            system.add(name, _component_class(path)(**desc.parameters[name],
                                                    **desc.local.get(name, {})))
    for source, destination in desc.connections:
        system.connect(source, destination)
    for signal, value in desc.inputs.items():
        system.set_input(signal, value)
    return system
