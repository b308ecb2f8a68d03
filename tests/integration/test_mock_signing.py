"""MAVLink 2 signing in the mock (real UDP): without the key nobody can arm, disarm, change mode or inject a
setpoint; a captured signed packet replayed later is rejected (also after a mock restart); the key holder flies;
with signing off nothing changes; the CLI refuses a key file others can read."""
from __future__ import annotations

import asyncio
import os
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import PX4_HOLD, PX4_OFFBOARD, MockProcess, Peer, SetpointStreamer
from offboard.mavsign import Signing

KEY = bytes.fromhex("8f" * 16 + "3c" * 16)
WRONG = bytes.fromhex("11" * 32)
ACCEPTED = mav.MAV_RESULT_ACCEPTED
ARM, MODE = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE
CMD = [sys.executable, "-m", "mock_autopilot"]


def _key_file(tmp_path, key: bytes = KEY, mode: int = 0o600):
    p = tmp_path / "mav.key"
    p.write_text(key.hex() + "\n")
    os.chmod(p, mode)
    return p


async def _peer(mock, key: bytes | None, sysid: int = 255, link_id: int = 0) -> Peer:
    peer = await Peer.open(mock.address, sysid=sysid)
    if key is not None:
        Signing(key, link_id=link_id).configure(peer.mav)
    peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    await peer.wait("HEARTBEAT", timeout=3)
    return peer


@pytest.fixture
async def signed_mock(tmp_path):
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0,
                                     signing_key=_key_file(tmp_path)))
    await mock.start()
    good = await _peer(mock, KEY)
    good.send(good.mav.param_set_encode(1, 1, b"COM_DISARM_PRFLT", -1.0, mav.MAV_PARAM_TYPE_REAL32))
    await good.wait("PARAM_VALUE", timeout=3, since=0)            # no auto-disarm while we test (4x speed)
    yield mock, good
    good.close()
    await mock.stop()


async def _no_ack(peer: Peer, command: int, *params: float, duration: float = 0.6) -> bool:
    p = list(params) + [0.0] * (7 - len(params))
    since = len(peer.msgs)
    peer.send(peer.mav.command_long_encode(1, 1, command, 0, *p))
    try:
        await peer.wait("COMMAND_ACK", lambda m: m.command == command, duration, since=since)
        return False
    except TimeoutError:
        return True


async def test_outgoing_is_signed_and_key_holder_commands(signed_mock):
    mock, good = signed_mock
    hb = await good.wait("HEARTBEAT")
    assert hb.get_signed()                                         # checked by the peer's own key
    assert await good.command(ARM, 1) == ACCEPTED and mock.commander.armed
    assert await good.command(MODE, 1, 3) == ACCEPTED and mock.commander.mode.name == "POSITION"
    assert await good.command(ARM, 0) == ACCEPTED and not mock.commander.armed
    assert mock.stats.signing.rejected == 0


async def test_without_key_cannot_arm_disarm_or_change_mode(signed_mock):
    mock, good = signed_mock
    bad = await _peer(mock, None, sysid=42)                       # unsigned HEARTBEAT is allowed: it is heard
    st = mock.stats.signing
    assert await _no_ack(bad, ARM, 1) and not mock.commander.armed
    assert st.rejected_unsigned == 1
    text = await good.wait("STATUSTEXT", lambda m: "Rejected" in m.text, timeout=3, since=0)
    assert text.text.startswith("Rejected unsigned COMMAND_LONG from 127.0.0.1:")
    assert await good.command(ARM, 1) == ACCEPTED
    assert await _no_ack(bad, ARM, 0, 21196) and mock.commander.armed          # forced disarm: ignored
    assert await _no_ack(bad, MODE, 1, 4, 6) and mock.commander.mode.name == "HOLD"   # Land: ignored
    bad.send(bad.mav.set_mode_encode(1, 1, PX4_OFFBOARD))
    await asyncio.sleep(0.3)
    assert mock.commander.mode.name == "HOLD" and mock.commander.armed
    assert st.rejected_unsigned == 4 and st.accepted_unsigned >= 1
    assert (await good.heartbeat_where(lambda m: m.custom_mode == PX4_HOLD)).base_mode \
        & mav.MAV_MODE_FLAG_SAFETY_ARMED
    # a key that is not ours: bad signature
    forger = await _peer(mock, WRONG, sysid=43)
    assert await _no_ack(forger, ARM, 0, 21196) and mock.commander.armed
    assert st.rejected_bad_signature == 1


