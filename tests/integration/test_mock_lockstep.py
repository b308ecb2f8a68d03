"""Lockstep: a minimal pymavlink peer answers every state sample; two runs with one seed give the same log; a tick is
one datagram (the sample and what the steps before it emitted, clock.py 1.)."""
from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mav

from mock_autopilot.settings import DisturbanceSettings, DrydenSettings, SinusoidSettings
from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import Peer

SAMPLE_US = 4000          # 250 Hz


class LockstepPeer:
    """Answers each sample T with a setpoint stamped T; a tiny script keyed on the sample count."""

    def __init__(self, peer: Peer, n_samples: int, hover: float, stop_answering_at: int | None = None,
                 strict: bool = True) -> None:
        self.peer = peer
        self.strict = strict
        self.incomplete = 0
        self.n = n_samples
        self.hover = hover
        self.stop_at = stop_answering_at
        self.k = 0
        self.last_t = None
        self.log: list[tuple] = []
        self.acks: list[tuple] = []
        self._pending: dict = {}
        self.done = asyncio.get_running_loop().create_future()
        peer.on_message = self._on

    def _on(self, m) -> None:
        t = m.get_type()
        if t == "ATTITUDE_QUATERNION":
            self._pending["q"] = (m.time_boot_ms, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed)
        elif t == "ODOMETRY":
            self._pending["odom"] = (m.time_usec, m.vx, m.vy, m.vz)
        elif t == "COMMAND_ACK":
            self.acks.append((self.k, m.command, m.result))
        elif t == "DEBUG_VECT":
            self.log.append(("dist", m.name, m.time_usec, m.x, m.y, m.z))
        elif t == "LOCAL_POSITION_NED":
            if m.time_boot_ms == self.last_t:
                return                                    # a re-sent sample: already answered
            self.last_t = m.time_boot_ms
            q = self._pending.get("q")
            odom = self._pending.get("odom")
            complete = (q is not None and q[0] == m.time_boot_ms and odom is not None
                        and odom[0] == m.time_boot_ms * 1000)
            if not complete:                              # UDP may drop datagrams when nobody waits for us
                assert not self.strict, "sample = ATTITUDE_QUATERNION, ODOMETRY, LOCAL_POSITION_NED, one stamp"
                self.incomplete += 1
                self._answer(m.time_boot_ms)
                return
            self.log.append(("s", m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz) + q[1:] + odom[1:])
            self._answer(m.time_boot_ms)

    def _answer(self, t_ms: int) -> None:
        k = self.k
        self.k += 1
        p, peer = self.peer, self.peer
        if k == 0:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, SAMPLE_US, 0, 0, 0, 0, 0))
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,   # ODOMETRY in every sample
                                             mav.MAVLINK_MSG_ID_ODOMETRY, SAMPLE_US, 0, 0, 0, 0, 0))
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             mav.MAVLINK_MSG_ID_DEBUG_VECT, 20000, 0, 0, 0, 0, 0))
        if k == 20:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        if k == 25:
            p.send(p.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        if self.stop_at is not None and k >= self.stop_at:
            if not self.done.done():
                self.done.set_result(None)
            return
        thrust = 0.2 if k < 30 else (0.72 if k < 300 else self.hover)
        q = (0.9998477, 0.0, 0.0174524, 0.0) if 400 <= k < 500 else (1.0, 0.0, 0.0, 0.0)   # 2 deg pitch
        peer.send(peer.mav.set_attitude_target_encode(t_ms, 1, 1, 7, q, 0.0, 0.0, 0.0, thrust))
        if k >= self.n and not self.done.done():
            self.done.set_result(None)


def _disturbance() -> DisturbanceSettings:
    return DisturbanceSettings(
        sinusoid=SinusoidSettings(offset=(0.2, 0.0, 0.0, 0.0, 0.0, 0.0), amplitude=(0.5, 0.3, 0.2, 0.01, 0.01, 0.0),
                                  omega_rad_s=(1.0, 0.7, 1.3, 2.0, 1.0, 0.0)),
        dryden=DrydenSettings(enabled=True))


async def _run(seed: int, n: int = 750) -> tuple[list, list, MockAutopilot]:
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, seed=seed,
                                     disturbance=_disturbance()))
    await mock.start()
    try:
        peer = await Peer.open(mock.address)
        lp = LockstepPeer(peer, n, mock.vehicle.hover_thrust)
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await asyncio.wait_for(lp.done, 60)
        peer.close()
        return lp.log, lp.acks, mock
    finally:
        await mock.stop()


