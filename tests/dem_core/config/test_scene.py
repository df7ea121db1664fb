"""Scene files: the shipped scenes load with the source-study table values, bad input is refused
with one message naming the field, and the particle count follows the trapezoid keel."""
from __future__ import annotations

import dataclasses
import math
import re
import sys

import numpy as np
import pytest
import trimesh
from scipy import stats

from dem_core.config.scene import (EFFECTS, SCENE_FIELDS, SceneError, fields_markdown, load_scene,
                                   parse_scene)
from ridge_scenes import SCENE_DIR, scene_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHIPPED = sorted(p.name for p in SCENE_DIR.glob("*.toml"))

TABLE_8 = dict(width_waterline=1.50, keel_width=0.313, keel_height=0.375, length=2.00,
               void_fraction=0.55, rubble_thickness=0.02, ice_density=900.0,
               young_modulus=90900.0, bending_strength=50000.0, poisson_ratio=0.30,
               cohesion_coefficient=0.0001, viscous_damping_coefficient=2.0,
               normal_damping_coefficient=0.2, tangential_dissipation_coefficient=0.2,
               friction_coefficient=1.0, frac=0.1)
TABLE_10 = dict(TABLE_8, width_waterline=1.364, keel_width=0.0, keel_height=0.314,
                length=3.137, rubble_thickness=0.0415)


def test_expected_scenes_are_shipped():
    for name in ("punch_180.toml", "punch_250.toml", "punch_180_t50.toml", "ship_ridge.toml",
                 "punch_small.toml", "ship_small.toml"):
        assert name in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scene_loads(name):
    scene = load_scene(scene_path(name))
    assert scene.name == name.removesuffix(".toml")
    assert scene.effects and set(scene.effects) <= set(EFFECTS)
    assert (scene.punch is not None) == (scene.kind == "punch")
    assert (scene.ship is not None) == (scene.kind == "ship")
    assert scene.particle_count() >= 1


@pytest.mark.parametrize("name", ["punch_180.toml", "punch_250.toml"])
def test_punch_scenes_carry_tables_7_and_8(name):
    scene = load_scene(scene_path(name))
    for key, value in TABLE_8.items():
        assert getattr(scene.ridge, key) == value, key
    diameter, mass = {"punch_180.toml": (0.18, 88.5), "punch_250.toml": (0.25, 122.0)}[name]
    assert scene.punch.diameter == diameter and scene.punch.mass == mass
    assert scene.punch.height == 1.0 and scene.punch.young_modulus == 200e9
    assert scene.punch.speed == 0.007 and scene.punch.stop_depth_below_keel == 0.20
    assert scene.water.density == 1000.0
    assert scene.creation.reversal_duration == 2.0
    # Table 8 ridges build without the friction easing (dem_core.ridge.creation docstring, step
    # 5); the two punches share one ridge, so their creation must be the same
    assert scene.creation.friction_floor == 1.0
    assert scene.creation == load_scene(scene_path("punch_180.toml")).creation


def test_thickness_variant_differs_from_table_8_only_in_thickness():
    base = load_scene(scene_path("punch_180.toml"))
    thick = load_scene(scene_path("punch_180_t50.toml"))
    assert thick.ridge.rubble_thickness == 0.05
    assert dataclasses.replace(thick.ridge, rubble_thickness=0.02) == base.ridge
    assert thick.punch == base.punch
    assert thick.creation == base.creation


def test_ship_scene_carries_tables_9_and_10():
    scene = load_scene(scene_path("ship_ridge.toml"))
    for key, value in TABLE_10.items():
        assert getattr(scene.ridge, key) == value, key
    ship = scene.ship
    assert (ship.subpart_count, ship.kg, ship.waterline_length, ship.beam, ship.hull_depth,
            ship.mass) == (5, 0.461, 5.754, 1.045, 0.909, 1433.13)
    assert (ship.level_ice_slope, ship.level_ice_offset) == (264.32, 140.60)
    assert ship.friction_coefficient == 0.2 and ship.young_modulus == 200e9
    assert ship.initial_position == (-3.013, 1.569, -0.120)
    assert ship.initial_velocity == (0.37, 0.0, 0.0)
    assert ship.propeller.self_propulsion_speed == 0.37 and ship.propeller.rate is None
    # Table 9's initial CG y is the centre line of the Table 10 ridge (y in [0, length]).
    assert ship.initial_position[1] == pytest.approx(scene.ridge.length / 2, abs=1e-3)
    assert {"propeller", "hydrostatics", "ridge_contact", "level_ice"} <= set(scene.effects)


