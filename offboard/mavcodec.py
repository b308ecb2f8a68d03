"""A lean MAVLink 2 codec for the few messages that flow every lockstep tick, shared by the offboard link and the
mock autopilot. Everything it does not handle goes to pymavlink unchanged. It is built on pymavlink's generated
tables, so `codec_for` checks it against pymavlink once per process (`self_check`: every hot id packed and parsed
both ways) and hands out None, i.e. pymavlink alone, on any difference; pyproject pins pymavlink to the range
this is tested with.

Why: pymavlink's generic path (header object, bytearray concatenations, the `parse_char` state machine, field
re-ordering loops) is most of the link's time in a lockstep run; docs/performance.md has the figures.

What it handles: UNSIGNED MAVLink 2 frames (incompat_flags 0) of the message ids in `HOT_IDS` (or the ids a
`Codec` is made with). Each id's struct format, field order (`orders`, `lengths`), crc_extra and message class
are TAKEN FROM the pymavlink dialect's generated classes (`mavlink_map`); the small per-id pack / unpack functions
are generated from those tables when the codec is made. A char field is what pymavlink's generated classes make
of it: the raw bytes (NUL-trimmed on decode) in `_NAME_raw`, which is what is packed, and `NAME` the ASCII text
up to the first NUL. The CRC is fastcrc's CRC-16/MCRF4XX (what pymavlink itself uses when fastcrc is installed; a
pure-Python fallback otherwise).

- `Codec.pack(msg, mav)`: the exact bytes `msg.pack(mav)` gives (header with mav.seq / srcSystem / srcComponent,
  MAVLink 2 trailing-zero truncation, CRC), or None when the message is not lean-packable (other id, signing on):
  the caller then uses pymavlink. Like pymavlink it leaves incrementing `mav.seq` to the caller; unlike it, it does
  not store the packed header / buffer back into `msg` (nobody reads them on the sending side). A field value out
  of its type's range raises struct.error, as pymavlink's pack does. `pack_fields(msg_id, fields, ...)` packs
  straight from the constructor's arguments, without making the message (the mock's per-tick streams).
- `Codec.parse(data, parser, values_ids, skip_ids)`: the list of messages `parser.parse_buffer(data)` would give
  for one datagram, or None. A message whose id is in `values_ids` comes as a VALUES tuple instead of a message
  object: `(msg_id, src_system, src_component, values)`, values being the flat wire-order tuple the struct
  unpacks (arrays expanded, trailing-zero-truncated fields as 0, char fields as NUL-padded bytes; `wire_index`
  gives a field's position). That is the state sample's and the setpoint's path: no header object, no message
  object. `Codec.wire_values(msg)` gives the same values of a message object (pymavlink's path: signed links,
  MAVLink 1). A frame of `skip_ids` (messages of the dialect the receiver does not read) is only checked (CRC),
  not decoded: it comes as `(msg_id, src_system, src_component, None)`, for counting.
  The lean path takes a datagram only if ALL of it is a run of complete, unsigned MAVLink 2 frames; a frame
  of a hot id must have a good CRC (it is decoded here, into the dialect's own message class with every attribute
  pymavlink's `decode` sets), any other frame is decoded by `parser.decode` (pymavlink, unknown ids included). On
  anything else (a MAVLink 1 or signed frame, garbage, truncation, a bad CRC, a decode error) it returns None and
  the caller parses the whole datagram with pymavlink, so what is delivered and how the datagram is counted
  (ok / bad / unknown / rejected) is exactly what pymavlink alone gives. It never touches the parser's buffer or
  signing state; a receiver that checks signatures must not use it (an unsigned frame must be refused there).
"""
from __future__ import annotations

import struct
from typing import Optional, Sequence

from pymavlink.dialects.v20 import common as _common

try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:                                   # pragma: no cover - fastcrc is a pymavlink extra
    _mcrf4xx = None

_CRC = struct.Struct("<H")
MARKER_V2 = 0xFD
HEADER_LEN_V2 = 10
CRC_LEN = 2

