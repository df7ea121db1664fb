"""Exact intersection of two convex polyhedra (narrow phase, source study ch. 2.2) and half-space
clipping (buoyancy, static planes), numba kernels over the flat arrays of dem_core.engine.geometry.

Method. The boundary of A∩B is A's faces clipped by every plane of B plus B's faces clipped by
every plane of A (Sutherland–Hodgman on each convex face polygon). From these facets, with a
reference point r on the intersection, the divergence theorem (tetrahedra r-p0-pk-pk+1) gives the
overlap volume V and its centroid (the contact point). The contact normal is the normalised sum
S = Σ n_f·area_f over the facets lying on A's boundary; it equals −∂V/∂(translation of b), so
moving b along the normal reduces V and the elastic force Y·V/Lc derives from a potential
(SPEC §2). The contact area A0 = |S| (the projected area of the overlap's A-side boundary).

Early exits: AABB test; separating-plane test on all face planes of both bodies (also catches
face-face touching); per face, bitmasks of "vertex outside plane j" give the faces wholly
outside some plane (culled) and the planes that cut a face (only those clip it); a face whose
box misses the other body's box is skipped; planes of faces that miss the other body are left
out (valid when A∩B is not empty, checked afterwards on the centroid, else redone in full).
Before the kernel, the engine (dem_core.engine.forces) uses temporal coherence for a pair that was
apart at the previous step: its cached separating face (separating_face) and, where no face
separates (an edge-edge separation), its cached separating axis (separating_axis: GJK from the
last axis, every axis certified on all vertices by a gap of 1e-8 x the length scale below, 10^4
eps), so the kernel only runs for pairs that may touch and its results are unchanged.

Tolerances (pair length scale L = largest AABB extent of the two bodies, plus the largest
absolute coordinate, so that round-off in world coordinates is covered):
    eps   = 1e-12·(L + max|x|)   a point with n·x − d <= eps is inside a plane;
    eps_c = 8·eps                coplanar-face tolerance.
Coplanar rule: a face F_A of A and a face F_B of B with the same orientation (n_A·n_B > 0) are
coplanar when all loop vertices of F_A are within eps_c of F_B's plane, or all of F_B's are
within eps_c of F_A's plane (tested both ways, so the rule is symmetric). Then the shared facet
is taken once, from A (F_A is not clipped by F_B's plane; F_B is dropped), and it enters the
normal sum S with weight ½: that is the central (two-sided average) derivative of V, which
makes normal(a, b) = −normal(b, a) exactly. Opposite-oriented coplanar faces mean touching:
the separating-plane test returns volume 0.
Results thinner than the tolerance (V <= eps·L²) are reported as volume 0 (all outputs 0).
When S vanishes (one body inside the other) normal = (0, 0, 0) and area = 0.

Signatures (engine-facing; all numba njit, cache=True; world-frame arrays from
geometry.update_world_geometry; vert_offset is needed in addition to the contracts' list):

    make_overlap_scratch(geometry) -> (poly, masks, words, flags)           one pair at a time
        poly (2, M, 4) float64, masks (2, 2, NVmax, W) int64, words (3, W) int64,
        flags (3, NFmax) int64; M = 2·(max face vertices + NFmax) + 4, W = ceil(NFmax/64).
        One set per thread: never share a set between concurrent calls.
    make_batch_scratch(geometry, n_chunks) -> same four with a leading (n_chunks,) axis
    polyhedra = (vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex,
                 vert_offset)                   the world-frame arrays (dem_core.engine.forces.Polyhedra)
    convex_overlap_kernel(a, b, polyhedra, (poly, masks, words, flags))
        -> (volume, cx, cy, cz, nx, ny, nz, area)       scalars: m^3, m, unit (a into b), m^2
    overlap_batch_kernel(pair_a, pair_b, polyhedra, (poly_c, masks_c, words_c, flags_c),
                         (out_volume (P,), out_centroid (P,3), out_normal (P,3),
                          out_area (P,))) -> None           parallel over n_chunks static chunks
    halfspace_clip_kernel(body, plane_n (3,), plane_d, vertices, face_normal, face_d,
                          face_offset, loop_offset, loop_vertex, vert_offset, poly)
        -> (volume, cx, cy, cz, cut_area)   part of body with plane_n·x <= plane_d (plane_n unit)
    halfspace_batch_kernel(bodies (K,), plane_n, plane_d, polyhedra, poly_c,
                           out_volume (K,), out_centroid (K,3), out_cut_area (K,)) -> None
    overlap(vertices_a, vertices_b) -> OverlapResult (.volume .centroid .normal .area, and
                                       result["volume"] etc.)    public, SPEC §3
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numba as nb
import numpy as np

from dem_core.engine.geometry import ConvexGeometry, pack_polyhedra

_EPS_REL = 1e-12
_COPLANAR_FACTOR = 8.0


# ------------------------------------------------------------------------------ scratch

def _scratch_shapes(geometry: ConvexGeometry):
    max_faces = max(geometry.max_faces, 1)
    n_words = (max_faces + 63) // 64
    # Clipping a convex polygon by one plane adds at most one vertex; margin for round-off.
    poly_len = 2 * (geometry.max_face_vertices + max_faces) + 4
    return poly_len, geometry.max_vertices, max_faces, n_words


def make_overlap_scratch(geometry: ConvexGeometry):
    """Scratch for convex_overlap_kernel / halfspace_clip_kernel sized for ``geometry``."""
    poly_len, max_verts, max_faces, n_words = _scratch_shapes(geometry)
    return (np.zeros((2, poly_len, 4)), np.zeros((2, 2, max_verts, n_words), dtype=np.int64),
            np.zeros((3, n_words), dtype=np.int64), np.zeros((3, max_faces), dtype=np.int64))


def make_batch_scratch(geometry: ConvexGeometry, n_chunks: int):
    """One scratch set per static chunk of the batch kernels (results independent of threads)."""
    if int(n_chunks) < 1:
        raise ValueError(f"n_chunks must be >= 1, got {n_chunks}")
    n_chunks = int(n_chunks)
    poly_len, max_verts, max_faces, n_words = _scratch_shapes(geometry)
    return (np.zeros((n_chunks, 2, poly_len, 4)),
            np.zeros((n_chunks, 2, 2, max_verts, n_words), dtype=np.int64),
            np.zeros((n_chunks, 3, n_words), dtype=np.int64),
            np.zeros((n_chunks, 3, max_faces), dtype=np.int64))


# ------------------------------------------------------------------------------ kernels

@nb.njit(cache=True, inline="always")
def _bit(j):
    return np.int64(1) << np.int64(j & 63)


@nb.njit(cache=True, inline="always")
def _clip_polygon(poly, src, n_src, nx, ny, nz, d, eps):
    """Sutherland–Hodgman: the part of convex polygon poly[src, :n_src] with n·x <= d (+eps).

    Returns (buffer holding the result, its vertex count). When no vertex is outside, nothing
    is copied and the result stays in ``src``; when all are, the count is 0.
    """
    n_out = 0
    for k in range(n_src):
        dist = nx * poly[src, k, 0] + ny * poly[src, k, 1] + nz * poly[src, k, 2] - d
        poly[src, k, 3] = dist
        if dist > eps:
            n_out += 1
    if n_out == 0:
        return src, n_src
    if n_out == n_src:
        return src, 0
    dst = 1 - src
    cap = poly.shape[1]
    n_dst = 0
    s = n_src - 1
    for e in range(n_src):
        ds = poly[src, s, 3]
        de = poly[src, e, 3]
        e_in = de <= eps
        s_in = ds <= eps
        if e_in != s_in and n_dst < cap:
            # de - ds is nonzero: one side <= eps < the other
            t = ds / (ds - de)
            poly[dst, n_dst, 0] = poly[src, s, 0] + t * (poly[src, e, 0] - poly[src, s, 0])
            poly[dst, n_dst, 1] = poly[src, s, 1] + t * (poly[src, e, 1] - poly[src, s, 1])
            poly[dst, n_dst, 2] = poly[src, s, 2] + t * (poly[src, e, 2] - poly[src, s, 2])
            n_dst += 1
        if e_in and n_dst < cap:
            poly[dst, n_dst, 0] = poly[src, e, 0]
            poly[dst, n_dst, 1] = poly[src, e, 1]
            poly[dst, n_dst, 2] = poly[src, e, 2]
            n_dst += 1
        s = e
    return dst, n_dst


@nb.njit(cache=True, inline="always")
def _facet_moments(poly, src, n, rx, ry, rz, fnx, fny, fnz):
    """(6·volume, 24·first moment about r (3), area) of the cones r→polygon poly[src, :n]."""
    p0x = poly[src, 0, 0] - rx
    p0y = poly[src, 0, 1] - ry
    p0z = poly[src, 0, 2] - rz
    vol6 = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    area2 = 0.0
    for k in range(1, n - 1):
        p1x = poly[src, k, 0] - rx
        p1y = poly[src, k, 1] - ry
        p1z = poly[src, k, 2] - rz
        p2x = poly[src, k + 1, 0] - rx
        p2y = poly[src, k + 1, 1] - ry
        p2z = poly[src, k + 1, 2] - rz
        cx = p1y * p2z - p1z * p2y
        cy = p1z * p2x - p1x * p2z
        cz = p1x * p2y - p1y * p2x
        det = p0x * cx + p0y * cy + p0z * cz
        vol6 += det
        mx += det * (p0x + p1x + p2x)
        my += det * (p0y + p1y + p2y)
        mz += det * (p0z + p1z + p2z)
        # triangle area about the face normal: n·((p1-p0)×(p2-p0)) / 2
        ax = p1x - p0x
        ay = p1y - p0y
        az = p1z - p0z
        bx = p2x - p0x
        by = p2y - p0y
        bz = p2z - p0z
        area2 += fnx * (ay * bz - az * by) + fny * (az * bx - ax * bz) + fnz * (ax * by - ay * bx)
    return vol6, mx, my, mz, 0.5 * area2


@nb.njit(cache=True)
def _vertex_masks(v0, v1, vertices, p0, p1, face_normal, face_d, eps, eps_c, masks, side):
    """Bit j of masks[side,0,i]: vertex i outside plane j; masks[side,1,i]: within eps_c.

    Returns (separated, any_near): separated when some plane has every vertex on or outside it
    (apart or touching); any_near when some vertex is within eps_c of some plane.
    """
    n_words = masks.shape[3]
    n_planes = p1 - p0
    any_near = np.int64(0)
    for w in range(n_words):
        j0 = w * 64
        j1 = min(j0 + 64, n_planes)
        not_inside = np.int64(-1)  # AND over vertices of "dist >= -eps" (register accumulators)
        for i in range(v1 - v0):
            x = vertices[v0 + i, 0]
            y = vertices[v0 + i, 1]
            z = vertices[v0 + i, 2]
            outside = np.int64(0)
            near = np.int64(0)
            inside = np.int64(0)
            for j in range(j0, j1):
                f = p0 + j
                dist = (face_normal[f, 0] * x + face_normal[f, 1] * y + face_normal[f, 2] * z
                        - face_d[f])
                # branch-free bits: the signs are unpredictable, and this loop is ~30 % of a
                # touching pair's cost (measured: 0.71 -> 0.51 us per pair, 20 mm rubble)
                shift = np.int64(j - j0)
                outside |= np.int64(dist > eps) << shift
                inside |= np.int64(dist < -eps) << shift
                near |= np.int64(abs(dist) <= eps_c) << shift
            masks[side, 0, i, w] = outside
            masks[side, 1, i, w] = near
            any_near |= near
            not_inside &= ~inside
        if j1 - j0 < 64:
            not_inside &= (np.int64(1) << np.int64(j1 - j0)) - 1
        if j1 > j0 and not_inside != 0:
            return True, True
    return False, any_near != 0


@nb.njit(cache=True, inline="always")
def _face_masks(f, loop_offset, loop_vertex, v0, masks, side, words):
    """words[0] = AND of outside bits, words[1] = OR of outside bits, words[2] = AND of near bits
    over the loop of face f. Returns True when the face lies wholly outside some plane."""
    n_words = masks.shape[3]
    l0 = loop_offset[f]
    l1 = loop_offset[f + 1]
    culled = False
    for w in range(n_words):
        a_out = np.int64(-1)
        o_out = np.int64(0)
        a_near = np.int64(-1)
        for l in range(l0, l1):
            i = loop_vertex[l] - v0
            m = masks[side, 0, i, w]
            a_out &= m
            o_out |= m
            a_near &= masks[side, 1, i, w]
        words[0, w] = a_out
        words[1, w] = o_out
        words[2, w] = a_near
        if a_out != 0:
            culled = True
    return culled


@nb.njit(cache=True, inline="always")
def _vertex_range_aabb(v0, v1, vertices):
    """AABB (xmin, ymin, zmin, xmax, ymax, zmax) of vertices[v0:v1]."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    for v in range(v0, v1):
        lo0 = min(lo0, vertices[v, 0])
        lo1 = min(lo1, vertices[v, 1])
        lo2 = min(lo2, vertices[v, 2])
        hi0 = max(hi0, vertices[v, 0])
        hi1 = max(hi1, vertices[v, 1])
        hi2 = max(hi2, vertices[v, 2])
    return lo0, lo1, lo2, hi0, hi1, hi2


