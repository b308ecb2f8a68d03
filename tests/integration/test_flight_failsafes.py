"""Refusals and failsafes of `offboard fly` over real UDP against the lockstep mock.

In-process flights (our FlightRunner task and the mock in one event loop) for the refusal, telemetry-loss and
pilot-takeover paths; a real `offboard fly` subprocess for SIGINT and SIGKILL.
"""
from __future__ import annotations

import asyncio
import os
import signal
import sys


from mock_autopilot.personality import Mode
from offboard.commands.fly import fly_async
from offboard.flight.core import EXIT_FAILED, EXIT_HANDOVER, EXIT_SIGINT
from offboard.flightlog import read_log
from offboard.settings import load_mission

from flight_helpers import ROOT, Pilot, UdpRelay, altitude_m, lockstep_mock, wait_until, write_mission


def tracking(mock) -> bool:
    """In OFFBOARD on the test helix: it starts at (1, 0) and turns east; take-off never leaves east = 0."""
    return mock.commander.mode is Mode.OFFBOARD and altitude_m(mock) > 0.8 and \
        mock.plant.dynamics.position_tuple[1] > 0.3


def quiet(lines: list):
    return lines.append


async def test_arming_denied_names_result_and_reason(tmp_path):
    mission = load_mission(write_mission(tmp_path))
    said: list = []
    async with lockstep_mock("px4", prearm_fail="Preflight Fail: Accel uncalibrated") as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=quiet(said),
                              install_signals=False)
        assert not mock.commander.armed
    assert res.code == EXIT_FAILED
    assert "arming refused by the autopilot: TEMPORARILY_REJECTED" in res.message
    assert "Accel uncalibrated" in res.message


async def test_arming_denied_ardupilot_failed(tmp_path):
    mission = load_mission(write_mission(tmp_path))
    async with lockstep_mock("ardupilot", prearm_fail="PreArm: Compass not healthy") as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
    assert res.code == EXIT_FAILED
    assert "arming refused by the autopilot: FAILED" in res.message and "Compass" in res.message


async def test_offboard_rejected(tmp_path):
    mission = load_mission(write_mission(tmp_path))
    async with lockstep_mock("px4") as mock:
        # COM_OF_LOSS_T = 0: the mock never sees the setpoint stream as present, so OFFBOARD is refused
        mock.commander.params.set("COM_OF_LOSS_T", 0.0)
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
        assert not mock.commander.armed and mock.commander.mode is Mode.HOLD
    assert res.code == EXIT_FAILED
    assert "switching to OFFBOARD refused by the autopilot: TEMPORARILY_REJECTED" in res.message
    assert "Offboard is currently not available" in res.message


async def test_ardupilot_guid_options_refused_when_not_allowed(tmp_path):
    mission = load_mission(write_mission(tmp_path, ardupilot={"set_guid_options": False}))
    async with lockstep_mock("ardupilot") as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
        assert not mock.commander.armed
    assert res.code == EXIT_FAILED and "GUID_OPTIONS" in res.message


async def test_telemetry_loss_stops_setpoints_and_autopilot_failsafe_holds(tmp_path):
    mission = load_mission(write_mission(tmp_path, duration_s=20.0))
    async with lockstep_mock("px4") as mock:
        relay = await UdpRelay(("127.0.0.1", mock.port)).start()
        try:
            task = asyncio.ensure_future(fly_async(mission, connect=f"udpout://127.0.0.1:{relay.port}",
                                                   say=lambda s: None, install_signals=False))
            await wait_until(lambda: tracking(mock), 15, "the vehicle tracking the helix")
            relay.drop_downlink = True          # the autopilot's telemetry stops reaching us
            res = await asyncio.wait_for(task, 10)
            assert res.code == EXIT_HANDOVER and "telemetry lost" in res.message
            # no more setpoints from us: the mock's offboard-loss failsafe takes the vehicle to Hold
            await wait_until(lambda: mock.commander.mode is Mode.HOLD, 5, "offboard-loss failsafe (Hold)")
            assert mock.commander.armed and altitude_m(mock) > 0.5
            assert any("no offboard signal" in text for _, text in mock.commander.events)
        finally:
            relay.close()
    cols, phases, cut = read_log(res.log_path)
    assert cut == 0 and phases[-1] == "handover"


