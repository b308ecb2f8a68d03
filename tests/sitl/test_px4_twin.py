"""The mock twin of PX4 SIH gives PX4's numbers: the paper spiral (configs/missions/px4_sih.yaml) flown with
`offboard fly` on real PX4 SITL (SIH, EKF2; a fresh boot) and on `mock-autopilot --vehicle sih_quad.yaml` in
lockstep (real UDP; the mean of three estimator seeds, a single flight on either varies by about +-15 %): the
position RMSE after 5 s within 0.7-1.3x of each other.

Two of the four pairs are flown here (their PX4 side is the session's shared px4_sih flight); all four,
twice each on PX4, are in docs/mock.md.
Run: PX4_SITL_BUILD=path/to/build/px4_sitl_default python -m pytest -q tests/sitl -m px4_sitl."""
from __future__ import annotations

import numpy as np
import pytest

from mock_autopilot.settings import load_sim_vehicle
from offboard.commands.fly import fly_async, summary
from offboard.settings import load_mission
from sitl_harness import ROOT, mission_variant

pytestmark = pytest.mark.px4_sitl

MISSION = ROOT / "configs" / "missions" / "px4_sih.yaml"
TWIN = ROOT / "configs" / "vehicles" / "sih_quad.yaml"
WIND_SCENARIO = ROOT / "configs" / "scenarios" / "sih_wind.yaml"
SEEDS = (1, 2, 3)


async def _twin_rmse(mission_path, wind_n_m_s: float) -> list[float]:
    from mock_autopilot.server import MockAutopilot, MockOptions
    out = []
    for seed in SEEDS:
        # the mission ends in PX4's own Land: the mock then runs by itself, at 8x real time (the RMSE is the
        # tracking's; tests/integration/flight_helpers.FAST_IDLE_SPEED)
        opts = MockOptions(bind=("127.0.0.1", 0), remote=None, lockstep=True, autopilot="px4",
                           vehicle=load_sim_vehicle(TWIN), seed=seed, lockstep_grace_s=1.0, lockstep_idle_speed=8.0,
                           scenario_path=WIND_SCENARIO if wind_n_m_s else None)
        mock = MockAutopilot(opts)
        await mock.start()
        try:
            res = await fly_async(load_mission(mission_path), connect=f"udpout://127.0.0.1:{mock.port}",
                                  say=lambda s: None, install_signals=False)
        finally:
            await mock.stop()
        m = summary(res)
        assert m is not None, res.message
        out.append(m["rmse_position_after_5s_m"])
    return out


@pytest.mark.parametrize("law,wind_n_m_s", [("smc_do", 0.0), ("smc", 3.0)], ids=["smc_do-calm", "smc-wind3n"])
async def test_mock_twin_rmse_within_0_7_to_1_3_of_px4(tmp_path, px4_sih_flight, law, wind_n_m_s):
    f = px4_sih_flight(law, wind_n_m_s).flight
    assert f.summary is not None, f"PX4 flight did not track\n{f.describe()}"
    real = f.summary["rmse_position_after_5s_m"]
    twin = await _twin_rmse(mission_variant(MISSION, tmp_path, name="twin.yaml", law=law,
                                            log_path=str(tmp_path / "twin.csv")), wind_n_m_s)
    ratio = float(np.mean(twin)) / real
    assert 0.7 <= ratio <= 1.3, f"RMSE after 5 s: mock twin {twin} (mean {np.mean(twin):.3f}) vs PX4 {real:.3f} m"
