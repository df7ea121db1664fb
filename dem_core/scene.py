"""Scene files: TOML input for the ridge-creation, punch-test and ship scenes (source study ch. 4).

A scene file has the sections ``[scene]``, ``[water]``, ``[ridge]``, ``[creation]``, ``[punch]``
(punch scenes only), ``[ship]`` and ``[ship.propeller]`` (ship scenes only) and ``[output]``.
Every accepted key is listed once in :data:`SCENE_FIELDS` (name, type, SI unit, allowed range,
default, description). That one table drives both validation in :func:`load_scene` and the
reference text of :func:`fields_markdown` (``python -m dem_core.scene`` prints it).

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
from typing import Any

from .effects import EFFECTS as _EFFECT_REGISTRY

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["scene_toml", 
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


class SceneError(ValueError):
    """Invalid scene file: the message names the field path, its unit and the allowed range."""


# --------------------------------------------------------------------------------------------
# Effects vocabulary (SPEC §2 "Effects"): a scene computes only the effects it lists.
# --------------------------------------------------------------------------------------------
#: name -> (description, scene kinds that may list it): a view of the one registry,
#: :data:`dem_core.effects.EFFECTS` (which also says what each effect builds and runs).
EFFECTS: dict[str, tuple[str, tuple[str, ...]]] = {
    name: (effect.description, effect.kinds) for name, effect in _EFFECT_REGISTRY.items()}

SCENE_KINDS = ("ridge", "punch", "ship")

# Rubble distributions (source §3.4.1, SPEC §2): AABB width/length in metres ~ Beta(a, b);
# edge count = round(10 * Beta(a, b)) clamped to [4, 8].
RUBBLE_WIDTH_BETA = (6.22, 72.09)
RUBBLE_LENGTH_BETA = (6.47, 73.89)
RUBBLE_EDGES_BETA = (14.16, 12.23)
# Measured mean ratio of piece area to its AABB area from the basin images (§3.4.2: "on
# average ... 65%"). Used for the particle count only when dem_core.rubble is unavailable.
POLYGON_AREA_FILL_MEASURED = 0.65

_REQUIRED = object()  # default marker: the key must be given


@dataclass(frozen=True)
class FieldSpec:
    """One accepted scene key.

    kind: "float", "int", "str", "bool", "choice", "vec3", "effects", "path".
    low/high: numeric bounds (None = unbounded); low_open/high_open: bound excluded.
    For "path" fields the value "default" is kept as is; other strings are resolved against the
    scene file's folder and must exist.
    """

    section: str
    name: str
    kind: str
    unit: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    optional: bool = False  # default None = "not given" (meaning in the description)

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED

    def range_text(self) -> str:
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "effects":
            return "list of distinct names from: " + ", ".join(EFFECTS)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "path":
            return '"default" or an existing path (relative to the scene file)'
        if self.kind == "str":
            return "non-empty string"
        if self.low is None and self.high is None:
            return "any finite number"
        lo = "-inf" if self.low is None else _fmt(self.low)
        hi = "inf" if self.high is None else _fmt(self.high)
        left = "(" if (self.low is None or self.low_open) else "["
        right = ")" if (self.high is None or self.high_open) else "]"
        text = f"{left}{lo}, {hi}{right}"
        return ("each component in " + text) if self.kind == "vec3" else text

    def default_text(self) -> str:
        if self.required:
            return "required"
        if self.default is None:
            return "not set"
        if isinstance(self.default, str):
            return repr(self.default)
        if isinstance(self.default, (tuple, list)):
            return "[" + ", ".join(_fmt(v) if not isinstance(v, str) else repr(v)
                                   for v in self.default) + "]"
        return _fmt(self.default)


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _f(section, name, unit, default, description, low=None, high=None, low_open=False,
       high_open=False, optional=False):
    return FieldSpec(section, name, "float", unit, default, description, low, high, low_open,
                     high_open, optional=optional)


def _i(section, name, unit, default, description, low=None, high=None):
    return FieldSpec(section, name, "int", unit, default, description, low, high)


POS = dict(low=0.0, low_open=True)   # > 0
NONNEG = dict(low=0.0)               # >= 0
UNIT = dict(low=0.0, high=1.0)       # [0, 1]

# The one declarative table of scene keys. Order = order in the generated reference.
SCENE_FIELDS: tuple[FieldSpec, ...] = (
    # [scene]
    FieldSpec("scene", "name", "str", "-", _REQUIRED, "scene name, written into outputs"),
    FieldSpec("scene", "kind", "choice", "-", _REQUIRED,
              "which simulation the scene describes", choices=SCENE_KINDS),
    _i("scene", "seed", "-", 0, "seed of the one random generator (rubble shapes, placement)",
       low=0, high=2**63 - 1),
    FieldSpec("scene", "effects", "effects", "-", _REQUIRED,
              "effects computed in this scene; anything not listed is off"),
    FieldSpec("scene", "description", "str", "-", None, "free text", optional=True),
    _f("scene", "gravity", "m/s^2", 9.81, "gravitational acceleration", **POS),
    # [water]
    _f("water", "density", "kg/m^3", 1000.0, "water density rho_w (model basin: fresh water)",
       **POS),
    _f("water", "drag_coefficient", "-", 1.0,
       "quadratic drag coefficient C_d (eq. 16) of structures moving in water (punch); "
       "rubble uses ridge.viscous_damping_coefficient (assumed)", **NONNEG),
    # [ridge]  (Tables 8 and 10)
    _f("ridge", "width_waterline", "m", _REQUIRED,
       "ridge width at the waterline = top width of the keel trapezoid", **POS),
    _f("ridge", "keel_width", "m", _REQUIRED,
       "keel width at the keel bottom (0 = triangular keel); at most width_waterline", **NONNEG),
    _f("ridge", "keel_height", "m", _REQUIRED, "keel depth below the waterline", **POS),
    _f("ridge", "length", "m", _REQUIRED, "ridge length along y", **POS),
    _f("ridge", "center_x", "m", 0.0, "x of the ridge centre line (profile symmetric about it)"),
    _f("ridge", "void_fraction", "-", _REQUIRED, "keel porosity (void volume / keel volume)",
       low=0.0, high=1.0, high_open=True),
    _f("ridge", "rubble_thickness", "m", _REQUIRED, "rubble piece thickness t", **POS),
    FieldSpec("ridge", "rubble_shape", "choice", "-", "polygon",
              "polygon (beta-distributed §3.4) or legacy box pieces", choices=("polygon", "box")),
    _f("ridge", "box_length", "m", None, "box shape: mean piece length (required for box)",
       optional=True, **POS),
    _f("ridge", "box_width", "m", None, "box shape: mean piece width (required for box)",
       optional=True, **POS),
    _f("ridge", "box_length_variation", "-", 0.5,
       "box shape: uniform relative variation of the length (+-, §3.4)", low=0.0, high=1.0,
       high_open=True),
    _f("ridge", "box_width_variation", "-", 0.1,
       "box shape: uniform relative variation of the width (+-, §3.4)", low=0.0, high=1.0,
       high_open=True),
    _f("ridge", "box_thickness_variation", "-", 0.05,
       "box shape: uniform relative variation of the thickness (+-, §3.4)", low=0.0, high=1.0,
       high_open=True),
    _f("ridge", "ice_density", "kg/m^3", _REQUIRED, "rubble and level-ice density", **POS),
    _f("ridge", "young_modulus", "Pa", _REQUIRED, "ice Young's modulus Y (eq. 7)", **POS),
    _f("ridge", "bending_strength", "Pa", _REQUIRED,
       "ice bending strength sigma_b (Lindqvist level-ice resistance)", **POS),
    _f("ridge", "poisson_ratio", "-", _REQUIRED, "ice Poisson's ratio nu", low=0.0, high=0.5,
       high_open=True),
    _f("ridge", "cohesion_coefficient", "-", _REQUIRED,
       "cohesion coefficient c (Tables 8/10), dimensionless: Y_coh = c * young_modulus (Pa), "
       "F_coh = Y_coh * A0 (eq. 9)", **NONNEG),
    _f("ridge", "viscous_damping_coefficient", "-", _REQUIRED,
       "water drag coefficient C_d of rubble pieces (eq. 16)", **NONNEG),
    _f("ridge", "normal_damping_coefficient", "-", _REQUIRED,
       "normal damping gamma_n (eq. 8)", **NONNEG),
    _f("ridge", "tangential_dissipation_coefficient", "-", _REQUIRED,
       "tangential dissipation gamma_t (eq. 13)", **NONNEG),
    _f("ridge", "friction_coefficient", "-", _REQUIRED, "ice-ice Coulomb friction mu",
       **NONNEG),
    _f("ridge", "frac", "-", _REQUIRED,
       "time-step fraction: dt = frac * sqrt(m_min / k_max)", low=0.0, high=1.0, low_open=True),
    _f("ridge", "sleep_speed", "m/s", 0.0,
       "sleeping bodies (accuracy knob): a piece slower than this, whose loads could not give "
       "it this speed within 50 DEM steps and that touches only such pieces, is not simulated "
       "until disturbed (dem_core.sleep); 0 = off, every piece simulated at every step",
       low=0.0, high=1.0),
    _f("ridge", "level_ice_thickness", "m", _REQUIRED,
       "thickness h of the surrounding level ice (not given in Tables 8/10)", **POS),
    # [creation]  (§4.1)
    _f("creation", "plane_speed", "m/s", 0.02,
       "speed of each auxiliary plane while compacting the keel (assumed)", **POS),
    _f("creation", "reversal_duration", "s", 2.0,
       "run ends after the planes have been reversing this long (§4.1)", **POS),
    _f("creation", "max_time", "s", 120.0, "hard limit of simulated time", **POS),
    _f("creation", "grid_spacing_factor", "-", 1.0,
       "initial grid spacing in units of d_max (eq. 44)", low=1.0),
    _f("creation", "friction_floor", "-", 0.1,
       "lowest fraction of the rubble friction while the rubble holds the auxiliary planes back "
       "(creation-only easing, assumed; 1 = no easing)", low=0.0, high=1.0, low_open=True),
    # [punch]  (Table 7, §4.2)
    _f("punch", "diameter", "m", _REQUIRED, "cylinder diameter", **POS),
    _f("punch", "height", "m", 1.0, "cylinder height (Table 7 thickness)", **POS),
    _f("punch", "mass", "kg", _REQUIRED, "cylinder mass", **POS),
    _f("punch", "young_modulus", "Pa", 200e9, "punch Young's modulus (steel ASTM-A36)", **POS),
    _f("punch", "friction_coefficient", "-", 0.2,
       "steel-ice friction (assumed = Table 9 hull value)", **NONNEG),
    _f("punch", "speed", "m/s", 0.007, "constant downward speed", **POS),
    _f("punch", "start_height", "m", 0.05,
       "initial height of the punch base above the level-ice top surface (assumed)", **NONNEG),
    _f("punch", "stop_depth_below_keel", "m", 0.20,
       "run ends when the base is this far below the keel bottom", **NONNEG),
    _i("punch", "facet_count", "-", 32, "number of side facets of the cylinder mesh", low=8,
       high=4096),
    _f("punch", "position_x", "m", None, "x of the punch axis (not set: ridge.center_x)",
       optional=True),
    _f("punch", "position_y", "m", None,
       "y of the punch axis (not set: ridge centre line, ridge.length / 2)", optional=True),
    FieldSpec("punch", "open_water_reference", "bool", "-", True,
              "also run the punch in open water and subtract it (eq. 45)"),
    _f("punch", "max_time", "s", None,
       "hard limit of simulated time (not set: travel distance / speed + 10 %)", optional=True,
       **POS),
    # [ship]  (Table 9, SPEC §2 "Ship")
    _i("ship", "subpart_count", "-", 5, "number of convex hull subparts", low=1, high=1000),
    _f("ship", "kg", "m", _REQUIRED, "height of the CG above the keel", **POS),
    _f("ship", "waterline_length", "m", _REQUIRED, "waterline length L_wl", **POS),
    _f("ship", "beam", "m", _REQUIRED, "beam B", **POS),
    _f("ship", "hull_depth", "m", _REQUIRED,
       "hull depth (Table 9 lists it as 'draft'; SPEC §2: it is the depth)", **POS),
    _f("ship", "mass", "kg", _REQUIRED, "ship mass", **POS),
    _f("ship", "surge_added_mass_fraction", "-", 0.05,
       "surge added mass / mass (assumed)", **NONNEG),
    _f("ship", "pitch_gyration_radius", "m", None,
       "pitch radius of gyration (not set: 0.25 * waterline_length)", optional=True, **POS),
    _f("ship", "roll_gyration_radius", "m", None,
       "roll radius of gyration (not set: 0.35 * beam)", optional=True, **POS),
    FieldSpec("ship", "hull", "path", "-", "default",
              '"default" = parametric icebreaking hull, or a folder of convex-subpart OBJ files'),
    _f("ship", "stem_angle_deg", "deg", 30.0,
       "parametric hull: stem angle phi to the waterline (assumed)", low=5.0, high=90.0),
    _f("ship", "entrance_angle_deg", "deg", 30.0,
       "parametric hull: half waterline entrance angle alpha (assumed)", low=5.0, high=90.0),
    _f("ship", "friction_coefficient", "-", _REQUIRED, "hull-ice friction", **NONNEG),
    _f("ship", "young_modulus", "Pa", _REQUIRED, "hull Young's modulus", **POS),
    FieldSpec("ship", "initial_position", "vec3", "m", _REQUIRED, "initial CG position [x, y, z]"),
    FieldSpec("ship", "initial_velocity", "vec3", "m/s", _REQUIRED,
              "initial CG velocity [vx, vy, vz]"),
    FieldSpec("ship", "level_ice_model", "choice", "-", "fitted",
              "level-ice resistance: fitted line R = a v + b (eq. 19), or full Lindqvist",
              choices=("fitted", "lindqvist")),
    _f("ship", "level_ice_slope", "N s/m", 264.32, "fitted level-ice resistance slope a",
       **NONNEG),
    _f("ship", "level_ice_offset", "N", 140.60, "fitted level-ice resistance offset b",
       **NONNEG),
    _f("ship", "level_ice_young_modulus", "Pa", 50e6,
       "Young's modulus of the level-ice plate in the Lindqvist bending term (Table 10's "
       "90.9 kPa is the DEM contact modulus; assumed)", **POS),
    _f("ship", "open_water_form_factor", "-", 0.1,
       "form factor k of R = 1/2 rho S v^2 (1 + k) C_F (assumed)", low=0.0, high=2.0),
    FieldSpec("ship", "open_water_curve", "path", "-", None,
              "CSV of v [m/s], R [N] replacing the ITTC-1957 estimate (not set: ITTC)",
              optional=True),
    _i("ship", "hydrostatic_draft_points", "-", 21, "hydrostatic table: draft samples", low=2,
       high=1000),
    _i("ship", "hydrostatic_pitch_points", "-", 13, "hydrostatic table: pitch samples", low=1,
       high=1000),
    _f("ship", "hydrostatic_pitch_range_deg", "deg", 6.0,
       "hydrostatic table: pitch in [-range, range]", low=0.0, high=45.0),
    _i("ship", "hydrostatic_roll_points", "-", 1, "hydrostatic table: roll samples", low=1,
       high=1000),
    _f("ship", "hydrostatic_roll_range_deg", "deg", 0.0,
       "hydrostatic table: roll in [-range, range]", low=0.0, high=45.0),
    _f("ship", "end_clearance", "m", 0.5,
       "run ends when the ship's minimum x is this far past the ridge (§4.3)", **NONNEG),
    _f("ship", "max_time", "s", 60.0, "hard limit of simulated time", **POS),
    # [ship.propeller]
    _i("ship.propeller", "count", "-", 1, "number of propellers", low=1, high=8),
    _f("ship.propeller", "diameter", "m", _REQUIRED, "propeller diameter D", **POS),
    _f("ship.propeller", "pitch_ratio", "-", _REQUIRED, "pitch ratio P/D (B-series 0.5-1.4)",
       low=0.5, high=1.4),
    _f("ship.propeller", "area_ratio", "-", _REQUIRED,
       "expanded blade area ratio Ae/A0 (B-series 0.3-1.05)", low=0.3, high=1.05),
    _i("ship.propeller", "blade_count", "-", _REQUIRED, "number of blades Z (B-series 2-7)",
       low=2, high=7),
    _f("ship.propeller", "wake_fraction", "-", _REQUIRED, "Taylor wake fraction w", low=0.0,
       high=1.0, high_open=True),
    _f("ship.propeller", "thrust_deduction", "-", _REQUIRED, "thrust deduction t", low=0.0,
       high=1.0, high_open=True),
    _f("ship.propeller", "rate", "1/s", None,
       "fixed rotation rate n; give exactly one of rate / self_propulsion_speed", optional=True,
       **POS),
    _f("ship.propeller", "self_propulsion_speed", "m/s", None,
       "choose n so that T(1-t) = level-ice resistance at this speed", optional=True, **POS),
    FieldSpec("ship.propeller", "curve", "path", "-", None,
              "CSV of J, KT, KQ replacing the B-series polynomials (not set: B-series)",
              optional=True),
    # [output]
    _i("output", "vtk_every", "steps", 0, "write a VTK frame every N steps (0 = none)", low=0,
       high=2**31 - 1),
    _i("output", "csv_every", "steps", 10, "write a CSV row every N steps", low=1,
       high=2**31 - 1),
)

# Physical ranges (issue 19): every number gets an upper bound too (and a lower bound where 0 or a
# tiny positive value is nonsense), wide enough for model basins and full scale alike. They keep
# magnitudes such as gravity = 1e12, friction = 1e12, young_modulus = 1e±300 or center_x = 1e300
# out of the engine, where they gave 0 steps, 1e152 steps or NaN statistics. (low, high) with the
# field's own openness at 0 kept; bounds in the field's unit.
PHYSICAL_RANGES = {
    "scene.gravity": (0.1, 100.0),
    "water.density": (500.0, 2000.0),
    "water.drag_coefficient": (0.0, 10.0),
    "ridge.width_waterline": (1e-3, 1e4),
    "ridge.keel_width": (0.0, 1e4),
    "ridge.keel_height": (1e-3, 100.0),
    "ridge.length": (1e-3, 1e4),
    "ridge.center_x": (-1e5, 1e5),
    "ridge.rubble_thickness": (1e-4, 10.0),
    "ridge.box_length": (1e-4, 100.0),
    "ridge.box_width": (1e-4, 100.0),
    "ridge.ice_density": (100.0, 2000.0),
    "ridge.young_modulus": (10.0, 1e12),
    "ridge.bending_strength": (1.0, 1e10),
    "ridge.cohesion_coefficient": (0.0, 1.0),
    "ridge.viscous_damping_coefficient": (0.0, 10.0),
    "ridge.normal_damping_coefficient": (0.0, 10.0),
    "ridge.tangential_dissipation_coefficient": (0.0, 10.0),
    "ridge.friction_coefficient": (0.0, 10.0),
    "ridge.level_ice_thickness": (1e-4, 20.0),
    "creation.plane_speed": (1e-6, 10.0),
    "creation.reversal_duration": (1e-3, 1e5),
    "creation.max_time": (1e-3, 1e6),
    "creation.grid_spacing_factor": (1.0, 100.0),
    "punch.diameter": (1e-3, 100.0),
    "punch.height": (1e-3, 1000.0),
    "punch.mass": (1e-6, 1e10),
    "punch.young_modulus": (10.0, 1e12),
    "punch.friction_coefficient": (0.0, 10.0),
    "punch.speed": (1e-6, 100.0),
    "punch.start_height": (0.0, 1000.0),
    "punch.stop_depth_below_keel": (0.0, 1000.0),
    "punch.position_x": (-1e5, 1e5),
    "punch.position_y": (-1e5, 1e5),
    "punch.max_time": (1e-3, 1e6),
    "ship.kg": (1e-3, 100.0),
    "ship.waterline_length": (1e-2, 1000.0),
    "ship.beam": (1e-2, 200.0),
    "ship.hull_depth": (1e-2, 100.0),
    "ship.mass": (1e-3, 1e10),
    "ship.surge_added_mass_fraction": (0.0, 10.0),
    "ship.pitch_gyration_radius": (1e-3, 1000.0),
    "ship.roll_gyration_radius": (1e-3, 1000.0),
    "ship.friction_coefficient": (0.0, 10.0),
    "ship.young_modulus": (10.0, 1e12),
    "ship.initial_position": (-1e5, 1e5),
    "ship.initial_velocity": (-100.0, 100.0),
    "ship.level_ice_slope": (0.0, 1e12),
    "ship.level_ice_offset": (0.0, 1e12),
    "ship.level_ice_young_modulus": (1e3, 1e12),
    "ship.end_clearance": (0.0, 1e4),
    "ship.max_time": (1e-3, 1e6),
    "ship.propeller.diameter": (1e-3, 100.0),
    "ship.propeller.rate": (1e-3, 1000.0),
    "ship.propeller.self_propulsion_speed": (1e-3, 100.0),
}


def _with_physical_range(spec: FieldSpec) -> FieldSpec:
    bounds = PHYSICAL_RANGES.get(spec.path)
    if bounds is None:
        return spec
    low, high = bounds
    if spec.low is not None and spec.low > low:   # never looser than the field's own bound
        low = spec.low
    low_open = spec.low_open and low == spec.low
    return dataclasses.replace(spec, low=low, high=high, low_open=low_open, high_open=False)


SCENE_FIELDS = tuple(_with_physical_range(spec) for spec in SCENE_FIELDS)
_unbounded = [spec.path for spec in SCENE_FIELDS
              if spec.kind in ("float", "int", "vec3") and spec.high is None]
assert not _unbounded, f"scene fields without an upper bound: {_unbounded}"

SECTIONS = ("scene", "water", "ridge", "creation", "punch", "ship", "ship.propeller", "output")
_SECTION_KINDS = {"punch": ("punch",), "ship": ("ship",), "ship.propeller": ("ship",)}
_FIELDS_BY_SECTION: dict[str, dict[str, FieldSpec]] = {s: {} for s in SECTIONS}
for _spec in SCENE_FIELDS:
    _FIELDS_BY_SECTION[_spec.section][_spec.name] = _spec


# --------------------------------------------------------------------------------------------
# Parsed scene: frozen dataclasses, one per section (field names = TOML keys).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SceneInfo:
    name: str
    kind: str
    seed: int
    effects: tuple[str, ...]
    description: str | None
    gravity: float

    def has(self, effect: str) -> bool:
        """True when ``effect`` is listed (unknown names raise, to catch typos in code)."""
        if effect not in EFFECTS:
            raise ValueError(f"effect must be one of {', '.join(EFFECTS)}; got {effect!r}")
        return effect in self.effects


@dataclass(frozen=True)
class WaterParams:
    density: float
    drag_coefficient: float


@dataclass(frozen=True)
class RidgeParams:
    width_waterline: float
    keel_width: float
    keel_height: float
    length: float
    center_x: float
    void_fraction: float
    rubble_thickness: float
    rubble_shape: str
    box_length: float | None
    box_width: float | None
    box_length_variation: float
    box_width_variation: float
    box_thickness_variation: float
    ice_density: float
    young_modulus: float
    bending_strength: float
    poisson_ratio: float
    cohesion_coefficient: float
    viscous_damping_coefficient: float
    normal_damping_coefficient: float
    tangential_dissipation_coefficient: float
    friction_coefficient: float
    frac: float
    level_ice_thickness: float
    sleep_speed: float = 0.0

    @property
    def profile_area(self) -> float:
        """Full trapezoid cross-section from the waterline (z = 0) to the keel bottom, m²."""
        return 0.5 * (self.width_waterline + self.keel_width) * self.keel_height

    @property
    def keel_volume(self) -> float:
        """Full trapezoid from the waterline down, including voids, m³ (the rubble fills only
        the part below the level-ice underside: :meth:`rubble_profile_volume`)."""
        return self.profile_area * self.length

    def rubble_profile_area(self, water_density: float) -> float:
        """Cross-section of the trapezoid between the level-ice underside and the keel bottom
        z = -keel_height, m²: the part the rubble can fill (it cannot rise above the ice)."""
        z_top = self.level_ice_underside(water_density)
        height = self.keel_height + z_top
        if height <= 0.0:
            raise ValueError(f"ridge.keel_height: {self.keel_height:g} m must exceed the "
                             f"level-ice draft {-z_top:g} m")
        return (self.half_width_at(z_top) + 0.5 * self.keel_width) * height

    def rubble_profile_volume(self, water_density: float) -> float:
        """:meth:`rubble_profile_area` x length, m³ (voids included)."""
        return self.rubble_profile_area(water_density) * self.length

    def solid_volume(self, water_density: float) -> float:
        """Ice volume in the keel, (1 - void_fraction) x rubble profile volume, m³."""
        return (1.0 - self.void_fraction) * self.rubble_profile_volume(water_density)

    def half_width_at(self, z: float) -> float:
        """Half width of the keel profile at height z (z in [-keel_height, 0]), m."""
        s = min(max(-z / self.keel_height, 0.0), 1.0)
        return 0.5 * (self.width_waterline + s * (self.keel_width - self.width_waterline))

    def level_ice_underside(self, water_density: float) -> float:
        """z of the freely floating level ice's underside, m."""
        return -self.ice_density / water_density * self.level_ice_thickness


