"""A ship scene's system: which components its effects call for, their parameters from the
scene, and the monolithic reference system (same classes, no FMU boundary).

Effects (scene names) → components (``models.system.assemble_ship_system`` names):
``hydrostatics`` → ``hydrostatics`` (with gravity), ``level_ice`` → ``level_ice`` (fitted or
Lindqvist, ``ship.level_ice_model``), ``open_water_resistance`` → ``open_water`` (only when listed:
the fitted level-ice curve already includes open water), ``propeller`` → ``propeller``, ``ridge_contact`` → ``ridge`` (the DEM
ridge, :class:`fmu_ridge.ridge_element.RidgeForceElement`). A scene without ``ridge_contact``
has no DEM at all.
"""
from __future__ import annotations

import math

from dem_core.effects import EFFECTS
from models.system import System, assemble_ship_system

__all__ = ["component_parameters", "propeller_rate", "scene_table_file", "ship_effects",
           "ship_end_x", "monolithic_system"]

def ship_effects(scene) -> set[str]:
    """The ship-system effects (``models.system.SHIP_EFFECTS``, component instance names) a
    scene's effects call for, by the registry :data:`dem_core.effects.EFFECTS`; none for a scene
    that is not a ship scene (a punch scene's gravity or level ice builds no ship component)."""
    if scene.kind != "ship":
        return set()
    return {component for e in scene.effects for component in EFFECTS[e].ship}


def scene_table_file(scene) -> str:
    """The hydrostatic table file of a ship scene: the table of the scene's own hull (a mesh
    hull: of its mesh) on the grid of its ``ship.hydrostatic_*`` fields, built once and cached
    (:func:`models.hydrostatics.scene_table`); ``""`` when that is the Table 9 table (the
    shipped hull on the default grid: what an empty ``table_file`` means)."""
    from models.hydrostatics import scene_table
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


def monolithic_system(scene, ridge_element=None, *, h: float | None = None,
                      hydrostatic_table_file: str | None = None) -> System:
    """The monolithic reference: the scene's components in one :class:`models.system.System`.
    ``hydrostatic_table_file``: None = the table of the scene's own hull
    (:func:`scene_table_file`).

    With the DEM ridge (``ridge_element`` given, scene effect ``ridge_contact``) the step is the
    DEM's time step, so the ship's equations advance at every DEM step with that step's ridge
    wrench (no communication step). ``h`` [s] must then be left None; without a ridge it is the
    system step.
    """
    effects = ship_effects(scene)
    params = component_parameters(scene, hydrostatic_table_file)
    components = {}
    if "ridge" in effects:
        if ridge_element is None:
            raise ValueError("the scene lists ridge_contact: pass the ridge element")
        if h is not None:
            raise ValueError("h: with the DEM ridge the monolithic step is the DEM step")
        ridge_element.prepare()
        # a refused step stops the monolithic run: no state snapshot at every DEM step
        ridge_element.restore_on_refusal = False
        h = ridge_element.dem_dt_max
        components["ridge"] = ridge_element
    elif h is None:
        raise ValueError("h: give the system step [s] (no DEM ridge in this scene)")
    system_params = {k: v for k, v in params.items()
                     if k in ("ship", "hydrostatics", "level_ice", "open_water", "propeller",
                              "level_ice_model")}
    if "propeller" in effects:
        system_params["n"] = propeller_rate(scene, params)
    if "hydrostatics" not in effects:
        system_params.pop("hydrostatics")
    return assemble_ship_system(effects, system_params, h=h, components=components)
