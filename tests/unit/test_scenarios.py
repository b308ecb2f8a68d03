"""SMC+DO is never worse than SMC on the shipped scenarios (configs/scenarios): model and hover-thrust mismatch,
wind with Dryden turbulence, a 1-cosine gust, fast references up to ~4 m/s (spiral, lemniscate), and the PX4 SIH
twin, with torque, attitude and rates output: RMSE after 5 s and worst error (both laws read the same controller
file; only the observer differs)."""
import pytest

from offboard.report import metrics
from mock_autopilot.settings import load_scenario

SCENARIOS = ["mismatch", "dryden_wind", "gust", "fast_spiral", "fast_lemniscate", "sih_spiral"]


@pytest.mark.parametrize("output", ["torque", "attitude", "rates"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_smc_do_is_never_worse_than_smc(name, output):
    from mock_autopilot.sim import run_scenario
    sc = load_scenario(f"configs/scenarios/{name}.yaml")
    smc, do = (metrics(run_scenario(sc, law, output).series()) for law in ("smc", "smc_do"))
    assert do["rmse_position_after_5s_m"] <= smc["rmse_position_after_5s_m"], (smc, do)
    assert do["max_position_error_m"] <= smc["max_position_error_m"], (smc, do)


def test_fast_references_reach_4_m_s():
    """The fast scenarios are what they say: peak reference speed 3.5-4 m/s."""
    import numpy as np
    from offboard.build import build_trajectory
    for name in ("fast_spiral", "fast_lemniscate"):
        sc = load_scenario(f"configs/scenarios/{name}.yaml")
        traj = build_trajectory(sc.file.trajectory, name, sc.file.duration_s)
        speed = max(float(np.linalg.norm(traj.sample(t).velocity_ned_m_s)) for t in np.arange(0.0, 20.0, 0.05))
        assert 3.5 <= speed <= 4.0, (name, speed)
