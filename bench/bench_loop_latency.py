"""Offboard loop latency: state datagram received -> setpoint datagram sent, at 250 Hz (prints, writes JSON).

`mock-autopilot --speed 1` runs in its own process (real time, physics 1 kHz); `offboard fly` logic runs here
with a hover mission at loop_rate_hz 250 (SET_MESSAGE_INTERVAL LOCAL_POSITION_NED = 4 ms). For every state
sample that completes (LOCAL_POSITION_NED after ATTITUDE_QUATERNION), the time from that datagram's arrival in
`datagram_received` to the return of `sendto` of the answering setpoint is recorded (perf_counter_ns): parse,
state assembly, controller (SMC+DO), allocation, pack, send. Missed ticks: sample periods during streaming with
no answered sample (gaps in the answered samples' time_boot_ms beyond one 4 ms period), i.e. samples lost or
not answered.

    python bench/bench_loop_latency.py [--duration-s 20] [--output attitude]

Writes bench/results_loop.json. Never gated in CI; numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)

from offboard import aio  # noqa: E402
from offboard.commands.fly import fly_async  # noqa: E402
from offboard.flightlog import read_log  # noqa: E402
from offboard.settings import load_mission  # noqa: E402

RATE_HZ = 250.0


def mission_file(tmp: Path, duration_s: float, output: str) -> Path:
    doc = {
        "vehicle": str(ROOT / "configs" / "vehicles" / "x500.yaml"),
        "controller": str(ROOT / "configs" / "controllers" / "paper_smc.yaml"),
        "law": "smc_do", "output": output, "loop_rate_hz": RATE_HZ, "duration_s": duration_s,
        "log_path": str(tmp / "bench.csv"),
        "trajectory": {"type": "helix", "radius_m": 1.0, "omega_rad_s": 0.5, "altitude_m": 1.5,
                       "climb_rate_m_s": 0.0, "yaw_mode": "fixed"},
        "takeoff": {"settle_s": 0.5},
    }
    p = tmp / "bench_mission.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def start_mock() -> tuple[subprocess.Popen, int]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "mock_autopilot.cli", "--speed", "1", "--bind", "127.0.0.1:0",
                             "--no-remote"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    if "listening on" not in line:
        proc.kill()
        raise SystemExit(f"bench: the mock did not start: {line!r} {proc.stderr.read()}")
    return proc, int(line.rsplit(":", 1)[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=20.0, help="tracking time at 250 Hz (default 20 s)")
    ap.add_argument("--output", choices=("attitude", "rates", "torque"), default="attitude")
    ap.add_argument("--json", default=str(ROOT / "bench" / "results_loop.json"))
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-loop-"))
    mission = load_mission(mission_file(tmp, args.duration_s, args.output))
    proc, port = start_mock()
    latency: list[int] = []
    try:
        t0 = time.monotonic()
        res = aio.run(fly_async(mission, connect=f"udpout://127.0.0.1:{port}", say=lambda s: None,
                                install_signals=False, latency_ns=latency))   # the program's event loop
        wall = time.monotonic() - t0
    finally:
        proc.terminate()
        proc.wait(5)
    if res.code != 0:
        print(f"bench: flight failed: {res.message}")
        return 1
    cols, phases, _ = read_log(res.log_path)
    streaming = np.array([p in ("prestream", "takeoff", "track", "land", "touchdown") for p in phases])
    t_ms = cols["time_boot_ms"][streaming]
    period_ms = 1000.0 / RATE_HZ
    gaps = np.diff(t_ms)
    missed = int(np.sum(np.maximum(np.round(gaps / period_ms) - 1, 0)))
    lat_us = np.asarray(latency, dtype=float) / 1e3
    result = {
        "what": "state datagram received -> setpoint datagram sent, offboard loop over loopback UDP, "
                "real-time mock in its own process",
        "rate_hz": RATE_HZ, "output": args.output, "controller": "smc_do",
        "ticks": int(len(lat_us)), "flight_wall_s": round(wall, 2),
        "latency_median_ms": round(float(np.median(lat_us)) / 1e3, 4),
        "latency_p99_ms": round(float(np.percentile(lat_us, 99)) / 1e3, 4),
        "latency_max_ms": round(float(lat_us.max()) / 1e3, 4),
        "missed_ticks": missed,
        "sample_periods": int(round((t_ms[-1] - t_ms[0]) / period_ms)) if len(t_ms) > 1 else 0,
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    for k, v in result.items():
        print(f"{k:>20}: {v}")
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
