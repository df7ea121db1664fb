"""Scene-to-engine assembly shared by the structure scenes (ridge creation, punch, ship): the
engine parameters and effects of a scene, the static planes, a world holding the rubble of a
creation or a built ridge, and the time-step sliver warning of every run.

Knows scenes and ridge files, nothing of FMI or of the structure that moves through the ridge.
"""
from __future__ import annotations

from dem_core.io.ridgefile import RidgeData
from dem_core.config.scene import Scene
from dem_core.engine.world import WorldBuilder

__all__ = ["FreezeBondWarning", "TimeStepWarning", "add_static_planes", "attach_bonds",
           "cohesion_modulus", "dem_effects", "ridge_simulation", "ridge_world_builder",
           "rubble_world_builder", "scene_simulation", "simulation_parameters", "warn_sliver"]


def simulation_parameters(scene: Scene):
    """Engine parameters of a ridge/punch scene (Table 8 names → engine names)."""
    from dem_core.engine.simulation import SimulationParameters
    r = scene.ridge
    return SimulationParameters(
        frac=r.frac, gravity=(0.0, 0.0, -scene.scene.gravity), water_density=scene.water.density,
        water_level=0.0, drag_coefficient=r.viscous_damping_coefficient,
        normal_damping=r.normal_damping_coefficient,
        tangential_damping=r.tangential_dissipation_coefficient,
        # Table 8/10 "cohesion coefficient" is dimensionless (team decision): Y_coh = c Y, Pa
        cohesion_modulus=cohesion_modulus(scene), sleep_speed=r.sleep_speed,
        contact_reuse=r.contact_reuse, bond_strength=r.freeze_bond_strength)


def scene_simulation(scene: Scene, world, *, effects=None, **overrides):
    """The engine for ``world`` with the scene's parameters and DEM effects (``effects``: a
    subset of them instead); ``overrides`` replace SimulationParameters fields (e.g. frac=0.2,
    sleep_speed=0.003)."""
    import dataclasses

    from dem_core.engine.simulation import Simulation
    params = dataclasses.replace(simulation_parameters(scene), **overrides)
    return Simulation(world, params, effects=dem_effects(scene) if effects is None else effects)


def cohesion_modulus(scene: Scene) -> float:
    """Y_coh in Pa of eq. 9: the dimensionless Table 8/10 cohesion coefficient times the ice
    Young's modulus (Table 8: 1e-4 x 90.9 kPa = 9.09 Pa)."""
    return scene.ridge.cohesion_coefficient * scene.ridge.young_modulus


def dem_effects(scene: Scene) -> tuple:
    """The scene's effects that the DEM engine evaluates."""
    from dem_core.engine.simulation import KNOWN_EFFECTS
    return tuple(e for e in scene.effects if e in KNOWN_EFFECTS)


def add_static_planes(builder: WorldBuilder, scene: Scene, *, level_ice: bool) -> dict:
    """Level-ice underside (optional) and the two ridge-length end walls; returns indices."""
    r = scene.ridge
    young, mu = r.young_modulus, r.friction_coefficient
    planes = {}
    if level_ice:
        planes["level_ice"] = builder.add_plane((0, 0, -1), (0, 0, r.level_ice_underside(
            scene.water.density)), young_modulus=young, friction=mu)
    planes["wall_y0"] = builder.add_plane((0, 1, 0), (0, 0, 0), young_modulus=young, friction=mu)
    planes["wall_y1"] = builder.add_plane((0, -1, 0), (0, r.length, 0), young_modulus=young,
                                          friction=mu)
    return planes


