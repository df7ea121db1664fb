"""Buoyancy from the scene's own hull (issue 33, bullet 1) and the [ship] fields that shape it:
the hydrostatic table is built from the hull the DEM contact uses, on the grid the scene's
hydrostatic_* fields give, in the monolithic system and inside the Hydrostatics FMU; fields that
cannot act are refused, naming the field."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dem_core.config.scene import SceneError, load_scene, scene_toml
from models.hull import Hull, HullPart, write_hull
from models.hydrostatics import (DEFAULT_PITCH_GRID, DEFAULT_ROLL_GRID, DEFAULT_Z_GRID,
                                 Hydrostatics, HydrostaticTable, default_table, equilibrium,
                                 scene_grids)
from models.scene_hull import scene_hull, scene_table
from tests.support.shipped import SHIP_SMALL_SCENE

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHIP_SMALL = SHIP_SMALL_SCENE
RHO, G = 1000.0, 9.81


def ship_data() -> dict:
    with open(SHIP_SMALL, "rb") as fh:
        return tomllib.load(fh)


def write_scene(tmp_path, data, name="scene.toml"):
    path = tmp_path / name
    path.write_text(scene_toml(data), encoding="utf-8")
    return load_scene(path)


def box_part(length, beam, depth, name="box") -> HullPart:
    box = trimesh.creation.box(extents=[length, beam, depth])   # centred on the origin
    return HullPart(name, np.asarray(box.vertices, dtype=float),
                    np.asarray(box.faces, dtype=np.int64), file=f"{name}.obj")


def trimesh_submerged_volume(hull, z, pitch=0.0) -> float:
    """Volume below z = 0 of the convex parts with the CG at height z (bow down ``pitch``), by
    trimesh's triangle slicer (each convex part's cut closed as the convex hull of the slice's
    vertices)."""
    from models.hydrostatics import rotation_matrix
    total = 0.0
    for p in hull.parts:
        world = p.vertices @ rotation_matrix(0.0, pitch).T + [0.0, 0.0, z]
        v, f = trimesh.intersections.slice_faces_plane(world, p.triangles, [0, 0, -1],
                                                       [0, 0, 0])[:2]
        if len(f):
            total += trimesh.convex.convex_hull(v).volume
    return total


def hydrostatic_force(scene) -> float:
    """fz of the scene's Hydrostatics component at the scene's initial pose (its parameters
    as the monolithic system gets them)."""
    from ridge_cosim.ship_system import component_parameters
    comp = Hydrostatics(**component_parameters(scene)["hydrostatics"])
    comp.set_port("hull", {"z": scene.ship.initial_position[2]})
    comp.initialize(0.0)
    return comp["force.fz"]


def test_default_scene_keeps_the_table9_table():
    from ridge_cosim.ship_system import component_parameters, scene_table_file
    scene = load_scene(SHIP_SMALL)
    for grid, default in zip(scene_grids(scene.ship), (DEFAULT_Z_GRID, DEFAULT_PITCH_GRID,
                                                       DEFAULT_ROLL_GRID)):
        assert np.array_equal(grid, default)   # the fields' defaults are the Table 9 grid
    assert scene_table_file(scene) == ""       # the very table (and code path) used before
    assert component_parameters(scene)["hydrostatics"]["table_file"] == ""
    assert scene_table(scene.ship)[0] is default_table()
    assert hydrostatic_force(scene) == pytest.approx(14059.50316, abs=1e-5)


def test_a_box_hull_floats_on_rho_g_l_b_t(tmp_path):
    length, beam, depth = 8.0, 1.2, 1.2
    write_hull(Hull([box_part(length, beam, depth)]), tmp_path / "box")
    data = ship_data()
    data["ship"].update(hull="box", hull_depth=depth, kg=0.6, waterline_length=length,
                        beam=beam)
    data["ship"].pop("subpart_count")
    scene = write_scene(tmp_path, data)
    z0 = scene.ship.initial_position[2]          # -0.12 m: a grid node
    draft = depth / 2 - z0                        # keel at -depth/2 below the CG
    assert hydrostatic_force(scene) == pytest.approx(RHO * G * length * beam * draft, rel=1e-9)
    table, path = scene_table(scene.ship)
    assert path and Path(path).is_file()
    for z in (-0.31, 0.037, 0.15):                # between nodes: the volume is linear in z
        v, sx, sy = table.volume_moments(z, 0.0, 0.0)
        assert v == pytest.approx(length * beam * (depth / 2 - z), rel=1e-9)
        assert abs(sx) < 1e-9 and abs(sy) < 1e-9
    # the default table would have given the Table 9 hull's 14 059.5 N
    assert hydrostatic_force(scene) > 4 * 14059.5


def test_a_longer_deeper_hull_floats_at_its_own_draft(tmp_path):
    data = ship_data()
    data["ship"].update(waterline_length=8.0, hull_depth=1.2)
    scene = write_scene(tmp_path, data)
    hull = scene_hull(scene.ship)
    assert hull.source == "parametric" and hull.parameters.length_wl == 8.0
    fz = hydrostatic_force(scene)
    # against trimesh's clipped volume of the same hull at the initial pose
    z0 = scene.ship.initial_position[2]
    clipped = trimesh_submerged_volume(hull, z0)
    assert fz == pytest.approx(RHO * G * clipped, rel=1e-9)
    assert fz > 1.5 * 14059.50316
    # its floating position at the ship mass: the displaced volume is the mass over rho
    table, _ = scene_table(scene.ship)
    eq = equilibrium(table, scene.ship.mass)
    sunk = trimesh_submerged_volume(hull, eq.z, eq.pitch)
    assert sunk == pytest.approx(scene.ship.mass / RHO, rel=1e-6)
    assert eq.z > z0 + 0.05                      # floats higher than the Table 9 hull's -0.12


def test_the_grid_fields_shape_the_table(tmp_path):
    data = ship_data()
    data["ship"].update(waterline_length=6.0, hydrostatic_draft_points=5,
                        hydrostatic_heave_range=0.1, hydrostatic_pitch_points=3,
                        hydrostatic_pitch_range_deg=4.0, hydrostatic_roll_points=1,
                        hydrostatic_roll_range_deg=0.0)
    scene = write_scene(tmp_path, data)
    table, _ = scene_table(scene.ship)
    np.testing.assert_allclose(table.z, [-0.22, -0.17, -0.12, -0.07, -0.02], atol=1e-15)
    np.testing.assert_allclose(table.pitch, np.radians([-4.0, 0.0, 4.0]))
    np.testing.assert_array_equal(table.roll, [0.0])
    assert table.volume.shape == (5, 3, 1)
    # another resolution of the same hull: another table (cached under its own key)
    data["ship"].update(hydrostatic_draft_points=7)
    other, _ = scene_table(write_scene(tmp_path, data, "other.toml").ship)
    assert other.volume.shape == (7, 3, 1) and other.key != table.key


@pytest.mark.parametrize("update,field,text", [
    (dict(hydrostatic_pitch_points=13, hydrostatic_pitch_range_deg=0.0),
     "ship.hydrostatic_pitch_range_deg", "need a range > 0"),
    (dict(hydrostatic_roll_points=1, hydrostatic_roll_range_deg=5.0),
     "ship.hydrostatic_roll_range_deg", "no effect"),
    (dict(hydrostatic_draft_points=1000, hydrostatic_pitch_points=1000,
          hydrostatic_pitch_range_deg=8.0, hydrostatic_roll_points=1000,
          hydrostatic_roll_range_deg=8.0), "ship.hydrostatic_draft_points", "limit"),
    (dict(roll_gyration_radius=0.4), "ship.roll_gyration_radius", "roll is held"),
])
def test_fields_that_cannot_act_are_refused(tmp_path, update, field, text):
    data = ship_data()
    data["ship"].update(update)
    with pytest.raises(SceneError) as info:
        write_scene(tmp_path, data)
    assert field in str(info.value) and text in str(info.value), str(info.value)


def test_subpart_count_must_match_the_hull(tmp_path):
    parts = [box_part(1.0, 1.0, 0.8, f"p{i}") for i in range(3)]
    for i, part in enumerate(parts):
        part.vertices = part.vertices + [1.0 * i, 0.0, 0.0]
    write_hull(Hull(parts), tmp_path / "three")
    data = ship_data()
    data["ship"].update(hull="three", subpart_count=5)
    scene = write_scene(tmp_path, data)
    with pytest.raises(SceneError, match=r"ship\.subpart_count = 5.*has 3 parts"):
        scene_hull(scene.ship)
    data["ship"]["subpart_count"] = 3
    assert len(scene_hull(write_scene(tmp_path, data).ship).parts) == 3
    data["ship"].pop("subpart_count")
    assert len(scene_hull(write_scene(tmp_path, data).ship).parts) == 3
    data = ship_data()
    data["ship"]["subpart_count"] = 4
    with pytest.raises(SceneError, match=r"ship\.subpart_count = 4.*parametric hull"):
        scene_hull(write_scene(tmp_path, data).ship)


def test_mesh_fields_are_refused_without_a_mesh_hull(tmp_path):
    data = ship_data()
    data["ship"]["hull_concavity"] = 0.1
    with pytest.raises(SceneError, match=r"ship\.hull_concavity: set, but ship\.hull"):
        scene_hull(write_scene(tmp_path, data).ship)


def test_the_hydrostatics_fmu_carries_the_scenes_table(tmp_path):
    """The co-simulated paths (fmpy, libcosim, the SSP) get the Hydrostatics FMU that
    build_ship_fmus builds: it carries the scene's own table, and an FMU of another table is
    refused."""
    from ridge_cosim.ship_run import (build_ship_fmus, check_hydrostatics_fmu, fmu_table_key,
                                      run_ship)
    data = ship_data()
    data["scene"]["effects"] = ["hydrostatics"]
    data["ship"].update(waterline_length=8.0, hull_depth=1.2, max_time=0.04)
    scene = write_scene(tmp_path, data)
    fmus = build_ship_fmus(scene, None, tmp_path / "fmus")
    assert fmu_table_key(fmus["hydrostatics"]) == scene_table(scene.ship)[0].key
    cosim = run_ship(scene, mode="cosim", step=0.02, fmus=fmus)
    osp = run_ship(scene, mode="osp", step=0.02, fmus=fmus)
    mono = run_ship(scene, mode="monolithic")
    for run in (cosim, mono):
        assert run["time"][0] == 0.0
        assert run["hydrostatics_fz"][0] == pytest.approx(hydrostatic_force(scene), rel=1e-12)
    # libcosim's rows start after its first step: the same FMUs give the same force there
    assert osp["time"][0] == cosim["time"][1]
    assert osp["hydrostatics_fz"][0] == pytest.approx(cosim["hydrostatics_fz"][1], rel=1e-12)
    # the SSP archive holds that FMU, table inside
    import zipfile

    from ridge_cosim.osp import write_ssp
    from ridge_cosim.ship_run import ship_network
    ssp = write_ssp(ship_network(scene, fmus), tmp_path / "ship.ssp", name=scene.name)
    with zipfile.ZipFile(ssp) as archive:
        (tmp_path / "from_ssp.fmu").write_bytes(archive.read("resources/Hydrostatics.fmu"))
    assert fmu_table_key(tmp_path / "from_ssp.fmu") == scene_table(scene.ship)[0].key
    # the Table 9 FMU with this scene: refused (it would float the ship on the wrong hull)
    default = load_scene(SHIP_SMALL)
    data_default = ship_data()
    data_default["scene"]["effects"] = ["hydrostatics"]
    default_fmus = build_ship_fmus(write_scene(tmp_path, data_default, "d.toml"), None,
                                   tmp_path / "default_fmus")
    assert fmu_table_key(default_fmus["hydrostatics"]) == default_table().key
    check_hydrostatics_fmu(default, default_fmus["hydrostatics"])
    with pytest.raises(ValueError, match="another hull or grid"):
        run_ship(scene, mode="cosim", step=0.02, fmus=default_fmus)
    assert math.isfinite(cosim["z"][-1])
