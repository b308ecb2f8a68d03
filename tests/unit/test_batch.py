"""The batch simulator (the scalar kernels over N vehicles) equals N single runs of run_scenario (to 1e-9), with
per-vehicle truth, model errors and Dryden seeds, in both outputs."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mock_autopilot.batch import BatchParameters, run_batch
from mock_autopilot.sim import run_scenario
from mock_autopilot.settings import load_scenario


ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scenario():
    sc = load_scenario(ROOT / "configs/scenarios/paper_spiral.yaml")
    dist = dataclasses.replace(sc.file.disturbance,
                               dryden=dataclasses.replace(sc.file.disturbance.dryden, enabled=True))
    return dataclasses.replace(sc, file=dataclasses.replace(sc.file, duration_s=2.5, disturbance=dist))


@pytest.fixture(scope="module")
def params(scenario):
    p0 = BatchParameters.of_scenario(scenario, 3)
    return BatchParameters(mass_kg=p0.mass_kg * np.array([1.0, 1.15, 0.85]),
                           inertia_kg_m2=p0.inertia_kg_m2 * np.array([1.0, 0.8, 1.2])[:, None],
                           mass_scale=np.array([1.0, 1 / 1.15, 1.1]), inertia_scale=np.array([1.0, 1.25, 0.9]),
                           hover_thrust_scale=np.array([1.0, 0.92, 1.07]), seed=np.array([1, 2, 3]))


@pytest.mark.parametrize("law, output", [("smc", "torque"), ("smc_do", "torque"), ("smc_do", "attitude")])
def test_batch_equals_single_runs(scenario, params, law, output):
    res = run_batch(scenario, law, params, record=True, output=output)
    for i in range(params.n):
        single = run_scenario(params.vehicle_scenario(scenario, i), law, output)
        np.testing.assert_allclose(res.position_ned_m[:, i], single.position_ned_m, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.d_hat[:, i], single.d_hat, rtol=0, atol=1e-9)
        err = np.linalg.norm(single.position_ned_m - single.reference_ned_m, axis=1)
        np.testing.assert_allclose(res.error_norm_m[:, i], err, rtol=0, atol=1e-9)
    # the vehicles really differ (parameters and seeds reach the physics)
    assert np.abs(res.position_ned_m[:, 0] - res.position_ned_m[:, 1]).max() > 1e-4


def test_batch_metrics_match_report(scenario, params):
    from offboard.report import metrics
    res = run_batch(scenario, "smc_do", params)
    m = res.metrics()
    single = metrics(run_scenario(params.vehicle_scenario(scenario, 2), "smc_do").series())
    for key in ("rmse_position_m", "rmse_position_after_5s_m", "max_position_error_m"):
        if np.isnan(single[key]):
            assert np.isnan(m[key][2])
        else:
            assert m[key][2] == pytest.approx(single[key], abs=1e-9)


def test_parameters_validate_shapes(scenario):
    p = BatchParameters.of_scenario(scenario, 2)
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        dataclasses.replace(p, inertia_kg_m2=np.ones((3, 3)))
    with pytest.raises(ValueError, match="output"):
        run_batch(scenario, "smc", p, output="rates")


def test_mixed_batch_equals_single_law_batches(scenario, params):
    both = params.tiled(2)
    mixed = run_batch(scenario, ["smc"] * 3 + ["smc_do"] * 3, both, record=True)
    for k, law in enumerate(("smc", "smc_do")):
        alone = run_batch(scenario, law, params, record=True)
        np.testing.assert_array_equal(mixed.position_ned_m[:, 3 * k:3 * k + 3], alone.position_ned_m)
        if law == "smc_do":
            np.testing.assert_array_equal(mixed.d_hat[:, 3:], alone.d_hat)
        else:
            assert not mixed.d_hat[:, :3].any()
    with pytest.raises(ValueError, match="laws for"):
        run_batch(scenario, ["smc"] * 2, params)