async def test_lockstep_log_identical_across_runs_and_seed_matters():
    log1, acks1, mock1 = await _run(seed=7)
    log2, acks2, mock2 = await _run(seed=7)
    samples = [r for r in log1 if r[0] == "s"]
    assert len(samples) >= 750
    times = [r[1] for r in samples]
    assert times[0] == 0
    assert all(b - a == SAMPLE_US // 1000 for a, b in zip(times[1:], times[2:])), "250 Hz samples after k=0"
    assert mock1.gate.timeouts == 0, "the peer kept the mock in lockstep"
    assert [r for r in acks1] == [r for r in acks2]
    assert all(res == mav.MAV_RESULT_ACCEPTED for _, _, res in acks1)
    assert log1 == log2                                     # bit-identical telemetry, disturbances included
    assert min(r[4] for r in samples) < -1.0                # it climbed
    assert mock1.commander.armed and mock1.commander.mode.name == "OFFBOARD"
    log3, _, _ = await _run(seed=8)
    assert log3 != log1                                     # the seed reaches the disturbance


async def test_lockstep_free_runs_without_answers_and_recovers():
    """The peer stops answering: after the grace the mock runs on by itself (failsafe in simulated time)."""
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, lockstep_grace_s=0.05,
                                     lockstep_idle_speed=4.0))
    await mock.start()
    try:
        peer = await Peer.open(mock.address)
        lp = LockstepPeer(peer, 10 ** 9, mock.vehicle.hover_thrust, stop_answering_at=350, strict=False)
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await asyncio.wait_for(lp.done, 30)
        t_stop = lp.last_t
        await peer.wait("STATUSTEXT", lambda m: "Failsafe" in m.text, timeout=10)
        assert mock.gate.free_running and mock.gate.timeouts == 1
        ev = [t for t, text in mock.commander.events if text.startswith("Failsafe activated")]
        assert abs(ev[0] - t_stop / 1000.0 - 1.0) <= 0.1
        # answering again brings it back into lockstep
        lp.stop_at = None
        for _ in range(100):
            if not mock.gate.free_running:
                break
            await asyncio.sleep(0.05)
        assert not mock.gate.free_running
        t0 = mock.t_us
        await asyncio.sleep(0.2)
        assert mock.t_us > t0
        peer.close()
    finally:
        await mock.stop()


