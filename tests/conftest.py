from pathlib import Path

import pytest

from offboard import jit

# the suite runs thousands of simulated seconds: the kernels are compiled where numba is installed (the [test]
# extra brings it), decided before any kernel module is imported; OFFBOARD_JIT=0 runs them uncompiled
jit.configure(True)

ROOT = Path(__file__).resolve().parents[1]


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config) -> None:
    """The README's `python -m pytest -q` (no paths: the testpaths; what .ci/run runs) on two pytest-xdist workers
    (`--dist loadgroup`): the real-autopilot flights, which mostly wait on wall time, overlap the CPU-bound tests
    (tests/sitl/conftest.py groups them; docs/performance.md#test-suite). Given paths, `-n`, `--dist`, `--pdb`, or
    without pytest-xdist installed: one process, as usual."""
    opt = config.option
    if hasattr(config, "workerinput"):
        # a worker re-reads the command line, which does not say loadgroup: the controller tells it (below)
        if config.workerinput.get("suite_loadgroup"):
            opt.loadgroup = True
        return
    if (config.args_source is not pytest.Config.ArgsSource.TESTPATHS
            or not config.pluginmanager.hasplugin("xdist") or getattr(opt, "numprocesses", None) is not None
            or getattr(opt, "dist", "no") != "no" or config.getoption("usepdb", False) or opt.collectonly):
        return
    opt.numprocesses, opt.dist = 2, "loadgroup"


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist, before a worker starts: whether the tests run grouped (xdist_group) there."""
    node.workerinput["suite_loadgroup"] = node.config.getoption("dist") == "loadgroup"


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
