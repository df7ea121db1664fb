"""Scene files: TOML input for the ridge-creation, punch-test and ship scenes (source study ch. 4).

A scene file has the sections ``[scene]``, ``[water]``, ``[ridge]``, ``[creation]``, ``[punch]``
(punch scenes only), ``[ship]`` and ``[ship.propeller]`` (ship scenes only) and ``[output]``.
Every accepted key is declared once, as a field of its section's dataclass below (name, type,
SI unit, allowed range with its physical range, default, description; the vocabulary:
:mod:`dem_core.scene_fields`). :data:`SCENE_FIELDS` collects those declarations; they drive both
validation in :func:`load_scene` and the reference text of :func:`fields_markdown` (``python -m
dem_core.scene`` prints it). A new key is one line in its section. Keel geometry and the piece
counts: :mod:`dem_core.keel` (offered here as methods).

Validation is strict: an unknown section or key, a wrong type, a non-finite number, a value out of
range, an unknown effect or a missing referenced file stops with ONE :class:`SceneError` that
names the field path (e.g. ``ridge.void_fraction``), its unit and the allowed range.

Conventions (SPEC §2; decisions the source leaves open are marked "assumed"):

- World frame: x across the ridge (the ship's course), y along the ridge, z up, waterline z = 0.
- The ridge occupies y in [0, ridge.length] (the Table 9 initial CG y = 1.569 m is the centre line
  of the 3.137 m long Table 10 ridge) and is centred on x = ridge.center_x.
- Keel profile (Fig. 34): a trapezoid below the waterline, top width ``ridge.width_waterline`` at
  z = 0, bottom width ``ridge.keel_width`` at z = -keel_height; no sail is modelled. The rubble
  volume is (1 - void_fraction) times the keel volume (trapezoid area x ridge length).
- The level ice floats freely: its underside lies at z = -(ice_density / water.density) * h.
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from . import keel
from .effects import EFFECTS as _EFFECT_REGISTRY
from .keel import (POLYGON_AREA_FILL_MEASURED, RUBBLE_EDGES_BETA,  # noqa: F401 (re-exported)
                   RUBBLE_LENGTH_BETA, RUBBLE_WIDTH_BETA)
from .scene_fields import (NONNEG, POS, REQUIRED, FieldSpec, SceneError, choice, effect_list,
                           filepath, flag, integer, real, section, string, vec3)
from .scene_fields import fail as _fail
from .scene_fields import fmt as _fmt
from .scene_fields import section_values as _values
from .scene_fields import type_name as _type_name

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["scene_toml",
    "ENGINE_SETTINGS",
    "check_engine_settings",
    "with_engine_settings",
    "EFFECTS",
    "SCENE_FIELDS",
    "CreationParams",
    "FieldSpec",
    "OutputParams",
    "PropellerParams",
    "PunchParams",
    "RidgeParams",
    "Scene",
    "SceneError",
    "SceneInfo",
    "ShipParams",
    "WaterParams",
    "fields_markdown",
    "load_scene",
    "parse_scene",
]


# --------------------------------------------------------------------------------------------
# Effects vocabulary (SPEC §2 "Effects"): a scene computes only the effects it lists.
# --------------------------------------------------------------------------------------------
#: name -> (description, scene kinds that may list it): a view of the one registry,
#: :data:`dem_core.effects.EFFECTS` (which also says what each effect builds and runs).
EFFECTS: dict[str, tuple[str, tuple[str, ...]]] = {
    name: (effect.description, effect.kinds) for name, effect in _EFFECT_REGISTRY.items()}

SCENE_KINDS = ("ridge", "punch", "ship")


# --------------------------------------------------------------------------------------------
# The sections: one frozen dataclass each, one declaration per key (field names = TOML keys,
# declaration order = order in the generated reference). Each number has an upper bound, and a
# lower bound where 0 or a tiny positive value is nonsense: ``physical`` (issue 19), wide enough
# for model basins and full scale alike. It keeps magnitudes such as gravity = 1e12, friction =
# 1e12, young_modulus = 1e±300 or center_x = 1e300 out of the engine, where they gave 0 steps,
# 1e152 steps or NaN statistics; it tightens the field's own bound (the openness at 0 kept).
# --------------------------------------------------------------------------------------------
_NAME_FORBIDDEN = set('/\\:*?"<>|')


def file_name_problem(name) -> str | None:
    """Why ``name`` cannot be used as (part of) one file name, or None: a path separator or a
    character Windows refuses, a control character, '.' or '..', a leading '.' or '-', or more
    than 200 characters."""
    if not isinstance(name, str):
        return "is not a string"
    if len(name) > 200:
        return f"has {len(name)} characters (at most 200)"
    bad = sorted({c for c in name if c in _NAME_FORBIDDEN or ord(c) < 32 or ord(c) == 127})
    if bad:
        return f"contains {', '.join(repr(c) for c in bad)} (a path separator or a character " \
               f"not allowed in file names)"
    if name.strip() in (".", ".."):
        return "is a folder reference"
    if name.startswith((".", "-")):
        return "starts with '.' or '-'"
    return None


@section("scene")
class SceneInfo:
    name: str = string(REQUIRED, "scene name, written into outputs")
    kind: str = choice(REQUIRED, "which simulation the scene describes",
        ("ridge", "punch", "ship"))
    seed: int = integer("-", 0, "seed of the one random generator (rubble shapes, placement)",
        low=0, high=2**63 - 1)
    effects: tuple[str, ...] = effect_list("effects computed in this scene; anything not listed "
        "is off")
    description: str | None = string(None, "free text", optional=True)
    gravity: float = real("m/s^2", 9.81, "gravitational acceleration", **POS,
        physical=(0.1, 100.0))

    def __post_init__(self):
        # the name becomes part of file names (VTK series, shipped ridges): it must stay one
        # file name, never a path that leaves its folder (issue 33: "../../ESCAPED")
        problem = file_name_problem(self.name)
        if problem:
            from .scene_fields import fail
            spec = next(f for f in type(self).FIELDS if f.name == "name")
            raise fail(spec, f"{self.name!r} {problem}; the name is used in file names")

    def has(self, effect: str) -> bool:
        """True when ``effect`` is listed (unknown names raise, to catch typos in code)."""
        if effect not in EFFECTS:
            raise ValueError(f"effect must be one of {', '.join(EFFECTS)}; got {effect!r}")
        return effect in self.effects


@section("water")
class WaterParams:
    density: float = real("kg/m^3", 1000.0, "water density rho_w (model basin: fresh water)",
        **POS, physical=(500.0, 2000.0))
    drag_coefficient: float = real("-", 1.0,
        "quadratic drag coefficient C_d (eq. 16) of structures moving in water (punch); "
        "rubble uses ridge.viscous_damping_coefficient (assumed)",
        **NONNEG, physical=(0.0, 10.0))


# sleep_speed and contact_reuse came last into the dataclass: they keep that place (scene
# fingerprints of existing checkpoints) and are listed after frac
_RIDGE_LISTED = (
    "width_waterline", "keel_width", "keel_height", "length", "center_x", "void_fraction",
    "rubble_thickness", "rubble_shape", "box_length", "box_width", "box_length_variation",
    "box_width_variation", "box_thickness_variation", "ice_density", "young_modulus",
    "bending_strength", "poisson_ratio", "cohesion_coefficient", "viscous_damping_coefficient",
    "normal_damping_coefficient", "tangential_dissipation_coefficient", "friction_coefficient",
    "frac", "sleep_speed", "contact_reuse", "level_ice_thickness")


@section("ridge", listed=_RIDGE_LISTED)
class RidgeParams:
    """Tables 8 and 10. Keel geometry: :mod:`dem_core.keel`."""

    width_waterline: float = real("m", REQUIRED,
        "ridge width at the waterline = top width of the keel trapezoid", **POS,
        physical=(1e-3, 1e4))
    keel_width: float = real("m", REQUIRED,
        "keel width at the keel bottom (0 = triangular keel); at most width_waterline", **NONNEG,
        physical=(0.0, 1e4))
    keel_height: float = real("m", REQUIRED, "keel depth below the waterline", **POS,
        physical=(1e-3, 100.0))
    length: float = real("m", REQUIRED, "ridge length along y", **POS, physical=(1e-3, 1e4))
    center_x: float = real("m", 0.0, "x of the ridge centre line (profile symmetric about it)",
        physical=(-1e5, 1e5))
    void_fraction: float = real("-", REQUIRED, "keel porosity (void volume / keel volume)",
        low=0.0, high=1.0, high_open=True)
    rubble_thickness: float = real("m", REQUIRED, "rubble piece thickness t", **POS,
        physical=(1e-4, 10.0))
    rubble_shape: str = choice("polygon", "polygon (beta-distributed §3.4) or legacy box pieces",
        ("polygon", "box"))
    box_length: float | None = real("m", None, "box shape: mean piece length (required for box)",
        **POS, optional=True, physical=(1e-4, 100.0))
    box_width: float | None = real("m", None, "box shape: mean piece width (required for box)",
        **POS, optional=True, physical=(1e-4, 100.0))
    box_length_variation: float = real("-", 0.5,
        "box shape: uniform relative variation of the length (+-, §3.4)", low=0.0, high=1.0,
        high_open=True)
    box_width_variation: float = real("-", 0.1,
        "box shape: uniform relative variation of the width (+-, §3.4)", low=0.0, high=1.0,
        high_open=True)
    box_thickness_variation: float = real("-", 0.05,
        "box shape: uniform relative variation of the thickness (+-, §3.4)", low=0.0, high=1.0,
        high_open=True)
    ice_density: float = real("kg/m^3", REQUIRED, "rubble and level-ice density", **POS,
        physical=(100.0, 2000.0))
    young_modulus: float = real("Pa", REQUIRED, "ice Young's modulus Y (eq. 7)", **POS,
        physical=(10.0, 1e12))
    bending_strength: float = real("Pa", REQUIRED,
        "ice bending strength sigma_b (Lindqvist level-ice resistance)", **POS,
        physical=(1.0, 1e10))
    poisson_ratio: float = real("-", REQUIRED, "ice Poisson's ratio nu", low=0.0, high=0.5,
        high_open=True)
    cohesion_coefficient: float = real("-", REQUIRED,
        "cohesion coefficient c (Tables 8/10), dimensionless: Y_coh = c * young_modulus (Pa), "
        "F_coh = Y_coh * A0 (eq. 9)",
        **NONNEG, physical=(0.0, 1.0))
    viscous_damping_coefficient: float = real("-", REQUIRED,
        "water drag coefficient C_d of rubble pieces (eq. 16)", **NONNEG, physical=(0.0, 10.0))
    normal_damping_coefficient: float = real("-", REQUIRED, "normal damping gamma_n (eq. 8)",
        **NONNEG, physical=(0.0, 10.0))
    tangential_dissipation_coefficient: float = real("-", REQUIRED,
        "tangential dissipation gamma_t (eq. 13)", **NONNEG, physical=(0.0, 10.0))
    friction_coefficient: float = real("-", REQUIRED, "ice-ice Coulomb friction mu", **NONNEG,
        physical=(0.0, 10.0))
    frac: float = real("-", REQUIRED, "time-step fraction: dt = frac * sqrt(m_min / k_max)",
        low=0.0, high=1.0, low_open=True)
    level_ice_thickness: float = real("m", REQUIRED,
        "thickness h of the surrounding level ice (not given in Tables 8/10)", **POS,
        physical=(1e-4, 20.0))
    sleep_speed: float = real("m/s", 0.0,
        "sleeping bodies (accuracy knob): a piece slower than this, whose loads could not give "
        "it this speed within 50 DEM steps and that touches only such pieces, is not simulated "
        "until disturbed (dem_core.sleep); 0 = off, every piece simulated at every step",
        low=0.0, high=1.0)
    contact_reuse: float = real("-", 0.0,
        "contact reuse (accuracy knob): a touching pair whose contact point moved less than "
        "this fraction of its overlap depth since its last exact intersection takes its overlap "
        "to first order from that one (dem_core.forces.pair_contact_reuse_kernel); 0 = off, "
        "every touching pair intersected exactly at every step",
        low=0.0, high=1.0, added_later=True)

    @property
    def profile_area(self) -> float:
        """:func:`dem_core.keel.profile_area` (m²)."""
        return keel.profile_area(self)

    @property
    def keel_volume(self) -> float:
        """:func:`dem_core.keel.keel_volume` (m³)."""
        return keel.keel_volume(self)

    def rubble_profile_area(self, water_density: float) -> float:
        """:func:`dem_core.keel.rubble_profile_area` (m²)."""
        return keel.rubble_profile_area(self, water_density)

    def rubble_profile_volume(self, water_density: float) -> float:
        """:func:`dem_core.keel.rubble_profile_volume` (m³)."""
        return keel.rubble_profile_volume(self, water_density)

    def solid_volume(self, water_density: float) -> float:
        """:func:`dem_core.keel.solid_volume`: ice volume in the keel, m³."""
        return keel.solid_volume(self, water_density)

    def half_width_at(self, z: float) -> float:
        """:func:`dem_core.keel.half_width_at` (m)."""
        return keel.half_width_at(self, z)

    def level_ice_underside(self, water_density: float) -> float:
        """:func:`dem_core.keel.level_ice_underside`: z of the level ice's underside, m."""
        return keel.level_ice_underside(self, water_density)


