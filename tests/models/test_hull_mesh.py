"""A hull from one mesh (issue 31 part 1): checked, decomposed into convex parts (CoACD, cached by
the mesh's sha256), placed in the ship body frame from the scene's units/axes/CG, reported; its
hydrostatics come from the mesh. Analytic references: an L-shaped prism (volume 3 m³), a box,
the parametric Table 9 hull written as one mesh and read back."""
from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from dem_core.config.scene import load_scene, scene_toml
from models.hull import check_convex_closed, default_hull_dir, load_hull
from models.hull_mesh import (MeshError, check_mesh, decompose, mesh_hull, parametric_hull_mesh,
                              read_mesh, self_intersections)
from models.hydrostatics import HydrostaticTable, default_table, equilibrium
from models.scene_hull import scene_hull, scene_table
from tests.support.shipped import REPO_ROOT, SHIP_SMALL_SCENE

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHIP_SMALL = SHIP_SMALL_SCENE
EXAMPLE = REPO_ROOT / "examples" / "mesh_hull"


def l_prism() -> trimesh.Trimesh:
    """An L-shaped prism, 2 x 2 x 1 m with a 1 x 1 m notch: volume 3 m³, surface 14 m²."""
    a = trimesh.creation.box(extents=[2.0, 1.0, 1.0])
    a.apply_translation([1.0, 0.5, 0.5])
    b = trimesh.creation.box(extents=[1.0, 2.0, 1.0])
    b.apply_translation([0.5, 1.0, 0.5])
    mesh = trimesh.boolean.union([a, b], engine="manifold")
    assert mesh.volume == pytest.approx(3.0) and mesh.area == pytest.approx(14.0)
    return mesh


@pytest.fixture
def cache(tmp_path):
    return tmp_path / "cache"


def test_l_prism_decomposes_into_convex_parts_close_to_it(tmp_path, cache):
    path = tmp_path / "L.stl"
    l_prism().export(path)
    hull, report = mesh_hull(path, cg=[0.5, 0.5, 0.5], cache_dir=cache)
    assert 2 <= report["part_count"] == len(hull.parts) <= 8
    for part in hull.parts:
        check_convex_closed(part.vertices, part.triangles, part.name)
    assert report["mesh"]["volume"] == pytest.approx(3.0, rel=1e-9)
    # the union of the parts against the analytic prism: volume, surface, distance
    assert report["union"]["volume"] == pytest.approx(3.0, rel=0.01)
    assert report["union"]["surface"] == pytest.approx(14.0, rel=0.01)
    assert report["max_distance_parts_to_mesh"] < 0.01     # m, on a 2 m prism
    assert report["max_distance_mesh_to_parts"] < 0.01
    assert abs(report["overlap_volume"]) < 0.01
    # the body frame: the CG at the origin, the mesh (hydrostatics) kept whole
    assert hull.mesh.volume == pytest.approx(3.0, rel=1e-9)
    np.testing.assert_allclose(hull.mesh.vertices.min(axis=0), [-0.5, -0.5, -0.5], atol=1e-12)
    assert hull.hydrostatic_hull.parts == [hull.mesh]
    # decomposed once: the second reading comes from the cache (keyed by the file's sha256)
    assert not report["decomposition"]["from_cache"]
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith(report["mesh_sha256"][:24])
    again, report2 = mesh_hull(path, cg=[0.5, 0.5, 0.5], cache_dir=cache)
    assert report2["decomposition"]["from_cache"]
    for a, b in zip(hull.parts, again.parts):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    # another concavity is another decomposition (another cache entry)
    mesh_hull(path, cg=[0.5, 0.5, 0.5], cache_dir=cache, concavity=0.2)
    assert len(list(cache.glob("*.npz"))) == 2