@dataclass(frozen=True)
class CreationParams:
    plane_speed: float
    reversal_duration: float
    max_time: float
    grid_spacing_factor: float
    friction_floor: float


@dataclass(frozen=True)
class PunchParams:
    diameter: float
    height: float
    mass: float
    young_modulus: float
    friction_coefficient: float
    speed: float
    start_height: float
    stop_depth_below_keel: float
    facet_count: int
    position_x: float | None
    position_y: float | None
    open_water_reference: bool
    max_time: float | None


@dataclass(frozen=True)
class PropellerParams:
    count: int
    diameter: float
    pitch_ratio: float
    area_ratio: float
    blade_count: int
    wake_fraction: float
    thrust_deduction: float
    rate: float | None
    self_propulsion_speed: float | None
    curve: Path | None


@dataclass(frozen=True)
class ShipParams:
    subpart_count: int
    kg: float
    waterline_length: float
    beam: float
    hull_depth: float
    mass: float
    surge_added_mass_fraction: float
    pitch_gyration_radius: float | None
    roll_gyration_radius: float | None
    hull: str | Path
    stem_angle_deg: float
    entrance_angle_deg: float
    friction_coefficient: float
    young_modulus: float
    initial_position: tuple[float, float, float]
    initial_velocity: tuple[float, float, float]
    level_ice_model: str
    level_ice_slope: float
    level_ice_offset: float
    level_ice_young_modulus: float
    open_water_form_factor: float
    open_water_curve: Path | None
    hydrostatic_draft_points: int
    hydrostatic_pitch_points: int
    hydrostatic_pitch_range_deg: float
    hydrostatic_roll_points: int
    hydrostatic_roll_range_deg: float
    end_clearance: float
    max_time: float
    propeller: PropellerParams


