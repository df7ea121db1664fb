"""Mass properties (source study §3.5) against closed forms and trimesh."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

import dem_core

REL = 1e-9  # SPEC §2: <= 1e-9 relative to trimesh


def _box_mesh(a, b, c, centre):
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    vertices = corners * [a, b, c] + centre
    # quads, counter-clockwise seen from outside; index = 4 ix + 2 iy + iz
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return vertices, quads


def _outward_hull(points):
    hull = ConvexHull(points)
    interior = points[hull.vertices].mean(axis=0)
    faces = hull.simplices.copy()
    p0, p1, p2 = (points[faces[:, i]] for i in range(3))
    inward = np.einsum("ij,ij->i", np.cross(p1 - p0, p2 - p0), p0 - interior) < 0
    faces[inward] = faces[inward][:, ::-1]
    return faces


def _assert_matches_trimesh(vertices, faces, props):
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    size = np.ptp(vertices, axis=0).max()
    assert props.volume == pytest.approx(mesh.volume, rel=REL, abs=0)
    assert np.abs(props.centroid - mesh.center_mass).max() <= REL * size
    scale = np.abs(mesh.moment_inertia).max()
    assert np.abs(props.inertia - mesh.moment_inertia).max() <= REL * scale
    assert props.area == pytest.approx(mesh.area, rel=REL, abs=0)
    return (abs(props.volume / mesh.volume - 1),
            np.abs(props.inertia - mesh.moment_inertia).max() / scale)


def test_box_closed_form_with_density_and_quad_faces():
    a, b, c, rho = 0.3, 0.7, 0.11, 917.0
    centre = np.array([1.5, -2.0, 0.25])
    vertices, quads = _box_mesh(a, b, c, centre)
    props = dem_core.mass_properties(vertices, quads, density=rho)
    mass = rho * a * b * c
    assert props.volume == pytest.approx(a * b * c, rel=1e-13)
    assert props.mass == pytest.approx(mass, rel=1e-13)
    assert np.allclose(props.centroid, centre, rtol=0, atol=1e-14)
    expected = np.diag([mass * (b * b + c * c), mass * (a * a + c * c), mass * (a * a + b * b)]) / 12
    assert np.allclose(props.inertia, expected, rtol=0, atol=1e-13 * expected.max())
    assert props.area == pytest.approx(2 * (a * b + b * c + a * c), rel=1e-13)


@pytest.mark.parametrize("k", [3, 4, 5, 6, 8])
def test_rotated_regular_prism_closed_form(k):
    radius, height = 0.05, 0.02
    angles = 2 * np.pi * np.arange(k) / k
    ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])
    local = np.vstack([np.column_stack([ring, np.full(k, -height / 2)]),
                       np.column_stack([ring, np.full(k, height / 2)])])
    rotation = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    shift = np.array([0.2, 0.1, -0.4])
    vertices = local @ rotation.T + shift
    bottom = list(range(k - 1, -1, -1))
    top = list(range(k, 2 * k))
    sides = [[i, (i + 1) % k, k + (i + 1) % k, k + i] for i in range(k)]
    props = dem_core.mass_properties(vertices, [bottom, top] + sides)

    polygon_area = 0.5 * k * radius**2 * np.sin(2 * np.pi / k)
    # polar second moment of the regular polygon about its centre (sum of k triangles)
    polar = polygon_area * radius**2 * (2 + np.cos(2 * np.pi / k)) / 6
    volume = polygon_area * height
    izz = height * polar
    ixx = height * polar / 2 + volume * height**2 / 12
    expected = rotation @ np.diag([ixx, ixx, izz]) @ rotation.T
    side = 2 * radius * np.sin(np.pi / k)
    assert props.volume == pytest.approx(volume, rel=1e-13)
    assert np.allclose(props.centroid, shift, rtol=0, atol=1e-15)
    assert np.allclose(props.inertia, expected, rtol=0, atol=1e-12 * izz)
    assert props.area == pytest.approx(2 * polygon_area + k * side * height, rel=1e-13)


def test_random_convex_hulls_match_trimesh():
    rng = np.random.default_rng(12345)
    worst = 0.0
    for trial in range(40):
        n_points = rng.integers(4, 60)
        scale = 10.0 ** rng.uniform(-3, 1)
        offset = rng.normal(size=3) * scale * 3
        points = rng.normal(size=(n_points, 3)) * rng.uniform(0.2, 2.0, size=3) * scale + offset
        faces = _outward_hull(points)
        used = np.unique(faces)
        remap = np.full(n_points, -1)
        remap[used] = np.arange(len(used))
        vertices, faces = points[used], remap[faces]
        props = dem_core.mass_properties(vertices, faces)
        worst = max(worst, *_assert_matches_trimesh(vertices, faces, props))
    assert worst <= REL


def test_generated_pieces_match_trimesh():
    """Every generated piece shape: volume, centroid (= origin), inertia, area."""
    polygons = dem_core.generate_rubble(300, 0.02, seed=7)
    boxes = dem_core.generate_rubble(30, 0.5, shape="box", seed=7, box_length=1.2, box_width=0.8)
    assert set(polygons.n_edges) == {4, 5, 6, 7, 8}
    for rubble in (polygons, boxes):
        for piece in rubble:
            mesh = trimesh.Trimesh(vertices=piece.vertices, faces=piece.faces, process=False)
            assert mesh.is_watertight and mesh.is_winding_consistent
            assert piece.volume == pytest.approx(mesh.volume, rel=REL, abs=0)
            assert np.abs(mesh.center_mass).max() <= REL * piece.aabb.max()
            scale = np.abs(mesh.moment_inertia).max()
            assert np.abs(piece.inertia - mesh.moment_inertia).max() <= REL * scale
            assert piece.area == pytest.approx(mesh.area, rel=REL, abs=0)
            single = dem_core.mass_properties(piece.vertices, piece.faces, density=917.0)
            assert single.mass == pytest.approx(917.0 * mesh.volume, rel=REL)
            assert np.abs(single.inertia - 917.0 * mesh.moment_inertia).max() <= REL * 917.0 * scale


def test_invalid_input_names_the_parameter():
    vertices, quads = _box_mesh(1.0, 1.0, 1.0, np.zeros(3))
    with pytest.raises(ValueError, match="density"):
        dem_core.mass_properties(vertices, quads, density=0.0)
    with pytest.raises(ValueError, match="density"):
        dem_core.mass_properties(vertices, quads, density=float("nan"))
    with pytest.raises(ValueError, match="faces"):  # inward orientation
        dem_core.mass_properties(vertices, [q[::-1] for q in quads])
    with pytest.raises(ValueError, match="faces"):  # open surface
        dem_core.mass_properties(vertices, quads[:-1])
    with pytest.raises(ValueError, match="faces"):  # index out of range
        dem_core.mass_properties(vertices, quads[:-1] + [[0, 1, 2, 99]])
    with pytest.raises(ValueError, match="vertices"):
        dem_core.mass_properties(np.full((8, 3), np.nan), quads)
    with pytest.raises(ValueError, match="vertices"):
        dem_core.mass_properties(np.zeros((8, 2)), quads)
