"""The flight's asyncio shell: connect, pre-stream, OFFBOARD / GUIDED, arm, take off, track, land, disarm;
failsafes.

`FlightRunner` owns the MAVLink link, commands with timeouts and ACK/STATUSTEXT reporting, the watchdog, signals
and the log; the pure logic it feeds (state assembly and checks, limits, the plan, one control tick) is in
flight_core.py.

The control tick runs inside the datagram callback of the LOCAL_POSITION_NED message that completes a state
sample (mission `tick_on: attitude`: of each ATTITUDE_QUATERNION, the last position carried to it): controller
-> setpoint -> sendto with no task switch in between (state received -> setpoint sent is the loop's latency).
Commands queued by the mission coroutine are sent just before the tick's setpoint, so against a
lockstep mock they act at the sample they follow (see mock_autopilot/clock.py).

Safety rules: a pilot (or the autopilot) switching the mode away from OFFBOARD/GUIDED, telemetry older than
`safety.telemetry_timeout_s` or a lost HEARTBEAT stop our setpoints at once and leave the vehicle to the
autopilot (its own offboard-loss failsafe then acts; we never switch back). A geofence, tilt or minimum-altitude
breach stops our setpoints and asks the autopilot for `safety.breach_action` (Land or Hold). SIGINT / SIGTERM in
flight asks the autopilot to Land and waits (logging) until it has disarmed. The controller (and its observer)
is reset whenever control is handed back, and the observer is held at zero below the lift-off height so it
never learns the ground reaction.
"""
from __future__ import annotations

import asyncio
import math
import signal
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .control.law import SlidingModeController
from .control.types import VehicleState
from .flight_core import (DONE, EXIT_FAILED, EXIT_HANDOVER, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM, FLYING, HANDOVER,
                          LAND, LANDED_ON_GROUND, PRESTREAM, STREAMING, TAKEOFF, TRACK, FlightCore, FlightPlan,
                          LatencyEstimator, StateAssembler, StateCheck, TickResult)
from .flightlog import (NUMERIC_COLUMNS, T_D_HAT, T_D_TRUE, T_POS, T_REF, T_T, T_YAW, T_YAW_REF, TRACK_COLUMNS,
                        FlightLog, tick_scalars, tick_values, warm_up)
from .frames import quat_to_euler, quat_to_euler_tuple
from .link.autopilots import Autopilot, ArduPilot, AP_GUIDED, AP_GUIDED_NOGPS, GUID_OPTIONS_THRUST_BIT, \
    detect, result_name
from .link.transport import LinkError, MavlinkLink, parse_url
from .mavcodec import wire_index
from .mavsign import message_ids
from .report import Series
from .settings import Mission
from .statustext import StatusTextJoiner

COMMAND_TRIES = 3                 # a COMMAND_LONG is sent up to this often within timeouts.command_s
NAN = math.nan
_NAN3, _NAN6, _NAN11 = (NAN,) * 3, (NAN,) * 6, (NAN,) * 11
_NO_REFERENCE = (np.full(3, NAN), np.full(3, NAN))         # position, velocity of a row without a reference
_LPN, _AQ, _HB = (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                  mavlink.MAVLINK_MSG_ID_HEARTBEAT)
# the state sample comes as wire-order values (the link's hot path, no message objects): field positions
_AQ_T, _AQ_Q, _AQ_W = (wire_index(_AQ, f) for f in ("time_boot_ms", "q1", "rollspeed"))
_LPN_T, _LPN_P, _LPN_V = (wire_index(_LPN, f) for f in ("time_boot_ms", "x", "vx"))
# the other messages we read (everything else, e.g. the autopilot's ATTITUDE or GLOBAL_POSITION_INT streams, is
# only checked and counted by the link, not decoded)
_READ = frozenset((mavlink.MAVLINK_MSG_ID_TIMESYNC, mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
                   mavlink.MAVLINK_MSG_ID_STATUSTEXT, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                   mavlink.MAVLINK_MSG_ID_DEBUG_VECT, mavlink.MAVLINK_MSG_ID_PARAM_VALUE))


class FlightError(RuntimeError):
    """A step of the flight failed; the message is one line for the user."""

    def __init__(self, message: str, code: int = EXIT_FAILED) -> None:
        super().__init__(message)
        self.code = code



@dataclass
class FlightResult:
    code: int
    message: str
    series: Optional[Series] = None
    link: dict = field(default_factory=dict)
    log_path: str = ""
    rows: int = 0


