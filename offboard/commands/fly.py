"""`offboard fly MISSION.yaml [--connect URL] [--log PATH] [--dry-run]`: fly a mission on PX4 / ArduPilot.

Exit codes: 0 flown, landed and disarmed; 1 a step failed or the autopilot refused (message names the ACK result
and STATUSTEXT); 2 bad mission file or URL; 3 control handed to the autopilot (pilot mode change, telemetry loss,
safety limit); 130 / 143 interrupted (SIGINT / SIGTERM; the vehicle was told to Land first).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Optional

from .. import aio
from ..build import build_controller, build_trajectory, check_feasible
from ..config import ConfigError, resolve_path
from ..flight import FlightResult, FlightRunner
from ..link.transport import LinkError, parse_url
from ..report import metrics, table
from ..settings import Mission, load_mission


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a mission on PX4 / ArduPilot (SITL or real) over MAVLink")
    p.add_argument("mission", help="mission file, e.g. configs/missions/spiral.yaml")
    p.add_argument("--connect", metavar="URL", help="udpin://0.0.0.0:14540 (default: the mission's), "
                   "udpout://HOST:PORT or serial:///dev/ttyACM0:921600")
    p.add_argument("--log", metavar="PATH", help="flight log CSV (default: the mission's log_path)")
    p.add_argument("--json", metavar="PATH", help="write the tracking metrics as JSON")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key (64 hex characters, chmod 600); "
                   "overrides the mission's signing_key. Sign everything we send, refuse unsigned / badly signed / "
                   "replayed messages except the mission's signing_allow_unsigned")
    p.add_argument("--dry-run", action="store_true", help="check the mission and print the plan; do not connect")
    p.set_defaults(func=run)


def prepare(mission: Mission):
    """(controller, trajectory, hover thrust) for a mission; ConfigError if infeasible."""
    ms = mission.file
    traj = build_trajectory(ms.trajectory, mission.path, ms.duration_s)
    check_feasible(traj, ms.trajectory, mission.vehicle, mission.controller, ms.duration_s, mission.path)
    law_output = "torque" if ms.output == "torque" else "attitude"
    hover = ms.hover_thrust if ms.hover_thrust is not None else mission.vehicle.hover_thrust
    ctrl = build_controller(mission.vehicle, mission.controller, ms.law, law_output, hover_thrust=hover)
    return ctrl, traj, hover


def load_signing(mission: Mission, key_path: Optional[str] = None):
    """The mission's signing (--signing-key FILE overrides `signing_key`), or None; SigningKeyError (one line)
    for a key file that is unreadable, malformed or readable by others."""
    from ..mavsign import Signing
    path = key_path or (str(resolve_path(mission.path, mission.file.signing_key)) if mission.file.signing_key
                        else None)
    if path is None:
        return None
    return Signing.from_file(path, allow_unsigned=mission.file.signing_allow_unsigned)


def fly(mission: Mission, connect: Optional[str] = None, log_path: Optional[str] = None,
        say: Callable[[str], None] = print, install_signals: bool = True,
        latency_ns: Optional[list] = None, signing=None) -> FlightResult:
    """Fly a loaded mission in a new event loop (blocking)."""
    return aio.run(fly_async(mission, connect, log_path, say, install_signals, latency_ns, signing))


async def fly_async(mission: Mission, connect: Optional[str] = None, log_path: Optional[str] = None,
                    say: Callable[[str], None] = print, install_signals: bool = True,
                    latency_ns: Optional[list] = None, signing=None) -> FlightResult:
    """Fly a loaded mission; `signing` an offboard.mavsign.Signing (None: unsigned)."""
    ctrl, traj, hover = prepare(mission)
    runner = FlightRunner(mission, ctrl, traj, connect or mission.file.connect, log_path or mission.file.log_path,
                          hover, say=say, install_signals=install_signals, latency_ns=latency_ns, signing=signing)
    return await runner.run()


def summary(result: FlightResult) -> Optional[dict]:
    """The metrics of the tracked part (same keys as `offboard sim --json`) plus `link` counters."""
    if result.series is None or len(result.series.t_s) < 2:
        return None
    m = metrics(result.series)
    m["link"] = dict(result.link)
    return m


def link_line(link: dict) -> str:
    """One line of link statistics for the summary."""
    if not link:
        return "link: no statistics"
    return (f"link: received {link['rx_messages']} messages in {link['rx_datagrams']} datagrams; dropped: "
            f"{link['rx_bad']} malformed, {link['rx_foreign']} foreign, {link['rx_unknown']} unknown id, "
            f"{link['rx_rejected']} refused by signing ({link['rx_unsigned']} unsigned, {link['rx_bad_signature']} "
            f"bad signature, {link['rx_replay']} replayed); state samples: {link.get('bad_samples', 0)} bad, "
            f"{link.get('stale_samples', 0)} duplicated/late; sent {link['tx_messages']} ({link['tx_errors']} "
            f"failed)")


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    connect = args.connect or mission.file.connect
    try:
        parse_url(connect)
    except LinkError as exc:
        raise ConfigError(f"--connect: {exc}") from None
    ctrl, traj, hover = prepare(mission)
    ms = mission.file
    from ..mavsign import SigningKeyError
    try:
        signing = load_signing(mission, args.signing_key)
    except SigningKeyError as exc:
        raise ConfigError(f"--signing-key: {exc}" if args.signing_key else str(exc)) from None
    if args.dry_run:
        start = traj.sample(0.0).position_ned_m
        print(f"mission {args.mission}: {ms.law} {ms.output} output at {ms.loop_rate_hz:g} Hz, "
              f"{ms.trajectory.type} for {ms.duration_s:g} s starting at NED {start.round(2).tolist()} m from the "
              f"take-off point; vehicle {mission.vehicle.name}, hover thrust {hover:.3f}; connect {connect}; "
              f"log {args.log or ms.log_path}; signing {'on' if signing is not None else 'off'}")
        print("dry run: mission is valid; not connecting")
        return 0
    result = fly(mission, connect, args.log, say=lambda s: print(s, flush=True), signing=signing)
    m = summary(result)
    if m is not None:
        print(table([m]))
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(m, indent=2) + "\n")
    print(link_line(result.link))
    if result.rows:
        print(f"log: {result.log_path} ({result.rows} rows)")
    stream = sys.stdout if result.code == 0 else sys.stderr
    print(f"offboard: {result.message}", file=stream)
    return result.code
