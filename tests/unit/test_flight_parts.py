"""The flight program's parts without sockets: the telemetry fed pymavlink message objects, the protocol over a
list as `send` with scripted ACKs, the setpoint stream and the supervisor's hand-over decisions on a fake clock."""
from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard.commands.fly import prepare
from offboard.flight.core import (EXIT_HANDOVER, HANDOVER, PRESTREAM, TAKEOFF, FlightCore, FlightError,
                                  FlightPlan)
from offboard.flight.protocol import Protocol
from offboard.flight.stream import SetpointStream
from offboard.flight.supervisor import Supervisor
from offboard.flight.telemetry import Telemetry
from offboard.link.autopilots import PX4, SetpointEncoder
from offboard.settings import load_mission

ROOT = Path(__file__).resolve().parents[2]
PX4_OFFBOARD, PX4_HOLD = 6 << 16, (4 << 16) | (3 << 24)
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _rx(msg, system: int = 1, component: int = 1):
    """`msg` as the link delivers it: packed by (system, component) and parsed again (with its header)."""
    sender = mav.MAVLink(None, system, component)
    return mav.MAVLink(None).parse_char(bytes(msg.pack(sender)))


def _heartbeat(custom_mode: int = 0, armed: bool = False, autopilot: int = mav.MAV_AUTOPILOT_PX4, component: int = 1):
    return _rx(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, autopilot, ARMED if armed else
                                             mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 4, 3),
               component=component)


def _values(msg) -> tuple:
    """(id, system, component, flat wire-order values): what the link hands to `feed_values`."""
    flat: list = []
    for name in msg.ordered_fieldnames:
        v = getattr(msg, name)
        flat.extend(v if isinstance(v, list) else [v])
    return (msg.get_msgId(), 1, 1, tuple(flat))


def _sample(tel: Telemetry, t_ms: int, z: float = 0.0, q=(1.0, 0.0, 0.0, 0.0)) -> None:
    tel.feed_values(_values(mav.MAVLink_attitude_quaternion_message(t_ms, *q, 0.0, 0.0, 0.0, [0.0] * 4)), 0)
    tel.feed_values(_values(mav.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, z, 0.0, 0.0, 0.0)), 0)


@pytest.fixture
def mission():
    return load_mission(ROOT / "configs" / "missions" / "spiral.yaml")


@pytest.fixture
def tel(mission):
    t = Telemetry(mission.file, say=lambda s: None, clock=Clock())
    t.said = []
    t.say = t.said.append
    return t


def test_telemetry_finds_the_autopilot_and_tracks_its_mode(tel):
    found = []
    tel.on_found = lambda ap, err: found.append((ap, err))
    tel.feed(_heartbeat(component=2))                          # not the autopilot's component
    tel.feed(_rx(mav.MAVLink_extended_sys_state_message(0, mav.MAV_LANDED_STATE_ON_GROUND)))   # before: ignored
    assert found == [] and tel.autopilot is None and tel.landed_state == 0
    tel.feed(_heartbeat(PX4_HOLD))
    assert isinstance(found[0][0], PX4) and found[0][1] is None and tel.target == (1, 1)
    assert tel.heartbeats == 1 and not tel.armed and tel.mode_name() == "AUTO.LOITER"
    changes = []
    tel.on_heartbeat = lambda m, changed: changes.append(changed)
    tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))
    tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))
    assert changes == [True, False] and tel.armed and tel.mode_name() == "OFFBOARD" and tel.heartbeats == 3
    tel.feed(_rx(mav.MAVLink_extended_sys_state_message(0, mav.MAV_LANDED_STATE_ON_GROUND)))
    tel.feed(_rx(mav.MAVLink_debug_vect_message(b"DIST_F", 0, 1.0, 2.0, 3.0)))
    tel.feed(_rx(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_WARNING, b"Preflight Fail: Accel")))
    assert tel.landed_state == mav.MAV_LANDED_STATE_ON_GROUND and tel.dist_f == (1.0, 2.0, 3.0)
    assert tel.recent_text(0.0) == "Preflight Fail: Accel" and tel.said == ["autopilot: Preflight Fail: Accel"]


def test_telemetry_names_an_autopilot_the_mission_does_not_want(mission):
    from dataclasses import replace
    tel = Telemetry(replace(mission.file, autopilot="ardupilot"), say=lambda s: None)
    found = []
    tel.on_found = lambda ap, err: found.append((ap, err))
    tel.feed(_heartbeat())
    assert tel.autopilot is None and found[0][0] is None and "mission says autopilot: ardupilot" in str(found[0][1])


