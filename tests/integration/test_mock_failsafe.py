"""Offboard-loss failsafe: Hold after COM_OF_LOSS_T of simulated time (within 0.1 s), Land after COM_FAIL_ACT_T.

Runs in lockstep so the last setpoint's simulated arrival time is exactly the sample it answered."""
from __future__ import annotations

import asyncio
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import PX4_HOLD, PX4_LAND, Peer


class Flyer:
    """Lockstep peer: offboard climb with attitude setpoints, then stops answering at sample `stop_at`."""

    def __init__(self, peer: Peer, hover: float, stop_at: int, setup=()) -> None:
        self.peer, self.hover, self.stop_at, self.setup = peer, hover, stop_at, setup
        self.k = 0
        self.last_answered_ms = None
        self.seen = None
        self.stopped = asyncio.get_running_loop().create_future()
        peer.on_message = self._on

    def _on(self, m) -> None:
        if m.get_type() != "LOCAL_POSITION_NED" or m.time_boot_ms == self.seen:
            return
        self.seen = m.time_boot_ms
        k, p = self.k, self.peer
        self.k += 1
        if k == 0:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10000, 0, 0, 0, 0, 0))
            for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                           mav.MAVLINK_MSG_ID_DEBUG_VECT):       # not read here: keep the socket calm
                p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1,
                                                 0, 0, 0, 0, 0))
            for msg in self.setup:
                p.send(msg)
        if k == 10:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        if k == 12:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        if k >= self.stop_at:
            if not self.stopped.done():
                self.stopped.set_result(None)
            return
        thrust = 0.2 if k < 12 else (0.7 if k < 120 else self.hover)
        p.send(p.attitude_target(thrust, t_ms=m.time_boot_ms))
        self.last_answered_ms = m.time_boot_ms


async def _fly_and_lose(setup_params: dict) -> tuple[MockAutopilot, Peer, Flyer]:
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, lockstep_grace_s=0.05,
                                     lockstep_idle_speed=4.0))
    await mock.start()
    peer = await Peer.open(mock.address)
    setup = []
    for name, (value, ptype) in setup_params.items():
        wire = struct.unpack("<f", struct.pack("<i", value))[0] if ptype == mav.MAV_PARAM_TYPE_INT32 else value
        setup.append(peer.mav.param_set_encode(1, 1, name.encode(), wire, ptype))
    flyer = Flyer(peer, mock.vehicle.hover_thrust, stop_at=300, setup=setup)
    peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    await asyncio.wait_for(flyer.stopped, 20)
    return mock, peer, flyer


@pytest.mark.parametrize("loss_t", [1.0, 0.5])
async def test_offboard_loss_hold_then_land(loss_t):
    params = {"COM_FAIL_ACT_T": (2.0, mav.MAV_PARAM_TYPE_REAL32)}
    if loss_t != 1.0:
        params["COM_OF_LOSS_T"] = (loss_t, mav.MAV_PARAM_TYPE_REAL32)
    mock, peer, flyer = await _fly_and_lose(params)
    try:
        assert mock.commander.in_air and mock.commander.mode.name == "OFFBOARD"
        st = await peer.wait("STATUSTEXT", lambda m: "Failsafe activated" in m.text, timeout=5, since=0)
        assert st.severity == mav.MAV_SEVERITY_CRITICAL
        t_fs = [t for t, e in mock.commander.events if e.startswith("Failsafe activated")][0]
        t_last = flyer.last_answered_ms / 1000.0
        assert abs(t_fs - t_last - loss_t) <= 0.1, (t_fs, t_last)
        # on the wire: the samples just before the STATUSTEXT are stamped within one tick of it
        before = [m for m in peer.msgs[:peer.msgs.index(st)] if m.get_type() == "LOCAL_POSITION_NED"]
        assert abs(before[-1].time_boot_ms / 1000.0 - t_last - loss_t) <= 0.1
        hb = await peer.heartbeat_where(lambda m: m.custom_mode == PX4_HOLD, timeout=5)
        assert hb.system_status == mav.MAV_STATE_CRITICAL
        await peer.wait("STATUSTEXT", lambda m: m.text.startswith("Failsafe: Land"), timeout=5, since=0)
        t_land = [t for t, e in mock.commander.events if e.startswith("Failsafe: Land")][0]
        assert abs(t_land - t_fs - 2.0) <= 0.05
        await peer.heartbeat_where(lambda m: m.custom_mode == PX4_LAND, timeout=5)
    finally:
        peer.close()
        await mock.stop()


async def test_offboard_loss_action_disarm_param():
    """COM_OBL_RC_ACT = 7 (Disarm) with no delay."""
    mock, peer, flyer = await _fly_and_lose({"COM_OBL_RC_ACT": (7, mav.MAV_PARAM_TYPE_INT32),
                                             "COM_FAIL_ACT_T": (0.0, mav.MAV_PARAM_TYPE_REAL32)})
    try:
        await peer.heartbeat_where(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, timeout=5)
        assert any(e == "Failsafe: disarm" for _, e in mock.commander.events)
    finally:
        peer.close()
        await mock.stop()
