"""The mock twin of PX4 SIH over real UDP (`--vehicle configs/vehicles/sih_quad.yaml`): MPC_THR_HOVER as PX4 SIH
answers it, the telemetry is an estimate (not the truth), the estimator reset after lift-off reaches the flight as
ODOMETRY reset_counter, and a lockstep flight is deterministic for a seed and differs between seeds."""
from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from mock_autopilot.server import MockAutopilot, MockOptions
from mock_autopilot.settings import load_sim_vehicle
from offboard.commands.fly import fly_async, summary
from offboard.settings import load_mission

from flight_helpers import FAST_IDLE_SPEED, ROOT, write_mission
from mock_peer import Peer

TWIN = load_sim_vehicle(ROOT / "configs" / "vehicles" / "sih_quad.yaml")


async def test_twin_reports_px4s_hover_thrust_and_an_estimate():
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, speed=4.0, vehicle=TWIN, seed=3))
    await mock.start()
    peer = await Peer.open(mock.address)
    try:
        peer.send(peer.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await peer.wait("HEARTBEAT", timeout=3)
        since = len(peer.msgs)
        peer.send(peer.mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
        pv = await peer.wait("PARAM_VALUE", lambda m: m.param_id == "MPC_THR_HOVER", since=since)
        assert pv.param_value == pytest.approx(0.5) and TWIN.hover_thrust == pytest.approx(0.4903, abs=1e-4)
        od = await peer.wait("ODOMETRY", since=since)
        assert od.reset_counter == 13                         # PX4 SIH's count after boot, before lift-off
        lpn = await peer.wait("LOCAL_POSITION_NED", since=since)
        truth = mock.plant.dynamics.state.position_ned_m      # on the ground at the origin
        err = np.array([lpn.x, lpn.y, lpn.z]) - truth
        assert 1e-3 < np.linalg.norm(err) < 1.5               # an estimate: off by EKF2-sized errors
    finally:
        peer.close()
        await mock.stop()


async def _fly(tmp_path, seed: int, name: str):
    mission = load_mission(write_mission(
        tmp_path, f"{name}.yaml", vehicle=str(ROOT / "configs" / "vehicles" / "sih_quad.yaml"),
        controller=str(ROOT / "configs" / "controllers" / "px4_sih.yaml"), hover_thrust=0.5,
        landing={"mode": "autopilot"},                        # as configs/missions/px4_sih.yaml
        log_path=str(tmp_path / f"{name}.csv")))
    mock = MockAutopilot(MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, vehicle=TWIN, seed=seed,
                                     lockstep_grace_s=1.0, lockstep_idle_speed=FAST_IDLE_SPEED))
    await mock.start()
    try:
        res = await fly_async(mission, connect=f"udpout://127.0.0.1:{mock.port}", say=lambda s: None,
                              install_signals=False)
        counter = mock.streams.estimator.reset_counter
    finally:
        await mock.stop()
    return res, counter


async def test_twin_flight_is_seeded_and_sees_the_estimator_reset(tmp_path):
    a, counter = await _fly(tmp_path, 1, "a")
    b, _ = await _fly(tmp_path, 1, "b")
    c, _ = await _fly(tmp_path, 2, "c")
    for res in (a, b, c):
        assert res.code == 0, res.message
    ma, mb, mc = summary(a), summary(b), summary(c)
    assert counter == 14                                      # one reset after lift-off
    assert ma["link"]["bad_samples"] >= 1                     # ... announced: the flight held over it
    assert ma["rmse_position_m"] == mb["rmse_position_m"]     # lockstep + seed: the same flight
    assert ma["rmse_position_m"] != mc["rmse_position_m"]
    assert 0.005 < ma["rmse_position_m"] < 0.3
