"""Unit quaternions (w, x, y, z), body-to-world rotations: the one home of the helpers.

numba kernels (njit, cache=True, allocation-free where named ``_into`` / ``_xyz``):
    quat_rotate_xyz(w, x, y, z, vx, vy, vz) -> (rx, ry, rz)     scalars
    quat_rotate_into(q, v, out3)       quat_rotate(q, v) -> (3,)
    quat_to_matrix_into(q, out33)      quat_to_matrix(q) -> (3, 3)
    quat_multiply_into(a, b, out4)     Hamilton product a ⊗ b
numpy (arrays of quaternions (..., 4)):
    quaternion_to_matrix(q) -> (..., 3, 3)      quaternion_from_matrix(m) -> (..., 4), w >= 0
    quaternion_from_euler_zyx(roll, pitch, yaw) -> (4,)      quaternion_multiply(a, b) -> (..., 4)
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["quat_rotate_xyz", "quat_rotate_into", "quat_rotate", "quat_to_matrix_into",
           "quat_to_matrix", "quat_multiply_into", "quaternion_to_matrix",
           "quaternion_from_matrix", "quaternion_from_euler_zyx", "quaternion_multiply"]


# ------------------------------------------------------------------ numba kernels

@nb.njit(cache=True, inline="always")
def quat_rotate_xyz(w, x, y, z, vx, vy, vz):
    """Rotate vector (vx, vy, vz) by unit quaternion (w, x, y, z); returns three scalars."""
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@nb.njit(cache=True)
def quat_rotate_into(q, v, out):
    """out = R(q) v for unit quaternion q (4,) wxyz and vector v (3,)."""
    rx, ry, rz = quat_rotate_xyz(q[0], q[1], q[2], q[3], v[0], v[1], v[2])
    out[0] = rx
    out[1] = ry
    out[2] = rz


@nb.njit(cache=True)
def quat_rotate(q, v):
    """R(q) v as a new (3,) array."""
    out = np.empty(3)
    quat_rotate_into(q, v, out)
    return out


@nb.njit(cache=True)
def quat_to_matrix_into(q, out):
    """Rotation matrix (3,3) of unit quaternion q (w, x, y, z), body-to-world, into out."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@nb.njit(cache=True)
def quat_to_matrix(q):
    """Rotation matrix (3,3) of unit quaternion q (w, x, y, z) as a new array."""
    out = np.empty((3, 3))
    quat_to_matrix_into(q, out)
    return out


@nb.njit(cache=True)
def quat_multiply_into(a, b, out):
    """out = a ⊗ b (Hamilton product, wxyz)."""
    w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    out[0] = w
    out[1] = x
    out[2] = y
    out[3] = z


# ------------------------------------------------------------------ numpy

def quaternion_to_matrix(q):
    """Rotation matrix of unit quaternion(s) q (..., 4) wxyz."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def quaternion_from_euler_zyx(roll: float, pitch: float, yaw: float = 0.0) -> np.ndarray:
    """Unit quaternion wxyz of the body-to-world rotation R = Rz(yaw) Ry(pitch) Rx(roll) (rad;
    Tait-Bryan z-y-x, the ship state's convention: pitch about +y, bow down positive)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return np.array([cy * cp * cr + sy * sp * sr,
                     cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr,
                     sy * cp * cr - cy * sp * sr])


def quaternion_from_matrix(m):
    """Unit quaternion(s) wxyz (w >= 0) of rotation matrix(es) m (..., 3, 3) (Shepperd)."""
    m = np.asarray(m, dtype=float)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, r in enumerate(flat):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0:
            s = 2.0 * math.sqrt(tr + 1.0)
            q = [0.25 * s, (r[2, 1] - r[1, 2]) / s,
                 (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s,
                 (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s,
                 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        else:
            s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s,
                 (r[1, 2] + r[2, 1]) / s, 0.25 * s]
        q = np.asarray(q)
        q /= np.linalg.norm(q)
        out[k] = q if q[0] >= 0 else -q
    return out.reshape(m.shape[:-2] + (4,))


def quaternion_multiply(a, b):
    """Hamilton product a ⊗ b of quaternion arrays (..., 4)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)
