"""The law told about the loop it drives (docs/control-law.md): error prediction over the autopilot's attitude
delay, the lagged thrust fed to the observer, the complementary velocity, the filtered estimate, the smooth entry.

The closed loops here are pure: a point mass whose thrust acts along the attitude setpoint of `delay_steps` ticks
ago (the autopilot's attitude loop as a pure delay) with a first-order thrust lag, integrated in small steps."""
import dataclasses
import math

import numpy as np
import pytest

from offboard.build import build_controller
from offboard.control.law import LoopModel, lag_step
from offboard.control.types import Reference, VehicleState
from offboard.frames import GRAVITY_M_S2, quat_to_rotation
from mock_autopilot.settings import load_scenario
from offboard.trajectory import Entry, Lemniscate, Spiral, _Yaw

SIH = "configs/scenarios/sih_spiral.yaml"


def sih(prediction_s=None, **loop):
    """(vehicle, controller settings) of the PX4 SIH scenario with fixed translational gains (Lambda 2, K_s 1.5,
    K 2, kappa 2: these tests are of the law, not of the shipped tuning), the loop section changed as given."""
    sc = load_scenario(SIH)
    lp = sc.controller.loop
    if prediction_s is not None:
        lp = dataclasses.replace(lp, prediction_s=prediction_s)
    lp = dataclasses.replace(lp, **loop)
    c = sc.controller
    fixed = dict(lambda_per_s=(2.0, 2.0, 2.0) + c.lambda_per_s[3:],
                 k_linear_per_s=(1.5, 1.5, 1.5) + c.k_linear_per_s[3:],
                 k_switch=(2.0, 2.0, 2.0) + c.k_switch[3:], kappa=(2.0, 2.0, 2.0) + c.kappa[3:])
    return sc.vehicle, dataclasses.replace(c, loop=lp, **fixed)


def delayed_point_mass(law: str, prediction_s: float, delay_s: float, thrust_tau_s: float = 0.05,
                       force_ned_n=(0.0, 0.0, 0.0), n: int = 2500, dt: float = 0.004, p0=(0.6, -0.5, -1.4),
                       blend_rad_s: float = 0.0, model_tau_s: float | None = None):
    """Hover at [0, 0, -1] from p0: returns (t, |e|, V = s^T s / 2 of the actual error, d^) per tick. The law's
    thrust-lag model is model_tau_s (default: the plant's thrust_tau_s)."""
    model_tau_s = thrust_tau_s if model_tau_s is None else model_tau_s
    vehicle, ctrl_s = sih(prediction_s, thrust_time_constant_s=model_tau_s, velocity_blend_rad_s=blend_rad_s)
    ctrl = build_controller(vehicle, ctrl_s, law, "attitude", hover_thrust=vehicle.hover_thrust)
    m = vehicle.mass_kg
    lam = np.asarray(ctrl_s.lambda_per_s[:3])
    p, v = np.array(p0, dtype=float), np.zeros(3)
    hover_q = np.array([1.0, 0.0, 0.0, 0.0])
    delay_steps = int(round(delay_s / dt))
    queue = [(hover_q, m * GRAVITY_M_S2)] * (delay_steps + 1)
    thrust_n = m * GRAVITY_M_S2
    ref = Reference(np.array([0.0, 0.0, -1.0]), np.zeros(3), np.zeros(3))
    force = np.asarray(force_ned_n, dtype=float)
    out_t, out_e, out_v, out_d = [], [], [], []
    for k in range(n):
        t = k * dt
        q_applied, thrust_cmd = queue[0]
        st = VehicleState(t, p.copy(), v.copy(), q_applied.copy(), np.zeros(3))
        out = ctrl.update(t, st, ref)
        e, e_dot = p - ref.position_ned_m, v
        s = e_dot + lam * e
        out_t.append(t)
        out_e.append(float(np.linalg.norm(e)))
        out_v.append(0.5 * float(s @ s))
        out_d.append(out.d_hat[:3])
        queue = queue[1:] + [(out.attitude_sp, out.thrust_n)]
        bz = quat_to_rotation(q_applied)[:, 2]
        sub = 4
        for _ in range(sub):
            thrust_n = lag_step(thrust_n, thrust_cmd, thrust_tau_s, dt / sub)[0]
            a = (-thrust_n * bz + force) / m + np.array([0.0, 0.0, GRAVITY_M_S2])
            v = v + a * dt / sub
            p = p + v * dt / sub
    return np.array(out_t), np.array(out_e), np.array(out_v), np.array(out_d)