@nb.njit(cache=True, inline="always")
def _plane_separates(f, v0, v1, vertices, face_normal, face_d):
    """True when every vertex v0..v1-1 lies on or outside the plane of face f (n·x >= d)."""
    nx = face_normal[f, 0]
    ny = face_normal[f, 1]
    nz = face_normal[f, 2]
    d = face_d[f]
    for v in range(v0, v1):
        if nx * vertices[v, 0] + ny * vertices[v, 1] + nz * vertices[v, 2] - d < 0.0:
            return False
    return True


@nb.njit(cache=True)
def separating_face(a, b, hint, vertices, face_normal, face_d, face_offset, vert_offset):
    """A face of a or b whose plane has the other body wholly on or outside it, or -1.

    ``hint`` (a global face index of a or b, or -1) is tried first: the plane that separated the
    pair at the previous step usually still does (temporal coherence), and then the test costs
    one plane against one body's vertices instead of the full narrow phase. A plane found here
    also separates the pair in :func:`convex_overlap_kernel` (its test accepts dist >= -eps), so
    skipping that kernel changes no result. Edge-edge separations are not found (returns -1).
    """
    fa0 = face_offset[a]
    fa1 = face_offset[a + 1]
    fb0 = face_offset[b]
    fb1 = face_offset[b + 1]
    va0 = vert_offset[a]
    va1 = vert_offset[a + 1]
    vb0 = vert_offset[b]
    vb1 = vert_offset[b + 1]
    if hint >= 0:
        if fb0 <= hint < fb1:
            if _plane_separates(hint, va0, va1, vertices, face_normal, face_d):
                return hint
        elif fa0 <= hint < fa1:
            if _plane_separates(hint, vb0, vb1, vertices, face_normal, face_d):
                return hint
    for f in range(fb0, fb1):
        if f != hint and _plane_separates(f, va0, va1, vertices, face_normal, face_d):
            return f
    for f in range(fa0, fa1):
        if f != hint and _plane_separates(f, vb0, vb1, vertices, face_normal, face_d):
            return f
    return -1


