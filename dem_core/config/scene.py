"""Scene files: TOML input for the ridge-creation, punch-test and ship scenes (source study ch. 4).

A scene file has the sections ``[scene]``, ``[water]``, ``[ridge]``, ``[creation]``, ``[punch]``
(punch scenes only), ``[ship]`` and ``[ship.propeller]`` (ship scenes only) and ``[output]``.
Every accepted key is declared once, as a field of its section's dataclass (name, type, SI unit,
allowed range with its physical range, default, description; the vocabulary:
:mod:`dem_core.config.scene_fields`): the engine's sections below, the ship's in :mod:`models.ship_scene`,
which registers them here on import (:func:`register_scene_part`: the engine knows the scene
kinds, not what a ship is; a ship scene loaded without them is refused, naming the module).
:data:`SCENE_FIELDS` collects those declarations; they drive both validation in
:func:`load_scene` (the one loader of scene files) and the reference text of
:func:`fields_markdown` (``python -m models.ship_scene`` prints it, ship sections included). A
new key is one line in its section. Keel geometry and the piece
counts: :mod:`dem_core.rubble.keel` (offered here as methods).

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

from dem_core.rubble import keel
from dem_core.engine.effects import EFFECTS as _EFFECT_REGISTRY
from dem_core.rubble.keel import (POLYGON_AREA_FILL_MEASURED, RUBBLE_EDGES_BETA,  # noqa: F401 (re-exported)
                   RUBBLE_LENGTH_BETA, RUBBLE_WIDTH_BETA)
from dem_core.config.scene_fields import (NONNEG, POS, REQUIRED, FieldSpec, SceneError, choice, effect_list,
                                          flag, integer, real, section, string)
from dem_core.config.scene_fields import fail as _fail
from dem_core.config.scene_fields import fmt as _fmt
from dem_core.config.scene_fields import section_values as _values
from dem_core.config.scene_fields import type_name as _type_name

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
    "PunchParams",
    "RidgeParams",
    "Scene",
    "SceneError",
    "SceneInfo",
    "ScenePart",
    "WaterParams",
    "fields_markdown",
    "load_scene",
    "parse_scene",
    "register_scene_part",
]


# --------------------------------------------------------------------------------------------
# Effects vocabulary (SPEC §2 "Effects"): a scene computes only the effects it lists.
# --------------------------------------------------------------------------------------------
#: name -> (description, scene kinds that may list it): a view of the one registry,
#: :data:`dem_core.engine.effects.EFFECTS` (which also says what each effect builds and runs).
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
            from dem_core.config.scene_fields import fail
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
    "frac", "sleep_speed", "contact_reuse", "level_ice_thickness", "freeze_bond_strength")


@section("ridge", listed=_RIDGE_LISTED)
class RidgeParams:
    """Tables 8 and 10. Keel geometry: :mod:`dem_core.rubble.keel`."""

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
        "until disturbed (dem_core.engine.sleep); 0 = off, every piece simulated at every step",
        low=0.0, high=1.0)
    contact_reuse: float = real("-", 0.0,
        "contact reuse (accuracy knob): a touching pair whose contact point moved less than "
        "this fraction of its overlap depth since its last exact intersection takes its overlap "
        "to first order from that one (dem_core.engine.forces.pair_contact_reuse_kernel); 0 = off, "
        "every touching pair intersected exactly at every step",
        low=0.0, high=1.0, added_later=True)
    freeze_bond_strength: float = real("Pa", 0.0,
        "freeze bond strength sigma_b (effect freeze_bonds, dem_core.engine.bonds): the "
        "creation freezes a bond at every contact of the pack before its walls go, and a bond "
        "breaks when its spring force exceeds sigma_b times its area (not given in Tables 8/10; "
        "assumed)", **NONNEG, physical=(0.0, 1e7), added_later=True)

    @property
    def profile_area(self) -> float:
        """:func:`dem_core.rubble.keel.profile_area` (m²)."""
        return keel.profile_area(self)

    @property
    def keel_volume(self) -> float:
        """:func:`dem_core.rubble.keel.keel_volume` (m³)."""
        return keel.keel_volume(self)

    def rubble_profile_area(self, water_density: float) -> float:
        """:func:`dem_core.rubble.keel.rubble_profile_area` (m²)."""
        return keel.rubble_profile_area(self, water_density)

    def rubble_profile_volume(self, water_density: float) -> float:
        """:func:`dem_core.rubble.keel.rubble_profile_volume` (m³)."""
        return keel.rubble_profile_volume(self, water_density)

    def solid_volume(self, water_density: float) -> float:
        """:func:`dem_core.rubble.keel.solid_volume`: ice volume in the keel, m³."""
        return keel.solid_volume(self, water_density)

    def half_width_at(self, z: float) -> float:
        """:func:`dem_core.rubble.keel.half_width_at` (m)."""
        return keel.half_width_at(self, z)

    def level_ice_underside(self, water_density: float) -> float:
        """:func:`dem_core.rubble.keel.level_ice_underside`: z of the level ice's underside, m."""
        return keel.level_ice_underside(self, water_density)