def test_telemetry_samples_fresh_plausible_and_gaps(tel):
    states, bad, gaps = [], [], []
    tel.on_state = lambda st, t: states.append(st.t_s)
    tel.on_bad_sample = lambda t_s, reason: bad.append((t_s, reason))
    tel.on_gap = gaps.append
    tel.feed(_heartbeat())
    _sample(tel, 10)                                   # before ready(): kept, taken at ready()
    assert states == []
    tel.ready()
    assert states == [0.010]
    _sample(tel, 20)
    _sample(tel, 20)                                   # a duplicate: never answered twice
    _sample(tel, 15)                                   # reordered: older than the newest
    assert states == [0.010, 0.020] and tel.stale_samples == 2
    _sample(tel, 30, q=(1.2, 0.0, 0.0, 0.0))           # not a unit quaternion
    assert bad[-1][0] == 0.030 and "not unit" in bad[-1][1] and tel.bad_samples == 1
    _sample(tel, 40, z=-50.0)                          # a position jump
    assert "position jump" in bad[-1][1] and tel.bad_samples == 2 and tel.last_state.t_s == 0.020
    tel.clock.t = 105.0
    _sample(tel, 3040)                                 # 3 s of autopilot time later
    assert gaps == [pytest.approx(3.0)] and tel.last_sample_wall == 105.0


async def _until(cond, what: str, limit_s: float = 5.0) -> None:
    for _ in range(int(limit_s / 0.01)):
        if cond():
            return
        await asyncio.sleep(0.01)
    raise AssertionError(what)


class _Timeouts:
    command_s, mode_s = 0.3, 0.3


def _protocol(tel):
    sent: list = []
    tel.feed(_heartbeat())
    proto = Protocol(sent.append, tel, _Timeouts(), clock=tel.clock)
    tel.on_reply = proto.reply
    tel.on_heartbeat = lambda m, changed: proto.heartbeat(m)
    return proto, sent


async def test_protocol_retries_a_command_and_names_a_refusal(tel):
    proto, sent = _protocol(tel)
    task = asyncio.ensure_future(proto.command(PX4().arm(), "arming"))
    await _until(lambda: len(sent) == 2, "a second try after command_s / 3")      # the first ACK was lost
    assert [m.confirmation for m in sent] == [0, 1] and sent[0].command == mav.MAV_CMD_COMPONENT_ARM_DISARM
    tel.feed(_rx(mav.MAVLink_command_ack_message(mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_RESULT_ACCEPTED)))
    assert await task == mav.MAV_RESULT_ACCEPTED
    task = asyncio.ensure_future(proto.command(PX4().arm(), "arming"))
    await _until(lambda: len(sent) == 3, "sent")
    tel.feed(_rx(mav.MAVLink_command_ack_message(mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_RESULT_DENIED)))
    tel.feed(_rx(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_CRITICAL, b"Arming denied: no GPS")))
    with pytest.raises(FlightError, match=r"arming refused by the autopilot: DENIED \(Arming denied: no GPS\)"):
        await task
    with pytest.raises(FlightError, match="no COMMAND_ACK from the autopilot within 0.3 s"):
        await proto.command(PX4().set_land(), "landing")


async def test_protocol_waits_for_heartbeat_evidence_after_the_ack(tel):
    proto, sent = _protocol(tel)
    tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))
    task = asyncio.ensure_future(proto.command(PX4().set_land(), "landing"))
    await _until(lambda: sent, "sent")
    tel.feed(_rx(mav.MAVLink_command_ack_message(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED)))
    await task
    disarmed = lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED      # noqa: E731
    wait = asyncio.ensure_future(proto.wait_heartbeat(disarmed, "disarmed", 1.0))
    await asyncio.sleep(0)
    tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))
    await asyncio.sleep(0)
    assert not wait.done()
    tel.feed(_heartbeat(PX4_HOLD, armed=False))
    assert (await wait).custom_mode == PX4_HOLD
    with pytest.raises(FlightError, match=r"disarming: not confirmed by the HEARTBEAT within 0.05 s \(mode "
                                          r"AUTO.LOITER, disarmed\)"):
        await proto.wait_heartbeat(lambda m: False, "disarming", 0.05)


async def test_protocol_reads_and_writes_parameters(tel):
    proto, sent = _protocol(tel)
    task = asyncio.ensure_future(proto.read_param("MPC_THR_HOVER"))
    await _until(lambda: sent, "sent")
    assert sent[0].get_type() == "PARAM_REQUEST_READ" and sent[0].param_id == "MPC_THR_HOVER"
    tel.feed(_rx(mav.MAVLink_param_value_message(b"OTHER", 0.1, mav.MAV_PARAM_TYPE_REAL32, 2, 0)))
    tel.feed(_rx(mav.MAVLink_param_value_message(b"MPC_THR_HOVER", 0.55, mav.MAV_PARAM_TYPE_REAL32, 2, 1)))
    assert await task == pytest.approx(0.55)
    with pytest.raises(FlightError, match="setting GUID_OPTIONS: no PARAM_VALUE echo within 0.3 s"):
        await proto.write_param("GUID_OPTIONS", 8, mav.MAV_PARAM_TYPE_INT32)