@pytest.mark.parametrize("law", ["smc", "smc_do"])
def test_predicted_law_converges_and_v_decreases_behind_a_delayed_attitude_loop(law):
    """Nominal case of the changed law: the autopilot's attitude loop is the delay the prediction is told (0.1 s),
    no disturbance. The error converges and V = s^T s / 2 decreases from one 0.5 s window to the next (it may
    not at every tick: the prediction holds the applied acceleration over the horizon)."""
    t, err, v, _ = delayed_point_mass(law, prediction_s=0.1, delay_s=0.1)
    assert err[-1] < 1e-3 and v[-1] < 1e-6 * v[0]
    win = int(0.5 / (t[1] - t[0]))
    peaks = np.array([v[i:i + win].max() for i in range(0, len(v) - win, win)])
    assert np.all((np.diff(peaks) < 0) | (peaks[1:] < 1e-9)), peaks


def test_prediction_is_what_keeps_the_delayed_loop_damped():
    """The same delayed loop with the prediction off rings (the gains are for a loop that knows its delay):
    its worst error after 2 s is several times the predicted law's (so the test above can fail)."""
    t, err_pred, _, _ = delayed_point_mass("smc", prediction_s=0.1, delay_s=0.15)
    _, err_plain, _, _ = delayed_point_mass("smc", prediction_s=0.0, delay_s=0.15)
    late = t > 2.0
    assert err_plain[late].max() > 3.0 * err_pred[late].max()


def test_observer_fed_the_lagged_thrust_learns_only_the_disturbance():
    """A constant 0.8 N push east, a 0.05 s thrust lag: the estimate converges to it and stays there; told that
    the thrust is instantaneous, the observer carries the lag in its estimate while the thrust moves."""
    force = (0.0, 0.8, -0.5)
    t, err, _, d = delayed_point_mass("smc_do", prediction_s=0.1, delay_s=0.1, force_ned_n=force)
    late = t > 6.0
    assert np.allclose(d[late].mean(axis=0), force, atol=0.02)
    assert err[-1] < 5e-3
    t, _, _, d0 = delayed_point_mass("smc_do", prediction_s=0.1, delay_s=0.1, force_ned_n=force, model_tau_s=0.0,
                                     n=400)
    # while the thrust moves (0.3-1.6 s): the z estimate error with the thrust-lag model is a fraction of the
    # error of the observer told the thrust is instantaneous
    moving = (t > 0.3) & (t < 1.6)
    rms = [float(np.sqrt(np.mean((dd[:400][moving, 2] - force[2]) ** 2))) for dd in (d, d0)]
    assert rms[0] < 0.5 * rms[1], rms


