"""The ship's part of a scene file: the sections ``[ship]`` and ``[ship.propeller]`` (Table 9,
SPEC §2 "Ship"), declared with the engine's one field vocabulary (:mod:`dem_core.config.scene_fields`)
and registered with the engine's one scene loader (:func:`dem_core.config.scene.register_scene_part`)
when this module is imported: the engine knows the scene kinds, not what a ship is made of. A
ship scene loaded before this import is refused, naming this module; the modules that run or
build ships (models.system, cosim, fmu_ridge, studies, ridge_cli) import it.

``python -m models.ship_scene`` prints the field reference of every section, the ship's included.
"""
from __future__ import annotations

from pathlib import Path

from dem_core.config.scene import ScenePart, fields_markdown, register_scene_part
from dem_core.config.scene_fields import (NONNEG, POS, REQUIRED, SceneError, choice, filepath, integer,
                                          real, section, section_values, vec3)
from dem_core.config.scene_fields import fail as _fail
from dem_core.config.scene_fields import fmt as _fmt

__all__ = ["MAX_HYDROSTATIC_NODES", "MESH_AXES", "MESH_UNITS", "PropellerParams", "SHIP_PART",
           "ShipParams"]


@section("ship.propeller")
class PropellerParams:
    count: int = integer("-", 1, "number of propellers", low=1, high=8)
    diameter: float = real("m", REQUIRED, "propeller diameter D", **POS, physical=(1e-3, 100.0))
    pitch_ratio: float = real("-", REQUIRED, "pitch ratio P/D (B-series 0.5-1.4)", low=0.5,
        high=1.4)
    area_ratio: float = real("-", REQUIRED, "expanded blade area ratio Ae/A0 (B-series 0.3-1.05)",
        low=0.3, high=1.05)
    blade_count: int = integer("-", REQUIRED, "number of blades Z (B-series 2-7)", low=2, high=7)
    wake_fraction: float = real("-", REQUIRED, "Taylor wake fraction w", low=0.0, high=1.0,
        high_open=True)
    thrust_deduction: float = real("-", REQUIRED, "thrust deduction t", low=0.0, high=1.0,
        high_open=True)
    rate: float | None = real("1/s", None,
        "fixed rotation rate n; give exactly one of rate / self_propulsion_speed", **POS,
        optional=True, physical=(1e-3, 1000.0))
    self_propulsion_speed: float | None = real("m/s", None,
        "choose n so that T(1-t) = level-ice resistance at this speed", **POS, optional=True,
        physical=(1e-3, 100.0))
    curve: Path | None = filepath(None,
        "CSV of J, KT, KQ replacing the B-series polynomials (not set: B-series)", optional=True)


#: mesh hull units (metres per unit) and axis names (ship.hull_units, hull_*_axis)
MESH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
MESH_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