def test_units_and_axes_place_the_mesh_in_the_body_frame(tmp_path, cache):
    # the same prism in millimetres, y up and -z forward: the same hull in the body frame
    mesh = l_prism()
    rot = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # body -> this file
    other = trimesh.Trimesh((mesh.vertices @ rot.T) * 1000.0, mesh.faces)
    other.export(tmp_path / "L_mm.stl")
    mesh.export(tmp_path / "L.stl")
    ref, _ = mesh_hull(tmp_path / "L.stl", cg=[0.5, 0.5, 0.5], cache_dir=cache)
    # body x (forward) is file +y, body z (up) is file +x, body y = z x x is file +z
    cg_file = (rot @ [0.5, 0.5, 0.5]) * 1000.0
    moved, _ = mesh_hull(tmp_path / "L_mm.stl", units="mm", forward="+y", up="+x", cg=cg_file,
                         cache_dir=cache)
    np.testing.assert_allclose(np.sort(moved.mesh.vertices, axis=0),
                               np.sort(ref.mesh.vertices, axis=0), atol=1e-6)
    assert moved.mesh.volume == pytest.approx(3.0, rel=1e-6)


def test_waterline_and_kg_place_the_cg_over_the_centre_of_buoyancy(tmp_path, cache):
    box = trimesh.creation.box(extents=[4.0, 1.0, 1.0])
    box.apply_translation([2.0, 0.0, 0.0])        # x from 0 to 4, z from -0.5 to 0.5
    box.export(tmp_path / "box.stl")
    hull, report = mesh_hull(tmp_path / "box.stl", waterline=0.1, kg=0.3, cache_dir=cache)
    # centre of buoyancy below z = 0.1: x = 2, y = 0; CG 0.3 above the keel (z = -0.2)
    np.testing.assert_allclose(report["cg_in_mesh"], [2.0, 0.0, -0.2], atol=1e-9)
    w = report["waterline"]
    assert w["draft"] == pytest.approx(0.6) and w["volume"] == pytest.approx(4 * 1 * 0.6)
    assert (w["length"], w["beam"]) == (pytest.approx(4.0), pytest.approx(1.0))
    with pytest.raises(MeshError, match=r"ship\.kg = 0\.4.*make them agree"):
        mesh_hull(tmp_path / "box.stl", cg=[2.0, 0.0, -0.2], kg=0.4, cache_dir=cache)
    with pytest.raises(MeshError, match=r"ship\.hull_waterline = -0\.7: below the keel"):
        mesh_hull(tmp_path / "box.stl", waterline=-0.7, kg=0.3, cache_dir=cache)


def _inverted() -> trimesh.Trimesh:
    box = trimesh.creation.box()
    return trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)


def _box_with_corner(corner) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    v = box.vertices.copy()
    v[np.argmax(v.sum(axis=1))] = corner
    return trimesh.Trimesh(v, box.faces, process=False)


@pytest.mark.parametrize("make,text", [
    (lambda: trimesh.Trimesh(trimesh.creation.box().vertices, trimesh.creation.box().faces[1:],
                             process=False), "the mesh is open: 3 edges border only one face"),
    (lambda: _inverted(), "faces point inward"),
    (lambda: _box_with_corner([0.2, 0.2, -0.8]), "intersects itself"),
    (lambda: trimesh.util.concatenate([trimesh.creation.box(),
                                       trimesh.creation.box().apply_translation([3, 0, 0])]),
     "2 separate bodies"),
])
def test_a_bad_mesh_is_refused_naming_the_problem(tmp_path, make, text):
    mesh = make()
    with pytest.raises(MeshError) as info:
        check_mesh(mesh, "'bad.stl'")
    message = str(info.value)
    assert text in message and "bad.stl" in message and "\n" not in message, message


def test_self_intersections_of_closed_meshes():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    assert len(self_intersections(sphere.vertices, sphere.faces)) == 0
    assert len(self_intersections(l_prism().vertices, l_prism().faces)) == 0
    crossed = _box_with_corner([0.2, 0.2, -0.8])
    assert len(self_intersections(crossed.vertices, crossed.faces)) > 0


