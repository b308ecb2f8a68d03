"""`mock-autopilot` as a user runs it: one-line errors with exit 2; listening line; SIGINT/SIGTERM -> exit 0."""
from __future__ import annotations

import asyncio
import signal
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mav

from mock_peer import MockProcess, Peer

CMD = [sys.executable, "-m", "mock_autopilot"]


@pytest.mark.parametrize("args, needle", [
    (["--speed", "0"], "--speed"),
    (["--speed", "2", "--lockstep"], "not allowed"),
    (["--bind", "localhost"], "HOST:PORT"),
    (["--autopilot", "inav"], "invalid choice"),
    (["--vehicle", "/nonexistent/vehicle.yaml"], "vehicle.yaml"),
    (["--seed", "-3"], "--seed"),
])
def test_bad_arguments_one_line_exit_2(args, needle, tmp_path):
    r = subprocess.run(CMD + args + ["--bind", "127.0.0.1:0"] if args[0] != "--bind" else CMD + args,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_bad_vehicle_file_one_line(tmp_path):
    bad = tmp_path / "v.yaml"
    bad.write_text("name: x\nmass_kg: -1\n")
    r = subprocess.run(CMD + ["--vehicle", str(bad), "--bind", "127.0.0.1:0"], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "mass_kg" in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
async def test_runs_until_signal_and_exits_0(sig):
    async with await MockProcess.start("--bind", "127.0.0.1:0", "--no-remote", "--speed", "2") as mock:
        peer = await Peer.open(("127.0.0.1", mock.port))
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        hb = await peer.wait("HEARTBEAT", timeout=5)
        assert hb.autopilot == mav.MAV_AUTOPILOT_PX4
        peer.send_raw(b"junk")
        await asyncio.sleep(0.1)
        peer.close()
        code, out, err = await mock.stop(sig)
    assert code == 0, err
    assert "stopped at t=" in out and "rx bad 1" in out
    assert "Traceback" not in err
