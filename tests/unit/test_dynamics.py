"""Rigid-body dynamics of the mock: gravity, hover, torques, quaternion, drag, ground contact."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mock_autopilot.dynamics import QuadrotorDynamics
from offboard.frames import GRAVITY_M_S2, quat_to_euler, quat_to_rotation
from mock_autopilot.settings import load_sim_vehicle

ROOT = Path(__file__).resolve().parents[2]
DT = 0.001


@pytest.fixture(scope="module")
def x500():
    return load_sim_vehicle(ROOT / "configs/vehicles/x500.yaml")


def test_free_fall_matches_g(x500):
    # a short fall: drag (0.5 N s/m at <= 1 m/s on 2 kg) slows it by about 1 %
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -100.0))
    for _ in range(100):
        d.step(DT, (0.0, 0.0, 0.0, 0.0))
    s = d.state
    assert s.t_s == pytest.approx(0.1)
    assert s.velocity_ned_m_s[2] == pytest.approx(GRAVITY_M_S2 * 0.1, rel=2e-2)
    assert s.velocity_ned_m_s[2] < GRAVITY_M_S2 * 0.1
    assert s.position_ned_m[2] == pytest.approx(-100.0 + 0.5 * GRAVITY_M_S2 * 0.01, rel=1e-4)
    v_prev = s.velocity_ned_m_s[2] - s.acceleration_ned_m_s2[2] * DT
    drag = x500.drag_n_s_m[2] * v_prev / x500.mass_kg
    assert s.acceleration_ned_m_s2[2] == pytest.approx(GRAVITY_M_S2 - drag, rel=1e-9)
    assert not s.on_ground


def test_free_fall_exact_without_drag(x500):
    from dataclasses import replace
    v = replace(x500, drag_n_s_m=(0.0, 0.0, 0.0))
    d = QuadrotorDynamics(v, position_ned_m=(0.0, 0.0, -100.0))
    for _ in range(1000):
        d.step(DT, (0.0, 0.0, 0.0, 0.0))
    s = d.state
    assert s.velocity_ned_m_s[2] == pytest.approx(GRAVITY_M_S2, rel=1e-9)
    assert s.position_ned_m[2] == pytest.approx(-100.0 + 0.5 * GRAVITY_M_S2, rel=1e-9)


def test_hover_thrust_holds_altitude(x500):
    h = x500.hover_thrust
    assert h == pytest.approx(x500.mass_kg * GRAVITY_M_S2 / (4 * x500.max_thrust_per_rotor_n))
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -10.0))
    tm = h * x500.max_thrust_per_rotor_n
    d.reset((0.0, 0.0, -10.0), motor_thrust_n=(tm, tm, tm, tm))   # motor lag settled
    for _ in range(2000):
        d.step(DT, (h, h, h, h))
    s = d.state
    assert abs(s.position_ned_m[2] + 10.0) < 1e-9
    assert np.allclose(s.velocity_ned_m_s, 0.0, atol=1e-9)
    assert d.applied_thrust_n == pytest.approx(x500.mass_kg * GRAVITY_M_S2)


def test_motor_lag_first_order(x500):
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -10.0))
    tau = x500.motor_time_constant_up_s
    n = int(round(tau / DT))
    for _ in range(n):
        d.step(DT, (1.0, 1.0, 1.0, 1.0))
    expected = x500.max_thrust_per_rotor_n * (1 - math.exp(-n * DT / tau))
    assert d.state.motor_thrust_n[0] == pytest.approx(expected, rel=1e-9)
    for _ in range(2000):
        d.step(DT, (2.0, 2.0, 2.0, 2.0))   # clipped to full
    assert d.state.motor_thrust_n == pytest.approx([x500.max_thrust_per_rotor_n] * 4)
    tdown = x500.motor_time_constant_down_s
    n = int(round(tdown / DT))
    for _ in range(n):
        d.step(DT, (0.0, 0.0, 0.0, 0.0))
    assert d.state.motor_thrust_n[0] == pytest.approx(x500.max_thrust_per_rotor_n * math.exp(-n * DT / tdown),
                                                      rel=1e-9)


def _settled(d, cmd, thrust_n):
    d.reset((0.0, 0.0, -50.0), motor_thrust_n=[c * thrust_n for c in cmd])
    d.step(DT, cmd)


def test_yaw_torque_sign_from_layout(x500):
    tmax = x500.max_thrust_per_rotor_n
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -50.0))
    _settled(d, (0.6, 0.6, 0.4, 0.4), tmax)   # CCW rotors 1, 2 faster -> +yaw (clockwise seen from above)
    tau = d.applied_torque_frd_n_m
    assert tau[2] == pytest.approx(x500.yaw_moment_per_thrust_m * 0.4 * tmax)
    assert abs(tau[0]) < 1e-12 and abs(tau[1]) < 1e-12
    assert d.state.angular_acceleration_frd_rad_s2[2] > 0.0
    _settled(d, (0.4, 0.6, 0.6, 0.4), tmax)   # left rotors (2, 3) faster -> roll right (+x)
    assert d.applied_torque_frd_n_m[0] > 0.0
    _settled(d, (0.6, 0.4, 0.6, 0.4), tmax)   # front rotors (1, 3) faster -> pitch up (+y)
    assert d.applied_torque_frd_n_m[1] > 0.0


def test_pure_torque_gives_inverse_inertia(x500):
    h = x500.hover_thrust
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -50.0))
    d.step(DT, (h, h, h, h), torque_ext_frd_n_m=(0.05, 0.0, 0.0))
    jx = x500.inertia_kg_m2[0]
    assert d.state.angular_acceleration_frd_rad_s2 == pytest.approx([0.05 / jx, 0.0, 0.0], abs=1e-12)
    d.reset((0.0, 0.0, -50.0))
    d.step(DT, (0, 0, 0, 0), torque_ext_frd_n_m=(0.0, 0.0, -0.02))
    assert d.state.angular_acceleration_frd_rad_s2[2] == pytest.approx(-0.02 / x500.inertia_kg_m2[2])


def test_quaternion_unit_and_torque_free_energy(x500):
    from dataclasses import replace
    v = replace(x500, angular_drag_n_m_s=(0.0, 0.0, 0.0), inertia_kg_m2=(0.02, 0.03, 0.05))
    d = QuadrotorDynamics(v, position_ned_m=(0.0, 0.0, -1e4))
    d.reset((0.0, 0.0, -1e4), rates_frd_rad_s=(2.0, 0.3, 1.0))
    j = np.array(v.inertia_kg_m2)

    def energy_momentum():
        s = d.state
        w = s.rates_frd_rad_s
        r = quat_to_rotation(s.quaternion)
        return 0.5 * w @ (j * w), r @ (j * w)

    e0, l0 = energy_momentum()
    for _ in range(3000):
        d.step(DT, (0, 0, 0, 0))
        q = d.state.quaternion
        assert abs(q @ q - 1.0) < 1e-12
    e1, l1 = energy_momentum()
    assert e1 == pytest.approx(e0, rel=2e-3)
    assert np.allclose(l1, l0, rtol=0, atol=2e-3 * np.linalg.norm(l0))


def test_constant_rate_attitude_exact(x500):
    from dataclasses import replace
    v = replace(x500, angular_drag_n_m_s=(0.0, 0.0, 0.0))
    d = QuadrotorDynamics(v, position_ned_m=(0.0, 0.0, -1e4))
    d.reset((0.0, 0.0, -1e4), rates_frd_rad_s=(0.0, 0.0, 1.0))   # pure yaw spin: no gyroscopic coupling
    for _ in range(1000):
        d.step(DT, (0, 0, 0, 0))
    assert quat_to_euler(d.state.quaternion)[2] == pytest.approx(1.0, abs=1e-9)


def test_drag_terminal_velocity(x500):
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -1e5))
    for _ in range(60000):
        d.step(DT, (0, 0, 0, 0))
    vt = x500.mass_kg * GRAVITY_M_S2 / x500.drag_n_s_m[2]
    assert d.state.velocity_ned_m_s[2] == pytest.approx(vt, rel=1e-3)


def test_wind_drag_pushes_vehicle(x500):
    h = x500.hover_thrust
    tm = h * x500.max_thrust_per_rotor_n
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -50.0))
    d.reset((0.0, 0.0, -50.0), motor_thrust_n=(tm,) * 4)
    d.step(DT, (h,) * 4, wind_ned_m_s=(2.0, 0.0, 0.0))
    assert d.drag_force_ned_n[0] == pytest.approx(2.0 * x500.drag_n_s_m[0])
    assert d.state.acceleration_ned_m_s2[0] == pytest.approx(2.0 * x500.drag_n_s_m[0] / x500.mass_kg)


def test_ground_contact_rest_and_takeoff(x500):
    d = QuadrotorDynamics(x500, yaw_rad=0.5)
    assert d.on_ground
    for _ in range(500):
        d.step(DT, (0, 0, 0, 0))
        assert d.state.position_ned_m[2] == 0.0
    s = d.state
    assert s.on_ground and np.allclose(s.velocity_ned_m_s, 0.0)
    h = x500.hover_thrust
    for _ in range(500):   # below weight: stays
        d.step(DT, (0.9 * h,) * 4)
    assert d.on_ground and d.state.position_ned_m[2] == 0.0
    for _ in range(1000):  # above weight: takes off
        d.step(DT, (1.2 * h,) * 4)
    assert not d.on_ground and d.state.position_ned_m[2] < -0.1
    assert quat_to_euler(d.state.quaternion)[2] == pytest.approx(0.5)
    for _ in range(5000):  # cut motors: falls back, lands without tunnelling
        d.step(DT, (0, 0, 0, 0))
        assert d.state.position_ned_m[2] <= 0.0
    assert d.on_ground and np.allclose(d.state.velocity_ned_m_s, 0.0)


def test_ground_configurable_and_state_copies(x500):
    d = QuadrotorDynamics(x500, position_ned_m=(0.0, 0.0, -1.0), ground_z_ned_m=-0.5)
    s0 = d.state
    s0.position_ned_m[0] = 99.0
    assert d.state.position_ned_m[0] == 0.0
    for _ in range(2000):
        d.step(DT, (0, 0, 0, 0))
    assert d.on_ground and d.state.position_ned_m[2] == -0.5
