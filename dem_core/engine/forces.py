"""Force laws of the DEM (source study §2.3-2.4, eq. 6-18), one numba kernel per effect.

The kernels that clip polyhedra or loop over many pairs run in parallel (pair contacts, the
narrow phase at ~80 % of a step; plane contacts; submersion; drag; gather); gravity, buoyancy,
the structure wrench and the guard are a few flops per body and serial, because every parallel
region costs a thread wake-up, which is large on a loaded machine (dem_core.engine.threads chooses the
thread count from timings for that reason).

Sign and frame conventions: forces in N and torques in N m, world frame, torques about each
body's centroid. For a body pair (a, b) the overlap normal n points from a into b; the pair
force f acts on b and -f on a (eq. 17-18: τ_a = r_a × (-f), τ_b = r_b × f, r from the centroid
to the overlap centroid, the contact point).

The contact law (normal, tangential, Lc, eq. 6-13) is dem_core.engine.contact_law, the one place to
change it; the pair and plane kernels here call it.

Buoyancy (eq. 14): F_b = -ρ_w V_sub g, V_sub the exact part of the polyhedron below the
waterline (half-space clip), applied at the centre of buoyancy (gives the righting torque).
Gravity (eq. 15) at the centroid.
Drag (eq. 16): F_d = -½ ρ_w C_d A_av |v| v · (V_sub/V), with A_av = S/4 (mean projected area of a
convex body, Cauchy's formula, S its surface area); rotational drag (not in the source, needed so
that rotations damp in water): τ_d = -½ ρ_w C_d A_av r³ |ω| ω · (V_sub/V), r the
volume-equivalent radius (a surface at lever r moving at ωr).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

from dem_core.engine.contact_law import characteristic_length, contact_force, contact_length  # noqa: F401
from dem_core.engine.quaternion import quat_rotate_xyz

#: World-frame polyhedra of the narrow phase (dem_core.engine.geometry's flat arrays; vertices (NV, 3) m,
#: face_normal (NF, 3), face_d (NF,) m, offsets int64).
Polyhedra = namedtuple("Polyhedra", "vertices face_normal face_d face_offset loop_offset "
                                    "loop_vertex vert_offset")
#: The overlap kernels' scratch, one set per static chunk (dem_core.engine.overlap.make_batch_scratch).
OverlapScratch = namedtuple("OverlapScratch", "poly masks words flags")
#: Per-body state and material the contact kernels read: position (B, 3) m, velocity (B, 3) m/s,
#: quaternion (B, 4), omega_body (B, 3) rad/s, inverse_mass (B,) 1/kg (0: kinematic), young (B,)
#: Pa, friction (B,), lc_radius (B,) m (volume-equivalent radius).
BodyArrays = namedtuple("BodyArrays", "position velocity quaternion omega_body inverse_mass "
                                      "young friction lc_radius")
#: Per-pair outputs and history: spring (P, 3) N, force (P, 3) N on b, torque_a/b (P, 3) N m,
#: volume (P,) m^3, separator (P,) int64 cached separating face (-1: none), axis (P, 3) cached
#: separating axis of a pair no face separates (unit, world frame, A to B; zeros: none).
#: contact (P, 7) or (0, 7): per pair the contact area m^2, centroid m and normal, written only
#: when it has rows (structure contact accounting, Simulation.track_structure_contacts).
PairArrays = namedtuple("PairArrays",
                        "spring force torque_a torque_b volume separator axis contact")
#: The scene's planes: normal (Q, 3) unit (out of the solid), offset (Q,) m, velocity (Q, 3) m/s,
#: young (Q,) Pa, friction (Q,), active (Q,) bool.
PlaneArrays = namedtuple("PlaneArrays", "normal offset velocity young friction active")
#: Plane-contact outputs: spring (D, Q, 3) N per body slot and plane, ext_force / ext_torque
#: (B, 3) added to, body_force (D, Q, 3) N, overlap (B,) m^3.
PlaneContactArrays = namedtuple("PlaneContactArrays", "spring ext_force ext_torque body_force "
                                                      "overlap")
#: Contact reuse state (Simulation.params.contact_reuse > 0, :func:`pair_contact_reuse_kernel`):
#: geometry (P, 15) each pair's reference, reused (P,) bool written, tolerance the epsilon.
ContactReuse = namedtuple("ContactReuse", "geometry reused tolerance")
#: Where the bodies push on the structures (:func:`structure_contact_kernel`, written):
#: part_area (K,) m^2, region_force (R, 3) N, region_area (R,) m^2.
StructureLoads = namedtuple("StructureLoads", "part_area region_force region_area")
#: The guard's limits (:func:`guard_kernel`): max_overlap_fraction, domain_centre (3,) m,
#: domain_radius m, speed_limit m/s.
GuardLimits = namedtuple("GuardLimits", "max_overlap_fraction domain_centre domain_radius "
                                        "speed_limit")
from dem_core.engine.overlap import (_convex_overlap, axis_margin, body_ranges,
                                     halfspace_clip_kernel, separating_axis, separating_face)

__all__ = [
    "BodyArrays", "ContactReuse", "GuardLimits", "OverlapScratch", "PairArrays", "PlaneArrays",
    "PlaneContactArrays",
    "Polyhedra", "StructureLoads",
    "characteristic_length",
    "pair_contact_kernel",
    "pair_contact_reuse_kernel",
    "plane_contact_kernel",
    "submersion_kernel",
    "buoyancy_kernel",
    "gravity_kernel",
    "drag_kernel",
    "gather_kernel",
    "structure_wrench_kernel",
    "structure_contact_kernel",
    "guard_kernel",
]


@nb.njit(cache=True, inline="always")
def _add_force_at(body, fx, fy, fz, px, py, pz, position, ext_force, ext_torque):
    """Add force f (N, world) applied at point p (m, world) to the body's force and to its torque
    about the centroid, r × f (eq. 17)."""
    rx = px - position[body, 0]
    ry = py - position[body, 1]
    rz = pz - position[body, 2]
    ext_force[body, 0] += fx
    ext_force[body, 1] += fy
    ext_force[body, 2] += fz
    ext_torque[body, 0] += ry * fz - rz * fy
    ext_torque[body, 1] += rz * fx - rx * fz
    ext_torque[body, 2] += rx * fy - ry * fx


@nb.njit(cache=True, inline="always")
def _point_velocity(body, px, py, pz, position, velocity, quaternion, omega_body):
    """World velocity of the material point (px, py, pz) of ``body``."""
    wx, wy, wz = quat_rotate_xyz(quaternion[body, 0], quaternion[body, 1], quaternion[body, 2],
                                 quaternion[body, 3], omega_body[body, 0], omega_body[body, 1],
                                 omega_body[body, 2])
    rx = px - position[body, 0]
    ry = py - position[body, 1]
    rz = pz - position[body, 2]
    return (velocity[body, 0] + wy * rz - wz * ry,
            velocity[body, 1] + wz * rx - wx * rz,
            velocity[body, 2] + wx * ry - wy * rx)


# The per-pair helpers take plain numbers (the overlap, each body's state as tuples of floats)
# or a few loose arrays, never a record: records unpacked per pair inside the parallel loop
# cost an atomic reference-count increment and decrement per array and pair (measured 19 % on
# the overlap kernel at 4383bf7, see dem_core.engine.overlap._convex_overlap), and read inside
# numba's parallel loop they changed the results (touching pairs of a dense pack got zero
# forces, 1b91f05). The kernels unpack the records once per call, outside the loop.

#: The overlap of a pair found apart: (volume, centroid (3), normal (3), area), all zero.
_APART = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
#: The force and torques of a pair apart: (force on b (3), torque on a (3), torque on b (3)),
#: all zero. (The per-pair tuples are flat: nested ones unpacked inside the parallel loop
#: failed numba's parfor array analysis, "Dimension mismatch".)
_NO_WRENCH = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@nb.njit(cache=True, inline="always")
def _record_overlap(p, a, b, overlap, inverse_mass, pair_volume, contact):
    """Writes pair p's overlap volume (m^3) from ``overlap`` (volume m^3, centroid (3) m, unit
    normal (3) a into b, area m^2) and returns whether the pair touches (volume and area > 0).
    ``contact`` (P, 7) or (0, 7): when it has rows (the structure contact accounting is on,
    :meth:`dem_core.engine.simulation.Simulation.track_structure_contacts`), row p of a pair with
    a structure part (inverse mass 0) gets the overlap's area A0 m^2 (0 when apart), centroid
    (3, m, world) and unit normal (3, a into b) -- the contact law's own area and contact
    point; the rows of the other pairs are not written."""
    volume, cx, cy, cz, nx, ny, nz, area = overlap
    pair_volume[p] = volume
    if contact.shape[0] > 0 and (inverse_mass[a] == 0.0 or inverse_mass[b] == 0.0):
        touching = volume > 0.0 and area > 0.0
        contact[p, 0] = area if touching else 0.0
        contact[p, 1] = cx
        contact[p, 2] = cy
        contact[p, 3] = cz
        contact[p, 4] = nx
        contact[p, 5] = ny
        contact[p, 6] = nz
    return not (volume <= 0.0 or area <= 0.0)


@nb.njit(cache=True, inline="always")
def _contact_body(body, position, velocity, quaternion, omega_body, inverse_mass, young, friction,
                  lc_radius, is_rubble):
    """What the contact law reads of ``body``, as plain numbers: (centroid (3) m, centroid
    velocity (3) m/s, rotation rate (3) rad/s in the world frame, inverse mass 1/kg, Young's
    modulus Pa, friction coefficient, Lc radius m, is rubble)."""
    wx, wy, wz = quat_rotate_xyz(quaternion[body, 0], quaternion[body, 1], quaternion[body, 2],
                                 quaternion[body, 3], omega_body[body, 0], omega_body[body, 1],
                                 omega_body[body, 2])
    return (position[body, 0], position[body, 1], position[body, 2],
            velocity[body, 0], velocity[body, 1], velocity[body, 2], wx, wy, wz,
            inverse_mass[body], young[body], friction[body], lc_radius[body], is_rubble[body])


@nb.njit(cache=True, inline="always")
def _body_point_velocity(body_state, px, py, pz):
    """World velocity (m/s) of the material point (px, py, pz) m of a body given as
    :func:`_contact_body` returns it: v + ω × r, r from its centroid."""
    rx = px - body_state[0]
    ry = py - body_state[1]
    rz = pz - body_state[2]
    wx = body_state[6]
    wy = body_state[7]
    wz = body_state[8]
    return (body_state[3] + wy * rz - wz * ry,
            body_state[4] + wz * rx - wx * rz,
            body_state[5] + wx * ry - wy * rx)


@nb.njit(cache=True, inline="always")
def _pair_wrench(p, overlap, body_a, body_b, law, dt, spring):
    """(force on b (3) N, torque on a (3) N m, torque on b (3) N m), one flat tuple, of
    touching pair p from its overlap (as :func:`_record_overlap` takes it) and its bodies
    (:func:`_contact_body`; [0:3] centroid, [9] inverse mass, [10] Young's modulus, [11]
    friction, [12] Lc radius, [13] is rubble), eq. 6-13, 17-18, advancing its tangential spring
    spring[p]."""
    volume, cx, cy, cz, nx, ny, nz, area = overlap
    vax, vay, vaz = _body_point_velocity(body_a, cx, cy, cz)
    vbx, vby, vbz = _body_point_velocity(body_b, cx, cy, cz)
    y_pair = min(body_a[10], body_b[10])
    lc = contact_length(body_a[12], body_b[12], law.lc_factor, law.lc_fixed)
    m_red = 1.0 / (body_a[9] + body_b[9])
    mu = min(body_a[11], body_b[11])
    coh = law.coh_modulus if (body_a[13] and body_b[13]) else 0.0
    fx, fy, fz = contact_force(volume, area, (nx, ny, nz), (vbx - vax, vby - vay, vbz - vaz),
                               (y_pair, lc, m_red, mu, coh), law, dt, spring, p)
    rax = cx - body_a[0]
    ray = cy - body_a[1]
    raz = cz - body_a[2]
    rbx = cx - body_b[0]
    rby = cy - body_b[1]
    rbz = cz - body_b[2]
    return (fx, fy, fz,
            -(ray * fz - raz * fy), -(raz * fx - rax * fz), -(rax * fy - ray * fx),
            rby * fz - rbz * fy, rbz * fx - rbx * fz, rbx * fy - rby * fx)


@nb.njit(cache=True, inline="always")
def _apart_wrench(p, spring):
    """The wrench of pair p apart (all zero), its tangential spring reset."""
    spring[p, 0] = 0.0
    spring[p, 1] = 0.0
    spring[p, 2] = 0.0
    return _NO_WRENCH


@nb.njit(cache=True, inline="always")
def _store_wrench(p, wrench, pair_force, pair_torque_a, pair_torque_b):
    """Pair p's outputs from its wrench (:func:`_pair_wrench`): force[p] on b N, torque_a/b[p]
    N m."""
    pair_force[p, 0] = wrench[0]
    pair_force[p, 1] = wrench[1]
    pair_force[p, 2] = wrench[2]
    pair_torque_a[p, 0] = wrench[3]
    pair_torque_a[p, 1] = wrench[4]
    pair_torque_a[p, 2] = wrench[5]
    pair_torque_b[p, 0] = wrench[6]
    pair_torque_b[p, 1] = wrench[7]
    pair_torque_b[p, 2] = wrench[8]


@nb.njit(cache=True, inline="always")
def _settled_apart(p, a, b, polyhedra, world_aabb, position, pair_volume, pair_separator,
                   pair_axis):
    """Whether pair p is apart without its exact overlap (dem_core.engine.overlap): its boxes
    are apart, or, for a pair apart at the previous step (pair_volume[p], read before it is
    overwritten), its cached separating face or axis still separates it; updates those
    caches (separator -1 for a pair that touched)."""
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    if not (world_aabb[a, 0] <= world_aabb[b, 3] and world_aabb[b, 0] <= world_aabb[a, 3]
            and world_aabb[a, 1] <= world_aabb[b, 4]
            and world_aabb[b, 1] <= world_aabb[a, 4]
            and world_aabb[a, 2] <= world_aabb[b, 5]
            and world_aabb[b, 2] <= world_aabb[a, 5]):
        return True
    if pair_volume[p] <= 0.0:
        separator = separating_face(a, b, pair_separator[p], vertices, face_normal, face_d,
                                    face_offset, vert_offset)
        pair_separator[p] = separator
        if separator >= 0:
            return True
        # no face plane separates: an edge-edge separation, or touching
        hx = pair_axis[p, 0]
        hy = pair_axis[p, 1]
        hz = pair_axis[p, 2]
        if hx == 0.0 and hy == 0.0 and hz == 0.0:
            hx = position[b, 0] - position[a, 0]
            hy = position[b, 1] - position[a, 1]
            hz = position[b, 2] - position[a, 2]
        found, hx, hy, hz = separating_axis(a, b, hx, hy, hz, vertices, vert_offset,
                                            axis_margin(a, b, world_aabb))
        pair_axis[p, 0] = hx
        pair_axis[p, 1] = hy
        pair_axis[p, 2] = hz
        if found:
            return True
    else:
        pair_separator[p] = -1
    return False


@nb.njit(cache=True, parallel=True)
def pair_contact_kernel(active, pair_a, pair_b, polyhedra, world_aabb, scratch, bodies, is_rubble,
                        law, dt, pairs):
    """Contact forces of the candidate pairs listed in ``active`` (pair indices; all of them
    but those between two sleeping bodies, :mod:`dem_core.engine.sleep`) (eq. 6-13, 17-18), static
    chunks of pairs, one overlap scratch per chunk (results do not depend on the thread
    schedule). Pairs not listed keep their outputs. Records: polyhedra (:class:`Polyhedra`, world
    frame), world_aabb (B, 6), scratch (:class:`OverlapScratch`, one set per chunk), bodies
    (:class:`BodyArrays`), is_rubble (B,) bool (cohesion acts between rubble only), law
    (:class:`~dem_core.engine.contact_law.ContactLaw`), dt s (the springs' time), pairs
    (:class:`PairArrays`, written).

    Writes per pair p: force[p] (force on b, N), torque_a/b[p] (N m),
    volume[p] (overlap volume m^3, 0 when apart); spring[p] is the tangential history.
    separator[p] caches a separating face (global index, -1: none) of a pair that was apart
    at the previous step (volume[p] read before it is overwritten): in a dense pack about
    40 % of the pairs with overlapping boxes are apart, and the cached plane settles most of
    them at the cost of one plane test (see :func:`dem_core.engine.overlap.separating_face`).
    """
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    poly_c, masks_c, words_c, flags_c = scratch
    position, velocity, quaternion, omega_body, inverse_mass, young, friction, lc_radius = bodies
    (spring, pair_force, pair_torque_a, pair_torque_b, pair_volume, pair_separator, pair_axis,
     contact) = pairs
    n_pairs = active.shape[0]
    n_chunks = poly_c.shape[0]
    for chunk in nb.prange(n_chunks):
        start = (chunk * n_pairs) // n_chunks
        stop = ((chunk + 1) * n_pairs) // n_chunks
        poly = poly_c[chunk]
        masks = masks_c[chunk]
        words = words_c[chunk]
        flags = flags_c[chunk]
        for j in range(start, stop):
            p = active[j]
            a = pair_a[p]
            b = pair_b[p]
            overlap = _APART
            if not _settled_apart(p, a, b, polyhedra, world_aabb, position, pair_volume,
                                  pair_separator, pair_axis):
                overlap = _convex_overlap(
                    body_ranges(a, vert_offset, face_offset),
                    body_ranges(b, vert_offset, face_offset), vertices, face_normal, face_d,
                    loop_offset, loop_vertex, poly, masks, words, flags)
            if _record_overlap(p, a, b, overlap, inverse_mass, pair_volume, contact):
                wrench = _pair_wrench(
                    p, overlap,
                    _contact_body(a, position, velocity, quaternion, omega_body, inverse_mass,
                                  young, friction, lc_radius, is_rubble),
                    _contact_body(b, position, velocity, quaternion, omega_body, inverse_mass,
                                  young, friction, lc_radius, is_rubble), law, dt, spring)
            else:
                wrench = _apart_wrench(p, spring)
            _store_wrench(p, wrench, pair_force, pair_torque_a, pair_torque_b)


@nb.njit(cache=True, inline="always")
def _conj_rotate(q, body, vx, vy, vz):
    """R(q[body])^T v: a world vector into the body's frame."""
    return quat_rotate_xyz(q[body, 0], -q[body, 1], -q[body, 2], -q[body, 3], vx, vy, vz)


@nb.njit(cache=True, inline="always")
def _relative_quaternion(q, a, b):
    """conj(q_a) ⊗ q_b: b's orientation in a's frame."""
    aw = q[a, 0]
    ax = -q[a, 1]
    ay = -q[a, 2]
    az = -q[a, 3]
    bw = q[b, 0]
    bx = q[b, 1]
    by = q[b, 2]
    bz = q[b, 3]
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@nb.njit(cache=True, inline="always")
def _reused_overlap(g, a, b, position, quaternion, tolerance):
    """(reused, volume, cx, cy, cz, nx, ny, nz, area) of a pair from its reuse reference g
    (see :func:`pair_contact_reuse_kernel`): reused False (and zeros) when it has no reference
    (V0 = 0), moved or turned beyond the tolerance, or the first-order volume is not positive."""
    v0 = g[0]
    a0 = g[1]
    if v0 <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    limit = tolerance * (v0 / a0)       # tolerance x the overlap's depth h = V0/A0
    pax, pay, paz = quat_rotate_xyz(quaternion[a, 0], quaternion[a, 1], quaternion[a, 2],
                                    quaternion[a, 3], g[5], g[6], g[7])
    pbx, pby, pbz = quat_rotate_xyz(quaternion[b, 0], quaternion[b, 1], quaternion[b, 2],
                                    quaternion[b, 3], g[8], g[9], g[10])
    pax += position[a, 0]
    pay += position[a, 1]
    paz += position[a, 2]
    pbx += position[b, 0]
    pby += position[b, 1]
    pbz += position[b, 2]
    dx = pbx - pax
    dy = pby - pay
    dz = pbz - paz
    if not dx * dx + dy * dy + dz * dz <= limit * limit:   # (a NaN is not reused)
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    rw, rx, ry, rz = _relative_quaternion(quaternion, a, b)
    cos_half = abs(rw * g[11] + rx * g[12] + ry * g[13] + rz * g[14])
    if not 2.0 * math.acos(min(cos_half, 1.0)) * math.sqrt(a0) <= limit:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    nx, ny, nz = quat_rotate_xyz(quaternion[a, 0], quaternion[a, 1], quaternion[a, 2],
                                 quaternion[a, 3], g[2], g[3], g[4])
    volume = v0 - a0 * (nx * dx + ny * dy + nz * dz)
    if not volume > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return (True, volume, 0.5 * (pax + pbx), 0.5 * (pay + pby), 0.5 * (paz + pbz), nx, ny, nz,
            a0)


@nb.njit(cache=True, parallel=True)
def pair_contact_reuse_kernel(active, pair_a, pair_b, polyhedra, world_aabb, scratch, bodies,
                              is_rubble, law, dt, pairs, reuse):
    """:func:`pair_contact_kernel` with contact reuse (the accuracy knob
    SimulationParameters.contact_reuse):
    a touching pair whose relative pose moved little since its last exact overlap takes the
    overlap to first order from that one instead of intersecting the polyhedra again.

    With S = A0 n0 = -dV/d(translation of b) (dem_core.engine.overlap), the overlap after b moved by
    delta relative to a (at the contact point, both bodies' material points) is
    V = V0 - A0 n·delta + O(|delta|^2); n, the centroid and the area move with the pair. Used
    while |delta| <= tolerance·h and theta·sqrt(A0) <= tolerance·h, h = V0/A0 the overlap's
    depth and theta the relative rotation angle since the exact overlap; otherwise (and when
    the first-order volume is not positive) the exact overlap is taken and becomes the new
    reference. reuse (:class:`ContactReuse`): geometry (P, 15): V0 m^3 (0: no reference, the
    pair was apart at its last exact overlap), A0 m^2, the normal in a's frame (3), the contact
    point in a's and in b's frame (3 + 3, m), b's orientation in a's frame (4); reused (P,)
    bool, written for the listed pairs: the overlap was reused at this evaluation; tolerance
    the epsilon. Per-pair decisions from per-pair data: thread-count independent.
    """
    reuse_geometry, reused, tolerance = reuse
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    poly_c, masks_c, words_c, flags_c = scratch
    position, velocity, quaternion, omega_body, inverse_mass, young, friction, lc_radius = bodies
    (spring, pair_force, pair_torque_a, pair_torque_b, pair_volume, pair_separator, pair_axis,
     contact) = pairs
    n_pairs = active.shape[0]
    n_chunks = poly_c.shape[0]
    for chunk in nb.prange(n_chunks):
        start = (chunk * n_pairs) // n_chunks
        stop = ((chunk + 1) * n_pairs) // n_chunks
        poly = poly_c[chunk]
        masks = masks_c[chunk]
        words = words_c[chunk]
        flags = flags_c[chunk]
        for j in range(start, stop):
            p = active[j]
            a = pair_a[p]
            b = pair_b[p]
            was_reused, volume, cx, cy, cz, nx, ny, nz, area = _reused_overlap(
                reuse_geometry[p], a, b, position, quaternion, tolerance)
            reused[p] = was_reused
            if not was_reused:
                volume, cx, cy, cz, nx, ny, nz, area = _APART
                if not _settled_apart(p, a, b, polyhedra, world_aabb, position, pair_volume,
                                      pair_separator, pair_axis):
                    volume, cx, cy, cz, nx, ny, nz, area = _convex_overlap(
                        body_ranges(a, vert_offset, face_offset),
                        body_ranges(b, vert_offset, face_offset), vertices, face_normal,
                        face_d, loop_offset, loop_vertex, poly, masks, words, flags)
                g = reuse_geometry[p]
                g[0] = 0.0                     # no reference (V0 = 0) unless touching
                if volume > 0.0 and area > 0.0:
                    g[0] = volume
                    g[1] = area
                    g[2], g[3], g[4] = _conj_rotate(quaternion, a, nx, ny, nz)
                    g[5], g[6], g[7] = _conj_rotate(quaternion, a, cx - position[a, 0],
                                                    cy - position[a, 1], cz - position[a, 2])
                    g[8], g[9], g[10] = _conj_rotate(quaternion, b, cx - position[b, 0],
                                                     cy - position[b, 1], cz - position[b, 2])
                    g[11], g[12], g[13], g[14] = _relative_quaternion(quaternion, a, b)
            overlap = (volume, cx, cy, cz, nx, ny, nz, area)
            if _record_overlap(p, a, b, overlap, inverse_mass, pair_volume, contact):
                wrench = _pair_wrench(
                    p, overlap,
                    _contact_body(a, position, velocity, quaternion, omega_body, inverse_mass,
                                  young, friction, lc_radius, is_rubble),
                    _contact_body(b, position, velocity, quaternion, omega_body, inverse_mass,
                                  young, friction, lc_radius, is_rubble), law, dt, spring)
            else:
                wrench = _apart_wrench(p, spring)
            _store_wrench(p, wrench, pair_force, pair_torque_a, pair_torque_b)


@nb.njit(cache=True, parallel=True)
def plane_contact_kernel(dynamic, slots, planes, polyhedra, bounding_radius, poly_c, bodies, law,
                         dt, contacts):
    """Contacts of bodies with the static/moving planes.

    A plane is the solid half-space n·x <= d (n unit, pointing out of the solid into the free
    region, d m); the overlap is the exact clipped part of the body inside the solid, the force
    acts along +n at its centroid, and the contact area is the cut area. Same laws as the pairs
    (no cohesion), plane = infinite mass, Lc = lc_factor · r_body (or lc_fixed), μ the plane's
    own coefficient (not capped by the body's).
    Records: planes (:class:`PlaneArrays`), polyhedra (:class:`Polyhedra`, world frame),
    bounding_radius (B,) m, poly_c (chunks, 2, M, 4) clipping scratch, bodies
    (:class:`BodyArrays`), law (:class:`~dem_core.engine.contact_law.ContactLaw`, cohesion unused),
    dt s, contacts (:class:`PlaneContactArrays`, written).
    Adds to ext_force/ext_torque[body]; body_force[k, q] is the force of plane q on
    dynamic[k] (its reaction is minus that); overlap[body] the summed overlap (m^3).
    spring (len(dynamic), P, 3) is the tangential history per body slot and plane.
    Only the slots listed in ``slots`` (indices into ``dynamic``: the awake ones) are evaluated;
    the others keep their outputs.
    """
    plane_normal, plane_offset, plane_velocity, plane_young, plane_friction, plane_active = planes
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    position, velocity, quaternion, omega_body, inverse_mass, young, friction, lc_radius = bodies
    plane_spring, ext_force, ext_torque, plane_body_force, plane_overlap = contacts
    n_bodies = slots.shape[0]
    n_planes = plane_normal.shape[0]
    n_chunks = poly_c.shape[0]
    for chunk in nb.prange(n_chunks):
        start = (chunk * n_bodies) // n_chunks
        stop = ((chunk + 1) * n_bodies) // n_chunks
        poly = poly_c[chunk]
        for j in range(start, stop):
            k = slots[j]
            body = dynamic[k]
            plane_overlap[body] = 0.0
            for q in range(n_planes):
                for c in range(3):
                    plane_body_force[k, q, c] = 0.0
                nx = plane_normal[q, 0]
                ny = plane_normal[q, 1]
                nz = plane_normal[q, 2]
                height = (nx * position[body, 0] + ny * position[body, 1]
                          + nz * position[body, 2] - plane_offset[q])
                volume = 0.0
                cx = cy = cz = area = 0.0
                if plane_active[q] and height < bounding_radius[body]:
                    volume, cx, cy, cz, area = halfspace_clip_kernel(
                        body, plane_normal[q], plane_offset[q], vertices, face_normal, face_d,
                        face_offset, loop_offset, loop_vertex, vert_offset, poly)
                if volume <= 0.0 or area <= 0.0:
                    for c in range(3):
                        plane_spring[k, q, c] = 0.0
                    continue
                plane_overlap[body] += volume
                vx, vy, vz = _point_velocity(body, cx, cy, cz, position, velocity, quaternion,
                                             omega_body)
                # b = the body, a = the plane: u = v_body - v_plane, normal from plane into body
                y_pair = min(young[body], plane_young[q])
                lc = contact_length(lc_radius[body], np.inf, law.lc_factor, law.lc_fixed)
                m_red = 1.0 / inverse_mass[body]
                # a plane's coefficient is its own surface's (the pair rule min() is for two
                # bodies): a creation plane rougher than the rubble drags it along (ridge_creation)
                mu = plane_friction[q]
                spring_row = plane_spring[k]
                fx, fy, fz = contact_force(volume, area, (nx, ny, nz),
                                           (vx - plane_velocity[q, 0], vy - plane_velocity[q, 1],
                                            vz - plane_velocity[q, 2]),
                                           (y_pair, lc, m_red, mu, 0.0), law, dt, spring_row, q)
                plane_body_force[k, q, 0] = fx
                plane_body_force[k, q, 1] = fy
                plane_body_force[k, q, 2] = fz
                _add_force_at(body, fx, fy, fz, cx, cy, cz, position, ext_force, ext_torque)


@nb.njit(cache=True, parallel=True)
def submersion_kernel(bodies, water_level, polyhedra, bounding_radius, body_volume, poly_c,
                      position, sub_volume, sub_centroid):
    """Submerged volume (m^3) and centre of buoyancy (m) of each body below z = water_level;
    polyhedra (:class:`Polyhedra`, world frame), poly_c (chunks, 2, M, 4) clipping scratch.

    Bodies whose bounding sphere lies wholly below (above) the waterline are fully (not)
    submerged without clipping; the others are clipped exactly.
    """
    vertices, face_normal, face_d, face_offset, loop_offset, loop_vertex, vert_offset = polyhedra
    n_bodies = bodies.shape[0]
    n_chunks = poly_c.shape[0]
    up = np.array([0.0, 0.0, 1.0])
    for chunk in nb.prange(n_chunks):
        start = (chunk * n_bodies) // n_chunks
        stop = ((chunk + 1) * n_bodies) // n_chunks
        poly = poly_c[chunk]
        for k in range(start, stop):
            body = bodies[k]
            z = position[body, 2] - water_level
            if z >= bounding_radius[body]:
                sub_volume[body] = 0.0
                for c in range(3):
                    sub_centroid[body, c] = position[body, c]
            elif z <= -bounding_radius[body]:
                sub_volume[body] = body_volume[body]
                for c in range(3):
                    sub_centroid[body, c] = position[body, c]
            else:
                vol, cx, cy, cz, _ = halfspace_clip_kernel(
                    body, up, water_level, vertices, face_normal, face_d, face_offset,
                    loop_offset, loop_vertex, vert_offset, poly)
                sub_volume[body] = vol
                sub_centroid[body, 0] = cx
                sub_centroid[body, 1] = cy
                sub_centroid[body, 2] = cz


@nb.njit(cache=True)
def buoyancy_kernel(bodies, water_density, gravity, position, sub_volume, sub_centroid,
                    ext_force, ext_torque):
    """Buoyancy -ρ_w V_sub g at the centre of buoyancy (eq. 14); gravity (3,) m/s^2."""
    for k in nb.prange(bodies.shape[0]):
        body = bodies[k]
        scale = -water_density * sub_volume[body]
        fx = scale * gravity[0]
        fy = scale * gravity[1]
        fz = scale * gravity[2]
        _add_force_at(body, fx, fy, fz, sub_centroid[body, 0], sub_centroid[body, 1],
                      sub_centroid[body, 2], position, ext_force, ext_torque)


@nb.njit(cache=True)
def gravity_kernel(bodies, gravity, inverse_mass, ext_force):
    """Weight m g at the centroid (eq. 15)."""
    for k in nb.prange(bodies.shape[0]):
        body = bodies[k]
        m = 1.0 / inverse_mass[body]
        ext_force[body, 0] += m * gravity[0]
        ext_force[body, 1] += m * gravity[1]
        ext_force[body, 2] += m * gravity[2]


@nb.njit(cache=True, parallel=True)
def drag_kernel(bodies, water_density, drag_coefficient, mean_area, body_volume, sub_volume,
                inertia, state, dt, ext_force, ext_torque):
    """Quadratic drag (eq. 16) and rotational drag, scaled by the submerged fraction; state
    (:class:`BodyArrays`: velocity, quaternion, omega_body, inverse_mass, lc_radius read).

    Unconditionally stable (issue 19): drag can only take kinetic energy away. The force is
    F = -s v with s = ½ ρ_w C_d A f |v| (N s/m); over one step of ``dt`` it changes the velocity by
    -dt s/m v, which overshoots (reverses v and can grow it without bound) once dt s/m > 1. s is
    therefore capped at m/dt: the drag then stops the body's motion relative to the water within
    the step and no more. The rotational drag's s_rot = ½ ρ_w C_d A f r³ |ω| is capped at
    J_min/dt (J_min the smallest principal moment) for the same reason. Below the caps (every
    normal run) the forces are the explicit ones, bit for bit."""
    velocity = state.velocity
    quaternion = state.quaternion
    omega_body = state.omega_body
    inverse_mass = state.inverse_mass
    lc_radius = state.lc_radius
    for k in nb.prange(bodies.shape[0]):
        body = bodies[k]
        fraction = sub_volume[body] / body_volume[body]
        coef = 0.5 * water_density * drag_coefficient * mean_area[body] * fraction
        vx = velocity[body, 0]
        vy = velocity[body, 1]
        vz = velocity[body, 2]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        lin = coef * speed
        lin_cap = 1.0 / (inverse_mass[body] * dt)
        if lin > lin_cap:
            lin = lin_cap
        ext_force[body, 0] -= lin * vx
        ext_force[body, 1] -= lin * vy
        ext_force[body, 2] -= lin * vz
        wx, wy, wz = quat_rotate_xyz(quaternion[body, 0], quaternion[body, 1],
                                     quaternion[body, 2], quaternion[body, 3],
                                     omega_body[body, 0], omega_body[body, 1],
                                     omega_body[body, 2])
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        r = lc_radius[body]
        rot = coef * r * r * r * rate
        rot_cap = min(inertia[body, 0], inertia[body, 1], inertia[body, 2]) / dt
        if rot > rot_cap:
            rot = rot_cap
        ext_torque[body, 0] -= rot * wx
        ext_torque[body, 1] -= rot * wy
        ext_torque[body, 2] -= rot * wz


@nb.njit(cache=True, parallel=True)
def gather_kernel(bodies, body_pair_offset, body_pair_index, pair_a, pair_force, pair_torque_a,
                  pair_torque_b, ext_force, ext_torque, force, torque):
    """force/torque[i] = ext[i] + the pair contributions of body i, summed in the fixed order of
    its CSR list (deterministic, no races), for each i in ``bodies``."""
    for k in nb.prange(bodies.shape[0]):
        i = bodies[k]
        fx = ext_force[i, 0]
        fy = ext_force[i, 1]
        fz = ext_force[i, 2]
        tx = ext_torque[i, 0]
        ty = ext_torque[i, 1]
        tz = ext_torque[i, 2]
        for m in range(body_pair_offset[i], body_pair_offset[i + 1]):
            p = body_pair_index[m]
            if pair_a[p] == i:
                fx -= pair_force[p, 0]
                fy -= pair_force[p, 1]
                fz -= pair_force[p, 2]
                tx += pair_torque_a[p, 0]
                ty += pair_torque_a[p, 1]
                tz += pair_torque_a[p, 2]
            else:
                fx += pair_force[p, 0]
                fy += pair_force[p, 1]
                fz += pair_force[p, 2]
                tx += pair_torque_b[p, 0]
                ty += pair_torque_b[p, 1]
                tz += pair_torque_b[p, 2]
        force[i, 0] = fx
        force[i, 1] = fy
        force[i, 2] = fz
        torque[i, 0] = tx
        torque[i, 1] = ty
        torque[i, 2] = tz


@nb.njit(cache=True)
def structure_wrench_kernel(kinematic_bodies, body_struct, struct_position, position, force,
                            torque, struct_force, struct_moment, struct_force_sum,
                            struct_moment_sum):
    """Force (N) and moment (N m, about the structure's pose point, world axes) on each
    structure from the forces on its parts; also added to the *_sum accumulators."""
    for s in range(struct_force.shape[0]):
        for c in range(3):
            struct_force[s, c] = 0.0
            struct_moment[s, c] = 0.0
    for k in range(kinematic_bodies.shape[0]):
        b = kinematic_bodies[k]
        s = body_struct[b]
        rx = position[b, 0] - struct_position[s, 0]
        ry = position[b, 1] - struct_position[s, 1]
        rz = position[b, 2] - struct_position[s, 2]
        fx = force[b, 0]
        fy = force[b, 1]
        fz = force[b, 2]
        struct_force[s, 0] += fx
        struct_force[s, 1] += fy
        struct_force[s, 2] += fz
        struct_moment[s, 0] += torque[b, 0] + ry * fz - rz * fy
        struct_moment[s, 1] += torque[b, 1] + rz * fx - rx * fz
        struct_moment[s, 2] += torque[b, 2] + rx * fy - ry * fx
    for s in range(struct_force.shape[0]):
        for c in range(3):
            struct_force_sum[s, c] += struct_force[s, c]
            struct_moment_sum[s, c] += struct_moment[s, c]


@nb.njit(cache=True)
def structure_contact_kernel(struct_pairs, pair_a, pair_b, pairs, part_of_body, body_struct,
                             struct_position, struct_quaternion, region_x, bottom_cos, loads):
    """Where the bodies push on the structures, from the pairs' own contact results (no second
    physics): for each pair in ``struct_pairs`` (the pairs with one structure part, indices
    into the pair arrays) that touches (contact area > 0, ``pairs.contact`` as written by the
    pair kernels, with its force ``pairs.force``), its contact area m^2 is added to
    ``loads.part_area[part]`` (K,, :class:`StructureLoads`), part =
    ``part_of_body`` of its structure body, and its force on the part (N, world axes) and its
    area to the region of its contact point: region = 2 i + (0 bottom, 1 side), i the
    interval of ``region_x`` (m, increasing interior bounds, structure frame x) holding the
    contact point's x in its structure's frame, bottom when the contact normal's z component
    in that frame has |n_z| >= bottom_cos. ``region_force`` (R, 3), ``region_area`` (R,) with
    R = 2 (len(region_x) + 1). All outputs are overwritten. A pair between two structure parts
    is skipped."""
    pair_force = pairs.force
    contact = pairs.contact
    part_area, region_force, region_area = loads
    part_area[:] = 0.0
    region_force[:] = 0.0
    region_area[:] = 0.0
    n_bounds = region_x.shape[0]
    for j in range(struct_pairs.shape[0]):
        p = struct_pairs[j]
        area = contact[p, 0]
        if not area > 0.0:
            continue
        a = pair_a[p]
        b = pair_b[p]
        ka = part_of_body[a]
        kb = part_of_body[b]
        if ka >= 0 and kb >= 0:
            continue
        if kb >= 0:
            body, part, sign = b, kb, 1.0
        else:
            body, part, sign = a, ka, -1.0
        part_area[part] += area
        s = body_struct[body]
        q = struct_quaternion[s]
        # the contact point and normal in the structure's frame: R(q)^T v
        x, _, _ = quat_rotate_xyz(q[0], -q[1], -q[2], -q[3],
                                  contact[p, 1] - struct_position[s, 0],
                                  contact[p, 2] - struct_position[s, 1],
                                  contact[p, 3] - struct_position[s, 2])
        _, _, nz = quat_rotate_xyz(q[0], -q[1], -q[2], -q[3], contact[p, 4], contact[p, 5],
                                   contact[p, 6])
        i = 0
        while i < n_bounds and x >= region_x[i]:
            i += 1
        r = 2 * i + (0 if abs(nz) >= bottom_cos else 1)
        region_force[r, 0] += sign * pair_force[p, 0]
        region_force[r, 1] += sign * pair_force[p, 1]
        region_force[r, 2] += sign * pair_force[p, 2]
        region_area[r] += area


@nb.njit(cache=True)
def contact_summary_kernel(pair_a, pair_b, pair_volume, body_volume):
    """(touching pairs, largest overlap volume / the smaller body's volume) over the pair list,
    one pass (a diagnostic read at every step of a monolithic ship run)."""
    touching = 0
    largest = 0.0
    for p in range(pair_a.shape[0]):
        v = pair_volume[p]
        if v > 0.0:
            touching += 1
            largest = max(largest, v / min(body_volume[pair_a[p]], body_volume[pair_b[p]]))
    return touching, largest


@nb.njit(cache=True)
def kinetic_energy_kernel(bodies, inverse_mass, velocity, inertia, omega_body):
    """J: translational + rotational kinetic energy of ``bodies``, summed in their order."""
    translational = 0.0
    rotational = 0.0
    for k in range(bodies.shape[0]):
        i = bodies[k]
        translational += (velocity[i, 0] ** 2 + velocity[i, 1] ** 2
                          + velocity[i, 2] ** 2) / inverse_mass[i]
        rotational += (inertia[i, 0] * omega_body[i, 0] ** 2 + inertia[i, 1] * omega_body[i, 1] ** 2
                       + inertia[i, 2] * omega_body[i, 2] ** 2)
    return 0.5 * translational + 0.5 * rotational


@nb.njit(cache=True)
def guard_kernel(dynamic_bodies, state, body_pair_offset, body_pair_index, pair_volume,
                 plane_overlap, body_volume, bounding_radius, limits):
    """First problem found, as (code, body, value): code 0 none, 1 non-finite state (value: the
    offending sum), 2 the body's total overlap volume (with all other bodies and planes) above
    ``max_overlap_fraction`` of its own volume (value: that fraction), 3 the body's centroid
    farther than ``domain_radius`` (m, max-norm) from ``domain_centre`` (value: that distance),
    4 the body's fastest point |v| + |ω| r_bound above ``speed_limit`` m/s (value: that speed).
    state (:class:`BodyArrays`: position, quaternion, velocity, omega_body read), limits
    (:class:`GuardLimits`)."""
    position = state.position
    quaternion = state.quaternion
    velocity = state.velocity
    omega_body = state.omega_body
    max_overlap_fraction, domain_centre, domain_radius, speed_limit = limits
    for k in range(dynamic_bodies.shape[0]):
        b = dynamic_bodies[k]
        total = 0.0
        for c in range(3):
            total += position[b, c] + velocity[b, c] + omega_body[b, c]
        total += quaternion[b, 0] + quaternion[b, 1] + quaternion[b, 2] + quaternion[b, 3]
        overlap = plane_overlap[b]
        for m in range(body_pair_offset[b], body_pair_offset[b + 1]):
            overlap += pair_volume[body_pair_index[m]]
        if not math.isfinite(total + overlap):
            return 1, b, total + overlap
        fraction = overlap / body_volume[b]
        if fraction > max_overlap_fraction:
            return 2, b, fraction
        distance = 0.0
        for c in range(3):
            distance = max(distance, abs(position[b, c] - domain_centre[c]))
        if distance > domain_radius:
            return 3, b, distance
        speed = math.sqrt(velocity[b, 0] ** 2 + velocity[b, 1] ** 2 + velocity[b, 2] ** 2) \
            + bounding_radius[b] * math.sqrt(omega_body[b, 0] ** 2 + omega_body[b, 1] ** 2
                                             + omega_body[b, 2] ** 2)
        if speed > speed_limit:
            return 4, b, speed
    return 0, -1, 0.0