@section("ship")
class ShipParams:
    """Table 9, SPEC §2 "Ship"."""

    subpart_count: int | None = integer("-", None,
        "number of convex hull subparts: the parametric hull has 5 (stern to bow), a folder "
        "as many as its parts file lists (a different count is refused); a mesh hull is "
        "decomposed into at most this many (not set: as many as the hull has, or as "
        "ship.hull_concavity gives)", low=1, high=1000, optional=True)
    kg: float = real("m", REQUIRED, "height of the CG above the keel", **POS,
        physical=(1e-3, 100.0))
    waterline_length: float = real("m", REQUIRED, "waterline length L_wl", **POS,
        physical=(1e-2, 1000.0))
    beam: float = real("m", REQUIRED, "beam B", **POS, physical=(1e-2, 200.0))
    hull_depth: float = real("m", REQUIRED,
        "hull depth (Table 9 lists it as 'draft'; SPEC §2: it is the depth)", **POS,
        physical=(1e-2, 100.0))
    mass: float = real("kg", REQUIRED, "ship mass", **POS, physical=(1e-3, 1e10))
    surge_added_mass_fraction: float = real("-", 0.05, "surge added mass / mass (assumed)",
        **NONNEG, physical=(0.0, 10.0))
    pitch_gyration_radius: float | None = real("m", None,
        "pitch radius of gyration (not set: 0.25 * waterline_length)", **POS, optional=True,
        physical=(1e-3, 1000.0))
    roll_gyration_radius: float | None = real("m", None,
        "roll radius of gyration; the ship's roll is held (the rigid body has surge, heave and "
        "pitch), so a value is refused as having no effect (not set)", **POS, optional=True,
        physical=(1e-3, 1000.0))
    hull: str | Path = filepath("default",
        '"default" = parametric icebreaking hull, a folder of convex-subpart OBJ files with '
        'hull_parts.txt, or one closed mesh file (STL, OBJ, PLY, OFF, GLB: any trimesh reads; '
        'decomposed into convex parts for contact, its hydrostatics from the mesh itself)',
        folder=True)
    hull_units: str | None = choice(None,
        "mesh hull: length unit of the mesh file's coordinates (not set: m)",
        tuple(MESH_UNITS), optional=True, added_later=True)
    hull_forward_axis: str | None = choice(None,
        "mesh hull: the mesh axis pointing to the bow, the ship's +x (not set: +x)",
        MESH_AXES, optional=True, added_later=True)
    hull_up_axis: str | None = choice(None,
        "mesh hull: the mesh axis pointing up, the ship's +z (not set: +z)", MESH_AXES,
        optional=True, added_later=True)
    hull_cg: tuple[float, float, float] | None = vec3("mesh unit", None,
        "mesh hull: the ship's CG in the mesh's own coordinates (not set: above the centre of "
        "buoyancy below ship.hull_waterline, ship.kg above the keel)", optional=True,
        physical=(-1e7, 1e7), added_later=True)
    hull_waterline: float | None = real("mesh unit", None,
        "mesh hull: height of the design waterline in the mesh's coordinates, along "
        "hull_up_axis (sets the CG's x and y when hull_cg is not set; reported)",
        optional=True, physical=(-1e7, 1e7), added_later=True)
    hull_concavity: float | None = real("-", None,
        "mesh hull: concavity threshold of the convex decomposition (CoACD), relative to the "
        "mesh's size; smaller = more, closer parts (not set: 0.05)", low=0.01, high=1.0,
        optional=True, added_later=True)
    stem_angle_deg: float = real("deg", 30.0,
        "parametric hull: stem angle phi to the waterline (assumed)", low=5.0, high=90.0)
    entrance_angle_deg: float = real("deg", 30.0,
        "parametric hull: half waterline entrance angle alpha (assumed)", low=5.0, high=90.0)
    friction_coefficient: float = real("-", REQUIRED, "hull-ice friction", **NONNEG,
        physical=(0.0, 10.0))
    young_modulus: float = real("Pa", REQUIRED, "hull Young's modulus", **POS,
        physical=(10.0, 1e12))
    initial_position: tuple[float, float, float] = vec3("m", REQUIRED,
        "initial CG position [x, y, z]", physical=(-1e5, 1e5))
    initial_velocity: tuple[float, float, float] = vec3("m/s", REQUIRED,
        "initial CG velocity [vx, vy, vz]", physical=(-100.0, 100.0))
    level_ice_model: str = choice("fitted",
        "level-ice resistance: fitted line R = a v + b (eq. 19), or full Lindqvist",
        ("fitted", "lindqvist"))
    level_ice_slope: float = real("N s/m", 264.32, "fitted level-ice resistance slope a", **NONNEG,
        physical=(0.0, 1e12))
    level_ice_offset: float = real("N", 140.6, "fitted level-ice resistance offset b", **NONNEG,
        physical=(0.0, 1e12))
    level_ice_young_modulus: float = real("Pa", 50e6,
        "Young's modulus of the level-ice plate in the Lindqvist bending term (Table 10's "
        "90.9 kPa is the DEM contact modulus; assumed)",
        **POS, physical=(1e3, 1e12))
    open_water_form_factor: float = real("-", 0.1,
        "form factor k of R = 1/2 rho S v^2 (1 + k) C_F (assumed)", low=0.0, high=2.0)
    open_water_curve: Path | None = filepath(None,
        "CSV of v [m/s], R [N] replacing the ITTC-1957 estimate (not set: ITTC)", optional=True)
    hydrostatic_draft_points: int = integer("-", 29,
        "hydrostatic table: CG heights (drafts) sampled over initial z +- "
        "hydrostatic_heave_range; between nodes a cubic spline, outside them exact clipping",
        low=2, high=1000)
    hydrostatic_pitch_points: int = integer("-", 33,
        "hydrostatic table: pitch samples (1: pitch 0 only, other pitches clipped exactly)",
        low=1, high=1000)
    hydrostatic_pitch_range_deg: float = real("deg", 8.0,
        "hydrostatic table: pitch in [-range, range] (0 with 1 pitch point)", low=0.0,
        high=45.0)
    hydrostatic_roll_points: int = integer("-", 21,
        "hydrostatic table: roll samples (1: roll 0 only)", low=1, high=1000)
    hydrostatic_roll_range_deg: float = real("deg", 10.0,
        "hydrostatic table: roll in [-range, range] (0 with 1 roll point)", low=0.0, high=45.0)
    hydrostatic_heave_range: float = real("m", 0.28,
        "hydrostatic table: CG heights in [initial z - range, initial z + range] (the ends "
        "rounded to 1e-12 m)", **POS, physical=(1e-4, 1000.0), added_later=True)
    region_bounds: tuple[float, float, float] = vec3("-", (0.2, 0.6, 0.8),
        "where the ridge pushes (ridge ship --loads/--maps): the hull's regions stern | "
        "parallel midbody | shoulders | bow meet at these fractions of the waterline length, "
        "from the waterline's aft end (increasing, in (0, 1))", physical=(0.0, 1.0),
        added_later=True)
    region_bottom_angle_deg: float = real("deg", 45.0,
        "where the ridge pushes: a contact whose normal is within this angle of the hull's "
        "vertical axis counts to the bottom of its region, otherwise to the side", low=0.0,
        high=90.0, added_later=True)
    end_clearance: float = real("m", 0.5,
        "run ends when the ship's minimum x is this far past the ridge (§4.3)", **NONNEG,
        physical=(0.0, 1e4))
    max_time: float = real("s", 60.0, "hard limit of simulated time", **POS, physical=(1e-3, 1e6))
    propeller: PropellerParams      # the [ship.propeller] section (not a key of [ship])

    def ridge_path(self):
        """Where the ship crosses the ridge (:func:`dem_core.io.ridgefile.check_ridge_for_scene`):
        along y = initial y, half a beam to each side."""
        y, half = self.initial_position[1], 0.5 * self.beam
        return (y, half, "the path of the ship",
                f"the ship sails along y = {y:.4g} m (half beam {half:.4g} m)")


