"""Parametric Table 9 hull and the convex-OBJ hull loader."""
import math

import numpy as np
import pytest
import trimesh

from models.hull import (PARTS_FILE, TABLE9_BEAM, TABLE9_DEPTH, TABLE9_KG, TABLE9_LENGTH_WL,
                         HullParameters, build_hull_parts, default_hull_dir, load_hull,
                         write_default_hull)


def _obj_arrays(path):
    verts, faces = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(t) for t in line.split()[1:]])
        elif line.startswith("f "):
            faces.append([int(t) for t in line.split()[1:]])
    return np.array(verts), np.array(faces)


def test_shipped_hull_matches_generator(tmp_path):
    # consistency of the committed data files with today's generator (not a correctness check)
    write_default_hull(tmp_path)
    shipped = default_hull_dir()
    assert (tmp_path / PARTS_FILE).read_text() == (shipped / PARTS_FILE).read_text()
    for obj in sorted(shipped.glob("*.obj")):
        v_new, f_new = _obj_arrays(tmp_path / obj.name)
        v_old, f_old = _obj_arrays(obj)
        np.testing.assert_allclose(v_new, v_old, atol=1e-9)
        np.testing.assert_array_equal(f_new, f_old)


def test_shipped_parts_convex_closed_outward():
    hull = load_hull(default_hull_dir())
    assert [p.name for p in hull.parts] == ["stern", "aft_body", "midbody", "forebody", "bow"]
    for part in hull.parts:
        mesh = trimesh.Trimesh(part.vertices, part.triangles, process=True)
        assert mesh.is_watertight and mesh.is_winding_consistent, part.name
        assert mesh.is_convex, part.name
        assert mesh.volume > 0, part.name
        # the part equals its own convex hull (OBJ coordinates are rounded to 1e-10 m)
        assert mesh.volume == pytest.approx(mesh.convex_hull.volume, rel=1e-9)


def test_main_dimensions_and_angles():
    hull = load_hull(default_hull_dir())
    verts = np.vstack([p.vertices for p in hull.parts])
    keel = verts[:, 2].min()
    assert keel == pytest.approx(-TABLE9_KG, abs=1e-9)
    assert verts[:, 2].max() - keel == pytest.approx(TABLE9_DEPTH, abs=1e-9)
    # design waterline z = keel + design draft: length and beam from the section of the hull there
    params = HullParameters()
    z_wl = keel + params.design_draft
    pts = []
    for part in hull.parts:
        mesh = trimesh.Trimesh(part.vertices, part.triangles)
        seg = trimesh.intersections.mesh_plane(mesh, [0, 0, 1], [0, 0, z_wl])
        pts.append(seg.reshape(-1, 3))
    pts = np.vstack(pts)
    assert np.ptp(pts[:, 0]) == pytest.approx(TABLE9_LENGTH_WL, abs=1e-9)
    assert np.ptp(pts[:, 1]) == pytest.approx(TABLE9_BEAM, abs=1e-9)
    # waterline entrance half angle at the stem: waterline points just aft of the stem
    x_fp = pts[:, 0].max()
    near = pts[(pts[:, 0] > x_fp - 1.0) & (pts[:, 1] > 1e-6) & (pts[:, 1] < TABLE9_BEAM / 2 - 1e-6)]
    assert len(near) >= 2
    angles = np.degrees(np.arctan2(near[:, 1], x_fp - near[:, 0]))
    np.testing.assert_allclose(angles, params.entrance_angle_deg, atol=1e-6)
    # stem angle: the bow part's centreline vertices are the two ends of its stem line
    bow = hull.parts[-1].vertices
    stem = bow[np.abs(bow[:, 1]) < 1e-9]
    assert len(stem) == 2
    lo, hi = stem[np.argsort(stem[:, 2])]
    angle = math.degrees(math.atan2(hi[2] - lo[2], hi[0] - lo[0]))
    assert angle == pytest.approx(params.stem_angle_deg, abs=1e-6)


def _write_obj(path, vertices, faces):
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {a+1} {b+1} {c+1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _cube():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    return np.array(box.vertices), np.array(box.faces)


def test_loader_refuses_open_part(tmp_path):
    v, f = _cube()
    _write_obj(tmp_path / "open_part.obj", v, f[:-1])
    (tmp_path / PARTS_FILE).write_text("p open_part.obj 0 0 0\n")
    with pytest.raises(ValueError, match="open_part.obj.*open"):
        load_hull(tmp_path)


def test_loader_refuses_non_convex_part(tmp_path):
    # an L-shaped prism (union of two boxes) is closed but not convex
    a = trimesh.creation.box((2, 1, 1))
    b = trimesh.creation.box((1, 1, 1))
    b.apply_translation((-0.5, 0, 1))
    l_shape = trimesh.boolean.union([a, b], engine="manifold") if trimesh.boolean.engines_available else None
    if l_shape is None:
        # build the L-prism directly: extrude an L polygon
        poly = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
        n = len(poly)
        verts = np.vstack([np.c_[poly, np.zeros(n)], np.c_[poly, np.ones(n)]])
        faces = [[0, 2, 1], [0, 3, 2], [0, 5, 3], [3, 5, 4]]  # bottom (outward -z)
        faces += [[n + 0, n + 1, n + 2], [n + 0, n + 2, n + 3], [n + 0, n + 3, n + 5], [n + 3, n + 4, n + 5]]
        for i in range(n):
            j = (i + 1) % n
            faces += [[i, j, n + j], [i, n + j, n + i]]
        verts, faces = np.array(verts), np.array(faces)
    else:
        verts, faces = l_shape.vertices, l_shape.faces
    mesh = trimesh.Trimesh(verts, faces, process=True)
    assert mesh.is_watertight and mesh.volume > 0 and not mesh.is_convex
    _write_obj(tmp_path / "dented.obj", mesh.vertices, mesh.faces)
    v, f = _cube()
    _write_obj(tmp_path / "good.obj", v, f)
    (tmp_path / PARTS_FILE).write_text("good good.obj 0 0 0\nbad dented.obj 1 0 0\n")
    with pytest.raises(ValueError, match="dented.obj.*not convex"):
        load_hull(tmp_path / PARTS_FILE)


def test_loader_places_parts_by_offset(tmp_path):
    v, f = _cube()
    _write_obj(tmp_path / "c.obj", v, f)
    (tmp_path / PARTS_FILE).write_text("# two cubes\na c.obj 0.5 0 0\nb c.obj -0.5 0 0.25\n")
    hull = load_hull(tmp_path)
    assert hull.volume == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(hull.parts[1].centroid, [-0.5, 0, 0.25], atol=1e-12)


def test_bad_parameters_and_parts_file(tmp_path):
    with pytest.raises(ValueError, match="stem_angle_deg"):
        HullParameters(stem_angle_deg=90.0)
    with pytest.raises(ValueError, match="bilge_chamfer"):
        HullParameters(bilge_chamfer=0.6)
    with pytest.raises(ValueError, match="not found"):
        load_hull(tmp_path)
    (tmp_path / PARTS_FILE).write_text("a missing.obj 0 0 0\n")
    with pytest.raises(ValueError, match="missing.obj"):
        load_hull(tmp_path)


def test_other_parameters_build_convex_parts():
    hull = build_hull_parts(HullParameters(stem_angle_deg=30.0, entrance_angle_deg=25.0))
    for part in hull.parts:
        mesh = trimesh.Trimesh(part.vertices, part.triangles, process=True)
        assert mesh.is_watertight and mesh.is_convex and mesh.volume > 0
