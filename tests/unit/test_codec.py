"""The lean MAVLink 2 codec (offboard/mavcodec.py) against pymavlink: the same bytes when packing, the same messages
(every attribute) when parsing, for every hot message and every message id of the dialect it can handle; anything
it does not take (signed, MAVLink 1, bad CRC, truncated, garbage) returns None so the caller's pymavlink path
decides, and the offboard link counts every fuzzed datagram exactly as with pymavlink alone."""
from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav_ap
from pymavlink.dialects.v20 import common as mav

from offboard.mavcodec import HOT_IDS, Codec, codec_for, crc16, lean_ids, wire_index
from offboard.link.transport import MavlinkLink, parse_url
from offboard.mavsign import Signing

_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2 ** 32 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint64_t": (0, 2 ** 64 - 1),
               "int64_t": (-2 ** 63, 2 ** 63 - 1)}


def _value(rng: random.Random, ftype: str, zero: bool):
    if zero:
        return 0.0 if ftype in ("float", "double") else 0
    if ftype == "float":
        v = rng.choice((rng.uniform(-1e3, 1e3), rng.uniform(-1.0, 1.0), math.nan, math.inf, 0.0))
        return struct.unpack("<f", struct.pack("<f", v))[0]
    if ftype == "double":
        return rng.choice((rng.uniform(-1e6, 1e6), math.nan, 0.0))
    lo, hi = _INT_RANGES[ftype.replace("_mavlink_version", "")]
    return rng.choice((lo, hi, rng.randint(lo, hi), 0))


def _random_message(cls, rng: random.Random, zero_tail: bool = False):
    """A message of class cls with random field values; zero_tail: the last declared fields 0 (truncation)."""
    return cls(*_random_fields(cls, rng, zero_tail))


def _random_fields(cls, rng: random.Random, zero_tail: bool = False) -> list:
    """Random constructor arguments of message class cls (see _random_message)."""
    values = []
    n = len(cls.fieldnames)
    for i, (_name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        length = cls.lengths[cls.orders[i]]
        zero = zero_tail and i >= n // 2
        if ftype == "char":                 # raw bytes: text, NULs inside and at the end, non-ASCII, overlong
            size = max(1, cls.array_lengths[cls.orders[i]])
            values.append(b"" if zero else bytes(rng.choice((rng.randint(32, 126), 0, 0xE9))
                                                 for _ in range(rng.randint(0, size + 2))))
        elif length == 1:
            values.append(_value(rng, ftype, zero))
        else:
            values.append([_value(rng, ftype, zero) for _ in range(length)])
    return values


def _same_value(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b)) and type(a) is type(b)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and type(a) is type(b)


def assert_same_message(lean, ref) -> None:
    """Every attribute pymavlink's decode set on ref, equal on lean (the header's too)."""
    assert type(lean).__name__ == type(ref).__name__ and isinstance(lean, type(ref))
    for key, want in vars(ref).items():
        got = getattr(lean, key)
        if key == "_header":
            assert vars(got) == vars(want)
        elif key in ("_msgbuf", "_payload") and want is not None:
            assert bytes(got) == bytes(want), key
        else:
            assert _same_value(got, want), (ref.get_type(), key, got, want)
    assert lean.get_type() == ref.get_type() and lean.get_srcSystem() == ref.get_srcSystem()
    assert lean.get_seq() == ref.get_seq() and lean.get_crc() == ref.get_crc() and str(lean) == str(ref)


def _parser(dialect=mav):
    p = dialect.MAVLink(None)
    p.robust_parsing = True
    return p


def _pymavlink_parse(data: bytes, dialect=mav) -> tuple[list, bool]:
    """(messages, clean): what a fresh pymavlink parser makes of one datagram."""
    p = _parser(dialect)
    msgs = p.parse_buffer(data) or []
    clean = bool(msgs) and p.buf_len() == 0 and all(m.get_msgId() != mav.MAVLINK_MSG_ID_BAD_DATA for m in msgs)
    return msgs, clean