async def test_without_key_cannot_inject_setpoints(signed_mock):
    mock, good = signed_mock
    bad = await _peer(mock, None, sysid=42)
    n0 = mock.stats.setpoints
    streamer = SetpointStreamer(bad, rate_hz=50, thrust=0.9).start()
    await asyncio.sleep(0.6)
    assert mock.stats.setpoints == n0                             # none reached the intake
    assert await good.command(MODE, 1, 6) == mav.MAV_RESULT_TEMPORARILY_REJECTED   # no offboard signal
    assert mock.stats.signing.rejected_unsigned >= 20
    # the key holder's stream counts, and the forged one still does not
    good_stream = SetpointStreamer(good, rate_hz=50, thrust=0.3).start()
    await asyncio.sleep(0.3)
    assert await good.command(MODE, 1, 6) == ACCEPTED
    assert await good.command(ARM, 1) == ACCEPTED
    streamer.thrust = 1.0
    await asyncio.sleep(0.5)
    assert mock.plant.dynamics.position_tuple[2] > -0.5           # 0.3 thrust: still on the ground
    assert mock.stats.peers[bad.transport.get_extra_info("sockname")[:2]].setpoints == 0
    await streamer.stop()
    await good_stream.stop()
    # STATUSTEXT is rate limited to one a second of mock time
    rej = [t for t, text in mock.commander.events if text.startswith("Rejected")]
    assert len(rej) <= mock.t_s - rej[0] + 1.0 + 1e-9 and len(rej) < mock.stats.signing.rejected


async def test_replayed_packet_rejected_also_after_restart(tmp_path):
    key = _key_file(tmp_path)
    captured: list[bytes] = []
    for run in range(2):
        mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0, signing_key=key))
        await mock.start()
        try:
            good = await _peer(mock, KEY)
            if run == 0:
                arm = good.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
                buf = arm.pack(good.mav)
                good.mav.seq += 1
                captured.append(buf)
                good.send_raw(buf)
                await good.wait("COMMAND_ACK", lambda m: m.command == ARM, 3, since=0)
                assert mock.commander.armed
                assert await good.command(ARM, 0) == ACCEPTED and not mock.commander.armed
            attacker = await Peer.open(mock.address, sysid=99)
            attacker.send_raw(captured[0])                       # the captured ARM, byte for byte
            await asyncio.sleep(0.4)
            assert not mock.commander.armed
            assert mock.stats.signing.rejected_replay == 1
            assert await good.command(ARM, 1) == ACCEPTED         # the live key holder still works
            attacker.close()
            good.close()
        finally:
            await mock.stop()
    state = (tmp_path / "mav.key.timestamp").read_text().splitlines()
    assert len(state) >= 2 and (os.stat(tmp_path / "mav.key.timestamp").st_mode & 0o077) == 0


async def test_signing_off_unchanged():
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0))
    await mock.start()
    try:
        plain = await _peer(mock, None)
        signed = await _peer(mock, KEY, sysid=77)
        hb = await plain.wait("HEARTBEAT")
        assert not hb.get_signed() and not hb._header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED
        assert await plain.command(ARM, 1) == ACCEPTED
        signed.send(signed.mav.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0))
        ack = await plain.wait("COMMAND_ACK", lambda m: m.command == ARM and m.target_system == 77, 3)
        assert ack.result == ACCEPTED and not mock.commander.armed  # a signed packet is just a packet here
        assert mock.stats.signing is None and mock.stats.dgram_rejected == 0
        plain.close()
        signed.close()
    finally:
        await mock.stop()


@pytest.mark.parametrize("mode, content, needle", [
    (0o644, KEY.hex(), "accessible by group/others"),
    (0o640, KEY.hex(), "chmod 600"),
    (0o600, "1234", "64 hex characters"),
    (0o600, "zz" * 32, "not hex"),
])
def test_cli_refuses_bad_key_file(tmp_path, mode, content, needle):
    p = tmp_path / "k"
    p.write_text(content)
    os.chmod(p, mode)
    r = subprocess.run(CMD + ["--signing-key", str(p), "--bind", "127.0.0.1:0", "--no-remote"],
                       capture_output=True, text=True, timeout=30)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and str(p) in lines[0], r.stderr
    assert "Traceback" not in r.stderr


async def test_cli_signing_run_reports_rejections(tmp_path):
    key = _key_file(tmp_path)
    async with await MockProcess.start("--signing-key", str(key), "--allow-unsigned", "HEARTBEAT", "--bind",
                                       "127.0.0.1:0", "--no-remote", "--speed", "4") as mock:
        bad = await Peer.open(("127.0.0.1", mock.port))
        bad.send(bad.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await bad.wait("HEARTBEAT", timeout=5)
        bad.send(bad.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        await bad.wait("STATUSTEXT", lambda m: "Rejected unsigned COMMAND_LONG" in m.text, timeout=5, since=0)
        bad.close()
        code, out, err = await mock.stop()
    assert code == 0, err
    assert "mock-autopilot: Rejected unsigned COMMAND_LONG from 127.0.0.1:" in out
    assert "signing: rejected 1 (unsigned 1, bad signature 0, replay 0)" in out
