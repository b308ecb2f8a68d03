"""MAVLink 2 message signing for both ends (the offboard program and the mock autopilot), on top of pymavlink.

pymavlink 2.4.50 does the cryptography (`MAVLink_message.sign_packet`, `MAVLink.check_signature`: SHA-256 of
key + packet, 6-byte signature, 48-bit timestamp in 10 us units since 2015-01-01 00:00 UTC). Its rules, which
this module keeps:
- a signed packet is accepted once per (link_id, sysid, compid) stream and timestamp: a timestamp not newer than
  the last one seen on that stream is a replay; the first packet of a new stream may be at most one minute older
  than our own timestamp (`MAVLink.signing.timestamp`, which must therefore start at the real clock);
- an unsigned packet, or a signed one whose check failed, is accepted only if `allow_unsigned_callback(mav,
  msg_id)` says so (else `decode` raises "Invalid signature"; with `robust_parsing` it comes back as BAD_DATA).
Unknown message ids are returned as MAVLink_unknown before any signature check (no handler acts on them).

What this module adds (`Signing.configure(mav)`, a minimal wrap of the instance's `check_signature`):
- the rejection reason: "unsigned", "bad signature" or "replay" (old timestamp), counted in `SigningStats` and
  kept as `Signing.last_rejection` for the caller (who knows the sender address) to log;
- a fix: pymavlink records a stream's timestamp BEFORE verifying the signature, so one forged packet with a
  far-future timestamp would make every later genuine packet of that stream a "replay"; the wrap restores the
  stream's previous timestamp when the signature is bad;
- the initial outgoing timestamp max(clock, persisted + 1) from a state file next to the key (`KEY.timestamp`),
  written by `save()`, so a restart is never a replay even if the clock went backwards; the file also keeps the
  last timestamp seen per incoming stream, so after a restart a packet captured before it is still a replay
  (pymavlink alone would accept captures up to one minute old from a stream it has not seen yet).

State file: first line our timestamp; then one line "LINK_ID SYSID COMPID TIMESTAMP" per incoming stream.

Key file: 32 bytes as 64 hex characters (trailing whitespace allowed), not accessible by group or others.

    signing = Signing.from_file("key.hex")              # SigningKeyError(ValueError): one line naming the file
    signing.configure(mav)                              # sign outgoing, check incoming on this MAVLink object
    ...
    signing.save(mav)                                   # persist the timestamp (at exit, and now and then)
"""
from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Optional, Union

from pymavlink.dialects.v20 import common as _common

EPOCH_2015_UNIX_S = 1420070400              # 2015-01-01 00:00:00 UTC
TIMESTAMP_UNITS_PER_S = 100_000             # 10 us units
NEW_STREAM_WINDOW = 6000 * 1000             # pymavlink: a new stream may be 60 s behind our timestamp
DEFAULT_ALLOW_UNSIGNED = ("HEARTBEAT", "RADIO_STATUS")   # as ArduPilot accepts unsigned
KEY_BYTES = 32

UNSIGNED, BAD_SIGNATURE, REPLAY = "unsigned", "bad signature", "replay"
REJECTION_REASONS = (UNSIGNED, BAD_SIGNATURE, REPLAY)

_HEX = re.compile(r"[0-9a-fA-F]*")


class SigningKeyError(ValueError):
    """A signing key (or its state file) that cannot be used; the message is one line naming the file."""


# --- key and state files (the only I/O) ---------------------------------------------------------------------------

def parse_key(text: str, source: str = "signing key") -> bytes:
    """64 hex characters (surrounding whitespace allowed) -> 32-byte key."""
    s = text.strip()
    if len(s) != 2 * KEY_BYTES or not _HEX.fullmatch(s):
        what = "not hex" if not _HEX.fullmatch(s) else f"{len(s)} characters"
        raise SigningKeyError(f"{source}: a signing key must be {2 * KEY_BYTES} hex characters "
                              f"({KEY_BYTES} bytes), got {what}")
    return bytes.fromhex(s)


def load_key(path: Union[str, Path]) -> bytes:
    """Read a key file; refuse one that group/others may access (mode & 0o077) or that is malformed."""
    p = Path(path)
    try:
        st = p.stat()
        if not p.is_file():
            raise SigningKeyError(f"{p}: signing key is not a regular file")
        if st.st_mode & 0o077:
            raise SigningKeyError(f"{p}: signing key is accessible by group/others (mode "
                                  f"{st.st_mode & 0o777:04o}); run: chmod 600 {p}")
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc.strerror or exc}") from None
    if len(raw) > 1024:
        raise SigningKeyError(f"{p}: a signing key must be {2 * KEY_BYTES} hex characters ({KEY_BYTES} bytes), "
                              f"got a {len(raw)}-byte file")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{p}: a signing key must be {2 * KEY_BYTES} hex characters ({KEY_BYTES} bytes), "
                              f"got binary data") from None
    return parse_key(text, str(p))


