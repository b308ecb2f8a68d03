"""Benchmark of the mock autopilot (prints numbers, writes bench/results_mock.json; never gated in CI).

1. Lockstep speed-up: `mock-autopilot --lockstep` in its own process, a minimal pymavlink peer here answering every
   state sample at 250 Hz (SET_MESSAGE_INTERVAL LOCAL_POSITION_NED 4000 us) for a 30 s flight (arm, offboard
   climb, hover), physics at 1 kHz: simulated seconds per wall second. Also with the peer turning off the streams
   it does not read, and with mock and peer in one process.
2. CPU per simulated second at --speed 1: the mock alone in its own process, hovering in Hold after a takeoff,
   default onboard streams sent to a UDP sink; CPU from /proc/PID/stat (user + system).
3. Micro numbers: one physics step; packing and parsing each hot message (the ones of a lockstep tick) with
   pymavlink and with the lean codec (offboard/mavcodec.py), and one state-sample datagram.
The lockstep runs also count the datagrams the peer received per state sample.

    python bench/bench_mock.py [--flight-s 30] [--cpu-wall-s 10]
"""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)

from pymavlink.dialects.v20 import common as mav  # noqa: E402

SAMPLE_US = 4000


class _Peer(asyncio.DatagramProtocol):
    def __init__(self, n_samples: int, hover: float, disable: tuple = ()) -> None:
        self.disable = disable
        self.mav = mav.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.n = n_samples
        self.hover = hover
        self.k = 0
        self.last = None
        self.target = None
        self.transport = None
        self.done = asyncio.get_running_loop().create_future()
        self.first_wall = None
        self.datagrams = 0
        self.datagrams_at_first = 0

    def connection_made(self, transport) -> None:
        self.transport = transport

    def send(self, msg) -> None:
        self.transport.sendto(msg.pack(self.mav), self.target)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def datagram_received(self, data, addr) -> None:
        self.datagrams += 1
        for m in self.mav.parse_buffer(data) or ():
            if m.get_msgId() != mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED or m.time_boot_ms == self.last:
                continue
            self.last = m.time_boot_ms
            k = self.k
            self.k += 1
            if k == 0:
                self.first_wall = time.perf_counter()
                self.datagrams_at_first = self.datagrams
                self.send(self.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, SAMPLE_US,
                                                       0, 0, 0, 0, 0))
                for msg_id in self.disable:
                    self.send(self.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1,
                                                           0, 0, 0, 0, 0))
            elif k == 20:
                self.send(self.mav.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
            elif k == 25:
                self.send(self.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                                       0, 0, 0, 0, 0, 0))
            thrust = 0.2 if k < 30 else (0.7 if k < 300 else self.hover)
            self.send(self.mav.set_attitude_target_encode(m.time_boot_ms, 1, 1, 7, (1.0, 0.0, 0.0, 0.0),
                                                          0.0, 0.0, 0.0, thrust))
            if k >= self.n and not self.done.done():
                self.done.set_result(time.perf_counter())


LEAN = (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_DEBUG_VECT,
        mav.MAVLINK_MSG_ID_ALTITUDE)


async def _lockstep_peer(address, n: int, hover: float, disable: tuple = ()) -> tuple[float, float, float]:
    """(wall s, simulated s, datagrams received per state sample)."""
    loop = asyncio.get_running_loop()
    peer = _Peer(n, hover, disable)
    await loop.create_datagram_endpoint(lambda: peer, local_addr=("127.0.0.1", 0))
    peer.target = address
    peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    t_end = await asyncio.wait_for(peer.done, 600)
    peer.transport.close()
    return t_end - peer.first_wall, peer.last / 1000.0, (peer.datagrams - peer.datagrams_at_first) / max(1, peer.k)


async def bench_lockstep_subprocess(flight_s: float, hover: float, disable: tuple = ()) -> dict:
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "mock_autopilot", "--lockstep", "--bind",
                                                "127.0.0.1:0", "--no-remote", cwd=str(ROOT),
                                                stdout=asyncio.subprocess.PIPE)
    try:
        line = (await proc.stdout.readline()).decode()
        port = int(line.rsplit(":", 1)[1])
        wall, sim, per = await _lockstep_peer(("127.0.0.1", port), int(flight_s * 1e6 / SAMPLE_US), hover,
                                              disable)
    finally:
        proc.send_signal(2)
        await proc.wait()
    return {"wall_s": wall, "simulated_s": sim, "speedup": sim / wall, "datagrams_per_sample": per}