@pytest.mark.parametrize("name,table", [("punch_180.toml", 8), ("punch_250.toml", 8),
                                        ("ship_ridge.toml", 10)])
def test_table_values_carry_a_table_comment(name, table):
    values = TABLE_8 if table == 8 else TABLE_10
    lines = scene_path(name).read_text().splitlines()
    for key in values:
        line = next(ln for ln in lines if re.match(rf"{key}\s*=", ln))
        assert f"# Table {table}" in line, line


def test_keel_volume_matches_trimesh_prism():
    scene = load_scene(scene_path("punch_180.toml"))
    r = scene.ridge
    profile = [(-r.width_waterline / 2, 0.0), (r.width_waterline / 2, 0.0),
               (r.keel_width / 2, -r.keel_height), (-r.keel_width / 2, -r.keel_height)]
    corners = [(x, y, z) for x, z in profile for y in (0.0, r.length)]
    prism = trimesh.convex.convex_hull(np.array(corners))
    assert r.keel_volume == pytest.approx(prism.volume, rel=1e-12)
    assert r.half_width_at(-r.keel_height) == pytest.approx(r.keel_width / 2)
    assert r.half_width_at(0.0) == pytest.approx(r.width_waterline / 2)
    z_top = -r.ice_density / scene.water.density * r.level_ice_thickness
    # the part the rubble fills: the prism's half-spaces and z <= z_top (scipy)
    from scipy.spatial import ConvexHull, HalfspaceIntersection
    halfspaces = np.vstack([ConvexHull(np.array(corners)).equations, [0.0, 0.0, 1.0, -z_top]])
    inside = np.array([0.0, 0.5 * r.length, 0.5 * (z_top - r.keel_height)])
    below = ConvexHull(HalfspaceIntersection(halfspaces, inside).intersections).volume
    assert r.rubble_profile_volume(scene.water.density) == pytest.approx(below, rel=1e-9)
    assert r.solid_volume(scene.water.density) == pytest.approx(0.45 * below, rel=1e-9)


def test_table_8_particle_count_from_beta_means():
    """(1 - void) V_keel / (0.65 E[w] E[l] t) with the scipy beta means: ~3.7 thousand pieces."""
    scene = load_scene(scene_path("punch_180.toml"))
    # trapezoid below the level-ice underside z = -0.9 x 0.02 m: width 1.50 - 2 x 0.018 x
    # (1.50 - 0.313) / (2 x 0.375) there
    z_top = 0.9 * 0.02
    keel = 0.5 * (1.50 - z_top * (1.50 - 0.313) / 0.375 + 0.313) * (0.375 - z_top) * 2.00
    mean_w = stats.beta(6.22, 72.09).mean()
    mean_l = stats.beta(6.47, 73.89).mean()
    expected = round(0.45 * keel / (0.65 * mean_w * mean_l * 0.02))
    assert scene.particle_count("analytic") == expected
    assert 3000 < expected < 4500


def test_sampled_particle_count_is_bounded_by_construction():
    """§3.4.2: a polygon covers 50-100 % of its AABB, so the sampled count lies between the
    counts for full boxes and for half boxes."""
    scene = load_scene(scene_path("punch_180.toml"))
    box = stats.beta(6.22, 72.09).mean() * stats.beta(6.47, 73.89).mean() * 0.02
    count = scene.particle_count("sample")
    solid = scene.ridge.solid_volume(scene.water.density)
    assert solid / box < count < solid / (0.5 * box)


def test_box_particle_count_is_exact():
    data = _base()
    data["ridge"].update(rubble_shape="box", box_length=0.1, box_width=0.05)
    scene = parse_scene(data)
    # punch_small: level-ice underside at z = -0.9 x 0.02 = -0.018 m, where the trapezoid is
    # 0.8 - 0.018 x (0.8 - 0.3) / 0.25 = 0.764 m wide
    expected = round((1 - 0.55) * 0.5 * (0.764 + 0.3) * (0.25 - 0.018) * 0.3
                     / (0.1 * 0.05 * 0.02))
    assert scene.particle_count() == expected