@pytest.mark.parametrize("dialect", [mav, mav_ap], ids=["common", "ardupilotmega"])
@pytest.mark.parametrize("msg_id", HOT_IDS)
def test_hot_messages_pack_and_parse_like_pymavlink(dialect, msg_id):
    codec = Codec(dialect)
    rng = random.Random(msg_id)
    cls = dialect.mavlink_map[msg_id]
    for k in range(60):
        sender = dialect.MAVLink(None, rng.randint(0, 255), rng.randint(0, 255))
        sender.seq = rng.randint(0, 255)
        msg = _random_message(cls, rng, zero_tail=k % 3 == 1) if k % 10 else cls(*[
            b"" if cls.fieldtypes[i] == "char" else [0] * cls.lengths[cls.orders[i]] if cls.lengths[cls.orders[i]] > 1
            else 0 for i in range(len(cls.fieldnames))])                # all zero: a one-byte payload
        want = msg.pack(sender)
        assert codec.pack(msg, sender) == want
        assert codec.pack_values(msg_id, codec._specs[msg_id].wire_values(msg), sender.seq, sender.srcSystem,
                                 sender.srcComponent) == want
        if k % 10 == 0:
            assert want[1] == 1                                         # MAVLink 2 truncation to one byte
        got = codec.parse(want, _parser(dialect))
        ref, clean = _pymavlink_parse(want, dialect)
        assert clean and got is not None and len(got) == len(ref) == 1
        assert_same_message(got[0], ref[0])


@pytest.mark.parametrize("dialect", [mav, mav_ap], ids=["common", "ardupilotmega"])
@pytest.mark.parametrize("msg_id", HOT_IDS)
def test_values_path_gives_the_wire_values_of_pymavlinks_message(dialect, msg_id):
    """A `values_ids` frame: (id, source system, source component, values), values being exactly what
    `wire_values` gives of pymavlink's own decode of the frame (truncated zero tails included), and `wire_index`
    pointing at every field."""
    codec = Codec(dialect)
    rng = random.Random(1000 + msg_id)
    cls = dialect.mavlink_map[msg_id]
    chars = {n for n, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
    for k in range(40):
        sender = dialect.MAVLink(None, rng.randint(0, 255), rng.randint(0, 255))
        data = _random_message(cls, rng, zero_tail=k % 3 == 1).pack(sender)
        got = codec.parse(data, _parser(dialect), frozenset((msg_id,)))
        ref, clean = _pymavlink_parse(data, dialect)
        assert clean and got is not None and len(got) == 1
        mid, src_sys, src_comp, values = got[0]
        assert (mid, src_sys, src_comp) == (msg_id, sender.srcSystem, sender.srcComponent)
        want = codec.wire_values(ref[0])
        trim = [v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in values]    # char fields: NUL-padded
        assert len(values) == len(want) and all(_same_value(a, b) for a, b in zip(trim, want))
        for name in cls.fieldnames:
            v = values[wire_index(msg_id, name, dialect)]
            if name in chars:
                assert v.rstrip(b"\x00") == getattr(ref[0], "_" + name + "_raw")
            else:
                r = getattr(ref[0], name)
                assert _same_value(v, r[0] if isinstance(r, list) else r), (cls.msgname, name)


def test_wire_index_of_the_hot_path_fields():
    assert [wire_index(mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, f) for f in
            ("time_boot_ms", "q", "body_roll_rate", "thrust", "target_system", "type_mask")] == [0, 1, 5, 8, 9, 11]
    assert [wire_index(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, f) for f in ("time_boot_ms", "x", "vx")] == [0, 1, 4]
    with pytest.raises(KeyError, match="no field 'w'"):
        wire_index(mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, "w")


@pytest.mark.parametrize("dialect", [mav, mav_ap], ids=["common", "ardupilotmega"])
def test_every_lean_capable_message_of_the_dialect(dialect):
    """The generator (pymavlink's struct formats, orders, lengths, crc_extra, char fields) is right for every
    message of the dialect, not just the hot ones."""
    ids = lean_ids(dialect)
    assert len(ids) > 100
    codec = Codec(dialect, ids)
    rng = random.Random(7)
    sender = dialect.MAVLink(None, 1, 1)
    for msg_id in ids:
        cls = dialect.mavlink_map[msg_id]
        for k in range(4):
            fields = _random_fields(cls, rng, zero_tail=k == 1)
            msg = cls(*fields)
            sender.seq = (sender.seq + 1) & 0xFF
            want = msg.pack(sender)
            assert codec.pack(msg, sender) == want, cls.msgname
            assert codec.pack_fields(msg_id, fields, sender.seq, 1, 1) == want, cls.msgname
            got = codec.parse(want, _parser(dialect))
            ref, clean = _pymavlink_parse(want, dialect)
            assert clean and got is not None, cls.msgname
            assert_same_message(got[0], ref[0])


def test_messages_that_are_not_hot_are_left_to_pymavlink():
    codec = codec_for(mav)
    sender = mav.MAVLink(None, 1, 1)
    assert codec.pack(sender.statustext_encode(4, b"hello"), sender) is None
    assert codec.pack(sender.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), sender) is None


