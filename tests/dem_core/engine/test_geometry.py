"""pack_polyhedra layout and the world-frame refresh, against scipy/trimesh references."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from dem_core.engine.geometry import pack_polyhedra, update_world_geometry
from dem_core.engine.quaternion import quat_rotate, quat_rotate_into, quat_to_matrix


def prism_vertices(n_edges, radius=0.04, thickness=0.03):
    ang = np.linspace(0, 2 * np.pi, n_edges, endpoint=False) + 0.1
    xy = radius * np.c_[np.cos(ang), 0.8 * np.sin(ang)]
    return np.vstack([np.c_[xy, np.full(n_edges, -thickness / 2)],
                      np.c_[xy, np.full(n_edges, thickness / 2)]])


def shapes():
    rng = np.random.default_rng(3)
    cloud = rng.normal(size=(40, 3))
    box = np.array([[x, y, z] for x in (-1, 1) for y in (-.5, .5) for z in (-.2, .2)])
    return [box, prism_vertices(4), prism_vertices(6), prism_vertices(8),
            cloud[ConvexHull(cloud).vertices]]


def test_faces_merged_outward_ccw_and_consistent():
    geom = pack_polyhedra(shapes())
    assert geom.n_bodies == 5
    assert list(np.diff(geom.face_offset)[:4]) == [6, 6, 8, 10]  # box, k-prisms: k + 2 faces
    assert list(np.diff(geom.vert_offset)[:4]) == [8, 8, 12, 16]
    for body, pts in enumerate(shapes()):
        v0, v1 = geom.vert_offset[body], geom.vert_offset[body + 1]
        verts = geom.vertices[v0:v1]
        hull = ConvexHull(pts)
        np.testing.assert_allclose(np.sort(verts, axis=0), np.sort(pts[hull.vertices], axis=0))
        assert geom.bounding_radius[body] == pytest.approx(np.linalg.norm(verts, axis=1).max())
        for f in range(geom.face_offset[body], geom.face_offset[body + 1]):
            n, d = geom.face_normal[f], geom.face_d[f]
            loop = geom.loop_vertex[geom.loop_offset[f]:geom.loop_offset[f + 1]]
            assert np.all((loop >= v0) & (loop < v1))
            assert abs(np.linalg.norm(n) - 1) < 1e-14
            assert np.all(verts @ n - d <= 1e-12)  # interior n·x <= d
            np.testing.assert_allclose(geom.vertices[loop] @ n, d, atol=1e-12)
            # CCW seen from outside: each corner turns about +n (convex, no collinear runs)
            p = geom.vertices[loop]
            turn = np.cross(np.roll(p, -1, 0) - p, np.roll(p, -2, 0) - np.roll(p, -1, 0)) @ n
            assert np.all(turn > 0)
        # triangles: closed, outward, same volume and area as scipy's hull
        tris = geom.triangles[geom.tri_offset[body]:geom.tri_offset[body + 1]] - v0
        mesh = trimesh.Trimesh(verts, tris, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(hull.volume, rel=1e-12)
        assert mesh.area == pytest.approx(hull.area, rel=1e-12)


def fibonacci_sphere(n, radius=0.5):
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    return radius * np.c_[np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar),
                          np.cos(polar)]


def test_a_10000_vertex_convex_body_builds_with_its_euler_count_and_bounded_memory():
    """Issue 33: _hull_faces compared every hull triangle with every other (O(faces^2)) and
    every point with every facet plane at once (points x facets: 10 000 x 20 000 doubles =
    1.6 GB): a 10 000-vertex body took a minute and GB. Now: a k-d tree of the facet normals
    and blocked checks. Expectations from the geometry itself: a sphere's points in general
    position are all vertices, its hull has 2n - 4 triangles (Euler) and trimesh's volume; a
    finely gridded box (9 602 points, most inside its faces) is 8 vertices and 6 faces; a point
    inside the fine sphere is still found. The build time against n is a benchmark
    (benchmarks/hull_build.py), not a check here."""
    import tracemalloc
    pts = fibonacci_sphere(10_000)
    geom = pack_polyhedra([pts])
    tracemalloc.start()     # (slows numpy-heavy Python ten-fold: a smaller body)
    pack_polyhedra([fibonacci_sphere(3_000)])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 40e6, peak      # the points x facets matrix alone was 3000 x 5996 x 8 B
    assert geom.vert_offset[-1] == 10_000 and geom.face_offset[-1] == 2 * 10_000 - 4
    assert geom.max_face_vertices == 3
    mesh = trimesh.Trimesh(geom.vertices, geom.triangles, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(trimesh.convex.convex_hull(pts).volume, rel=1e-12)
    assert np.all(np.einsum("ij,ij->i", geom.face_normal,
                            geom.vertices[geom.triangles[:, 0]]) > 0)       # outward
    g = np.linspace(-1.0, 1.0, 41)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    one = np.ones_like(u)
    grid = np.unique(np.concatenate([np.c_[u, v, s * one] for s in (-1, 1)]
                                    + [np.c_[u, s * one, v] for s in (-1, 1)]
                                    + [np.c_[s * one, u, v] for s in (-1, 1)]), axis=0)
    box = pack_polyhedra([grid])
    assert len(grid) == 9602 and box.vert_offset[-1] == 8 and box.face_offset[-1] == 6
    np.testing.assert_allclose(np.abs(box.face_normal).sum(axis=1), 1.0)
    np.testing.assert_allclose(box.face_d, 1.0)
    with pytest.raises(ValueError, match=r"not convex — point 10000 lies 0.25 m inside"):
        pack_polyhedra([np.r_[pts, [[0.0, 0.0, 0.25]]]])


@pytest.mark.parametrize("bad, match", [
    ([np.zeros((3, 3))], "k >= 4"),
    ([np.r_[prism_vertices(6), [[0.0, 0.0, 0.0]]]], "not convex"),
    ([np.c_[np.random.default_rng(0).normal(size=(10, 2)), np.zeros(10)]], "degenerate"),
    ([np.full((5, 3), np.nan)], "finite"),
    ([], "at least one"),
])
def test_bad_input_raises(bad, match):
    with pytest.raises(ValueError, match=match):
        pack_polyhedra(bad)


def test_world_refresh_and_quaternions_match_scipy_rotation():
    rng = np.random.default_rng(4)
    geom = pack_polyhedra(shapes())
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    pos = rng.uniform(-10, 10, size=(5, 3))
    wv, wn, wd, aabb = geom.world_arrays()
    update_world_geometry(np.arange(5), pos, q, geom.vert_offset, geom.vertices, geom.face_offset,
                          geom.face_normal, geom.face_d, wv, wn, wd, aabb)
    out = np.zeros(3)
    for body in range(5):
        rot = Rotation.from_quat(q[body], scalar_first=True).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(q[body]), rot, atol=1e-15)
        v = rng.normal(size=3)
        np.testing.assert_allclose(quat_rotate(q[body], v), rot @ v, atol=1e-14)
        quat_rotate_into(q[body], v, out)
        np.testing.assert_allclose(out, rot @ v, atol=1e-14)
        v0, v1 = geom.vert_offset[body], geom.vert_offset[body + 1]
        expect = geom.vertices[v0:v1] @ rot.T + pos[body]
        np.testing.assert_allclose(wv[v0:v1], expect, atol=1e-13)
        np.testing.assert_allclose(aabb[body], np.r_[expect.min(0), expect.max(0)], atol=1e-13)
        for f in range(geom.face_offset[body], geom.face_offset[body + 1]):
            np.testing.assert_allclose(wn[f], rot @ geom.face_normal[f], atol=1e-15)
            loop = geom.loop_vertex[geom.loop_offset[f]:geom.loop_offset[f + 1]]
            np.testing.assert_allclose(wv[loop] @ wn[f], wd[f], atol=1e-12)
