"""VTK XML output: parse the files back with xml.etree and cross-check geometry with trimesh."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dem_core.io.vtk import (VTK_POLYHEDRON, VtkSeries, rotate_to_world, write_particles, write_pvd,
                             write_surface)


def _bodies(n=5, seed=1):
    rng = np.random.default_rng(seed)
    meshes = []
    for i in range(n):
        if i % 3 == 0:
            mesh = trimesh.creation.box(extents=rng.uniform(0.03, 0.1, 3))
        elif i % 3 == 1:
            mesh = trimesh.creation.cylinder(radius=0.04, height=0.02, sections=7)
        else:
            mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.03)
        mesh.apply_translation(-mesh.center_mass)
        meshes.append(mesh)
    vert_offset = np.cumsum([0] + [len(m.vertices) for m in meshes])
    tri_offset = np.cumsum([0] + [len(m.faces) for m in meshes])
    geometry = dict(
        vertices=np.concatenate([m.vertices for m in meshes]),
        vert_offset=vert_offset,
        triangles=np.concatenate([m.faces + vert_offset[i] for i, m in enumerate(meshes)]),
        tri_offset=tri_offset,
        position=rng.normal(size=(n, 3)),
        quaternion=Rotation.random(n, random_state=seed).as_quat()[:, [3, 0, 1, 2]],
        velocity=rng.normal(size=(n, 3)),
    )
    return geometry, meshes


def _array(parent, name):
    node = next(d for d in parent.iter("DataArray") if d.get("Name") == name)
    dtype = {"Float64": float, "Int64": np.int64, "UInt8": np.uint8}[node.get("type")]
    values = np.array((node.text or "").split(), dtype=dtype)
    ncomp = int(node.get("NumberOfComponents", 1))
    return values.reshape(-1, ncomp) if ncomp > 1 else values


def _world_meshes(geometry, meshes):
    """trimesh's own transform of every body (independent of rotate_to_world)."""
    out = []
    for i, mesh in enumerate(meshes):
        matrix = np.eye(4)
        matrix[:3, :3] = Rotation.from_quat(geometry["quaternion"][i][[1, 2, 3, 0]]).as_matrix()
        matrix[:3, 3] = geometry["position"][i]
        out.append(mesh.copy().apply_transform(matrix))
    return out


def test_rotate_to_world_matches_scipy():
    geometry, meshes = _bodies()
    world = rotate_to_world(geometry["vertices"], geometry["vert_offset"],
                            geometry["position"], geometry["quaternion"])
    expected = np.concatenate([m.vertices for m in _world_meshes(geometry, meshes)])
    np.testing.assert_allclose(world, expected, rtol=0, atol=1e-14)


def test_vtp_particles_parse_back_with_trimesh_volumes(tmp_path):
    geometry, meshes = _bodies()
    path = write_particles(tmp_path / "frame.vtp", **geometry)
    root = ET.parse(path).getroot()
    assert root.get("type") == "PolyData"
    piece = root.find("PolyData/Piece")
    n_points, n_polys = int(piece.get("NumberOfPoints")), int(piece.get("NumberOfPolys"))
    assert n_points == sum(len(m.vertices) for m in meshes)
    assert n_polys == sum(len(m.faces) for m in meshes)
    points = _array(piece.find("Points"), "Points")
    connectivity = _array(piece.find("Polys"), "connectivity").reshape(-1, 3)
    offsets = _array(piece.find("Polys"), "offsets")
    np.testing.assert_array_equal(offsets, 3 * np.arange(1, n_polys + 1))
    cell_body = _array(piece.find("CellData"), "body_id")
    point_body = _array(piece.find("PointData"), "body_id")
    speed = _array(piece.find("CellData"), "velocity_magnitude")
    for i, (mesh, world) in enumerate(zip(meshes, _world_meshes(geometry, meshes))):
        tris = connectivity[cell_body == i]
        back = trimesh.Trimesh(points, tris, process=False)
        assert back.volume == pytest.approx(mesh.volume, rel=1e-12)
        assert back.volume > 0  # outward orientation kept
        np.testing.assert_allclose(points[point_body == i], world.vertices, atol=1e-14)
        np.testing.assert_allclose(speed[cell_body == i],
                                   np.linalg.norm(geometry["velocity"][i]), rtol=1e-15)