@section("creation")
class CreationParams:
    """§4.1."""

    method: str = choice("mould",
        "how the keel is formed (dem_core.ridge.creation): mould = pieces spread over the "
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


@section("output")
class OutputParams:
    vtk_every: int = integer("steps", 0, "write a VTK frame every N steps (0 = none)", low=0,
        high=2**31 - 1)
    csv_every: int = integer("steps", 10, "write a CSV row every N steps", low=1, high=2**31 - 1)


# --------------------------------------------------------------------------------------------
# Scene parts declared above the engine (issue 30): the engine knows the scene kinds, not what
# a structure other than the punch is made of. The layer that models a kind's structure
# declares its sections with the same vocabulary (dem_core.config.scene_fields) and registers them
# here on import (the ship: models.ship_scene, [ship] and [ship.propeller]); this loader stays
# the one loader of scene files. A scene of a kind whose part is not registered is refused.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenePart:
    """The part of a scene of one kind declared above the engine.

    ``kind``: the scene kind that has it (and requires it); the part is the :class:`Scene`
    field of that name. ``sections``: its section classes (:func:`dem_core.config.scene_fields.section`)
    in reference order, every one required; a dotted one (``ship.propeller``) is written as a
    table nested in its parent. ``build(tables, info, base_dir)``: the part from its sections'
    TOML tables (by section name) and the checked ``[scene]`` values, SceneError for a bad one.
    The part may have a method ``ridge_path()``, returning ``(y, half_width, what, words)``:
    where the structure crosses the ridge (:func:`dem_core.io.ridgefile.check_ridge_for_scene`)."""

    kind: str
    sections: tuple
    build: object


_CORE_HEAD = (SceneInfo, WaterParams, RidgeParams, CreationParams, PunchParams)
_CORE_TAIL = (OutputParams,)
#: the kinds whose structure the engine declares itself (punch: [punch]; ridge: none)
_CORE_KINDS = ("ridge", "punch")
#: kind -> its registered ScenePart
_PARTS: dict[str, ScenePart] = {}


def _collect() -> None:
    """(Re)build the views of the declarations below, registered parts included."""
    global SECTION_CLASSES, SECTIONS, SCENE_FIELDS, PHYSICAL_RANGES, _SECTION_KINDS
    global _FIELDS_BY_SECTION
    parts = tuple(cls for part in _PARTS.values() for cls in part.sections)
    SECTION_CLASSES = _CORE_HEAD + parts + _CORE_TAIL
    SECTIONS = tuple(cls.SECTION for cls in SECTION_CLASSES)
    SCENE_FIELDS = tuple(spec for cls in SECTION_CLASSES for spec in cls.FIELDS)
    PHYSICAL_RANGES = {spec.path: spec.physical for spec in SCENE_FIELDS
                       if spec.physical is not None}
    unbounded = [spec.path for spec in SCENE_FIELDS
                 if spec.kind in ("float", "int", "vec3") and spec.high is None]
    assert not unbounded, f"scene fields without an upper bound: {unbounded}"
    _SECTION_KINDS = {"punch": ("punch",)}
    _SECTION_KINDS.update({cls.SECTION: (part.kind,) for part in _PARTS.values()
                           for cls in part.sections})
    _FIELDS_BY_SECTION = {cls.SECTION: {spec.name: spec for spec in cls.FIELDS}
                          for cls in SECTION_CLASSES}


def register_scene_part(part: ScenePart) -> None:
    """Declare the sections of ``part.kind``'s scenes (again: replaced). Called on import by
    the layer that models that structure (the ship: :mod:`models.ship_scene`). Names read as
    ``dem_core.config.scene.SCENE_FIELDS`` (etc.) include the part from then on."""
    if part.kind in _CORE_KINDS or part.kind not in SCENE_KINDS:
        raise ValueError(f"register_scene_part: {part.kind!r} is not a scene kind declared "
                         f"above the engine (those: "
                         f"{', '.join(k for k in SCENE_KINDS if k not in _CORE_KINDS)})")
    core = {cls.SECTION for cls in _CORE_HEAD + _CORE_TAIL}
    clash = [cls.SECTION for cls in part.sections if cls.SECTION in core]
    if clash:
        raise ValueError(f"register_scene_part: sections {clash} are the engine's")
    _PARTS[part.kind] = part
    _collect()


def _unregistered(kind: str) -> SceneError:
    return SceneError(f"scene.kind = {kind!r}: its sections are not declared here; the layer "
                      f"that models the structure declares them and registers them on import "
                      f"(dem_core.config.scene.register_scene_part; for ships: import models.ship_scene "
                      f"before loading the scene)")


#: every section's declarations, in reference order (SECTION_CLASSES, SECTIONS), the accepted
#: keys (SCENE_FIELDS: FieldSpec: name, type, SI unit, allowed range, default, description;
#: order = order in the generated reference), path -> declared physical range
#: (PHYSICAL_RANGES): views of the declarations, registered parts included
SECTION_CLASSES: tuple = ()
SECTIONS: tuple = ()
SCENE_FIELDS: tuple[FieldSpec, ...] = ()
PHYSICAL_RANGES: dict = {}
_SECTION_KINDS: dict = {}
_FIELDS_BY_SECTION: dict[str, dict[str, FieldSpec]] = {}
_collect()


@dataclass(frozen=True)
class Scene:
    """A validated scene. ``punch`` is set for punch scenes only, ``ship`` for ship scenes only
    (the part a layer above the engine declares: :class:`ScenePart`, :mod:`models.ship_scene`)."""

    scene: SceneInfo
    water: WaterParams
    ridge: RidgeParams
    creation: CreationParams
    output: OutputParams
    punch: PunchParams | None = None
    ship: object | None = None
    # the file the scene was read from: not part of its content (equality, fingerprints)
    source: Path | None = dataclasses.field(default=None, compare=False)

    @property
    def name(self) -> str:
        return self.scene.name

    @property
    def part(self):
        """The scene's part declared above the engine (:class:`ScenePart`: ``self.ship`` of a
        ship scene), None for a kind the engine declares itself (ridge, punch)."""
        return getattr(self, self.kind) if self.kind in _PARTS else None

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
        """Mean rubble-piece volume in m³ (:func:`dem_core.rubble.keel.mean_piece_volume`)."""
        return keel.mean_piece_volume(self, method)

    def particle_count(self, method: str = "auto") -> int:
        """Number of rubble pieces filling the keel (:func:`dem_core.rubble.keel.particle_count`)."""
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
# Parsing and validation (the values: dem_core.config.scene_fields; here what spans fields)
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
    for section in SECTIONS:     # a nested section ([ship.propeller]) as its own table
        parent, _, child = section.rpartition(".")
        parent_table = tables.get(parent)
        if parent and isinstance(parent_table, dict) and child in parent_table:
            parent_table = dict(parent_table)
            tables[section] = parent_table.pop(child)
            tables[parent] = parent_table
    for section, table in tables.items():
        if section not in SECTIONS:
            if section in SCENE_KINDS and section not in _CORE_KINDS:
                raise _unregistered(section)
            raise SceneError(f"[{section}]: unknown section; a scene has the sections "
                             + ", ".join(f"[{s}]" for s in SECTIONS))
        if not isinstance(table, dict):
            raise SceneError(f"[{section}]: must be a table, got {_type_name(table)}")
    if "scene" not in tables:
        raise SceneError("[scene]: missing section (needs at least name, kind and effects)")
    info = _section_values("scene", tables["scene"], base_dir)
    kind = info["kind"]
    if kind not in _CORE_KINDS and kind not in _PARTS:
        raise _unregistered(kind)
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
    part = _PARTS.get(kind)
    for cls in part.sections if part else ():
        if cls.SECTION not in tables:
            raise SceneError(f"[{cls.SECTION}]: missing section (required for scene.kind = "
                             f"{kind!r})")

    water = WaterParams(**_section_values("water", tables.get("water", {}), base_dir))
    ridge = RidgeParams(**_section_values("ridge", tables["ridge"], base_dir))
    _check_ridge(ridge, water)
    if "freeze_bonds" in info["effects"] and not ridge.freeze_bond_strength > 0.0:
        raise _fail(_spec("ridge.freeze_bond_strength"), "must be > 0 Pa when scene.effects "
                    "lists 'freeze_bonds' (a bond of strength 0 breaks at once)")
    creation = CreationParams(**_section_values("creation", tables.get("creation", {}), base_dir))
    output = OutputParams(**_section_values("output", tables.get("output", {}), base_dir))
    punch = None
    if kind == "punch":
        punch = PunchParams(**_section_values("punch", tables["punch"], base_dir))
        _check_punch(punch, ridge)
    parts = {}
    if part is not None:
        parts[kind] = part.build({cls.SECTION: tables[cls.SECTION] for cls in part.sections},
                                 info, base_dir)
    return Scene(scene=SceneInfo(**info), water=water, ridge=ridge, creation=creation,
                 output=output, punch=punch, source=source, **parts)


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


def read_scene_data(path) -> dict:
    """The TOML tables of a scene file, not yet validated; SceneError (one line naming the
    file) for a missing file, invalid TOML, text that is not UTF-8 and arrays or tables nested
    more than :data:`dem_core.engine.errors.MAX_NESTING` deep (the parser's RecursionError before)."""
    from dem_core.engine.errors import nesting_error, not_a_file, too_deep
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
    lines = ["Scene file reference (generated from `dem_core.config.scene.SCENE_FIELDS`).", "",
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
    from dem_core.config.scene_fields import _check_number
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
    # the engine's sections only: `python -m models.ship_scene` prints them with the ship's
    print(fields_markdown())