class _Track:
    """Rows of the tracking phase for the summary metrics: a float array the log kernel fills (flightlog
    TRACK_COLUMNS per row), grown by doubling."""

    def __init__(self) -> None:
        self.rows = np.empty((1024, TRACK_COLUMNS))
        self.n = 0

    def next_row(self) -> int:
        """The index of a new row (for tick_values to fill)."""
        if self.n == len(self.rows):
            self.rows = np.concatenate((self.rows, np.empty_like(self.rows)))
        self.n += 1
        return self.n - 1

    def series(self, controller: str, output: str) -> Optional[Series]:
        if not self.n:
            return None
        ch = (0, 1, 2, 3, 4, 5) if output == "torque" else (0, 1, 2)
        if controller != "smc_do":
            ch = ()
        r = self.rows[:self.n]
        return Series(controller, output, r[:, T_T].copy(), r[:, T_POS:T_POS + 3].copy(),
                      r[:, T_REF:T_REF + 3].copy(), r[:, T_YAW].copy(), r[:, T_YAW_REF].copy(),
                      r[:, T_D_TRUE:T_D_TRUE + 6].copy(), r[:, T_D_HAT:T_D_HAT + 6].copy(), ch)


class FlightRunner:
    """Flies one mission over one link. `await run()` -> FlightResult (never raises for flight problems)."""

    def __init__(self, mission: Mission, controller: SlidingModeController, trajectory, connect: str,
                 log_path: str, hover_thrust: float, say: Callable[[str], None] = print,
                 install_signals: bool = True, latency_ns: Optional[list] = None, signing=None) -> None:
        self.mission, self.ms = mission, mission.file
        self.controller = controller
        self.plan = FlightPlan(trajectory, self.ms.duration_s, self.ms.takeoff, self.ms.landing)
        self.endpoint = parse_url(connect)
        self.log_path = log_path
        self.hover_thrust = hover_thrust
        self.say = say
        self.install_signals = install_signals
        self.latency_ns = latency_ns
        self.signing = signing
        self.link = MavlinkLink(self.endpoint, self._on_message, signing=signing, on_values=self._on_sample_values,
                                values_ids=frozenset((_AQ, _LPN)), reads=_READ | {_HB})
        self.assembler = StateAssembler(self.ms.state_check.quaternion_tolerance)
        self._tick_on_attitude = self.ms.tick_on == "attitude"
        self.check = StateCheck(self.ms.state_check)
        self._last_sample_t: Optional[float] = None    # autopilot time of the newest sample seen
        self._answer = None                            # the message that answered it
        self._odom_reset: Optional[int] = None
        self.stale_samples = 0                         # duplicated / reordered samples (older than the newest)
        lat = self.ms.latency
        self.latency = LatencyEstimator(lat.window, lat.max_s)      # TIMESYNC: sample stamp -> answer received
        self._timesync_period = 1.0 / lat.timesync_rate_hz if lat.timesync_rate_hz > 0.0 else None
        self._timesync_next: Optional[float] = None
        self.bad_samples = 0                           # implausible samples (also before the flight began)
        self._telemetry_timeout_s = self.ms.safety.telemetry_timeout_s
        self._period_ms = round(1000.0 / self.ms.loop_rate_hz)         # the expected time to the next sample
        self.handover_reason: Optional[str] = None
        self._early: list = []                         # state sample values that came before the FlightCore
        self.core: Optional[FlightCore] = None
        self.autopilot: Optional[Autopilot] = None
        self.target = (1, 1)
        self.log: Optional[FlightLog] = None
        self.track = _Track()
        self._row = np.empty(len(NUMERIC_COLUMNS))      # the numeric columns of the last row
        self._outbox: list = []
        self._acks: dict[int, asyncio.Future] = {}
        self._params: dict[str, asyncio.Future] = {}
        self._hb_waiters: list[tuple[Callable, asyncio.Future]] = []
        self._statustext: list[tuple[float, str]] = []
        self._statustext_chunks = StatusTextJoiner()     # long texts come in 50-character chunks
        self._first_hb: Optional[asyncio.Future] = None
        self._first_sample: Optional[asyncio.Future] = None
        self._phase_events: dict[str, asyncio.Future] = {}
        self._abort: Optional[asyncio.Future] = None
        self.custom_mode = 0
        self.armed = False
        self.offboard_seen = False           # the HEARTBEAT has confirmed OFFBOARD/GUIDED since we asked for it
        self.last_sample_wall = 0.0
        self.last_hb_wall = 0.0
        self.last_state: Optional[VehicleState] = None
        self._dist_f = _NAN3           # the mock's true disturbance force (N, NED) and torque (N m, FRD)
        self._dist_t = _NAN3
        self.ticks = 0
        self.on_sample: Optional[Callable] = None      # (runner, state, tick result) after each tick: the live line
        warm_up()                            # the compiled kernels of the tick, before the link is open
        quat_to_euler_tuple(1.0, 0.0, 0.0, 0.0)
        self.t0_wall = time.monotonic()
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._signal: Optional[int] = None

    # --- message intake -------------------------------------------------------------------------------------

    def _on_sample_values(self, values: tuple, t_rx_ns: int) -> None:
        """ATTITUDE_QUATERNION, then LOCAL_POSITION_NED closing the state sample: (msg id, source system,
        source component, wire-order field values) from the link. Until the FlightCore exists (the autopilot's
        HEARTBEAT found and handled) the last two samples are kept and taken then: a lockstep autopilot waits for
        the answer, and one it re-sends later would be a duplicate of a sample taken without one."""
        if self.core is None:
            self._early = self._early[-3:] + [values]
            return
        mid, _, _, v = values
        if self._tick_on_attitude:                 # tick on each attitude sample, position carried to it
            if mid == _LPN:
                self.assembler.store_position(v[_LPN_T], v[_LPN_P:_LPN_P + 3], v[_LPN_V:_LPN_V + 3])
                return
            t_ms = v[_AQ_T]
            self.assembler.attitude(t_ms, v[_AQ_Q:_AQ_Q + 4], v[_AQ_W:_AQ_W + 3])
            st = self.assembler.at_attitude()
        elif mid == _LPN:
            t_ms = v[_LPN_T]
            st = self.assembler.position(t_ms, v[_LPN_P:_LPN_P + 3], v[_LPN_V:_LPN_V + 3])
        else:
            self.assembler.attitude(v[_AQ_T], v[_AQ_Q:_AQ_Q + 4], v[_AQ_W:_AQ_W + 3])
            return
        if st is not None:
            self._on_state(st, t_rx_ns)
        elif self.assembler.reason is not None:
            self._on_bad_sample(t_ms * 1e-3, self.assembler.reason)

    def _on_message(self, m, t_rx_ns: int) -> None:
        mid = m._header.msgId
        if mid == _HB:
            self._on_heartbeat(m)
        elif self.autopilot is None or mid not in _READ:   # nothing but the autopilot's HEARTBEAT counts before
            return                                          # we found it
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            self._on_timesync(m)
        elif mid == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            rc = getattr(m, "reset_counter", 0)
            if self._odom_reset is not None and rc != self._odom_reset:
                self.check.reset(f"estimator reset (ODOMETRY reset_counter {self._odom_reset} -> {rc})")
            self._odom_reset = rc
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            fut = self._acks.get(m.command)
            if fut is not None and not fut.done():
                fut.set_result(m.result)
        elif mid == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            for joined in self._statustext_chunks.feed(text.rstrip("\x00"), getattr(m, "id", 0) or 0,
                                                       getattr(m, "chunk_seq", 0) or 0):
                self._statustext.append((time.monotonic(), joined))
                del self._statustext[:-20]
                self.say(f"autopilot: {text}")
        elif mid == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            if self.core is not None:
                self.core.landed_state = m.landed_state
        elif mid == mavlink.MAVLINK_MSG_ID_DEBUG_VECT:
            name = m.name if isinstance(m.name, str) else m.name.decode(errors="replace")
            name = name.rstrip("\x00")
            if name == "DIST_F":
                self._dist_f = (float(m.x), float(m.y), float(m.z))
            elif name == "DIST_T":
                self._dist_t = (float(m.x), float(m.y), float(m.z))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE:
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
            fut = self._params.get(name.rstrip("\x00"))
            if fut is not None and not fut.done():
                fut.set_result(m.param_value)

    def _on_timesync(self, m) -> None:
        """A TIMESYNC reply to one of our requests: a latency sample; with compensation the observer's input
        delay follows the estimate."""
        est = self.latency.reply(m.tc1, m.ts1)
        if est is not None and self.ms.latency.observer_compensation:
            obs = getattr(self.controller, "observer", None)
            if obs is not None:
                obs.input_delay_s = est

    def _on_heartbeat(self, m) -> None:
        if self.autopilot is None:
            ap = detect(m)
            if ap is None or m.get_srcComponent() != 1:
                return
            want = self.ms.autopilot
            if want != "auto" and want != ap.name:
                if self._first_hb is not None and not self._first_hb.done():
                    self._first_hb.set_exception(FlightError(
                        f"the autopilot is {ap.name}, but the mission says autopilot: {want}"))
                return
            if isinstance(ap, ArduPilot):
                ap.guided_mode = AP_GUIDED_NOGPS if self.ms.ardupilot.guided_mode == "GUIDED_NOGPS" else AP_GUIDED
            self.autopilot = ap
            self.target = (m.get_srcSystem(), m.get_srcComponent())
            self.link.lock_peer(*self.target)
            if self._first_hb is not None and not self._first_hb.done():
                self._first_hb.set_result(m)
        if m.get_srcComponent() != self.target[1]:
            return
        self.last_hb_wall = time.monotonic()
        core = self.core
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if core is not None and core.phase == HANDOVER and (m.custom_mode != self.custom_mode or armed != self.armed):
            self._event(f"autopilot: {self.autopilot.mode_name(m.custom_mode)}, {'armed' if armed else 'disarmed'}")
        self.custom_mode = m.custom_mode
        self.armed = armed
        in_off = self.autopilot.in_offboard(m.custom_mode)
        if core is not None and self.offboard_seen and not in_off and core.phase in STREAMING:
            self._handover(f"the autopilot is now in {self.autopilot.mode_name(m.custom_mode)} "
                           f"(pilot or failsafe took over); our setpoints stopped", EXIT_HANDOVER)
        for pred, fut in list(self._hb_waiters):
            if not fut.done() and pred(m):
                fut.set_result(m)

    def _event(self, text: str) -> None:
        """Say it and put it in the log (on a row with the last state)."""
        self.say(f"offboard: {text}")
        if self.last_state is not None and self.core is not None:
            self._log_row(self.last_state, TickResult(), event=text)

    def _link_hint(self) -> str:
        """Why the autopilot may not be hearing us / we not hearing it (signing), for error messages."""
        st, link = self.link.stats, self.link
        if link.signing is None and link.peer_signs:
            return ("; the autopilot signs its messages: it ignores unsigned commands, fly with --signing-key "
                    "and the autopilot's key")
        if st.rx_rejected:
            return (f"; {st.rx_rejected} messages from the autopilot refused by signing ({st.rx_bad_signature} bad "
                    f"signature, {st.rx_unsigned} unsigned, {st.rx_replay} replayed): does the autopilot use "
                    f"this signing key?")
        return ""

    async def _watch_after_handover(self, message: str) -> str:
        """After a hand-over: keep listening and logging (no setpoints) until the autopilot has disarmed the
        vehicle or safety.handover_watch_s (wall clock) passed; the message then says what the autopilot did."""
        limit = self.ms.safety.handover_watch_s
        t_end = time.monotonic() + limit
        while self.armed and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
        ap = self.autopilot
        mode = ap.mode_name(self.custom_mode) if ap is not None else "?"
        if not self.armed:
            return f"{message}; then the autopilot ({mode}) landed and disarmed the vehicle"
        return f"{message}; the vehicle is with the autopilot: {mode}, armed"

    def _fresh(self, t_s: float) -> bool:
        """False for a sample not newer than the newest one (duplicated or reordered on the way)."""
        last = self._last_sample_t
        if last is not None and t_s <= last:
            if t_s == last and self._answer is None and self.core is not None and self.core.phase in STREAMING:
                return True                      # re-sent while we were connecting (not answered yet): take it
            self.stale_samples += 1              # never answer a sample twice, nor an older one (lockstep rule)
            return False
        self._last_sample_t = t_s
        self._answer = None
        return True

    def _on_bad_sample(self, t_s: float, reason: str) -> None:
        """A NaN / implausible sample: hold the last good setpoint (FlightCore.hold), hand over when it lasts."""
        if not self._fresh(t_s):
            return
        self.last_sample_wall = time.monotonic()
        self.bad_samples += 1
        core = self.core
        if core is None or core.phase not in STREAMING:
            return
        first = core.bad_since is None
        res = core.hold(t_s, reason)
        if res.failed is not None:
            self._handover(f"{res.failed}; our setpoints stopped, the vehicle is left to the autopilot's "
                           f"failsafe", EXIT_HANDOVER)
            return
        if first:
            self.say(f"offboard: bad state sample at t = {t_s:.3f} s ({reason}): holding the last setpoint for "
                     f"up to {self.ms.state_check.hold_s:g} s")
        self._send_tick(res.message)

    def _send_tick(self, message) -> None:
        """Queued commands, then the tick's setpoint (the lockstep answer is the last message of a tick)."""
        if self._outbox:
            for msg in self._outbox:
                self.link.send(msg)
            self._outbox.clear()
        if message is not None:
            self.link.send(message)
            self._answer = message

    def _on_state(self, st: VehicleState, t_rx_ns: int) -> None:
        """A complete state sample: check, tick, send the setpoint; then (off the lockstep loop's critical path:
        the autopilot steps meanwhile) the safety limits, the log row and the phase events."""
        prev = self._last_sample_t
        t_s = st.t_s
        if not self._fresh(t_s):
            return
        self.last_sample_wall = time.monotonic()
        core = self.core
        if prev is not None and core is not None and t_s - prev > self._telemetry_timeout_s and \
                core.phase in STREAMING:
            self._handover(f"telemetry lost: no state sample for {t_s - prev:.2f} s of autopilot time (limit "
                           f"{self.ms.safety.telemetry_timeout_s:g} s); our setpoints stopped, the vehicle is left "
                           f"to the autopilot's failsafe", EXIT_HANDOVER)
        reason = self.check.check(st)
        if reason is not None:
            self._last_sample_t = None          # let _on_bad_sample take it
            self._on_bad_sample(t_s, reason)
            return
        self.last_state = st
        first = self._first_sample
        if first is not None and not first.done():
            first.set_result(st)
        if core is None:
            return
        try:
            res = core.tick(st)
        except Exception as exc:          # a bug in the tick must not leave a stale setpoint streaming
            import traceback
            traceback.print_exc()
            self._handover(f"internal error in the control tick: {exc!r}", EXIT_FAILED)
            return
        message = res.message
        if message is not None and self._timesync_period is not None and (
                self._timesync_next is None or t_s >= self._timesync_next - 1e-9) and core.phase in STREAMING:
            # a latency probe stamped with this sample's time, sent before the answer (a lockstep autopilot
            # reads it at the same instant of its time as the setpoint)
            self._timesync_next = t_s + self._timesync_period
            self._outbox.append(mavlink.MAVLink_timesync_message(0, self.latency.request(t_s)))
        self._send_tick(message)
        if message is not None and self.latency_ns is not None:
            self.latency_ns.append(time.perf_counter_ns() - t_rx_ns)
        self.ticks += 1
        res.breach = core.limits(st, res)
        self._log_row(st, res)
        if self.on_sample is not None:
            self.on_sample(self, st, res)
        if res.phase_done is not None:
            fut = self._phase_events.get(res.phase_done)
            if fut is not None and not fut.done():
                fut.set_result(st)
        if res.breach is not None and core.phase in FLYING:
            self._handover(f"safety limit: {res.breach}", EXIT_HANDOVER, action=self.ms.safety.breach_action)
        core.prepare((round(t_s * 1000) + self._period_ms) * 1e-3)     # the next sample's reference, now

    # --- log ------------------------------------------------------------------------------------------------

    def _log_row(self, st: VehicleState, res: TickResult, event: str = "") -> None:
        """The tick's row (and its tracking row): the values computed by the log's compiled kernel, the row
        formatted by FlightLog.write."""
        core = self.core
        ref, out = res.reference, res.out
        phase = core.phase
        track = self.track
        k = track.next_row() if phase == TRACK and ref is not None and out is not None else -1
        log = self.log
        if log is None and k < 0:
            return
        ls = self.link.stats
        t_s = st.t_s
        scalars = tick_scalars(
            wall_s=time.monotonic() - self.t0_wall, t_s=t_s, t_track_s=core.t_track if phase == TRACK else NAN,
            ref_yaw_rad=NAN if ref is None else ref.yaw_rad, u=_NAN6 if out is None else out.u_tuple,
            d_hat=_NAN6 if out is None else out.d_hat_tuple, dist_force_ned_n=self._dist_f,
            dist_torque_frd_n_m=self._dist_t, setpoint=res.setpoint or _NAN11,
            link=(ls.rx_messages, ls.rx_bad, ls.rx_foreign, ls.rx_rejected, ls.tx_messages, ls.tx_errors),
            bad_samples=self.bad_samples)
        state = (st.position_ned_m, st.velocity_ned_m_s, st.quaternion, st.rates_frd_rad_s)
        refs = _NO_REFERENCE if ref is None else (ref.position_ned_m, ref.velocity_ned_m_s)
        if log is None:
            tick_values(self._row, *state, *refs, scalars, track.rows, k)
        else:
            log.write_tick(self._row, state, refs, scalars, track.rows, k, phase, self.ms.law, self.ms.output, event)

    # --- commands -------------------------------------------------------------------------------------------

    def _send_soon(self, msg) -> None:
        """Send with the next tick (before its setpoint) while streaming, else at once."""
        if self.core is not None and self.core.phase in STREAMING:
            self._outbox.append(msg)
        else:
            self.link.send(msg)

    def _recent_text(self, since: float) -> str:
        texts = [t for (w, t) in self._statustext if w >= since]
        return "; ".join(texts)

    async def command(self, cmd, what: str, check: bool = True) -> int:
        """Send a COMMAND_LONG and wait for its ACK; raises FlightError naming the step, result and STATUSTEXT."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._acks[cmd.command] = fut
        t_sent = time.monotonic()
        tries = COMMAND_TRIES
        try:
            for confirmation in range(tries):     # a lost command or ACK is sent again (confirmation + 1)
                self._send_soon(cmd.message(*self.target, confirmation))
                try:
                    result = await asyncio.wait_for(asyncio.shield(fut), self.ms.timeouts.command_s / tries)
                    break
                except asyncio.TimeoutError:
                    continue
            else:
                raise FlightError(f"{what}: no COMMAND_ACK from the autopilot within "
                                  f"{self.ms.timeouts.command_s:g} s ({tries} tries)" + self._link_hint())
        finally:
            self._acks.pop(cmd.command, None)
        if check and result != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.15)        # the reason comes as STATUSTEXT right after the ACK
            text = self._recent_text(t_sent - 0.05)
            raise FlightError(f"{what} refused by the autopilot: {result_name(result)}"
                              + (f" ({text})" if text else ""))
        return result

    async def wait_heartbeat(self, pred: Callable, what: str, timeout_s: float):
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        entry = (pred, fut)
        self._hb_waiters.append(entry)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except asyncio.TimeoutError:
            text = self._recent_text(time.monotonic() - timeout_s)
            mode = self.autopilot.mode_name(self.custom_mode) if self.autopilot else "?"
            raise FlightError(f"{what}: not confirmed by the HEARTBEAT within {timeout_s:g} s (mode {mode}, "
                              f"{'armed' if self.armed else 'disarmed'})" + (f"; autopilot: {text}" if text else "")
                              ) from None
        finally:
            self._hb_waiters.remove(entry)

    async def read_param(self, name: str) -> float:
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._params[name] = fut
        try:
            for _ in range(3):
                self._send_soon(mavlink.MAVLink_param_request_read_message(*self.target, name.encode(), -1))
                try:
                    return await asyncio.wait_for(asyncio.shield(fut), self.ms.timeouts.command_s / 3)
                except asyncio.TimeoutError:
                    continue
            raise FlightError(f"parameter {name}: no PARAM_VALUE within {self.ms.timeouts.command_s:g} s")
        finally:
            self._params.pop(name, None)

    async def write_param(self, name: str, value: float, param_type: int) -> float:
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._params[name] = fut
        try:
            self._send_soon(mavlink.MAVLink_param_set_message(*self.target, name.encode(), float(value), param_type))
            try:
                return await asyncio.wait_for(fut, self.ms.timeouts.command_s)
            except asyncio.TimeoutError:
                raise FlightError(f"setting {name}: no PARAM_VALUE echo within {self.ms.timeouts.command_s:g} s"
                                  ) from None
        finally:
            self._params.pop(name, None)

    def _phase_event(self, phase: str) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        self._phase_events[phase] = fut
        return fut

    # --- failsafes ------------------------------------------------------------------------------------------

    def _handover(self, reason: str, code: int, action: Optional[str] = None) -> None:
        """Stop our setpoints now, reset the controller, leave the vehicle to the autopilot (optionally ask it
        to Land / Hold). Ends the mission with `code`."""
        core = self.core
        if core is None or core.phase in (HANDOVER, DONE):
            return
        core.enter(HANDOVER, self.last_state.t_s if self.last_state else 0.0)
        self._outbox.clear()
        self._answer = None
        self.controller.reset()
        self.handover_reason = reason
        if self.last_state is not None:                     # the hand-over is in the log even with no telemetry
            self._log_row(self.last_state, TickResult(), event=f"handover: {reason}")
        self.say(f"offboard: {reason}")
        if action is not None and self.autopilot is not None:
            cmd = self.autopilot.set_land() if action == "land" else self.autopilot.set_hold()
            self.link.send(cmd.message(*self.target))
            self.say(f"offboard: asked the autopilot to {action}")
        if self._abort is not None and not self._abort.done():
            self._abort.set_result(FlightError(reason, code))

    async def _watchdog(self) -> None:
        sf = self.ms.safety
        while True:
            await asyncio.sleep(0.02)
            core = self.core
            if core is None or core.phase not in STREAMING:
                continue
            now = time.monotonic()
            age = now - self.last_sample_wall
            if age > sf.telemetry_timeout_s:
                self._handover(f"telemetry lost: no state sample for {age:.2f} s (limit "
                               f"{sf.telemetry_timeout_s:g} s); our setpoints stopped, the vehicle is left to the "
                               f"autopilot's failsafe", EXIT_HANDOVER)
            elif now - self.last_hb_wall > sf.heartbeat_timeout_s:
                self._handover(f"autopilot HEARTBEAT lost for {now - self.last_hb_wall:.1f} s; our setpoints "
                               f"stopped", EXIT_HANDOVER)

    async def _poke(self) -> None:
        """Where we know the autopilot's address (udpout, serial), ask for its HEARTBEAT instead of waiting up
        to a second for the next one (REQUEST_MESSAGE, broadcast)."""
        if self.endpoint.kind == "udpin":
            return
        req = mavlink.MAVLink_command_long_message(0, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0)
        while True:
            self.link.send(req)
            await asyncio.sleep(0.25)

    async def _heartbeats(self) -> None:
        n = 0
        while True:
            if self.link.connected:
                self.link.send(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink.MAV_STATE_ACTIVE, 3))
            n += 1
            if n % 10 == 0:
                self._save_signing()
            await asyncio.sleep(1.0)

    def _on_signal(self, signum: int) -> None:
        if self._signal is not None:          # second Ctrl-C: leave now
            if self._abort is not None and not self._abort.done():
                self._abort.set_result(FlightError("interrupted twice: leaving without waiting", EXIT_SIGINT))
            return
        self._signal = signum
        name = "SIGINT" if signum == signal.SIGINT else "SIGTERM"
        code = EXIT_SIGINT if signum == signal.SIGINT else EXIT_SIGTERM
        if self._abort is not None and not self._abort.done():
            self._abort.set_result(FlightError(f"{name}: landing", code))

    # --- the mission ----------------------------------------------------------------------------------------

    async def _connect(self) -> None:
        ms = self.ms
        loop = asyncio.get_running_loop()
        self._first_hb = loop.create_future()
        self.say(f"offboard: waiting for the autopilot's HEARTBEAT on {self.endpoint} ...")
        poke = asyncio.ensure_future(self._poke())
        try:
            await asyncio.wait_for(self._first_hb, ms.timeouts.heartbeat_s)
        except asyncio.TimeoutError:
            raise FlightError(f"no autopilot HEARTBEAT on {self.endpoint} within {ms.timeouts.heartbeat_s:g} s "
                              f"(is the autopilot running and sending to this port?)") from None
        finally:
            poke.cancel()
        ap = self.autopilot
        self.say(f"offboard: found {ap.name} (system {self.target[0]}), mode {ap.mode_name(self.custom_mode)}")
        self.core = FlightCore(self.mission, self.controller, self.plan, self.autopilot, self.target,
                               self.hover_thrust)
        # a state sample that came before the core: answer it now (a lockstep autopilot waits for that)
        early, self._early = self._early, []
        for values in early:
            if values[1:3] == self.target:
                self._on_sample_values(values, time.perf_counter_ns())
        self._first_sample = loop.create_future()
        rate = ms.loop_rate_hz
        for msg_id, hz in ((mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, rate),
                           (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, rate),
                           (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0)):
            res = await self.command(ap.message_interval(msg_id, hz), f"SET_MESSAGE_INTERVAL {msg_id}", check=False)
            if res != mavlink.MAV_RESULT_ACCEPTED:
                self.say(f"offboard: warning: stream {msg_id} at {hz:g} Hz: {result_name(res)}")
        for msg_id in sorted(message_ids(ms.streams_off)):           # streams we do not read (mission option)
            name = mavlink.mavlink_map[msg_id].msgname
            res = await self.command(ap.message_interval(msg_id, -1), f"SET_MESSAGE_INTERVAL {name} off",
                                     check=False)
            if res != mavlink.MAV_RESULT_ACCEPTED:
                self.say(f"offboard: warning: stream {name} off: {result_name(res)}")
        try:
            st = await asyncio.wait_for(self._first_sample, ms.timeouts.telemetry_s)
        except asyncio.TimeoutError:
            raise FlightError(f"no ATTITUDE_QUATERNION + LOCAL_POSITION_NED from the autopilot within "
                              f"{ms.timeouts.telemetry_s:g} s" + self._link_hint()) from None
        if self.armed:
            raise FlightError("the vehicle is already armed: land and disarm it before starting a mission")
        self.last_state = st

    async def _mission(self) -> None:
        ms = self.ms
        ap = self.autopilot
        core = self.core
        t_now = self.last_state.t_s
        core.enter(PRESTREAM, t_now)
        if isinstance(ap, ArduPilot):
            await self._ardupilot_guid_options()
        # pre-stream >= prestream_s of autopilot time, ended by the tick (not by a wall-clock poll)
        prestreamed = self._phase_event(PRESTREAM)
        try:
            await asyncio.wait_for(prestreamed, ms.timeouts.prestream_s + ms.timeouts.telemetry_s + 5.0)
        except asyncio.TimeoutError:
            raise FlightError("pre-stream: the autopilot's clock does not advance") from None
        self.say(f"offboard: streaming setpoints; switching to {ap.offboard_mode_name}")
        await self.command(ap.set_offboard(), f"switching to {ap.offboard_mode_name}")
        await self.wait_heartbeat(lambda m: ap.in_offboard(m.custom_mode), f"switching to {ap.offboard_mode_name}",
                                  ms.timeouts.mode_s)
        self.offboard_seen = True
        await self.command(ap.arm(), "arming")
        await self.wait_heartbeat(lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "arming",
                                  ms.timeouts.mode_s)
        st = self.last_state
        self.controller.reset()
        yaw = float(quat_to_euler(st.quaternion)[2])
        self.plan.start_takeoff(st.position_ned_m, yaw)
        took_off, tracked, landed = (self._phase_event(p) for p in (TAKEOFF, TRACK, LAND))
        core.enter(TAKEOFF, st.t_s)
        self.say(f"offboard: armed; taking off to the trajectory start ({self.plan.takeoff_s:.1f} s)")
        await took_off
        self.say(f"offboard: tracking the trajectory for {ms.duration_s:g} s")
        await tracked
        if ms.landing.mode == "autopilot":
            self.say("offboard: tracking done; handing over to the autopilot's Land")
            await self._autopilot_land("landing")
            return
        self.say("offboard: tracking done; descending")
        await asyncio.wait_for(landed, ms.landing.timeout_s)
        self.say("offboard: on the ground; disarming")
        try:
            await self._disarm_on_ground()
        except FlightError as exc:
            self.say(f"offboard: {exc}; handing over to the autopilot's Land")
            await self._autopilot_land("landing")
            return
        core.enter(DONE, self.last_state.t_s)

    async def _disarm_on_ground(self) -> None:
        """Idle thrust until the autopilot's land detector says ON_GROUND (or 1 s if it reports no landed
        state), then disarm; a refusal is retried until landing.timeout_s."""
        ms, core = self.ms, self.core
        t_touch = time.monotonic()
        deadline = t_touch + ms.landing.timeout_s
        last_exc: Optional[FlightError] = None
        while time.monotonic() < deadline:
            no_state = core.landed_state == mavlink.MAV_LANDED_STATE_UNDEFINED and time.monotonic() - t_touch > 1.0
            if core.landed_state == LANDED_ON_GROUND or no_state:
                try:
                    await self.command(self.autopilot.disarm(), "disarming")
                    await self.wait_heartbeat(lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                              "disarming", ms.timeouts.mode_s)
                    return
                except FlightError as exc:
                    last_exc = exc
                    await asyncio.sleep(0.5)
                    continue
            await asyncio.sleep(0.05)
        raise last_exc or FlightError(f"disarming: the autopilot did not report the vehicle on the ground within "
                                      f"{ms.landing.timeout_s:g} s")

    async def _ardupilot_guid_options(self) -> None:
        value = int(await self.read_param("GUID_OPTIONS"))
        if value & GUID_OPTIONS_THRUST_BIT:
            return
        if not self.ms.ardupilot.set_guid_options:
            raise FlightError(f"ArduPilot GUID_OPTIONS = {value} lacks bit 3 (8): SET_ATTITUDE_TARGET thrust would be "
                              f"read as a climb rate; set GUID_OPTIONS to {value | 8} or ardupilot.set_guid_options: "
                              f"true")
        new = await self.write_param("GUID_OPTIONS", value | GUID_OPTIONS_THRUST_BIT, mavlink.MAV_PARAM_TYPE_INT32)
        if not int(new) & GUID_OPTIONS_THRUST_BIT:
            raise FlightError(f"ArduPilot refused GUID_OPTIONS = {value | 8} (reads back {int(new)})")
        self.say(f"offboard: set GUID_OPTIONS = {int(new)} (thrust-as-thrust)")

    async def _autopilot_land(self, what: str) -> None:
        """Stop streaming, command Land, wait (logging) until disarmed."""
        core = self.core
        core.enter(HANDOVER, self.last_state.t_s if self.last_state else 0.0)
        self.controller.reset()
        await self.command(self.autopilot.set_land(), f"{what}: switching to Land")
        await self.wait_heartbeat(lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                  f"{what}: landed and disarmed", self.ms.landing.timeout_s)

    async def run(self) -> FlightResult:
        """Connect and fly; returns the result with the exit code and a one-line message."""
        loop = self._loop = asyncio.get_running_loop()
        self._abort = loop.create_future()
        tasks: list[asyncio.Task] = []
        code, message = EXIT_OK, "flight complete: landed and disarmed"
        try:
            try:
                await self.link.open()
            except LinkError as exc:
                raise FlightError(str(exc)) from None
            tasks.append(asyncio.ensure_future(self._heartbeats()))
            if self.install_signals:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.add_signal_handler(sig, self._on_signal, sig)
            await self._race(self._connect())
            self.log = FlightLog(self.log_path)
            tasks.append(asyncio.ensure_future(self._watchdog()))
            await self._race(self._mission())
        except FlightError as exc:
            code, message = exc.code, str(exc)
            if code in (EXIT_SIGINT, EXIT_SIGTERM) and self._signal is not None:
                message = await self._land_after_signal(message)
            elif code == EXIT_HANDOVER:
                message = await self._watch_after_handover(message)
        except Exception as exc:      # a bug: still hand over and close the log
            code, message = EXIT_FAILED, f"internal error: {exc!r}"
            self._handover(message, EXIT_FAILED)
            import traceback
            traceback.print_exc()
        finally:
            if self.core is not None and self.core.phase in STREAMING:
                self.core.enter(HANDOVER, self.last_state.t_s if self.last_state else 0.0)
            for t in tasks:
                t.cancel()
            if self.install_signals:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    try:
                        loop.remove_signal_handler(sig)
                    except (ValueError, RuntimeError):
                        pass
            if self.log is not None:
                self.log.close()
            self.link.close()
            self._save_signing()
        series = self.track.series(self.ms.law, self.ms.output)
        link = self.link.stats.as_dict()
        link["bad_samples"], link["stale_samples"] = self.bad_samples, self.stale_samples
        link["latency_s"] = self.latency.estimate_s
        link["timesync_replies"], link["timesync_ignored"] = self.latency.replies, self.latency.ignored
        return FlightResult(code, message, series, link, self.log_path, self.log.rows if self.log else 0)

    def _save_signing(self) -> None:
        """Persist the signing timestamp (a restart must never look like a replay)."""
        if self.signing is None:
            return
        try:
            self.signing.save()
        except OSError as exc:
            self.say(f"offboard: warning: cannot save the signing timestamp: {exc.strerror or exc}")

    async def _race(self, coro) -> None:
        """Run coro until it finishes or an abort (handover, signal) arrives; an abort raises its FlightError."""
        task = asyncio.ensure_future(coro)
        done, _ = await asyncio.wait({task, self._abort}, return_when=asyncio.FIRST_COMPLETED)
        if task in done:
            task.result()
            return
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, FlightError):
            pass
        raise self._abort.result()

    async def _land_after_signal(self, message: str) -> str:
        """Ctrl-C / SIGTERM: if flying, ask the autopilot to Land and wait until it has disarmed."""
        core = self.core
        if core is None or self.autopilot is None or not self.armed:
            return message.replace(": landing", ": stopped (not flying)")
        self._abort = asyncio.get_running_loop().create_future()   # a second signal aborts the wait
        self.say("offboard: interrupted in flight: commanding Land and waiting for the vehicle to disarm "
                 "(Ctrl-C again to leave at once)")
        try:
            await self._race(self._autopilot_land("landing after interrupt"))
        except FlightError as exc:
            return f"{message}: {exc}"
        return message.replace(": landing", ": landed by the autopilot and disarmed")