# A certified separating axis needs a gap of this many pair length scales (L + max|x|, as eps):
# 1e4 x the clipping tolerance, so the exact kernel is certain to find the pair apart too.
_AXIS_MARGIN_REL = 1e-8
_AXIS_ITERATIONS = 24


@nb.njit(cache=True, inline="always")
def axis_margin(a, b, world_aabb):
    """m: the gap a separating axis of bodies a and b must certify, from their world AABBs (B,
    6): _AXIS_MARGIN_REL x the pair's length scale (largest box extent plus largest absolute
    coordinate, as the exact kernel's eps), far beyond that kernel's tolerances, so that a pair
    it settles is apart for the kernel too and skipping the kernel changes no result."""
    length = 0.0
    magnitude = 0.0
    for c in range(3):
        length = max(length, world_aabb[a, c + 3] - world_aabb[a, c],
                     world_aabb[b, c + 3] - world_aabb[b, c])
        magnitude = max(magnitude, abs(world_aabb[a, c]), abs(world_aabb[a, c + 3]),
                        abs(world_aabb[b, c]), abs(world_aabb[b, c + 3]))
    return _AXIS_MARGIN_REL * (length + magnitude)


@nb.njit(cache=True, inline="always")
def _support_gap(va0, va1, vb0, vb1, vertices, dx, dy, dz):
    """(max over A of d·x - min over B of d·x, the A and B vertices attaining them): the
    support point of the Minkowski difference A - B in direction d (its d-component first)."""
    best_a = -np.inf
    ia = va0
    for v in range(va0, va1):
        t = dx * vertices[v, 0] + dy * vertices[v, 1] + dz * vertices[v, 2]
        if t > best_a:
            best_a = t
            ia = v
    best_b = np.inf
    ib = vb0
    for v in range(vb0, vb1):
        t = dx * vertices[v, 0] + dy * vertices[v, 1] + dz * vertices[v, 2]
        if t < best_b:
            best_b = t
            ib = v
    return best_a - best_b, ia, ib


