"""Rubble generation (source study §3.3-3.4) against scipy's distributions and geometry checks."""
import numpy as np
import pytest
from scipy import stats
from scipy.spatial import ConvexHull

import dem_core

WIDTH_AB = (6.22, 72.09)  # Table 3
LENGTH_AB = (6.47, 73.89)  # Table 2 ("height" of the AABB)
EDGES_AB = (14.16, 12.23)  # Table 4
N_RIDGE = 1225  # pieces measured in the source study (Table 1)
SEEDS = (0, 1, 2, 3)
ALPHA = 1e-3


def _edge_probabilities(a, b, lo=4, hi=8, scale=10.0):
    """P(clamp(round(scale * X), lo, hi) = k), X ~ Beta(a, b), from the CDF at k +- 1/2."""
    edges = np.arange(lo, hi + 1)
    upper = np.append(stats.beta.cdf((edges[:-1] + 0.5) / scale, a, b), 1.0)
    lower = np.insert(upper[:-1], 0, 0.0)
    return edges, upper - lower


@pytest.fixture(scope="module")
def ridges():
    return {seed: dem_core.generate_rubble(N_RIDGE, 0.02, seed=seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def large():
    return dem_core.generate_rubble(100_000, 0.02, seed=2024)


def test_width_and_length_follow_the_beta_distributions(ridges, large):
    for rubble in list(ridges.values()) + [large]:
        extent = np.array([np.ptp(v, axis=0) for v in rubble.vertices[:N_RIDGE]])
        for column, (a, b) in ((0, WIDTH_AB), (1, LENGTH_AB)):
            p_sampled = stats.kstest(rubble.aabb[:, column], stats.beta(a, b).cdf).pvalue
            p_geometry = stats.kstest(extent[:, column], stats.beta(a, b).cdf).pvalue
            assert p_sampled > ALPHA and p_geometry > ALPHA


def test_edge_counts_follow_the_rounded_clamped_beta(ridges, large):
    edges, probabilities = _edge_probabilities(*EDGES_AB)
    for rubble in list(ridges.values()) + [large]:
        assert rubble.n_edges.min() >= 4 and rubble.n_edges.max() <= 8
        observed = np.array([(rubble.n_edges == k).sum() for k in edges])
        expected = probabilities * len(rubble)
        assert expected.min() >= 5  # chi-square validity
        assert stats.chisquare(observed, expected).pvalue > ALPHA


def test_sample_statistics_against_table_5(ridges, large):
    # Large sample vs the distributions' own median and mean (SPEC §2: means 0.0794/0.0805 m,
    # medians 0.0759/0.0770 m).
    for column, (a, b) in ((0, WIDTH_AB), (1, LENGTH_AB)):
        dist = stats.beta(a, b)
        assert np.median(large.aabb[:, column]) == pytest.approx(dist.median(), rel=0.005)
        assert np.mean(large.aabb[:, column]) == pytest.approx(dist.mean(), rel=0.005)
    assert stats.beta(*WIDTH_AB).mean() == pytest.approx(0.0794, abs=5e-5)
    assert stats.beta(*LENGTH_AB).mean() == pytest.approx(0.0805, abs=5e-5)
    assert stats.beta(*WIDTH_AB).median() == pytest.approx(0.0759, abs=5e-5)
    assert stats.beta(*LENGTH_AB).median() == pytest.approx(0.0770, abs=5e-5)
    # Table 5 "algorithm" row (0.079 m, 0.079 m, 5.43 edges) came from one 1225-piece sample:
    # our 1225-piece ridges' means must lie within 4 standard errors of it.
    edges, probabilities = _edge_probabilities(*EDGES_AB)
    edge_sd = np.sqrt(np.sum(probabilities * edges**2) - np.sum(probabilities * edges) ** 2)
    for rubble in ridges.values():
        for column, (a, b) in ((0, WIDTH_AB), (1, LENGTH_AB)):
            se = stats.beta(a, b).std() / np.sqrt(N_RIDGE)
            assert abs(rubble.aabb[:, column].mean() - 0.079) < 4 * se + 0.0005  # 0.079 is rounded
        assert abs(rubble.n_edges.mean() - 5.43) < 4 * edge_sd / np.sqrt(N_RIDGE)


def _assert_convex_prisms(rubble, thickness=None):
    for piece in rubble:
        k = piece.n_edges
        assert piece.vertices.shape == (2 * k, 3)
        assert piece.faces.shape == (4 * k - 4, 3)
        hull = ConvexHull(piece.vertices)
        assert sorted(hull.vertices) == list(range(2 * k))  # every vertex is extreme
        assert np.isclose(hull.volume, piece.volume, rtol=1e-12)
        assert np.isclose(hull.area, piece.area, rtol=1e-12)
        # polygon in the xy plane: exactly k strictly convex corners
        assert len(ConvexHull(piece.vertices[:, :2]).vertices) == k
        tri = piece.vertices[piece.faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        centroid = np.zeros(3)  # body frame: centroid at the origin
        assert np.all(np.einsum("ij,ij->i", normal, tri.mean(axis=1) - centroid) > 0)
        # the origin really is the centroid (first moment of the hull's tetrahedra vanishes)
        tet = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6
        first_moment = (tet[:, None] * tri.sum(axis=1) / 4).sum(axis=0)
        assert np.abs(first_moment).max() <= 1e-14 * piece.volume * piece.aabb.max()
        size = piece.aabb.max()
        assert np.allclose(np.ptp(piece.vertices, axis=0), piece.aabb, rtol=0, atol=4e-16 * size)
        if thickness is not None:
            assert piece.aabb[2] == thickness


def test_pieces_are_convex_with_the_sampled_aabb(ridges):
    _assert_convex_prisms(ridges[0], thickness=0.02)
    assert set(ridges[0].n_edges) == {4, 5, 6, 7, 8}


def test_quadrilateral_area_fraction(large):
    """§3.4.2: one point per quadrant -> area (1 + (y3-y1)(x2-x4))/2 of the box: >= 1/2, mean 5/8."""
    fraction = large.volume / np.prod(large.aabb, axis=1)
    quads = fraction[large.n_edges == 4]
    assert quads.min() >= 0.5
    assert abs(quads.mean() - 0.625) < 4 * quads.std() / np.sqrt(len(quads))
    assert np.all(fraction < 1.0)
    # every extra vertex adds area
    means = [fraction[large.n_edges == k].mean() for k in range(4, 9)]
    assert np.all(np.diff(means) > 0)


def test_unrestricted_vertex_placement_stays_convex():
    _assert_convex_prisms(dem_core.generate_rubble(400, 0.03, seed=5, vertex_margin=0.0), 0.03)


def test_flat_arrays_match_pieces(ridges):
    rubble = ridges[1]
    assert rubble.vert_offset[-1] == len(rubble.flat_vertices)
    assert rubble.face_offset[-1] == len(rubble.flat_faces)
    assert np.array_equal(np.diff(rubble.vert_offset), 2 * rubble.n_edges)
    for i in (0, 17, N_RIDGE - 1):
        v0, v1 = rubble.vert_offset[i], rubble.vert_offset[i + 1]
        f0, f1 = rubble.face_offset[i], rubble.face_offset[i + 1]
        assert np.array_equal(rubble.flat_vertices[v0:v1], rubble.vertices[i])
        assert np.array_equal(rubble.flat_faces[f0:f1] - v0, rubble.faces[i])
        assert np.array_equal(rubble[i].faces, rubble.faces[i])
        assert rubble[i].volume == rubble.volume[i]
    assert len(rubble.pieces) == len(rubble) == N_RIDGE
    assert dem_core.generate_rubble(0, 0.02).flat_vertices.shape == (0, 3)


def test_box_shape_variations():
    length, width, thickness = 0.12, 0.07, 0.03
    rubble = dem_core.generate_rubble(3000, thickness, shape="box", seed=3,
                                      box_length=length, box_width=width)
    assert np.all(rubble.n_edges == 4)
    # x width +-10 %, y length +-50 %, z thickness +-5 %, uniform
    for column, nominal, spread in ((0, width, 0.1), (1, length, 0.5), (2, thickness, 0.05)):
        dist = stats.uniform(nominal * (1 - spread), 2 * spread * nominal)
        assert stats.kstest(rubble.aabb[:, column], dist.cdf).pvalue > ALPHA
    assert np.allclose(rubble.volume, np.prod(rubble.aabb, axis=1), rtol=1e-13)
    for piece in rubble.pieces[:50]:
        assert np.allclose(np.ptp(piece.vertices, axis=0), piece.aabb, rtol=1e-15, atol=0)


def test_parameter_overrides():
    rubble = dem_core.generate_rubble(2000, 0.01, seed=9, width_beta=(2.0, 20.0),
                                      edges_beta=(2.0, 2.0), edge_range=(5, 7))
    assert stats.kstest(rubble.aabb[:, 0], stats.beta(2.0, 20.0).cdf).pvalue > ALPHA
    edges, probabilities = _edge_probabilities(2.0, 2.0, lo=5, hi=7)
    observed = np.array([(rubble.n_edges == k).sum() for k in edges])
    assert observed.sum() == 2000
    assert stats.chisquare(observed, probabilities * 2000).pvalue > ALPHA


def test_seed_reproduces_the_ridge():
    fields = ("n_edges", "aabb", "vert_offset", "flat_vertices", "face_offset", "flat_faces",
              "volume", "area", "inertia")
    for shape in ("polygon", "box"):
        a = dem_core.generate_rubble(200, 0.02, shape=shape, seed=11)
        b = dem_core.generate_rubble(200, 0.02, shape=shape, seed=11)
        c = dem_core.generate_rubble(200, 0.02, shape=shape, seed=12)
        for name in fields:
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert not np.array_equal(a.aabb, c.aabb)
        assert not np.array_equal(a.volume, c.volume)


@pytest.mark.parametrize("kwargs, name", [
    (dict(n=-1), "n"),
    (dict(n=2.5), "n"),
    (dict(n=True), "n"),
    (dict(thickness=0.0), "thickness"),
    (dict(thickness=-0.02), "thickness"),
    (dict(thickness=float("nan")), "thickness"),
    (dict(thickness=float("inf")), "thickness"),
    (dict(shape="sphere"), "shape"),
    (dict(seed=-3), "seed"),
    (dict(width_beta=(0.0, 72.09)), "width_beta"),
    (dict(length_beta=(6.47, float("nan"))), "length_beta"),
    (dict(edges_beta=(-1.0, 12.23)), "edges_beta"),
    (dict(edges_beta=3.0), "edges_beta"),
    (dict(edges_scale=0.0), "edges_scale"),
    (dict(edge_range=(3, 8)), "edge_range"),
    (dict(edge_range=(6, 5)), "edge_range"),
    (dict(vertex_margin=0.5), "vertex_margin"),
    (dict(colour="blue"), "colour"),
    (dict(box_length=0.1), "box_length"),  # a box parameter with the polygon shape
    (dict(shape="box", box_width=0.0), "box_width"),
    (dict(shape="box", box_length_variation=1.0), "box_length_variation"),
    (dict(shape="box", width_beta=(1.0, 1.0)), "width_beta"),
])
def test_bad_input_raises_value_error_naming_the_parameter(kwargs, name):
    args = dict(n=10, thickness=0.02)
    args.update(kwargs)
    n, thickness = args.pop("n"), args.pop("thickness")
    with pytest.raises(ValueError, match=name):
        dem_core.generate_rubble(n, thickness, **args)
