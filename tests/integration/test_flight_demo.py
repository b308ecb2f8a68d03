"""`offboard demo --json`: the paper's comparison through real UDP on the lockstep mock (the full 30 s spiral,
twice: this is the point of the test)."""
from __future__ import annotations

import json
import subprocess
import sys

from flight_helpers import ROOT


def test_demo_reproduces_the_paper_over_mavlink(tmp_path):
    out = tmp_path / "demo.json"
    p = subprocess.run([sys.executable, "-m", "offboard", "demo", "--json", str(out), "--logs", str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr + p.stdout
    runs = json.loads(out.read_text())["runs"]
    smc, smc_do = runs
    assert (smc["controller"], smc_do["controller"]) == ("smc", "smc_do")
    assert smc_do["rmse_position_after_5s_m"] <= 0.3 * smc["rmse_position_after_5s_m"]
    assert smc_do["link"]["rx_bad"] == 0 and smc_do["link"]["rx_messages"] > 10000
    assert smc["duration_s"] > 29.9
    # the keys of `offboard sim --json` plus link
    sim = subprocess.run([sys.executable, "-m", "offboard", "sim", str(ROOT / "configs/scenarios/paper_spiral.yaml"),
                          "--controller", "smc", "--output", "attitude", "--json", str(tmp_path / "sim.json")],
                         capture_output=True, text=True, cwd=tmp_path, timeout=60,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert sim.returncode == 0, sim.stderr
    assert set(smc) == set(json.loads((tmp_path / "sim.json").read_text())) | {"link"}
    assert "SMC+DO / SMC 3-D position RMSE after 5 s" in p.stdout
