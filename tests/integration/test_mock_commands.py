"""PX4 wire behaviour of the mock: heartbeat, command results, offboard entry rule, params, streams, intake."""
from __future__ import annotations

import asyncio
import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import PX4_HOLD, PX4_LAND, PX4_OFFBOARD, Peer, SetpointStreamer

ACCEPTED, TEMP_REJECTED = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.fixture
async def px4():
    """A PX4 mock at 4x real time and a peer that has said hello."""
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0, prearm_fail=None))
    await mock.start()
    peer = await Peer.open(mock.address)
    peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    await peer.wait("HEARTBEAT", timeout=3)
    yield mock, peer
    peer.close()
    await mock.stop()


async def test_heartbeat_identity_and_streams(px4):
    mock, peer = px4
    hb = await peer.wait("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mav.MAV_TYPE_QUADROTOR and hb.autopilot == mav.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == PX4_HOLD and hb.system_status == mav.MAV_STATE_STANDBY
    for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT",
                 "ALTITUDE", "EXTENDED_SYS_STATE", "SYS_STATUS", "DEBUG_VECT", "HOME_POSITION", "BATTERY_STATUS"):
        await peer.wait(name, timeout=3, since=0)
    ess = peer.last("EXTENDED_SYS_STATE")
    assert ess.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    ss = peer.last("SYS_STATUS")
    assert ss.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert 0 < ss.battery_remaining <= 100 and ss.voltage_battery > 14000
    gpi = peer.last("GLOBAL_POSITION_INT")
    assert abs(gpi.lat - 473977420) < 10 and gpi.relative_alt == 0
    names = {m.name for m in peer.of_type("DEBUG_VECT")}
    assert names == {"DIST_F", "DIST_T"}
    # streams follow simulated time: ATTITUDE at 100 Hz of simulated time
    att = peer.of_type("ATTITUDE")
    span_ms = att[-1].time_boot_ms - att[0].time_boot_ms
    assert span_ms > 0 and abs((len(att) - 1) / (span_ms / 1000.0) - 100.0) < 10.0


async def test_request_message_and_capabilities(px4):
    mock, peer = px4
    since = len(peer.msgs)
    assert await peer.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED
    av = await peer.wait("AUTOPILOT_VERSION", since=since)
    for cap in (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED, mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert av.capabilities & cap
    since = len(peer.msgs)
    assert await peer.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ACCEPTED
    await peer.wait("AUTOPILOT_VERSION", since=since)
    since = len(peer.msgs)
    assert await peer.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) == ACCEPTED
    await peer.wait("HOME_POSITION", since=since, timeout=1)
    assert await peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 397) == mav.MAV_RESULT_UNSUPPORTED


async def test_set_message_interval(px4):
    mock, peer = px4
    assert await peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 50000) == ACCEPTED
    await asyncio.sleep(0.1)
    since = len(peer.msgs)
    await asyncio.sleep(0.6)
    att = [m for m in peer.msgs[since:] if m.get_type() == "ATTITUDE"]
    rate = (len(att) - 1) / ((att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0)
    assert abs(rate - 20.0) < 2.0
    assert await peer.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1) == ACCEPTED
    await asyncio.sleep(0.05)
    assert await peer.no_message("ATTITUDE", duration=0.3)
    since = len(peer.msgs)
    assert await peer.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == ACCEPTED
    mi = await peer.wait("MESSAGE_INTERVAL", since=since)
    assert mi.interval_us in (33000, 34000)


