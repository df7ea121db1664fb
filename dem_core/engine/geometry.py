"""Convex polyhedron geometry in flat structure-of-arrays form, and its world-frame refresh.

Signatures others code against (all lengths SI, metres; quaternions (w, x, y, z), unit,
body-to-world rotation):

    pack_polyhedra(list_of_vertex_arrays) -> ConvexGeometry
        Each item: (k, 3) float array of one body's vertices in its body frame (the caller puts
        the centroid at the origin; pack does not move points). Built with scipy ConvexHull,
        coplanar triangles merged into polygon faces. ValueError on non-finite, < 4 points,
        zero volume, or a point strictly inside the hull (non-convex input).

    ConvexGeometry fields (B bodies):
        vert_offset (B+1,) int64, vertices (NV, 3) float64,
        face_offset (B+1,) int64, face_normal (NF, 3) float64 unit outward,
        face_d (NF,) float64 (interior n.x <= d), loop_offset (NF+1,) int64,
        loop_vertex (NL,) int64 GLOBAL vertex indices, CCW seen from outside,
        tri_offset (B+1,) int64, triangles (NT, 3) int64 global indices, outward,
        bounding_radius (B,) float64 about the body origin.
        .n_bodies, .max_face_vertices, .max_faces, .max_vertices (ints)
        .world_arrays() -> (world_vertices, world_face_normal, world_face_d, world_aabb) zeroed,
                           shapes (NV,3), (NF,3), (NF,), (B,6)

    update_world_geometry(bodies, position, quaternion, vert_offset, body_vertices,
                          face_offset, body_face_normal, body_face_d,
                          world_vertices, world_face_normal, world_face_d, world_aabb) -> None
        numba, parallel (prange over bodies), cache=True. bodies (K,) int64: the bodies to
        update (the others' rows are left as they are), position (B,3), quaternion (B,4).
        Writes x_w = R q x_b + p, n_w = R n_b, d_w = d_b + n_w.p, aabb rows
        (xmin, ymin, zmin, xmax, ymax, zmax).

    Quaternion helpers: dem_core.quaternion (re-exported here).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

# the quaternion helpers' one home is dem_core.engine.quaternion; kept importable from here
from dem_core.engine.quaternion import (quat_rotate, quat_rotate_into, quat_rotate_xyz,  # noqa: F401
                                        quat_to_matrix, quat_to_matrix_into)

# Relative tolerances (times the body's size): a hull point closer than this to a face plane
# lies on the face; hull facets whose planes agree to this are merged into one polygon face.
_ON_FACE_REL_TOL = 1e-9
_COPLANAR_NORMAL_TOL = 1e-9
# Above these sizes _hull_faces works in blocks / through a k-d tree (a fine mesh hull); below
# them the all-at-once numpy calls are faster (rubble pieces: tens of triangles).
_BLOCK = 4_000_000          # points x facets entries of the convexity check at once
_SMALL_HULL = 256           # hull triangles compared all-pairs


@dataclass
class ConvexGeometry:
    """Flat arrays of B convex polyhedra (see module docstring for the layout)."""

    vert_offset: np.ndarray
    vertices: np.ndarray
    face_offset: np.ndarray
    face_normal: np.ndarray
    face_d: np.ndarray
    loop_offset: np.ndarray
    loop_vertex: np.ndarray
    tri_offset: np.ndarray
    triangles: np.ndarray
    bounding_radius: np.ndarray

    @property
    def n_bodies(self) -> int:
        return len(self.vert_offset) - 1

    @property
    def max_vertices(self) -> int:
        return int(np.max(np.diff(self.vert_offset))) if self.n_bodies else 0

    @property
    def max_faces(self) -> int:
        return int(np.max(np.diff(self.face_offset))) if self.n_bodies else 0

    @property
    def max_face_vertices(self) -> int:
        return int(np.max(np.diff(self.loop_offset))) if len(self.loop_offset) > 1 else 0

    def world_arrays(self):
        """Zeroed world-frame arrays of the right shapes for update_world_geometry."""
        return (np.zeros_like(self.vertices), np.zeros_like(self.face_normal),
                np.zeros_like(self.face_d), np.zeros((self.n_bodies, 6)))


def _hull_faces(points: np.ndarray, index: int):
    """Vertices, merged polygon faces (normal, d, CCW loop) of one convex point set."""
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 4:
        raise ValueError(f"list_of_vertex_arrays[{index}]: need a (k, 3) array with k >= 4, "
                         f"got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"list_of_vertex_arrays[{index}]: coordinates must be finite (m)")
    scale = float(np.max(np.ptp(points, axis=0)))
    if scale <= 0.0:
        raise ValueError(f"list_of_vertex_arrays[{index}]: degenerate (all points equal)")
    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise ValueError(f"list_of_vertex_arrays[{index}]: degenerate polyhedron (flat or "
                         f"collinear points, zero volume): {str(exc).splitlines()[0]}") from None
    if hull.volume <= 1e-12 * scale ** 3:
        raise ValueError(f"list_of_vertex_arrays[{index}]: degenerate polyhedron (volume "
                         f"{hull.volume:g} m^3 ~ 0)")
    tol = _ON_FACE_REL_TOL * scale
    eq = hull.equations  # n.x + off <= 0 inside
    # Non-convex input: a given point strictly inside the hull, not on its surface. The hull's
    # own vertices lie on it; the others are checked against every facet plane in blocks (a
    # points x facets matrix of a fine mesh took GB).
    if len(points) * len(eq) <= _BLOCK:     # a rubble piece: all points at once
        others = np.arange(len(points))
    else:
        others = np.setdiff1d(np.arange(len(points)), hull.vertices)
    block = max(1, _BLOCK // len(eq))
    for start in range(0, len(others), block):
        rows = others[start:start + block]
        depth = np.min(-(points[rows] @ eq[:, :3].T + eq[:, 3]), axis=1)
        inside = np.nonzero(depth > tol)[0]
        if inside.size:
            raise ValueError(f"list_of_vertex_arrays[{index}]: not convex — point "
                             f"{int(rows[inside[0]])} lies {depth[inside[0]]:.3g} m inside the "
                             f"hull of the others")

    # Group hull triangles by plane (Qhull splits one planar face into several triangles):
    # each triangle not yet grouped, in order, takes the ungrouped ones whose plane agrees
    # with its own. The candidates come from a k-d tree of the unit normals (near-linear; the
    # all-pairs comparison was O(triangles^2): a minute for a 10 000-vertex body).
    simplices = hull.simplices
    n_tri = len(simplices)
    group = -np.ones(n_tri, dtype=np.int64)
    planes = []
    near = (None if n_tri <= _SMALL_HULL else
            cKDTree(eq[:, :3]).query_ball_point(eq[:, :3], 2.0 * _COPLANAR_NORMAL_TOL))
    for t in range(n_tri):
        if group[t] >= 0:
            continue
        n_t, off_t = eq[t, :3], eq[t, 3]
        if near is None:
            same = (np.linalg.norm(eq[:, :3] - n_t, axis=1) <= _COPLANAR_NORMAL_TOL) & \
                   (np.abs(eq[:, 3] - off_t) <= tol) & (group < 0)
        else:
            cand = np.asarray(near[t], dtype=np.int64)
            same = cand[(np.linalg.norm(eq[cand, :3] - n_t, axis=1) <= _COPLANAR_NORMAL_TOL) &
                        (np.abs(eq[cand, 3] - off_t) <= tol) & (group[cand] < 0)]
        group[same] = len(planes)
        planes.append(t)
    # Each triangle's orientation about its face's normal, all at once (one numpy call per
    # body instead of one per triangle: the world build's cost for thousands of pieces).
    corner = points[simplices]
    turn = np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0])
    clockwise = (np.einsum("ij,ij->i", turn, eq[np.asarray(planes)[group], :3]) < 0).tolist()
    tris_of = [[] for _ in planes]
    for t, g in enumerate(group.tolist()):
        tris_of[g].append(t)
    simplex_list = simplices.tolist()

    faces = []
    for g, t0 in enumerate(planes):
        # Orient each triangle CCW about the outward normal, then chain the boundary edges.
        edges = {}
        for t in tris_of[g]:
            a, b, c = simplex_list[t]
            if clockwise[t]:
                b, c = c, b
            for u, v in ((a, b), (b, c), (c, a)):
                if (v, u) in edges:
                    del edges[(v, u)]
                else:
                    edges[(u, v)] = True
        nxt = {}
        for u, v in edges:
            if u in nxt:
                raise ValueError(f"list_of_vertex_arrays[{index}]: face boundary is not a "
                                 f"simple loop (degenerate input)")
            nxt[u] = v
        start = next(iter(nxt))
        loop = [start]
        while nxt[loop[-1]] != start:
            loop.append(nxt[loop[-1]])
            if len(loop) > len(nxt):
                raise ValueError(f"list_of_vertex_arrays[{index}]: face boundary is not a "
                                 f"simple loop (degenerate input)")
        if len(loop) != len(nxt):
            raise ValueError(f"list_of_vertex_arrays[{index}]: face boundary is not a simple "
                             f"loop (degenerate input)")
        # Newell normal of the polygon: exact for planar loops, robust to near-collinear points.
        p = points[loop]
        q = np.roll(p, -1, axis=0)
        newell = np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                           np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                           np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])
        normal = newell / np.linalg.norm(newell)
        faces.append((normal, float(np.mean(p @ normal)), loop))
    return hull.vertices, faces


def pack_polyhedra(list_of_vertex_arrays) -> ConvexGeometry:
    """Pack convex polyhedra (vertex arrays, body frame, m) into one ConvexGeometry."""
    if len(list_of_vertex_arrays) == 0:
        raise ValueError("list_of_vertex_arrays: need at least one polyhedron")
    vert_offset = [0]
    face_offset = [0]
    loop_offset = [0]
    tri_offset = [0]
    verts, normals, ds, loops, tris, radii = [], [], [], [], [], []
    for i, arr in enumerate(list_of_vertex_arrays):
        pts = np.asarray(arr, dtype=np.float64)
        hull_vertices, faces = _hull_faces(pts, i)
        local = -np.ones(len(pts), dtype=np.int64)
        local[hull_vertices] = np.arange(len(hull_vertices))
        base = vert_offset[-1]
        verts.append(pts[hull_vertices])
        radii.append(float(np.max(np.linalg.norm(pts[hull_vertices], axis=1))))
        n_tri = 0
        for normal, d, loop in faces:
            g = local[np.asarray(loop)] + base
            if np.any(g < base):
                raise ValueError(f"list_of_vertex_arrays[{i}]: face uses a non-hull point")
            normals.append(normal)
            ds.append(d)
            loops.append(g)
            loop_offset.append(loop_offset[-1] + len(g))
            for k in range(1, len(g) - 1):  # fan: loops are convex and CCW
                tris.append((g[0], g[k], g[k + 1]))
                n_tri += 1
        vert_offset.append(base + len(hull_vertices))
        face_offset.append(face_offset[-1] + len(faces))
        tri_offset.append(tri_offset[-1] + n_tri)
    return ConvexGeometry(
        vert_offset=np.asarray(vert_offset, dtype=np.int64),
        vertices=np.ascontiguousarray(np.concatenate(verts), dtype=np.float64),
        face_offset=np.asarray(face_offset, dtype=np.int64),
        face_normal=np.ascontiguousarray(np.asarray(normals, dtype=np.float64).reshape(-1, 3)),
        face_d=np.asarray(ds, dtype=np.float64),
        loop_offset=np.asarray(loop_offset, dtype=np.int64),
        loop_vertex=np.concatenate(loops).astype(np.int64),
        tri_offset=np.asarray(tri_offset, dtype=np.int64),
        triangles=np.asarray(tris, dtype=np.int64).reshape(-1, 3),
        bounding_radius=np.asarray(radii, dtype=np.float64),
    )


@nb.njit(cache=True, parallel=True)
def update_world_geometry(bodies, position, quaternion, vert_offset, body_vertices,
                          face_offset, body_face_normal, body_face_d,
                          world_vertices, world_face_normal, world_face_d, world_aabb):
    """World-frame vertices, face planes and AABBs of the listed bodies from their poses.

    bodies (K,) int64 (the others' rows are left as they are), position (B,3) m, quaternion
    (B,4) unit wxyz body-to-world. Outputs are written in place.
    """
    for k in nb.prange(bodies.shape[0]):
        body = bodies[k]
        w = quaternion[body, 0]
        x = quaternion[body, 1]
        y = quaternion[body, 2]
        z = quaternion[body, 3]
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r01 = 2.0 * (x * y - w * z)
        r02 = 2.0 * (x * z + w * y)
        r10 = 2.0 * (x * y + w * z)
        r11 = 1.0 - 2.0 * (x * x + z * z)
        r12 = 2.0 * (y * z - w * x)
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        px = position[body, 0]
        py = position[body, 1]
        pz = position[body, 2]
        lo0 = np.inf
        lo1 = np.inf
        lo2 = np.inf
        hi0 = -np.inf
        hi1 = -np.inf
        hi2 = -np.inf
        for v in range(vert_offset[body], vert_offset[body + 1]):
            bx = body_vertices[v, 0]
            by = body_vertices[v, 1]
            bz = body_vertices[v, 2]
            wx = r00 * bx + r01 * by + r02 * bz + px
            wy = r10 * bx + r11 * by + r12 * bz + py
            wz = r20 * bx + r21 * by + r22 * bz + pz
            world_vertices[v, 0] = wx
            world_vertices[v, 1] = wy
            world_vertices[v, 2] = wz
            lo0 = min(lo0, wx)
            lo1 = min(lo1, wy)
            lo2 = min(lo2, wz)
            hi0 = max(hi0, wx)
            hi1 = max(hi1, wy)
            hi2 = max(hi2, wz)
        world_aabb[body, 0] = lo0
        world_aabb[body, 1] = lo1
        world_aabb[body, 2] = lo2
        world_aabb[body, 3] = hi0
        world_aabb[body, 4] = hi1
        world_aabb[body, 5] = hi2
        for f in range(face_offset[body], face_offset[body + 1]):
            bx = body_face_normal[f, 0]
            by = body_face_normal[f, 1]
            bz = body_face_normal[f, 2]
            nx = r00 * bx + r01 * by + r02 * bz
            ny = r10 * bx + r11 * by + r12 * bz
            nz = r20 * bx + r21 * by + r22 * bz
            world_face_normal[f, 0] = nx
            world_face_normal[f, 1] = ny
            world_face_normal[f, 2] = nz
            world_face_d[f] = body_face_d[f] + nx * px + ny * py + nz * pz