def rubble_world_builder(scene: Scene, rubble, positions,
                         orientations) -> tuple[WorldBuilder, dict]:
    """A WorldBuilder holding ``rubble`` (a :class:`dem_core.rubble.shapes.RubbleSet`) at ``positions``
    (n, 3) m with ``orientations`` (n, 4), in the scene ridge's ice material, and the static
    planes of a creation: the level-ice underside and the ridge-length end walls. Returns
    (builder, planes)."""
    r = scene.ridge
    builder = WorldBuilder()
    builder.add_rubble(rubble, positions, density=r.ice_density, young_modulus=r.young_modulus,
                       friction=r.friction_coefficient, orientations=orientations)
    planes = add_static_planes(builder, scene, level_ice=True)
    return builder, planes


def ridge_world_builder(scene: Scene, ridge: RidgeData) -> tuple[WorldBuilder, dict]:
    """A WorldBuilder holding the built ridge's rubble (bodies 0..n-1, in the file's order, with
    its velocities) and the static planes of a structure run: the level-ice underside when the
    scene lists ``level_ice`` (the surrounding level ice holding the keel's buoyancy) and the
    ridge-length end walls. The caller adds its structure and builds. Returns (builder, planes).
    """
    r = scene.ridge
    builder = WorldBuilder()
    a = ridge.arrays
    for i in range(ridge.n_bodies):
        builder.add_body(ridge.body_vertices(i), position=a["position"][i],
                         orientation=a["quaternion"][i], density=float(a["density"][i]),
                         young_modulus=float(a["young_modulus"][i]),
                         friction=r.friction_coefficient, is_rubble=True,
                         velocity=a["velocity"][i], angular_velocity=a["angular_velocity"][i])
    planes = add_static_planes(builder, scene, level_ice=scene.scene.has("level_ice"))
    return builder, planes


def ridge_simulation(scene: Scene, world, ridge: RidgeData, **overrides):
    """The engine of a structure run on a ridge file (``world`` from :func:`ridge_world_builder`):
    :func:`scene_simulation` with the file's freeze bonds (:func:`attach_bonds`)."""
    sim = scene_simulation(scene, world, **overrides)
    attach_bonds(sim, scene, ridge)
    return sim


def attach_bonds(sim, scene: Scene, ridge: RidgeData) -> int:
    """Give ``sim`` (built on :func:`ridge_world_builder`'s world) the ridge file's freeze bonds
    when the scene lists ``freeze_bonds``; returns the number attached. A file with bonds run
    by a scene without the effect warns (FreezeBondWarning): its keel is then held by nothing."""
    if "bond_area" not in ridge.arrays:
        return 0
    a = ridge.arrays
    n = int(a["bond_area"].shape[0])
    if not scene.scene.has("freeze_bonds"):
        import warnings
        warnings.warn(FreezeBondWarning(
            f"the ridge file holds {n} freeze bonds and the scene does not list the effect "
            "'freeze_bonds': they are not simulated, and the keel relaxes from the shape they "
            "held"), stacklevel=2)
        return 0
    sim.set_bonds(a["bond_body"][:, 0], a["bond_body"][:, 1], a["bond_point"][:, 0],
                  a["bond_point"][:, 1], a["bond_area"], a["bond_rotation"])
    return n


class FreezeBondWarning(UserWarning):
    """A ridge file's freeze bonds are not simulated by the scene that runs it."""


def warn_sliver(sim, log=None) -> None:
    """warnings.warn (TimeStepWarning) naming the body when a sliver sets the time step
    (:func:`dem_core.engine.limits.time_step_sliver`)."""
    from dem_core.engine.limits import time_step_sliver
    found = time_step_sliver(sim)
    if found is None:
        return
    import warnings
    body, dt_body, median = found
    warnings.warn(TimeStepWarning(
        f"piece {body} (volume {sim.world.volume[body]:.3g} m^3) limits the time step to "
        f"{sim.dt:.3g} s: its own stable step {dt_body:.3g} s is {median / dt_body:.3g} x "
        f"below the median piece's {median:.3g} s (a sliver: the run takes that many times more "
        "steps; remove it or accept the cost)"), stacklevel=2)


class TimeStepWarning(UserWarning):
    """One body (a sliver) cuts the global time step far below the typical body's."""
