"""The paper's spiral experiment in simulation: SMC+DO beats SMC by the required margins (RMSE ratio and estimate
error)."""
import pytest

from mock_autopilot.sim import run_scenario
from offboard.report import metrics
from mock_autopilot.settings import load_scenario

SCENARIO = "configs/scenarios/paper_spiral.yaml"


@pytest.fixture(scope="module")
def runs():
    sc = load_scenario(SCENARIO)
    return {(law, out): metrics(run_scenario(sc, law, out).series())
            for law in ("smc", "smc_do") for out in ("torque", "attitude")}


def test_torque_output_matches_the_paper_claims(runs):
    smc, do = runs[("smc", "torque")], runs[("smc_do", "torque")]
    assert do["rmse_position_after_5s_m"] <= 0.25 * smc["rmse_position_after_5s_m"]
    assert do["rmse_yaw_rad"] <= 0.5 * smc["rmse_yaw_rad"]
    for ch in ("x", "y", "z", "yaw"):
        assert do["disturbance_estimate_relative"][ch] < 0.10, ch
    assert smc["disturbance_estimate_relative"]["x"] is None  # SMC has no observer


def test_attitude_output_matches_the_paper_claims(runs):
    smc, do = runs[("smc", "attitude")], runs[("smc_do", "attitude")]
    assert do["rmse_position_after_5s_m"] <= 0.3 * smc["rmse_position_after_5s_m"]
    assert do["disturbance_estimate_relative"]["yaw"] is None  # attitude output estimates x, y, z only
    for ch in ("x", "y", "z"):
        assert do["disturbance_estimate_relative"][ch] < 0.10, ch


def test_smc_error_is_real_not_zero(runs):
    """Guard against a vacuous comparison: the disturbance does push SMC off the path."""
    assert runs[("smc", "torque")]["rmse_position_after_5s_m"] > 0.03