HOT_IDS: tuple[int, ...] = (
    _common.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,        # the state sample (mock -> offboard)
    _common.MAVLINK_MSG_ID_ODOMETRY,
    _common.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    _common.MAVLINK_MSG_ID_ATTITUDE,                   # 100 Hz onboard stream
    _common.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,        # 50 Hz onboard stream
    _common.MAVLINK_MSG_ID_ALTITUDE,                   # 10 Hz
    _common.MAVLINK_MSG_ID_DEBUG_VECT,                 # 10 Hz, twice (the mock's true disturbance)
    _common.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,         # 5 Hz
    _common.MAVLINK_MSG_ID_SYS_STATUS,                 # 5 Hz
    _common.MAVLINK_MSG_ID_HEARTBEAT,
    _common.MAVLINK_MSG_ID_TIMESYNC,                   # latency probes, both ways
    _common.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,        # the lockstep answers (offboard -> mock)
    _common.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    _common.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
)


def _crc_slow(data, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX in Python (only without fastcrc)."""
    for b in bytes(data):
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
    return crc


def _crc_py(data, crc: Optional[int] = None) -> int:
    return _crc_slow(data, 0xFFFF if crc is None else crc)


# crc16(data, crc=None) -> CRC-16/MCRF4XX (X.25) of a bytes-like object, continuing from crc (None: from 0xFFFF)
crc16 = _mcrf4xx if _mcrf4xx is not None else _crc_py


class _Spec:
    """One message id: pymavlink's class and its tables, plus the generated pack / decode functions."""

    __slots__ = ("cls", "lean_cls", "msg_id", "extra", "unpacker", "size", "zeros", "id_bytes", "wire_values",
                 "wire_from_fields", "build", "fields_are_wire")

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msg_id = cls.id
        self.extra = bytes((cls.crc_extra,))
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)
        self.id_bytes = bytes((cls.id & 0xFF, (cls.id >> 8) & 0xFF, cls.id >> 16))
        self.lean_cls = _lean_class(cls)
        self.wire_values, self.wire_from_fields, self.build = _generate(cls, self.lean_cls)
        # no arrays, declaration order = wire order (MAVLink sorts by type size): the fields are the wire values
        self.fields_are_wire = list(cls.ordered_fieldnames) == list(cls.fieldnames) and all(
            n == 1 for n in cls.lengths)


class _Payload:
    """`_payload` of a decoded message, read from its frame when asked: what pymavlink's decode stores (it slices
    from 6 for MAVLink 2 too). A non-data descriptor, so pymavlink's `_pack` can still assign one (re-sending a
    received message)."""

    def __get__(self, obj, cls=None):
        return self if obj is None else obj._msgbuf[6:-2]


def _lean_class(cls):
    """A subclass of pymavlink's message class whose per-message constants (the ones `MAVLink_message.__init__`
    and `decode` set on every instance) are class attributes, so a decoded message only carries its header, frame,
    CRC and fields. Same name, same methods, isinstance of the pymavlink class."""
    return type(cls.__name__, (cls,), {
        "__module__": cls.__module__, "__doc__": cls.__doc__, "_fieldnames": cls.fieldnames, "_type": cls.msgname,
        "_signed": False, "_link_id": None, "_instances": None, "_instance_field": cls.instance_field,
        "_instance_offset": cls.instance_offset, "_payload": _Payload()})