async def bench_lockstep_inprocess(flight_s: float) -> dict:
    from mock_autopilot.server import MockAutopilot, MockOptions
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True))
    await mock.start()
    try:
        c0 = time.process_time()
        wall, sim, _ = await _lockstep_peer(mock.address, int(flight_s * 1e6 / SAMPLE_US),
                                            mock.vehicle.hover_thrust)
        cpu = time.process_time() - c0
    finally:
        await mock.stop()
    return {"wall_s": wall, "simulated_s": sim, "speedup": sim / wall, "cpu_s": cpu,
            "us_per_sample_total": cpu / (sim * 1e6 / SAMPLE_US) * 1e6}


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def bench_cpu_realtime(wall_s: float) -> dict:
    """Mock at --speed 1 hovering in Hold (NAV_TAKEOFF), default streams to a sink."""
    loop = asyncio.get_running_loop()
    sink_tr, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
    sink_port = sink_tr.get_extra_info("sockname")[1]
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "mock_autopilot", "--bind", "127.0.0.1:0",
                                                "--remote", f"127.0.0.1:{sink_port}", cwd=str(ROOT),
                                                stdout=asyncio.subprocess.PIPE)
    try:
        line = (await proc.stdout.readline()).decode()
        port = int(line.rsplit(":", 1)[1])
        m = mav.MAVLink(None, 255, 190)
        for msg in (m.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                    m.command_long_encode(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, float("nan"), float("nan"),
                                          float("nan"), float("nan"))):
            sink_tr.sendto(msg.pack(m), ("127.0.0.1", port))
            m.seq += 1
        await asyncio.sleep(3.0)                          # take off, settle into Hold
        c0, w0 = _proc_cpu_s(proc.pid), time.perf_counter()
        await asyncio.sleep(wall_s)
        c1, w1 = _proc_cpu_s(proc.pid), time.perf_counter()
    finally:
        proc.send_signal(2)
        out, _ = await proc.communicate()
        sink_tr.close()
    sim_s = w1 - w0                                         # speed 1
    return {"wall_s": w1 - w0, "cpu_s": c1 - c0, "cpu_s_per_simulated_s": (c1 - c0) / sim_s,
            "cpu_percent_of_one_core": 100.0 * (c1 - c0) / (w1 - w0), "mock_summary": out.decode().strip()}


def bench_micro() -> dict:
    from mock_autopilot.settings import load_sim_vehicle
    from mock_autopilot.plant import Plant
    from mock_autopilot.server import DEFAULT_VEHICLE
    v = load_sim_vehicle(DEFAULT_VEHICLE)
    p = Plant(v)
    p.set_attitude_target((1.0, 0.0, 0.0, 0.0), 0.62)
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        p.step()
    step_us = (time.perf_counter() - t0) / n * 1e6
    return {"physics_step_us": step_us, "codec": bench_codec()}


