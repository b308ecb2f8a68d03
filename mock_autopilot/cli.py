"""`mock-autopilot`: a PX4-compatible (or ArduPilot Copter) SITL on UDP MAVLink. See server.py and clock.py.

    mock-autopilot [--vehicle configs/vehicles/x500.yaml] [--scenario FILE] [--autopilot px4|ardupilot]
                   [--bind 127.0.0.1:14580] [--remote 127.0.0.1:14540 | --no-remote]
                   [--speed FACTOR | --lockstep [--lockstep-grace S] [--lockstep-idle-speed F]]
                   [--seed N] [--prearm-fail REASON]

Prints 'mock-autopilot: listening on HOST:PORT' when bound (use --bind HOST:0 for a free port), runs until
SIGINT / SIGTERM, prints a one-line intake summary and exits 0. A bad argument or config file: one line, exit 2.
"""
from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys

USAGE_EXIT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:                  # one line, exit 2
        print(f"mock-autopilot: error: {message}", file=sys.stderr)
        raise SystemExit(USAGE_EXIT)


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: port must be an integer 0..65535") from None
    if not 0 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: port must be an integer 0..65535")
    return host, p


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= v < 2 ** 32:
        raise argparse.ArgumentTypeError(f"{text!r} must be in 0..4294967295")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mock-autopilot", description="PX4-compatible mock autopilot (SITL) over UDP MAVLink")
    p.add_argument("--vehicle", help="vehicle file (default configs/vehicles/x500.yaml)")
    p.add_argument("--scenario", help="scenario file: its vehicle, disturbance and seed are used")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--bind", type=_address, default=("127.0.0.1", 14580), metavar="HOST:PORT")
    p.add_argument("--remote", type=_address, default=("127.0.0.1", 14540), metavar="HOST:PORT",
                   help="always send to this address too (PX4 SITL: 14540)")
    p.add_argument("--no-remote", action="store_true", help="only answer peers that sent something")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument("--speed", type=_positive, default=1.0, metavar="FACTOR",
                        help="simulated seconds per wall second (default 1)")
    timing.add_argument("--lockstep", action="store_true", help="advance only as the peer answers samples")
    p.add_argument("--lockstep-grace", type=_positive, default=0.3, metavar="S",
                   help="wall seconds to wait for an answer before running free (default 0.3)")
    p.add_argument("--lockstep-idle-speed", type=_positive, default=1.0, metavar="F",
                   help="speed factor while no peer answers (default 1)")
    p.add_argument("--seed", type=_seed, default=None, help="seed of the disturbances (default: scenario's, 1)")
    p.add_argument("--prearm-fail", metavar="REASON", default=None,
                   help="make the pre-arm check fail with this reason (param MOCK_PREARM_FAIL=0 clears it)")
    return p


def options_from_args(argv: list[str] | None = None):
    from .server import MockOptions
    a = build_parser().parse_args(argv)
    return MockOptions(vehicle_path=a.vehicle, scenario_path=a.scenario, autopilot=a.autopilot, bind=a.bind,
                       remote=None if a.no_remote else a.remote, speed=a.speed, lockstep=a.lockstep,
                       lockstep_grace_s=a.lockstep_grace, lockstep_idle_speed=a.lockstep_idle_speed,
                       seed=a.seed, prearm_fail=a.prearm_fail, announce=True)


async def _main_async(options) -> int:
    from .server import MockAutopilot
    mock = MockAutopilot(options)
    try:
        await mock.start()
    except OSError as exc:
        print(f"mock-autopilot: error: cannot bind {options.bind[0]}:{options.bind[1]}: {exc.strerror or exc}",
              file=sys.stderr)
        return USAGE_EXIT
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):
            pass
    try:
        await stop.wait()
    finally:
        await mock.stop()
    print(f"mock-autopilot: stopped at t={mock.t_s:.3f} s (simulated); {mock.stats.summary()}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    from offboard.config import ConfigError
    try:
        options = options_from_args(argv)
        from .server import MockAutopilot   # noqa: F401  (import errors surface here, not mid-run)
        return asyncio.run(_main_async(options))
    except ConfigError as exc:
        print(f"mock-autopilot: error: {exc}", file=sys.stderr)
        return USAGE_EXIT
    except ValueError as exc:
        print(f"mock-autopilot: error: {exc}", file=sys.stderr)
        return USAGE_EXIT
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
