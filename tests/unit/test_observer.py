"""The disturbance observer: error decays at the rate its gain sets (eq. 15), bounded, never NaN."""
import math

import numpy as np
import pytest

from nominal_plant import D_TRUE, MODEL, euler_substep
from offboard.control.observer import DisturbanceObserver, decay_factor


def run_nominal_plant(observer, n=200, dt=0.01, d=D_TRUE, use_acceleration=False):
    """Exact fully actuated nominal plant M q'' + C q' + G = u + d, with u = G (hover) plus a small wobble."""
    q = np.array([0, 0, -1.0, 0.05, -0.05, 0.2])
    q_dot = np.zeros(6)
    errors = []
    for k in range(n):
        t = k * dt
        d_hat = observer.update(t, q, q_dot, None)
        errors.append(d - d_hat)
        u = MODEL.gravity_vector + 0.1 * np.sin(np.arange(6) + t)
        observer.record_input(u)
        # integrate the nominal model finely over the step with u and d held
        sub = 50
        for _ in range(sub):
            q, q_dot = euler_substep(q, q_dot, u, d, dt / sub)
    return np.array(errors)


@pytest.mark.parametrize("form", ["auxiliary", "acceleration"])
def test_error_decays_as_exp_minus_l_t(form):
    gain = np.array([5.0, 10.0, 20.0, 8.0, 15.0, 30.0])
    obs = DisturbanceObserver(MODEL, gain, d_max=np.full(6, 100.0), form=form)
    dt = 0.01
    err = run_nominal_plant(obs, n=60, dt=dt)
    # d^_0 = 0; each step relaxes the error by exp(-L dt), so d~(t_k) = exp(-L t_k) d (eq. 15 with d' = 0)
    for k in (1, 10, 30):
        expected = D_TRUE * np.array([decay_factor(g, k * dt) for g in gain])
        tol = 0.01 * np.abs(D_TRUE) + 5e-5
        # the acceleration form differentiates the Euler rates numerically: exact on x, y, z only
        ch = slice(0, 6) if form == "auxiliary" else slice(0, 3)
        assert np.all(np.abs(err[k] - expected)[ch] <= tol[ch]), (k, err[k], expected)


def test_estimate_is_bounded_by_d_max():
    d_max = np.array([0.5, 0.5, 0.5, 0.01, 0.01, 0.01])
    obs = DisturbanceObserver(MODEL, np.full(6, 20.0), d_max=d_max)
    run_nominal_plant(obs, n=50)
    assert np.all(np.abs(obs.d_hat) <= d_max + 1e-12)
    assert np.allclose(np.abs(obs.d_hat), d_max)


def test_non_finite_samples_are_skipped_and_counted():
    obs = DisturbanceObserver(MODEL, np.full(6, 20.0), d_max=np.full(6, 10.0))
    run_nominal_plant(obs, n=20)
    before = obs.d_hat.copy()
    bad = np.full(6, np.nan)
    out = obs.update(1.0, bad, bad)
    obs.record_input(bad)
    assert np.all(np.isfinite(out)) and np.allclose(out, before)
    assert obs.rejected_samples == 2


def test_observer_uses_the_applied_input():
    """Feeding the requested instead of the applied input would show up as a fake disturbance."""
    obs = DisturbanceObserver(MODEL, np.full(6, 50.0), d_max=np.full(6, 100.0), channels=(0, 1, 2))
    q, q_dot = np.array([0, 0, -1.0, 0, 0, 0]), np.zeros(6)
    for k in range(100):  # hovering exactly: applied thrust = m g, nothing moves
        obs.update(k * 0.01, q, q_dot)
        obs.record_input(MODEL.gravity_vector)
    assert np.allclose(obs.d_hat, 0.0, atol=1e-9)
    assert math.isclose(decay_factor(20.0, 0.05), math.exp(-1.0))