def test_complementary_velocity_follows_a_position_that_drifts_against_its_velocity():
    """An estimator whose position moves at 0.2 m/s north while its velocity says 0: with the blend the law's
    e' sees the drift (s tracks it), without it the law believes the vehicle is at rest."""
    vehicle, ctrl_s = sih(0.0, velocity_blend_rad_s=5.0)
    ctrl = build_controller(vehicle, ctrl_s, "smc", "attitude")
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    lam = ctrl_s.lambda_per_s[0]
    dt = 0.008
    for k in range(400):
        t = k * dt
        st = VehicleState(t, np.array([0.2 * t, 0.0, 0.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
        out = ctrl.update(t, st, ref)
    assert math.isclose(out.s[0], 0.2 + lam * 0.2 * t, abs_tol=1e-3)
    ctrl.reset()
    out = ctrl.update(0.0, st, ref)
    assert math.isclose(out.s[0], lam * 0.2 * t, abs_tol=1e-9)        # after a reset: the reported velocity


def test_estimate_filter_is_first_order():
    """The estimate fed forward is d^ low-passed at output_filter_rad_s: after a step of the observer's estimate,
    1 - exp(-w t) of it."""
    lm = LoopModel(d_filter_rad_s=10.0)
    from offboard.control.law import CTRL_STATE_SIZE, filtered_estimate
    state = np.zeros(CTRL_STATE_SIZE)
    d = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(10):
        out = filtered_estimate(lm.params, state, 0.01, d)
    assert math.isclose(out[0], 1.0 - math.exp(-10.0 * 0.1), rel_tol=1e-12)


@pytest.mark.parametrize("path", [
    Spiral((0, 0, 0), 2.0, 0.4189, 1.0, 0.1, 0.0, _Yaw("oscillate", 0.0, 0.5, 0.4189)),
    Lemniscate((0, 0, 0), 3.0, 0.9, 1.5)])
def test_entry_starts_at_rest_and_joins_the_path(path):
    entry = Entry(path, 2.0)
    p, v, a, yaw, yaw_rate, yaw_acc = entry.sample_tuple(0.0)
    assert p == path.sample_tuple(0.0)[0] and np.allclose(v, 0.0) and np.allclose(a, 0.0) and yaw_rate == 0.0
    for t in (0.3, 1.1, 1.9, 2.5, 7.0):   # derivatives consistent (finite differences)
        h = 1e-5
        pa, va, aa, ya, yra, _ = entry.sample_tuple(t - h)
        pb, vb, ab, yb, yrb, _ = entry.sample_tuple(t + h)
        _, v, a, _, yr, ya_ = entry.sample_tuple(t)
        assert np.allclose((np.array(pb) - pa) / (2 * h), v, atol=1e-6)
        assert np.allclose((np.array(vb) - va) / (2 * h), a, atol=1e-5)
        assert math.isclose((yb - ya) / (2 * h), yr, abs_tol=1e-6) and math.isclose((yrb - yra) / (2 * h), ya_,
                                                                                      abs_tol=1e-5)
    assert entry.sample_tuple(5.0) == path.sample_tuple(4.0)          # after T: the path T / 2 behind


def test_entry_removes_the_start_spike_in_simulation():
    """The paper spiral from a hover, attitude output: with entry_s the worst error is a small fraction."""
    from mock_autopilot.sim import run_scenario
    from offboard.report import metrics
    sc = load_scenario("configs/scenarios/paper_spiral.yaml")
    worst = {}
    for entry_s in (0.0, 2.0):
        sf = dataclasses.replace(sc.file, duration_s=8.0, output="attitude",
                                 trajectory=dataclasses.replace(sc.file.trajectory, entry_s=entry_s))
        m = metrics(run_scenario(dataclasses.replace(sc, file=sf), "smc_do").series())
        worst[entry_s] = m["max_position_error_m"]
    assert worst[2.0] < 0.25 * worst[0.0]


def test_implied_hover_thrust_from_the_vertical_estimate():
    """The summary's implied hover thrust: the setting scaled by (m g + mean d^_z) / (m g) after 5 s; a vehicle
    whose rotors are 2 % stronger than the setting says shows up as an upward estimate of 2 % of m g."""
    from offboard.commands.fly import implied_hover_thrust
    from offboard.report import Series
    t = np.arange(0.0, 10.0, 0.01)
    z = np.zeros((len(t), 3))
    d_hat = np.zeros((len(t), 6))
    d_hat[:, 2] = np.where(t >= 5.0, -0.02 * GRAVITY_M_S2, 3.0)          # the first 5 s are not counted
    do = Series("smc_do", "attitude", t, z, z, t * 0, t * 0, None, d_hat, (0, 1, 2))
    assert math.isclose(implied_hover_thrust(do, 0.5, GRAVITY_M_S2), 0.49, rel_tol=1e-12)
    smc = Series("smc", "attitude", t, z, z, t * 0, t * 0, None, d_hat, ())
    assert implied_hover_thrust(smc, 0.5, GRAVITY_M_S2) is None


def test_link_latency_joins_the_prediction_horizon():
    from offboard.control.law import LOOP_PREDICTION_S
    vehicle, ctrl_s = sih(0.07)
    ctrl = build_controller(vehicle, ctrl_s, "smc_do", "attitude")
    ctrl.set_link_latency(0.012)
    assert math.isclose(ctrl.loop.params[LOOP_PREDICTION_S], 0.082)
    ctrl.set_link_latency(math.nan)                                   # ignored
    assert math.isclose(ctrl.loop.params[LOOP_PREDICTION_S], 0.082)
    plain = build_controller(vehicle, dataclasses.replace(ctrl_s, loop=dataclasses.replace(ctrl_s.loop,
                                                                                          prediction_s=0.0)),
                             "smc_do", "attitude")
    plain.set_link_latency(0.012)                                     # no prediction: the paper's law stays
    assert plain.loop.params[LOOP_PREDICTION_S] == 0.0