def _generate(cls, lean_cls):
    """From pymavlink's tables: wire_values(msg) -> the flat tuple its struct packs (wire order, arrays expanded,
    as the class's own pack does), wire_from_fields(v) -> the same from the field values in declaration order (the
    constructor's arguments), and build(t, header, frame, crc) -> the message `MAVLink.decode` would make from the
    unpacked tuple t (fields in declaration order, arrays as lists), as a `lean_cls` instance."""
    wire = cls.ordered_fieldnames
    lengths = cls.lengths
    position = {name: i for i, name in enumerate(cls.fieldnames)}
    chars = {name for name, ftype in zip(cls.fieldnames, cls.fieldtypes) if ftype == "char"}
    flat, flat_v = [], []
    for name, n in zip(wire, lengths):
        if name in chars:                        # one struct item ("Ns"): the raw bytes
            flat.append(f"m._{name}_raw")
        else:
            flat += [f"m.{name}"] if n == 1 else [f"m.{name}[{k}]" for k in range(n)]
        j = position[name]
        flat_v += [f"v[{j}]"] if n == 1 or name in chars else [f"v[{j}][{k}]" for k in range(n)]
    starts = [sum(lengths[:k]) for k in range(len(lengths))]
    items, raws = [], []
    for i, name in enumerate(cls.fieldnames):
        order = cls.orders[i]
        n, tip = lengths[order], starts[order]
        if name in chars:                        # as pymavlink: decode trims NULs, the class decodes the text
            raws.append(f"    r{i} = t[{tip}].rstrip(b'\\x00')\n")
            items.append(f"'_{name}_raw': r{i}, {name!r}: r{i}.split(b'\\x00', 1)[0].decode('ascii', "
                         f"errors='replace')")
            continue
        value = f"t[{tip}]" if n == 1 else "[" + ", ".join(f"t[{tip + k}]" for k in range(n)) + "]"
        items.append(f"{name!r}: {value}")
    src = (f"def wire_values(m):\n    return ({', '.join(flat)},)\n"
           f"def wire_from_fields(v):\n    return ({', '.join(flat_v)},)\n"
           f"def build(t, header, frame, crc):\n"
           f"{''.join(raws)}"
           f"    m = _new(_cls)\n"
           f"    m.__dict__ = {{'_header': header, '_msgbuf': frame, '_crc': crc, {', '.join(items)}}}\n"
           f"    return m\n")
    env = {"_new": object.__new__, "_cls": lean_cls}
    exec(compile(src, f"<codec {cls.msgname}>", "exec"), env)
    return env["wire_values"], env["wire_from_fields"], env["build"]


def wire_index(msg_id: int, name: str, dialect=_common) -> int:
    """Position of field `name` (an array: its first element) in the flat wire-order values of message msg_id
    (`Codec.parse`'s values tuples, `Codec.wire_values`); KeyError if the message has no such field."""
    cls = dialect.mavlink_map[msg_id]
    k = 0
    for field, n in zip(cls.ordered_fieldnames, cls.lengths):     # struct items: a char field is one
        if field == name:
            return k
        k += n
    raise KeyError(f"{cls.msgname} has no field {name!r}")


def lean_ids(dialect=_common) -> tuple[int, ...]:
    """Every message id of the dialect (the codec can handle them all): for tests."""
    return tuple(sorted(dialect.mavlink_map))


