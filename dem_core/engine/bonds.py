"""Freeze bonds between rubble pieces (effect ``freeze_bonds``; assumed model, the source names
the mechanism only).

Why: the source study (§4.2.2, after Serré 2011) explains the punch test's first peak by freeze
bonds, which form because the buoyancy keeps the rubble in close contact: "when the ice blocks
come to rest after the ridge formation, the water trapped in the contact points freezes". A
ridge of loose plates under buoyancy is not in equilibrium in the prescribed shape: freed from
its walls, the keel's lower half floats up and out (docs/validation.md, "At rest"). The tank
ridge keeps its shape because its pieces are frozen together; so does a ridge built here when
its creation forms these bonds while the pack still holds the profile.

Model (a bond in parallel with the contact, after Potyondy and Cundall's bonded-particle
model; every choice assumed):

- A bond joins two rubble pieces a, b that touch when it forms, at their contact point c (the
  overlap centroid), with the contact area A0 of that moment as its area A. It anchors c in
  each body's frame: r_a = R_a^T (c - x_a), r_b = R_b^T (c - x_b).
- Its force on b is F = -k d - c_d u, d = p_b - p_a the separation of the two anchors now
  (zero when formed), u the velocity of p_b relative to p_a, -F on a, each at its anchor
  (torques r x F, eq. 17-18). k = Y A / Lc, the contact law's normal stiffness (eq. 7) for
  that area, so the time-step rule's stiffest contact bounds it too; c_d = 2 γ_n sqrt(m_red k)
  with the contact law's γ_n (0 without the ``damping`` effect).
- It resists the pieces' relative rotation too: a moment M = -k_r θ - c_r (ω_b - ω_a) on b
  (the opposite on a), θ the rotation vector of b relative to a since the bond formed (world
  frame), k_r = Y I / Lc = k A / (4 π) the bending stiffness of a circular patch of area A
  (I = A² / (4 π)), the same for twist (assumed), c_r = 2 γ_n sqrt(k_r i_red) with i_red the
  pair's reduced smallest principal moment. Why: a point bond lets bonded plates hinge (the
  Table 10 slice, seed 2, with point bonds that never broke lost 6 % of its half-depth width;
  with this moment 0.4 %). A rotation spring as stiff as the time step allows (k_r = k i_red
  / m_red, 40 times this) drew the moments the patches cannot carry: 75 % of the bonds broke
  at 5 kPa, against 8-10 % with this one.
- It breaks, for good, when the stress of its spring force and moment on the patch exceeds
  the bond strength on a circular patch of area A: |k d| / A + |k_r θ| R / I > σ_b,
  R = sqrt(A / π), I = A² / (4 π) (σ_b =
  ``freeze_bond_strength``, Pa). A broken bond does not form again: freezing takes far longer
  than a structure run.
- The springs are conservative (potential ½ k |d|² + ½ k_r |θ|², θ small): a bonded pair
  without damping keeps its energy, and oscillates at sqrt(k / m_red).

Bodies asleep keep their frozen loads (:mod:`dem_core.engine.sleep`): a bond acts on its awake
bodies only, and not at all while both sleep.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

from dem_core.engine.contact_law import contact_length
from dem_core.engine.forces import _add_force_at, _point_velocity
from dem_core.engine.quaternion import quat_rotate_xyz

__all__ = ["BondArrays", "BondTerm", "bond_kernel", "bonds_from_points", "bond_world_state"]

#: The bonds (K of them) as structure-of-arrays: body_a, body_b (K,) int64; anchor_a, anchor_b
#: (K, 3) m, the anchors in each body's frame; rest (K, 4) the relative orientation
#: conj(q_a) ⊗ q_b when the bond formed; area (K,) m^2; intact (K,) bool (written).
BondArrays = namedtuple("BondArrays", "body_a body_b anchor_a anchor_b rest area intact")


def empty_bonds() -> BondArrays:
    return BondArrays(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)),
                      np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.bool_))


@nb.njit(cache=True, inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@nb.njit(cache=True, inline="always")
def _world_error(quaternion, a, b, rest, k):
    """e = q_b ⊗ conj(rest_k) ⊗ conj(q_a): b's rotation relative to a since the bond formed,
    world frame (identity then)."""
    qa, qb = quaternion[a], quaternion[b]
    w, x, y, z = _qmul(qb[0], qb[1], qb[2], qb[3], rest[k, 0], -rest[k, 1], -rest[k, 2],
                       -rest[k, 3])
    return _qmul(w, x, y, z, qa[0], -qa[1], -qa[2], -qa[3])


@nb.njit(cache=True, inline="always")
def _rotation_vector(w, x, y, z):
    """The rotation vector (rad) of unit quaternion (w, x, y, z), the short way round."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    angle = 2.0 * math.atan2(s, w)
    return angle * x / s, angle * y / s, angle * z / s


