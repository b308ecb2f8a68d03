"""A minimal pymavlink MAVLink peer on asyncio UDP, for the mock-autopilot integration tests (real sockets)."""
from __future__ import annotations

import asyncio
import signal
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mav

PX4_HOLD = (4 << 16) | (3 << 24)
PX4_OFFBOARD = 6 << 16
PX4_LAND = (4 << 16) | (6 << 24)
PX4_TAKEOFF = (4 << 16) | (2 << 24)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Peer(asyncio.DatagramProtocol):
    """Sends to one target address, keeps every message received (with wall arrival time)."""

    def __init__(self, sysid: int = 255, compid: int = 190, dialect=mav) -> None:
        self.mav = dialect.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.msgs: list = []
        self.target = None
        self.transport = None
        self._event = asyncio.Event()
        self.on_message = None       # optional callback(msg), called synchronously on arrival

    @classmethod
    async def open(cls, target, **kw) -> "Peer":
        loop = asyncio.get_running_loop()
        peer = cls(**kw)
        await loop.create_datagram_endpoint(lambda: peer, local_addr=("127.0.0.1", 0))
        peer.target = tuple(target)
        return peer

    def connection_made(self, transport) -> None:
        self.transport = transport
        sock = transport.get_extra_info("socket")
        try:   # the mock may burst faster than a peer sharing its event loop reads (one datagram per wake-up)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        except OSError:
            pass

    def datagram_received(self, data, addr) -> None:
        for m in self.mav.parse_buffer(data) or ():
            if m.get_msgId() < 0:
                continue
            m._wall = time.monotonic()
            self.msgs.append(m)
            if self.on_message is not None:
                self.on_message(m)
        self._event.set()

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()

    def send(self, msg) -> None:
        self.transport.sendto(msg.pack(self.mav), self.target)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        self.transport.sendto(data, self.target)

    def of_type(self, name: str) -> list:
        return [m for m in self.msgs if m.get_type() == name]

    def last(self, name: str):
        for m in reversed(self.msgs):
            if m.get_type() == name:
                return m
        return None

    async def wait(self, name: str, pred=lambda m: True, timeout: float = 5.0, since: int | None = None):
        """Next message of type `name` (after index `since`, default: from now on) satisfying pred."""
        i = len(self.msgs) if since is None else since
        deadline = time.monotonic() + timeout
        while True:
            while i < len(self.msgs):
                m = self.msgs[i]
                i += 1
                if m.get_type() == name and pred(m):
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {name} within {timeout} s")
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), min(left, 0.05))
            except asyncio.TimeoutError:
                pass

    async def no_message(self, name: str, pred=lambda m: True, duration: float = 0.5) -> bool:
        try:
            await self.wait(name, pred, timeout=duration)
            return False
        except TimeoutError:
            return True

    async def command(self, command: int, *params: float, target_system: int = 1, target_component: int = 1,
                      timeout: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        since = len(self.msgs)
        self.send(self.mav.command_long_encode(target_system, target_component, command, 0, *p))
        ack = await self.wait("COMMAND_ACK", lambda m: m.command == command, timeout, since=since)
        return ack.result

    async def heartbeat_where(self, pred, timeout: float = 5.0):
        return await self.wait("HEARTBEAT", pred, timeout)

    def attitude_target(self, thrust: float, q=(1.0, 0.0, 0.0, 0.0), t_ms: int = 0, type_mask: int = 7):
        return self.mav.set_attitude_target_encode(t_ms, 1, 1, type_mask, q, 0.0, 0.0, 0.0, thrust)


class SetpointStreamer:
    """Background task sending SET_ATTITUDE_TARGET at a wall rate; change .thrust / .q on the fly."""

    def __init__(self, peer: Peer, rate_hz: float = 50.0, thrust: float = 0.3) -> None:
        self.peer = peer
        self.rate_hz = rate_hz
        self.thrust = thrust
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.make = None             # optional callable() -> message, overrides thrust/q
        self._task = None

    def start(self) -> "SetpointStreamer":
        self._task = asyncio.ensure_future(self._run())
        return self

    async def _run(self) -> None:
        while True:
            msg = self.make() if self.make else self.peer.attitude_target(self.thrust, self.q)
            self.peer.send(msg)
            await asyncio.sleep(1.0 / self.rate_hz)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None


class MockProcess:
    """`mock-autopilot ARGS` as a user runs it, a subprocess with stdout and stderr piped. `start` waits for its
    listening line (`port`); `stop(sig)` signals it and returns (exit code, stdout, stderr) as text; as an async
    context manager it is killed at the end of the block if it still runs."""

    def __init__(self, proc: asyncio.subprocess.Process, port: int) -> None:
        self.proc, self.port = proc, port

    @classmethod
    async def start(cls, *args: str, timeout_s: float = 20.0) -> "MockProcess":
        proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "mock_autopilot", *args,
                                                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        try:
            line = (await asyncio.wait_for(proc.stdout.readline(), timeout_s)).decode()
            if not line.startswith("mock-autopilot: listening on "):
                raise AssertionError(f"no listening line: {line!r}")
            return cls(proc, int(line.rsplit(":", 1)[1]))
        except BaseException:
            await cls(proc, 0).kill()
            raise

    async def readline(self, timeout_s: float = 5.0) -> str:
        return (await asyncio.wait_for(self.proc.stdout.readline(), timeout_s)).decode()

    async def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> tuple[int, str, str]:
        self.proc.send_signal(sig)
        out, err = await asyncio.wait_for(self.proc.communicate(), timeout_s)
        return self.proc.returncode, out.decode(), err.decode()

    async def kill(self) -> None:
        if self.proc.returncode is None:
            self.proc.kill()
            await self.proc.wait()

    async def __aenter__(self) -> "MockProcess":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.kill()