@nb.njit(cache=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(cache=True, inline="always")
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@nb.njit(cache=True, inline="always")
def _edge_towards_origin(ax, ay, az, bx, by, bz):
    """GJK's edge case for the newest point a and an older point b, as the new simplex
    (n, p1, p2, d): the line (2, b, a, d) with d normal to the edge towards the origin when the
    origin lies beside the edge, else the vertex a alone (1, a, a, -a; p2 is not read while
    n is 1)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    if _dot(abx, aby, abz, -ax, -ay, -az) > 0.0:
        tx, ty, tz = _cross(abx, aby, abz, -ax, -ay, -az)
        dx, dy, dz = _cross(tx, ty, tz, abx, aby, abz)
        return 2, bx, by, bz, ax, ay, az, dx, dy, dz
    return 1, ax, ay, az, ax, ay, az, -ax, -ay, -az


@nb.njit(cache=True)
def separating_axis(a, b, hint_x, hint_y, hint_z, vertices, vert_offset, margin):
    """(found, dx, dy, dz): a unit direction d with max over A of d·x + margin < min over B of
    d·x, i.e. a plane normal to d separates a and b by more than ``margin`` m; found False
    (and zeros) when none was found.

    For the pairs no face plane separates (edge-edge separations, see
    :func:`separating_face`). The direction ``hint`` (from A towards B, e.g. the axis that
    separated the pair at the previous step, or the line between the centroids; zero: the
    line between the bodies' first vertices) is tested first; from it, GJK
    (Gilbert-Johnson-Keerthi) searches the Minkowski difference A - B, at most
    _AXIS_ITERATIONS support evaluations. Every direction returned is certified by the
    support test over all vertices of both bodies, so an error or an early stop of the simplex
    search can only cost a missed axis (the caller then runs the exact kernel), never a wrong
    "apart"."""
    va0 = vert_offset[a]
    va1 = vert_offset[a + 1]
    vb0 = vert_offset[b]
    vb1 = vert_offset[b + 1]
    dx, dy, dz = hint_x, hint_y, hint_z
    if dx == 0.0 and dy == 0.0 and dz == 0.0:
        dx = vertices[vb0, 0] - vertices[va0, 0]
        dy = vertices[vb0, 1] - vertices[va0, 1]
        dz = vertices[vb0, 2] - vertices[va0, 2]
    # the simplex: up to 4 points of A - B, the newest last (p1 .. p4 by count)
    n = 0
    p1x = p1y = p1z = p2x = p2y = p2z = p3x = p3y = p3z = 0.0
    for _ in range(_AXIS_ITERATIONS):
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not norm > 0.0:
            return False, 0.0, 0.0, 0.0
        gap, ia, ib = _support_gap(va0, va1, vb0, vb1, vertices, dx, dy, dz)
        if gap < -margin * norm:
            return True, dx / norm, dy / norm, dz / norm
        # w, the support point of A - B in direction d (d points from the simplex towards the
        # origin), becomes the newest simplex point
        wx = vertices[ia, 0] - vertices[ib, 0]
        wy = vertices[ia, 1] - vertices[ib, 1]
        wz = vertices[ia, 2] - vertices[ib, 2]
        if n > 0 and _dot(wx, wy, wz, dx, dy, dz) <= 0.0:
            return False, 0.0, 0.0, 0.0   # no progress past the origin: near touching
        # w is the newest point "a"; the origin's direction from it is ao = -w
        ax, ay, az = wx, wy, wz
        aox, aoy, aoz = -wx, -wy, -wz
        if n == 0:
            p1x, p1y, p1z = ax, ay, az
            n = 1
            dx, dy, dz = aox, aoy, aoz
            continue
        if n == 1:            # line p1-a
            (n, p1x, p1y, p1z, p2x, p2y, p2z,
             dx, dy, dz) = _edge_towards_origin(ax, ay, az, p1x, p1y, p1z)
            continue
        if n == 2:            # triangle p1-p2-a (c = p1, b = p2)
            bx, by, bz = p2x, p2y, p2z
            cx, cy, cz = p1x, p1y, p1z
            abx, aby, abz = bx - ax, by - ay, bz - az
            acx, acy, acz = cx - ax, cy - ay, cz - az
            nx, ny, nz = _cross(abx, aby, abz, acx, acy, acz)
            ex, ey, ez = _cross(nx, ny, nz, acx, acy, acz)     # in the plane, out of edge ac
            fx, fy, fz = _cross(abx, aby, abz, nx, ny, nz)     # in the plane, out of edge ab
            beyond_ac = _dot(ex, ey, ez, aox, aoy, aoz) > 0.0
            if beyond_ac or _dot(fx, fy, fz, aox, aoy, aoz) > 0.0:
                # outside the triangle: the region of edge ac, of edge ab or of vertex a
                far_x, far_y, far_z = bx, by, bz
                if beyond_ac and _dot(acx, acy, acz, aox, aoy, aoz) > 0.0:
                    far_x, far_y, far_z = cx, cy, cz
                (n, p1x, p1y, p1z, p2x, p2y, p2z,
                 dx, dy, dz) = _edge_towards_origin(ax, ay, az, far_x, far_y, far_z)
                continue
            # above or below the triangle: keep it, wound so that its normal faces the origin
            if _dot(nx, ny, nz, aox, aoy, aoz) > 0.0:
                p1x, p1y, p1z = cx, cy, cz
                p2x, p2y, p2z = bx, by, bz
                dx, dy, dz = nx, ny, nz
            else:
                p1x, p1y, p1z = bx, by, bz
                p2x, p2y, p2z = cx, cy, cz
                dx, dy, dz = -nx, -ny, -nz
            p3x, p3y, p3z = ax, ay, az
            n = 3
            continue
        # tetrahedron p1-p2-p3-a (d = p1, c = p2, b = p3); the origin is on the side of
        # triangle p1-p2-p3 that faces a
        bx, by, bz = p3x, p3y, p3z
        cx, cy, cz = p2x, p2y, p2z
        qx, qy, qz = p1x, p1y, p1z
        abx, aby, abz = bx - ax, by - ay, bz - az
        acx, acy, acz = cx - ax, cy - ay, cz - az
        adx, ady, adz = qx - ax, qy - ay, qz - az
        n_abc = _cross(abx, aby, abz, acx, acy, acz)
        n_acd = _cross(acx, acy, acz, adx, ady, adz)
        n_adb = _cross(adx, ady, adz, abx, aby, abz)
        # orient each face normal away from the fourth vertex
        if _dot(n_abc[0], n_abc[1], n_abc[2], adx, ady, adz) > 0.0:
            n_abc = (-n_abc[0], -n_abc[1], -n_abc[2])
        if _dot(n_acd[0], n_acd[1], n_acd[2], abx, aby, abz) > 0.0:
            n_acd = (-n_acd[0], -n_acd[1], -n_acd[2])
        if _dot(n_adb[0], n_adb[1], n_adb[2], acx, acy, acz) > 0.0:
            n_adb = (-n_adb[0], -n_adb[1], -n_adb[2])
        # the face the origin lies most outside of becomes the triangle to go on from
        s_abc = _dot(n_abc[0], n_abc[1], n_abc[2], aox, aoy, aoz)
        s_acd = _dot(n_acd[0], n_acd[1], n_acd[2], aox, aoy, aoz)
        s_adb = _dot(n_adb[0], n_adb[1], n_adb[2], aox, aoy, aoz)
        if s_abc <= 0.0 and s_acd <= 0.0 and s_adb <= 0.0:
            return False, 0.0, 0.0, 0.0   # the origin is inside: the bodies overlap
        if s_abc >= s_acd and s_abc >= s_adb:
            p1x, p1y, p1z = cx, cy, cz
            p2x, p2y, p2z = bx, by, bz
            dx, dy, dz = n_abc
        elif s_acd >= s_adb:
            p1x, p1y, p1z = qx, qy, qz
            p2x, p2y, p2z = cx, cy, cz
            dx, dy, dz = n_acd
        else:
            p1x, p1y, p1z = bx, by, bz
            p2x, p2y, p2z = qx, qy, qz
            dx, dy, dz = n_adb
        p3x, p3y, p3z = ax, ay, az
        n = 3
    return False, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def _boxes_apart(box_a, box_b):
    """Whether the boxes (lo0, lo1, lo2, hi0, hi1, hi2) of two bodies are disjoint."""
    alo0, alo1, alo2, ahi0, ahi1, ahi2 = box_a
    blo0, blo1, blo2, bhi0, bhi1, bhi2 = box_b
    return alo0 > bhi0 or blo0 > ahi0 or alo1 > bhi1 or blo1 > ahi1 or alo2 > bhi2 or blo2 > ahi2


@nb.njit(cache=True, inline="always")
def _pair_tolerances(box_a, box_b):
    """(length m, eps m, eps_c m): the pair's length scale (largest box extent), the round-off
    tolerance relative to it and to the coordinates' magnitude, and the coplanar tolerance."""
    alo0, alo1, alo2, ahi0, ahi1, ahi2 = box_a
    blo0, blo1, blo2, bhi0, bhi1, bhi2 = box_b
    length = max(ahi0 - alo0, ahi1 - alo1, ahi2 - alo2, bhi0 - blo0, bhi1 - blo1, bhi2 - blo2)
    magnitude = max(abs(alo0), abs(alo1), abs(alo2), abs(ahi0), abs(ahi1), abs(ahi2),
                    abs(blo0), abs(blo1), abs(blo2), abs(bhi0), abs(bhi1), abs(bhi2))
    eps = _EPS_REL * (length + magnitude)
    return length, eps, _COPLANAR_FACTOR * eps


@nb.njit(cache=True, inline="always")
def _cull_faces(fa0, fa1, fb0, fb1, vb0, near_b, face_normal, loop_offset, loop_vertex, masks,
                words, flags):
    """Clears the flags and culls B's faces (flags[1, j] = 2: wholly outside some plane of A);
    the coplanar pairs seen from B's faces (flags[0, i] = 1 + j, flags[1, j] = 1; A's side is
    done in the face loop), only possible when some B vertex is near some A plane (near_b).

    flags[0, i]: 1 + index of the B face coplanar with A face i (0: none); flags[1, j]: B face
    j is dropped, 1: coplanar with an A face, 2: culled; flags[2, i]: A face i gave a facet."""
    n_fa = fa1 - fa0
    n_fb = fb1 - fb0
    for i in range(n_fa):
        flags[0, i] = 0
    for j in range(n_fb):
        flags[1, j] = 0
    for j in range(n_fb):
        fb = fb0 + j
        if _face_masks(fb, loop_offset, loop_vertex, vb0, masks, 1, words):
            flags[1, j] = 2  # wholly outside some plane of A
            continue
        if not near_b:
            continue
        for i in range(n_fa):
            if (words[2, i >> 6] & _bit(i)) != 0:
                fa = fa0 + i
                if (face_normal[fa, 0] * face_normal[fb, 0] + face_normal[fa, 1] *
                        face_normal[fb, 1] + face_normal[fa, 2] * face_normal[fb, 2]) > 0.0:
                    flags[0, i] = j + 1
                    flags[1, j] = 1


@nb.njit(cache=True, inline="always")
def _coplanar_partner(k, near_a, oth0, oth1, fnx, fny, fnz, face_normal, words, flags):
    """The B face (index from oth0) coplanar with A face k of normal fn, -1: none; one found
    here is marked dropped (flags[1, j] = 1)."""
    partner = flags[0, k] - 1
    if partner < 0 and near_a:
        for j in range(oth1 - oth0):
            if (words[2, j >> 6] & _bit(j)) != 0:
                g = oth0 + j
                if (fnx * face_normal[g, 0] + fny * face_normal[g, 1] +
                        fnz * face_normal[g, 2]) > 0.0:
                    partner = j
                    flags[1, j] = 1
                    break
    return partner


@nb.njit(cache=True, inline="always")
def _face_polygon(f, vertices, loop_offset, loop_vertex, poly):
    """Face f's loop copied into poly[0]; returns (n vertices, (lo0, lo1, lo2, hi0, hi1, hi2)
    its box)."""
    n = 0
    flo0 = np.inf
    flo1 = np.inf
    flo2 = np.inf
    fhi0 = -np.inf
    fhi1 = -np.inf
    fhi2 = -np.inf
    for l in range(loop_offset[f], loop_offset[f + 1]):
        v = loop_vertex[l]
        x = vertices[v, 0]
        y = vertices[v, 1]
        z = vertices[v, 2]
        poly[0, n, 0] = x
        poly[0, n, 1] = y
        poly[0, n, 2] = z
        flo0 = min(flo0, x)
        flo1 = min(flo1, y)
        flo2 = min(flo2, z)
        fhi0 = max(fhi0, x)
        fhi1 = max(fhi1, y)
        fhi2 = max(fhi2, z)
        n += 1
    return n, (flo0, flo1, flo2, fhi0, fhi1, fhi2)


@nb.njit(cache=True, inline="always")
def _box_clear(face_box, other_box, eps):
    """Whether a face's box is clear of the other body's box by more than eps."""
    flo0, flo1, flo2, fhi0, fhi1, fhi2 = face_box
    olo0, olo1, olo2, ohi0, ohi1, ohi2 = other_box
    return (flo0 > ohi0 + eps or fhi0 < olo0 - eps or flo1 > ohi1 + eps or
            fhi1 < olo1 - eps or flo2 > ohi2 + eps or fhi2 < olo2 - eps)


@nb.njit(cache=True, inline="always")
def _clip_by_other(n, side, reduced, oth0, oth1, partner, eps, face_normal, face_d, poly, words,
                   flags):
    """Clips the polygon in poly[0] (n vertices) by the other body's face planes (those its
    masks say it crosses; in the reduced pass only the faces that can bound the intersection,
    see :func:`convex_overlap_kernel`), skipping the coplanar partner; returns (src, n): the
    clipped polygon is poly[src][:n], n < 3 when nothing is left."""
    src = 0
    for j in range(oth1 - oth0):
        if j == partner or (words[1, j >> 6] & _bit(j)) == 0:
            continue
        if reduced and ((side == 0 and flags[1, j] == 2) or
                        (side == 1 and flags[2, j] == 0)):
            continue
        g = oth0 + j
        src, n = _clip_polygon(poly, src, n, face_normal[g, 0], face_normal[g, 1],
                               face_normal[g, 2], face_d[g], eps)
        if n < 3:
            break
    return src, n


@nb.njit(cache=True, inline="always")
def _outside_a_plane(cx, cy, cz, fa0, fa1, fb0, fb1, face_normal, face_d, eps_c):
    """Whether the point c lies outside some face plane of A or B by more than eps_c."""
    outside = False
    for g in range(fa0, fa1):
        if (face_normal[g, 0] * cx + face_normal[g, 1] * cy + face_normal[g, 2] * cz
                - face_d[g]) > eps_c:
            outside = True
    for g in range(fb0, fb1):
        if (face_normal[g, 0] * cx + face_normal[g, 1] * cy + face_normal[g, 2] * cz
                - face_d[g]) > eps_c:
            outside = True
    return outside


@nb.njit(cache=True, inline="always")
def convex_overlap_kernel(a, b, polyhedra, scratch):
    """Intersection of convex bodies a and b; polyhedra (vertices, face_normal, face_d,
    face_offset, loop_offset, loop_vertex, vert_offset) world-frame arrays
    (:class:`dem_core.engine.forces.Polyhedra`), scratch (poly, masks, words, flags)
    (:func:`make_overlap_scratch`).

    Returns (volume m^3, centroid x, y, z m, normal x, y, z unit from a into b, area m^2);
    all zeros when apart or touching.
    """
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    poly, masks, words, flags = scratch
    return _convex_overlap(body_ranges(a, vert_offset, face_offset),
                           body_ranges(b, vert_offset, face_offset), vertices, face_normal,
                           face_d, loop_offset, loop_vertex, poly, masks, words, flags)


@nb.njit(cache=True, inline="always")
def body_ranges(body, vert_offset, face_offset):
    """(first vertex, one past its last vertex, first face, one past its last face) of
    ``body`` in the flat arrays: the per-pair kernels take these integers, not the offsets."""
    return (vert_offset[body], vert_offset[body + 1], face_offset[body],
            face_offset[body + 1])


# The per-pair kernel takes its arrays loose and the bodies as index ranges (plain integers):
# called once per pair, records unpacked inside it cost an atomic reference-count increment and
# decrement per array and call, 19 % of the narrow phase (overlap_batch_kernel, measured
# interleaved in one process at 4383bf7).
@nb.njit(cache=True)
def _convex_overlap(ranges_a, ranges_b, vertices, face_normal, face_d, loop_offset, loop_vertex,
                    poly, masks, words, flags):
    """:func:`convex_overlap_kernel` of the bodies with vertex and face ranges ``ranges_a``
    and ``ranges_b`` (:func:`body_ranges`) on the loose arrays."""
    va0, va1, fa0, fa1 = ranges_a
    vb0, vb1, fb0, fb1 = ranges_b

    # AABBs and the pair's length scale
    box_a = _vertex_range_aabb(va0, va1, vertices)
    box_b = _vertex_range_aabb(vb0, vb1, vertices)
    if _boxes_apart(box_a, box_b):
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    length, eps, eps_c = _pair_tolerances(box_a, box_b)

    # Separating face planes (touching counts as apart), vertex-vs-plane bitmasks.
    separated, near_a = _vertex_masks(va0, va1, vertices, fb0, fb1, face_normal, face_d, eps,
                                      eps_c, masks, 0)
    if separated:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    separated, near_b = _vertex_masks(vb0, vb1, vertices, fa0, fa1, face_normal, face_d, eps,
                                      eps_c, masks, 1)
    if separated:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    _cull_faces(fa0, fa1, fb0, fb1, vb0, near_b, face_normal, loop_offset, loop_vertex, masks,
                words, flags)

    # Two passes. Pass 0 ("reduced") clips A's faces only by planes of B faces that survived
    # culling, and B's faces only by planes of A faces that gave a facet: when A∩B is not empty,
    # a plane whose face misses the other body is redundant (a path inside A from A∩B to beyond
    # that plane would cross the face). If A∩B is empty the reduced result is spurious; its
    # centroid then lies outside some plane, and pass 1 redoes the pair with every plane.
    for attempt in range(2):
        reduced = attempt == 0
        for i in range(fa1 - fa0):
            flags[2, i] = 0
        have_ref = False
        rx = 0.0
        ry = 0.0
        rz = 0.0
        vol6 = 0.0
        mx = 0.0
        my = 0.0
        mz = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        area_abs = 0.0
        for side in range(2):
            if side == 0:
                own0, own1, own_v0 = fa0, fa1, va0
                oth0, oth1 = fb0, fb1
                other_box = box_b
            else:
                own0, own1, own_v0 = fb0, fb1, vb0
                oth0, oth1 = fa0, fa1
                other_box = box_a
            for k in range(own1 - own0):
                f = own0 + k
                if side == 1 and flags[1, k] != 0:
                    continue
                if _face_masks(f, loop_offset, loop_vertex, own_v0, masks, side, words):
                    continue
                fnx = face_normal[f, 0]
                fny = face_normal[f, 1]
                fnz = face_normal[f, 2]
                partner = -1
                if side == 0:
                    partner = _coplanar_partner(k, near_a, oth0, oth1, fnx, fny, fnz,
                                                face_normal, words, flags)
                n, face_box = _face_polygon(f, vertices, loop_offset, loop_vertex, poly)
                # the face's box clear of the other body's box (beyond eps): nothing inside
                if _box_clear(face_box, other_box, eps):
                    continue
                src, n = _clip_by_other(n, side, reduced, oth0, oth1, partner, eps,
                                        face_normal, face_d, poly, words, flags)
                if n < 3:
                    continue
                if side == 0:
                    flags[2, k] = 1  # A face k bounds the intersection
                if not have_ref:
                    rx = poly[src, 0, 0]
                    ry = poly[src, 0, 1]
                    rz = poly[src, 0, 2]
                    have_ref = True
                f6, fmx, fmy, fmz, farea = _facet_moments(poly, src, n, rx, ry, rz, fnx, fny,
                                                          fnz)
                vol6 += f6
                mx += fmx
                my += fmy
                mz += fmz
                if side == 0:
                    weight = 0.5 if partner >= 0 else 1.0
                    sx += weight * farea * fnx
                    sy += weight * farea * fny
                    sz += weight * farea * fnz
                    area_abs += abs(farea)
        volume = vol6 / 6.0
        if not have_ref or volume <= eps * length * length:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        cx = rx + mx / (4.0 * vol6)
        cy = ry + my / (4.0 * vol6)
        cz = rz + mz / (4.0 * vol6)
        if reduced and _outside_a_plane(cx, cy, cz, fa0, fa1, fb0, fb1, face_normal, face_d,
                                        eps_c):
            continue
        s_norm = np.sqrt(sx * sx + sy * sy + sz * sz)
        if s_norm <= 1e-9 * area_abs:
            return volume, cx, cy, cz, 0.0, 0.0, 0.0, 0.0
        return volume, cx, cy, cz, sx / s_norm, sy / s_norm, sz / s_norm, s_norm
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # not reached: pass 1 always returns


@nb.njit(cache=True)
def _overlap_chunk(start, stop, pair_a, pair_b, polyhedra, scratch, out):
    """:func:`overlap_batch_kernel` for pairs start..stop-1, one chunk's scratch (a plain
    function called from the parallel loop: the records are unpacked outside the prange body,
    as in the pair kernels of :mod:`dem_core.engine.forces`)."""
    out_volume, out_centroid, out_normal, out_area = out
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    poly, masks, words, flags = scratch
    for p in range(start, stop):
        vol, cx, cy, cz, nx, ny, nz, area = _convex_overlap(
            body_ranges(pair_a[p], vert_offset, face_offset),
            body_ranges(pair_b[p], vert_offset, face_offset), vertices, face_normal, face_d,
            loop_offset, loop_vertex, poly, masks, words, flags)
        out_volume[p] = vol
        out_centroid[p, 0] = cx
        out_centroid[p, 1] = cy
        out_centroid[p, 2] = cz
        out_normal[p, 0] = nx
        out_normal[p, 1] = ny
        out_normal[p, 2] = nz
        out_area[p] = area


@nb.njit(cache=True, parallel=True)
def overlap_batch_kernel(pair_a, pair_b, polyhedra, scratch, out):
    """convex_overlap_kernel over pairs (pair_a[p], pair_b[p]); static chunks, one scratch each.
    polyhedra: as :func:`convex_overlap_kernel`; scratch: (poly_c, masks_c, words_c, flags_c)
    (:func:`make_batch_scratch`); out: (volume (P,), centroid (P, 3), normal (P, 3), area (P,))
    written."""
    poly_c, masks_c, words_c, flags_c = scratch
    n_pairs = pair_a.shape[0]
    n_chunks = poly_c.shape[0]
    for c in nb.prange(n_chunks):
        start = (c * n_pairs) // n_chunks
        stop = ((c + 1) * n_pairs) // n_chunks
        _overlap_chunk(start, stop, pair_a, pair_b, polyhedra,
                       (poly_c[c], masks_c[c], words_c[c], flags_c[c]), out)


@nb.njit(cache=True)
def halfspace_clip_kernel(body, plane_n, plane_d, vertices, face_normal, face_d, face_offset,
                          loop_offset, loop_vertex, vert_offset, poly):
    """Part of ``body`` with plane_n·x <= plane_d (plane_n unit, plane_d m).

    Returns (volume m^3, centroid x, y, z m, cut_area m^2); zeros when wholly outside. The cut
    face is not built: the reference point r lies on the plane, so its cones have zero volume,
    and its area follows from the closed surface, cut_area = −plane_n·Σ n_f·area_f.
    """
    nx = plane_n[0]
    ny = plane_n[1]
    nz = plane_n[2]
    v0 = vert_offset[body]
    v1 = vert_offset[body + 1]
    length = 0.0
    magnitude = 0.0
    n_out = 0
    n_in = 0
    for v in range(v0, v1):
        magnitude = max(magnitude, abs(vertices[v, 0]), abs(vertices[v, 1]), abs(vertices[v, 2]))
        for c in range(3):
            length = max(length, abs(vertices[v, c] - vertices[v0, c]))
    eps = _EPS_REL * (length + magnitude + abs(plane_d))
    for v in range(v0, v1):
        dist = nx * vertices[v, 0] + ny * vertices[v, 1] + nz * vertices[v, 2] - plane_d
        if dist > eps:
            n_out += 1
        elif dist < -eps:
            n_in += 1
    if n_in == 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    cut = n_out > 0
    if cut:
        d0 = nx * vertices[v0, 0] + ny * vertices[v0, 1] + nz * vertices[v0, 2] - plane_d
        rx = vertices[v0, 0] - d0 * nx
        ry = vertices[v0, 1] - d0 * ny
        rz = vertices[v0, 2] - d0 * nz
    else:
        rx = vertices[v0, 0]
        ry = vertices[v0, 1]
        rz = vertices[v0, 2]
    vol6 = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for f in range(face_offset[body], face_offset[body + 1]):
        n = 0
        for l in range(loop_offset[f], loop_offset[f + 1]):
            v = loop_vertex[l]
            poly[0, n, 0] = vertices[v, 0]
            poly[0, n, 1] = vertices[v, 1]
            poly[0, n, 2] = vertices[v, 2]
            n += 1
        src = 0
        if cut:
            src, n = _clip_polygon(poly, 0, n, nx, ny, nz, plane_d, eps)
        if n < 3:
            continue
        fnx = face_normal[f, 0]
        fny = face_normal[f, 1]
        fnz = face_normal[f, 2]
        f6, fmx, fmy, fmz, farea = _facet_moments(poly, src, n, rx, ry, rz, fnx, fny, fnz)
        vol6 += f6
        mx += fmx
        my += fmy
        mz += fmz
        sx += farea * fnx
        sy += farea * fny
        sz += farea * fnz
    if vol6 <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    cut_area = -(nx * sx + ny * sy + nz * sz) if cut else 0.0
    return (vol6 / 6.0, rx + mx / (4.0 * vol6), ry + my / (4.0 * vol6), rz + mz / (4.0 * vol6),
            max(cut_area, 0.0))


@nb.njit(cache=True, parallel=True)
def halfspace_batch_kernel(bodies, plane_n, plane_d, polyhedra, poly_c, out_volume,
                           out_centroid, out_cut_area):
    """halfspace_clip_kernel for bodies[k] (e.g. buoyancy: plane_n = (0,0,1), plane_d = 0);
    polyhedra as :func:`convex_overlap_kernel`."""
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    n_bodies = bodies.shape[0]
    n_chunks = poly_c.shape[0]
    for c in nb.prange(n_chunks):
        start = (c * n_bodies) // n_chunks
        stop = ((c + 1) * n_bodies) // n_chunks
        poly = poly_c[c]
        for k in range(start, stop):
            vol, cx, cy, cz, area = halfspace_clip_kernel(
                bodies[k], plane_n, plane_d, vertices, face_normal, face_d, face_offset,
                loop_offset, loop_vertex, vert_offset, poly)
            out_volume[k] = vol
            out_centroid[k, 0] = cx
            out_centroid[k, 1] = cy
            out_centroid[k, 2] = cz
            out_cut_area[k] = area


# ------------------------------------------------------------------------------ public API

@dataclass(frozen=True)
class OverlapResult:
    """Overlap of two convex polyhedra: volume (m^3), centroid (3,) m, normal (3,) unit from a
    into b, area (m^2). Also readable as a mapping: result["volume"]."""

    volume: float
    centroid: np.ndarray
    normal: np.ndarray
    area: float

    def keys(self):
        return ("volume", "centroid", "normal", "area")

    def __getitem__(self, key):
        if key not in self.keys():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(self.keys())

    def __len__(self):
        return 4


def overlap(vertices_a, vertices_b) -> OverlapResult:
    """Exact overlap of two convex polyhedra given by their vertices (k, 3) in one frame (m)."""
    try:
        geometry = pack_polyhedra([vertices_a, vertices_b])
    except ValueError as exc:
        msg = str(exc).replace("list_of_vertex_arrays[0]", "vertices_a")
        raise ValueError(msg.replace("list_of_vertex_arrays[1]", "vertices_b")) from None
    poly, masks, words, flags = make_overlap_scratch(geometry)
    vol, cx, cy, cz, nx, ny, nz, area = convex_overlap_kernel(
        0, 1, (geometry.vertices, geometry.face_normal, geometry.face_d, geometry.face_offset,
               geometry.loop_offset, geometry.loop_vertex, geometry.vert_offset),
        (poly, masks, words, flags))
    return OverlapResult(volume=float(vol), centroid=np.array([cx, cy, cz]),
                         normal=np.array([nx, ny, nz]), area=float(area))