@section("creation")
class CreationParams:
    """§4.1."""

    method: str = choice("mould",
        "how the keel is formed (dem_core.ridge_creation): mould = pieces spread over the "
        "target profile and grown in place inside its walls, then the walls withdrawn "
        "(assumed; reaches the profile); planes = the source's float-up and compaction "
        "between two auxiliary planes (§4.1)", ("mould", "planes"))
    plane_speed: float = real("m/s", 0.02,
        "speed of each auxiliary plane while compacting the keel (assumed)", **POS,
        physical=(1e-6, 10.0))
    reversal_duration: float = real("s", 2.0,
        "run ends after the planes have been reversing this long (§4.1)", **POS,
        physical=(1e-3, 1e5))
    max_time: float = real("s", 120.0, "hard limit of simulated time", **POS, physical=(1e-3, 1e6))
    grid_spacing_factor: float = real("-", 1.0, "initial grid spacing in units of d_max (eq. 44)",
        low=1.0, physical=(1.0, 100.0))
    friction_floor: float = real("-", 1.0,
        "lowest fraction of the rubble friction while the rubble holds the auxiliary planes "
        "back (creation-only easing, assumed; 1 = no easing, the default)",
        low=0.0, high=1.0, low_open=True)


@section("punch")
class PunchParams:
    """Table 7, §4.2."""

    diameter: float = real("m", REQUIRED, "cylinder diameter", **POS, physical=(1e-3, 100.0))
    height: float = real("m", 1.0, "cylinder height (Table 7 thickness)", **POS,
        physical=(1e-3, 1000.0))
    mass: float = real("kg", REQUIRED, "cylinder mass", **POS, physical=(1e-6, 1e10))
    young_modulus: float = real("Pa", 200e9, "punch Young's modulus (steel ASTM-A36)", **POS,
        physical=(10.0, 1e12))
    friction_coefficient: float = real("-", 0.2,
        "steel-ice friction (assumed = Table 9 hull value)", **NONNEG, physical=(0.0, 10.0))
    speed: float = real("m/s", 0.007, "constant downward speed", **POS, physical=(1e-6, 100.0))
    start_height: float = real("m", 0.05,
        "initial height of the punch base above the level-ice top surface (assumed)", **NONNEG,
        physical=(0.0, 1000.0))
    stop_depth_below_keel: float = real("m", 0.2,
        "run ends when the base is this far below the keel bottom", **NONNEG,
        physical=(0.0, 1000.0))
    facet_count: int = integer("-", 32, "number of side facets of the cylinder mesh", low=8,
        high=4096)
    position_x: float | None = real("m", None, "x of the punch axis (not set: ridge.center_x)",
        optional=True, physical=(-1e5, 1e5))
    position_y: float | None = real("m", None,
        "y of the punch axis (not set: ridge centre line, ridge.length / 2)", optional=True,
        physical=(-1e5, 1e5))
    open_water_reference: bool = flag(True,
        "also run the punch in open water and subtract it (eq. 45)")
    max_time: float | None = real("s", None,
        "hard limit of simulated time (not set: travel distance / speed + 10 %)", **POS,
        optional=True, physical=(1e-3, 1e6))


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
        'decomposed into convex parts for contact, its hydrostatics from the mesh itself)')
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


