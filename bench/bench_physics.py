"""Physics speed of the mock: Plant.step() per setpoint mode, QuadrotorDynamics.step(), compile and start-up cost.

Prints the numbers with the load average and writes bench/results_physics.json. Never gated in CI.
Run: python bench/bench_physics.py [--seconds 2] [--repeats 5] [--no-compile]

- Plant.step, x500, microseconds per step (median of the repeats) in each setpoint mode: attitude target (what the
  offboard program flies with: SET_ATTITUDE_TARGET), attitude + body-rate feed-forward, body rates, normalized
  torque, position target, motors off; each without disturbances and with sinusoid + wind + gust + Dryden.
- QuadrotorDynamics.step alone (called from Python: one compiled call per step).
- start-up, cached: a fresh process importing mock_autopilot.server, building a Plant and taking the first step
  (median of 3), kernels loaded from the on-disk cache.
- compile: the same in a fresh process with an empty numba cache (NUMBA_CACHE_DIR in a temporary directory).
- uncompiled: Plant.step in attitude mode with NUMBA_DISABLE_JIT=1 (the fallback without numba).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)

from mock_autopilot.disturbance import Disturbances  # noqa: E402
from mock_autopilot.dynamics import QuadrotorDynamics  # noqa: E402
from mock_autopilot.plant import Plant  # noqa: E402
from mock_autopilot.settings import (DisturbanceSettings, DrydenSettings, GustSettings, SinusoidSettings,  # noqa: E402
                                     load_sim_vehicle)
from offboard.frames import euler_to_quat  # noqa: E402

VEHICLE = ROOT / "configs/vehicles/x500.yaml"
DISTURBANCE = DisturbanceSettings(
    sinusoid=SinusoidSettings(offset=(1.0, 0.0, 1.0, 0.0, 0.0, 0.0), amplitude=(0.5, 0.8, 0.5, 0.02, 0.02, 0.05),
                              omega_rad_s=(0.5, 0.4, 0.3, 0.7, 0.7, 0.6)),
    wind_ned_m_s=(1.0, 0.5, 0.0), gust=GustSettings(start_s=1.0, duration_s=2.0, peak_ned_m_s=(2.0, 0.0, 0.0)),
    dryden=DrydenSettings(enabled=True))
MODES = ("attitude", "attitude_ff", "rates", "torque", "position", "off")

# run in fresh processes: argv[1] = mode to time uncompiled (or "" for start-up only)
_FRESH = r"""
import json, sys, time
t0 = time.perf_counter()
import mock_autopilot.server
from mock_autopilot.plant import Plant
from mock_autopilot.settings import load_sim_vehicle
t1 = time.perf_counter()
p = Plant(load_sim_vehicle(sys.argv[1]), None, position_ned_m=(0.0, 0.0, -50.0))
p.set_attitude_target((1.0, 0.0, 0.0, 0.0), 0.5)
p.step()
t2 = time.perf_counter()
us = None
if sys.argv[2] == "time":
    n = 2000
    t = time.perf_counter()
    for _ in range(n):
        p.step()
    us = (time.perf_counter() - t) / n * 1e6