async def test_command_results_unknown_and_other_system(px4):
    mock, peer = px4
    assert await peer.command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    assert await peer.command(31010) == mav.MAV_RESULT_UNSUPPORTED
    since = len(peer.msgs)
    peer.send(peer.mav.command_long_encode(2, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert await peer.no_message("COMMAND_ACK", duration=0.4)
    assert not mock.commander.armed and mock.stats.ignored_other_system >= 1
    # target_system 0 (broadcast) is for us too; COMMAND_INT works as COMMAND_LONG
    peer.send(peer.mav.command_int_encode(0, 0, 0, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = await peer.wait("COMMAND_ACK", since=since)
    assert ack.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == ACCEPTED
    assert ack.target_system == 255 and ack.target_component == 190
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED


async def test_prearm_failure_refuses_arming_with_reason():
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0, prearm_fail="Gyro uncalibrated"))
    async with mock:
        peer = await Peer.open(mock.address)
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        ss = await peer.wait("SYS_STATUS", timeout=3)
        assert not ss.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        since = len(peer.msgs)
        assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == TEMP_REJECTED
        st = await peer.wait("STATUSTEXT", since=since)
        assert "Gyro uncalibrated" in st.text and st.severity <= mav.MAV_SEVERITY_CRITICAL
        # forced arming skips the checks (PX4 magic 21196); then clear the failure through the param
        assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == ACCEPTED
        assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED
        peer.send(peer.mav.param_set_encode(1, 1, b"MOCK_PREARM_FAIL", struct.unpack("<f", struct.pack("<i", 0))[0],
                                            mav.MAV_PARAM_TYPE_INT32))
        await peer.wait("PARAM_VALUE", lambda m: m.param_id == "MOCK_PREARM_FAIL")
        assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        hb = await peer.heartbeat_where(lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == mav.MAV_STATE_ACTIVE
        peer.close()


async def test_offboard_entry_rule(px4):
    mock, peer = px4
    since = len(peer.msgs)
    assert await peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == TEMP_REJECTED      # no setpoints yet
    st = await peer.wait("STATUSTEXT", since=since)
    assert "Offboard" in st.text
    peer.send(peer.attitude_target(0.2))                                                # one, then silence
    await asyncio.sleep(0.3)                                                           # 1.2 s simulated
    assert await peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == TEMP_REJECTED
    streamer = SetpointStreamer(peer, rate_hz=20.0, thrust=0.2).start()                # 5 Hz simulated
    await asyncio.sleep(0.3)
    assert await peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ACCEPTED
    await peer.heartbeat_where(lambda m: m.custom_mode == PX4_OFFBOARD)
    # SET_MODE message works too (acked as DO_SET_MODE, as PX4 does)
    since = len(peer.msgs)
    peer.send(peer.mav.set_mode_encode(1, 1, PX4_HOLD))
    ack = await peer.wait("COMMAND_ACK", since=since)
    assert ack.command == mav.MAV_CMD_DO_SET_MODE and ack.result == ACCEPTED
    await streamer.stop()


async def test_takeoff_land_auto_disarm(px4):
    mock, peer = px4
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert await peer.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 2.0) == ACCEPTED
    await peer.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_TAKEOFF, timeout=3)
    await peer.heartbeat_where(lambda m: m.custom_mode == PX4_HOLD, timeout=5)       # takeoff done -> Hold
    lp = await peer.wait("LOCAL_POSITION_NED")
    assert abs(lp.z + 2.0) < 0.3
    assert (await peer.wait("EXTENDED_SYS_STATE")).landed_state == mav.MAV_LANDED_STATE_IN_AIR
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == TEMP_REJECTED   # not landed
    assert await peer.command(mav.MAV_CMD_NAV_LAND) == ACCEPTED
    await peer.heartbeat_where(lambda m: m.custom_mode == PX4_LAND, timeout=2)
    await peer.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_LANDING, timeout=2)
    await peer.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND, timeout=5)
    # COM_DISARM_LAND = 2 s simulated later: disarmed
    hb = await peer.heartbeat_where(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
    assert hb.system_status == mav.MAV_STATE_STANDBY
    t_land = [t for t, e in mock.commander.events if e == "Landing detected"][-1]
    t_disarm = [t for t, e in mock.commander.events if e.startswith("Disarmed")][-1]
    assert abs(t_disarm - t_land - 2.0) < 0.05


async def test_force_disarm_in_air(px4):
    mock, peer = px4
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert await peer.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 489.5) == ACCEPTED
    await peer.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_TAKEOFF, timeout=3)
    await asyncio.sleep(0.2)
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACCEPTED
    assert not mock.commander.armed