def test_signing_sender_is_not_lean_packed():
    sender = mav.MAVLink(None, 1, 1)
    Signing(bytes(range(32)), link_id=3).configure(sender)
    msg = sender.attitude_encode(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert codec_for(mav).pack(msg, sender) is None


def _sample_datagram(seq0: int = 7) -> bytes:
    """A lockstep datagram as the mock sends it: sample + other streams + a char message + a non-hot one."""
    m = mav.MAVLink(None, 1, 1)
    m.seq = seq0
    nan21 = [math.nan] + [0.0] * 20
    msgs = [m.attitude_quaternion_encode(1234, 0.9, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
            m.odometry_encode(1234000, 1, 12, 1.0, 2.0, -3.0, (0.9, 0.1, 0.2, 0.3), 0.1, 0.2, 0.3, 0.01, 0.02,
                              0.03, nan21, nan21, 0, 1, 100),
            m.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
            m.heartbeat_encode(2, 12, 1, 6 << 16, 4, 3),
            m.statustext_encode(4, b"Takeoff detected"),
            m.extended_sys_state_encode(1, 2),
            m.debug_vect_encode(b"DIST_F", 1234000, 0.1, 0.2, 0.3)]
    out = b""
    for x in msgs:
        out += x.pack(m)
        m.seq = (m.seq + 1) & 0xFF
    return out


def test_multi_message_datagram_parses_like_pymavlink():
    data = _sample_datagram()
    got = codec_for(mav).parse(data, _parser())
    ref, clean = _pymavlink_parse(data)
    assert clean and got is not None and len(got) == len(ref) == 7
    for a, b in zip(got, ref):
        assert_same_message(a, b)


def test_unknown_id_comes_back_as_pymavlink_unknown():
    payload = bytes(range(1, 20))
    data = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 5, 200, 10, 0xABCD, 0x0A) + payload + b"\x12\x34"
    data = _sample_datagram()[:44] + data
    got = codec_for(mav).parse(data, _parser())
    ref, clean = _pymavlink_parse(data)
    assert got is not None and [m.get_type() for m in got] == [m.get_type() for m in ref]
    assert got[1].get_msgId() == ref[1].get_msgId() == mav.MAVLINK_MSG_ID_UNKNOWN


def test_what_the_lean_path_refuses():
    codec = codec_for(mav)
    m = mav.MAVLink(None, 1, 1)
    good = m.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0).pack(m)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x55
    signer = mav.MAVLink(None, 1, 1)
    Signing(bytes(range(32)), link_id=1).configure(signer)
    signed = signer.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0).pack(signer)
    v1 = m.local_position_ned_encode(5, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0).pack(m, force_mavlink1=True)
    hot_bad_payload_crc = bytearray(good)
    hot_bad_payload_crc[12] ^= 0x01                      # a flipped payload bit: CRC mismatch
    nonhot_bad = bytearray(m.extended_sys_state_encode(1, 2).pack(m))
    nonhot_bad[-2] ^= 0xFF
    flags = bytearray(good)
    flags[2] = 0x02                                      # an unknown incompat flag
    for data in (bytes(bad_crc), signed, v1, good[:-1], good + b"\x00", good + good[:5], b"", b"\xfd",
                 bytes(hot_bad_payload_crc), good + bytes(nonhot_bad), bytes(flags), b"\x00" * 40):
        assert codec.parse(data, _parser()) is None, data.hex()


