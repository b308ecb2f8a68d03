"""A plain pymavlink `mavutil` client, using mavutil's own PX4 mode mapping, flies the mock (real UDP)."""
from __future__ import annotations

import asyncio
import time

from pymavlink import mavutil

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_peer import free_udp_port


def _mavutil_flight(port: int, result: dict) -> None:
    """Blocking mavutil session (runs in a thread): heartbeat, mode, arm, offboard climb, Hold."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        hb = conn.wait_heartbeat(timeout=5)
        assert hb is not None, "no heartbeat"
        result["autopilot"] = hb.autopilot
        result["first_mode"] = conn.flightmode

        def stream(thrust: float, seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                conn.mav.set_attitude_target_send(0, conn.target_system, conn.target_component, 7,
                                                  [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)
                conn.recv_match(blocking=True, timeout=0.02)

        stream(0.2, 0.5)                                   # pre-stream, as PX4 wants before OFFBOARD
        conn.set_mode("OFFBOARD")
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        result["mode_ack"] = ack.result if ack else None
        stream(0.2, 0.2)
        conn.arducopter_arm()
        deadline = time.monotonic() + 5
        while not conn.motors_armed() and time.monotonic() < deadline:
            stream(0.2, 0.05)
            conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        result["armed"] = bool(conn.motors_armed())
        stream(0.72, 2.5)
        pos = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2)
        result["z"] = pos.z if pos else None
        conn.set_mode("LOITER")
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and conn.flightmode == "LOITER":
                break
        result["final_mode"] = conn.flightmode
        conn.motors_armed_wait()                           # still armed: returns on the next heartbeat
        result["still_armed"] = bool(conn.motors_armed())
    finally:
        conn.close()


async def test_mavutil_client_flies_offboard_and_holds():
    port = free_udp_port()
    async with MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=("127.0.0.1", port), speed=2.0)) as mock:
        result: dict = {}
        await asyncio.to_thread(_mavutil_flight, port, result)
        assert result["autopilot"] == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert result["first_mode"] == "LOITER"
        assert result["mode_ack"] == mavutil.mavlink.MAV_RESULT_ACCEPTED
        assert result["armed"] is True
        assert result["z"] is not None and result["z"] < -1.0, result
        assert result["final_mode"] == "LOITER"
        assert result["still_armed"] is True
        assert mock.commander.mode.name == "HOLD"
        assert mock.stats.rx_bad == 0
