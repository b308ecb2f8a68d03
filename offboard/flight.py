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
from .flight_core import (AP_TAKEOFF, APPROACH, DONE, EXIT_FAILED, EXIT_HANDOVER, EXIT_OK, EXIT_SIGINT,
                          EXIT_SIGTERM, FLYING, HANDOVER, LAND, PRESTREAM, STREAMING, TAKEOFF,
                          TRACK, FlightCore, FlightPlan, LatencyEstimator, StateAssembler, StateCheck, TickResult)
from .flightlog import (NUMERIC_COLUMNS, T_D_HAT, T_D_TRUE, T_POS, T_REF, T_T, T_YAW, T_YAW_REF, TRACK_COLUMNS,
                        FlightLog, tick_scalars, tick_values, warm_up)
from .frames import quat_to_euler, quat_to_euler_tuple
from .link.autopilots import Autopilot, ArduPilot, AP_GUIDED, AP_GUIDED_NOGPS, GUID_OPTIONS_THRUST_BIT, \
    SetpointEncoder, detect, hover_thrust_param, landed_state_name, result_name, takeoff_command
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
    landing: dict = field(default_factory=dict)    # after disarm: tilt_deg, upright, landed_state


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
        self.encoder: Optional[SetpointEncoder] = None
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
        self._guid_options_orig: Optional[int] = None  # ArduPilot GUID_OPTIONS before we changed it (restored)
        self._land_requested = False                   # the autopilot was asked to Land (after a failure too)
        self._we_armed = False                         # we armed the vehicle (so we land it on a failure)
        self.landing: dict = {}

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
        delay and the law's prediction horizon (loop.prediction_s > 0) follow the estimate."""
        est = self.latency.reply(m.tc1, m.ts1)
        if est is not None and self.ms.latency.observer_compensation:
            obs = getattr(self.controller, "observer", None)
            if obs is not None:
                obs.input_delay_s = est
            set_latency = getattr(self.controller, "set_link_latency", None)
            if set_latency is not None:
                set_latency(est)                 # the law's prediction covers the link too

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
            self.encoder = SetpointEncoder(ap, self.target)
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
        self._send_tick(res.setpoint, t_s)

    def _send_tick(self, setpoint, t_s: float):
        """Queued commands, then the tick's setpoint, stamped with the sample time t_s (the lockstep answer is the
        last message of a tick); the message sent, or None."""
        if self._outbox:
            for msg in self._outbox:
                self.link.send(msg)
            self._outbox.clear()
        if setpoint is None:
            return None
        message = self.encoder.encode(setpoint, round(t_s * 1000))
        self.link.send(message)
        self._answer = message
        return message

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
        if res.setpoint is not None and self._timesync_period is not None and (
                self._timesync_next is None or t_s >= self._timesync_next - 1e-9) and core.phase in STREAMING:
            # a latency probe stamped with this sample's time, sent before the answer (a lockstep autopilot
            # reads it at the same instant of its time as the setpoint)
            self._timesync_next = t_s + self._timesync_period
            self._outbox.append(mavlink.MAVLink_timesync_message(0, self.latency.request(t_s)))
        message = self._send_tick(res.setpoint, t_s)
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
            dist_torque_frd_n_m=self._dist_t, setpoint=_NAN11 if res.setpoint is None else res.setpoint.columns(),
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
        self.core = FlightCore(self.mission, self.controller, self.plan, self.hover_thrust)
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
        if ms.hover_thrust is None:
            await self._hover_thrust_from_autopilot()

    async def _hover_thrust_from_autopilot(self) -> None:
        """The mission sets no hover thrust: take the autopilot's (MPC_THR_HOVER / MOT_THST_HOVER); without an
        answer (or a value outside 0.05..0.9) keep the vehicle file's and say so."""
        name = hover_thrust_param(self.autopilot)
        try:
            value = float(await self.read_param(name))
        except FlightError:
            self.say(f"offboard: warning: the autopilot did not answer {name}; hover thrust {self.hover_thrust:.3f} "
                     f"from the vehicle file")
            return
        if not (math.isfinite(value) and 0.05 <= value <= 0.9):
            self.say(f"offboard: warning: {name} = {value:g} is outside 0.05..0.9; hover thrust "
                     f"{self.hover_thrust:.3f} from the vehicle file")
            return
        from .build import mission_controller
        self.hover_thrust = value
        self.controller = mission_controller(self.mission, value)
        self.core.controller, self.core.hover_thrust = self.controller, value
        self.say(f"offboard: hover thrust {value:.3f} from the autopilot's {name}")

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
        self._preflight_check(self.last_state)
        self.say(f"offboard: streaming setpoints; switching to {ap.offboard_mode_name}")
        await self.command(ap.set_offboard(), f"switching to {ap.offboard_mode_name}")
        await self.wait_heartbeat(lambda m: ap.in_offboard(m.custom_mode), f"switching to {ap.offboard_mode_name}",
                                  ms.timeouts.mode_s)
        self.offboard_seen = True
        ap_takeoff = isinstance(ap, ArduPilot) and ms.ardupilot.takeoff == "autopilot"
        if ap_takeoff:
            core.enter(AP_TAKEOFF, self.last_state.t_s)     # no attitude setpoints from now until in the air
        await self._arm()
        st = self.last_state
        self.controller.reset()
        yaw = float(quat_to_euler(st.quaternion)[2])
        if ap_takeoff:
            home = st.position_ned_m.copy()
            st = await self._autopilot_takeoff(home)
            self.controller.reset()
            self.plan.start_takeoff(st.position_ned_m, float(quat_to_euler(st.quaternion)[2]), home_ned=home)
        else:
            self.plan.start_takeoff(st.position_ned_m, yaw)
        took_off, tracked = self._phase_event(TAKEOFF), self._phase_event(TRACK)
        core.enter(TAKEOFF, st.t_s)
        self.say(f"offboard: {'in the air' if ap_takeoff else 'armed'}; taking off to the trajectory start "
                 f"({self.plan.takeoff_s:.1f} s)")
        await took_off
        self.say(f"offboard: tracking the trajectory for {ms.duration_s:g} s")
        await tracked
        await self._land()

    async def _land(self) -> None:
        """After tracking: the mission's landing.mode; every timeout on the way down asks the autopilot to Land."""
        ms, core = self.ms, self.core
        mode = ms.landing.mode
        if mode == "autopilot":
            self.say("offboard: tracking done; handing over to the autopilot's Land")
            await self._autopilot_land("landing")
            return
        limit = ms.landing.timeout_s
        if mode == "descend_then_autopilot":
            approached = self._phase_event(APPROACH)
            self.say(f"offboard: tracking done; descending to {ms.landing.approach_height_m:g} m, then the "
                     f"autopilot's Land")
            try:
                await asyncio.wait_for(approached, limit)
            except asyncio.TimeoutError:
                self.say(f"offboard: the descent did not reach {ms.landing.approach_height_m:g} m within {limit:g} s")
            await self._autopilot_land("landing")
            return
        landed = self._phase_event(LAND)
        self.say("offboard: tracking done; descending until the autopilot reports the vehicle on the ground")
        try:
            await asyncio.wait_for(landed, limit)
        except asyncio.TimeoutError:
            self.say(f"offboard: the autopilot did not report the vehicle on the ground within {limit:g} s "
                     f"(landed state {landed_state_name(core.landed_state)}); handing over to its Land")
            await self._autopilot_land("landing")
            return
        self.say("offboard: the autopilot reports the vehicle on the ground; disarming")
        try:
            await self._disarm_on_ground()
        except FlightError as exc:
            self.say(f"offboard: {exc}; handing over to the autopilot's Land")
            await self._autopilot_land("landing")
            return
        core.enter(DONE, self.last_state.t_s)

    def _preflight_check(self, st: VehicleState) -> None:
        """Before arming: the vehicle must stand level and still (a tipped-over vehicle must never be armed)."""
        to = self.ms.takeoff
        tilt = _tilt_deg(st.quaternion)
        speed = float(np.linalg.norm(st.velocity_ned_m_s))
        rate = math.degrees(float(np.max(np.abs(st.rates_frd_rad_s))))
        if tilt > to.level_tilt_deg:
            raise FlightError(f"not arming: the vehicle is not level (tilt {tilt:.1f} deg, limit "
                              f"takeoff.level_tilt_deg {to.level_tilt_deg:g}); set it upright on level ground "
                              f"(a simulator: restart it)")
        if speed > to.still_speed_m_s or rate > to.still_rate_deg_s:
            raise FlightError(f"not arming: the vehicle is not still (speed {speed:.2f} m/s, body rate {rate:.1f} "
                              f"deg/s; limits takeoff.still_speed_m_s {to.still_speed_m_s:g}, "
                              f"takeoff.still_rate_deg_s {to.still_rate_deg_s:g})")

    async def _arm(self) -> None:
        """Arm; a refusal names the autopilot's reason (and what to do about ArduPilot's internal errors)."""
        try:
            await self.command(self.autopilot.arm(), "arming")
        except FlightError as exc:
            text = str(exc)
            if "internal error" in text.lower():
                text += ("; ArduPilot's internal errors (0x100000 flow_of_ctrl: left by an earlier thrust-driven "
                         "take-off in GUIDED on 4.5.x) clear only when the autopilot reboots: reboot it, and keep "
                         "ardupilot.takeoff: autopilot so it does not recur")
            elif "(" not in text:
                text += " (no reason given: see the autopilot's pre-arm messages, e.g. in QGroundControl)"
            raise FlightError(text) from None
        self._we_armed = True       # from the request on: a lost ACK may still have armed it
        await self.wait_heartbeat(lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "arming",
                                  self.ms.timeouts.mode_s)

    async def _autopilot_takeoff(self, home_ned: np.ndarray) -> VehicleState:
        """ArduPilot: NAV_TAKEOFF in GUIDED to the trajectory's start altitude; returns the state once the
        vehicle is there and has stopped climbing (our attitude control takes over from it)."""
        ms = self.ms
        start = self.plan.trajectory.sample_tuple(0.0)[0]
        alt = max(-float(start[2]), ms.takeoff.liftoff_height_m * 2.0)
        self.say(f"offboard: armed; the autopilot takes off to {alt:.2f} m")
        await self.command(takeoff_command(alt), "take-off (NAV_TAKEOFF)")
        limit = ms.timeouts.mode_s + alt / 0.3 + 10.0
        t_end = time.monotonic() + limit
        while time.monotonic() < t_end:
            st = self.last_state
            height = float(home_ned[2] - st.position_ned_m[2])
            if height >= alt - 0.1 and abs(float(st.velocity_ned_m_s[2])) < 0.15:
                return st
            await asyncio.sleep(0.05)
        raise FlightError(f"take-off: the autopilot did not reach {alt:.2f} m within {limit:.0f} s "
                          f"(height {float(home_ned[2] - self.last_state.position_ned_m[2]):.2f} m)")

    async def _disarm_on_ground(self) -> None:
        """The autopilot's land detector says ON_GROUND (idle thrust is streaming): disarm; a refusal is retried
        until landing.timeout_s. The autopilot may disarm by itself first (PX4 COM_DISARM_LAND)."""
        ms = self.ms
        deadline = time.monotonic() + ms.landing.timeout_s
        last_exc: Optional[FlightError] = None
        while time.monotonic() < deadline:
            if not self.armed:
                return
            try:
                await self.command(self.autopilot.disarm(), "disarming")
                await self.wait_heartbeat(lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                          "disarming", ms.timeouts.mode_s)
                return
            except FlightError as exc:
                last_exc = exc
                await asyncio.sleep(0.5)
        raise last_exc or FlightError(f"disarming: not confirmed within {ms.landing.timeout_s:g} s")

    async def _ardupilot_guid_options(self) -> None:
        value = int(await self.read_param("GUID_OPTIONS"))
        if value & GUID_OPTIONS_THRUST_BIT:
            return
        if not self.ms.ardupilot.set_guid_options:
            raise FlightError(f"ArduPilot GUID_OPTIONS = {value} lacks bit 3 (8): SET_ATTITUDE_TARGET thrust would be "
                              f"read as a climb rate; set GUID_OPTIONS to {value | 8} or ardupilot.set_guid_options: "
                              f"true")
        new = await self.write_param("GUID_OPTIONS", value | GUID_OPTIONS_THRUST_BIT, mavlink.MAV_PARAM_TYPE_INT32)
        self._guid_options_orig = value
        if not int(new) & GUID_OPTIONS_THRUST_BIT:
            raise FlightError(f"ArduPilot refused GUID_OPTIONS = {value | 8} (reads back {int(new)})")
        self.say(f"offboard: set GUID_OPTIONS = {int(new)} (thrust-as-thrust; restored to {value} at the end)")

    async def _restore_guid_options(self) -> None:
        """Put GUID_OPTIONS back as we found it, unless the vehicle is still armed in GUIDED (there the bit
        decides what the thrust field means)."""
        orig = self._guid_options_orig
        if orig is None or self.autopilot is None:
            return
        if self.armed and self.autopilot.in_offboard(self.custom_mode):
            self.say(f"offboard: warning: GUID_OPTIONS left at {orig | 8} (still armed in GUIDED); set it back to "
                     f"{orig} after landing")
            return
        try:
            back = await self.write_param("GUID_OPTIONS", orig, mavlink.MAV_PARAM_TYPE_INT32)
        except FlightError as exc:
            self.say(f"offboard: warning: GUID_OPTIONS not restored to {orig}: {exc}")
            return
        self._guid_options_orig = None
        self.say(f"offboard: GUID_OPTIONS restored to {int(back)}")

    async def _autopilot_land(self, what: str) -> None:
        """Stop streaming, command Land, wait (logging) until disarmed."""
        core = self.core
        core.enter(HANDOVER, self.last_state.t_s if self.last_state else 0.0)
        self.controller.reset()
        self._land_requested = True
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
                elif self.armed and self._we_armed:
                    message = await self._land_after_failure(message)
            except Exception as exc:      # a bug: still hand over (asking for Land in the air) and close the log
                code, message = EXIT_FAILED, f"internal error: {exc!r}"
                import traceback
                traceback.print_exc()
                if self.armed and self._we_armed:
                    message = await self._land_after_failure(message)
                else:
                    self._handover(message, EXIT_FAILED)
            if self._we_armed and not self.armed and self.last_state is not None:
                code, message = await self._after_disarm(code, message)
            if self._guid_options_orig is not None:
                await self._restore_guid_options()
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
        return FlightResult(code, message, series, link, self.log_path, self.log.rows if self.log else 0,
                            self.landing)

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

    async def _land_after_failure(self, message: str) -> str:
        """A step failed while armed: stop our setpoints, ask the autopilot to Land (once) and wait until it has
        disarmed (landing.timeout_s); the message then says what happened."""
        core = self.core
        if core is not None and core.phase not in (HANDOVER, DONE):
            core.enter(HANDOVER, self.last_state.t_s if self.last_state else 0.0)
            self._outbox.clear()
            self.controller.reset()
            if self.last_state is not None:
                self._log_row(self.last_state, TickResult(), event=f"handover: {message}")
        if self.autopilot is None:
            return message
        if not self._land_requested:
            self._land_requested = True
            self.say(f"offboard: {message}; asking the autopilot to Land")
            try:
                await self.command(self.autopilot.set_land(), "switching to Land")
            except FlightError as exc:
                self.say(f"offboard: {exc}")
        limit = self.ms.landing.timeout_s
        t_end = time.monotonic() + limit
        while self.armed and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
        mode = self.autopilot.mode_name(self.custom_mode)
        if self.armed:
            return f"{message}; the vehicle is still armed in {mode} after {limit:g} s"
        return f"{message}; then the autopilot ({mode}) landed and disarmed the vehicle"

    async def _after_disarm(self, code: int, message: str) -> tuple[int, str]:
        """Disarmed: the attitude a moment later (fresh state samples) goes into `landing`; a vehicle that is not
        upright turns a success into a failure, and the message says so."""
        await asyncio.sleep(0.5)
        st = self.last_state
        tilt = _tilt_deg(st.quaternion)
        limit = self.ms.landing.upright_tilt_deg
        ls = self.core.landed_state
        self.landing = {"tilt_deg": round(tilt, 2), "upright": tilt <= limit, "upright_limit_deg": limit,
                        "landed_state": landed_state_name(ls)}
        self.say(f"offboard: after disarm: tilt {tilt:.1f} deg ({'upright' if tilt <= limit else 'NOT UPRIGHT'}), "
                 f"landed state {landed_state_name(ls)}")
        if tilt > limit:
            message = f"{message}; but the vehicle is not upright after disarm: tilt {tilt:.0f} deg (limit {limit:g})"
            if code == EXIT_OK:
                code = EXIT_FAILED
        return code, message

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


def _tilt_deg(q) -> float:
    """Angle between body z and world z (deg) of a unit quaternion (w, x, y, z)."""
    _, x, y, _ = (float(v) for v in q)
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))
