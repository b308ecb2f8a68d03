import math

import numpy as np
import pytest

from offboard import frames as f


@pytest.mark.parametrize("eul", [(0.1, -0.2, 0.3), (-1.0, 0.5, 3.0), (0.0, 0.0, -2.5), (2.5, -1.2, 0.7)])
def test_euler_quaternion_rotation_agree(eul):
    q = f.euler_to_quat(*eul)
    assert np.allclose(f.quat_to_rotation(q), f.euler_to_rotation(*eul), atol=1e-12)
    assert np.allclose(f.quat_to_euler(q), eul, atol=1e-12)
    assert np.allclose(f.rotation_to_quat(f.quat_to_rotation(q)), f.quat_normalize(q), atol=1e-12)


def test_rotation_maps_body_to_world_ned():
    # yaw 90 deg (heading east): body forward points east in NED
    r = f.euler_to_rotation(0.0, 0.0, math.pi / 2)
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # pitch up 90 deg: body forward points up (-z NED)
    r = f.euler_to_rotation(0.0, math.pi / 2, 0.0)
    assert np.allclose(r @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    # roll right 90 deg: body right (y) points down
    r = f.euler_to_rotation(math.pi / 2, 0.0, 0.0)
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_quaternion_product_composes_rotations():
    a, b = f.euler_to_quat(0.2, 0.1, 0.5), f.euler_to_quat(-0.3, 0.4, 1.0)
    assert np.allclose(f.quat_to_rotation(f.quat_multiply(a, b)), f.quat_to_rotation(a) @ f.quat_to_rotation(b))
    assert np.allclose(f.quat_multiply(a, f.quat_conjugate(a)), [1, 0, 0, 0])


def test_euler_rates_invert_w():
    roll, pitch = 0.3, -0.4
    rates = np.array([0.2, -0.5, 1.1])
    w = f.euler_rate_matrix(roll, pitch)
    assert np.allclose(w @ f.body_rates_to_euler_rates(roll, pitch, rates), rates)


def test_w_matches_numerical_kinematics():
    eta = np.array([0.3, -0.2, 0.8])
    eta_dot = np.array([0.4, 0.1, -0.3])
    h = 1e-6
    r0 = f.euler_to_rotation(*eta)
    r1 = f.euler_to_rotation(*(eta + h * eta_dot))
    omega_skew = r0.T @ (r1 - r0) / h  # R' = R [omega]x with omega in body FRD
    omega = np.array([omega_skew[2, 1], omega_skew[0, 2], omega_skew[1, 0]])
    assert np.allclose(f.euler_rate_matrix(eta[0], eta[1]) @ eta_dot, omega, atol=1e-5)


def test_ned_enu_and_frd_flu_edges():
    assert np.allclose(f.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert np.allclose(f.enu_to_ned(f.ned_to_enu([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
    assert np.allclose(f.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    assert f.yaw_ned_to_enu(0.0) == pytest.approx(math.pi / 2)      # north is 90 deg from east, CCW
    assert f.yaw_ned_to_enu(math.pi / 2) == pytest.approx(0.0)      # heading east


def test_zero_quaternion_is_refused():
    with pytest.raises(ValueError):
        f.quat_normalize(np.zeros(4))
