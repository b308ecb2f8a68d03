"""Tests against real autopilots (PX4 SITL with SIH, ArduPilot Copter SITL); skipped unless PX4_SITL_BUILD /
ARDUPILOT_SITL_BINARY name a build (see docs/sitl.md and sitl_harness.py)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))   # sitl_harness for the tests here and elsewhere


import pytest  # noqa: E402

from sitl_harness import ROOT, Px4Flight, fly_px4, px4_build  # noqa: E402

# The flights against real autopilots mostly wait on wall time: the suite runs them first, each autopilot's in one
# xdist group (one worker: the session's shared PX4 flights stay shared, instance 0's ports are used by one test at
# a time), while the other worker runs the CPU-bound tests (tests/conftest.py: `-n 2 --dist
# loadgroup`; docs/performance.md#test-suite). PX4 and ArduPilot use disjoint ports and may fly at the same time.
SITL_GROUPS = ("px4_sitl", "ardupilot_sitl")      # the markers, longest first


def pytest_collection_modifyitems(config, items) -> None:
    def group(item) -> int:
        for rank, name in enumerate(SITL_GROUPS):
            if item.get_closest_marker(name) is not None:
                return rank
        return len(SITL_GROUPS)

    for item in items:
        rank = group(item)
        if rank < len(SITL_GROUPS):
            item.add_marker(pytest.mark.xdist_group(SITL_GROUPS[rank]))
    items.sort(key=group)                           # stable: the collection order within each part


@pytest.fixture(scope="session", autouse=True)
def _one_worker_per_autopilot(request) -> None:
    """On xdist workers without loadgroup the tests here would share one autopilot's ports across workers (and fly
    the shared flights twice): say so instead of failing in the middle of a flight."""
    if os.environ.get("PYTEST_XDIST_WORKER") and not request.config.getoption("loadgroup", False):
        pytest.fail("tests/sitl on several pytest-xdist workers need --dist loadgroup (each autopilot's tests on one "
                    "worker; the whole suite sets it, tests/conftest.py)", pytrace=False)


@pytest.fixture(scope="session")
def px4_sih_flight(tmp_path_factory):
    """`get(law, wind_n_m_s)`: the shipped configs/missions/px4_sih.yaml flown on a fresh PX4 boot, once per
    (law, wind) for the whole test session, so the landing, acceptance and twin tests share the real flights."""
    cache: dict[tuple[str, float], Px4Flight] = {}

    def get(law: str, wind_n_m_s: float) -> Px4Flight:
        key = (law, float(wind_n_m_s))
        if key not in cache:
            tmp = tmp_path_factory.mktemp(f"px4_sih_{law}_{wind_n_m_s:g}")
            cache[key] = fly_px4(px4_build(), ROOT / "configs" / "missions" / "px4_sih.yaml", law, wind_n_m_s,
                                 tmp, speed_factor=2.0)
        return cache[key]

    return get