def test_zero_length_and_overlong_payloads_match_pymavlink():
    """A sender may truncate a payload to nothing, or send more than the struct needs (a newer dialect)."""
    codec = codec_for(mav)
    for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_HEARTBEAT):
        cls = mav.mavlink_map[msg_id]
        for payload in (b"", bytes(range(1, cls.unpacker.size + 9))):
            body = struct.pack("<BBBBBBHB", len(payload), 0, 0, 9, 1, 1, msg_id & 0xFFFF, msg_id >> 16) + payload
            crc = crc16(bytes((cls.crc_extra,)), crc16(body))
            data = b"\xfd" + body + struct.pack("<H", crc)
            got = codec.parse(data, _parser())
            ref, clean = _pymavlink_parse(data)
            assert clean and got is not None
            assert_same_message(got[0], ref[0])


def _mutations(rng: random.Random, base: list[bytes], n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        d = bytearray(rng.choice(base))
        k = rng.randrange(7)
        if k == 0:
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(len(d) * 8)
                d[i // 8] ^= 1 << (i % 8)
        elif k == 1:
            d = d[:rng.randrange(1, len(d))]
        elif k == 2:
            d[1] = (d[1] + rng.randint(1, 255)) & 0xFF
        elif k == 3:
            d += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 30)))
        elif k == 4:
            d = bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
        elif k == 5:
            d[rng.randrange(len(d))] = 0xFD                             # a false start marker
        out.append(bytes(d))                                              # k == 6: unchanged
    return out


def _base_datagrams() -> list[bytes]:
    m = mav.MAVLink(None, 1, 1)
    singles = [x.pack(m) for x in (
        m.set_attitude_target_encode(123, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.6),
        m.timesync_encode(0, 123456789), m.heartbeat_encode(6, 8, 0, 0, 4),
        m.command_long_encode(1, 1, 511, 0, 31, 4000, 0, 0, 0, 0, 0), m.statustext_encode(2, b"x"))]
    return singles + [_sample_datagram(), _sample_datagram(250)[:300], b"".join(singles)]


def test_fuzzed_datagrams_lean_result_is_pymavlink_result_or_none():
    rng = random.Random(2024)
    codec = codec_for(mav)
    taken = 0
    for data in _mutations(rng, _base_datagrams(), 20000):
        got = codec.parse(data, _parser())
        if got is None:
            continue
        ref, clean = _pymavlink_parse(data)
        assert clean and len(got) == len(ref), data.hex()
        for a, b in zip(got, ref):
            assert_same_message(a, b)
        taken += 1
    assert taken > 2000                                  # the unchanged and harmlessly mutated ones


def test_offboard_link_counts_fuzz_exactly_as_pymavlink_alone():
    """The same 20,000 mutated datagrams through a link with the lean codec and one without: identical counters
    and identical delivered messages."""
    datagrams = _mutations(random.Random(11), _base_datagrams(), 20000)
    values_ids = frozenset((mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                            mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET))
    reads = frozenset((mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_STATUSTEXT, mav.MAVLINK_MSG_ID_TIMESYNC,
                       mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE))           # not ODOMETRY, COMMAND_LONG, DEBUG_VECT
    results = []
    for lean in (True, False):
        got = []
        link = MavlinkLink(parse_url("udpout://127.0.0.1:9"), lambda m, t, got=got: got.append(m),
                           on_values=lambda v, t, got=got: got.append(v), values_ids=values_ids, reads=reads)
        if not lean:
            link._codec = None
        for i, d in enumerate(datagrams):
            link._datagram(d, ("127.0.0.1", 9), i)
            if i == 5000:
                link.lock_peer(1, 1)
        assert link.stats.accounted
        results.append((link.stats.as_dict(), [m if isinstance(m, tuple) else (m.get_type(), m.get_seq(), str(m))
                                               for m in got]))
    assert results[0][0] == results[1][0]
    assert repr(results[0][1]) == repr(results[1][1])           # repr: NaN values compare equal
    assert results[0][0]["dg_ok"] > 1000 and results[0][0]["dg_bad"] > 1000
    assert sum(isinstance(m, tuple) and m[0] in values_ids for m in results[0][1]) > 1000
    delivered = {m[0] for m in results[0][1]}          # message ids (values) and type names (messages)
    assert delivered >= {"HEARTBEAT", "TIMESYNC"} and not delivered & {"ODOMETRY", "COMMAND_LONG", "DEBUG_VECT"}


