"""Broad phase: candidate contact pairs from axis-aligned bounding boxes (source study §2.2).

Two methods, both returning the same deterministic list of pairs (i < j, sorted by i then j):

- :func:`grid_pairs` — uniform cell list (the default; linear cost in the number of bodies).
  Small bodies are binned by the cell of their AABB's minimum corner, with the cell edge no
  smaller than the largest small-body AABB edge, so a partner's minimum corner lies in one of the
  27 neighbouring cells. Bodies bigger than a cell (structures: punch, hull parts) are tested
  against every body directly.
- :func:`sweep_and_prune_pairs` — sweep and prune along the axis of largest spread, with temporal
  coherence: the previous step's order is re-sorted by insertion sort (nearly linear when bodies
  move little).

The engine uses them as a Verlet list: AABBs are inflated by a skin before the search and the
list is rebuilt only after some body's vertices may have moved farther than the skin
(:func:`needs_rebuild`); the narrow phase re-checks the tight AABBs every step.

Pairs whose two bodies are both flagged ``passive`` (kinematic structure parts) are left out.
AABB rows are (xmin, ymin, zmin, xmax, ymax, zmax) in m.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "grid_pairs",
    "sweep_and_prune_pairs",
    "brute_force_pairs",
    "inflate_aabb",
    "needs_rebuild",
    "SweepAndPrune",
]


@nb.njit(cache=True, inline="always")
def _overlap(aabb, i, j):
    return (aabb[i, 0] <= aabb[j, 3] and aabb[j, 0] <= aabb[i, 3]
            and aabb[i, 1] <= aabb[j, 4] and aabb[j, 1] <= aabb[i, 4]
            and aabb[i, 2] <= aabb[j, 5] and aabb[j, 2] <= aabb[i, 5])


@nb.njit(cache=True, parallel=True)
def inflate_aabb(world_aabb, margin, out):
    """out = world_aabb grown by ``margin`` (m) on every side."""
    for i in nb.prange(world_aabb.shape[0]):
        for c in range(3):
            out[i, c] = world_aabb[i, c] - margin
            out[i, c + 3] = world_aabb[i, c + 3] + margin


@nb.njit(cache=True)
def brute_force_pairs(aabb, passive):
    """All overlapping AABB pairs by the O(B^2) test (reference for tests)."""
    n = aabb.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            if not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                count += 1
    pa = np.empty(count, dtype=np.int64)
    pb = np.empty(count, dtype=np.int64)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            if not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                pa[k] = i
                pb[k] = j
                k += 1
    return pa, pb


@nb.njit(cache=True)
def _insertion_sort(values, lo, hi):
    for a in range(lo + 1, hi):
        v = values[a]
        b = a - 1
        while b >= lo and values[b] > v:
            values[b + 1] = values[b]
            b -= 1
        values[b + 1] = v


@nb.njit(cache=True)
def _grid_setup(aabb, max_cells):
    """Cell size, grid origin and dimensions; bodies larger than a cell are 'large'.

    Safe for any AABB values (issue 19): a body with a non-finite extent or corner is 'large'
    (tested against every body; a NaN box overlaps nothing), the cell count never exceeds
    ``max_cells`` however far apart the bodies are (the grid's dimensions are computed in floating
    point and capped), and :func:`_cell_coordinate` clamps every corner into the grid. Clamping
    keeps the search exact: it is monotone, so two bodies whose minimum corners lie in
    neighbouring cells still do after it."""
    n = aabb.shape[0]
    extents = np.empty(n)
    n_finite = 0
    for i in range(n):
        e = max(aabb[i, 3] - aabb[i, 0], aabb[i, 4] - aabb[i, 1], aabb[i, 5] - aabb[i, 2])
        ok = math.isfinite(e)
        for c in range(6):
            if not math.isfinite(aabb[i, c]):
                ok = False
        extents[i] = e if ok else np.inf
        if ok:
            n_finite += 1
    # cell edge: the 99th-percentile-ish body size, found as the max over bodies that are not
    # outliers (> 4x the median); outliers go to the large list.
    finite = np.empty(n_finite)
    k = 0
    for i in range(n):
        if math.isfinite(extents[i]):
            finite[k] = extents[i]
            k += 1
    median = np.median(finite) if n_finite > 0 else 0.0
    cell = 0.0
    for i in range(n):
        if extents[i] <= 4.0 * median and extents[i] > cell:
            cell = extents[i]
    if cell <= 0.0:
        cell = 1.0
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(n):
        if extents[i] <= cell:
            for c in range(3):
                lo[c] = min(lo[c], aabb[i, c])
                hi[c] = max(hi[c], aabb[i, c])
    for c in range(3):
        if not (lo[c] <= hi[c]):      # no small body
            lo[c] = 0.0
            hi[c] = 0.0
    dims = np.ones(3, dtype=np.int64)
    dims_f = np.ones(3)
    for _ in range(10000):
        total = 1.0
        for c in range(3):
            dims_f[c] = math.floor((hi[c] - lo[c]) / cell) + 1.0
            total *= dims_f[c]
        if total <= max_cells:
            break
        cell *= 1.25
    side = max(1.0, math.floor(max_cells ** (1.0 / 3.0)))
    total = 1.0
    for c in range(3):
        if not (dims_f[c] >= 1.0):
            dims_f[c] = 1.0
        total *= dims_f[c]
    if not (total <= max_cells):      # spans so wide (inf) that no cell size helps: cap
        for c in range(3):
            dims_f[c] = min(dims_f[c], side)
    for c in range(3):
        dims[c] = int(dims_f[c])
    return cell, lo, dims, extents


@nb.njit(cache=True, inline="always")
def _cell_coordinate(x, lo, cell, dim):
    """Cell index of coordinate x along one axis, clamped into [0, dim) (NaN -> 0)."""
    k = math.floor((x - lo) / cell)
    if not (k >= 0.0):
        return 0
    if k >= dim - 1:
        return dim - 1
    return int(k)


@nb.njit(cache=True)
def _scan_body(i, aabb, passive, cell_of, coords, dims, cell_start, cell_body, large, write,
               out, base):
    """Partners j > i of body i; written to out[base:] when ``write``; returns their count."""
    n = aabb.shape[0]
    found = 0
    if cell_of[i] >= 0:
        for dx in range(-1, 2):
            cx = coords[i, 0] + dx
            if cx < 0 or cx >= dims[0]:
                continue
            for dy in range(-1, 2):
                cy = coords[i, 1] + dy
                if cy < 0 or cy >= dims[1]:
                    continue
                for dz in range(-1, 2):
                    cz = coords[i, 2] + dz
                    if cz < 0 or cz >= dims[2]:
                        continue
                    cc = (cx * dims[1] + cy) * dims[2] + cz
                    for m in range(cell_start[cc], cell_start[cc + 1]):
                        j = cell_body[m]
                        if j > i and not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                            if write:
                                out[base + found] = j
                            found += 1
        for m in range(large.shape[0]):
            j = large[m]
            if j > i and not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                if write:
                    out[base + found] = j
                found += 1
    else:
        for j in range(i + 1, n):
            if not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                if write:
                    out[base + found] = j
                found += 1
    return found


@nb.njit(cache=True, parallel=True)
def grid_pairs(aabb, passive):
    """Overlapping AABB pairs (i < j, lexicographically sorted) by a uniform cell list.

    aabb (B,6) m; passive (B,) bool: pairs of two passive bodies are skipped.
    Returns (pair_a, pair_b) int64 arrays.
    """
    n = aabb.shape[0]
    if n < 2:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    cell, lo, dims, extents = _grid_setup(aabb, max(8 * n, 64))
    n_cells = dims[0] * dims[1] * dims[2]
    cell_of = np.full(n, -1, dtype=np.int64)
    coords = np.zeros((n, 3), dtype=np.int64)
    n_large = 0
    for i in range(n):
        if extents[i] <= cell:
            for c in range(3):
                coords[i, c] = _cell_coordinate(aabb[i, c], lo[c], cell, dims[c])
            cell_of[i] = (coords[i, 0] * dims[1] + coords[i, 1]) * dims[2] + coords[i, 2]
        else:
            n_large += 1
    large = np.empty(n_large, dtype=np.int64)
    k = 0
    for i in range(n):
        if cell_of[i] < 0:
            large[k] = i
            k += 1
    # counting sort of small bodies by cell (stable: ascending body index inside a cell)
    cell_start = np.zeros(n_cells + 1, dtype=np.int64)
    for i in range(n):
        if cell_of[i] >= 0:
            cell_start[cell_of[i] + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    cell_body = np.empty(cell_start[n_cells], dtype=np.int64)
    for i in range(n):
        if cell_of[i] >= 0:
            cell_body[fill[cell_of[i]]] = i
            fill[cell_of[i]] += 1

    counts = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int64)
    for i in nb.prange(n):
        counts[i + 1] = _scan_body(i, aabb, passive, cell_of, coords, dims, cell_start,
                                   cell_body, large, False, dummy, 0)
    for i in range(n):
        counts[i + 1] += counts[i]
    pair_a = np.empty(counts[n], dtype=np.int64)
    pair_b = np.empty(counts[n], dtype=np.int64)
    for i in nb.prange(n):
        base = counts[i]
        found = _scan_body(i, aabb, passive, cell_of, coords, dims, cell_start, cell_body,
                           large, True, pair_b, base)
        for m in range(found):
            pair_a[base + m] = i
        _insertion_sort(pair_b, base, base + found)
    return pair_a, pair_b


@nb.njit(cache=True)
def _sap_kernel(aabb, passive, order, axis):
    """Insertion-sort ``order`` by AABB minimum along ``axis``, then sweep."""
    n = aabb.shape[0]
    for a in range(1, n):
        v = order[a]
        key = aabb[v, axis]
        b = a - 1
        while b >= 0 and aabb[order[b], axis] > key:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v
    cap = 16 * n + 16
    pa = np.empty(cap, dtype=np.int64)
    pb = np.empty(cap, dtype=np.int64)
    count = 0
    for s in range(n):
        i = order[s]
        hi = aabb[i, axis + 3]
        for t in range(s + 1, n):
            j = order[t]
            if aabb[j, axis] > hi:
                break
            if not (passive[i] and passive[j]) and _overlap(aabb, i, j):
                if count == cap:
                    cap *= 2
                    na = np.empty(cap, dtype=np.int64)
                    nb_ = np.empty(cap, dtype=np.int64)
                    na[:count] = pa[:count]
                    nb_[:count] = pb[:count]
                    pa = na
                    pb = nb_
                pa[count] = min(i, j)
                pb[count] = max(i, j)
                count += 1
    keys = pa[:count] * n + pb[:count]
    idx = np.argsort(keys)
    return pa[:count][idx], pb[:count][idx]


def sweep_and_prune_pairs(aabb, passive, order=None):
    """Overlapping AABB pairs by sweep and prune; ``order`` (B,) int64 is the previous sort order
    (updated in place, temporal coherence). Returns (pair_a, pair_b, order)."""
    aabb = np.ascontiguousarray(aabb, dtype=np.float64)
    n = aabb.shape[0]
    if order is None or order.shape[0] != n:
        order = np.arange(n, dtype=np.int64)
    centre = 0.5 * (aabb[:, :3] + aabb[:, 3:])
    axis = int(np.argmax(np.var(centre, axis=0))) if n > 1 else 0
    pa, pb = _sap_kernel(aabb, np.asarray(passive, dtype=np.bool_), order, axis)
    return pa, pb, order


class SweepAndPrune:
    """Stateful sweep and prune keeping the previous order between calls (temporal coherence)."""

    def __init__(self):
        self.order = None

    def __call__(self, aabb, passive):
        pa, pb, self.order = sweep_and_prune_pairs(aabb, passive, self.order)
        return pa, pb


@nb.njit(cache=True)
def needs_rebuild(bodies, position, quaternion, reference_position, reference_quaternion,
                  bounding_radius, margin):
    """True when the vertices of one of the listed bodies may have moved more than ``margin``
    (m) since the list was built: |Δx| + r_bound · (rotation angle) > margin, a bound on any
    vertex displacement."""
    for k in range(bodies.shape[0]):
        i = bodies[k]
        dx = position[i, 0] - reference_position[i, 0]
        dy = position[i, 1] - reference_position[i, 1]
        dz = position[i, 2] - reference_position[i, 2]
        dot = abs(quaternion[i, 0] * reference_quaternion[i, 0]
                  + quaternion[i, 1] * reference_quaternion[i, 1]
                  + quaternion[i, 2] * reference_quaternion[i, 2]
                  + quaternion[i, 3] * reference_quaternion[i, 3])
        angle = 2.0 * math.acos(min(dot, 1.0))
        if math.sqrt(dx * dx + dy * dy + dz * dz) + bounding_radius[i] * angle > margin:
            return True
    return False
