"""ArduPilot Copter personality: identity, mode numbers, GUIDED-only attitude targets, thrust as climb rate,
GUID_OPTIONS bit 3, GUID_TIMEOUT, arming failure -> FAILED."""
from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import Peer, SetpointStreamer

GUIDED, LOITER, LAND, GUIDED_NOGPS, STABILIZE = 4, 5, 9, 20, 0


@pytest.fixture
async def ap():
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0, autopilot="ardupilot",
                                     prearm_fail="Compass not calibrated"))
    await mock.start()
    peer = await Peer.open(mock.address, dialect=apm)
    peer.send(peer.mav.heartbeat_encode(apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    await peer.wait("HEARTBEAT", timeout=3)
    yield mock, peer
    peer.close()
    await mock.stop()


async def _climb_rate(peer: Peer, seconds_wall: float) -> float:
    a = await peer.wait("LOCAL_POSITION_NED")
    await asyncio.sleep(seconds_wall)
    b = await peer.wait("LOCAL_POSITION_NED")
    return -(b.z - a.z) / ((b.time_boot_ms - a.time_boot_ms) / 1000.0)


async def test_ardupilot_identity_modes_and_arming(ap):
    mock, peer = ap
    hb = await peer.wait("HEARTBEAT")
    assert hb.autopilot == apm.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == apm.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == STABILIZE
    since = len(peer.msgs)
    assert await peer.command(apm.MAV_CMD_COMPONENT_ARM_DISARM, 1) == apm.MAV_RESULT_FAILED
    assert "PreArm: Compass not calibrated" in (await peer.wait("STATUSTEXT", since=since)).text
    peer.send(peer.mav.param_set_encode(1, 1, b"MOCK_PREARM_FAIL", 0.0, apm.MAV_PARAM_TYPE_INT32))  # C-cast
    await peer.wait("PARAM_VALUE", lambda m: m.param_id == "MOCK_PREARM_FAIL" and m.param_value == 0.0)
    for mode in (GUIDED, LOITER, LAND, GUIDED_NOGPS):
        assert await peer.command(apm.MAV_CMD_DO_SET_MODE, 1, mode) == apm.MAV_RESULT_ACCEPTED
        await peer.heartbeat_where(lambda m, mode=mode: m.custom_mode == mode)
    assert await peer.command(apm.MAV_CMD_DO_SET_MODE, 1, 3) == apm.MAV_RESULT_FAILED      # AUTO: not flown here
    since = len(peer.msgs)
    peer.send(peer.mav.set_mode_encode(1, 1, GUIDED))
    ack = await peer.wait("COMMAND_ACK", since=since)
    assert ack.command == apm.MAVLINK_MSG_ID_SET_MODE and ack.result == apm.MAV_RESULT_ACCEPTED
    assert await peer.command(apm.MAV_CMD_COMPONENT_ARM_DISARM, 1) == apm.MAV_RESULT_ACCEPTED
    since = len(peer.msgs)
    peer.send(peer.mav.param_request_list_encode(1, 1))
    await peer.wait("PARAM_VALUE", since=since)
    await asyncio.sleep(0.2)
    names = {m.param_id for m in peer.msgs[since:] if m.get_type() == "PARAM_VALUE"}
    assert {"GUID_OPTIONS", "GUID_TIMEOUT"} <= names and "COM_OF_LOSS_T" not in names


async def test_ardupilot_guided_takeoff_and_attitude_climb_rate(ap):
    mock, peer = ap
    peer.send(peer.mav.param_set_encode(1, 1, b"MOCK_PREARM_FAIL", 0.0, apm.MAV_PARAM_TYPE_INT32))
    await peer.wait("PARAM_VALUE")
    # attitude targets outside GUIDED are refused
    r0 = mock.stats.setpoints_rejected
    peer.send(peer.attitude_target(0.5))
    await asyncio.sleep(0.1)
    assert mock.stats.setpoints_rejected == r0 + 1
    assert await peer.command(apm.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == apm.MAV_RESULT_FAILED  # not GUIDED
    assert await peer.command(apm.MAV_CMD_DO_SET_MODE, 1, GUIDED) == apm.MAV_RESULT_ACCEPTED
    assert await peer.command(apm.MAV_CMD_COMPONENT_ARM_DISARM, 1) == apm.MAV_RESULT_ACCEPTED
    assert await peer.command(apm.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == apm.MAV_RESULT_ACCEPTED
    await peer.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.9, timeout=5)
    # GUIDED_NOGPS attitude: thrust is a climb rate, 0.5 holds altitude, 0.7 climbs at 0.4 * WPNAV_SPEED_UP
    assert await peer.command(apm.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS) == apm.MAV_RESULT_ACCEPTED
    streamer = SetpointStreamer(peer, rate_hz=25.0, thrust=0.5).start()
    await asyncio.sleep(0.5)
    assert abs(await _climb_rate(peer, 0.5)) < 0.15
    streamer.thrust = 0.7
    await asyncio.sleep(0.4)
    assert await _climb_rate(peer, 0.5) == pytest.approx(1.0, abs=0.2)
    streamer.thrust = 0.5
    await asyncio.sleep(0.5)
    # GUID_OPTIONS bit 3: thrust is thrust (hover thrust holds, more climbs)
    peer.send(peer.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, apm.MAV_PARAM_TYPE_INT32))
    await peer.wait("PARAM_VALUE", lambda m: m.param_id == "GUID_OPTIONS")
    streamer.thrust = mock.vehicle.hover_thrust + 0.1
    await asyncio.sleep(0.5)
    assert await _climb_rate(peer, 0.3) > 1.0
    peer.send(peer.mav.param_set_encode(1, 1, b"GUID_OPTIONS", 0.0, apm.MAV_PARAM_TYPE_INT32))
    streamer.thrust = 0.5
    await asyncio.sleep(0.5)
    # GUID_TIMEOUT: no attitude target for 3 s -> level attitude, zero climb rate
    streamer.thrust = 0.8
    streamer.q = (0.9961947, 0.0871557, 0.0, 0.0)               # 10 deg roll
    await asyncio.sleep(0.3)
    await streamer.stop()
    att = await peer.wait("ATTITUDE")
    assert att.roll > 0.1
    stopped_ms = att.time_boot_ms
    # levelled once GUID_TIMEOUT (3 s simulated, 0.75 s wall at --speed 4) has run out: waited for on the mock's own
    # messages, so a loaded host that runs the mock slower than its pace only makes this take longer
    att = await peer.wait("ATTITUDE", lambda m: abs(m.roll) < 0.03, timeout=6.0)
    assert att.time_boot_ms - stopped_ms >= 2900, (att.time_boot_ms, stopped_ms)
    assert abs(await _climb_rate(peer, 0.4)) < 0.2
    assert await peer.command(apm.MAV_CMD_DO_SET_MODE, 1, LAND) == apm.MAV_RESULT_ACCEPTED
    await peer.heartbeat_where(lambda m: m.custom_mode == LAND)
