"""Overlap of convex polyhedra and half-space clipping against independent references:
scipy HalfspaceIntersection + ConvexHull, finite differences of the volume, closed forms, and
trimesh mass properties of the hull of the clipped points (trimesh's slice_plane(cap=True) needs
shapely, which is not installed)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

import dem_core
from dem_core.engine.geometry import pack_polyhedra
from dem_core.engine.overlap import (convex_overlap_kernel, halfspace_batch_kernel,
                                     halfspace_clip_kernel, make_batch_scratch, make_overlap_scratch,
                                     overlap_batch_kernel, separating_axis, separating_face)

VOLUME_RTOL = 1e-9
CENTROID_TOL = 1e-9  # relative to the bodies' size (~1 m here)


# ------------------------------------------------------------------ shapes and references

def random_polyhedron(rng, n=12):
    pts = rng.normal(size=(n, 3))
    return pts[ConvexHull(pts).vertices]


def prism(rng, n_edges=None, width=1.0, thickness=0.35):
    """Extruded convex polygon (rubble-like)."""
    n_edges = int(rng.integers(4, 9)) if n_edges is None else n_edges
    while True:
        ang = np.sort(rng.uniform(0, 2 * np.pi, n_edges))
        if np.max(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.9 * np.pi:
            break
    xy = 0.5 * width * np.c_[np.cos(ang), rng.uniform(0.6, 1.0) * np.sin(ang)]
    pts = np.vstack([np.c_[xy, np.full(n_edges, -thickness / 2)],
                     np.c_[xy, np.full(n_edges, thickness / 2)]])
    pts = pts[ConvexHull(pts).vertices]
    return pts - pts.mean(axis=0)


def box(lo, hi):
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])], dtype=float)


def random_rotation(rng):
    return Rotation.random(random_state=rng).as_matrix()


def scipy_intersection(a, b):
    """(volume, centroid) of conv(a) ∩ conv(b) from scipy; (0, None) when no interior."""
    hs = np.vstack([ConvexHull(a).equations, ConvexHull(b).equations])
    norm = np.linalg.norm(hs[:, :3], axis=1)
    # Chebyshev centre: an interior point for HalfspaceIntersection
    res = linprog(np.r_[0, 0, 0, -1], A_ub=np.c_[hs[:, :3], norm], b_ub=-hs[:, 3],
                  bounds=[(None, None)] * 3 + [(0, None)])
    if res.status != 0 or res.x[3] < 1e-7:
        return 0.0, None
    hull = ConvexHull(HalfspaceIntersection(hs, res.x[:3]).intersections)
    tri = hull.points[hull.simplices]
    o = res.x[:3]
    vol = np.abs(np.einsum("ij,ij->i", tri[:, 0] - o, np.cross(tri[:, 1] - o, tri[:, 2] - o)))
    centroid = ((tri.sum(axis=1) + o) / 4 * vol[:, None]).sum(axis=0) / vol.sum()
    return hull.volume, centroid


def batch_overlap(pairs, n_chunks=2):
    """Run overlap_batch_kernel on a list of (vertices_a, vertices_b) given in one frame."""
    geom = pack_polyhedra([v for pair in pairs for v in pair])
    n = len(pairs)
    pa = np.arange(0, 2 * n, 2, dtype=np.int64)
    out_v, out_c, out_n, out_a = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    overlap_batch_kernel(pa, pa + 1, (geom.vertices, geom.face_normal, geom.face_d,
                                      geom.face_offset, geom.loop_offset, geom.loop_vertex,
                                      geom.vert_offset),
                         make_batch_scratch(geom, n_chunks), (out_v, out_c, out_n, out_a))
    return out_v, out_c, out_n, out_a


def check_against_scipy(pairs, min_nonzero):
    volume, centroid, normal, area = batch_overlap(pairs)
    worst_v = worst_c = 0.0
    nonzero = 0
    for k, (a, b) in enumerate(pairs):
        ref_v, ref_c = scipy_intersection(a, b)
        if ref_v == 0.0:
            # scipy finds no interior point: our volume must be 0 or below its resolution
            assert volume[k] < 1e-12, (k, volume[k])
            continue
        nonzero += 1
        worst_v = max(worst_v, abs(volume[k] - ref_v) / ref_v)
        worst_c = max(worst_c, np.linalg.norm(centroid[k] - ref_c))
        if area[k] > 0:
            assert abs(np.linalg.norm(normal[k]) - 1.0) < 1e-12
    assert nonzero >= min_nonzero
    assert worst_v <= VOLUME_RTOL, worst_v
    assert worst_c <= CENTROID_TOL, worst_c
    return worst_v, worst_c


# ------------------------------------------------------------------ overlap vs scipy

def test_random_polyhedra_vs_scipy():
    rng = np.random.default_rng(11)
    pairs = [(random_polyhedron(rng), random_polyhedron(rng) + 1.4 * rng.normal(size=3))
             for _ in range(700)]
    check_against_scipy(pairs, min_nonzero=300)


def test_rubble_prisms_vs_scipy():
    rng = np.random.default_rng(12)
    pairs = []
    for _ in range(700):
        a = prism(rng) @ random_rotation(rng).T + rng.uniform(-20, 20, 3)  # away from origin
        b = prism(rng) @ random_rotation(rng).T + a.mean(axis=0) + 0.35 * rng.normal(size=3)
        pairs.append((a, b))
    check_against_scipy(pairs, min_nonzero=300)


def test_many_faces_multiword_masks_vs_scipy():
    """Bodies with > 64 faces (several 64-bit mask words), e.g. finely faceted hull parts."""
    rng = np.random.default_rng(22)

    def sphere_like(n):
        p = rng.normal(size=(n, 3))
        return p / np.linalg.norm(p, axis=1)[:, None]

    pairs = [(sphere_like(80), sphere_like(70) * 0.8 + 1.2 * rng.normal(size=3))
             for _ in range(40)]
    assert pack_polyhedra([pairs[0][0]]).max_faces > 128
    check_against_scipy(pairs, min_nonzero=10)


def test_nested_vs_scipy_and_closed_form():
    rng = np.random.default_rng(13)
    pairs = []
    for _ in range(100):
        big = 3.0 * random_polyhedron(rng, 20)
        small = 0.1 * random_polyhedron(rng) @ random_rotation(rng).T
        pairs.append((big, small) if rng.uniform() < 0.5 else (small, big))
    check_against_scipy(pairs, min_nonzero=100)
    volume, centroid, normal, area = batch_overlap(pairs)
    for k, (a, b) in enumerate(pairs):
        inner = a if np.ptp(a) < np.ptp(b) else b
        mesh = trimesh.convex.convex_hull(inner)
        assert abs(volume[k] - mesh.volume) <= 1e-12 * mesh.volume
        np.testing.assert_allclose(centroid[k], mesh.center_mass, atol=1e-12)
        # nested: no net A-side boundary, no gradient, no direction
        assert area[k] == 0.0 and np.all(normal[k] == 0.0)


def crossed_edges(rng, depth):
    """Box a with a ridge edge along x on top, box b with a ridge edge along y underneath,
    the edges crossing; b lowered by ``depth`` into a (edge-edge contact)."""
    rot_a = Rotation.from_euler("x", 45, degrees=True).as_matrix()
    rot_b = Rotation.from_euler("y", 45, degrees=True).as_matrix()
    a = box((-1, -0.5, -0.5), (1, 0.5, 0.5)) @ rot_a.T
    b = box((-0.5, -1, -0.5), (0.5, 1, 0.5)) @ rot_b.T
    top_a = a[:, 2].max()
    bottom_b = b[:, 2].min()
    b = b + np.array([0.0, 0.0, top_a - bottom_b - depth])
    common = random_rotation(rng)
    shift = rng.uniform(-3, 3, 3)
    return a @ common.T + shift, b @ common.T + shift


def test_edge_edge_vs_scipy_and_touching():
    rng = np.random.default_rng(14)
    pairs = [crossed_edges(rng, d) for d in rng.uniform(1e-3, 0.3, 100)]
    check_against_scipy(pairs, min_nonzero=100)
    # Closed form: two perpendicular 90° ridges, penetration d: top-d+|x| <= z <= top-|y|,
    # V = ∫∫ (d - |x| - |y|)+ dx dy = (2/3) d³.
    for d in (1e-3, 0.01, 0.1):
        a, b = crossed_edges(rng, d)
        assert abs(dem_core.overlap(a, b).volume - 2.0 / 3.0 * d ** 3) <= 1e-9 * d ** 3
    for _ in range(20):
        a, b = crossed_edges(rng, 0.0)
        res = dem_core.overlap(a, b)
        assert res.volume == 0.0 and res.area == 0.0


def test_face_face_coplanar_vs_scipy():
    """Stacked boxes overlapping slightly, side faces partly or fully coplanar, rotated."""
    rng = np.random.default_rng(15)
    pairs = []
    for _ in range(200):
        lo_a, hi_a = np.zeros(3), np.array([1.0, 1.0, 0.4])
        lo_b = np.array([rng.choice([0.0, rng.uniform(-0.5, 0.5)]),
                         rng.choice([0.0, rng.uniform(-0.5, 0.5)]), 0.4 - rng.uniform(0.001, 0.1)])
        size_b = np.array([rng.choice([1.0, rng.uniform(0.5, 1.5)]),
                           rng.choice([1.0, rng.uniform(0.5, 1.5)]), 0.4])
        rot = random_rotation(rng)
        shift = rng.uniform(-5, 5, 3)
        pairs.append((box(lo_a, hi_a) @ rot.T + shift, box(lo_b, lo_b + size_b) @ rot.T + shift))
    check_against_scipy(pairs, min_nonzero=200)


def test_touching_faces_and_apart_give_exactly_zero():
    rng = np.random.default_rng(16)
    for _ in range(50):
        rot = random_rotation(rng)
        shift = rng.uniform(-5, 5, 3)
        a = box((0, 0, 0), (1, 1, 0.4)) @ rot.T + shift
        b = box((rng.uniform(-.5, .5), rng.uniform(-.5, .5), 0.4),
                (1.3, 1.2, 0.8)) @ rot.T + shift
        res = dem_core.overlap(a, b)
        assert res.volume == 0.0 and res.area == 0.0 and np.all(res.normal == 0.0)
    pairs = []
    for _ in range(300):
        a, b = random_polyhedron(rng), random_polyhedron(rng)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        gap = (a @ direction).max() - (b @ direction).min() + rng.uniform(1e-9, 0.5)
        pairs.append((a, b + gap * direction))
    volume, centroid, normal, area = batch_overlap(pairs)
    assert np.all(volume == 0.0) and np.all(area == 0.0) and np.all(normal == 0.0)


def test_separating_face_only_for_separated_pairs_and_hint_first():
    """The cached separating plane of the engine's narrow phase: a face returned by
    separating_face really has the other body wholly on its outer side (checked on the raw
    vertices), such pairs have no common interior (scipy LP) and overlap exactly 0; pairs with an
    interior get -1; a still-valid hint is returned as is; edge-edge separation gives -1."""
    rng = np.random.default_rng(17)
    pairs = [(random_polyhedron(rng), random_polyhedron(rng) + 1.6 * rng.normal(size=3))
             for _ in range(400)]
    geom = pack_polyhedra([v for pair in pairs for v in pair])
    args = (geom.vertices, geom.face_normal, geom.face_d, geom.face_offset, geom.vert_offset)
    volume = batch_overlap(pairs)[0]
    found = 0
    for k, (a, b) in enumerate(pairs):
        f = separating_face(2 * k, 2 * k + 1, -1, *args)
        ref_v, _ = scipy_intersection(a, b)
        if f < 0:
            continue
        found += 1
        other = b if f < geom.face_offset[2 * k + 1] else a
        assert np.all(other @ geom.face_normal[f] - geom.face_d[f] >= 0.0)
        assert ref_v == 0.0 and volume[k] == 0.0
        # the hint is tested first and kept while it separates; a wrong hint is not trusted
        assert separating_face(2 * k, 2 * k + 1, f, *args) == f
    assert found >= 150
    for k in np.nonzero(volume > 0)[0]:
        for hint in (-1, geom.face_offset[2 * k], geom.face_offset[2 * k + 1]):
            assert separating_face(2 * k, 2 * k + 1, hint, *args) == -1
    # crossed ridges just apart along z: no face plane separates them, only the edge-edge axis
    a, b = crossed_edges(rng, -1e-3)
    g2 = pack_polyhedra([a, b])
    assert separating_face(0, 1, -1, g2.vertices, g2.face_normal, g2.face_d, g2.face_offset,
                           g2.vert_offset) == -1
    assert dem_core.overlap(a, b).volume == 0.0


def test_separating_axis_only_for_separated_pairs_and_exact_kernel_agrees():
    """The engine's cached separating axis for the pairs no face plane separates: a direction
    returned by separating_axis separates the raw vertices by more than the margin (numpy),
    such pairs have no common interior (scipy LP) and the exact kernel gives them exactly 0
    (so skipping it changes no result); pairs with an interior never get one, from any hint;
    a still-valid hint is returned as is; crossed ridges apart by 1e-5 to 0.1 m, where no face
    separates, always get one."""
    rng = np.random.default_rng(18)
    margin = 1e-6
    apart_ridges = [crossed_edges(rng, -g) for g in np.geomspace(1e-5, 0.1, 40)]
    pairs = ([(random_polyhedron(rng), random_polyhedron(rng) + 1.6 * rng.normal(size=3))
              for _ in range(300)] + apart_ridges
             + [crossed_edges(rng, d) for d in rng.uniform(1e-4, 0.3, 40)])
    geom = pack_polyhedra([v for pair in pairs for v in pair])
    volume, _, normal, area = batch_overlap(pairs)
    found = 0
    for k, (a, b) in enumerate(pairs):
        ia, ib = 2 * k, 2 * k + 1
        hints = [b.mean(axis=0) - a.mean(axis=0), np.zeros(3), rng.normal(size=3)]
        interior_checked = False
        for hint in hints:
            ok, *axis = separating_axis(ia, ib, *hint, geom.vertices, geom.vert_offset, margin)
            if not ok:
                assert axis == [0.0, 0.0, 0.0]
                continue
            d = np.array(axis)
            assert abs(np.linalg.norm(d) - 1.0) < 1e-12
            assert (a @ d).max() + margin < (b @ d).min()
            if not interior_checked:
                assert scipy_intersection(a, b)[0] == 0.0
                interior_checked = True
            assert volume[k] == 0.0 and area[k] == 0.0 and np.all(normal[k] == 0.0)
            again = separating_axis(ia, ib, *d, geom.vertices, geom.vert_offset, margin)
            assert again[0] and np.allclose(again[1:], d, rtol=0, atol=1e-15)
            found += 1
    assert found >= 300
    for a, b in apart_ridges:
        g2 = pack_polyhedra([a, b])
        assert separating_face(0, 1, -1, g2.vertices, g2.face_normal, g2.face_d,
                               g2.face_offset, g2.vert_offset) == -1
        assert separating_axis(0, 1, *(b.mean(axis=0) - a.mean(axis=0)), g2.vertices,
                               g2.vert_offset, margin)[0]


# ------------------------------------------------------------------ normal = -grad V, |grad| = A0

def numerical_gradient(a, b, h):
    grad = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        grad[k] = (dem_core.overlap(a, b + e).volume - dem_core.overlap(a, b - e).volume) / (2 * h)
    return grad


def test_normal_is_minus_volume_gradient_and_area_its_norm():
    rng = np.random.default_rng(17)
    checked = 0
    worst = 0.0
    while checked < 60:
        if checked % 2:
            a, b = random_polyhedron(rng), random_polyhedron(rng) + 1.2 * rng.normal(size=3)
        else:
            a = prism(rng) @ random_rotation(rng).T
            b = prism(rng) @ random_rotation(rng).T + 0.4 * rng.normal(size=3)
        res = dem_core.overlap(a, b)
        if res.volume < 1e-3:
            continue
        grad = numerical_gradient(a, b, 1e-6)
        worst = max(worst, np.linalg.norm(res.area * res.normal + grad) / res.area)
        assert abs(np.linalg.norm(grad) - res.area) <= 1e-6 * res.area
        # antisymmetry: the same contact seen from b
        rev = dem_core.overlap(b, a)
        np.testing.assert_allclose(rev.normal, -res.normal, atol=1e-12)
        assert abs(rev.area - res.area) <= 1e-12 * res.area
        assert abs(rev.volume - res.volume) <= 1e-12 * res.volume
        checked += 1
    assert worst <= 1e-6, worst


@pytest.mark.parametrize("b_lo, b_hi", [
    ((0.3, 0.0, 0.9), (1.3, 1.0, 1.9)),   # both y faces coplanar
    ((0.3, 0.2, 0.9), (1.3, 1.0, 1.9)),   # one y face coplanar
    ((0.0, 0.0, 0.9), (1.0, 1.0, 1.9)),   # all four side faces coplanar
])
def test_coplanar_normal_is_central_difference_gradient(b_lo, b_hi):
    """Coplanar shared faces: V is not differentiable there; the normal is the two-sided
    average (central difference), which also makes normal(a,b) = -normal(b,a)."""
    rng = np.random.default_rng(18)
    rot = random_rotation(rng)
    a = box((0, 0, 0), (1, 1, 1)) @ rot.T
    b = box(b_lo, b_hi) @ rot.T
    res = dem_core.overlap(a, b)
    # V has kinks at shared faces, so central differences carry an O(h) error (not O(h²))
    grad = numerical_gradient(a, b, 1e-7)
    np.testing.assert_allclose(res.area * res.normal, -grad, atol=1e-6)
    np.testing.assert_allclose(dem_core.overlap(b, a).normal, -res.normal, atol=1e-12)
    # closed form in the box frame: x face 0.1·(1-b_lo[1])... = overlap thickness × y-extent
    thick = 1.0 - b_lo[2]
    y_ext = 1.0 - b_lo[1]
    expect = np.array([thick * y_ext * (1.0 if b_lo[0] > 0 else 0.0),
                       0.5 * (1.0 - b_lo[0]) * thick * (1.0 if b_lo[1] > 0 else 0.0),
                       (1.0 - b_lo[0]) * y_ext])
    np.testing.assert_allclose(res.area * res.normal, rot @ expect, atol=1e-12)
    assert abs(res.volume - (1 - b_lo[0]) * y_ext * thick) <= 1e-12


def test_public_overlap_mapping_and_validation():
    a = box((0, 0, 0), (1, 1, 1))
    res = dem_core.overlap(a, a + 0.5)
    assert res["volume"] == res.volume and set(dict(res)) == {"volume", "centroid", "normal",
                                                                 "area"}
    assert abs(res.volume - 0.125) < 1e-15
    np.testing.assert_allclose(res.centroid, [0.75] * 3, atol=1e-15)
    np.testing.assert_allclose(res.normal, np.ones(3) / np.sqrt(3), atol=1e-15)
    assert abs(res.area - np.sqrt(3) * 0.25) < 1e-15
    with pytest.raises(ValueError, match="vertices_b"):
        dem_core.overlap(a, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="vertices_a"):
        dem_core.overlap(np.vstack([a, [[0.5, 0.5, 0.5]]]), a)


# ------------------------------------------------------------------ half-space clip

def clip(vertices, normal, d):
    geom = pack_polyhedra([vertices])
    poly = make_overlap_scratch(geom)[0]
    vol, cx, cy, cz, cut = halfspace_clip_kernel(
        0, np.asarray(normal, float), float(d), geom.vertices, geom.face_normal, geom.face_d,
        geom.face_offset, geom.loop_offset, geom.loop_vertex, geom.vert_offset, poly)
    return vol, np.array([cx, cy, cz]), cut


def test_halfspace_tilted_cube_closed_form():
    """Cube (side s, length L) turned 45° about y: a diamond section; plane z = c."""
    rng = np.random.default_rng(19)
    s, length = 0.6, 2.0
    half_diag = s / np.sqrt(2)
    cube = box((-s / 2, -length / 2, -s / 2), (s / 2, length / 2, s / 2))
    cube = cube @ Rotation.from_euler("y", 45, degrees=True).as_matrix().T
    for c in np.linspace(-0.9, 0.9, 7) * half_diag:
        top = half_diag - c  # height of the dry triangle above the plane
        if c >= 0:
            area_wet = s * s - top * top
            z_wet = (0.0 - (c + top / 3) * top * top) / area_wet
            width = 2 * top
        else:
            depth = half_diag + c  # wet triangle below the plane
            area_wet = depth * depth
            z_wet = -half_diag + 2 * depth / 3
            width = 2 * depth
        expect = (length * area_wet, np.array([0.0, 0.0, z_wet]), length * width)
        # the same configuration moved and turned rigidly (plane and body together)
        for _ in range(3):
            rot = random_rotation(rng)
            shift = rng.uniform(-10, 10, 3)
            n = rot @ [0, 0, 1.0]
            vol, cen, cut = clip(cube @ rot.T + shift, n, c + n @ shift)
            assert abs(vol - expect[0]) <= 1e-12 * expect[0]
            np.testing.assert_allclose(cen, rot @ expect[1] + shift, atol=1e-11)
            assert abs(cut - expect[2]) <= 1e-12 * expect[2]


def test_halfspace_box_and_triangular_prism_closed_form():
    a, b, c = 0.5, 0.8, 0.3
    for zc in (-0.1, 0.0, 0.12):
        vol, cen, cut = clip(box((-a / 2, -b / 2, zc - c / 2), (a / 2, b / 2, zc + c / 2)),
                             [0, 0, 1.0], 0.0)
        wet = c / 2 - zc
        assert abs(vol - a * b * wet) <= 1e-14
        np.testing.assert_allclose(cen, [0, 0, -wet / 2], atol=1e-14)
        assert abs(cut - a * b) <= 1e-14
    # triangular prism, apex down at z = -h, half-width w at z = 0 level of its top; water z <= -h/2
    w, h, length = 0.4, 0.3, 1.0
    tri = np.array([[-w, 0, 0], [w, 0, 0], [0, 0, -h]])
    pr = np.vstack([tri + [0, -length / 2, 0], tri + [0, length / 2, 0]])
    depth = h / 2
    vol, cen, cut = clip(pr, [0, 0, 1.0], -h + depth)
    wet_half_width = w * depth / h
    assert abs(vol - wet_half_width * depth * length) <= 1e-14
    np.testing.assert_allclose(cen, [0, 0, -h + 2 * depth / 3], atol=1e-14)
    assert abs(cut - 2 * wet_half_width * length) <= 1e-14
    # fully inside / outside
    vol, cen, cut = clip(pr, [0, 0, 1.0], 1.0)
    assert abs(vol - w * h * length) <= 1e-14 and cut == 0.0
    vol, cen, cut = clip(pr, [0, 0, 1.0], -h)
    assert vol == 0.0 and cut == 0.0 and np.all(cen == 0.0)


def clipped_hull_reference(vertices, n, d):
    """trimesh hull of (vertices with n·x <= d) ∪ (edge/plane crossings): the wet part of a
    convex body; its cap = the hull triangles lying in the plane."""
    hull = ConvexHull(vertices)
    dist = vertices @ n - d
    points = [vertices[dist <= 0]]
    for simplex in hull.simplices:
        for i, j in ((0, 1), (1, 2), (2, 0)):
            p, q = simplex[i], simplex[j]
            if (dist[p] < 0) != (dist[q] < 0):
                t = dist[p] / (dist[p] - dist[q])
                points.append((vertices[p] + t * (vertices[q] - vertices[p]))[None])
    wet = trimesh.convex.convex_hull(np.vstack(points))
    on_cap = np.abs(wet.triangles_center @ n - d) < 1e-12 * (1 + abs(d))
    on_cap &= wet.face_normals @ n > 0.999
    return wet, float(wet.area_faces[on_cap].sum())


def test_halfspace_vs_trimesh_hull_of_clipped_points():
    rng = np.random.default_rng(20)
    shapes = [random_polyhedron(rng, 15) for _ in range(40)] + [prism(rng) for _ in range(40)]
    for vertices in shapes:
        vertices = vertices @ random_rotation(rng).T + rng.uniform(-3, 3, 3)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        proj = vertices @ n
        d = rng.uniform(proj.min() + 0.05 * np.ptp(proj), proj.max() - 0.05 * np.ptp(proj))
        wet, cap_area = clipped_hull_reference(vertices, n, d)
        vol, cen, cut = clip(vertices, n, d)
        assert abs(vol - wet.volume) <= 1e-9 * wet.volume
        np.testing.assert_allclose(cen, wet.center_mass, atol=1e-9)
        assert abs(cut - cap_area) <= 1e-9 * cap_area


def test_halfspace_batch_buoyancy():
    rng = np.random.default_rng(21)
    shapes = [prism(rng, width=0.08, thickness=0.03) for _ in range(30)]
    geom = pack_polyhedra(shapes)
    offsets = rng.uniform(-0.03, 0.03, size=(30, 3))
    world = geom.vertices.copy()
    world_d = geom.face_d.copy()
    for k in range(30):
        world[geom.vert_offset[k]:geom.vert_offset[k + 1]] += offsets[k]
        f0, f1 = geom.face_offset[k], geom.face_offset[k + 1]
        world_d[f0:f1] += geom.face_normal[f0:f1] @ offsets[k]
    bodies = np.arange(30, dtype=np.int64)
    out_v, out_c, out_a = np.zeros(30), np.zeros((30, 3)), np.zeros(30)
    poly_c = make_batch_scratch(geom, 2)[0]
    halfspace_batch_kernel(bodies, np.array([0, 0, 1.0]), 0.0,
                           (world, geom.face_normal, world_d, geom.face_offset, geom.loop_offset,
                            geom.loop_vertex, geom.vert_offset),
                           poly_c, out_v, out_c, out_a)
    for k in range(30):
        # flat prism: wet volume = section area × wet thickness
        section = ConvexHull(shapes[k][:, :2]).volume
        z = shapes[k][:, 2] + offsets[k, 2]
        wet = np.clip(-z.min(), 0.0, np.ptp(z))
        assert abs(out_v[k] - section * wet) <= 1e-12 * section * np.ptp(z)
        expect_cut = section if z.min() < 0 < z.max() else 0.0
        assert abs(out_a[k] - expect_cut) <= 1e-12 * section
