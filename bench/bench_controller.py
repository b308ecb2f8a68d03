"""Controller update time per tick (SMC and SMC+DO, torque and attitude output, allocation included) and the
in-process simulation's physics steps per second. Prints a table and writes bench/results_controller.json.

    python bench/bench_controller.py [--ticks N]
"""
from __future__ import annotations

import argparse
import json
import platform
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)

from mock_autopilot.disturbance import Disturbances  # noqa: E402
from mock_autopilot.plant import Plant  # noqa: E402
from mock_autopilot.sim import run_scenario, send_setpoint, to_vehicle_state  # noqa: E402
from offboard.build import build_controller, build_trajectory  # noqa: E402
from mock_autopilot.settings import load_scenario  # noqa: E402

SCENARIO = str(ROOT / "configs" / "scenarios" / "paper_spiral.yaml")


def time_controller(law: str, output: str, ticks: int) -> dict:
    sc = load_scenario(SCENARIO)
    ctrl = build_controller(sc.vehicle, sc.controller, law, output)
    traj = build_trajectory(sc.file.trajectory, sc.path)
    ref0 = traj.sample(0.0)
    plant = Plant(sc.vehicle, Disturbances.from_settings(sc.file.disturbance, 1, 0.001),
                  position_ned_m=ref0.position_ned_m, yaw_rad=ref0.yaw_rad)
    plant.dynamics.reset(ref0.position_ned_m, ref0.yaw_rad, motor_thrust_n=[sc.vehicle.mass_kg * 9.80665 / 4] * 4)
    max_torque = np.asarray(sc.vehicle.max_torque_frd_n_m)
    # a realistic stream of states: fly the disturbed spiral at 250 Hz with this very controller and output,
    # then time the controller alone on the recorded samples
    states = []
    for k in range(ticks):
        st = plant.state
        states.append((k * 0.004, to_vehicle_state(st), traj.sample(k * 0.004)))
        send_setpoint(plant, ctrl.update(*states[-1]), max_torque)
        for _ in range(4):
            plant.step()
    ctrl.reset()
    times = np.empty(ticks)
    for i, (t, s, r) in enumerate(states):
        t0 = time.perf_counter_ns()
        ctrl.update(t, s, r)
        times[i] = time.perf_counter_ns() - t0
    us = times / 1000.0
    return {"law": law, "output": output, "ticks": ticks, "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max())}


def time_sim() -> dict:
    sc = load_scenario(SCENARIO)
    t0 = time.perf_counter()
    run_scenario(sc, "smc_do", "torque")
    wall = time.perf_counter() - t0
    steps = int(round(sc.file.duration_s / sc.file.physics_dt_s))
    return {"scenario": SCENARIO, "physics_steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "realtime_factor": sc.file.duration_s / wall}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--json", default=str(ROOT / "bench" / "results_controller.json"))
    args = ap.parse_args()
    rows = [time_controller(law, out, args.ticks) for law in ("smc", "smc_do") for out in ("torque", "attitude")]
    print(f"{'law':8s}{'output':10s}{'median us':>12s}{'p99 us':>10s}{'max us':>10s}")
    for r in rows:
        print(f"{r['law']:8s}{r['output']:10s}{r['median_us']:12.1f}{r['p99_us']:10.1f}{r['max_us']:10.1f}")
    sim = time_sim()
    print(f"in-process sim (SMC+DO, torque, paper spiral): {sim['steps_per_s']:.0f} physics steps/s "
          f"(controller at 100 Hz included), {sim['realtime_factor']:.1f}x real time")
    doc = {"machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                       "system": platform.platform()},
           "controller_update": rows, "in_process_sim": sim}
    Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
