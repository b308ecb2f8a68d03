"""Usage mistakes on the `offboard` command line: one line on stderr, exit code 2, no traceback."""
import subprocess
import sys

import pytest


@pytest.mark.parametrize("args", [[], ["sim"], ["sweep", "x", "--bogus"], ["nosuch"],
                                  ["sim", "configs/scenarios/paper_spiral.yaml", "--controller", "pid"],
                                  ["sim", "configs/scenarios/paper_spiral.yaml", "--output", "rates"]])
def test_usage_errors_are_one_line(args):
    p = subprocess.run([sys.executable, "-m", "offboard", *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("offboard")