class DatagramPeer(Peer):
    """Also keeps each datagram's messages (type, stamp) as one group."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.datagrams: list[list] = []

    def datagram_received(self, data, addr) -> None:
        n = len(self.msgs)
        super().datagram_received(data, addr)
        self.datagrams.append([(m.get_type(), getattr(m, "time_boot_ms", getattr(m, "time_usec", 0) // 1000))
                               for m in self.msgs[n:]])


async def test_lockstep_sample_is_one_datagram_and_odometry_keeps_its_rate():
    """Packetising (clock.py 1.): a tick is one datagram holding the sample (ATTITUDE_QUATERNION and
    LOCAL_POSITION_NED of one stamp, once each), which closes it, and what the mock emitted since the previous
    sample (the streams due at that sample's instant first); ODOMETRY, not asked for, streams at PX4's 30 Hz, only
    inside samples and with their stamp."""
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, seed=1))
    await mock.start()
    try:
        peer = await DatagramPeer.open(mock.address)
        n = 500
        done = asyncio.get_running_loop().create_future()
        state = {"k": 0, "last": -1}

        def on(m):
            if m.get_type() != "LOCAL_POSITION_NED" or m.time_boot_ms <= state["last"]:
                return
            state["last"] = m.time_boot_ms
            if state["k"] == 0:
                peer.send(peer.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, SAMPLE_US, 0, 0, 0,
                                                       0, 0))
            state["k"] += 1
            if state["k"] % 7 == 0:                       # a reply goes out at once, between the tick datagrams
                peer.send(peer.mav.timesync_encode(0, state["k"]))
            peer.send(peer.attitude_target(0.2, t_ms=m.time_boot_ms))
            if state["k"] >= n and not done.done():
                done.set_result(None)
        peer.on_message = on
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await asyncio.wait_for(done, 30)
        peer.close()
    finally:
        await mock.stop()
    samples = [d for d in peer.datagrams if any(t == "LOCAL_POSITION_NED" for t, _ in d)]
    assert len(samples) >= n
    odometry = 0
    carried = 0
    prev_stamp = None
    for d in samples[2:]:                                 # after the first (t = 0) and the interval change
        kinds = [t for t, _ in d]
        stamp = [s for t, s in d if t == "LOCAL_POSITION_NED"][0]
        assert kinds.count("LOCAL_POSITION_NED") == 1 and kinds.count("ATTITUDE_QUATERNION") == 1, d
        assert kinds[-1] == "LOCAL_POSITION_NED", d                       # the sample closes its datagram
        stamps = [s for t, s in d if s != 0]                                # 0: a message without a stamp
        assert stamps == sorted(stamps) and (prev_stamp is None or stamps[0] >= prev_stamp), d   # time order
        carried += prev_stamp is not None and stamps[0] == prev_stamp     # due at the previous sample's instant
        prev_stamp = stamp
        assert all(s == stamp for t, s in d if t in ("ATTITUDE_QUATERNION", "ODOMETRY")), d
        odometry += kinds.count("ODOMETRY")
    assert not any("ODOMETRY" in [t for t, _ in d] for d in peer.datagrams if d not in samples)
    span_s = (samples[-1][-1][1] - samples[2][-1][1]) / 1000.0
    assert abs(odometry / span_s - 30.0) < 2.0, (odometry, span_s)
    assert carried > len(samples) // 10              # ATTITUDE and GLOBAL_POSITION_INT every 20 ms, at a sample
    # on the wire in the order packed: consecutive sequence numbers (also across the replies sent at once)
    seqs = [m.get_seq() for m in peer.msgs]
    replies = sum(m.get_type() == "TIMESYNC" for m in peer.msgs)
    assert replies >= n // 7 - 1
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), [
        (k, a, b) for k, (a, b) in enumerate(zip(seqs, seqs[1:])) if (b - a) % 256 != 1][:5]
    # a tick is one datagram: the COMMAND_ACK, the TIMESYNC replies (each with the streams carried ahead of it, if
    # any) and the t = 0 streams are the only others
    assert len(peer.datagrams) - len(samples) - 2 * replies < 20, (len(peer.datagrams) - len(samples), replies)
    assert mock.stats.tx_datagrams < mock.stats.tx / 2


def test_a_long_batch_goes_out_in_whole_packets_of_at_most_an_mtu():
    from mock_autopilot.server import MAX_DATAGRAM_BYTES
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=("127.0.0.1", 9), lockstep=True))
    sent = []

    class Sink:
        def sendto(self, data, addr):
            sent.append(bytes(data))
    mock._transport = Sink()
    opened = mock._open_batch()
    assert opened
    for k in range(40):                                   # chunked STATUSTEXTs: ~60 packets, several kB
        mock.commander.say(6, f"text number {k} " + "x" * 60)
    mock._flush_outbox()
    mock._close_batch(opened)
    assert len(sent) > 2 and all(len(d) <= MAX_DATAGRAM_BYTES for d in sent)
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    texts = []
    for d in sent:
        msgs = parser.parse_buffer(d)
        assert msgs and parser.buf_len() == 0 and all(m.get_type() == "STATUSTEXT" for m in msgs)
        texts += msgs
    assert len(texts) == mock.stats.tx == 80 and mock.stats.tx_datagrams == len(sent)
    assert [m.get_seq() for m in texts] == [k & 0xFF for k in range(80)]
