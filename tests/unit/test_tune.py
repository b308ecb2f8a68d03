"""`offboard tune`: the parameter mapping, the objective and its constraints, the controller file it writes, and a
tune that improves a deliberately detuned controller (tiny budget, seeded). Also the batch features it relies on:
per-vehicle gains in one batch and the saturation / chatter metrics."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mock_autopilot.batch import BatchParameters, run_batch
from offboard.settings import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs/scenarios/paper_spiral.yaml"


def _short(duration_s: float = 6.0):
    sc = load_scenario(SCENARIO)
    return dataclasses.replace(sc, file=dataclasses.replace(sc.file, duration_s=duration_s))


def _scaled(ctrl, factor: float):
    return dataclasses.replace(ctrl, lambda_per_s=tuple(factor * v for v in ctrl.lambda_per_s),
                               observer=dataclasses.replace(ctrl.observer, gain_per_s=tuple(
                                   factor * v for v in ctrl.observer.gain_per_s)))


def test_batch_per_vehicle_gains_equal_separate_batches():
    sc = _short(2.0)
    p = BatchParameters.of_scenario(sc, 2)
    other = _scaled(sc.controller, 2.0)
    mixed = run_batch(sc, "smc_do", p, controllers=[sc.controller, other])
    alone = [run_batch(sc, "smc_do", p.subset(slice(i, i + 1)), controllers=[c])
             for i, c in enumerate((sc.controller, other))]
    default = run_batch(sc, "smc_do", p.subset(slice(0, 1)))
    for i, single in enumerate(alone):
        np.testing.assert_allclose(mixed.error_norm_m[:, i], single.error_norm_m[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(default.error_norm_m[:, 0], alone[0].error_norm_m[:, 0], rtol=0, atol=1e-12)
    assert np.abs(mixed.error_norm_m[:, 0] - mixed.error_norm_m[:, 1]).max() > 1e-4   # the gains reach the law
    with pytest.raises(ValueError, match="gains only"):
        run_batch(sc, "smc_do", p, controllers=[sc.controller, dataclasses.replace(
            other, allocation=dataclasses.replace(other.allocation, thrust_max_fraction=0.9))])


def test_batch_saturation_and_chatter_metrics():
    sc = _short(2.0)
    p = BatchParameters.of_scenario(sc, 2)
    aggressive = dataclasses.replace(_scaled(sc.controller, 8.0), k_switch=tuple(
        50.0 * v for v in sc.controller.k_switch))
    m = run_batch(sc, "smc_do", p, controllers=[sc.controller, aggressive]).metrics()
    assert 0.0 <= m["saturation_share"][0] < 0.05            # the shipped gains rarely saturate
    assert m["saturation_share"][1] > 5 * max(m["saturation_share"][0], 0.01)
    assert 0.0 < m["command_chatter"][0] < m["command_chatter"][1]