_SPECS = {cls.SECTION: {spec.name: spec for spec in cls.FIELDS}
          for cls in (ShipParams, PropellerParams)}


def _spec(path: str):
    section_name, name = path.rsplit(".", 1)
    return _SPECS[section_name][name]


#: largest hydrostatic table (draft x pitch x roll nodes): 12 x the default 29 x 33 x 21
MAX_HYDROSTATIC_NODES = 250_000


def _check_ship(ship: ShipParams) -> None:
    """What spans [ship] fields: the hull is a folder or a mesh file, the hydrostatic grid's
    points and ranges agree and its size is bounded, no field that cannot act is given."""
    if isinstance(ship.hull, Path) and not ship.hull.is_dir():
        if not ship.hull.is_file():
            raise _fail(_spec("ship.hull"), f"{str(ship.hull)!r} is neither a folder of convex "
                        "parts nor a mesh file")
        if ship.hull.name == "hull_parts.txt":
            raise _fail(_spec("ship.hull"), f"{str(ship.hull)!r} is a parts file: give the "
                        "folder that holds it")
    if ship.roll_gyration_radius is not None:
        raise _fail(_spec("ship.roll_gyration_radius"), f"{_fmt(ship.roll_gyration_radius)} has "
                    "no effect: the ship's roll is held (models.rigid_body moves it in surge, "
                    "heave and pitch); remove the key")
    for axis in ("pitch", "roll"):
        points = getattr(ship, f"hydrostatic_{axis}_points")
        span = getattr(ship, f"hydrostatic_{axis}_range_deg")
        if points > 1 and span == 0.0:
            raise _fail(_spec(f"ship.hydrostatic_{axis}_range_deg"), f"0 with ship.hydrostatic_"
                        f"{axis}_points = {points}: {points} nodes need a range > 0 (or give 1 "
                        f"point: {axis} 0 only)")
        if points == 1 and span > 0.0:
            raise _fail(_spec(f"ship.hydrostatic_{axis}_range_deg"), f"{_fmt(span)} with "
                        f"ship.hydrostatic_{axis}_points = 1: a single node holds {axis} 0 only, "
                        f"so the range has no effect (give >= 2 points, or range 0)")
    nodes = (ship.hydrostatic_draft_points * ship.hydrostatic_pitch_points
             * ship.hydrostatic_roll_points)
    if nodes > MAX_HYDROSTATIC_NODES:
        raise SceneError(
            f"ship.hydrostatic_draft_points x hydrostatic_pitch_points x hydrostatic_roll_points "
            f"= {ship.hydrostatic_draft_points} x {ship.hydrostatic_pitch_points} x "
            f"{ship.hydrostatic_roll_points} = {nodes:,} table nodes, limit "
            f"{MAX_HYDROSTATIC_NODES:,} (each node clips the whole hull once); use fewer points")
    bounds = ship.region_bounds
    if not (0.0 < bounds[0] < bounds[1] < bounds[2] < 1.0):
        raise _fail(_spec("ship.region_bounds"), f"{list(bounds)} must increase strictly "
                    f"inside (0, 1): fractions of the waterline length from its aft end where "
                    f"stern, parallel midbody, shoulders and bow meet (default [0.2, 0.6, 0.8])")
    forward, up = ship.hull_forward_axis or "+x", ship.hull_up_axis or "+z"
    if forward[1] == up[1]:
        raise _fail(_spec("ship.hull_up_axis"), f"{up!r} is along ship.hull_forward_axis = "
                    f"{forward!r}: the up axis must be at right angles to the forward axis")
    mesh = isinstance(ship.hull, Path) and ship.hull.is_file()
    if mesh and ship.hull_cg is None and ship.hull_waterline is None:
        raise _fail(_spec("ship.hull_cg"), "not set, and ship.hull_waterline is not set either: "
                    "a mesh hull needs its CG (hull_cg) or its design waterline (the CG is then "
                    "put above the centre of buoyancy, ship.kg above the keel)")


