"""Pairs per second of dem_core.engine.overlap.overlap_batch_kernel on rubble-like prism pairs.

Usage: NUMBA_NUM_THREADS=2 python benchmarks/overlap_speed.py [--pairs N] [--repeat R]

Rubble-like bodies: convex 6-8 edge polygons (~0.08 m across) extruded to 0.03 m, random
orientation; each pair is placed along a random direction at the separation where the overlap
is ~1 % of a body's volume (bisection). Prints pairs/s and µs/pair, 1 and 2 threads, for the
overlapping pairs and for a broad-phase-like mix (half the pairs AABB-close but apart).
"""
from __future__ import annotations

import argparse
import time

import numba as nb
import numpy as np
from scipy.spatial import ConvexHull

from dem_core.engine.geometry import pack_polyhedra, update_world_geometry
from dem_core.engine.overlap import (convex_overlap_kernel, make_batch_scratch, make_overlap_scratch,
                                     overlap_batch_kernel)


def rubble_prism(rng, n_edges, width=0.08, thickness=0.03):
    angles = np.sort(rng.uniform(0, 2 * np.pi, n_edges))
    while np.max(np.diff(np.r_[angles, angles[0] + 2 * np.pi])) > np.pi * 0.9:
        angles = np.sort(rng.uniform(0, 2 * np.pi, n_edges))
    ax, ay = 0.5 * width * rng.uniform(0.7, 1.0, 2)
    xy = np.c_[ax * np.cos(angles), ay * np.sin(angles)]
    pts = np.vstack([np.c_[xy, np.full(n_edges, -thickness / 2)],
                     np.c_[xy, np.full(n_edges, thickness / 2)]])
    pts = pts[ConvexHull(pts).vertices]
    return pts - pts.mean(axis=0)


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def build_scene(n_pairs, seed=0, overlap_fraction=0.01, apart_fraction=0.0):
    rng = np.random.default_rng(seed)
    shapes = [rubble_prism(rng, int(rng.integers(6, 9))) for _ in range(2 * n_pairs)]
    geom = pack_polyhedra(shapes)
    volumes = np.array([ConvexHull(s).volume for s in shapes])
    quat = random_quaternions(rng, 2 * n_pairs)
    pos = np.zeros((2 * n_pairs, 3))
    pos[0::2] = rng.uniform(-5, 5, size=(n_pairs, 3))  # world coordinates away from the origin
    pos[1::2] = pos[0::2]
    wv, wn, wd, aabb = geom.world_arrays()
    scratch = make_overlap_scratch(geom)
    direction = rng.normal(size=(n_pairs, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]

    update_world_geometry(np.arange(geom.n_bodies), pos, quat, geom.vert_offset, geom.vertices,
                          geom.face_offset, geom.face_normal, geom.face_d, wv, wn, wd, aabb)

    def place(p, s):
        """Move body 2p+1 to pos[2p] + s·direction[p] (only its rows of the world arrays)."""
        b = 2 * p + 1
        shift = (pos[2 * p] + s * direction[p]) - pos[b]
        pos[b] += shift
        v0, v1 = geom.vert_offset[b], geom.vert_offset[b + 1]
        f0, f1 = geom.face_offset[b], geom.face_offset[b + 1]
        wv[v0:v1] += shift
        wd[f0:f1] += wn[f0:f1] @ shift

    def volume_at(p, s):
        place(p, s)
        return convex_overlap_kernel(2 * p, 2 * p + 1, (wv, wn, wd, geom.face_offset,
                                                        geom.loop_offset, geom.loop_vertex,
                                                        geom.vert_offset), scratch)[0]

    for p in range(n_pairs):
        target = overlap_fraction * min(volumes[2 * p], volumes[2 * p + 1])
        lo, hi = 0.0, 0.2
        for _ in range(40):  # separation giving the target overlap volume
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if volume_at(p, mid) > target else (lo, mid)
        s = lo
        if rng.uniform() < apart_fraction:
            lo, hi = s, 0.2
            for _ in range(40):  # contact onset; go just beyond it
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if volume_at(p, mid) > 0.0 else (lo, mid)
            s = hi * 1.01
        place(p, s)
    pair_a = np.arange(0, 2 * n_pairs, 2, dtype=np.int64)
    pair_b = pair_a + 1
    return geom, wv, wn, wd, pair_a, pair_b, volumes


def time_batch(geom, wv, wn, wd, pair_a, pair_b, threads, repeat):
    nb.set_num_threads(threads)
    scratch = make_batch_scratch(geom, threads)
    n = len(pair_a)
    out_v, out_c, out_n, out_a = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    args = (pair_a, pair_b, (wv, wn, wd, geom.face_offset, geom.loop_offset, geom.loop_vertex,
                             geom.vert_offset), scratch, (out_v, out_c, out_n, out_a))
    overlap_batch_kernel(*args)  # compile / warm
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        overlap_batch_kernel(*args)
        best = min(best, time.perf_counter() - t0)
    return n / best, out_v


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    max_threads = nb.config.NUMBA_NUM_THREADS
    for label, apart in (("overlapping ~1 % volume", 0.0), ("mix: 50 % just apart", 0.5)):
        geom, wv, wn, wd, pa, pb, volumes = build_scene(args.pairs, apart_fraction=apart)
        for threads in sorted({1, min(2, max_threads)}):
            rate, out_v = time_batch(geom, wv, wn, wd, pa, pb, threads, args.repeat)
            frac = np.median(out_v[out_v > 0] / np.minimum(volumes[pa], volumes[pb])[out_v > 0])
            print(f"{label:26s} threads={threads}: {rate:12,.0f} pairs/s  "
                  f"{1e6 / rate:6.2f} us/pair  (median overlap {100 * frac:.2f} % of volume, "
                  f"{np.count_nonzero(out_v)} of {len(out_v)} pairs in contact)")


if __name__ == "__main__":
    main()
