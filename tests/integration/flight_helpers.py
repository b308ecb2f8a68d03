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


class UdpRelay:
    """A real UDP relay between offboard (connects to `port`) and the mock (at `upstream`). Setting
    `drop_downlink` drops everything the mock sends to offboard: a one-way telemetry loss on the wire."""

    def __init__(self, upstream: tuple[str, int]) -> None:
        self.upstream = upstream
        self.drop_downlink = False
        self.dropped = 0
        self._client: tuple | None = None
        self._front = self._back = None

    async def start(self) -> "UdpRelay":
        import asyncio
        loop = asyncio.get_running_loop()
        relay = self

        class Front(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                relay._client = addr
                relay._back.sendto(data, relay.upstream)

        class Back(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                if relay.drop_downlink:
                    relay.dropped += 1
                elif relay._client is not None:
                    relay._front.sendto(data, relay._client)

        self._front, _ = await loop.create_datagram_endpoint(Front, local_addr=("127.0.0.1", 0))
        self._back, _ = await loop.create_datagram_endpoint(Back, local_addr=("127.0.0.1", 0))
        return self

    @property
    def port(self) -> int:
        return self._front.get_extra_info("sockname")[1]

    def close(self) -> None:
        self._front.close()
        self._back.close()


class Pilot:
    """A second MAVLink peer (a ground station) on its own UDP socket: sends mode switches to the mock."""

    def __init__(self, mock_port: int) -> None:
        from pymavlink.dialects.v20 import common as mav
        self.mav_mod = mav
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = ("127.0.0.1", mock_port)
        self.mav = mav.MAVLink(None, 255, 190)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def set_mode_px4(self, main: int, sub: int = 0) -> None:
        mav = self.mav_mod
        self.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                                                   mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, 0, 0, 0, 0))

    def close(self) -> None:
        self.sock.close()


async def wait_until(pred, timeout_s: float, what: str, step_s: float = 0.01) -> None:
    import asyncio
    import time
    t_end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(step_s)


def altitude_m(mock) -> float:
    return -float(mock.plant.dynamics.position_tuple[2])