print(json.dumps({"import_s": t1 - t0, "first_step_s": t2 - t1, "total_s": t2 - t0, "step_us": us}))
"""


def plant_in_mode(vehicle, mode: str, disturbed: bool) -> Plant:
    dist = Disturbances.from_settings(DISTURBANCE, seed=1, dt_s=0.001) if disturbed else None
    p = Plant(vehicle, dist, position_ned_m=(0.0, 0.0, -50.0))
    q = euler_to_quat(math.radians(5.0), math.radians(-3.0), 0.2)
    h = vehicle.hover_thrust
    if mode == "attitude":
        p.set_attitude_target(q, h)
    elif mode == "attitude_ff":
        p.set_attitude_target(q, h, (0.1, -0.05, 0.2))
    elif mode == "rates":
        p.set_rates_target((0.2, -0.1, 0.5), h)
    elif mode == "torque":
        p.set_torque_target((0.02, -0.01, 0.05), h)
    elif mode == "position":
        p.set_position_target(position_ned_m=(1.0, 0.0, -50.0), yaw_rad=0.0)
    return p


def us_per_step(step, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t0) / n * 1e6


def median_us(make_step, n: int, repeats: int) -> float:
    return statistics.median(us_per_step(make_step(), n) for _ in range(repeats))


def fresh_process(env_extra: dict, timing: bool = False) -> dict:
    env = {**os.environ, **env_extra}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _FRESH, str(VEHICLE), "time" if timing else "-"], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per measurement")
    ap.add_argument("--repeats", type=int, default=5, help="measurements per number; the median is reported")
    ap.add_argument("--no-compile", action="store_true", help="skip the (slow) compile-from-scratch measurement")
    args = ap.parse_args()
    vehicle = load_sim_vehicle(VEHICLE)
    n = int(round(args.seconds / 0.001))
    load_before = os.getloadavg()

    def stepper(mode: str, disturbed: bool):
        def make():
            p = plant_in_mode(vehicle, mode, disturbed)
            p.step()
            return p.step
        return make

    plant_us = {}
    for disturbed in (False, True):
        for mode in MODES:
            key = mode + ("+disturbed" if disturbed else "")
            plant_us[key] = round(median_us(stepper(mode, disturbed), n, args.repeats), 2)
            print(f"Plant.step {key:20s} {plant_us[key]:7.2f} us", flush=True)

    def dynamics_stepper():
        dyn = QuadrotorDynamics(vehicle, position_ned_m=(0.0, 0.0, -1e4))
        h = vehicle.hover_thrust
        cmd = (h + 0.01, h - 0.01, h + 0.01, h - 0.01)
        return lambda: dyn.step(0.001, cmd)
    dyn_us = median_us(dynamics_stepper, n, args.repeats)
    print(f"QuadrotorDynamics.step      {dyn_us:7.2f} us", flush=True)

    fresh_process({})   # the cache is warm for the start-up runs
    startup = [fresh_process({}) for _ in range(3)]
    startup_s = statistics.median(r["total_s"] for r in startup)
    first_step_s = statistics.median(r["first_step_s"] for r in startup)
    print(f"start-up, cached (import mock_autopilot.server + Plant + first step): {startup_s:.3f} s "
          f"(Plant + first step {first_step_s * 1e3:.0f} ms)", flush=True)
    compile_s = None
    if not args.no_compile:
        with tempfile.TemporaryDirectory() as cache:
            r = fresh_process({"NUMBA_CACHE_DIR": cache})
        compile_s = r["first_step_s"]
        print(f"compile from an empty cache (Plant + first step): {compile_s:.1f} s", flush=True)
    uncompiled = fresh_process({"NUMBA_DISABLE_JIT": "1"}, timing=True)["step_us"]
    print(f"Plant.step uncompiled (NUMBA_DISABLE_JIT=1), attitude: {uncompiled:.1f} us", flush=True)

    attitude_rate = 1e6 / plant_us["attitude"]
    result = {
        "plant_step_us": plant_us,
        "dynamics_step_us": round(dyn_us, 2),
        "plant_attitude_steps_per_s": round(attitude_rate),
        "plant_position_steps_per_s": round(1e6 / plant_us["position"]),
        "dynamics_steps_per_s": round(1e6 / dyn_us),
        "realtime_factor_plant_attitude_1khz": round(attitude_rate / 1000.0, 2),
        "startup_cached_s": round(startup_s, 3),
        "startup_first_step_cached_s": round(first_step_s, 4),
        "compile_s": None if compile_s is None else round(compile_s, 1),
        "plant_step_uncompiled_attitude_us": round(uncompiled, 1),
        "load_average_before": [round(v, 2) for v in load_before],
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "vehicle": vehicle.name,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(f"load average before {result['load_average_before']}, after {result['load_average_after']}")
    out = ROOT / "bench" / "results_physics.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