class Codec:
    """Lean pack / parse of unsigned MAVLink 2 frames of `ids` (default HOT_IDS) of one pymavlink dialect."""

    def __init__(self, dialect=_common, ids: Sequence[int] = HOT_IDS) -> None:
        self.dialect = dialect
        self._header_cls = dialect.MAVLink_header
        self._specs: dict[int, _Spec] = {}
        for i in ids:
            self._specs[i] = _Spec(dialect.mavlink_map[i])
        self.ids = frozenset(self._specs)
        self._extras = {i: bytes((c.crc_extra,)) for i, c in dialect.mavlink_map.items()}   # for skipped frames

    # --- packing ----------------------------------------------------------------------------------------------

    def pack(self, msg, mav) -> Optional[bytes]:
        """`msg.pack(mav)`'s bytes for a hot message while `mav` does not sign; else None (use pymavlink)."""
        spec = self._specs.get(msg._header.msgId)
        if spec is None or mav.signing.sign_outgoing:
            return None
        return self.frame(spec, spec.wire_values(msg), mav.seq, mav.srcSystem, mav.srcComponent)

    def pack_values(self, msg_id: int, wire_values: tuple, seq: int, src_system: int,
                    src_component: int) -> bytes:
        """An unsigned frame straight from the flat wire-order values (no message object); KeyError if msg_id is
        not one of this codec's ids."""
        return self.frame(self._specs[msg_id], wire_values, seq, src_system, src_component)

    def pack_fields(self, msg_id: int, fields: Sequence, seq: int, src_system: int, src_component: int) -> bytes:
        """The frame of the message `cls(*fields)` would be (fields in declaration order, arrays as sequences),
        without making it; KeyError if msg_id is not one of this codec's ids."""
        spec = self._specs[msg_id]
        return self.frame(spec, fields if spec.fields_are_wire else spec.wire_from_fields(fields), seq, src_system,
                          src_component)

    @staticmethod
    def frame(spec: _Spec, values: tuple, seq: int, src_system: int, src_component: int) -> bytes:
        payload = spec.unpacker.pack(*values)
        p = payload.rstrip(b"\x00") or payload[:1]          # MAVLink 2 truncation, at least one byte (pymavlink)
        body = bytes((len(p), 0, 0, seq, src_system, src_component)) + spec.id_bytes + p
        return b"".join((b"\xfd", body, _CRC.pack(crc16(spec.extra, crc16(body)))))

    def wire_values(self, msg) -> tuple:
        """The flat wire-order values of a message object of one of this codec's ids (what `parse` gives for a
        `values_ids` frame, char fields NUL-trimmed); KeyError for another id."""
        return self._specs[msg._header.msgId].wire_values(msg)

    # --- parsing ----------------------------------------------------------------------------------------------

    def parse(self, data: bytes, parser, values_ids: frozenset = frozenset(),
              skip_ids: frozenset = frozenset()) -> Optional[list]:
        """The messages of one datagram as `parser.parse_buffer(data)` gives them, if the whole datagram is clean
        unsigned MAVLink 2; None otherwise (parse it with pymavlink then). `parser` decodes the non-hot frames.
        Frames of `values_ids` (a subset of this codec's ids) come as (msg_id, src_system, src_component, values)
        tuples, frames of `skip_ids` (dialect ids the receiver does not read) are only checked (CRC) and come as
        (msg_id, src_system, src_component, None): not decoded."""
        n = len(data)
        if n < HEADER_LEN_V2 + CRC_LEN:
            return None
        specs = self._specs
        extras = self._extras
        header_cls = self._header_cls
        out = []
        i = 0
        while i < n:
            if data[i] != MARKER_V2 or n - i < HEADER_LEN_V2 + CRC_LEN or data[i + 2]:
                return None                              # MAVLink 1, garbage, a short tail, signed / unknown flags
            plen = data[i + 1]
            end = i + HEADER_LEN_V2 + plen + CRC_LEN
            if end > n:
                return None                              # truncated
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            crc = data[end - 2] | (data[end - 1] << 8)
            if msg_id in skip_ids:                       # not read by the receiver: checked and counted only
                if crc16(extras[msg_id], crc16(data[i + 1:end - 2])) != crc:
                    return None                          # bad CRC: pymavlink says BAD_DATA
                out.append((msg_id, data[i + 5], data[i + 6], None))
                i = end
                continue
            spec = specs.get(msg_id)
            if spec is None:
                try:
                    m = parser.decode(bytearray(data[i:end]))
                except Exception:
                    return None
                out.append(m)
                i = end
                continue
            if crc16(spec.extra, crc16(data[i + 1:end - 2])) != crc:
                return None                              # bad CRC: pymavlink says BAD_DATA
            start = i + HEADER_LEN_V2
            size = spec.size
            if plen >= size:
                t = spec.unpacker.unpack_from(data, start)
            else:                                        # trailing zeros were truncated by the sender
                t = spec.unpacker.unpack(data[start:start + plen] + spec.zeros[plen:])
            if msg_id in values_ids:
                out.append((msg_id, data[i + 5], data[i + 6], t))
            else:
                header = header_cls(msg_id, 0, data[i + 3], plen, data[i + 4], data[i + 5], data[i + 6])
                out.append(spec.build(t, header, data[i:end], crc))
            i = end
        return out