@dataclass(frozen=True)
class OutputParams:
    vtk_every: int
    csv_every: int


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
        """Mean rubble-piece volume in m³.

        box: exact, L * W * T (the ± variations are symmetric and independent).
        polygon, method "sample": mean volume of 2000 pieces from ``dem_core.generate_rubble``
        (fixed seed, so the count is reproducible); method "analytic": E[width] * E[length] *
        thickness * 0.65 (beta means; 0.65 = measured area / AABB area, §3.4.2); "auto" samples
        when dem_core.rubble is importable, else analytic.
        """
        r = self.ridge
        if r.rubble_shape == "box":
            return r.box_length * r.box_width * r.rubble_thickness
        if method not in ("auto", "sample", "analytic"):
            raise ValueError(f"method must be 'auto', 'sample' or 'analytic'; got {method!r}")
        if method in ("auto", "sample"):
            volume = _sampled_polygon_volume(r.rubble_thickness)
            if volume is not None:
                return volume
            if method == "sample":
                raise ValueError("method='sample' needs dem_core.generate_rubble (dem_core.rubble)")
        mean_width = RUBBLE_WIDTH_BETA[0] / sum(RUBBLE_WIDTH_BETA)
        mean_length = RUBBLE_LENGTH_BETA[0] / sum(RUBBLE_LENGTH_BETA)
        return POLYGON_AREA_FILL_MEASURED * mean_width * mean_length * r.rubble_thickness

    def particle_count(self, method: str = "auto") -> int:
        """Number of rubble pieces filling the keel: round((1 - void) x V / mean volume), V the
        trapezoid between the level-ice underside and z = -keel_height (the rubble cannot rise
        above the ice; the same profile the creation's porosity is measured on)."""
        solid = self.ridge.solid_volume(self.water.density)
        return max(1, int(round(solid / self.mean_piece_volume(method))))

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