def _build(tables: dict, info: dict, base_dir: Path | None) -> ShipParams:
    """The [ship] part of a ship scene from its tables (:class:`dem_core.config.scene.ScenePart`)."""
    propeller = PropellerParams(**section_values(_SPECS["ship.propeller"], "ship.propeller",
                                                 tables["ship.propeller"], base_dir))
    given = [n for n in ("rate", "self_propulsion_speed") if getattr(propeller, n) is not None]
    if len(given) != 1:
        raise _fail(_spec("ship.propeller.rate"),
                    "give exactly one of ship.propeller.rate and "
                    f"ship.propeller.self_propulsion_speed (got {len(given)})")
    ship = ShipParams(**section_values(_SPECS["ship"], "ship", tables["ship"], base_dir),
                      propeller=propeller)
    _check_ship(ship)
    if ship.open_water_curve is not None and "open_water_resistance" not in info["effects"]:
        raise _fail(_spec("ship.open_water_curve"), f"{str(ship.open_water_curve)!r} has no "
                    "effect: scene.effects does not list open_water_resistance (add it, or "
                    "remove the key)")
    if ship.kg >= ship.hull_depth:
        raise _fail(_spec("ship.kg"), f"{_fmt(ship.kg)} is not below ship.hull_depth = "
                    f"{_fmt(ship.hull_depth)} m")
    return ship


#: the ship's part of a scene, registered with the scene loader on import
SHIP_PART = ScenePart(kind="ship", sections=(ShipParams, PropellerParams), build=_build)
register_scene_part(SHIP_PART)


if __name__ == "__main__":  # pragma: no cover
    print(fields_markdown())
