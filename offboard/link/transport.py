"""MAVLink 2 over asyncio: UDP (DatagramProtocol) or serial, pymavlink `parse_buffer` and `pack`.

Connection URLs as MAVSDK writes them:
- `udpin://HOST:PORT`  bind HOST:PORT and reply to whoever sends to it (PX4 SITL's offboard port is 14540);
- `udpout://HOST:PORT` bind an ephemeral local port and send to HOST:PORT;
- `serial:///dev/ttyACM0:921600` a serial device at a baud rate (needs pyserial).
`udp://` (MAVSDK's older spelling) means udpin.

Every received datagram is parsed on its own (a truncated packet cannot poison the next one); a packet that fails
to parse (bad CRC, truncation, unknown id) is dropped and counted in `LinkStats.rx_bad`. Messages from systems
other than the locked peer are counted in `rx_foreign` and not delivered. Nothing here raises on bad input.
"""
from __future__ import annotations

import asyncio
import time
from dataclasses import asdict, dataclass
from typing import Callable, Optional

from pymavlink.dialects.v20 import common as mavlink

MessageHandler = Callable[[object, int], None]   # (message, receive time in perf_counter_ns)


class LinkError(RuntimeError):
    """A connection URL or device that cannot be used; the message is one line."""


@dataclass
class LinkStats:
    """Counters of one link (all since it was opened)."""
    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0
    rx_bad: int = 0          # packets dropped: bad CRC, truncated, unknown message id, garbage
    rx_foreign: int = 0      # well-formed messages from a system other than the peer, ignored
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0       # sends that failed (no peer yet, socket error)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL."""
    kind: str                # 'udpin' | 'udpout' | 'serial'
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.kind}://{self.host}:{self.port}"


