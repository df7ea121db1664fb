"""dem_core.quaternion (the one home of the quaternion helpers) and dem_core.engine.contact_law's
Lc and stiffness rules, against scipy's rotations and the rules' closed forms."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from dem_core.engine.contact_law import characteristic_length, contact_length, contact_stiffness
from dem_core.engine.quaternion import (quat_multiply_into, quaternion_from_euler_zyx,
                                        quaternion_from_matrix, quaternion_multiply,
                                        quaternion_to_matrix)


def _scipy_wxyz(rotation):
    x, y, z, w = rotation.as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def test_euler_zyx_matches_scipy_intrinsic_zyx():
    for roll, pitch, yaw in [(0.0, 0.0, 0.0), (0.1, -0.3, 0.7), (-2.0, 1.2, 3.0)]:
        q = quaternion_from_euler_zyx(roll, pitch, yaw)
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        np.testing.assert_allclose(quaternion_to_matrix(q), ref, atol=1e-15)


def test_matrix_round_trip_and_products_match_scipy():
    rotations = Rotation.random(20, random_state=3)
    q = np.array([_scipy_wxyz(r) for r in rotations])
    np.testing.assert_allclose(quaternion_from_matrix(rotations.as_matrix()), q, atol=1e-14)
    a, b = rotations[:10], rotations[10:]
    product = quaternion_multiply(q[:10], q[10:])
    np.testing.assert_allclose(quaternion_to_matrix(product), (a * b).as_matrix(), atol=1e-14)
    out = np.empty(4)
    for k in range(10):  # the kernel and the numpy product are the same arithmetic
        quat_multiply_into(q[k], q[10 + k], out)
        assert np.array_equal(out, product[k])


def test_characteristic_length_rule():
    r = 0.01
    assert characteristic_length(r, r) == 2 * r               # two equal pieces: 2r
    assert characteristic_length(r, np.inf) == 4 * r          # against a plane: 4r
    assert characteristic_length(r, 3 * r) == 4 * r * 3 * r / (4 * r)
    assert characteristic_length(r, np.inf, 4.0, 0.05) == 0.05  # lc_fixed wins
    radii = np.array([0.01, 0.02, 0.04])
    np.testing.assert_array_equal(characteristic_length(radii, np.inf), 4 * radii)
    assert contact_length(r, r, 4.0, 0.0) == characteristic_length(r, r)  # kernel == numpy


def test_contact_stiffness_is_the_larger_spring():
    young, area, lc = 1e6, 1e-4, 0.02
    assert contact_stiffness(young, area, lc, 0.25) == young * area / lc     # normal wins
    assert contact_stiffness(young, area, 1.0, 0.25) == 0.25 * young * 1.0   # tangential wins