def test_messages_not_read_are_checked_and_counted_not_delivered():
    """`reads`: the sample datagram's ODOMETRY, STATUSTEXT and DEBUG_VECT are counted as received from the peer
    but not delivered (nor decoded); a bad CRC on one of them still drops the datagram."""
    data = _sample_datagram()
    got = []
    link = MavlinkLink(parse_url("udpout://127.0.0.1:9"), lambda m, t: got.append(m.get_type()),
                       reads=frozenset((mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                                        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)))
    link._datagram(data, ("127.0.0.1", 9), 0)
    assert got == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HEARTBEAT", "EXTENDED_SYS_STATE"]
    assert link.stats.rx_messages == 7 and link.stats.dg_ok == 1
    bad = bytearray(data)
    bad[-3] ^= 0xFF                                      # DEBUG_VECT's payload: its CRC no longer matches
    link._datagram(bytes(bad), ("127.0.0.1", 9), 1)
    assert link.stats.dg_bad == 1 and link.stats.rx_messages == 7 and len(got) == 4


def test_a_decoded_message_can_be_packed_again():
    """A relay may re-send what it parsed: pymavlink's pack works on a lean-decoded message."""
    data = _sample_datagram()
    sender = mav.MAVLink(None, 1, 1)
    for m in codec_for(mav).parse(data, _parser()):
        sender.seq = m.get_seq()
        again = m.pack(sender)
        assert again == bytes(m.get_msgbuf()) and m.get_payload() == again[10:-2]


def test_pure_python_crc_is_fastcrc():
    from offboard.mavcodec import _crc_py
    rng = random.Random(3)
    for n in (0, 1, 7, 44, 245):
        data = bytes(rng.getrandbits(8) for _ in range(n))
        assert _crc_py(data) == crc16(data) and _crc_py(b"\x05", _crc_py(data)) == crc16(b"\x05", crc16(data))


def test_self_check_passes_here_and_catches_a_wrong_table(monkeypatch):
    """The start-up check agrees with pymavlink on this install; a codec whose tables disagree (a crc_extra off
    by one, as a changed pymavlink could make) is refused and the link falls back to pymavlink alone."""
    from offboard import mavcodec
    assert mavcodec.self_check(mavcodec.Codec()) is None
    bad = mavcodec.Codec()
    spec = bad._specs[mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED]
    spec.extra = bytes(((spec.extra[0] + 1) & 0xFF,))
    assert "LOCAL_POSITION_NED" in mavcodec.self_check(bad)
    monkeypatch.setattr(mavcodec, "_DEFAULT", {})
    monkeypatch.setattr(mavcodec, "Codec", lambda dialect: bad)
    said = []
    assert mavcodec.codec_for(mav, warn=said.append) is None
    assert len(said) == 1 and "using pymavlink alone" in said[0]
    assert mavcodec.wire_values_for(mav) is mavcodec.generic_wire_values


def test_generic_wire_values_equal_the_generated_ones():
    from offboard import mavcodec
    codec = mavcodec.Codec()
    for msg_id in sorted(codec.ids):
        cls = mav.mavlink_map[msg_id]
        msg = cls(*mavcodec._sample_fields(cls, 0))
        assert mavcodec.generic_wire_values(msg) == codec.wire_values(msg), cls.msgname