@section("output")
class OutputParams:
    vtk_every: int = integer("steps", 0, "write a VTK frame every N steps (0 = none)", low=0,
        high=2**31 - 1)
    csv_every: int = integer("steps", 10, "write a CSV row every N steps", low=1, high=2**31 - 1)


#: every section's declarations, in reference order
SECTION_CLASSES = (SceneInfo, WaterParams, RidgeParams, CreationParams, PunchParams, ShipParams,
                   PropellerParams, OutputParams)
SECTIONS = tuple(cls.SECTION for cls in SECTION_CLASSES)
#: the accepted keys (FieldSpec: name, type, SI unit, allowed range, default, description),
#: generated from the declarations above; order = order in the generated reference
SCENE_FIELDS: tuple[FieldSpec, ...] = tuple(spec for cls in SECTION_CLASSES for spec in cls.FIELDS)
#: path -> declared physical range (low, high) (a view of the declarations)
PHYSICAL_RANGES = {spec.path: spec.physical for spec in SCENE_FIELDS
                   if spec.physical is not None}
_unbounded = [spec.path for spec in SCENE_FIELDS
              if spec.kind in ("float", "int", "vec3") and spec.high is None]
assert not _unbounded, f"scene fields without an upper bound: {_unbounded}"

_SECTION_KINDS = {"punch": ("punch",), "ship": ("ship",), "ship.propeller": ("ship",)}
_FIELDS_BY_SECTION: dict[str, dict[str, FieldSpec]] = {
    cls.SECTION: {spec.name: spec for spec in cls.FIELDS} for cls in SECTION_CLASSES}