def _stream(mission, tel):
    sent: list = []
    stream = SetpointStream(sent.append, tel, mission.file)
    ctrl, traj, hover = prepare(mission)
    ms = mission.file
    core = FlightCore(mission, ctrl, FlightPlan(traj, ms.duration_s, ms.takeoff, ms.landing), hover)
    tel.feed(_heartbeat())
    stream.start(core, SetpointEncoder(tel.autopilot, tel.target))
    tel.on_state, tel.on_bad_sample = stream.state, stream.bad_sample
    tel.streaming = lambda: stream.streaming
    tel.ready()
    return stream, sent


def test_stream_answers_each_sample_after_the_queued_commands(mission, tel):
    stream, sent = _stream(mission, tel)
    _sample(tel, 10)                                          # connecting: the idle answer
    assert [m.get_type() for m in sent] == ["SET_ATTITUDE_TARGET"] and sent[0].time_boot_ms == 10
    stream.core.enter(PRESTREAM, 0.01)
    stream.send_soon(PX4().set_offboard().message(1, 1))      # while streaming: goes out with the next tick
    assert len(sent) == 1
    _sample(tel, 20)
    assert [m.get_type() for m in sent[1:]] == ["COMMAND_LONG", "TIMESYNC", "SET_ATTITUDE_TARGET"]
    assert sent[2].ts1 == 20_000_000                          # a latency probe stamped with the sample
    assert sent[-1].time_boot_ms == 20 and sent[-1].thrust == 0.0 and stream.ticks == 2
    n = len(sent)
    _sample(tel, 30, q=(math.nan, 0.0, 0.0, 0.0))             # a bad sample: the last setpoint, stamped 30
    assert len(sent) == n + 1 and sent[-1].time_boot_ms == 30 and stream.ticks == 2


def test_supervisor_hands_over_on_mode_switch_gap_and_stale_telemetry(mission, tel):
    stream, sent = _stream(mission, tel)
    proto = Protocol(stream.send_soon, tel, _Timeouts(), clock=tel.clock)
    sup = Supervisor(mission.file, tel, stream, proto, sent.append, clock=tel.clock)
    tel.on_heartbeat, tel.on_gap = sup.heartbeat, sup.gap
    stream.handover = sup.handover
    loop = asyncio.new_event_loop()
    try:
        sup.abort = loop.create_future()
        tel.feed(_heartbeat(PX4_HOLD))
        sup.gap(5.0)                                          # not streaming yet: nothing to hand over
        assert not sup.abort.done() and stream.core.phase != HANDOVER
        _sample(tel, 10)
        stream.core.enter(TAKEOFF, 0.01)
        tel.feed(_heartbeat(PX4_HOLD))                        # OFFBOARD never confirmed: no hand-over
        assert not sup.abort.done()
        sup.offboard_seen = True
        tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))
        assert not sup.abort.done()
        tel.feed(_heartbeat(PX4_HOLD, armed=True))            # the pilot took over
        assert stream.core.phase == HANDOVER and sup.abort.done()
        exc = sup.abort.result()
        assert exc.code == EXIT_HANDOVER and "the autopilot is now in AUTO.LOITER" in str(exc)
        n = len(sent)
        _sample(tel, 20)                                      # handed over: no setpoint any more
        assert len(sent) == n
        # the wall-clock watchdog: a state sample older than safety.telemetry_timeout_s
        sup.abort = loop.create_future()
        stream.core.enter(TAKEOFF, 0.02)
        tel.clock.t = tel.last_sample_wall + mission.file.safety.telemetry_timeout_s + 0.1
        tel.last_hb_wall = tel.clock.t
        watchdog = loop.create_task(sup.watchdog())
        loop.run_until_complete(asyncio.wait_for(asyncio.shield(sup.abort), 2.0))
        watchdog.cancel()
        assert "telemetry lost: no state sample for" in str(sup.abort.result())
    finally:
        loop.close()


def test_supervisor_takes_disarmed_only_from_a_heartbeat_after_the_arming(mission, tel):
    """A hand-over between our arm request and the HEARTBEAT that confirms it: the last HEARTBEAT still says
    disarmed, and so may the next one (built before the arming); neither makes the vehicle disarmed."""
    stream, sent = _stream(mission, tel)
    sup = Supervisor(mission.file, tel, stream, Protocol(sent.append, tel, _Timeouts()), sent.append)
    assert not sup.armed()                                    # before we asked: the telemetry's word
    sup.we_armed, sup.disarm_evidence_after = True, tel.heartbeats + 1       # what MissionScript._arm sets
    tel.feed(_heartbeat(PX4_OFFBOARD))                        # built before the arming
    assert sup.armed()
    tel.feed(_heartbeat(PX4_OFFBOARD))                        # after it: disarmed means disarmed
    assert not sup.armed()
    tel.feed(_heartbeat(PX4_OFFBOARD, armed=True))          # the arming confirmed
    sup.disarm_evidence_after = tel.heartbeats
    assert sup.armed()
    tel.feed(_heartbeat(PX4_HOLD))
    assert not sup.armed()
