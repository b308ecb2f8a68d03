"""offboard.mavsign: key files, timestamps, allow-list and the three rejection reasons, on real pymavlink objects."""
from __future__ import annotations

import os

import pytest
from pymavlink.dialects.v20 import common as mav

from offboard import mavsign
from offboard.mavsign import (BAD_SIGNATURE, REPLAY, UNSIGNED, Signing, SigningKeyError, initial_timestamp,
                              is_signing_rejection, load_key, parse_allow_list, timestamp_from_unix)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
T0 = 1_700_000_000.0          # a fixed Unix time for deterministic timestamps


def _key_file(tmp_path, text: str, mode: int = 0o600):
    p = tmp_path / "key.hex"
    p.write_text(text)
    os.chmod(p, mode)
    return p


def _pair(sender_key=KEY, receiver_key=KEY, clock=T0, allow=mavsign.DEFAULT_ALLOW_UNSIGNED):
    tx = mav.MAVLink(None, 255, 190)
    if sender_key is not None:
        Signing(sender_key, link_id=3, clock=lambda: clock).configure(tx)
    rx = mav.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    sig = Signing(receiver_key, allow_unsigned=allow, clock=lambda: clock)
    sig.configure(rx)
    return tx, rx, sig


def _arm(tx):
    return tx.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx)


def _parse(rx, buf):
    return rx.parse_buffer(buf) or []


# --- key files ----------------------------------------------------------------------------------------------------

def test_load_key_hex_with_trailing_newline(tmp_path):
    p = _key_file(tmp_path, KEY.hex() + "\n")
    assert load_key(p) == KEY
    p2 = _key_file(tmp_path, "  " + KEY.hex().upper() + " \r\n")
    assert load_key(p2) == KEY


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o644, 0o660, 0o602, 0o610])
def test_key_readable_by_others_refused(tmp_path, mode):
    p = _key_file(tmp_path, KEY.hex(), mode)
    with pytest.raises(SigningKeyError) as e:
        load_key(p)
    msg = str(e.value)
    assert str(p) in msg and "group/others" in msg and "chmod 600" in msg and "\n" not in msg


@pytest.mark.parametrize("text, needle", [
    ("abc", "3 characters"), (KEY.hex() + "00", "66 characters"), ("g" * 64, "not hex"), ("", "0 characters"),
    (KEY.hex()[:32] + " " + KEY.hex()[32:], "not hex"),
])
def test_malformed_key_one_line(tmp_path, text, needle):
    p = _key_file(tmp_path, text)
    with pytest.raises(SigningKeyError) as e:
        load_key(p)
    assert str(p) in str(e.value) and needle in str(e.value) and "\n" not in str(e.value)
    assert isinstance(e.value, ValueError)


def test_missing_and_binary_key(tmp_path):
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "nope")
    p = tmp_path / "bin"
    p.write_bytes(b"\xff" * 64)
    os.chmod(p, 0o600)
    with pytest.raises(SigningKeyError, match="binary"):
        load_key(p)


# --- timestamps ---------------------------------------------------------------------------------------------------

def test_timestamp_units_and_persistence(tmp_path):
    assert timestamp_from_unix(mavsign.EPOCH_2015_UNIX_S + 1.0) == 100_000
    assert initial_timestamp(T0, None) == timestamp_from_unix(T0)
    assert initial_timestamp(T0, 10) == timestamp_from_unix(T0)             # clock ahead
    future = timestamp_from_unix(T0) + 5_000_000
    assert initial_timestamp(T0, future) == future + 1                       # clock went backwards
    p = _key_file(tmp_path, KEY.hex())
    s = Signing.from_file(p, clock=lambda: T0)
    m = mav.MAVLink(None, 1, 1)
    s.configure(m)
    assert m.signing.timestamp == timestamp_from_unix(T0)
    for _ in range(5):
        m.heartbeat_encode(0, 0, 0, 0, 0).pack(m)
    s.save()
    state = mavsign.state_path_for(p)
    assert state.name == "key.hex.timestamp" and (state.stat().st_mode & 0o077) == 0
    assert mavsign.read_state(state) == timestamp_from_unix(T0) + 5
    # a restart with the clock 10 s behind still signs with newer timestamps
    s2 = Signing.from_file(p, clock=lambda: T0 - 10.0)
    m2 = mav.MAVLink(None, 1, 1)
    s2.configure(m2)
    assert m2.signing.timestamp == timestamp_from_unix(T0) + 6
    assert Signing.from_file(p, persist=False, clock=lambda: T0 - 10).initial_timestamp() < timestamp_from_unix(T0)


# --- accept / reject ----------------------------------------------------------------------------------------------

def test_signed_accepted_and_outgoing_is_signed():
    tx, rx, sig = _pair()
    buf = _arm(tx)
    assert buf[2] & mav.MAVLINK_IFLAG_SIGNED and len(buf) > 13
    msgs = _parse(rx, buf)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"] and msgs[0].get_signed()
    assert sig.stats.rejected == 0


def test_unsigned_command_rejected_heartbeat_allowed():
    tx, rx, sig = _pair(sender_key=None)
    msgs = _parse(rx, _arm(tx))
    assert len(msgs) == 1 and is_signing_rejection(msgs[0])
    assert sig.stats.rejected_unsigned == 1
    r = sig.take_rejection()
    assert r.reason == UNSIGNED and r.msg_name == "COMMAND_LONG" and sig.take_rejection() is None
    hb = tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx)
    assert _parse(rx, hb)[0].get_type() == "HEARTBEAT"
    assert sig.stats.accepted_unsigned == 1 and sig.stats.rejected == 1
    # MAVLink 1 cannot be signed at all
    v1 = tx.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx, force_mavlink1=True)
    assert is_signing_rejection(_parse(rx, v1)[0]) and sig.stats.rejected_unsigned == 2