async def test_params(px4):
    mock, peer = px4
    since = len(peer.msgs)
    peer.send(peer.mav.param_request_list_encode(1, 1))
    first = await peer.wait("PARAM_VALUE", since=since)
    await asyncio.sleep(0.2)
    values = {m.param_id: m for m in peer.msgs[since:] if m.get_type() == "PARAM_VALUE"}
    assert len(values) == first.param_count
    for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "COM_DISARM_LAND"):
        assert name in values
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert values["COM_OBL_RC_ACT"].param_type == mav.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", values["COM_OBL_RC_ACT"].param_value))[0] == 0   # bytewise
    assert values["MPC_THR_HOVER"].param_value == pytest.approx(mock.vehicle.hover_thrust, abs=1e-3)
    since = len(peer.msgs)
    peer.send(peer.mav.param_request_read_encode(1, 1, b"COM_DISARM_LAND", -1))
    pv = await peer.wait("PARAM_VALUE", since=since)
    assert pv.param_id == "COM_DISARM_LAND" and pv.param_value == pytest.approx(2.0)
    since = len(peer.msgs)
    peer.send(peer.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, mav.MAV_PARAM_TYPE_REAL32))
    pv = await peer.wait("PARAM_VALUE", since=since)
    assert pv.param_value == pytest.approx(0.5) and mock.commander.params["COM_OF_LOSS_T"] == 0.5
    since = len(peer.msgs)
    peer.send(peer.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0],
                                        mav.MAV_PARAM_TYPE_INT32))
    pv = await peer.wait("PARAM_VALUE", since=since)
    assert mock.commander.params["COM_OBL_RC_ACT"] == 4
    since = len(peer.msgs)
    peer.send(peer.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", math.nan, mav.MAV_PARAM_TYPE_REAL32))
    pv = await peer.wait("PARAM_VALUE", since=since)
    assert pv.param_value == pytest.approx(0.5)                                   # refused: value unchanged
    since = len(peer.msgs)
    peer.send(peer.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert "unknown parameter" in (await peer.wait("STATUSTEXT", since=since)).text


async def test_timesync_reply(px4):
    mock, peer = px4
    since = len(peer.msgs)
    peer.send(peer.mav.timesync_encode(0, 123456789))
    ts = await peer.wait("TIMESYNC", since=since)
    assert ts.ts1 == 123456789 and ts.tc1 > 0


async def test_malformed_datagrams_counted_and_dropped(px4):
    mock, peer = px4
    good = peer.mav.command_long_encode(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(peer.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    bad0 = mock.stats.rx_bad
    for data in (b"\x00\x01garbage", bytes(bad_crc), good[:7], good[:-3], b"\xfd", b"", bytes(range(256))):
        peer.send_raw(data)
    await asyncio.sleep(0.2)
    assert mock.stats.rx_bad - bad0 >= 6
    assert await peer.command(mav.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED             # still alive
    per_peer = [p for p in mock.stats.peers.values() if p.rx_bad]
    assert per_peer and per_peer[0].rx_ok > 0


async def test_bad_setpoints_rejected_and_counted(px4):
    mock, peer = px4
    r0 = mock.stats.setpoints_rejected
    nan = math.nan
    peer.send(peer.attitude_target(nan))
    peer.send(peer.attitude_target(1.5))
    peer.send(peer.attitude_target(0.5, q=(nan, 0, 0, 0)))
    peer.send(peer.attitude_target(0.5, q=(0.0, 0.0, 0.0, 0.0)))
    peer.send(peer.mav.set_attitude_target_encode(0, 1, 1, 128, (1, 0, 0, 0), 1e3, 0, 0, 0.5))     # rates 1000 rad/s
    peer.send(peer.mav.set_position_target_local_ned_encode(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                            nan, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0))
    peer.send(peer.mav.set_actuator_control_target_encode(0, 0, 1, 1, (2.0, 0, 0, 0.5, 0, 0, 0, 0)))
    await asyncio.sleep(0.2)
    assert mock.stats.setpoints_rejected - r0 == 7
    # a stream of only rejected setpoints does not count as an offboard signal
    assert await peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == TEMP_REJECTED


async def _offboard_armed(peer, make) -> SetpointStreamer:
    """Stream `make()` at 25 Hz, switch to OFFBOARD and arm; the streamer keeps going (stop it at the end)."""
    streamer = SetpointStreamer(peer, rate_hz=25.0)
    streamer.make = make
    streamer.start()
    await asyncio.sleep(0.2)
    assert await peer.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ACCEPTED
    assert await peer.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    return streamer


async def test_position_target_offboard_flight(px4):
    mock, peer = px4
    target = (1.0, -0.5, -2.0)

    def sp():
        return peer.mav.set_position_target_local_ned_encode(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b100111111000,
                                                             *target, 0, 0, 0, 0, 0, 0, 0.3, 0)
    streamer = await _offboard_armed(peer, sp)
    await asyncio.sleep(2.5)                                                            # 10 s simulated
    lp = await peer.wait("LOCAL_POSITION_NED")
    assert math.dist((lp.x, lp.y, lp.z), target) < 0.2
    att = await peer.wait("ATTITUDE")
    assert abs(att.yaw - 0.3) < 0.05
    await streamer.stop()


async def test_torque_mode_actuator_control_target(px4):
    mock, peer = px4
    hover = mock.vehicle.hover_thrust
    state = {"roll": 0.0}

    def sp():
        return peer.mav.set_actuator_control_target_encode(0, 0, 1, 1,
                                                           (state["roll"], 0.0, 0.0, hover, 0, 0, 0, 0))
    streamer = await _offboard_armed(peer, sp)
    await asyncio.sleep(0.2)
    state["roll"] = 0.01                                                                 # small + roll torque
    since = len(peer.msgs)
    att = await peer.wait("ATTITUDE", lambda m: m.rollspeed > 0.05, timeout=3, since=since)
    assert att.rollspeed > 0.05
    assert mock.plant.mode == "torque"
    await streamer.stop()