def test_small_scenes_have_a_few_hundred_pieces():
    for name in ("punch_small.toml", "ship_small.toml"):
        assert 100 <= load_scene(scene_path(name)).particle_count() <= 600


def test_to_dict_is_json_and_rubble_kwargs_generate(tmp_path):
    import json
    from dem_core import generate_rubble
    data = _base()
    data["ridge"].update(rubble_shape="box", box_length=0.1, box_width=0.05)
    scene = parse_scene(data)
    assert json.loads(json.dumps(scene.to_dict()))["ridge"]["box_width"] == 0.05
    pieces = generate_rubble(3, **scene.rubble_kwargs())
    assert np.all(np.abs(pieces.aabb[:, 0] / 0.05 - 1) <= 0.1 + 1e-12)


def test_scene_is_frozen():
    scene = load_scene(scene_path("punch_small.toml"))
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.ridge.length = 3.0


def test_reference_lists_every_field():
    text = fields_markdown()
    for spec in SCENE_FIELDS:
        assert f"`{spec.name}`" in text
    for effect in EFFECTS:
        assert f"`{effect}`" in text


# ---------------------------------------------------------------- bad input
def _base(name="punch_small.toml"):
    with open(scene_path(name), "rb") as fh:
        return tomllib.load(fh)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else repr(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _dump(data, prefix=""):
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for key, value in tables:
        lines.append(f"\n[{prefix}{key}]")
        lines.append(_dump(value, prefix=f"{prefix}{key}."))
    return "\n".join(lines)


def _load_modified(tmp_path, data):
    path = tmp_path / "scene.toml"
    path.write_text(_dump(data))
    return load_scene(path)


def test_dump_helper_round_trips(tmp_path):
    data = _base("ship_small.toml")
    assert _load_modified(tmp_path, data) == parse_scene(data, source=tmp_path / "scene.toml")


BAD = [
    # (scene, mutation, field path, text expected in the message)
    ("punch_small.toml", lambda d: d["ridge"].update(colour="blue"), "ridge.colour",
     "unknown key"),
    ("punch_small.toml", lambda d: d.update(extra={"a": 1}), "[extra]", "unknown section"),
    ("punch_small.toml", lambda d: d["ridge"].update(length="2 m"), "ridge.length", "string"),
    ("punch_small.toml", lambda d: d["ridge"].update(length=-0.3), "ridge.length",
     "[0.001, 10000] m"),
    ("punch_small.toml", lambda d: d["ridge"].update(keel_height=0.0), "ridge.keel_height",
     "out of range"),
    ("punch_small.toml", lambda d: d["ridge"].update(void_fraction=math.nan),
     "ridge.void_fraction", "non-finite"),
    ("punch_small.toml", lambda d: d["ridge"].update(void_fraction=1.0), "ridge.void_fraction",
     "[0, 1)"),
    ("punch_small.toml", lambda d: d["ridge"].update(young_modulus=math.inf),
     "ridge.young_modulus", "Pa"),
    ("punch_small.toml", lambda d: d["scene"]["effects"].append("magic"), "scene.effects",
     "unknown effect 'magic'"),
    ("punch_small.toml", lambda d: d["scene"]["effects"].append("gravity"), "scene.effects",
     "twice"),
    ("punch_small.toml", lambda d: d["scene"]["effects"].append("propeller"), "scene.effects",
     "does not apply"),
    ("punch_small.toml", lambda d: d["scene"].update(seed=True), "scene.seed", "boolean"),
    ("punch_small.toml", lambda d: d["scene"].update(seed=1.5), "scene.seed", "integer"),
    ("punch_small.toml", lambda d: d["scene"].update(kind="drill"), "scene.kind", "'ridge'"),
    ("punch_small.toml", lambda d: d["ridge"].pop("void_fraction"), "ridge.void_fraction",
     "missing"),
    ("punch_small.toml", lambda d: d.pop("punch"), "[punch]", "missing section"),
    ("punch_small.toml", lambda d: d["ridge"].update(keel_width=0.9), "ridge.keel_width",
     "exceeds"),
    ("punch_small.toml", lambda d: d["ridge"].update(rubble_shape="box"), "ridge.box_length",
     "missing"),
    ("punch_small.toml", lambda d: d["ridge"].update(ice_density=1000.0), "ridge.ice_density",
     "float"),
    ("punch_small.toml", lambda d: d["punch"].update(diameter=0.5), "punch.diameter",
     "does not fit"),
    ("punch_small.toml", lambda d: d["punch"].update(height=0.3), "punch.height",
     "fully submerged"),
    ("punch_small.toml", lambda d: d["punch"].update(facet_count=3), "punch.facet_count",
     "[8, 4096]"),
    ("punch_small.toml", lambda d: d.update(ship={"mass": 1.0}), "[ship]", "not used"),
    ("punch_small.toml", lambda d: d["creation"].update(friction_floor=0.0),
     "creation.friction_floor", "(0, 1]"),
    ("punch_small.toml", lambda d: d["creation"].update(friction_floor=1.5),
     "creation.friction_floor", "out of range"),
    ("punch_small.toml", lambda d: d["output"].update(csv_every=0), "output.csv_every",
     "steps"),
    ("ship_small.toml", lambda d: d["ship"]["propeller"].update(rate=10.0),
     "ship.propeller.rate", "exactly one"),
    ("ship_small.toml", lambda d: d["ship"]["propeller"].update(blade_count=9),
     "ship.propeller.blade_count", "[2, 7]"),
    ("ship_small.toml", lambda d: d["ship"].update(initial_position=[0.0, 1.0]),
     "ship.initial_position", "3 numbers"),
    ("ship_small.toml", lambda d: d["ship"].update(hull="no_such_hull_dir"), "ship.hull",
     "does not exist"),
    ("ship_small.toml", lambda d: d["ship"]["propeller"].update(curve="missing.csv"),
     "ship.propeller.curve", "does not exist"),
]


@pytest.mark.parametrize("name,mutate,field,text", BAD,
                         ids=[f"{b[2]}-{i}" for i, b in enumerate(BAD)])
def test_bad_input_names_the_field(tmp_path, name, mutate, field, text):
    data = _base(name)
    mutate(data)
    with pytest.raises(SceneError) as info:
        _load_modified(tmp_path, data)
    message = str(info.value)
    assert field in message and text in message, message
    assert "\n" not in message
    assert isinstance(info.value, ValueError)


def test_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "nope.toml")


