"""Physics speed of the mock: steps/s of Plant.step() (attitude target, x500) and QuadrotorDynamics.step().

Prints the numbers and writes bench/results_physics.json. Never gated in CI.
Run: python bench/bench_physics.py [--seconds 5]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mock_autopilot.dynamics import QuadrotorDynamics  # noqa: E402
from mock_autopilot.plant import Plant  # noqa: E402
from offboard.frames import euler_to_quat  # noqa: E402
from offboard.settings import load_vehicle  # noqa: E402


def _rate(step, seconds_sim: float, dt: float) -> float:
    n = int(round(seconds_sim / dt))
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per measurement")
    ap.add_argument("--repeats", type=int, default=3, help="measurements; the best is reported")
    args = ap.parse_args()
    vehicle = load_vehicle(ROOT / "configs/vehicles/x500.yaml")

    plant = Plant(vehicle, None, position_ned_m=(0.0, 0.0, -50.0))
    plant.set_attitude_target(euler_to_quat(math.radians(5.0), math.radians(-3.0), 0.2), vehicle.hover_thrust)
    plant_rate = max(_rate(plant.step, args.seconds, plant.physics_dt_s) for _ in range(args.repeats))

    pos = Plant(vehicle, None, position_ned_m=(0.0, 0.0, -50.0))
    pos.set_position_target(position_ned_m=(1.0, 0.0, -50.0), yaw_rad=0.0)
    pos_rate = max(_rate(pos.step, args.seconds, pos.physics_dt_s) for _ in range(args.repeats))

    dyn = QuadrotorDynamics(vehicle, position_ned_m=(0.0, 0.0, -1e4))
    h = vehicle.hover_thrust
    cmd = (h + 0.01, h - 0.01, h + 0.01, h - 0.01)
    dyn_rate = max(_rate(lambda: dyn.step(0.001, cmd), args.seconds, 0.001) for _ in range(args.repeats))

    result = {
        "plant_attitude_steps_per_s": round(plant_rate),
        "plant_position_steps_per_s": round(pos_rate),
        "dynamics_steps_per_s": round(dyn_rate),
        "realtime_factor_plant_attitude_1khz": round(plant_rate / 1000.0, 2),
        "vehicle": vehicle.name,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    for k, v in result.items():
        print(f"{k}: {v}")
    out = ROOT / "bench" / "results_physics.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