async def test_pilot_mode_change_is_not_fought(tmp_path):
    mission = load_mission(write_mission(tmp_path, duration_s=20.0))
    async with lockstep_mock("px4") as mock:
        pilot = Pilot(mock.port)
        try:
            task = asyncio.ensure_future(fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}",
                                                   say=lambda s: None, install_signals=False))
            await wait_until(lambda: tracking(mock), 15, "the vehicle tracking the helix")
            sp_before = mock.stats.setpoints
            pilot.set_mode_px4(4, 3)            # AUTO.LOITER (Hold) from the ground station
            res = await asyncio.wait_for(task, 10)
            assert res.code == EXIT_HANDOVER and "AUTO.LOITER" in res.message
            n_after_handover = mock.stats.setpoints
            await asyncio.sleep(1.0)            # the mock runs by itself (we stopped answering)
            assert mock.stats.setpoints == n_after_handover, "setpoints kept coming after the hand-over"
            assert mock.stats.setpoints > sp_before
            assert mock.commander.mode is Mode.HOLD and mock.commander.armed
        finally:
            pilot.close()


async def _start_fly(mission_path, port, log):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "offboard", "fly", str(mission_path), "--connect", f"udpout://127.0.0.1:{port}",
        "--log", str(log), stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=env, cwd=str(ROOT))


async def test_sigint_in_flight_lands_and_keeps_the_log(tmp_path):
    path = write_mission(tmp_path, duration_s=30.0)
    log = tmp_path / "sigint.csv"
    async with lockstep_mock("px4") as mock:
        proc = await _start_fly(path, mock.port, log)
        try:
            await wait_until(lambda: tracking(mock), 20, "the vehicle tracking the helix")
            proc.send_signal(signal.SIGINT)
            out, err = await asyncio.wait_for(proc.communicate(), 20)
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        assert proc.returncode == EXIT_SIGINT, err.decode()
        assert not mock.commander.armed and not mock.commander.in_air
        assert mock.commander.mode is Mode.LAND
    assert b"landed by the autopilot and disarmed" in err, err.decode()
    cols, phases, cut = read_log(log)
    assert cut == 0 and "track" in phases and phases[-1] == "handover"
    assert -cols["z_m"][-1] < 0.05          # the last row is on the ground: the log covers the landing


async def test_sigkill_in_flight_autopilot_failsafe_takes_over(tmp_path):
    path = write_mission(tmp_path, duration_s=30.0)
    log = tmp_path / "sigkill.csv"
    async with lockstep_mock("px4") as mock:
        mock.commander.params.set("COM_OBL_RC_ACT", 4)      # offboard loss: Hold, then Land
        mock.commander.params.set("COM_FAIL_ACT_T", 1.0)
        proc = await _start_fly(path, mock.port, log)
        try:
            await wait_until(lambda: tracking(mock), 20, "the vehicle tracking the helix")
            await asyncio.sleep(0.3)
            t_kill = mock.t_s
            proc.kill()
            await proc.wait()
            await wait_until(lambda: mock.commander.mode is Mode.HOLD, 5, "offboard-loss failsafe (Hold)")
            t_hold = mock.t_s
            assert 0.9 <= t_hold - t_kill <= 1.3     # COM_OF_LOSS_T = 1 s of simulated time
            await wait_until(lambda: not mock.commander.armed, 15, "failsafe Land and auto-disarm")
            assert not mock.commander.in_air
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
    cols, phases, cut = read_log(log)                # readable up to the last complete row
    assert cut <= 1 and "track" in phases
    import subprocess
    p = subprocess.run([sys.executable, "-m", "offboard", "report", str(log)], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)                   # and `offboard report` reads it
    assert p.returncode == 0, p.stderr
    assert "rmse" in p.stdout.lower() or "RMSE" in p.stdout
    assert ("incomplete row(s) at the end were skipped" in p.stdout) == (cut == 1)
