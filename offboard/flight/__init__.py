"""The flight program, split by role (as MAVSDK splits a vehicle into plugins):

    core.py        the pure flight logic: state assembly and checks, limits, the plan, one control tick that
                   returns a wire-neutral Setpoint (link/autopilots.SetpointEncoder encodes it)
    telemetry.py   what the autopilot says: message dispatch, state samples (fresh, plausible), TIMESYNC latency,
                   HEARTBEAT mode / armed and the landed state
    protocol.py    COMMAND_LONG -> COMMAND_ACK and parameters, with retries; waits for HEARTBEAT evidence
    stream.py      the offboard setpoint stream: one tick per state sample, encoded and sent at once
    supervisor.py  hand-over to the autopilot, the watchdog, signals, our HEARTBEAT, landing after a failure
    mission.py     the mission script: connect, check, arm, take off, track, land, disarm
    runner.py      FlightRunner: these parts over one MavlinkLink, the flight log (flightlog.FlightRecorder)

Only core.py is free of asyncio; none of them opens a socket but the runner's link.
"""
from .core import FlightError
from .runner import FlightResult, FlightRunner

__all__ = ["FlightError", "FlightResult", "FlightRunner"]