@dataclass(frozen=True)
class Scene:
    """A validated scene. ``punch`` is set for punch scenes only, ``ship`` for ship scenes only."""

    scene: SceneInfo
    water: WaterParams
    ridge: RidgeParams
    creation: CreationParams
    output: OutputParams
    punch: PunchParams | None = None
    ship: ShipParams | None = None
    # the file the scene was read from: not part of its content (equality, fingerprints)
    source: Path | None = dataclasses.field(default=None, compare=False)

    @property
    def name(self) -> str:
        return self.scene.name

    @property
    def kind(self) -> str:
        return self.scene.kind

    @property
    def seed(self) -> int:
        return self.scene.seed

    @property
    def effects(self) -> tuple[str, ...]:
        return self.scene.effects

    def rubble_kwargs(self) -> dict:
        """Keyword arguments of ``dem_core.generate_rubble(n, **kwargs)`` for this ridge."""
        r = self.ridge
        kwargs = {"thickness": r.rubble_thickness, "shape": r.rubble_shape, "seed": self.seed}
        if r.rubble_shape == "box":
            kwargs.update(box_length=r.box_length, box_width=r.box_width,
                          box_length_variation=r.box_length_variation,
                          box_width_variation=r.box_width_variation,
                          box_thickness_variation=r.box_thickness_variation)
        return kwargs

    def mean_piece_volume(self, method: str = "auto") -> float:
        """Mean rubble-piece volume in m³ (:func:`dem_core.keel.mean_piece_volume`)."""
        return keel.mean_piece_volume(self, method)

    def particle_count(self, method: str = "auto") -> int:
        """Number of rubble pieces filling the keel (:func:`dem_core.keel.particle_count`)."""
        return keel.particle_count(self, method)

    def to_dict(self) -> dict:
        """Plain dict of all values (paths as strings), e.g. for ridge-file metadata."""
        def convert(obj):
            if dataclasses.is_dataclass(obj):
                return {f.name: convert(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
            if isinstance(obj, Path):
                return str(obj)
            if isinstance(obj, tuple):
                return [convert(v) for v in obj]
            return obj
        return convert(self)


# --------------------------------------------------------------------------------------------
# Parsing and validation (the values: dem_core.scene_fields; here what spans fields)
# --------------------------------------------------------------------------------------------
def _section_values(section: str, table: dict, base_dir: Path | None) -> dict:
    return _values(_FIELDS_BY_SECTION[section], section, table, base_dir)


def _spec(path: str) -> FieldSpec:
    section, name = path.rsplit(".", 1)
    return _FIELDS_BY_SECTION[section][name]


def parse_scene(data: dict, base_dir: Path | None = None, source: Path | None = None) -> Scene:
    """Validate a scene given as a parsed TOML dict (see :func:`load_scene`)."""
    if not isinstance(data, dict):
        raise SceneError("scene must be a TOML table")
    tables = dict(data)
    ship_table = tables.get("ship")
    if isinstance(ship_table, dict) and "propeller" in ship_table:
        ship_table = dict(ship_table)
        tables["ship.propeller"] = ship_table.pop("propeller")
        tables["ship"] = ship_table
    for section, table in tables.items():
        if section not in SECTIONS:
            raise SceneError(f"[{section}]: unknown section; a scene has the sections "
                             + ", ".join(f"[{s}]" for s in SECTIONS))
        if not isinstance(table, dict):
            raise SceneError(f"[{section}]: must be a table, got {_type_name(table)}")
    if "scene" not in tables:
        raise SceneError("[scene]: missing section (needs at least name, kind and effects)")
    info = _section_values("scene", tables["scene"], base_dir)
    kind = info["kind"]
    for effect in info["effects"]:
        if kind not in EFFECTS[effect][1]:
            raise _fail(_spec("scene.effects"), f"effect {effect!r} does not apply to "
                        f"scene.kind = {kind!r} (only to {', '.join(EFFECTS[effect][1])})")
    for section, kinds in _SECTION_KINDS.items():
        if section in tables and kind not in kinds:
            raise SceneError(f"[{section}]: section is not used by scene.kind = {kind!r}")
    if "ridge" not in tables:
        raise SceneError("[ridge]: missing section (every scene needs its ridge)")
    if kind == "punch" and "punch" not in tables:
        raise SceneError("[punch]: missing section (required for scene.kind = 'punch')")
    if kind == "ship" and "ship" not in tables:
        raise SceneError("[ship]: missing section (required for scene.kind = 'ship')")
    if kind == "ship" and "ship.propeller" not in tables:
        raise SceneError("[ship.propeller]: missing section (required for scene.kind = 'ship')")

    water = WaterParams(**_section_values("water", tables.get("water", {}), base_dir))
    ridge = RidgeParams(**_section_values("ridge", tables["ridge"], base_dir))
    _check_ridge(ridge, water)
    creation = CreationParams(**_section_values("creation", tables.get("creation", {}), base_dir))
    output = OutputParams(**_section_values("output", tables.get("output", {}), base_dir))
    punch = ship = None
    if kind == "punch":
        punch = PunchParams(**_section_values("punch", tables["punch"], base_dir))
        _check_punch(punch, ridge)
    if kind == "ship":
        propeller = PropellerParams(**_section_values("ship.propeller", tables["ship.propeller"],
                                                      base_dir))
        given = [n for n in ("rate", "self_propulsion_speed") if getattr(propeller, n) is not None]
        if len(given) != 1:
            raise _fail(_spec("ship.propeller.rate"),
                        "give exactly one of ship.propeller.rate and "
                        f"ship.propeller.self_propulsion_speed (got {len(given)})")
        ship = ShipParams(**_section_values("ship", tables["ship"], base_dir),
                          propeller=propeller)
        _check_ship(ship)
        if ship.open_water_curve is not None and "open_water_resistance" not in info["effects"]:
            raise _fail(_spec("ship.open_water_curve"), f"{str(ship.open_water_curve)!r} has no "
                        "effect: scene.effects does not list open_water_resistance (add it, or "
                        "remove the key)")
        if ship.kg >= ship.hull_depth:
            raise _fail(_spec("ship.kg"), f"{_fmt(ship.kg)} is not below ship.hull_depth = "
                        f"{_fmt(ship.hull_depth)} m")
    return Scene(scene=SceneInfo(**info), water=water, ridge=ridge, creation=creation,
                 output=output, punch=punch, ship=ship, source=source)


def _check_ridge(ridge: RidgeParams, water: WaterParams) -> None:
    if ridge.keel_width > ridge.width_waterline:
        raise _fail(_spec("ridge.keel_width"), f"{_fmt(ridge.keel_width)} exceeds "
                    f"ridge.width_waterline = {_fmt(ridge.width_waterline)} m")
    if ridge.rubble_shape == "box":
        for name in ("box_length", "box_width"):
            if getattr(ridge, name) is None:
                raise _fail(_spec(f"ridge.{name}"), "missing (required when "
                            "ridge.rubble_shape = 'box')")
    if ridge.ice_density >= water.density:
        raise _fail(_spec("ridge.ice_density"), f"{_fmt(ridge.ice_density)} does not float in "
                    f"water.density = {_fmt(water.density)} kg/m^3")
    if ridge.rubble_thickness >= ridge.keel_height:
        raise _fail(_spec("ridge.rubble_thickness"), f"{_fmt(ridge.rubble_thickness)} is not "
                    f"below ridge.keel_height = {_fmt(ridge.keel_height)} m")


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


def _check_punch(punch: PunchParams, ridge: RidgeParams) -> None:
    if punch.diameter >= ridge.length:
        raise _fail(_spec("punch.diameter"), f"{_fmt(punch.diameter)} does not fit in "
                    f"ridge.length = {_fmt(ridge.length)} m")
    # the top must stay above the waterline at the deepest point (base below the keel)
    deepest = ridge.keel_height + punch.stop_depth_below_keel
    if punch.height <= deepest:
        raise _fail(_spec("punch.height"), f"{_fmt(punch.height)} would be fully submerged at "
                    f"the end: ridge.keel_height + punch.stop_depth_below_keel = "
                    f"{_fmt(deepest)} m")


def read_scene_data(path) -> dict:
    """The TOML tables of a scene file, not yet validated; SceneError (one line naming the
    file) for a missing file, invalid TOML, text that is not UTF-8 and arrays or tables nested
    more than :data:`dem_core.errors.MAX_NESTING` deep (the parser's RecursionError before)."""
    from .errors import nesting_error, not_a_file, too_deep
    path = Path(path)
    where = f"scene file {str(path)!r}"
    if not path.is_file():
        raise SceneError(f"{where}: {not_a_file(path)}")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"{where}: not UTF-8 text: {exc}") from None
    except RecursionError:
        raise SceneError(too_deep(where)) from None
    deep = nesting_error(data)
    if deep:
        raise SceneError(f"{where}: {deep}; a scene nests at most a few levels") from None
    return data


def load_scene(path) -> Scene:
    """Read and validate a scene TOML file. Raises SceneError (a ValueError) with one message."""
    path = Path(path)
    data = read_scene_data(path)
    try:
        return parse_scene(data, base_dir=path.resolve().parent, source=path.resolve())
    except SceneError as exc:
        raise SceneError(f"scene file {str(path)!r}: {exc}") from None


def fields_markdown() -> str:
    """Markdown reference of every scene key (generated from SCENE_FIELDS)."""
    lines = ["Scene file reference (generated from `dem_core.scene.SCENE_FIELDS`).", "",
             "Effects: " + "; ".join(f"`{k}` — {v[0]}" for k, v in EFFECTS.items()), ""]
    for section in SECTIONS:
        lines += [f"### [{section}]", "", "| key | type | unit | allowed | default | meaning |",
                  "|---|---|---|---|---|---|"]
        for spec in _FIELDS_BY_SECTION[section].values():
            lines.append(f"| `{spec.name}` | {spec.kind} | {spec.unit} | {spec.range_text()} | "
                         f"{spec.default_text()} | {spec.description} |")
        lines.append("")
    return "\n".join(lines)



# -- engine settings (accuracy knobs): one path from an option to the engine ------------------
#: The [ridge] fields a run may override without changing the ridge (the accuracy knobs of
#: ``--frac``, ``--sleep-speed``, ``--contact-reuse``): the engine reads them from the scene.
ENGINE_SETTINGS = ("frac", "sleep_speed", "contact_reuse")


def check_engine_settings(**settings) -> dict:
    """``{name: float}`` of the given engine settings (:data:`ENGINE_SETTINGS`; None = not
    given, left out), each checked by its own [ridge] field spec: SceneError naming
    ``ridge.<name>`` otherwise. Needs no scene (a command checks its options before reading
    one)."""
    from .scene_fields import _check_number
    unknown = sorted(set(settings) - set(ENGINE_SETTINGS))
    if unknown:
        raise ValueError(f"engine settings: unknown {unknown}; known: {list(ENGINE_SETTINGS)}")
    specs = _FIELDS_BY_SECTION["ridge"]
    return {name: _check_number(specs[name], value) for name, value in settings.items()
            if value is not None}


def with_engine_settings(scene: Scene, **settings) -> Scene:
    """``scene`` with its [ridge] engine settings (:data:`ENGINE_SETTINGS`) replaced by the
    given ones (None = the scene's), validated once by their field specs
    (:func:`check_engine_settings`; SceneError names ``ridge.<name>``). The same scene object
    when nothing is given. Every run (punch, monolithic ship, the ridge FMU) takes its engine
    settings from the scene it is given."""
    changes = check_engine_settings(**settings)
    if not changes:
        return scene
    return dataclasses.replace(scene, ridge=dataclasses.replace(scene.ridge, **changes))


# -- scene data -> TOML text (a scene file written back: FMU resources, sweep tasks) ------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"scene value {v!r} is not finite")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to TOML")


def scene_toml(data: dict, comment: str = "") -> str:
    """TOML text of scene data (tables of scalars and arrays, nested [ship.propeller])."""
    lines = [f"# {ln}" for ln in comment.splitlines()]

    def table(name, tab):
        scalars = {k: v for k, v in tab.items() if not isinstance(v, dict)}
        lines.append(f"\n[{name}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in tab.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for name, tab in data.items():
        if not isinstance(tab, dict):
            raise TypeError(f"scene data: top-level {name!r} must be a table")
        table(name, tab)
    return "\n".join(lines).lstrip("\n") + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(fields_markdown())
