import math

import numpy as np
import pytest

from offboard import trajectory as tr

YAW = tr._Yaw


def finite_difference_ok(traj, ts=(0.3, 2.0, 7.7)):
    h = 1e-5
    for t in ts:
        r0, rm, rp = traj.sample(t), traj.sample(t - h), traj.sample(t + h)
        assert np.allclose((rp.position_ned_m - rm.position_ned_m) / (2 * h), r0.velocity_ned_m_s, atol=1e-5)
        assert np.allclose((rp.velocity_ned_m_s - rm.velocity_ned_m_s) / (2 * h), r0.acceleration_ned_m_s2,
                           atol=1e-5)
        assert math.isclose((rp.yaw_rad - rm.yaw_rad) / (2 * h), r0.yaw_rate_rad_s, abs_tol=1e-5)
        assert math.isclose((rp.yaw_rate_rad_s - rm.yaw_rate_rad_s) / (2 * h), r0.yaw_acceleration_rad_s2,
                            abs_tol=1e-4)


def test_paper_spiral_values():
    w = 2 * math.pi / 15
    s = tr.Spiral((0, 0, 0), 2.0, w, 1.0, 0.1, 0.0, YAW("oscillate", 0.0, 0.5, w))
    r = s.sample(3.0)
    assert np.allclose(r.position_ned_m, [2 * math.cos(3 * w), 2 * math.sin(3 * w), -(1.0 + 0.3)])
    assert math.isclose(r.yaw_rad, 0.5 * math.sin(3 * w))
    finite_difference_ok(s)


@pytest.mark.parametrize("traj", [
    tr.Spiral((1, -2, 0), 1.5, 0.5, 2.0, 0.2, 0.05, YAW("along_path", 0.1, 0.0, 0.5)),
    tr.Spiral((0, 0, 0), 2.0, -0.3, 1.0, 0.0, 0.0, YAW("oscillate", 0.2, 0.4, -0.3)),
    tr.Lemniscate((0, 0, 0), 2.0, 0.4, 1.5, YAW("along_path", 0.0, 0.0, 0.4)),
    tr.Hover((1, 2, -3), 0.5),
    tr.Waypoints([[0, 0, -1], [3, 0, -1], [3, 4, -2]], 1.0, hold_s=1.0),
])
def test_analytic_derivatives_match_finite_differences(traj):
    finite_difference_ok(traj)


def test_waypoint_legs_are_rest_to_rest_min_jerk():
    wp = tr.Waypoints([[0, 0, -1], [4, 0, -1]], leg_speed_m_s=1.0)
    assert wp.duration_s == pytest.approx(4.0)
    start, mid, end = wp.sample(0.0), wp.sample(2.0), wp.sample(4.0)
    assert np.allclose(start.velocity_ned_m_s, 0) and np.allclose(end.velocity_ned_m_s, 0)
    assert np.allclose(mid.position_ned_m, [2, 0, -1]) and mid.velocity_ned_m_s[0] == pytest.approx(1.875)
    assert np.allclose(wp.sample(10.0).position_ned_m, [4, 0, -1])
    assert wp.peak_acceleration_m_s2 == pytest.approx(10 / math.sqrt(3) * 4 / 16)


@pytest.mark.parametrize("traj", [
    tr.Spiral((1, -2, 0.5), 1.5, 0.5, 2.0, 0.2, 0.05, YAW("along_path", 0.1, 0.0, 0.5)),
    tr.Spiral((0, 0, 0), 2.0, 2 * math.pi / 15, 1.0, 0.1, 0.0, YAW("oscillate", 0.0, 0.5, 2 * math.pi / 15)),
    tr.Lemniscate((0.5, 0, 0), 2.0, 0.4, 1.5, YAW("along_path", 0.0, 0.0, 0.4)),
    tr.Lemniscate((0, 0, 0), 2.0, 0.4, 1.5, YAW("oscillate", 0.3, 0.2, 0.4)),
    tr.Hover((1, 2, -3), 0.5),
    tr.Waypoints([[0, 0, -1], [3, 0, -1], [3, 4, -2]], 1.0, hold_s=1.0, yaw_rad=0.3),
    tr.Waypoints([[0, 0, 0]], 1.0),
])
def test_sample_tuple_is_sample_in_floats(traj):
    """The tick's float form gives exactly the Reference's values (before, inside and after the trajectory), and
    sampling is pure (the same time gives the same values again)."""
    for t in (-0.5, 0.0, 0.37, 3.0, 4.2, 9.0, 40.0):
        ref, (p, v, a, yaw, yaw_rate, yaw_acc) = traj.sample(t), traj.sample_tuple(t)
        assert all(type(x) is float for x in p + v + a)
        assert ref.position_ned_m.tolist() == list(p) and ref.velocity_ned_m_s.tolist() == list(v)
        assert ref.acceleration_ned_m_s2.tolist() == list(a)
        assert (ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acceleration_rad_s2) == (yaw, yaw_rate, yaw_acc)
        assert traj.sample_tuple(t) == (p, v, a, yaw, yaw_rate, yaw_acc)