def parse_url(url: str) -> Endpoint:
    """'udpin://0.0.0.0:14540' | 'udpout://127.0.0.1:14580' | 'serial:///dev/ttyACM0:921600' -> Endpoint."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise LinkError(f"connection URL {url!r}: expected udpin://HOST:PORT, udpout://HOST:PORT or "
                        f"serial:///dev/DEVICE:BAUD")
    scheme = scheme.lower()
    if scheme == "udp":
        scheme = "udpin"
    if scheme in ("udpin", "udpout"):
        host, _, port_text = rest.rpartition(":")
        host = host or ("0.0.0.0" if scheme == "udpin" else "")
        if not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise LinkError(f"connection URL {url!r}: expected {scheme}://HOST:PORT with a port in 1..65535")
        return Endpoint(scheme, host=host, port=int(port_text))
    if scheme == "serial":
        device, _, baud_text = rest.rpartition(":")
        if not device or not baud_text.isdigit():
            raise LinkError(f"connection URL {url!r}: expected serial:///dev/DEVICE:BAUD, e.g. "
                            f"serial:///dev/ttyACM0:921600")
        return Endpoint("serial", device=device, baud=int(baud_text))
    raise LinkError(f"connection URL {url!r}: unknown scheme {scheme!r} (use udpin, udpout or serial)")


class _Sink:
    """pymavlink wants a 'file' for MAVLink.send(); we only use pack(), so writes are refused loudly."""

    def write(self, data: bytes) -> None:  # pragma: no cover - a programming error
        raise RuntimeError("use MavlinkLink.send()")


class MavlinkLink:
    """One MAVLink connection: packs and sends messages, parses and delivers received ones.

    `on_message(msg, t_rx_ns)` is called for each good message from the peer (inside the event loop, at once
    when the datagram arrives). `peer_system` locks the link to one system id once known (`lock_peer`)."""

    def __init__(self, endpoint: Endpoint, on_message: MessageHandler, source_system: int = 245,
                 source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        self.endpoint = endpoint
        self.on_message = on_message
        self.stats = LinkStats()
        self.peer_system: Optional[int] = None
        self.peer_component: Optional[int] = None
        self._tx = mavlink.MAVLink(_Sink(), srcSystem=source_system, srcComponent=source_component)
        self._rx = self._new_parser()
        self._transport: Optional[asyncio.BaseTransport] = None
        self._remote: Optional[tuple[str, int]] = None
        self._serial = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None

    @staticmethod
    def _new_parser() -> mavlink.MAVLink:
        p = mavlink.MAVLink(_Sink())
        p.robust_parsing = True
        return p

    # --- lifecycle --------------------------------------------------------------------------------------------

    async def open(self) -> None:
        """Bind/connect; raises LinkError with one line if the port or device cannot be used."""
        self._loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.kind == "udpin":
                self._transport, _ = await self._loop.create_datagram_endpoint(
                    lambda: _Protocol(self), local_addr=(ep.host, ep.port))
            elif ep.kind == "udpout":
                self._remote = (ep.host, ep.port)
                self._transport, _ = await self._loop.create_datagram_endpoint(
                    lambda: _Protocol(self), local_addr=("0.0.0.0", 0))
            else:
                self._open_serial()
        except OSError as exc:
            raise LinkError(f"cannot open {ep}: {exc.strerror or exc}") from None

    def _open_serial(self) -> None:
        try:
            import serial  # type: ignore[import-not-found]
        except ImportError:
            raise LinkError("serial links need pyserial: pip install pyserial") from None
        try:
            self._serial = serial.Serial(self.endpoint.device, self.endpoint.baud, timeout=0)
        except (OSError, ValueError, serial.SerialException) as exc:
            raise LinkError(f"cannot open {self.endpoint}: {exc}") from None
        self._loop.add_reader(self._serial.fileno(), self._serial_readable)

    def _serial_readable(self) -> None:
        try:
            data = self._serial.read(4096)
        except OSError:
            return
        if data:
            self._receive_stream(data, time.perf_counter_ns())

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._serial is not None:
            try:
                self._loop.remove_reader(self._serial.fileno())
                self._serial.close()
            except OSError:
                pass
            self._serial = None

    @property
    def local_port(self) -> int:
        """The bound UDP port (useful with udpout, which binds an ephemeral one)."""
        if self._transport is None:
            return 0
        return self._transport.get_extra_info("sockname")[1]

    @property
    def connected(self) -> bool:
        """True once there is somewhere to send to."""
        return self._serial is not None or self._remote is not None

    def lock_peer(self, system: int, component: int) -> None:
        """Accept messages only from this system from now on (others are counted as foreign)."""
        self.peer_system, self.peer_component = system, component

    # --- sending ----------------------------------------------------------------------------------------------

    def send(self, msg) -> bool:
        """Pack and send one message; False (counted in tx_errors) if there is no peer yet or the send failed."""
        try:
            buf = msg.pack(self._tx)
        except Exception:   # a value out of the field's range: a programming error, but never crash the flight
            self.stats.tx_errors += 1
            return False
        return self.send_bytes(buf)

    def send_bytes(self, buf: bytes) -> bool:
        try:
            if self._serial is not None:
                self._serial.write(buf)
            elif self._transport is not None and self._remote is not None:
                self._transport.sendto(buf, self._remote)
            else:
                self.stats.tx_errors += 1
                return False
        except OSError:
            self.stats.tx_errors += 1
            return False
        self.stats.tx_messages += 1
        self.stats.tx_bytes += len(buf)
        return True

    # --- receiving --------------------------------------------------------------------------------------------

    def _datagram(self, data: bytes, addr: tuple, t_rx_ns: int) -> None:
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        if self.endpoint.kind == "udpin" and addr != self._remote:
            # reply to the sender; once locked to a peer, only a datagram carrying its messages moves us
            if self._remote is None or self.peer_system is None:
                self._remote = addr
        parser = self._rx
        try:
            msgs = parser.parse_buffer(data)
        except Exception:          # pymavlink raises on some malformed input despite robust_parsing
            msgs = None
            st.rx_bad += 1
        if len(parser.buf) - parser.buf_index > 0:
            # a truncated packet left bytes behind: count it and start the next datagram clean
            st.rx_bad += 1
            self._rx = self._new_parser()
        if msgs:
            self._deliver(msgs, t_rx_ns)

    def _receive_stream(self, data: bytes, t_rx_ns: int) -> None:
        """Serial: a byte stream, packets may span reads."""
        self.stats.rx_bytes += len(data)
        try:
            msgs = self._rx.parse_buffer(data)
        except Exception:
            self.stats.rx_bad += 1
            self._rx = self._new_parser()
            return
        if msgs:
            self._deliver(msgs, t_rx_ns)

    def _deliver(self, msgs: list, t_rx_ns: int) -> None:
        st = self.stats
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                st.rx_bad += 1
                continue
            if self.peer_system is not None and m.get_srcSystem() != self.peer_system:
                st.rx_foreign += 1
                continue
            st.rx_messages += 1
            try:
                self.on_message(m, t_rx_ns)
            except Exception:      # a handler bug must surface, but not kill the receive path silently
                import traceback
                traceback.print_exc()


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.link._datagram(data, addr, time.perf_counter_ns())

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when the autopilot is not up yet: not fatal, the heartbeat wait times out
        self.link.stats.tx_errors += 1

