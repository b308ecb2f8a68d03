"""`offboard sweep configs/scenarios/paper_spiral.yaml --n N` as a user runs it (both laws, default --vary), in a
subprocess: wall time, and the CPU time it used (on a loaded machine the wall time mostly says how busy it was).
The kernels are loaded from the cache first (a cold compile is bench_physics's subject). Writes
bench/results_sweep.json. Never gated in CI.

    python bench/bench_sweep.py [--n 1000]   (default 100; bench/run_all.py runs 1000)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)
SCENARIO = "configs/scenarios/paper_spiral.yaml"


def run(n: int, json_path: str) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "offboard", "sweep", SCENARIO, "--n", str(n), "--json", json_path],
                       cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"bench: offboard sweep exited {p.returncode}: {p.stderr.strip()[-300:]}")
    return {"n": n, "wall_s": round(wall, 2), "cpu_s": round(after.ru_utime - before.ru_utime
                                                             + after.ru_stime - before.ru_stime, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="runs per controller (run_all: 1000)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run(2, os.path.join(tmp, "warm.json"))                  # load (or compile) the kernels once
        r = run(args.n, os.path.join(tmp, "sweep.json"))
    r.update({"scenario": SCENARIO, "target_wall_s": 60, "python": platform.python_version(),
              "machine": platform.machine(), "cpus": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2)})
    print(f"offboard sweep {SCENARIO} --n {args.n}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU "
          f"(load {r['load_average_1min']})")
    out = ROOT / "bench" / "results_sweep.json"
    out.write_text(json.dumps(r, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
