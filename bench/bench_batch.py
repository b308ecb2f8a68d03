"""Speed of the batch simulator (the scalar kernels over N vehicles): vehicle-steps per second (1 ms physics
steps, SMC+DO every 10 steps, torque output, paper spiral with Dryden turbulence on, per-vehicle parameter errors and
seeds) at N = 1, 100, 1000.

Prints the numbers and writes bench/results_batch.json. Never gated in CI.
Run: python bench/bench_batch.py [--seconds 3] [--sizes 1,100,1000]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)

from mock_autopilot.batch import BatchParameters, run_batch  # noqa: E402
from mock_autopilot.settings import load_scenario  # noqa: E402
from offboard.sweep import DEFAULT_VARY, parse_vary, sample, truth_and_model  # noqa: E402


def _scenario(seconds: float):
    sc = load_scenario(ROOT / "configs/scenarios/paper_spiral.yaml")
    dist = sc.file.disturbance
    dist = dataclasses.replace(dist, dryden=dataclasses.replace(dist.dryden, enabled=True))
    return dataclasses.replace(sc, file=dataclasses.replace(sc.file, duration_s=seconds, disturbance=dist))


def _params(sc, n: int) -> BatchParameters:
    s = sample(parse_vary(DEFAULT_VARY), n, 0, sc.file.seed)
    return BatchParameters(**truth_and_model(s, sc.vehicle.mass_kg, sc.vehicle.inertia_kg_m2, sc.file.mismatch))


def measure(sc, law, n: int, repeats: int) -> float:
    params = _params(sc, n)
    steps = int(round(sc.file.duration_s / sc.file.physics_dt_s))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_batch(sc, law, params)
        best = min(best, time.perf_counter() - t0)
    return n * steps / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per measurement")
    ap.add_argument("--sizes", default="1,100,1000", help="batch sizes N")
    ap.add_argument("--repeats", type=int, default=2, help="measurements per size; the best is reported")
    args = ap.parse_args()
    sc = _scenario(args.seconds)
    sizes = [int(x) for x in args.sizes.split(",")]
    rows = {}
    for n in sizes:
        rate = measure(sc, "smc_do", n, args.repeats)
        rows[str(n)] = round(rate)
        print(f"N = {n:5d}  SMC+DO  {rate:12,.0f} vehicle-steps/s  ({rate / n / 1000.0:8.2f}x real time per vehicle)")
    # both laws in one batch, as `offboard sweep` flies them
    n_mix = max(sizes)
    half = _params(sc, n_mix)
    t0 = time.perf_counter()
    run_batch(sc, ["smc"] * n_mix + ["smc_do"] * n_mix, half.tiled(2))
    mixed = 2 * n_mix * int(round(sc.file.duration_s / sc.file.physics_dt_s)) / (time.perf_counter() - t0)
    print(f"N = {2 * n_mix:5d}  SMC + SMC+DO mixed batch  {mixed:12,.0f} vehicle-steps/s")
    result = {
        "vehicle_steps_per_s": rows,
        "mixed_smc_and_smc_do_vehicle_steps_per_s": {str(2 * n_mix): round(mixed)},
        "target_vehicle_steps_per_s_at_1000": 1_000_000,
        "physics_dt_s": sc.file.physics_dt_s, "controller_dt_s": sc.file.dt_s, "simulated_s": args.seconds,
        "scenario": "configs/scenarios/paper_spiral.yaml (torque output) + Dryden, vary " + DEFAULT_VARY,
        "python": platform.python_version(), "numpy": np.__version__, "machine": platform.machine(),
        "processor": platform.processor(), "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    out = ROOT / "bench" / "results_batch.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
