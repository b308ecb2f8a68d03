from pathlib import Path

import pytest

from offboard import jit

# the suite runs thousands of simulated seconds: the kernels are compiled where numba is installed (the [test]
# extra brings it), decided before any kernel module is imported; OFFBOARD_JIT=0 runs them uncompiled
jit.configure(True)

ROOT = Path(__file__).resolve().parents[1]


def pytest_sessionstart(session) -> None:
    """Compile (first run after a source change: ~20 s) or load the numba kernels once, before any test starts a
    mock or an offboard process with a start-up timeout: later processes load them from the disk cache."""
    from mock_autopilot.plant import Plant
    from offboard.build import build_controller
    from mock_autopilot.settings import load_scenario

    scenario = load_scenario(ROOT / "configs" / "scenarios" / "paper_spiral.yaml")
    Plant(scenario.vehicle)
    for law in ("smc", "smc_do"):
        for output in ("torque", "attitude"):
            build_controller(scenario.vehicle, scenario.controller, law, output)


@pytest.fixture
def repo_root() -> Path:
    return ROOT
