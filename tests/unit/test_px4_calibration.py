"""The mock twin of PX4 SIH (configs/vehicles/sih_quad.yaml) against PX4 v1.16.0 SIH's recorded answers.

The recorded setpoint sequences (tests/data/px4_sih, a subset of ../shared/px4-sih-data made by its extract.py)
are replayed into the mock's plant in process (mock_autopilot.replay) and the answer is measured as the dataset
measures PX4's, with the same functions on both: attitude steps (delay within 10 ms, rise time and overshoot
within 20 %), the roll chirp (gain within 2 dB, phase within 20 deg up to 3 Hz), the estimate's error (std within
a factor 1.5 per channel). Deterministic: the estimator model is seeded.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mock_autopilot.dynamics import X_ON_GROUND, X_POS_NED_M, X_QUAT
from mock_autopilot.estimator import Estimator, is_modelled
from mock_autopilot.replay import compare_chirp, compare_steps, euler_zyx, load_table
from mock_autopilot.settings import load_sim_vehicle

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "px4_sih"
SIH = load_sim_vehicle(ROOT / "configs" / "vehicles" / "sih_quad.yaml")
AXIS = ("step_roll", "step_pitch", "step_yaw")
SEEDS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def steps():
    """Per recorded attitude step: (kind, PX4 metrics, mock metrics (mean over SEEDS))."""
    return compare_steps(SIH, load_table(DATA / "steps_setpoints.csv.gz"), load_table(DATA / "steps_px4.csv.gz"),
                         SEEDS)


def test_the_subset_has_the_six_steps(steps):
    assert [k for k, _, _ in steps] == ["step_roll"] * 2 + ["step_pitch"] * 2 + ["step_yaw"] * 2
    # PX4's own figures as the dataset's README gives them (roll -20 deg: 0.064 s, 0.164 s, 11.0 %)
    _, real, _ = steps[1]
    assert real.delay_s == pytest.approx(0.064, abs=0.006) and real.rise_s == pytest.approx(0.164, abs=0.01)


def test_attitude_step_delay_within_10_ms(steps):
    for kind, real, mock in steps:
        assert abs(mock.delay_s - real.delay_s) <= 0.010, (kind, real, mock)


def test_attitude_step_rise_time_within_20_percent(steps):
    for kind, real, mock in steps:
        assert mock.rise_s == pytest.approx(real.rise_s, rel=0.2), (kind, real, mock)


def test_attitude_step_overshoot_within_20_percent_per_axis(steps):
    """Overshoot per axis (mean of the axis's steps: a single PX4 step varies by +-3 points with its estimate)."""
    for kind in AXIS:
        real = np.mean([r.overshoot_pct for k, r, _ in steps if k == kind])
        mock = np.mean([m.overshoot_pct for k, _, m in steps if k == kind])
        assert real > 5.0 and mock == pytest.approx(real, rel=0.2), (kind, real, mock)


def test_roll_chirp_gain_and_phase_up_to_3_hz():
    sp, px4 = load_table(DATA / "chirp_setpoints.csv.gz"), load_table(DATA / "chirp_px4.csv.gz")
    rows = compare_chirp(SIH, sp, px4, (0.5, 1.0, 1.5, 2.0, 2.5, 3.0))
    for f_hz, g_mock, ph_mock, g_px4, ph_px4 in rows:
        assert abs(20.0 * math.log10(g_mock / g_px4)) <= 2.0, (f_hz, g_mock, g_px4)
        assert abs(ph_mock - ph_px4) <= 20.0, (f_hz, ph_mock, ph_px4)
    # and PX4's side is the dataset README's: -1.51 dB, -129.5 deg at 2 Hz
    _, _, _, g, ph = rows[3]
    assert 20.0 * math.log10(g) == pytest.approx(-1.51, abs=0.5) and ph == pytest.approx(-129.5, abs=5.0)


def _estimate_errors(seed: int, t_s: np.ndarray) -> np.ndarray:
    """Estimate minus truth at the times t_s of a vehicle hovering (position, velocity NED; attitude deg)."""
    est = Estimator(SIH.estimator, seed)
    truth = np.zeros(X_ON_GROUND + 1)
    truth[X_QUAT] = 1.0
    truth[X_POS_NED_M + 2] = -2.0
    rows = []
    for t in t_s - t_s[0]:
        est.advance(t, truth)
        s = est.estimate(truth)
        e = s[:X_QUAT + 4] - truth[:X_QUAT + 4]
        att = np.degrees(euler_zyx(s[X_QUAT:X_QUAT + 4][None, :])[0])
        rows.append(np.concatenate((e[X_POS_NED_M:X_POS_NED_M + 6], att)))
    return np.asarray(rows)


def test_estimate_error_std_within_a_factor_1_5():
    px4 = load_table(DATA / "estimate_error.csv.gz")
    names = ("e_x_m", "e_y_m", "e_z_m", "e_vx_m_s", "e_vy_m_s", "e_vz_m_s", "e_roll_deg", "e_pitch_deg",
             "e_yaw_deg")
    real = np.array([np.nanstd(px4[n]) for n in names])
    t = px4["t_boot_s"]
    mock = np.median([np.std(_estimate_errors(seed, t), axis=0) for seed in range(1, 6)], axis=0)
    for n, r, m in zip(names, real, mock):
        assert r / 1.5 <= m <= r * 1.5, (n, r, m)


def test_estimate_error_spectrum_is_slow_as_px4s():
    """Most of the position error's power is below 0.2 Hz on both (EKF2's GPS-driven wander, not noise)."""
    px4 = load_table(DATA / "estimate_error.csv.gz")
    t = px4["t_boot_s"]
    mock = _estimate_errors(1, t)

    def low_share(x):
        x = np.interp(np.arange(t[0], t[-1], 0.04), t, x)
        p = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
        f = np.fft.rfftfreq(x.size, 0.04)
        return p[f < 0.2].sum() / p.sum()

    for i, n in enumerate(("e_x_m", "e_y_m", "e_z_m")):
        assert low_share(px4[n]) > 0.8 and low_share(mock[:, i]) > 0.8, n


def test_estimator_is_seeded_and_resets_once_after_liftoff():
    truth = np.zeros(X_ON_GROUND + 1)
    truth[X_QUAT] = 1.0
    truth[X_ON_GROUND] = 1.0
    runs = []
    for seed in (7, 7, 8):
        est = Estimator(SIH.estimator, seed)
        counters, xs = [], []
        for k in range(2000):                     # 8 s at 4 ms: on the ground for 1 s, then airborne
            t = k * 0.004
            truth[X_ON_GROUND] = 1.0 if t < 1.0 else 0.0
            est.advance(t, truth)
            counters.append(est.reset_counter)
            xs.append(est.estimate(truth)[X_POS_NED_M])
        runs.append((counters, np.array(xs)))
    assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1])       # same seed, same estimate
    assert not np.array_equal(runs[0][1], runs[2][1])
    counters = runs[0][0]
    assert counters[0] == 13 and counters[-1] == 14
    first = counters.index(14) * 0.004
    assert first == pytest.approx(1.0 + SIH.estimator.reset_after_liftoff_s, abs=0.01)