def _sample_fields(cls, k: int) -> list:
    """Field values (declaration order) of a test message of pymavlink class `cls`: k = 0 every field non-zero,
    k = 1 every field but the first zero (MAVLink 2 truncation)."""
    out = []
    for i, ftype in enumerate(cls.fieldtypes):
        n = cls.lengths[cls.orders[i]]
        if ftype == "char":
            out.append(b"ok" if k == 0 or i == 0 else b"")
            continue
        if k == 1 and i > 0:
            v: float = 0
        elif ftype in ("float", "double"):
            v = 1.25 + 0.5 * i
        else:
            v = 1 + i % 100                                  # fits every integer type
        out.append(v if n == 1 else [v + j for j in range(n)] if v else [v] * n)
    return out


def self_check(codec: Codec) -> Optional[str]:
    """Pack and parse a test message of each of the codec's ids both ways, lean and pymavlink; None if every
    byte and field agrees, else what differs (one line)."""
    dialect = codec.dialect
    for msg_id in sorted(codec.ids):
        cls = dialect.mavlink_map[msg_id]
        for k in (0, 1):
            try:
                mav = dialect.MAVLink(None, 1, 1)
                msg = cls(*_sample_fields(cls, k))
                lean = codec.pack(msg, mav)
                ref = msg.pack(mav)
                if lean != ref:
                    return f"{cls.msgname}: packed bytes differ"
                parser = dialect.MAVLink(None, 255, 0)
                theirs = parser.parse_buffer(ref) or []
                mine = codec.parse(ref, dialect.MAVLink(None, 255, 0))
                if mine is None or len(mine) != 1 or len(theirs) != 1 or mine[0].to_dict() != theirs[0].to_dict():
                    return f"{cls.msgname}: parsed fields differ"
                values = codec.parse(ref, parser, frozenset((msg_id,)))
                if values is None or _trimmed(values[0][3]) != _trimmed(codec.wire_values(theirs[0])) \
                        or _trimmed(generic_wire_values(theirs[0])) != _trimmed(values[0][3]):
                    return f"{cls.msgname}: wire values differ"
            except Exception as exc:                    # any failure of the lean path counts as a mismatch
                return f"{cls.msgname}: {type(exc).__name__}: {exc}"
    return None


def _trimmed(values: tuple) -> tuple:
    """Wire values with char fields NUL-trimmed (a parsed frame's are NUL-padded)."""
    return tuple(v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in values)


_DEFAULT: dict[object, Optional[Codec]] = {}


def codec_for(dialect=_common, warn=None) -> Optional[Codec]:
    """The shared default codec (HOT_IDS) of a dialect, checked against pymavlink once per process
    (`self_check`); None if it disagrees in any byte or field (the callers then use pymavlink alone, and
    `warn(text)`, default stderr, is told once)."""
    if dialect in _DEFAULT:
        return _DEFAULT[dialect]
    c: Optional[Codec] = Codec(dialect)
    why = self_check(c)
    if why is not None:
        import sys
        import pymavlink
        (warn or (lambda text: print(text, file=sys.stderr)))(
            f"offboard: the lean MAVLink codec disagrees with pymavlink {getattr(pymavlink, '__version__', '?')} "
            f"({why}); using pymavlink alone (slower)")
        c = None
    _DEFAULT[dialect] = c
    return c


def generic_wire_values(msg) -> tuple:
    """The flat wire-order values of any message object (pymavlink's tables, no generated code): what
    `Codec.wire_values` gives, for when the lean codec is off."""
    cls = type(msg)
    out: list = []
    for name, n in zip(cls.ordered_fieldnames, cls.lengths):
        chars = cls.fieldtypes[cls.fieldnames.index(name)] == "char"
        if chars:
            out.append(getattr(msg, f"_{name}_raw"))
        elif n == 1:
            out.append(getattr(msg, name))
        else:
            out.extend(getattr(msg, name))
    return tuple(out)


def wire_values_for(dialect=_common):
    """wire_values(msg) of the dialect: the checked lean codec's, else `generic_wire_values`."""
    c = codec_for(dialect)
    return c.wire_values if c is not None else generic_wire_values


__all__ = ["Codec", "HOT_IDS", "codec_for", "crc16", "generic_wire_values", "lean_ids", "self_check",
           "wire_index", "wire_values_for"]
