"""Stability of the stable-form SMC / SMC+DO law (s = e' + Lambda e, switching term subtracted)."""
import dataclasses

import numpy as np
import pytest

from offboard.build import build_controller
from mock_autopilot.settings import DisturbanceSettings, load_scenario

SCENARIO = "configs/scenarios/paper_spiral.yaml"


def nominal_closed_loop(law: str, n: int = 2000, dt: float = 0.005):
    """The paper's fully actuated nominal model driven by the 6-channel law, d = 0: returns V(t), |e|(t)."""
    sc = load_scenario(SCENARIO)
    ctrl = build_controller(sc.vehicle, sc.controller, law, "torque")
    model = ctrl.model
    q = np.array([0.5, -0.4, -0.5, 0.2, -0.15, 0.6])
    q_dot = np.array([0.3, 0.2, -0.1, 0.5, -0.3, 0.2])
    v, err = [], []
    for k in range(n):
        t = k * dt
        w = 0.4
        q_d = np.array([np.cos(w * t), np.sin(w * t), -1 - 0.1 * t, 0.0, 0.0, 0.5 * np.sin(w * t)])
        qd_dot = np.array([-w * np.sin(w * t), w * np.cos(w * t), -0.1, 0, 0, 0.5 * w * np.cos(w * t)])
        qd_ddot = np.array([-w * w * np.cos(w * t), -w * w * np.sin(w * t), 0, 0, 0, -0.5 * w * w * np.sin(w * t)])
        u, s = ctrl.generalized_law(q, q_dot, q_d, qd_dot, qd_ddot)
        v.append(0.5 * float(s @ s))
        err.append(np.linalg.norm(q - q_d))
        sub = 10
        for _ in range(sub):  # exact-ish integration, u held (zero-order hold)
            m = model.mass_matrix(q)
            c = model.coriolis_matrix(q, q_dot)
            q_ddot = np.linalg.solve(m, u - c @ q_dot - model.gravity_vector)
            q_dot = q_dot + q_ddot * dt / sub
            q = q + q_dot * dt / sub
    return np.array(v), np.array(err)


@pytest.mark.parametrize("law", ["smc", "smc_do"])
def test_lyapunov_function_decreases_in_the_nominal_case(law):
    v, err = nominal_closed_loop(law)
    dv = np.diff(v)
    # V = s^T s / 2 decreases at every step until the zero-order-hold floor of the discrete loop (~1e-9)
    assert np.all((dv < 0) | (v[1:] < 1e-8)), dv[dv >= 0][:5]
    assert v[-1] < 1e-6 * v[0]
    assert err[-1] < 1e-3


def no_disturbance_scenario(output: str):
    sc = load_scenario(SCENARIO)
    sf = dataclasses.replace(sc.file, disturbance=DisturbanceSettings(), duration_s=15.0, output=output)
    return dataclasses.replace(sc, file=sf)


@pytest.mark.parametrize("output", ["torque", "attitude"])
@pytest.mark.parametrize("law", ["smc", "smc_do"])
def test_both_laws_converge_without_disturbance(law, output):
    from mock_autopilot.sim import run_scenario
    r = run_scenario(no_disturbance_scenario(output), law)
    late = r.t_s >= 10.0
    err = np.linalg.norm(r.position_ned_m - r.reference_ned_m, axis=1)
    assert err[late].max() < 0.02, err[late].max()