def state_path_for(key_path: Union[str, Path]) -> Path:
    """Where the signing timestamp of this key is persisted: next to it, KEY.timestamp."""
    p = Path(key_path)
    return p.with_name(p.name + ".timestamp")


def read_state(path: Union[str, Path]) -> Optional[int]:
    """Persisted timestamp (10 us units since 2015), None if there is none or it is unreadable."""
    try:
        v = int(Path(path).read_text().strip())
    except (OSError, ValueError):
        return None
    return v if 0 <= v < 1 << 48 else None


def read_streams(path: Union[str, Path]) -> dict:
    """Persisted incoming streams {(link_id, sysid, compid): timestamp}; malformed lines are skipped."""
    out = {}
    try:
        lines = Path(path).read_text().splitlines()[1:]
    except OSError:
        return out
    for line in lines:
        try:
            link, sysid, compid, ts = (int(v) for v in line.split())
        except ValueError:
            continue
        if 0 <= link < 256 and 0 <= sysid < 256 and 0 <= compid < 256 and 0 <= ts < 1 << 48:
            out[(link, sysid, compid)] = ts
    return out


def write_state(path: Union[str, Path], timestamp: int, streams: Optional[dict] = None) -> None:
    """Atomically write the timestamp and the incoming streams' last timestamps (mode 0600)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    lines = [f"{int(timestamp)}"] + [f"{k[0]} {k[1]} {k[2]} {int(v)}" for k, v in sorted((streams or {}).items())]
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, ("\n".join(lines) + "\n").encode())
    finally:
        os.close(fd)
    os.replace(tmp, p)


# --- pure helpers -------------------------------------------------------------------------------------------------

def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time in seconds."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def initial_timestamp(unix_s: float, persisted: Optional[int]) -> int:
    """max(clock, persisted + 1): never reuse a timestamp, even after the clock went backwards."""
    ts = timestamp_from_unix(unix_s)
    return ts if persisted is None else max(ts, persisted + 1)


def message_ids(names: Iterable[Union[str, int]], dialect=_common) -> frozenset:
    """Message names (or ids) -> ids; ValueError naming the first unknown name."""
    by_name = {cls.msgname: mid for mid, cls in dialect.mavlink_map.items()}
    out = set()
    for n in names:
        if isinstance(n, int):
            out.add(n)
            continue
        key = n.strip().upper()
        if not key:
            continue
        if key not in by_name:
            raise ValueError(f"allow-unsigned: {n!r} is not a MAVLink message name")
        out.add(by_name[key])
    return frozenset(out)


def parse_allow_list(text: str) -> tuple:
    """'HEARTBEAT,RADIO_STATUS' -> ('HEARTBEAT', 'RADIO_STATUS'); '' or 'none' -> () (validated names)."""
    if text.strip().lower() in ("", "none"):
        return ()
    names = tuple(s.strip().upper() for s in text.split(",") if s.strip())
    message_ids(names)
    return names


@dataclass
class SigningStats:
    """Counters of one Signing object (all MAVLink objects it configured)."""
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0
    accepted_unsigned: int = 0           # allow-listed types that came unsigned (or with a failing signature)
    by_message: dict = field(default_factory=dict)   # (reason, msg id) -> count

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay

    def summary(self) -> str:
        return (f"signing: rejected {self.rejected} (unsigned {self.rejected_unsigned}, bad signature "
                f"{self.rejected_bad_signature}, replay {self.rejected_replay}), accepted unsigned "
                f"{self.accepted_unsigned}")


@dataclass(frozen=True)
class Rejection:
    reason: str          # UNSIGNED | BAD_SIGNATURE | REPLAY
    msg_id: int
    msg_name: str


class Signing:
    """A key, a link id, an allow-list and counters; configures pymavlink MAVLink objects (see module doc)."""

    def __init__(self, key: bytes, link_id: int = 0,
                 allow_unsigned: Iterable[Union[str, int]] = DEFAULT_ALLOW_UNSIGNED,
                 state_path: Union[str, Path, None] = None,
                 clock: Callable[[], float] = time.time) -> None:
        if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
            raise SigningKeyError(f"signing key: must be {KEY_BYTES} bytes")
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"signing link id: {link_id!r} must be in 0..255")
        self.key = bytes(key)
        self.link_id = int(link_id)
        self.allow_unsigned = message_ids(allow_unsigned)
        self.state_path = Path(state_path) if state_path is not None else None
        self.clock = clock
        self.stats = SigningStats()
        self.last_rejection: Optional[Rejection] = None
        self._pending_reason: Optional[str] = None
        self._mavs: list = []

    @classmethod
    def from_file(cls, key_path: Union[str, Path], link_id: int = 0,
                  allow_unsigned: Optional[Iterable[Union[str, int]]] = None, persist: bool = True,
                  clock: Callable[[], float] = time.time) -> "Signing":
        """Load the key file; persist the timestamp in KEY.timestamp unless persist=False."""
        key = load_key(key_path)
        return cls(key, link_id, DEFAULT_ALLOW_UNSIGNED if allow_unsigned is None else allow_unsigned,
                   state_path_for(key_path) if persist else None, clock)

    def initial_timestamp(self) -> int:
        persisted = read_state(self.state_path) if self.state_path is not None else None
        return initial_timestamp(self.clock(), persisted)

    def configure(self, mav, sign_outgoing: bool = True) -> None:
        """Set up signing on a pymavlink MAVLink object: key, link id, timestamp, allow-list callback, and the
        reason-recording wrap of check_signature. Call once per object."""
        s = mav.signing
        s.secret_key = self.key
        s.link_id = self.link_id
        s.sign_outgoing = sign_outgoing
        s.timestamp = max(s.timestamp, self.initial_timestamp())
        s.allow_unsigned_callback = self._allow_unsigned
        if self.state_path is not None:
            for k, v in read_streams(self.state_path).items():
                if v > s.stream_timestamps.get(k, -1):
                    s.stream_timestamps[k] = v
        orig = mav.check_signature                       # bound method of this instance

        def check_signature(msgbuf, src_system, src_component, _orig=orig, _mav=mav):
            streams = _mav.signing.stream_timestamps
            key = (msgbuf[-13], src_system, src_component)
            prev = streams.get(key)
            ok = _orig(msgbuf, src_system, src_component)
            if not ok:
                if streams.get(key) != prev:             # got past the timestamp test: the HMAC failed
                    self._pending_reason = BAD_SIGNATURE
                    if prev is None:
                        streams.pop(key, None)
                    else:
                        streams[key] = prev
                else:                                     # old timestamp on this stream / stale new stream
                    self._pending_reason = REPLAY
            return ok

        mav.check_signature = check_signature
        self._mavs.append(mav)

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        reason = self._pending_reason or UNSIGNED
        self._pending_reason = None
        if msg_id in self.allow_unsigned:
            self.stats.accepted_unsigned += 1
            return True
        st = self.stats
        if reason == UNSIGNED:
            st.rejected_unsigned += 1
        elif reason == BAD_SIGNATURE:
            st.rejected_bad_signature += 1
        else:
            st.rejected_replay += 1
        k = (reason, msg_id)
        st.by_message[k] = st.by_message.get(k, 0) + 1
        cls = _common.mavlink_map.get(msg_id)
        self.last_rejection = Rejection(reason, msg_id, cls.msgname if cls is not None else f"MSG_{msg_id}")
        return False

    def take_rejection(self) -> Optional[Rejection]:
        """The rejection behind the last 'Invalid signature' BAD_DATA (then cleared)."""
        r, self.last_rejection = self.last_rejection, None
        return r

    def timestamp(self) -> int:
        """The highest signing timestamp of the configured objects (next one to be used)."""
        return max((m.signing.timestamp for m in self._mavs), default=self.initial_timestamp())

    def save(self) -> None:
        """Persist the current timestamp to the state file (if any). OSError propagates."""
        if self.state_path is not None:
            streams: dict = {}
            for m in self._mavs:
                for k, v in m.signing.stream_timestamps.items():
                    if v > streams.get(k, -1):
                        streams[k] = v
            if len(streams) > 1024:              # keep the newest streams only
                streams = dict(sorted(streams.items(), key=lambda kv: kv[1])[-1024:])
            write_state(self.state_path, self.timestamp(), streams)


def is_signing_rejection(msg) -> bool:
    """True for the BAD_DATA pymavlink (robust_parsing) returns for a packet the signing rules refused."""
    return msg.get_msgId() == _common.MAVLINK_MSG_ID_BAD_DATA and getattr(msg, "reason", "") == "Invalid signature"


__all__ = ["Signing", "SigningStats", "SigningKeyError", "Rejection", "load_key", "parse_key", "state_path_for",
           "read_state", "read_streams", "write_state", "timestamp_from_unix", "initial_timestamp", "message_ids",
           "parse_allow_list", "is_signing_rejection", "DEFAULT_ALLOW_UNSIGNED", "UNSIGNED", "BAD_SIGNATURE",
           "REPLAY", "EPOCH_2015_UNIX_S"]
