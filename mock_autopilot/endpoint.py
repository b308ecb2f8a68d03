"""The narrow interface between the mock's UDP endpoint and the two parts that speak MAVLink for it.

server.py owns the socket, the fault layer, lockstep packetising, the simulation loop and simulated time. What it
receives goes to intake.py (parsing, commands, setpoints, parameters); what it sends is packed by streams.py
(the telemetry table and its messages). Neither imports server.py: both get one `Endpoint`, built by the server,
with exactly what they use of it: the simulated clock, the ways to send (a message, a message's fields, a text),
the lockstep gate and the packetising hooks a state sample needs, and the vehicle and commander state they read.
A test builds its own (tests/unit/test_mock_intake_streams.py: datagrams in, what is sent collected, no sockets).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from .clock import LockstepGate, SimClock
from .commander import Commander
from .personality import Personality

if TYPE_CHECKING:
    from .plant import Plant


def _nothing(*_args: Any) -> None:
    return None


def _no_batch() -> bool:
    return False


@dataclass(frozen=True, eq=False)
class Endpoint:
    """What intake.py and streams.py need of the endpoint (server.py builds it; a test builds its own)."""
    clock: SimClock                               # simulated time, advanced by the endpoint
    dialect: Any                                  # the pymavlink dialect module (common, or ardupilotmega)
    mav: Any                                      # its MAVLink object: the *_encode packers, sysid, compid, seq
    send: Callable[[Any], None]                   # pack a message and send it to every peer (or into the batch)
    send_fields: Callable[..., None]              # (msg id, fields, sample_ms=None): the same without the object
    statustext: Callable[[int, str], None]        # (severity, text): a STATUSTEXT now (chunked past 50 characters)
    flush_texts: Callable[[], None]               # send what the commander's outbox holds
    add_peer: Callable[[tuple], None]             # also send everything to this address (it sent a valid packet)
    plant: "Plant"                                # the simulated vehicle (state read by the streams)
    commander: Commander                          # modes, arming, setpoints, parameters, battery, landed state
    personality: Personality                      # PX4 or ArduPilot: mode encoding, autopilot type
    home: tuple[float, float, float]              # home latitude deg, longitude deg, altitude m AMSL
    sysid: int = 1
    compid: int = 1
    seed: int = 1                                 # the mock's seed (the estimator model's noise)
    announce: bool = False                        # also print signing rejections on stdout
    gate: LockstepGate | None = None              # lockstep: the gate a setpoint's timestamp answers
    answered: Callable[[], None] = _nothing       # the gate was just released by an answer
    open_batch: Callable[[], bool] = _no_batch    # lockstep packetising: collect sends into one datagram
    close_batch: Callable[[bool], None] = _nothing    # (what open_batch returned): send the collected datagram
    sample_closed: Callable[[], None] = _nothing  # the sample just packed closes its step run's datagram
