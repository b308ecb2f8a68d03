"""The offboard program under hostile or broken input, over real UDP against the lockstep mock: signing (same
key flies; wrong key / no key fails with a clear message), a forged second sender, NaN and implausible state
samples (hold, then hand over), and the observer's bounds at flight level."""
from __future__ import annotations

import asyncio
import math
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.personality import Mode
from offboard.commands.fly import fly_async, load_signing, summary
from offboard.flight.core import EXIT_FAILED, EXIT_HANDOVER, TRACK
from offboard.flightlog import read_log
from offboard.settings import load_mission

from flight_helpers import (LpnRewriter, UdpRelay, altitude_m, key_file, lockstep_mock, start_runner, wait_until,
                            write_mission)

KEY = "5a" * 16 + "c3" * 16
WRONG = "17" * 32


def quiet(s):
    pass


async def test_signed_flight_with_the_same_key(tmp_path):
    path = write_mission(tmp_path, duration_s=2.0, signing_key=str(key_file(tmp_path, "ours.key", KEY)))
    mission = load_mission(path)
    signing = load_signing(mission)
    assert signing is not None
    async with lockstep_mock("px4", signing_key=key_file(tmp_path, "mock.key", KEY)) as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=quiet,
                              install_signals=False, signing=signing)
        assert res.code == 0, res.message
        assert mock.stats.signing.rejected == 0 and not mock.commander.armed
    link = summary(res)["link"]
    assert link["rx_rejected"] == 0 and link["rx_messages"] > 1000
    assert (tmp_path / "ours.key.timestamp").exists()           # persisted: a restart is not a replay


async def test_wrong_key_or_no_key_is_ignored_by_the_autopilot(tmp_path):
    mission = load_mission(write_mission(tmp_path, timeouts={"command_s": 0.6, "heartbeat_s": 3.0}))
    wrong = load_signing(mission, str(key_file(tmp_path, "wrong.key", WRONG)))
    for signing, hint in ((wrong, "refused by signing"), (None, "the autopilot signs its messages")):
        async with lockstep_mock("px4", signing_key=key_file(tmp_path, "mock.key", KEY)) as mock:
            res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=quiet,
                                  install_signals=False, signing=signing)
            assert not mock.commander.armed and mock.stats.setpoints == 0
            assert mock.stats.signing.rejected > 0
        assert res.code == EXIT_FAILED, res.message
        assert "no COMMAND_ACK" in res.message and hint in res.message, res.message
        if signing is not None:
            assert res.link["rx_bad_signature"] > 0 and res.link["dg_rejected"] > 0


async def test_forged_sender_is_ignored_and_counted(tmp_path):
    """A second sender on our port: another system, another component of the autopilot's system, and the
    autopilot's own ids from another address; all inject LOCAL_POSITION_NED far away and HEARTBEATs in Land."""
    mission = load_mission(write_mission(tmp_path, duration_s=4.0))
    async with lockstep_mock("px4") as mock:
        runner, task = start_runner(mission, f"udpout://127.0.0.1:{mock.port}")
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forger.bind(("127.0.0.1", 0))
        try:
            await wait_until(lambda: getattr(runner.stream.core, "phase", None) == TRACK, 15, "tracking")
            target = ("127.0.0.1", runner.link.local_port)
            sent = 0
            land = (4 << 16) | (6 << 24)
            for sysid, compid in ((2, 1), (1, 2), (1, 1)):
                m = mav.MAVLink(None, sysid, compid)
                for _ in range(50):
                    t_ms = int(runner.telemetry.last_state.t_s * 1000) + 1
                    forger.sendto(mav.MAVLink_local_position_ned_message(t_ms, 50.0, 50.0, -20.0, 9, 9, 9
                                                                         ).pack(m), target)
                    forger.sendto(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                                                                 mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, land, 4, 3
                                                                 ).pack(m), target)
                    m.seq = (m.seq + 1) & 0xFF
                    sent += 2
                    await asyncio.sleep(0)          # all of it while tracking (a lockstep flight runs > 10x)
            res = await asyncio.wait_for(task, 30)
        finally:
            forger.close()
            if not task.done():
                task.cancel()
    assert res.code == 0, res.message
    st = runner.link.stats
    assert st.rx_foreign == sent and st.dg_foreign == sent and st.accounted
    assert summary(res)["rmse_position_m"] < 0.15


