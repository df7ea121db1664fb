"""Explicit rigid-body integration: velocity Verlet for translation, a symplectic splitting for
rotation (source study eq. 42-43), prescribed motion of kinematic structures and planes, and the
time-step rule.

State convention (see :mod:`dem_core.engine.world`):

- ``position`` (B,3) m, world frame, body centroid.
- ``quaternion`` (B,4) unit (w, x, y, z), body-to-world rotation; the body frame is the
  principal frame, so the inertia is the diagonal ``inertia`` (B,3) kg m^2 (eq. 42-43: "initial
  orientation equal to principal axes").
- ``velocity`` (B,3) m/s world frame.
- ``omega_body`` (B,3) rad/s angular velocity in the BODY (principal) frame.
- ``force`` (B,3) N and ``torque`` (B,3) N m, both in the WORLD frame, torque about the centroid.

Scheme, one step of length dt (kick-drift-kick, second order, time reversible):

1. half kick   v += dt/2 F/m;  L_b += dt/2 R^T tau    (L_b = J omega_body, body angular momentum)
2. drift       x += dt v;  free rigid-body rotation for dt with the current L (below)
3. new forces F, tau at the new pose; velocity-dependent forces (damping, friction, drag) see
   the half-step velocities, so they are first-order accurate in dt (the conservative ones are
   second order)
4. half kick   as in 1.

The free rotation is Euler's equation J dω/dt = Jω × ω + τ (eq. 43; equivalently
dL/dt = τ - ω × Jω in the body frame, with L = Jω, eq. 42) with τ = 0, integrated by the
Dullweber-Reich-Leimkuhler splitting: exact rotations about the principal axes x(dt/2),
y(dt/2), z(dt), y(dt/2), x(dt/2). Each sub-rotation by θ = dt L_k / J_k about body axis k updates
q ← q ⊗ (cos θ/2, sin θ/2 e_k) and rotates L_b by -θ about e_k. The world angular momentum is
conserved exactly and the energy error stays bounded (no drift), which is what the torque-free and
intermediate-axis tests check. The quaternion update is therefore the exact rotation of each
sub-step, renormalised to guard against round-off.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from dem_core.engine.contact_law import characteristic_length, contact_length, contact_stiffness, stiffness
from dem_core.engine.quaternion import quat_multiply_into, quat_rotate_xyz

__all__ = [
    "kick_drift_kernel",
    "kick_kernel",
    "advance_structures_kernel",
    "advance_planes_kernel",
    "stable_time_step",
]


@nb.njit(cache=True, inline="always")
def _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, axis, theta):
    """One DRL sub-rotation by ``theta`` (rad) about body axis ``axis``.

    Returns (q ⊗ (cos θ/2, sin θ/2 e_axis), L rotated by -θ about e_axis); cos θ and sin θ come
    from the half angle (double-angle formulas): two trigonometric calls per sub-rotation.
    """
    c = math.cos(0.5 * theta)
    s = math.sin(0.5 * theta)
    cf = c * c - s * s
    sf = 2.0 * s * c
    if axis == 0:
        return (q0 * c - q1 * s, q1 * c + q0 * s, q2 * c + q3 * s, q3 * c - q2 * s,
                lx, cf * ly + sf * lz, -sf * ly + cf * lz)
    elif axis == 1:
        return (q0 * c - q2 * s, q1 * c - q3 * s, q2 * c + q0 * s, q3 * c + q1 * s,
                cf * lx - sf * lz, ly, sf * lx + cf * lz)
    return (q0 * c - q3 * s, q1 * c + q2 * s, q2 * c - q1 * s, q3 * c + q0 * s,
            cf * lx + sf * ly, -sf * lx + cf * ly, lz)


@nb.njit(cache=True, inline="always")
def _free_rotation(q0, q1, q2, q3, lx, ly, lz, jx, jy, jz, dt):
    """DRL splitting of the torque-free rotation: x(dt/2), y(dt/2), z(dt), y(dt/2), x(dt/2).

    (q, body angular momentum L_b, principal inertia J) in, (q renormalised, L_b) out; scalars
    only, so the per-body loop allocates nothing.
    """
    h = 0.5 * dt
    q0, q1, q2, q3, lx, ly, lz = _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, 0, h * lx / jx)
    q0, q1, q2, q3, lx, ly, lz = _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, 1, h * ly / jy)
    q0, q1, q2, q3, lx, ly, lz = _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, 2, dt * lz / jz)
    q0, q1, q2, q3, lx, ly, lz = _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, 1, h * ly / jy)
    q0, q1, q2, q3, lx, ly, lz = _rotation_about_axis(q0, q1, q2, q3, lx, ly, lz, 0, h * lx / jx)
    norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / norm, q1 / norm, q2 / norm, q3 / norm, lx, ly, lz


@nb.njit(cache=True, inline="always")
def _half_kick(body, velocity, omega_body, quaternion, inverse_mass, inertia, force, torque,
               half_dt):
    velocity[body, 0] += half_dt * force[body, 0] * inverse_mass[body]
    velocity[body, 1] += half_dt * force[body, 1] * inverse_mass[body]
    velocity[body, 2] += half_dt * force[body, 2] * inverse_mass[body]
    # world torque into the body frame: R^T tau = rotation by the conjugate quaternion
    tx, ty, tz = quat_rotate_xyz(quaternion[body, 0], -quaternion[body, 1], -quaternion[body, 2],
                                 -quaternion[body, 3], torque[body, 0], torque[body, 1],
                                 torque[body, 2])
    omega_body[body, 0] += half_dt * tx / inertia[body, 0]
    omega_body[body, 1] += half_dt * ty / inertia[body, 1]
    omega_body[body, 2] += half_dt * tz / inertia[body, 2]


@nb.njit(cache=True, parallel=True)
def kick_drift_kernel(dynamic_bodies, position, quaternion, velocity, omega_body, inverse_mass,
                      inertia, force, torque, dt):
    """Steps 1-2 of the scheme for the bodies listed in ``dynamic_bodies`` (int64 indices)."""
    half_dt = 0.5 * dt
    for k in nb.prange(dynamic_bodies.shape[0]):
        body = dynamic_bodies[k]
        _half_kick(body, velocity, omega_body, quaternion, inverse_mass, inertia, force, torque,
                   half_dt)
        position[body, 0] += dt * velocity[body, 0]
        position[body, 1] += dt * velocity[body, 1]
        position[body, 2] += dt * velocity[body, 2]
        jx = inertia[body, 0]
        jy = inertia[body, 1]
        jz = inertia[body, 2]
        q0, q1, q2, q3, lx, ly, lz = _free_rotation(
            quaternion[body, 0], quaternion[body, 1], quaternion[body, 2], quaternion[body, 3],
            jx * omega_body[body, 0], jy * omega_body[body, 1], jz * omega_body[body, 2],
            jx, jy, jz, dt)
        quaternion[body, 0] = q0
        quaternion[body, 1] = q1
        quaternion[body, 2] = q2
        quaternion[body, 3] = q3
        omega_body[body, 0] = lx / jx
        omega_body[body, 1] = ly / jy
        omega_body[body, 2] = lz / jz


@nb.njit(cache=True, parallel=True)
def kick_kernel(dynamic_bodies, quaternion, velocity, omega_body, inverse_mass, inertia, force,
                torque, dt):
    """Step 4 of the scheme: the closing half kick with the new forces."""
    half_dt = 0.5 * dt
    for k in nb.prange(dynamic_bodies.shape[0]):
        body = dynamic_bodies[k]
        _half_kick(body, velocity, omega_body, quaternion, inverse_mass, inertia, force, torque,
                   half_dt)


@nb.njit(cache=True)
def advance_structures_kernel(struct_position, struct_quaternion, struct_velocity, struct_omega,
                              dt, parts, kinematic_bodies, state):
    """Move prescribed-motion structures by dt and place their subpart bodies ``kinematic_bodies``.
    parts: (body_struct (B,) int, body_rel_position (B, 3) m, body_rel_quaternion (B, 4)), each
    body's structure and pose in it; state: :class:`~dem_core.engine.forces.BodyArrays` (position,
    quaternion, velocity, omega_body written).

    A structure s has a pose (struct_position (S,3) m, struct_quaternion (S,4)) and a world
    velocity / angular velocity (struct_velocity, struct_omega, (S,3)) held constant over the step:
    X += V dt, Q ← exp(ω dt) ⊗ Q (exact rotation). With dt = 0 it only places the subparts.
    Subpart body b: x_b = X + R(Q) r_b, q_b = Q ⊗ q_rel_b, v_b = V + ω × (x_b - X),
    omega_body_b = R(q_b)^T ω.
    """
    body_struct, body_rel_position, body_rel_quaternion = parts
    position = state.position
    quaternion = state.quaternion
    velocity = state.velocity
    omega_body = state.omega_body
    dq = np.empty(4)
    tmp = np.empty(4)
    for s in range(struct_position.shape[0]):
        struct_position[s, 0] += dt * struct_velocity[s, 0]
        struct_position[s, 1] += dt * struct_velocity[s, 1]
        struct_position[s, 2] += dt * struct_velocity[s, 2]
        wx, wy, wz = struct_omega[s, 0], struct_omega[s, 1], struct_omega[s, 2]
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        if rate * dt > 0.0:
            half = 0.5 * rate * dt
            sh = math.sin(half) / rate
            dq[0] = math.cos(half)
            dq[1] = sh * wx
            dq[2] = sh * wy
            dq[3] = sh * wz
            quat_multiply_into(dq, struct_quaternion[s], tmp)
            norm = math.sqrt(tmp[0] ** 2 + tmp[1] ** 2 + tmp[2] ** 2 + tmp[3] ** 2)
            for c in range(4):
                struct_quaternion[s, c] = tmp[c] / norm
    for k in range(kinematic_bodies.shape[0]):
        b = kinematic_bodies[k]
        s = body_struct[b]
        Q = struct_quaternion[s]
        rx, ry, rz = quat_rotate_xyz(Q[0], Q[1], Q[2], Q[3], body_rel_position[b, 0],
                                     body_rel_position[b, 1], body_rel_position[b, 2])
        position[b, 0] = struct_position[s, 0] + rx
        position[b, 1] = struct_position[s, 1] + ry
        position[b, 2] = struct_position[s, 2] + rz
        quat_multiply_into(Q, body_rel_quaternion[b], tmp)
        for c in range(4):
            quaternion[b, c] = tmp[c]
        wx, wy, wz = struct_omega[s, 0], struct_omega[s, 1], struct_omega[s, 2]
        velocity[b, 0] = struct_velocity[s, 0] + wy * rz - wz * ry
        velocity[b, 1] = struct_velocity[s, 1] + wz * rx - wx * rz
        velocity[b, 2] = struct_velocity[s, 2] + wx * ry - wy * rx
        ox, oy, oz = quat_rotate_xyz(tmp[0], -tmp[1], -tmp[2], -tmp[3], wx, wy, wz)
        omega_body[b, 0] = ox
        omega_body[b, 1] = oy
        omega_body[b, 2] = oz


@nb.njit(cache=True)
def advance_planes_kernel(plane_normal, plane_offset, plane_velocity, dt):
    """Planes n·x = d move with their prescribed velocity: d += dt n·v."""
    for p in range(plane_normal.shape[0]):
        plane_offset[p] += dt * (plane_normal[p, 0] * plane_velocity[p, 0]
                                 + plane_normal[p, 1] * plane_velocity[p, 1]
                                 + plane_normal[p, 2] * plane_velocity[p, 2])


@nb.njit(cache=True)
def _stiffest_body_pair(mass, young, face_area, radius, lc_factor, lc_fixed, yt_ratio):
    """min over body pairs i < j of m_red/k (s^2): all pairs, O(B^2) once per simulation."""
    best = np.inf
    n = mass.size
    for i in range(n):
        for j in range(i + 1, n):
            y = min(young[i], young[j])
            area = min(face_area[i], face_area[j])
            lc = contact_length(radius[i], radius[j], lc_factor, lc_fixed)
            k = contact_stiffness(y, area, lc, yt_ratio)
            m_red = mass[i] * mass[j] / (mass[i] + mass[j])
            if m_red / k < best:
                best = m_red / k
    return best


def stable_time_step(frac, dynamic_mass, dynamic_young, dynamic_max_face_area, dynamic_radius,
                     lc_factor, lc_fixed, tangential_stiffness_ratio, partner_young_max,
                     structure_young=None, structure_max_face_area=None,
                     structure_radius=None):
    """Time step dt = frac · sqrt(m / k) of the stiffest possible contact (SPEC §2; frac = 0.1 in
    Tables 8 and 10; frac also covers a body touching several partners at once, source §4.2.1).

    Exact rule: the minimum over every possible contact of m_red / k, where

        k_n = Y · A / Lc            (normal, k = Y·A/Lc from eq. 7)
        k_t = ratio · Y · Lc         (tangential spring k_t = Y_t·Lc, eq. 13)
        k   = max(k_n, k_t)

    - body pair i, j: Y = min(Y_i, Y_j) (eq. 7 takes the pair's smaller modulus), A the smaller of
      the two bodies' largest face areas (a flat face-to-face contact cannot be larger than the
      smaller face), Lc = Lc(r_i, r_j), m_red = m_i m_j / (m_i + m_j);
    - body i against a plane (infinite mass): Y = min(Y_i, largest partner modulus), A = A_i,
      Lc = Lc(r_i, ∞), m_red = m_i;
    - body i against each part j of a prescribed structure (infinite mass; ``structure_*``, the
      parts' moduli, largest face areas and radii): Y = min(Y_i, Y_j), A = min(A_i, A_j),
      Lc = Lc(r_i, r_j) as the contact kernel takes it, m_red = m_i. A part of finite size
      gives a shorter Lc than a plane, so a stiffer normal contact (a block on a plate its own
      size: twice the plane's k_n);

    Lc and k are the rules of :mod:`dem_core.engine.contact_law`. Pairing the smallest mass with
    the largest face of another body (m_min / k_max) would be 5–10 times more restrictive for
    beta-distributed rubble, with no contact that stiff and that light existing.
    """
    if not (0.0 < frac <= 1.0):
        raise ValueError(f"frac must be in (0, 1]; got {frac!r}")
    m = np.ascontiguousarray(dynamic_mass, dtype=float)
    if m.size == 0:
        raise ValueError("stable_time_step: no dynamic bodies")
    young = np.ascontiguousarray(dynamic_young, dtype=float)
    area = np.ascontiguousarray(dynamic_max_face_area, dtype=float)
    radius = np.ascontiguousarray(dynamic_radius, dtype=float)
    # against a plane / structure of infinite mass
    y_wall = np.minimum(young, partner_young_max)
    lc_wall = characteristic_length(radius, np.inf, lc_factor, lc_fixed)
    k_wall = stiffness(y_wall, area, lc_wall, tangential_stiffness_ratio)
    ratio = float(np.min(m / k_wall))
    if structure_radius is not None:
        for y_part, a_part, r_part in zip(np.asarray(structure_young, dtype=float),
                                          np.asarray(structure_max_face_area, dtype=float),
                                          np.asarray(structure_radius, dtype=float)):
            y = np.minimum(young, y_part)
            lc = characteristic_length(radius, r_part, lc_factor, lc_fixed)
            k = stiffness(y, np.minimum(area, a_part), lc, tangential_stiffness_ratio)
            ratio = min(ratio, float(np.min(m / k)))
    if m.size > 1:
        ratio = min(ratio, _stiffest_body_pair(m, young, area, radius, float(lc_factor),
                                               float(lc_fixed), float(tangential_stiffness_ratio)))
    return frac * math.sqrt(ratio)
