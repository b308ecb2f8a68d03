"""The command, ACK and parameter protocol with the autopilot, over `send(msg)` and the replies it is fed.

`command` sends a COMMAND_LONG (again, with confirmation + 1, when neither it nor its ACK got through) and waits
for its COMMAND_ACK; a refusal names the result and the autopilot's STATUSTEXT. `wait_heartbeat` waits for a
HEARTBEAT that shows a state (armed, a mode), counting only HEARTBEATs received after the last command's ACK
(one from before may still show the old state).
`read_param` / `write_param` are PARAM_REQUEST_READ / PARAM_SET answered by PARAM_VALUE. No sockets: the
runner wires `send` (the setpoint stream's `send_soon`) and calls `reply(m)` / `heartbeat(m)`.
"""
from __future__ import annotations

import asyncio
import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ..link.autopilots import Command, result_name
from .core import FlightError
from .telemetry import Telemetry

COMMAND_TRIES = 3                 # a COMMAND_LONG is sent up to this often within timeouts.command_s
PARAM_TRIES = 3


class Protocol:
    def __init__(self, send: Callable, telemetry: Telemetry, timeouts, hint: Callable[[], str] = lambda: "",
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.send, self.telemetry, self.timeouts, self.hint, self.clock = send, telemetry, timeouts, hint, clock
        self._acks: dict[int, asyncio.Future] = {}
        self._params: dict[str, asyncio.Future] = {}
        self._waiters: list[tuple[Callable, int, asyncio.Future]] = []
        self.ack_heartbeats = 0           # telemetry.heartbeats when the last awaited COMMAND_ACK came

    # --- what the autopilot sends -------------------------------------------------------------------------

    def reply(self, m) -> None:
        """A COMMAND_ACK or PARAM_VALUE."""
        if m._header.msgId == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            fut = self._acks.get(m.command)
            if fut is not None and not fut.done():
                fut.set_result(m.result)
                self.ack_heartbeats = self.telemetry.heartbeats
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        fut = self._params.get(name.rstrip("\x00"))
        if fut is not None and not fut.done():
            fut.set_result(m.param_value)

    def heartbeat(self, m) -> None:
        """The autopilot's HEARTBEAT (telemetry.heartbeats already counts it)."""
        n = self.telemetry.heartbeats
        for pred, after, fut in self._waiters:
            if not fut.done() and n > after and pred(m):
                fut.set_result(m)

    # --- requests -------------------------------------------------------------------------------------------

    def _message(self, cmd: Command, confirmation: int):
        return cmd.message(*self.telemetry.target, confirmation)

    async def command(self, cmd: Command, what: str, check: bool = True) -> int:
        """Send a COMMAND_LONG and wait for its ACK; raises FlightError naming the step, result and STATUSTEXT."""
        fut = asyncio.get_running_loop().create_future()
        self._acks[cmd.command] = fut
        t_sent = self.clock()
        try:    # a lost command or ACK is sent again (confirmation + 1)
            result = await self._until(fut, lambda confirmation: self._message(cmd, confirmation), COMMAND_TRIES)
        finally:
            self._acks.pop(cmd.command, None)
        if result is None:
            raise FlightError(f"{what}: no COMMAND_ACK from the autopilot within {self.timeouts.command_s:g} s "
                              f"({COMMAND_TRIES} tries)" + self.hint())
        if check and result != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.15)        # the reason comes as STATUSTEXT right after the ACK
            text = self.telemetry.recent_text(t_sent - 0.05)
            raise FlightError(f"{what} refused by the autopilot: {result_name(result)}"
                              + (f" ({text})" if text else ""))
        return result

    async def wait_heartbeat(self, pred: Callable, what: str, timeout_s: float):
        """The first HEARTBEAT received after the last command's ACK for which pred(m)."""
        fut = asyncio.get_running_loop().create_future()
        entry = (pred, self.ack_heartbeats, fut)
        self._waiters.append(entry)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except asyncio.TimeoutError:
            tel = self.telemetry
            text = tel.recent_text(self.clock() - timeout_s)
            raise FlightError(f"{what}: not confirmed by the HEARTBEAT within {timeout_s:g} s (mode "
                              f"{tel.mode_name()}, {'armed' if tel.armed else 'disarmed'})"
                              + (f"; autopilot: {text}" if text else "")) from None
        finally:
            self._waiters.remove(entry)

    async def read_param(self, name: str) -> float:
        msg = mavlink.MAVLink_param_request_read_message(*self.telemetry.target, name.encode(), -1)
        return await self._param(name, msg, PARAM_TRIES, f"parameter {name}: no PARAM_VALUE")

    async def write_param(self, name: str, value: float, param_type: int) -> float:
        msg = mavlink.MAVLink_param_set_message(*self.telemetry.target, name.encode(), float(value), param_type)
        return await self._param(name, msg, 1, f"setting {name}: no PARAM_VALUE echo")

    async def _param(self, name: str, msg, tries: int, failure: str) -> float:
        """Send msg (up to `tries` times within timeouts.command_s) until the PARAM_VALUE of `name` comes."""
        fut = asyncio.get_running_loop().create_future()
        self._params[name] = fut
        try:
            value = await self._until(fut, lambda _: msg, tries)
        finally:
            self._params.pop(name, None)
        if value is None:
            raise FlightError(f"{failure} within {self.timeouts.command_s:g} s")
        return value

    async def _until(self, fut: asyncio.Future, message: Callable[[int], object], tries: int):
        """Send message(attempt) up to `tries` times, evenly within timeouts.command_s, until fut has its answer
        (returned); None when none came."""
        timeout_s = self.timeouts.command_s
        for attempt in range(tries):
            self.send(message(attempt))
            try:
                return await asyncio.wait_for(asyncio.shield(fut), timeout_s / tries)
            except asyncio.TimeoutError:
                continue
        return None