def _best_us(fn, n: int = 20000, repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def bench_codec() -> dict:
    """us per message, best of 5: pymavlink `msg.pack` / `parse_buffer` vs the lean codec's `pack` / `parse`."""
    from offboard.mavcodec import codec_for
    codec = codec_for(mav)
    m = mav.MAVLink(None, 1, 1)
    nan21 = [math.nan] + [0.0] * 20
    msgs = {"ATTITUDE_QUATERNION": m.attitude_quaternion_encode(1234, 0.9, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
            "ODOMETRY": m.odometry_encode(1234000, 1, 12, 1.0, 2.0, -3.0, (0.9, 0.1, 0.2, 0.3), 0.1, 0.2, 0.3,
                                          0.01, 0.02, 0.03, nan21, nan21, 0, 1, 100),
            "LOCAL_POSITION_NED": m.local_position_ned_encode(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
            "ATTITUDE": m.attitude_encode(1234, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
            "SET_ATTITUDE_TARGET": m.set_attitude_target_encode(1234, 1, 1, 7, (0.9, 0.1, 0.2, 0.3), 0.0, 0.0,
                                                                0.0, 0.5),
            "TIMESYNC": m.timesync_encode(0, 123456789)}
    parser = mav.MAVLink(None, 255, 0)
    parser.robust_parsing = True

    def pymavlink_parse(data: bytes) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.parse_buffer(data)

    out = {}
    for name, msg in msgs.items():
        buf = msg.pack(m)
        assert codec.pack(msg, m) == buf
        out[name] = {"bytes": len(buf), "pack_pymavlink_us": _best_us(lambda msg=msg: msg.pack(m)),
                     "pack_lean_us": _best_us(lambda msg=msg: codec.pack(msg, m)),
                     "parse_pymavlink_us": _best_us(lambda buf=buf: pymavlink_parse(buf)),
                     "parse_lean_us": _best_us(lambda buf=buf: codec.parse(buf, parser))}
    sample = msgs["ATTITUDE_QUATERNION"].pack(m) + msgs["LOCAL_POSITION_NED"].pack(m)
    out["sample datagram (ATTITUDE_QUATERNION + LOCAL_POSITION_NED)"] = {
        "bytes": len(sample), "parse_pymavlink_us": _best_us(lambda: pymavlink_parse(sample)),
        "parse_lean_us": _best_us(lambda: codec.parse(sample, parser))}
    return out


async def main_async(args) -> dict:
    from mock_autopilot.settings import load_sim_vehicle
    from mock_autopilot.server import DEFAULT_VEHICLE
    hover = load_sim_vehicle(DEFAULT_VEHICLE).hover_thrust
    res = {"micro": bench_micro()}
    print(f"micro: physics step {res['micro']['physics_step_us']:.1f} us; us per message, pymavlink -> lean "
          f"codec:", flush=True)
    for name, r in res["micro"]["codec"].items():
        pack = (f"pack {r['pack_pymavlink_us']:.1f} -> {r['pack_lean_us']:.1f}, " if "pack_lean_us" in r else "")
        print(f"  {name} ({r['bytes']} B): {pack}parse {r['parse_pymavlink_us']:.1f} -> {r['parse_lean_us']:.1f}",
              flush=True)
    res["lockstep_subprocess"] = await bench_lockstep_subprocess(args.flight_s, hover)
    r = res["lockstep_subprocess"]
    print(f"lockstep (mock in its own process): {r['simulated_s']:.1f} s simulated in {r['wall_s']:.2f} s wall "
          f"-> {r['speedup']:.1f}x real time (250 Hz samples, 1 kHz physics), {r['datagrams_per_sample']:.2f} "
          f"datagrams per sample", flush=True)
    res["lockstep_subprocess_lean"] = await bench_lockstep_subprocess(args.flight_s, hover, LEAN)
    r = res["lockstep_subprocess_lean"]
    print(f"lockstep, peer turns off ATTITUDE, GLOBAL_POSITION_INT, DEBUG_VECT, ALTITUDE: {r['speedup']:.1f}x, "
          f"{r['datagrams_per_sample']:.2f} datagrams per sample", flush=True)
    res["lockstep_inprocess"] = await bench_lockstep_inprocess(args.flight_s)
    r = res["lockstep_inprocess"]
    print(f"lockstep (mock and peer in one process): {r['speedup']:.1f}x real time, "
          f"{r['us_per_sample_total']:.0f} us CPU per sample (mock + peer)", flush=True)
    res["cpu_realtime"] = await bench_cpu_realtime(args.cpu_wall_s)
    r = res["cpu_realtime"]
    print(f"--speed 1: {r['cpu_s_per_simulated_s'] * 1000:.0f} ms CPU per simulated second "
          f"({r['cpu_percent_of_one_core']:.1f} % of one core)", flush=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight-s", type=float, default=30.0)
    ap.add_argument("--cpu-wall-s", type=float, default=10.0)
    args = ap.parse_args()
    res = asyncio.run(main_async(args))
    res["config"] = {"flight_s": args.flight_s, "sample_hz": 1e6 / SAMPLE_US, "physics_hz": 1000,
                     "cpu_count": os.cpu_count(), "python": sys.version.split()[0]}
    out = Path(__file__).with_name("results_mock.json")
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