def test_cli_refuses_a_bad_mesh_and_writes_nothing(tmp_path, capsys):
    from models.ship_scene import MESH_UNITS
    from ridge_cli.cmd_hull import UNITS
    from ridge_cli.main import main
    assert set(UNITS) == set(MESH_UNITS)
    mesh = _inverted()
    mesh.export(tmp_path / "bad.stl")
    out = tmp_path / "out"
    assert main(["hull", str(tmp_path / "bad.stl"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "faces point inward" in err and "flip" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.stl"]


def test_cli_writes_parts_views_and_report(tmp_path, monkeypatch, capsys):
    from ridge_cli.main import main
    monkeypatch.setenv("RIDGE_CACHE_DIR", str(tmp_path / "cache"))
    l_prism().export(tmp_path / "L.stl")
    out = tmp_path / "out"
    assert main(["hull", str(tmp_path / "L.stl"), "-o", str(out), "--cg", "0.5", "0.5",
                 "0.5"]) == 0
    text = capsys.readouterr().out
    assert "convex parts:" in text and "largest distance" in text
    names = {p.name for p in out.iterdir()}
    assert names == {"parts.vtp", "mesh.vtp", "parts.png", "parts", "report.txt", "report.json"}
    report = json.loads((out / "report.json").read_text())
    assert report["part_count"] >= 2 and report["union"]["volume"] == pytest.approx(3.0, rel=0.01)
    # the VTK files load as PolyData with the parts' cells tagged by part
    piece = ET.parse(out / "parts.vtp").getroot().find("PolyData/Piece")
    parts = sum(1 for line in (out / "parts" / "hull_parts.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert parts == report["part_count"]
    assert int(piece.get("NumberOfPolys")) == sum(
        len(p.triangles) for p in load_hull(out / "parts").parts)
    part_ids = piece.find("CellData/DataArray[@Name='part']")
    assert part_ids is not None
    # the parts folder is a hull a scene can name: the same parts, convex and closed
    assert len(load_hull(out / "parts").parts) == report["part_count"]
    assert (out / "parts.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _mesh_scene(tmp_path, stl_name="table9_hull.stl", **ship):
    with open(SHIP_SMALL, "rb") as fh:
        data = tomllib.load(fh)
    data["ship"].pop("subpart_count")
    data["ship"].update(hull=stl_name, hull_waterline=0.0, **ship)
    path = tmp_path / "scene.toml"
    path.write_text(scene_toml(data), encoding="utf-8")
    return load_scene(path)


def test_parametric_hull_through_the_mesh_path(tmp_path, monkeypatch):
    """The Table 9 hull written as one STL and read back as a scene's mesh hull: the CG where
    the parametric hull has it, hydrostatics within 0.5 % (in fact ~1e-7: float32 STL)."""
    monkeypatch.setenv("RIDGE_CACHE_DIR", str(tmp_path / "cache"))
    parametric_hull_mesh().export(tmp_path / "table9_hull.stl")
    scene = _mesh_scene(tmp_path)
    hull = scene_hull(scene.ship)
    shipped = load_hull(default_hull_dir())
    assert hull.mesh is not None and len(hull.parts) >= 1
    lo = np.min([p.vertices.min(axis=0) for p in shipped.parts], axis=0)
    hi = np.max([p.vertices.max(axis=0) for p in shipped.parts], axis=0)
    np.testing.assert_allclose(hull.mesh.vertices.min(axis=0), lo, atol=2e-6)
    np.testing.assert_allclose(hull.mesh.vertices.max(axis=0), hi, atol=2e-6)
    table, path = scene_table(scene.ship)
    assert path                       # the mesh's own table, not the Table 9 one
    reference = default_table()
    assert table.volume.shape == reference.volume.shape
    np.testing.assert_allclose(table.volume, reference.volume, rtol=5e-3, atol=1e-9)
    scale = reference.volume.max() * 5.754
    for name in ("moment_x", "moment_y"):
        err = np.abs(getattr(table, name) - getattr(reference, name)).max()
        assert err < 5e-3 * scale, name
    for z, pitch in [(-0.12, 0.0), (-0.2, 0.05), (0.05, -0.1), (-0.33, 0.02)]:
        got, want = table.evaluate(z, pitch, 0.0), reference.evaluate(z, pitch, 0.0)
        assert got[0] == pytest.approx(want[0], rel=5e-3)
        assert got[2] == pytest.approx(want[2], rel=5e-3, abs=1e-3)
    eq_mesh, eq_ref = equilibrium(table, 1433.13), equilibrium(reference, 1433.13)
    assert eq_mesh.z == pytest.approx(eq_ref.z, abs=1e-5)
    assert eq_mesh.pitch == pytest.approx(eq_ref.pitch, abs=1e-5)
    assert eq_mesh.gm_l == pytest.approx(eq_ref.gm_l, rel=5e-3)
    # the contact parts: the convex hull is one part here, within 1 mm of the mesh
    _, report = mesh_hull(tmp_path / "table9_hull.stl", waterline=0.0, kg=0.461)
    assert report["max_distance_parts_to_mesh"] < 1e-3
    assert report["union"]["volume"] == pytest.approx(shipped.volume, rel=1e-3)


def test_the_shipped_example_is_the_parametric_hull():
    mesh = read_mesh(EXAMPLE / "table9_hull.stl")
    assert mesh.volume == pytest.approx(load_hull(default_hull_dir()).volume, rel=1e-6)
    scene = load_scene(EXAMPLE / "ship_small_mesh.toml")
    assert scene.ship.hull == (EXAMPLE / "table9_hull.stl").resolve()
    assert (scene.ship.hull_waterline, scene.ship.subpart_count) == (0.0, None)


def test_a_mesh_scene_needs_its_frame_and_its_fmu_scene_loads(tmp_path, monkeypatch):
    from dem_core.config.scene import SceneError
    from models.hull import write_hull
    monkeypatch.setenv("RIDGE_CACHE_DIR", str(tmp_path / "cache"))
    parametric_hull_mesh().export(tmp_path / "table9_hull.stl")
    with open(SHIP_SMALL, "rb") as fh:
        data = tomllib.load(fh)
    data["ship"].update(hull="table9_hull.stl")
    (tmp_path / "a.toml").write_text(scene_toml(data), encoding="utf-8")
    with pytest.raises(SceneError, match=r"ship\.hull_cg: not set.*hull_waterline"):
        load_scene(tmp_path / "a.toml")
    # the ridge FMU rewrites ship.hull to its folder of parts and keeps the other keys: loads
    scene = _mesh_scene(tmp_path, subpart_count=4, hull_concavity=0.05)
    hull = scene_hull(scene.ship)
    assert len(hull.parts) <= 4
    write_hull(hull, tmp_path / "hull")
    with open(tmp_path / "scene.toml", "rb") as fh:
        tables = tomllib.load(fh)
    tables["ship"]["hull"] = "hull"
    (tmp_path / "fmu_scene.toml").write_text(scene_toml(tables), encoding="utf-8")
    assert load_scene(tmp_path / "fmu_scene.toml").ship.hull.is_dir()


def test_decompose_refuses_bad_settings(tmp_path):
    with pytest.raises(MeshError, match="concavity"):
        decompose(l_prism(), concavity=0.0, cache_dir=tmp_path)
    with pytest.raises(MeshError, match="max_parts"):
        decompose(l_prism(), max_parts=0, cache_dir=tmp_path)


def test_table_of_a_mesh_hull_clips_the_mesh_not_the_parts(tmp_path, cache):
    path = tmp_path / "L.stl"
    l_prism().export(path)
    hull, _ = mesh_hull(path, cg=[0.5, 0.5, 0.5], cache_dir=cache)
    table = HydrostaticTable.build(hull, z_grid=[-0.2, 0.0, 0.2], pitch_grid=[0.0],
                                   roll_grid=[0.0])
    # CG at the prism's mid-height: submerged volume 3 m² x (0.5 - z), exactly the mesh's
    np.testing.assert_allclose(table.volume[:, 0, 0], [3 * 0.7, 3 * 0.5, 3 * 0.3], rtol=1e-12)
    assert table.hull.parts[0].name == "mesh"
