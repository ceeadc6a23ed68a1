"""Rotations (thesis 2.1.1): ZYX closed form, orthonormality, quaternions (x, y, z, w), hat/vee."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aerial_manipulator.errors import InputError
from aerial_manipulator.model.rotation import (euler_zyx_to_matrix, euler_zyx_to_quat, hat,
                                               matrix_to_euler_zyx, matrix_to_quat,
                                               quat_to_euler_zyx, quat_to_matrix, rot_x,
                                               rot_y, rot_z, vee)

rng = np.random.default_rng(12)
ANGLES = [tuple(a) for a in rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi],
                                        (30, 3))]


def thesis_closed_form(phi, theta, psi):
    """R_B^W as printed in 2.1.1 (c_x = cos x, s_x = sin x), typed in independently."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return np.array([
        [cp * ct, cp * st * sf - cf * sp, sp * sf + cp * cf * st],
        [ct * sp, cp * cf + sp * st * sf, cf * sp * st - cp * sf],
        [-st, ct * sf, ct * cf],
    ])


@pytest.mark.parametrize('angles', ANGLES[:10])
def test_zyx_matrix_equals_thesis_closed_form(angles):
    R = euler_zyx_to_matrix(*angles)
    ref = thesis_closed_form(*angles)
    for i in range(3):
        for j in range(3):
            assert R[i, j] == pytest.approx(ref[i, j], abs=1e-15), (i, j)
    roll, pitch, yaw = angles
    np.testing.assert_allclose(R, rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), atol=1e-15)
    np.testing.assert_allclose(R, Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix(),
                               atol=1e-14)


def test_orthonormal_and_proper():
    for angles in ANGLES:
        R = euler_zyx_to_matrix(*angles)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_positive_pitch_is_nose_down():
    x_b = euler_zyx_to_matrix(0.0, 0.2, 0.0) @ [1.0, 0.0, 0.0]
    assert x_b[2] == pytest.approx(-math.sin(0.2))


def test_euler_round_trip():
    for angles in ANGLES:
        back = matrix_to_euler_zyx(euler_zyx_to_matrix(*angles))
        np.testing.assert_allclose(back, angles, atol=1e-12)


def test_quaternion_round_trips():
    for angles in ANGLES:
        q = euler_zyx_to_quat(*angles)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        assert q[3] >= 0.0
        R = euler_zyx_to_matrix(*angles)
        np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-14)
        np.testing.assert_allclose(matrix_to_quat(R), q, atol=1e-13)
        np.testing.assert_allclose(quat_to_euler_zyx(q), angles, atol=1e-12)
        # scipy uses the same (x, y, z, w) order
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-14)
    # all four branches of matrix_to_quat (trace ≤ 0 near 180° about each axis)
    for axis in np.eye(3):
        R = Rotation.from_rotvec(axis * 3.0).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-14)


def test_hat_vee():
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(hat(a) @ b, np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(vee(hat(a)), a, atol=1e-15)
    np.testing.assert_allclose(hat(a).T, -hat(a))


def test_bad_inputs():
    with pytest.raises(InputError, match='quaternion'):
        quat_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match='quaternion'):
        quat_to_matrix([0.0, math.nan, 0.0, 1.0])
    with pytest.raises(InputError, match='R'):
        matrix_to_euler_zyx(np.eye(2))


def test_quat_to_euler_is_the_matrix_path_to_the_last_bit():
    """quat_to_euler_zyx computes only the five matrix entries it needs: the same operations,
    so the same doubles as going through the matrix (unnormalised and near-gimbal inputs
    included), and the same errors for bad input."""
    qs = [euler_zyx_to_quat(*a) * s for a, s in zip(ANGLES, rng.uniform(0.9, 1.1, len(ANGLES)))]
    qs += [list(euler_zyx_to_quat(0.3, p, -2.0)) for p in (math.pi / 2, -math.pi / 2, 1.5707)]
    qs += [rng.normal(size=4) for _ in range(50)]
    for q in qs:
        assert quat_to_euler_zyx(q) == matrix_to_euler_zyx(quat_to_matrix(q))
    for bad in ([0.0, 0.0, 0.0, math.nan], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], 'abcd',
                [0.0, math.inf, 0.0, 1.0], '1234', b'\0\0\0\1', {0.0, 1.0, 2.0, 3.0},
                iter([0.0, 0.0, 0.0, 1.0]), np.ones((2, 2)), [[0.0], [0.0], [0.0], [1.0]]):
        with pytest.raises(InputError):
            quat_to_matrix(bad)
        with pytest.raises(InputError):
            quat_to_euler_zyx(bad)
