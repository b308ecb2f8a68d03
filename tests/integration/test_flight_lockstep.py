"""Full flights over real UDP against the lockstep mock: PX4 and ArduPilot personalities, and the log."""
from __future__ import annotations

import numpy as np
import pytest

from offboard.commands.fly import fly_async, summary
from offboard.flightlog import read_log
from offboard.settings import load_mission

from flight_helpers import lockstep_mock, write_mission


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_full_flight_lands_and_disarms(tmp_path, autopilot):
    mission = load_mission(write_mission(tmp_path))
    async with lockstep_mock(autopilot) as mock:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
        assert res.code == 0, res.message
        assert not mock.commander.armed
    m = summary(res)
    assert m is not None and m["rmse_position_m"] < 0.15
    assert m["link"]["rx_bad"] == 0 and m["link"]["tx_errors"] == 0
    cols, phases, cut = read_log(res.log_path)
    assert cut == 0
    assert {"prestream", "takeoff", "track", "land", "touchdown"} <= set(phases)
    # the log's tracking rows give the same error as the in-memory summary
    track = np.array([p == "track" for p in phases])
    err = np.sqrt(cols["err_x_m"][track] ** 2 + cols["err_y_m"][track] ** 2 + cols["err_z_m"][track] ** 2)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(m["rmse_position_m"], rel=1e-3)
    # the mock publishes the true disturbance: logged while flying
    assert np.isfinite(cols["d_true_x"][track]).all()


async def test_flight_with_rates_and_torque_outputs(tmp_path):
    for output in ("rates", "torque"):
        mission = load_mission(write_mission(tmp_path, f"{output}.yaml", output=output, duration_s=3.0,
                                             log_path=str(tmp_path / f"{output}.csv")))
        async with lockstep_mock("px4") as mock:
            res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                                  install_signals=False)
        assert res.code == 0, (output, res.message)
        assert summary(res)["rmse_position_m"] < 0.3, output


async def test_streams_off_turns_the_unread_streams_off(tmp_path):
    """The mission option `streams_off`: before the flight the autopilot is asked to stop those streams; the
    flight still has everything it reads."""
    from pymavlink.dialects.v20 import common as mavlink
    off = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    mission = load_mission(write_mission(tmp_path, duration_s=2.0, streams_off=["ATTITUDE", "global_position_int"]))
    async with lockstep_mock("px4") as mock:
        on_before = [mock.streams.table[m][0] for m in off]
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
        assert res.code == 0, res.message
        assert all(v > 0 for v in on_before) and [mock.streams.table[m][0] for m in off] == [0, 0]
        accepted = mock.stats.commands.get((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED), 0)
        assert accepted >= 3 + len(off)          # the state sample's streams, EXTENDED_SYS_STATE, the two off
        assert mock.streams.table[mavlink.MAVLINK_MSG_ID_ALTITUDE][0] > 0     # the others untouched


async def test_a_sample_in_one_datagram_with_the_first_heartbeat_is_answered(tmp_path):
    """A router or an ArduPilot-style autopilot may pack the HEARTBEAT and a state sample into one datagram. The
    sample then arrives while the program is still setting up for the autopilot it has just found: it must be kept
    and answered, not taken and left unanswered (a lockstep autopilot would wait for that answer forever, and the
    copies it re-sends are duplicates of a sample already seen)."""
    from pymavlink.dialects.v20 import common as mavlink

    from flight_helpers import UdpRelay

    joined: list = []
    held: list = []

    def join_heartbeat_with_next(data: bytes):
        if held:                                    # the held HEARTBEAT datagram goes out with this one
            joined.append(data[7] | data[8] << 8 | data[9] << 16)
            return held.pop() + data
        if not joined and data[0] == 0xFD and data[7] == mavlink.MAVLINK_MSG_ID_HEARTBEAT and data[8:10] == b"\0\0":
            held.append(data)
            return None
        return data

    mission = load_mission(write_mission(tmp_path, duration_s=1.0))
    async with lockstep_mock("px4", lockstep_grace_s=0.2) as mock:
        relay = await UdpRelay(("127.0.0.1", mock.port), mutate=join_heartbeat_with_next).start()
        try:
            res = await fly_async(mission, connect=f"udpout://127.0.0.1:{relay.port}", say=lambda s: None,
                                  install_signals=False)
        finally:
            relay.close()
    assert joined and joined[0] == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION     # the sample came with it
    assert res.code == 0, res.message