def test_invalid_toml_is_a_scene_error(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[scene\nname = 1")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(path)


def test_relative_hull_path_resolves_against_scene_file(tmp_path):
    (tmp_path / "hull").mkdir()
    data = _base("ship_small.toml")
    data["ship"]["hull"] = "hull"
    assert _load_modified(tmp_path, data).ship.hull == (tmp_path / "hull").resolve()


def test_effects_query():
    scene = load_scene(scene_path("punch_small.toml"))
    assert scene.scene.has("gravity") and not scene.scene.has("propeller")
    with pytest.raises(ValueError, match="effect must be one of"):
        scene.scene.has("gravitation")


def test_the_ship_sections_are_declared_above_the_engine_and_registered_with_its_loader():
    """dem_core declares no ship section: models.ship_scene registers [ship] and
    [ship.propeller] with the one scene loader on import; before that import a ship scene is
    refused in one line naming the module, a punch scene loads (a fresh interpreter)."""
    import subprocess

    import dem_core.config.scene as scene_module
    from models.ship_scene import PropellerParams, ShipParams
    core = {cls.SECTION for cls in scene_module._CORE_HEAD + scene_module._CORE_TAIL}
    assert not {s for s in core if s.startswith("ship")}
    assert scene_module.SECTIONS[-3:] == ("ship", "ship.propeller", "output")
    assert {ShipParams, PropellerParams} <= set(scene_module.SECTION_CLASSES)
    assert "`hydrostatic_draft_points`" in fields_markdown()
    code = ("import sys; from dem_core.config.scene import SceneError, load_scene\n"
            "load_scene(sys.argv[1])\n"
            "try:\n    load_scene(sys.argv[2])\nexcept SceneError as exc:\n    print(exc)\n"
            "print(any(m.split('.')[0] == 'models' for m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code, str(scene_path("punch_small.toml")),
                          str(scene_path("ship_small.toml"))], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[-1] == "False"
    assert "scene.kind = 'ship': its sections are not declared here" in out[0]
    assert "import models.ship_scene" in out[0]