_SAMPLE_CACHE: dict[float, float] = {}


def _sampled_polygon_volume(thickness: float) -> float | None:
    if thickness in _SAMPLE_CACHE:
        return _SAMPLE_CACHE[thickness]
    try:
        from dem_core.rubble import generate_rubble
    except ImportError:
        return None
    pieces = generate_rubble(2000, thickness, shape="polygon", seed=20260101)
    import numpy as np
    volume = float(np.mean(np.asarray(pieces.volume, dtype=float)))
    _SAMPLE_CACHE[thickness] = volume
    return volume


# --------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------
def _type_name(value) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


def _fail(spec: FieldSpec, problem: str) -> SceneError:
    unit = "" if spec.unit == "-" else f" {spec.unit}"
    what = {"float": "a number", "int": "an integer", "vec3": "an array of 3 numbers",
            "bool": "a boolean", "str": "a string", "choice": "a string", "path": "a string",
            "effects": "an array of strings"}[spec.kind]
    return SceneError(f"{spec.path}: {problem}; expected {what} in {spec.range_text()}"
                      f"{unit} ({spec.description})")


def _check_number(spec: FieldSpec, value, shown=None) -> float:
    shown = spec.path if shown is None else shown
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(spec, f"got {_type_name(value)} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise _fail(spec, f"got non-finite value {value}")
    lo, hi = spec.low, spec.high
    if (lo is not None and (value < lo or (spec.low_open and value == lo))) or \
       (hi is not None and (value > hi or (spec.high_open and value == hi))):
        raise _fail(spec, f"{_fmt(value)} is out of range")
    return value


def _convert(spec: FieldSpec, value, base_dir: Path | None):
    kind = spec.kind
    if kind == "float":
        return _check_number(spec, value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        _check_number(spec, value)
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str) or not value.strip():
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        return value
    if kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        return value
    if kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        return tuple(_check_number(spec, v) for v in value)
    if kind == "effects":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        for v in value:
            if v not in EFFECTS:
                raise _fail(spec, f"unknown effect {v!r}")
        if len(set(value)) != len(value):
            dup = sorted({v for v in value if value.count(v) > 1})
            raise _fail(spec, f"effect listed twice: {', '.join(dup)}")
        return tuple(value)
    if kind == "path":
        if not isinstance(value, str) or not value.strip():
            raise _fail(spec, f"got {_type_name(value)} {value!r}")
        if value == "default" and spec.default == "default":
            return value
        path = Path(value).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.exists():
            raise _fail(spec, f"{value!r} does not exist (looked for {path})")
        return path.resolve()
    raise AssertionError(kind)  # pragma: no cover


def _section_values(section: str, table: dict, base_dir: Path | None) -> dict:
    specs = _FIELDS_BY_SECTION[section]
    for key in table:
        if key not in specs:
            known = ", ".join(specs)
            raise SceneError(f"{section}.{key}: unknown key; [{section}] accepts: {known}")
    values = {}
    for name, spec in specs.items():
        if name in table:
            values[name] = _convert(spec, table[name], base_dir)
        elif spec.required:
            raise _fail(spec, "missing")
        else:
            values[name] = spec.default
    return values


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
        if isinstance(ship.hull, Path) and not ship.hull.is_dir():
            raise _fail(_spec("ship.hull"), f"{str(ship.hull)!r} is not a folder")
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


def load_scene(path) -> Scene:
    """Read and validate a scene TOML file. Raises SceneError (a ValueError) with one message."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file {str(path)!r}: no such file")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file {str(path)!r}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"scene file {str(path)!r}: not UTF-8 text: {exc}") from None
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


if __name__ == "__main__":  # pragma: no cover
    print(fields_markdown())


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
