"""PX4-like inner loops of the mock: attitude, rates, mixer, position controller."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mock_autopilot.control import (AttitudeController, Mixer, PositionController, RateController,
                                    thrust_to_attitude)
from mock_autopilot.dynamics import QuadrotorDynamics
from offboard.frames import GRAVITY_M_S2, euler_to_quat, quat_to_euler, quat_to_rotation
from mock_autopilot.settings import load_sim_vehicle

ROOT = Path(__file__).resolve().parents[2]
DT = 0.001


@pytest.fixture(scope="module")
def x500():
    return load_sim_vehicle(ROOT / "configs/vehicles/x500.yaml")


def _closed_loop(vehicle, q_sp, seconds, thrust_norm=None, start_q=None):
    d = QuadrotorDynamics(vehicle, position_ned_m=(0.0, 0.0, -50.0))
    h = vehicle.hover_thrust
    tm = h * vehicle.max_thrust_per_rotor_n
    d.reset((0.0, 0.0, -50.0), quaternion=start_q, motor_thrust_n=(tm,) * 4)
    att = AttitudeController(vehicle.inner_loop)
    rate = RateController(vehicle.inner_loop, vehicle.inertia_kg_m2)
    mix = Mixer(vehicle)
    thrust = (h if thrust_norm is None else thrust_norm) * vehicle.max_total_thrust_n
    log = []
    for _ in range(int(round(seconds / DT))):
        w_sp = att.update(d.quaternion_tuple, q_sp)
        tau = rate.update(d.rates_tuple, w_sp, DT)
        cmd, _, _ = mix.mix(thrust, tau)
        rate.set_saturation(mix.saturation_positive, mix.saturation_negative)
        d.step(DT, cmd)
        log.append(quat_to_euler(d.state.quaternion))
    return np.array(log)


def test_attitude_tracks_20deg_roll_step(x500):
    target = math.radians(20.0)
    eul = _closed_loop(x500, euler_to_quat(target, 0.0, 0.0), 1.0)
    roll = eul[:, 0]
    t_reach = np.argmax(np.abs(roll - target) < math.radians(2.0)) * DT
    assert 0.0 < t_reach < 0.5
    assert roll[500:].max() < target + math.radians(3.0)       # small overshoot
    assert abs(roll[-1] - target) < math.radians(1.0)
    assert np.abs(eul[:, 1:]).max() < math.radians(1.0)        # no cross-coupling


def test_attitude_tracks_yaw_and_combined(x500):
    q_sp = euler_to_quat(math.radians(10.0), math.radians(-15.0), math.radians(60.0))
    eul = _closed_loop(x500, q_sp, 3.0)
    assert eul[-1] == pytest.approx(np.radians([10.0, -15.0, 60.0]), abs=math.radians(1.0))


def test_attitude_rate_limit_and_yaw_weight(x500):
    att = AttitudeController(x500.inner_loop)
    w = att.update((1.0, 0.0, 0.0, 0.0), euler_to_quat(math.radians(170.0), 0.0, 0.0))
    assert w[0] == pytest.approx(math.radians(x500.inner_loop.max_rate_deg_s[0]))
    # pure yaw error: yaw rate = yaw_p * angle (PX4 compensates the yaw weight in the gain)
    w = att.update((1.0, 0.0, 0.0, 0.0), euler_to_quat(0.0, 0.0, math.radians(5.0)))
    assert w[2] == pytest.approx(x500.inner_loop.attitude_p[2] * 2 * math.sin(math.radians(2.5)), rel=1e-3)
    assert w[0] == pytest.approx(0.0, abs=1e-12) and w[1] == pytest.approx(0.0, abs=1e-12)
    # yaw-rate feed-forward on a level vehicle goes straight to body z
    w = att.update((1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), yaw_rate_ff_rad_s=0.5)
    assert w == pytest.approx((0.0, 0.0, 0.5))


def test_rate_controller_torque_and_antiwindup(x500):
    il = x500.inner_loop
    rc = RateController(il, x500.inertia_kg_m2)
    tau = rc.update((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), DT)
    assert tau[0] == pytest.approx(x500.inertia_kg_m2[0] * il.rate_p[0] * 0.1)
    for _ in range(100000):
        rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert rc.integrator[0] == pytest.approx(il.rate_integrator_limit[0])
    rc.reset()
    rc.set_saturation((True, False, False), (False, False, False))
    for _ in range(1000):
        rc.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), DT)
    assert rc.integrator[0] == 0.0
    # gyroscopic term w x J w
    rc.reset()
    rc2 = RateController(il, (0.02, 0.03, 0.05))
    w = (1.0, 2.0, 0.0)
    tau = rc2.update(w, w, DT, update_integral=False)
    assert tau == pytest.approx((0.0, 0.0, (0.03 - 0.02) * 1.0 * 2.0))


def test_mixer_exact_when_unsaturated(x500):
    m = Mixer(x500)
    cmd, thrust, tau = m.mix(20.0, (0.3, -0.2, 0.05))
    t2, tau2 = m.allocated(cmd)
    assert thrust == pytest.approx(20.0) and t2 == pytest.approx(20.0)
    assert tau2 == pytest.approx((0.3, -0.2, 0.05))
    assert tau == pytest.approx((0.3, -0.2, 0.05))
    d = QuadrotorDynamics(x500, position_ned_m=(0, 0, -10))
    d.reset((0, 0, -10), motor_thrust_n=[c * x500.max_thrust_per_rotor_n for c in cmd])
    d.step(DT, cmd)
    assert d.applied_torque_frd_n_m == pytest.approx((0.3, -0.2, 0.05))


def test_mixer_saturation_keeps_roll_pitch(x500):
    m = Mixer(x500)
    full = x500.max_total_thrust_n
    # near full thrust with a roll demand and a big yaw demand: roll kept, thrust reduced, yaw cut
    cmd, thrust, tau = m.mix(0.95 * full, (1.0, 0.0, 0.25))
    assert all(0.0 <= c <= 1.0 for c in cmd)
    assert tau[0] == pytest.approx(1.0, rel=1e-6)
    assert abs(tau[1]) < 1e-9
    assert thrust < 0.95 * full
    assert 0.0 <= tau[2] < 0.25
    assert m.saturation_positive[2] and not m.saturation_positive[0]
    # low thrust: never raise thrust above the demand to make room (airmode off), roll/pitch shrink instead
    cmd, thrust, tau = m.mix(0.02 * full, (1.5, 0.0, 0.0))
    assert thrust <= 0.02 * full + 1e-9
    assert all(0.0 <= c <= 1.0 for c in cmd)
    assert 0.0 < tau[0] < 1.5
    # roll/pitch beyond reach at mid thrust: PX4's sequential desaturation (roll, then pitch) keeps thrust
    cmd, thrust, tau = m.mix(0.5 * full, (4.0, 4.0, 0.0))
    assert all(0.0 <= c <= 1.0 for c in cmd)
    assert 0.0 <= tau[0] < 4.0 and 0.0 < tau[1] < 4.0
    assert thrust == pytest.approx(0.5 * full)


def test_thrust_to_attitude_level_and_tilted():
    q, t = thrust_to_attitude((0.0, 0.0, -0.5), 0.3)
    assert t == pytest.approx(0.5)
    assert quat_to_euler(np.array(q)) == pytest.approx((0.0, 0.0, 0.3), abs=1e-12)
    q, t = thrust_to_attitude((0.5 * math.sin(0.2), 0.0, -0.5 * math.cos(0.2)), 0.0)  # thrust forward-ish
    r = quat_to_rotation(np.array(q))
    assert r[:, 2] @ np.array([math.sin(0.2), 0.0, -math.cos(0.2)]) == pytest.approx(-1.0)
    assert quat_to_euler(np.array(q))[1] == pytest.approx(-0.2)   # nose down to accelerate north


def _fly_position(vehicle, start, target, seconds, yaw=0.0, start_yaw=0.0):
    d = QuadrotorDynamics(vehicle, position_ned_m=start)
    h = vehicle.hover_thrust
    tm = h * vehicle.max_thrust_per_rotor_n
    d.reset(start, start_yaw, motor_thrust_n=(tm,) * 4)
    pc = PositionController(vehicle)
    att = AttitudeController(vehicle.inner_loop)
    rate = RateController(vehicle.inner_loop, vehicle.inertia_kg_m2)
    mix = Mixer(vehicle)
    log = []
    for _ in range(int(round(seconds / DT))):
        q_sp, t = pc.update(DT, d.position_tuple, d.velocity_tuple, yaw, position_sp_ned_m=target)
        w_sp = att.update(d.quaternion_tuple, q_sp)
        tau = rate.update(d.rates_tuple, w_sp, DT)
        cmd, _, _ = mix.mix(t * vehicle.max_total_thrust_n, tau)
        rate.set_saturation(mix.saturation_positive, mix.saturation_negative)
        d.step(DT, cmd)
        log.append(d.position_tuple)
    return np.array(log), d


def test_position_controller_holds_hover(x500):
    log, d = _fly_position(x500, (1.0, 2.0, -3.0), (1.0, 2.0, -3.0), 3.0, yaw=0.4, start_yaw=0.4)
    assert np.abs(log - np.array([1.0, 2.0, -3.0])).max() < 1e-6
    assert quat_to_euler(d.state.quaternion)[2] == pytest.approx(0.4, abs=1e-9)
    # a yaw step while holding position
    log, d = _fly_position(x500, (1.0, 2.0, -3.0), (1.0, 2.0, -3.0), 5.0, yaw=0.4)
    assert np.abs(log - np.array([1.0, 2.0, -3.0])).max() < 0.01
    assert quat_to_euler(d.state.quaternion)[2] == pytest.approx(0.4, abs=2e-3)


def test_position_controller_2m_step(x500):
    log, _ = _fly_position(x500, (0.0, 0.0, -3.0), (2.0, 0.0, -3.0), 12.0)
    north = log[:, 0]
    assert north.max() < 2.0 + 0.3        # small overshoot
    assert abs(north[-1] - 2.0) < 0.05
    assert np.abs(log[:, 2] + 3.0).max() < 0.1   # altitude held while translating
    assert np.argmax(north > 1.8) * DT < 4.0


def test_position_controller_velocity_and_acceleration_setpoints(x500):
    pc = PositionController(x500)
    q, t = pc.update(DT, (0, 0, -1), (0, 0, 0), 0.0)   # nothing controlled: hover thrust, level
    assert t == pytest.approx(x500.hover_thrust)
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0))
    pc.reset()
    q, t = pc.update(DT, (0, 0, -1), (0, 0, 0), 0.0, acceleration_sp_ned_m_s2=(0.0, 0.0, -GRAVITY_M_S2 * 0.5))
    assert t == pytest.approx(1.5 * x500.hover_thrust)
    pc.reset()
    q, t = pc.update(DT, (0, 0, -1), (0, 0, 0), 0.0, velocity_sp_ned_m_s=(5.0, None, None))
    tilt = math.acos(quat_to_rotation(np.array(q))[2, 2])
    assert tilt == pytest.approx(math.radians(x500.tilt_max_deg), abs=1e-6)   # tilt limit
