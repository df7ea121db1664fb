"""Mass properties of closed triangulated polyhedra (source study §3.5, Tonon 2004).

Each outward triangle (t1, t2, t3) of the surface and a reference point r span a
tetrahedron; its signed volume (eq. 25), first moment (eq. 28-29) and second moments
(eq. 30-39, Tonon's closed-form tetrahedron integrals) are summed over the surface
(eq. 26, 40), then moved to the centroid with the parallel-axis theorem (eq. 41).

The source uses the body origin as the fourth vertex.  Here the reference point is the
mean of the body's vertices: the integrals are the same, but for a body far from the
origin the sums no longer cancel catastrophically, so results stay at round-off level.

All quantities SI: vertices in m, density in kg/m^3, volume m^3, mass kg,
area m^2, inertia kg m^2 (about the centroid, in the vertices' axes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["MassProperties", "mass_properties", "batched_mass_properties"]


@dataclass(frozen=True)
class MassProperties:
    """Mass properties of one closed polyhedron (SI units)."""

    mass: float  #: kg
    volume: float  #: m^3
    centroid: np.ndarray  #: (3,) m
    inertia: np.ndarray  #: (3, 3) kg m^2 about the centroid
    area: float  #: m^2, whole surface
    density: float  #: kg/m^3


def batched_mass_properties(flat_vertices, vert_offset, flat_faces, face_offset):
    """Unit-density mass properties of many closed polyhedra at once (numba kernel).

    Parameters
    ----------
    flat_vertices : (NV, 3) float64, m
        Vertices of all bodies, body after body; body b owns rows
        ``vert_offset[b]:vert_offset[b+1]``.
    vert_offset : (B+1,) int64
    flat_faces : (NT, 3) int64
        Outward (counter-clockwise seen from outside) triangles, GLOBAL indices into
        ``flat_vertices``; body b owns rows ``face_offset[b]:face_offset[b+1]``.
    face_offset : (B+1,) int64

    Returns
    -------
    volume (B,) m^3, centroid (B, 3) m, inertia (B, 3, 3) m^5 (= kg m^2 at unit density,
    about each centroid), area (B,) m^2.  No validation: callers pass well-formed meshes.
    """
    flat_vertices = np.ascontiguousarray(flat_vertices, dtype=np.float64)
    vert_offset = np.ascontiguousarray(vert_offset, dtype=np.int64)
    flat_faces = np.ascontiguousarray(flat_faces, dtype=np.int64)
    face_offset = np.ascontiguousarray(face_offset, dtype=np.int64)
    n_bodies = len(vert_offset) - 1
    volume = np.zeros(n_bodies)
    centroid = np.zeros((n_bodies, 3))
    inertia = np.zeros((n_bodies, 3, 3))
    area = np.zeros(n_bodies)
    if n_bodies > 0:
        _mass_kernel(flat_vertices, vert_offset, flat_faces, face_offset,
                     volume, centroid, inertia, area)
    return volume, centroid, inertia, area


@njit(cache=True)
def _mass_kernel(flat_vertices, vert_offset, flat_faces, face_offset,
                 volume, centroid, inertia, area):
    """Fill volume, centroid, inertia (about the centroid, unit density) and area per body."""
    for body in range(len(vert_offset) - 1):
        v0 = vert_offset[body]
        v1 = vert_offset[body + 1]
        # reference point = vertex mean, keeps the sums well conditioned far from the origin
        rx = 0.0
        ry = 0.0
        rz = 0.0
        for v in range(v0, v1):
            rx += flat_vertices[v, 0]
            ry += flat_vertices[v, 1]
            rz += flat_vertices[v, 2]
        count = max(v1 - v0, 1)
        rx /= count
        ry /= count
        rz /= count
        vol = 0.0
        mx = 0.0
        my = 0.0
        mz = 0.0
        cxx = 0.0
        cyy = 0.0
        czz = 0.0
        cxy = 0.0
        cxz = 0.0
        cyz = 0.0
        surface = 0.0
        for f in range(face_offset[body], face_offset[body + 1]):
            i1 = flat_faces[f, 0]
            i2 = flat_faces[f, 1]
            i3 = flat_faces[f, 2]
            ax = flat_vertices[i1, 0] - rx
            ay = flat_vertices[i1, 1] - ry
            az = flat_vertices[i1, 2] - rz
            bx = flat_vertices[i2, 0] - rx
            by = flat_vertices[i2, 1] - ry
            bz = flat_vertices[i2, 2] - rz
            cx = flat_vertices[i3, 0] - rx
            cy = flat_vertices[i3, 1] - ry
            cz = flat_vertices[i3, 2] - rz
            # eq. 25: signed volume of the tetrahedron (reference, t1, t2, t3)
            tet = (ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz)
                   + az * (bx * cy - by * cx)) / 6.0
            vol += tet
            # eq. 28-29: tetrahedron centroid (t1 + t2 + t3 + 0) / 4
            sx = ax + bx + cx
            sy = ay + by + cy
            sz = az + bz + cz
            mx += tet * sx * 0.25
            my += tet * sy * 0.25
            mz += tet * sz * 0.25
            # eq. 30-39 (Tonon): integral of x_i x_j = V/20 (sum_k t_ki t_kj + s_i s_j)
            w = tet / 20.0
            cxx += w * (ax * ax + bx * bx + cx * cx + sx * sx)
            cyy += w * (ay * ay + by * by + cy * cy + sy * sy)
            czz += w * (az * az + bz * bz + cz * cz + sz * sz)
            cxy += w * (ax * ay + bx * by + cx * cy + sx * sy)
            cxz += w * (ax * az + bx * bz + cx * cz + sx * sz)
            cyz += w * (ay * az + by * bz + cy * cz + sy * sz)
            # eq. 22-23 in 3-D: |(t2 - t1) x (t3 - t1)| / 2
            ux = bx - ax
            uy = by - ay
            uz = bz - az
            wx = cx - ax
            wy = cy - ay
            wz = cz - az
            nx = uy * wz - uz * wy
            ny = uz * wx - ux * wz
            nz = ux * wy - uy * wx
            surface += 0.5 * np.sqrt(nx * nx + ny * ny + nz * nz)
        gx = 0.0
        gy = 0.0
        gz = 0.0
        if vol != 0.0:  # an empty or flat body keeps the reference point as centroid
            gx = mx / vol
            gy = my / vol
            gz = mz / vol
        # eq. 41: parallel-axis shift of the second moments to the centroid
        cxx -= vol * gx * gx
        cyy -= vol * gy * gy
        czz -= vol * gz * gz
        cxy -= vol * gx * gy
        cxz -= vol * gx * gz
        cyz -= vol * gy * gz
        volume[body] = vol
        centroid[body, 0] = rx + gx
        centroid[body, 1] = ry + gy
        centroid[body, 2] = rz + gz
        inertia[body, 0, 0] = cyy + czz
        inertia[body, 1, 1] = cxx + czz
        inertia[body, 2, 2] = cxx + cyy
        inertia[body, 0, 1] = -cxy
        inertia[body, 1, 0] = -cxy
        inertia[body, 0, 2] = -cxz
        inertia[body, 2, 0] = -cxz
        inertia[body, 1, 2] = -cyz
        inertia[body, 2, 1] = -cyz
        area[body] = surface


def _as_triangles(faces, n_vertices):
    """Faces as an (m, 3) int64 array: triangles pass through, polygons are fan-triangulated."""
    try:
        array = np.asarray(faces)
    except ValueError:  # ragged polygon list
        array = None
    if array is not None and array.ndim == 2 and array.shape[1] == 3:
        if array.dtype.kind not in "iu":
            if array.dtype.kind != "f" or not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
                raise ValueError("faces: must hold integer vertex indices")
        triangles = array.astype(np.int64)
    else:
        # thesis §3.4.3: fan from each face's first vertex
        triangles = []
        for loop in faces:
            loop = [int(v) for v in loop]
            if len(loop) < 3:
                raise ValueError(f"faces: every face needs >= 3 vertices, got {len(loop)}")
            triangles.extend((loop[0], loop[i], loop[i + 1]) for i in range(1, len(loop) - 1))
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) < 4:
        raise ValueError(f"faces: a closed polyhedron needs >= 4 triangles, got {len(triangles)}")
    if triangles.min() < 0 or triangles.max() >= n_vertices:
        raise ValueError(f"faces: vertex indices must lie in [0, {n_vertices - 1}]")
    return triangles


def _check_closed_and_oriented(triangles):
    """Every directed edge once, and its reverse once: closed, consistently oriented surface."""
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    if np.any(directed[:, 0] == directed[:, 1]):
        raise ValueError("faces: a triangle repeats a vertex (degenerate face)")
    forward = np.unique(directed, axis=0)
    if len(forward) != len(directed):
        raise ValueError("faces: an edge is used twice in the same direction "
                         "(faces not consistently oriented or surface not manifold)")
    reverse = np.unique(directed[:, ::-1], axis=0)
    if not np.array_equal(forward, reverse):
        raise ValueError("faces: surface is not closed (an edge has no opposite half-edge)")


def mass_properties(vertices, faces, density=1.0):
    """Mass, volume, centroid, inertia about the centroid and surface area of a closed polyhedron.

    Parameters
    ----------
    vertices : (k, 3) array_like, m
    faces : (m, 3) array_like of int, or a sequence of polygon index loops
        Outward-oriented (counter-clockwise seen from outside) faces of a closed surface;
        polygons are fan-triangulated.  The body need not be convex.
    density : float, kg/m^3, finite and > 0 (default 1.0)

    Returns
    -------
    MassProperties with mass (kg), volume (m^3), centroid (3,) m, inertia (3, 3) kg m^2
    about the centroid in the vertices' axes, area (m^2) and density.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise ValueError(f"vertices: expected a (k >= 4, 3) array in m, got shape {vertices.shape}")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("vertices: coordinates must be finite (m)")
    density = float(density)
    if not (np.isfinite(density) and density > 0.0):
        raise ValueError(f"density: must be finite and > 0 kg/m^3, got {density}")
    triangles = _as_triangles(faces, len(vertices))
    _check_closed_and_oriented(triangles)

    volume, centroid, inertia, area = batched_mass_properties(
        vertices, np.array([0, len(vertices)]), triangles, np.array([0, len(triangles)]))
    if not volume[0] > 0.0:
        raise ValueError(f"faces: enclosed volume is {volume[0]:.3e} m^3; faces must be "
                         "oriented outward (counter-clockwise seen from outside)")
    return MassProperties(
        mass=float(volume[0] * density),
        volume=float(volume[0]),
        centroid=centroid[0],
        inertia=inertia[0] * density,
        area=float(area[0]),
        density=density,
    )
