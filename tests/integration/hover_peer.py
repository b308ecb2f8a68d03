"""A minimal offboard flyer for lockstep tests under faults: answers each NEW state sample once (never a stale or
duplicate one, see clock.py 6.), enters OFFBOARD, arms, climbs to 2 m and hovers with a PD on thrust. Commands
are re-sent until their ACK arrives (the link may lose them). Logs every answered sample."""
from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mav

from mock_peer import Peer

SAMPLE_US = 4000          # 250 Hz
Z_REF_M = -2.0            # NED


class HoverPeer:
    def __init__(self, peer: Peer, n_samples: int, hover: float, answer: bool = True) -> None:
        self.peer = peer
        self.n = n_samples
        self.hover = hover
        self.answer = answer
        self.k = 0
        self.last_t = -1
        self.log: list[tuple] = []
        self.acks: list[tuple] = []
        self.acked: set = set()
        self.modes: list[tuple] = []
        self._q = None
        self.done = asyncio.get_running_loop().create_future()
        peer.on_message = self._on

    def _on(self, m) -> None:
        t = m.get_type()
        if t == "ATTITUDE_QUATERNION":
            self._q = (m.time_boot_ms, m.q1, m.q2, m.q3, m.q4)
        elif t == "COMMAND_ACK":
            self.acks.append((self.k, m.command, m.result))
            if m.result == mav.MAV_RESULT_ACCEPTED:
                self.acked.add(m.command)
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.modes.append((self.k, m.custom_mode, m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))
        elif t == "LOCAL_POSITION_NED":
            if m.time_boot_ms <= self.last_t:
                return                                    # stale or duplicate: never answered
            self.last_t = m.time_boot_ms
            self.log.append(("s", m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz, self._q))
            if self.answer:
                self._answer(m)

    def _cmd(self, command: int, *p: float) -> None:
        p = list(p) + [0.0] * (7 - len(p))
        self.peer.send(self.peer.mav.command_long_encode(1, 1, command, 0, *p))

    def _answer(self, m) -> None:
        k = self.k
        self.k += 1
        if k % 25 == 0 and mav.MAV_CMD_SET_MESSAGE_INTERVAL not in self.acked:
            self._cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, SAMPLE_US)
        if k >= 20 and k % 10 == 0 and mav.MAV_CMD_DO_SET_MODE not in self.acked:
            self._cmd(mav.MAV_CMD_DO_SET_MODE, 1, 6)
        if k >= 25 and k % 10 == 5 and mav.MAV_CMD_DO_SET_MODE in self.acked \
                and mav.MAV_CMD_COMPONENT_ARM_DISARM not in self.acked:
            self._cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if mav.MAV_CMD_COMPONENT_ARM_DISARM in self.acked:
            thrust = self.hover + 0.08 * (m.z - Z_REF_M) + 0.12 * m.vz
            thrust = min(0.9, max(0.05, thrust))
        else:
            thrust = 0.2
        self.peer.send(self.peer.mav.set_attitude_target_encode(m.time_boot_ms, 1, 1, 7, (1.0, 0.0, 0.0, 0.0),
                                                                0.0, 0.0, 0.0, thrust))
        if self.k >= self.n and not self.done.done():
            self.done.set_result(None)


async def open_pair(options_kw: dict, n_samples: int, **peer_kw):
    """A peer socket first, then a lockstep mock that sends to it from t = 0 (no discovery needed). The gate's
    wall-clock grace defaults to 30 s: this peer answers every new sample, so the grace only matters when the
    machine is loaded, and a missed grace (a skipped sample) would make the run depend on the host's speed."""
    from mock_autopilot.server import MockAutopilot, MockOptions
    options_kw = {"lockstep_grace_s": 30.0, **options_kw}
    peer = await Peer.open(("127.0.0.1", 9), **peer_kw)
    local = peer.transport.get_extra_info("sockname")[:2]
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=local, lockstep=True, **options_kw))
    await mock.start()
    peer.target = mock.address
    hp = HoverPeer(peer, n_samples, mock.vehicle.hover_thrust)
    return mock, peer, hp