def test_wrong_key_is_bad_signature_and_cannot_poison_the_stream():
    _, rx, sig = _pair()
    forger = mav.MAVLink(None, 255, 190)
    fs = Signing(OTHER, link_id=3, clock=lambda: T0 + 3600.0)     # far-future timestamps
    fs.configure(forger)
    m = _parse(rx, _arm(forger))[0]
    assert is_signing_rejection(m) and sig.take_rejection().reason == BAD_SIGNATURE
    assert sig.stats.rejected_bad_signature == 1
    # the genuine sender (same link id, sysid, compid, current clock) is still accepted afterwards
    tx = mav.MAVLink(None, 255, 190)
    Signing(KEY, link_id=3, clock=lambda: T0).configure(tx)
    assert _parse(rx, _arm(tx))[0].get_type() == "COMMAND_LONG"


def test_replay_rejected():
    tx, rx, sig = _pair()
    first = _arm(tx)
    assert _parse(rx, first)[0].get_type() == "COMMAND_LONG"
    assert is_signing_rejection(_parse(rx, first)[0])             # the same packet again
    assert sig.take_rejection().reason == REPLAY and sig.stats.rejected_replay == 1
    # a new receiver (restart) still refuses a capture older than one minute (pymavlink's new-stream window)
    rx2 = mav.MAVLink(None, 1, 1)
    rx2.robust_parsing = True
    sig2 = Signing(KEY, clock=lambda: T0 + 61.0)
    sig2.configure(rx2)
    assert is_signing_rejection(_parse(rx2, first)[0]) and sig2.stats.rejected_replay == 1
    rx3 = mav.MAVLink(None, 1, 1)
    rx3.robust_parsing = True
    Signing(KEY, clock=lambda: T0 + 59.0).configure(rx3)
    assert _parse(rx3, first)[0].get_type() == "COMMAND_LONG"     # within the window: accepted once


def test_tampered_payload_is_bad_signature_after_crc_fix():
    """Change a byte and recompute the CRC: only the signature can tell."""
    tx, rx, sig = _pair()
    buf = bytearray(_arm(tx))
    msgbuf = buf[:-15]                        # header + payload
    msgbuf[10 + 28] ^= 0x01                   # a payload byte (command field region)
    from pymavlink.generator.mavcrc import x25crc
    crc = x25crc(bytes(msgbuf[1:]))
    crc.accumulate(bytes([mav.MAVLink_command_long_message.crc_extra]))
    forged = bytes(msgbuf) + crc.crc.to_bytes(2, "little") + bytes(buf[-13:])
    assert is_signing_rejection(_parse(rx, forged)[0])
    assert sig.take_rejection().reason == BAD_SIGNATURE


def test_allow_list_configurable_and_validated():
    tx, rx, sig = _pair(sender_key=None, allow=())
    assert is_signing_rejection(_parse(rx, tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx))[0])
    assert parse_allow_list("heartbeat, RADIO_STATUS") == ("HEARTBEAT", "RADIO_STATUS")
    assert parse_allow_list("none") == () and parse_allow_list("") == ()
    with pytest.raises(ValueError, match="NOT_A_MESSAGE"):
        parse_allow_list("HEARTBEAT,NOT_A_MESSAGE")
    tx, rx, sig = _pair(sender_key=None, allow=("COMMAND_LONG",))
    assert _parse(rx, _arm(tx))[0].get_type() == "COMMAND_LONG"


def test_signing_off_unchanged():
    tx = mav.MAVLink(None, 255, 190)
    rx = mav.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    buf = _arm(tx)
    assert not buf[2] & mav.MAVLINK_IFLAG_SIGNED
    assert _parse(rx, buf)[0].get_type() == "COMMAND_LONG"
    signed = mav.MAVLink(None, 255, 190)
    Signing(KEY, clock=lambda: T0).configure(signed)
    assert _parse(rx, _arm(signed))[0].get_type() == "COMMAND_LONG"     # a receiver without a key ignores it


def test_restart_keeps_incoming_streams(tmp_path):
    """A capture from before a restart of the receiver is a replay even within pymavlink's one-minute window."""
    p = _key_file(tmp_path, KEY.hex())
    tx = mav.MAVLink(None, 255, 190)
    Signing(KEY, link_id=3, clock=lambda: T0).configure(tx)
    capture = _arm(tx)
    rx = mav.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    s1 = Signing.from_file(p, clock=lambda: T0)
    s1.configure(rx)
    assert _parse(rx, capture)[0].get_type() == "COMMAND_LONG"
    s1.save()
    assert mavsign.read_streams(mavsign.state_path_for(p)) == {(3, 255, 190): timestamp_from_unix(T0)}
    rx2 = mav.MAVLink(None, 1, 1)
    rx2.robust_parsing = True
    s2 = Signing.from_file(p, clock=lambda: T0 + 5.0)
    s2.configure(rx2)
    assert is_signing_rejection(_parse(rx2, capture)[0]) and s2.stats.rejected_replay == 1
    assert _parse(rx2, _arm(tx))[0].get_type() == "COMMAND_LONG"        # the live sender goes on
