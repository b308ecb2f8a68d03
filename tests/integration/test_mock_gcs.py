"""The mock as a ground station (QGroundControl) sees it: the start-up requests over real UDP all get answers,
and `gcs=` sends everything to the ground station's port as PX4 SITL does to 14550."""
from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mav

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import Peer, free_udp_port


async def test_qgroundcontrol_style_startup_gets_an_answer_to_every_request():
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0))
    await mock.start()
    gcs = await Peer.open(mock.address, sysid=255, compid=190)
    try:
        # 1. heartbeat both ways
        gcs.send(gcs.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        hb = await gcs.wait("HEARTBEAT", timeout=3)
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.get_srcSystem() == 1
        # 2. AUTOPILOT_VERSION (QGC asks with REQUEST_MESSAGE, and the old REQUEST_AUTOPILOT_CAPABILITIES)
        since = len(gcs.msgs)
        assert await gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
            mav.MAV_RESULT_ACCEPTED
        ver = await gcs.wait("AUTOPILOT_VERSION", timeout=3, since=since)
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        # 3. the parameter list: every index once
        since = len(gcs.msgs)
        gcs.send(gcs.mav.param_request_list_encode(1, 1))
        first = await gcs.wait("PARAM_VALUE", timeout=3, since=since)
        total = first.param_count
        deadline = asyncio.get_running_loop().time() + 5.0
        while len({m.param_index for m in gcs.msgs[since:] if m.get_type() == "PARAM_VALUE"}) < total:
            assert asyncio.get_running_loop().time() < deadline, "parameter list incomplete"
            await asyncio.sleep(0.02)
        assert total > 0
        # 4. mission, geofence and rally lists: each answered with its own (empty) count
        for mission_type in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY):
            since = len(gcs.msgs)
            gcs.send(gcs.mav.mission_request_list_encode(1, 1, mission_type))
            count = await gcs.wait("MISSION_COUNT", lambda m, t=mission_type: m.mission_type == t, timeout=3,
                                   since=since)
            assert count.count == 0 and count.target_system == 255 and count.target_component == 190
        # an item of an empty list and an upload of items: refused with a MISSION_ACK, never silence
        since = len(gcs.msgs)
        gcs.send(gcs.mav.mission_request_int_encode(1, 1, 0, mav.MAV_MISSION_TYPE_MISSION))
        ack = await gcs.wait("MISSION_ACK", timeout=3, since=since)
        assert ack.type == mav.MAV_MISSION_INVALID_SEQUENCE
        since = len(gcs.msgs)
        gcs.send(gcs.mav.mission_count_encode(1, 1, 0, mav.MAV_MISSION_TYPE_FENCE))
        ack = await gcs.wait("MISSION_ACK", timeout=3, since=since)
        assert ack.type == mav.MAV_MISSION_ACCEPTED and ack.mission_type == mav.MAV_MISSION_TYPE_FENCE
        since = len(gcs.msgs)
        gcs.send(gcs.mav.mission_clear_all_encode(1, 1, mav.MAV_MISSION_TYPE_ALL))
        ack = await gcs.wait("MISSION_ACK", timeout=3, since=since)
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        since = len(gcs.msgs)
        gcs.send(gcs.mav.mission_count_encode(1, 1, 3, mav.MAV_MISSION_TYPE_MISSION))
        ack = await gcs.wait("MISSION_ACK", timeout=3, since=since)
        assert ack.type == mav.MAV_MISSION_UNSUPPORTED
    finally:
        gcs.close()
        await mock.stop()


async def test_gcs_link_streams_to_the_ground_station_port_without_being_asked():
    port = free_udp_port()
    listener = Peer()
    loop = asyncio.get_running_loop()
    await loop.create_datagram_endpoint(lambda: listener, local_addr=("127.0.0.1", port))
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, gcs=("127.0.0.1", port), speed=4.0))
    await mock.start()
    try:
        hb = await listener.wait("HEARTBEAT", timeout=3, since=0)     # the GCS never sent anything
        assert hb.get_srcSystem() == 1
        await listener.wait("ATTITUDE", timeout=3, since=0)
    finally:
        listener.close()
        await mock.stop()