async def test_single_nan_sample_is_bridged(tmp_path):
    """One NaN LOCAL_POSITION_NED mid-track: the last setpoint is held for it, the flight goes on; the observer's
    estimate in the log stays finite and within d_max."""
    mission = load_mission(write_mission(tmp_path, duration_s=3.0))
    state = {"armed_at": None}

    def change(m):
        if m.time_boot_ms == state.get("target"):
            m.x = math.nan
            return True
        return False

    rewriter = LpnRewriter(change)
    async with lockstep_mock("px4") as mock:
        relay = await UdpRelay(("127.0.0.1", mock.port), mutate=rewriter).start()
        try:
            said = []
            runner, task = start_runner(mission, f"udpout://127.0.0.1:{relay.port}", say=said.append)
            await wait_until(lambda: getattr(runner.stream.core, "phase", None) == TRACK, 15, "tracking")
            state["target"] = int(runner.telemetry.last_state.t_s * 1000) + 200
            res = await asyncio.wait_for(task, 30)
        finally:
            relay.close()
    assert rewriter.changed == 1
    assert res.code == 0, res.message
    assert res.link["bad_samples"] == 1, [s for s in said if "bad" in s]
    cols, phases, cut = read_log(res.log_path)
    d_max = np.asarray(mission.controller.observer.d_max)
    fly = np.array([p in ("takeoff", "track", "land") for p in phases])
    dh = np.column_stack([cols[f"d_hat_{c}"][fly] for c in ("x", "y", "z")])
    assert np.isfinite(dh).all() and (np.abs(dh) <= d_max[:3] + 1e-9).all()
    assert cols["bad_samples"][-1] == 1


async def test_position_jump_holds_then_hands_over(tmp_path):
    """From some sample on every position is 5 m off (an estimator jump): the last good setpoint is held for
    state_check.hold_s, then our setpoints stop, the autopilot's offboard-loss failsafe takes over, we exit 3."""
    mission = load_mission(write_mission(tmp_path, duration_s=20.0, state_check={"hold_s": 0.3}))
    state = {}

    def change(m):
        t0 = state.get("t0")
        if t0 is not None and m.time_boot_ms >= t0:
            m.x += 5.0
            return True
        return False

    async with lockstep_mock("px4") as mock:
        relay = await UdpRelay(("127.0.0.1", mock.port), mutate=LpnRewriter(change)).start()
        try:
            runner, task = start_runner(mission, f"udpout://127.0.0.1:{relay.port}")
            await wait_until(lambda: getattr(runner.stream.core, "phase", None) == TRACK, 15, "tracking")
            state["t0"] = int(runner.telemetry.last_state.t_s * 1000) + 100
            res = await asyncio.wait_for(task, 30)
            await wait_until(lambda: mock.commander.mode is Mode.HOLD, 5, "offboard-loss failsafe (Hold)")
            assert mock.commander.armed and altitude_m(mock) > 0.5
        finally:
            relay.close()
    assert res.code == EXIT_HANDOVER, res.message
    assert "bad state samples for 0.31 s" in res.message and "position jump" in res.message, res.message
    cols, phases, _ = read_log(res.log_path)
    assert phases[-1] == "handover" or "handover" in phases
    events = [e for _, e in cols["_events"]]
    assert any(e.startswith("handover: bad state samples") for e in events), events
    t_hand = cols["t_s"][phases.index("handover")]
    assert abs(t_hand - (state["t0"] / 1000 - 0.01)) < 0.02      # the row of the last good sample
    assert res.link["bad_samples"] >= 30