def test_default_vehicles_report_the_truth():
    """x500 / iris have no estimator block: nothing between the truth and the telemetry (earlier results hold)."""
    for name in ("x500", "iris"):
        assert not is_modelled(load_sim_vehicle(ROOT / "configs" / "vehicles" / f"{name}.yaml").estimator)
    assert is_modelled(SIH.estimator)


def test_loops_fly_on_the_estimated_attitude():
    """With an attitude error dq the plant holds q_true (x) dq at the setpoint, so the truth is off by dq^-1."""
    from mock_autopilot.plant import Plant
    from offboard.frames import euler_to_quat
    plant = Plant(SIH, position_ned_m=(0.0, 0.0, -5.0))
    plant.dynamics.reset((0.0, 0.0, -5.0), 0.0, motor_thrust_n=[SIH.mass_kg * 9.81 / 4] * 4)
    err = math.radians(2.0)
    plant.set_attitude_error(euler_to_quat(err, 0.0, 0.0))
    plant.set_attitude_target((1.0, 0.0, 0.0, 0.0), SIH.hover_thrust)
    plant.run(3.0)
    roll_true = euler_zyx(plant.dynamics.x[X_QUAT:X_QUAT + 4][None, :])[0, 0]
    assert roll_true == pytest.approx(-err, abs=math.radians(0.2))
