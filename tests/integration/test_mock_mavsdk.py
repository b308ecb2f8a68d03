"""An unmodified MAVSDK 4.x client (native binding, separate process) flies the mock over real UDP."""
from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import pytest

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import free_udp_port

SCRIPT = Path(__file__).with_name("mavsdk_client_script.py")


async def test_mavsdk_client_arms_offboard_climbs_and_holds():
    pytest.importorskip("mavsdk")
    port = free_udp_port()
    async with MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=("127.0.0.1", port), speed=1.0)) as mock:
        proc = await asyncio.create_subprocess_exec(sys.executable, str(SCRIPT), f"udpin://127.0.0.1:{port}",
                                                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        try:
            out, err = await asyncio.wait_for(proc.communicate(), 60)
        except asyncio.TimeoutError:
            proc.kill()
            await proc.wait()
            raise
        lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
        assert lines, f"no result line; stderr: {err.decode()[-2000:]}"
        seen = json.loads(lines[-1])
        assert "error" not in seen, seen
        assert proc.returncode == 0, seen
        assert seen["start"]["mode"] == "HOLD" and seen["start"]["armed"] is False
        assert abs(seen["start"]["lat"] - 47.397742) < 1e-4
        assert seen["climbed"]["rel_alt_m"] >= 2.0 and seen["climbed"]["mode"] == "OFFBOARD"
        assert seen["after_stop"]["mode"] == "HOLD" and seen["after_stop"]["in_air"] is True
        assert mock.commander.mode.name == "HOLD" and mock.commander.armed
        assert mock.stats.rx_bad == 0
