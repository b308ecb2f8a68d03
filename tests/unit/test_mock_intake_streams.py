"""The mock's intake and streams through their narrow interface (mock_autopilot/endpoint.py), without sockets:
datagrams a pymavlink peer packed go in, what they send is collected from the Endpoint's callables."""
from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.clock import LockstepGate, SimClock
from mock_autopilot.commander import Commander
from mock_autopilot.dynamics import X_POS_NED_M
from mock_autopilot.endpoint import Endpoint
from mock_autopilot.intake import Intake
from mock_autopilot.personality import personality
from mock_autopilot.plant import Plant
from mock_autopilot.stats import Stats
from mock_autopilot.streams import MSG_AQ, MSG_LPN, Streams
from offboard.mavcodec import codec_for
from mock_autopilot.settings import load_sim_vehicle

ROOT = Path(__file__).resolve().parents[2]
PEER = ("127.0.0.1", 14540)
HOME = (47.397742, 8.545594, 488.0)


class Rig:
    """One mock's intake + streams on a collecting Endpoint; `peer` packs what a ground station would send."""

    def __init__(self, lockstep: bool = False, lean_codec: bool = True) -> None:
        self.sent: list = []                 # (msg id, message or fields, sample_ms) in send order
        self.texts: list[tuple[int, str]] = []
        self.peers: list = []
        self.answers = 0
        self.batches: list[str] = []
        self.clock = SimClock()
        self.plant = Plant(load_sim_vehicle(ROOT / "configs/vehicles/x500.yaml"), None,
                           position_ned_m=(1.0, 2.0, -5.0))
        pers = personality("px4")
        self.commander = Commander(self.plant, pers)
        self.mav = mav.MAVLink(None, 1, 1)
        self.gate = LockstepGate() if lockstep else None
        self.endpoint = Endpoint(
            clock=self.clock, dialect=mav, mav=self.mav, send=self._send, send_fields=self._send_fields,
            statustext=self._statustext, flush_texts=self._flush, add_peer=self.peers.append, plant=self.plant,
            commander=self.commander, personality=pers, home=HOME, gate=self.gate, answered=self._answered,
            open_batch=self._open, close_batch=self._close, sample_closed=lambda: self.batches.append("closed"))
        self.streams = Streams(self.endpoint, 1000)
        parser = mav.MAVLink(None, 255, 0)
        parser.robust_parsing = True
        self.stats = Stats()
        self.intake = Intake(self.endpoint, self.streams, parser, codec_for(mav) if lean_codec else None,
                             self.stats)
        self.peer = mav.MAVLink(None, 255, 190)

    def _send(self, msg) -> None:
        self.sent.append((msg.get_msgId(), msg, None))

    def _send_fields(self, msg_id: int, fields: tuple, sample_ms: int | None = None) -> None:
        self.sent.append((msg_id, fields, sample_ms))

    def _statustext(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def _flush(self) -> None:
        self.texts.extend(self.commander.outbox)
        self.commander.outbox.clear()

    def _answered(self) -> None:
        self.answers += 1

    def _open(self) -> bool:
        self.batches.append("open")
        return True

    def _close(self, opened: bool) -> None:
        self.batches.append(f"close {opened}")

    def feed(self, *msgs, addr=PEER) -> None:
        """One datagram holding msgs (packed by the peer)."""
        self.intake.process_datagram(b"".join(m.pack(self.peer) for m in msgs), addr)

    def of(self, msg_id: int) -> list:
        return [x for i, x, _ in self.sent if i == msg_id]


def command(rig: Rig, cmd: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return rig.peer.command_long_encode(1, 1, cmd, 0, *p)


@pytest.mark.parametrize("lean_codec", [True, False])
def test_a_command_is_acknowledged_and_its_sender_becomes_a_peer(lean_codec):
    rig = Rig(lean_codec=lean_codec)
    rig.clock.t_us = 2_000_000
    rig.feed(rig.peer.heartbeat_encode(6, 8, 0, 0, 0))
    rig.feed(command(rig, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    rig.feed(command(rig, 12345))                                   # not a command the mock knows
    acks = rig.of(mav.MAVLINK_MSG_ID_COMMAND_ACK)
    assert [(a.command, a.result) for a in acks] == [(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_RESULT_ACCEPTED),
                                                     (12345, mav.MAV_RESULT_UNSUPPORTED)]
    assert acks[0].target_system == 255 and acks[0].target_component == 190
    assert len(rig.of(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)) == 1    # after its ACK
    assert rig.peers == [PEER]                                       # once, however many datagrams
    assert rig.stats.dgram_ok == 3 and rig.stats.rx_ok == 3 and rig.stats.peers[PEER].sysid == 255
    assert rig.stats.commands[(12345, mav.MAV_RESULT_UNSUPPORTED)] == 1


def test_garbage_is_counted_not_raised_and_answers_nothing():
    rig = Rig()
    good = command(rig, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION).pack(rig.peer)
    rig.intake.process_datagram(b"\xfd\x09garbage", PEER)
    rig.intake.process_datagram(good[:-3], PEER)                    # truncated
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    rig.intake.process_datagram(bytes(bad_crc), PEER)
    assert rig.sent == [] and rig.peers == []
    assert rig.stats.rx_parsed == 3 and rig.stats.dgram_bad == 3 and rig.stats.dgram_ok == 0


def test_timesync_is_answered_with_the_simulated_clock():
    rig = Rig()
    rig.clock.t_us = 1_234_000
    rig.feed(rig.peer.timesync_encode(0, 42))
    (reply,) = rig.of(mav.MAVLINK_MSG_ID_TIMESYNC)
    assert (reply.tc1, reply.ts1) == (1_234_000_000, 42)


def test_parameters_and_their_complaints_go_through_the_endpoint():
    rig = Rig()
    rig.feed(rig.peer.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    assert rig.texts == [(4, "unknown parameter NO_SUCH_PARAM")] and rig.sent == []
    rig.feed(rig.peer.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    (value,) = rig.of(mav.MAVLINK_MSG_ID_PARAM_VALUE)
    assert value.param_id == "COM_OF_LOSS_T" and value.param_value == pytest.approx(1.0)


def test_a_setpoint_answers_the_lockstep_gate_even_when_it_is_refused():
    rig = Rig(lockstep=True)
    rig.gate.sample_sent(20)
    q = (1.0, 0.0, 0.0, 0.0)
    rig.feed(rig.peer.set_attitude_target_encode(19, 1, 1, 7, q, 0, 0, 0, 0.5))   # not the sample awaited
    assert rig.answers == 0 and rig.gate.pending_ms == 20
    rig.feed(rig.peer.set_attitude_target_encode(20, 1, 1, 7, q, 0, 0, 0, 0.5))
    assert rig.answers == 1 and rig.gate.pending_ms is None
    assert rig.stats.setpoints == 2 and rig.stats.setpoints_rejected == 0
    rig.feed(rig.peer.set_attitude_target_encode(21, 1, 1, 7, (float("nan"), 0, 0, 0), 0, 0, 0, 0.5))
    assert rig.stats.reject_reasons == {"non-finite quaternion": 1} and rig.answers == 1


def test_streams_stamp_the_state_sample_with_the_simulated_clock():
    rig = Rig()
    rig.clock.t_us = 0
    rig.streams.run()
    assert len(rig.of(mav.MAVLINK_MSG_ID_HEARTBEAT)) == 1 and rig.streams.next_due_us > 0
    (lpn,) = rig.of(MSG_LPN)
    (aq,) = rig.of(MSG_AQ)
    assert lpn[0] == aq[0] == 0
    rig.sent.clear()
    interval = rig.streams.table[MSG_LPN][0]
    rig.clock.t_us = interval
    rig.plant.steps(interval // 1000)
    rig.streams.run()
    ids = [i for i, _, _ in rig.sent]
    assert ids.index(MSG_AQ) < ids.index(MSG_LPN)                   # the sample: attitude first
    (lpn,) = rig.of(MSG_LPN)
    x = rig.plant.dynamics.x[X_POS_NED_M:X_POS_NED_M + 3]
    assert lpn[0] == interval // 1000 and lpn[1:4] == pytest.approx(tuple(x), abs=1e-12)
    assert lpn[1:3] == pytest.approx((1.0, 2.0)) and lpn[3] > -5.0                  # falling
    assert [s for i, _, s in rig.sent if i == MSG_LPN] == [interval // 1000]     # sample_ms: it closes the sample
    assert rig.batches == ["open", "close True", "closed"] * 2     # one datagram per sample, which closes it


def test_set_message_interval_through_the_intake_and_the_lockstep_refusal():
    for lockstep, expected in ((False, mav.MAV_RESULT_ACCEPTED), (True, mav.MAV_RESULT_DENIED)):
        rig = Rig(lockstep=lockstep)
        rig.feed(command(rig, mav.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_LPN, -1))
        (ack,) = rig.of(mav.MAVLINK_MSG_ID_COMMAND_ACK)
        assert ack.result == expected
        assert (rig.streams.table[MSG_LPN][0] == 0) == (not lockstep)
    rig.feed(command(rig, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ALTITUDE, 20_000))
    assert rig.streams.table[mav.MAVLINK_MSG_ID_ALTITUDE][0] == 20_000
