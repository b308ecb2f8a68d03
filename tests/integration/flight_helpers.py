"""Shared pieces of the flight integration tests: short test missions and a lockstep mock on a free port.

Everything runs over real UDP on 127.0.0.1 (the mock's server and our link), never mocked sockets.
"""
from __future__ import annotations

import contextlib
import socket
from pathlib import Path

import yaml

from mock_autopilot.server import MockAutopilot, MockOptions

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "paper_spiral.yaml"


def write_mission(tmp_path: Path, name: str = "mission.yaml", **overrides) -> Path:
    """A short mission (5 s helix of radius 1 m at 1 m) with nested overrides, e.g. safety={'tilt_limit_deg': 30}."""
    doc = {
        "vehicle": str(ROOT / "configs" / "vehicles" / "x500.yaml"),
        "controller": str(ROOT / "configs" / "controllers" / "paper_smc.yaml"),
        "law": "smc_do", "output": "attitude", "loop_rate_hz": 100, "duration_s": 5.0,
        "log_path": str(tmp_path / "flight.csv"),
        "trajectory": {"type": "helix", "radius_m": 1.0, "omega_rad_s": 0.6, "altitude_m": 1.0,
                       "climb_rate_m_s": 0.0, "yaw_mode": "fixed"},
        "takeoff": {"climb_speed_m_s": 1.0, "transit_speed_m_s": 1.0, "settle_s": 0.5},
        "landing": {"descent_speed_m_s": 0.7},
    }
    for k, v in overrides.items():
        if isinstance(v, dict) and isinstance(doc.get(k), dict):
            doc[k] = {**doc[k], **v}
        else:
            doc[k] = v
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


def mock_options(autopilot: str = "px4", **kw) -> MockOptions:
    return MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, autopilot=autopilot,
                       scenario_path=SCENARIO, **kw)


@contextlib.asynccontextmanager
async def lockstep_mock(autopilot: str = "px4", **kw):
    mock = MockAutopilot(mock_options(autopilot, **kw))
    await mock.start()
    try:
        yield mock
    finally:
        await mock.stop()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
