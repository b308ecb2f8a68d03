"""Run every benchmark and gather their JSON into bench/results.json with the machine's description.

    python bench/run_all.py [--quick]

Each bench script runs in its own process (so one's load does not skew another) and writes its own
bench/results_*.json; this collects them. Numbers depend on the machine and its load: never gated in CI.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OFFBOARD_JIT", "1")   # benchmarks measure the compiled kernels (offboard/jit.py)
HERE = Path(__file__).resolve().parent
# (name, script, options that make it this bench, sizing options that --quick drops)
BENCHES = [
    ("controller", "bench_controller.py", [], ["--ticks", "2000"]),
    ("physics", "bench_physics.py", [], []),
    ("batch", "bench_batch.py", [], []),
    ("sweep", "bench_sweep.py", [], ["--n", "1000"]),
    ("mock", "bench_mock.py", [], []),
    ("loop_latency", "bench_loop_latency.py", [], ["--duration-s", "60"]),     # 60 s at 250 Hz
    ("flight_tick", "bench_flight_tick.py", [], []),
    ("lockstep_loop", "bench_lockstep_loop.py", [], ["--runs", "3"]),
    ("lockstep_loop_pinned", "bench_lockstep_loop.py", ["--pin"], ["--runs", "3"]),
    ("lockstep_loop_pinned_streams_off", "bench_lockstep_loop.py", ["--pin", "--streams-off"], ["--runs", "3"]),
]
RESULT_FILE = {"loop_latency": "loop"}


def machine() -> dict:
    info = {"python": platform.python_version(), "implementation": platform.python_implementation(),
            "system": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
        info["load_average_at_start"] = os.getloadavg()
    except OSError:
        pass
    return info


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test of the scripts)")
    args = ap.parse_args()
    doc = {"machine": machine(), "started_unix_s": time.time(), "results": {}}
    failed = []
    for name, script, options, sizing in BENCHES:
        cmd = [sys.executable, str(HERE / script), *options, *([] if args.quick else sizing)]
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        p = subprocess.run(cmd, cwd=HERE.parent)
        result_file = HERE / f"results_{RESULT_FILE.get(name, name)}.json"
        if p.returncode != 0 or not result_file.exists():
            failed.append(name)
            continue
        doc["results"][name] = json.loads(result_file.read_text())
    out = HERE / "results.json"
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