@nb.njit(cache=True)
def _rest_kernel(body_a, body_b, rotation, quaternion, rest):
    """rest_k = conj(q_a) ⊗ conj(e_k) ⊗ q_b from the world-frame error e_k now."""
    for k in range(body_a.shape[0]):
        qa, qb = quaternion[body_a[k]], quaternion[body_b[k]]
        w, x, y, z = _qmul(qa[0], -qa[1], -qa[2], -qa[3], rotation[k, 0], -rotation[k, 1],
                           -rotation[k, 2], -rotation[k, 3])
        rest[k, 0], rest[k, 1], rest[k, 2], rest[k, 3] = _qmul(w, x, y, z, qb[0], qb[1], qb[2],
                                                               qb[3])


@nb.njit(cache=True)
def _error_kernel(body_a, body_b, rest, quaternion, rotation):
    for k in range(body_a.shape[0]):
        rotation[k, 0], rotation[k, 1], rotation[k, 2], rotation[k, 3] = _world_error(
            quaternion, body_a[k], body_b[k], rest, k)


@nb.njit(cache=True)
def _to_body(position, quaternion, body, px, py, pz):
    q = quaternion[body]
    return quat_rotate_xyz(q[0], -q[1], -q[2], -q[3], px - position[body, 0],
                           py - position[body, 1], pz - position[body, 2])


@nb.njit(cache=True)
def _to_world(position, quaternion, body, rx, ry, rz):
    q = quaternion[body]
    x, y, z = quat_rotate_xyz(q[0], q[1], q[2], q[3], rx, ry, rz)
    return x + position[body, 0], y + position[body, 1], z + position[body, 2]


@nb.njit(cache=True)
def _anchors_kernel(body, points, position, quaternion, anchors):
    for k in range(body.shape[0]):
        anchors[k, 0], anchors[k, 1], anchors[k, 2] = _to_body(
            position, quaternion, body[k], points[k, 0], points[k, 1], points[k, 2])


@nb.njit(cache=True)
def _points_kernel(body, anchors, position, quaternion, points):
    for k in range(body.shape[0]):
        points[k, 0], points[k, 1], points[k, 2] = _to_world(
            position, quaternion, body[k], anchors[k, 0], anchors[k, 1], anchors[k, 2])


def bonds_from_points(body_a, body_b, point_a, point_b, rotation, area, position,
                      quaternion) -> BondArrays:
    """Intact bonds from their anchors' world points (K, 3) m on each body and b's rotation
    relative to a since they formed (K, 4) (world frame; identity for new bonds) at the
    bodies' ``position`` (B, 3) / ``quaternion`` (B, 4) now (a ridge file's or new contacts').
    World quantities, so a body frame chosen anew on loading changes nothing."""
    body_a = np.ascontiguousarray(body_a, dtype=np.int64)
    body_b = np.ascontiguousarray(body_b, dtype=np.int64)
    anchor_a, anchor_b = np.empty((body_a.size, 3)), np.empty((body_b.size, 3))
    _anchors_kernel(body_a, np.ascontiguousarray(point_a, dtype=float), position, quaternion,
                    anchor_a)
    _anchors_kernel(body_b, np.ascontiguousarray(point_b, dtype=float), position, quaternion,
                    anchor_b)
    rest = np.empty((body_a.size, 4))
    _rest_kernel(body_a, body_b, np.ascontiguousarray(rotation, dtype=float), quaternion, rest)
    return BondArrays(body_a, body_b, anchor_a, anchor_b, rest,
                      np.ascontiguousarray(area, dtype=float), np.ones(body_a.size, np.bool_))


def bond_world_state(bonds: BondArrays, position, quaternion):
    """(point_a, point_b, rotation): the anchors in the world now, (K, 3) m each, and b's
    rotation relative to a since each bond formed, (K, 4) world frame."""
    point_a, point_b = np.empty_like(bonds.anchor_a), np.empty_like(bonds.anchor_b)
    _points_kernel(bonds.body_a, bonds.anchor_a, position, quaternion, point_a)
    _points_kernel(bonds.body_b, bonds.anchor_b, position, quaternion, point_b)
    rotation = np.empty_like(bonds.rest)
    _error_kernel(bonds.body_a, bonds.body_b, bonds.rest, quaternion, rotation)
    return point_a, point_b, rotation


