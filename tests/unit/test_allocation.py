import math

import numpy as np

from offboard.control.allocation import Allocator
from offboard.frames import GRAVITY_M_S2, quat_to_euler, rotation_to_quat

M = 2.064
ALLOC = Allocator(M, 8.55, 0.174, 0.174, 0.016, math.radians(35), hover_thrust=0.592)


def test_hover_force_gives_level_attitude_and_hover_thrust():
    t, r, limited = ALLOC.thrust_and_attitude(np.array([0, 0, -M * GRAVITY_M_S2]), 0.7)
    assert not limited
    assert math.isclose(t, M * GRAVITY_M_S2)
    assert np.allclose(quat_to_euler(rotation_to_quat(r)), [0, 0, 0.7], atol=1e-12)
    assert math.isclose(ALLOC.normalized_thrust(t), 0.592)


def test_force_north_pitches_nose_down_and_east_rolls_right():
    t, r, _ = ALLOC.thrust_and_attitude(np.array([3.0, 0, -M * GRAVITY_M_S2]), 0.0)
    roll, pitch, _ = quat_to_euler(rotation_to_quat(r))
    assert pitch < 0 and abs(roll) < 1e-12
    assert np.allclose(-t * r[:, 2], [3.0, 0, -M * GRAVITY_M_S2])  # thrust along -z body makes the force
    _, r, _ = ALLOC.thrust_and_attitude(np.array([0, 3.0, -M * GRAVITY_M_S2]), 0.0)
    roll, pitch, _ = quat_to_euler(rotation_to_quat(r))
    assert roll > 0 and abs(pitch) < 1e-12


def test_tilt_and_thrust_limits_keep_vertical_priority():
    t, r, limited = ALLOC.thrust_and_attitude(np.array([100.0, 0, -M * GRAVITY_M_S2]), 0.0)
    assert limited
    tilt = math.acos(r[2, 2])
    assert math.isclose(tilt, math.radians(35), rel_tol=1e-9)
    assert math.isclose(t * r[2, 2], M * GRAVITY_M_S2)  # the vertical component is kept, horizontal cut
    t, _, limited = ALLOC.thrust_and_attitude(np.array([0, 0, -500.0]), 0.0)
    assert limited and math.isclose(t, 0.95 * 4 * 8.55)
    t, r, limited = ALLOC.thrust_and_attitude(np.array([0, 0, 50.0]), 0.0)  # asked to push down
    assert limited and math.isclose(t, 0.05 * 4 * 8.55) and r[2, 2] > 0.999


def test_torque_mix_roundtrip_and_saturation_priority():
    tau = np.array([0.3, -0.2, 0.05])
    rotors = ALLOC.rotor_thrusts(20.0, tau)
    x, y = 0.174, 0.174
    pos = [(x, y), (-x, -y), (x, -y), (-x, y)]
    spin = [1, 1, -1, -1]
    assert math.isclose(rotors.sum(), 20.0)
    assert np.allclose([-sum(p[1] * f for p, f in zip(pos, rotors)), sum(p[0] * f for p, f in zip(pos, rotors)),
                        0.016 * sum(s * f for s, f in zip(spin, rotors))], tau)
    t, applied, limited = ALLOC.thrust_and_torque(20.0, tau)
    assert not limited and np.allclose(applied, tau)
    # a yaw demand the rotors cannot make is cut first, roll/pitch are kept
    t, applied, limited = ALLOC.thrust_and_torque(20.0, np.array([0.3, -0.2, 2.0]))
    assert limited and np.allclose(applied[:2], [0.3, -0.2]) and 0 < applied[2] < 2.0
    r = ALLOC.rotor_thrusts(t, applied)
    assert r.min() >= -1e-9 and r.max() <= 8.55 + 1e-9