def test_vtu_particles_are_one_polyhedron_per_body(tmp_path):
    geometry, meshes = _bodies()
    path = write_particles(tmp_path / "frame.vtu", **geometry,
                           body_data={"n_edges": np.arange(5) + 4})
    piece = ET.parse(path).getroot().find("UnstructuredGrid/Piece")
    assert int(piece.get("NumberOfCells")) == len(meshes)
    cells = piece.find("Cells")
    types = _array(cells, "types")
    assert np.all(types == VTK_POLYHEDRON)
    points = _array(piece.find("Points"), "Points")
    faces, face_offsets = _array(cells, "faces"), _array(cells, "faceoffsets")
    offsets, connectivity = _array(cells, "offsets"), _array(cells, "connectivity")
    np.testing.assert_array_equal(_array(piece.find("CellData"), "n_edges"), np.arange(5) + 4)
    start, first_point = 0, 0
    for i, mesh in enumerate(meshes):
        block = faces[start:face_offsets[i]]
        n_faces = int(block[0])
        assert n_faces == len(mesh.faces)
        tris = block[1:].reshape(n_faces, 4)
        assert np.all(tris[:, 0] == 3)
        back = trimesh.Trimesh(points, tris[:, 1:], process=False)
        assert back.volume == pytest.approx(mesh.volume, rel=1e-12)
        cell_points = connectivity[first_point:offsets[i]]
        assert set(cell_points.tolist()) == set(np.unique(tris[:, 1:]).tolist())
        start, first_point = face_offsets[i], offsets[i]


def test_surface_and_pvd_series(tmp_path):
    geometry, meshes = _bodies(3)
    punch = trimesh.creation.cylinder(radius=0.09, height=1.0, sections=32)
    with VtkSeries(tmp_path / "out", "punch_small") as series:
        for k, t in enumerate([0.0, 0.01, 0.02]):
            moved = punch.vertices + [0.0, 0.0, -0.007 * t]
            series.write_frame(t, particles=geometry,
                               structures={"punch": (moved, punch.faces,
                                                     {"normal": punch.face_normals})})
    pvd = ET.parse(series.pvd_path).getroot()
    assert pvd.get("type") == "Collection"
    datasets = pvd.findall("Collection/DataSet")
    assert len(datasets) == 6
    assert [float(d.get("timestep")) for d in datasets] == [0.0, 0.0, 0.01, 0.01, 0.02, 0.02]
    assert {d.get("part") for d in datasets} == {"0", "1"}
    for d in datasets:
        assert (series.pvd_path.parent / d.get("file")).is_file()
    surface = ET.parse(series.pvd_path.parent / datasets[-1].get("file")).getroot()
    piece = surface.find("PolyData/Piece")
    back = trimesh.Trimesh(_array(piece.find("Points"), "Points"),
                           _array(piece.find("Polys"), "connectivity").reshape(-1, 3),
                           process=False)
    assert back.volume == pytest.approx(punch.volume, rel=1e-12)
    assert _array(piece.find("CellData"), "normal").shape == (len(punch.faces), 3)
    # atomic writes leave no temporary files behind
    assert not [p for p in series.pvd_path.parent.iterdir() if p.name.startswith(".")]


def test_pvd_relative_paths(tmp_path):
    write_pvd(tmp_path / "a.pvd", [(0.5, tmp_path / "sub" / "f.vtp", 0)])
    node = ET.parse(tmp_path / "a.pvd").getroot().find("Collection/DataSet")
    assert node.get("file") == "sub/f.vtp" and float(node.get("timestep")) == 0.5


def test_bad_input_is_refused_and_nothing_written(tmp_path):
    geometry, _ = _bodies(2)
    with pytest.raises(ValueError, match="path"):
        write_particles(tmp_path / "frame.vtk", **geometry)
    bad = dict(geometry, velocity=np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="non-finite"):
        write_particles(tmp_path / "frame.vtp", **bad)
    with pytest.raises(ValueError, match="triangles"):
        write_surface(tmp_path / "s.vtp", np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="time order"):
        series = VtkSeries(tmp_path, "x")
        series.write_frame(1.0, particles=geometry)
        series.write_frame(0.5, particles=geometry)
    assert not (tmp_path / "frame.vtp").exists() and not (tmp_path / "s.vtp").exists()