@nb.njit(cache=True)
def bond_kernel(bonds, sleeping, bodies, inertia, strength, gamma_n, lc_factor, lc_fixed,
                ext_force, ext_torque):
    """The intact bonds' forces and moments added to ext_force / ext_torque (B, 3) of their
    awake bodies; a bond whose spring stress exceeds ``strength`` (Pa) breaks (intact ->
    False). Serial, in bond order: a few hundred flops per bond. Returns the number broken."""
    body_a, body_b, anchor_a, anchor_b, rest, area, intact = bonds
    position, velocity, quaternion, omega_body, inverse_mass, young, _, lc_radius = bodies
    broken = 0
    for k in range(body_a.shape[0]):
        if not intact[k]:
            continue
        a, b = body_a[k], body_b[k]
        if sleeping[a] and sleeping[b]:
            continue
        pax, pay, paz = _to_world(position, quaternion, a, anchor_a[k, 0], anchor_a[k, 1],
                                  anchor_a[k, 2])
        pbx, pby, pbz = _to_world(position, quaternion, b, anchor_b[k, 0], anchor_b[k, 1],
                                  anchor_b[k, 2])
        lc = contact_length(lc_radius[a], lc_radius[b], lc_factor, lc_fixed)
        bond_area = area[k]
        stiffness = min(young[a], young[b]) * bond_area / lc
        k_rot = stiffness * bond_area / (4.0 * math.pi)
        fx = -stiffness * (pbx - pax)
        fy = -stiffness * (pby - pay)
        fz = -stiffness * (pbz - paz)
        ew, ex, ey, ez = _world_error(quaternion, a, b, rest, k)
        tx, ty, tz = _rotation_vector(ew, ex, ey, ez)
        tx, ty, tz = -k_rot * tx, -k_rot * ty, -k_rot * tz
        second_moment = bond_area * bond_area / (4.0 * math.pi)
        stress = (math.sqrt(fx * fx + fy * fy + fz * fz) / bond_area
                  + math.sqrt(tx * tx + ty * ty + tz * tz) * math.sqrt(bond_area / math.pi)
                  / second_moment)
        if stress > strength:
            intact[k] = False
            broken += 1
            continue
        if gamma_n > 0.0:
            ua = _point_velocity(a, pax, pay, paz, position, velocity, quaternion, omega_body)
            ub = _point_velocity(b, pbx, pby, pbz, position, velocity, quaternion, omega_body)
            m_red = 1.0 / (inverse_mass[a] + inverse_mass[b])
            c = 2.0 * gamma_n * math.sqrt(m_red * stiffness)
            fx -= c * (ub[0] - ua[0])
            fy -= c * (ub[1] - ua[1])
            fz -= c * (ub[2] - ua[2])
            qa, qb = quaternion[a], quaternion[b]
            wax, way, waz = quat_rotate_xyz(qa[0], qa[1], qa[2], qa[3], omega_body[a, 0],
                                            omega_body[a, 1], omega_body[a, 2])
            wbx, wby, wbz = quat_rotate_xyz(qb[0], qb[1], qb[2], qb[3], omega_body[b, 0],
                                            omega_body[b, 1], omega_body[b, 2])
            i_a = min(inertia[a, 0], inertia[a, 1], inertia[a, 2])
            i_b = min(inertia[b, 0], inertia[b, 1], inertia[b, 2])
            c_rot = 2.0 * gamma_n * math.sqrt(k_rot * i_a * i_b / (i_a + i_b))
            tx -= c_rot * (wbx - wax)
            ty -= c_rot * (wby - way)
            tz -= c_rot * (wbz - waz)
        if not sleeping[b]:
            _add_force_at(b, fx, fy, fz, pbx, pby, pbz, position, ext_force, ext_torque)
            ext_torque[b, 0] += tx
            ext_torque[b, 1] += ty
            ext_torque[b, 2] += tz
        if not sleeping[a]:
            _add_force_at(a, -fx, -fy, -fz, pax, pay, paz, position, ext_force, ext_torque)
            ext_torque[a, 0] -= tx
            ext_torque[a, 1] -= ty
            ext_torque[a, 2] -= tz
    return broken


class BondTerm:
    """Freeze bonds (effect ``freeze_bonds``): ``bonds`` (:class:`BondArrays`, none until the
    engine forms or is given some), ``broken`` the count broken so far."""
    name = "bonds"

    def __init__(self, strength: float, law, sleep):
        self.strength = float(strength)
        self.law = law
        self.sleep = sleep
        self.bonds = empty_bonds()
        self.broken = 0

    def apply(self, ev):
        if self.bonds.body_a.size:
            law = self.law
            self.broken += bond_kernel(self.bonds, self.sleep.state.sleeping, ev.bodies,
                                       ev.world.inertia, self.strength, law.gamma_n,
                                       law.lc_factor, law.lc_fixed, ev.loads.ext_force,
                                       ev.loads.ext_torque)

    @property
    def intact_count(self) -> int:
        return int(np.count_nonzero(self.bonds.intact))
