"""Broad phase: the cell list and sweep and prune find exactly the O(B^2) reference pairs."""
import numpy as np

from dem_core.engine.broadphase import (SweepAndPrune, brute_force_pairs, grid_pairs, needs_rebuild,
                                        sweep_and_prune_pairs)


def _random_boxes(n, seed, n_large=0):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(0.0, 1.0, (n, 3)) * np.array([1.0, 0.6, 0.3])
    half = rng.uniform(0.01, 0.05, (n, 3))
    half[:n_large] = rng.uniform(0.2, 0.5, (n_large, 3))  # structures bigger than a cell
    return np.hstack([centre - half, centre + half])


def _as_set(pa, pb):
    return set(zip(pa.tolist(), pb.tolist()))


def test_grid_and_sap_match_brute_force_with_large_and_passive_bodies():
    aabb = _random_boxes(400, seed=1, n_large=3)
    passive = np.zeros(400, dtype=np.bool_)
    passive[:3] = True  # the large ones are kinematic structure parts: no pairs among them
    passive[10] = True
    ref_a, ref_b = brute_force_pairs(aabb, passive)
    assert len(ref_a) > 400  # the case is dense enough to mean something
    for pa, pb in (grid_pairs(aabb, passive), sweep_and_prune_pairs(aabb, passive)[:2]):
        assert np.all(pa < pb)
        keys = pa * 400 + pb
        assert np.all(np.diff(keys) > 0)  # sorted, no duplicates
        assert _as_set(pa, pb) == _as_set(ref_a, ref_b)
    assert not any(passive[i] and passive[j] for i, j in zip(ref_a, ref_b))


def test_sap_temporal_coherence_tracks_moving_boxes():
    sap = SweepAndPrune()
    passive = np.zeros(300, dtype=np.bool_)
    aabb = _random_boxes(300, seed=2)
    rng = np.random.default_rng(3)
    for _ in range(4):
        shift = rng.normal(0.0, 0.01, (300, 3))
        aabb = aabb + np.hstack([shift, shift])
        pa, pb = sap(aabb, passive)
        ra, rb = brute_force_pairs(aabb, passive)
        assert np.array_equal(pa, ra) and np.array_equal(pb, rb)


def test_needs_rebuild_bounds_vertex_motion():
    pos = np.zeros((2, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    radius = np.array([0.1, 0.1])
    both = np.arange(2)
    moved = pos.copy()
    moved[1, 0] = 0.004
    assert not needs_rebuild(both, moved, q, pos, q, radius, 0.005)
    moved[1, 0] = 0.006
    assert needs_rebuild(both, moved, q, pos, q, radius, 0.005)
    assert not needs_rebuild(both[:1], moved, q, pos, q, radius, 0.005)  # only listed bodies
    turned = q.copy()
    angle = 0.06  # r * angle = 0.006 m > margin
    turned[0] = [np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)]
    assert needs_rebuild(both, pos, turned, pos, q, radius, 0.005)
