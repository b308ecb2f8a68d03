"""Disturbance and wind models: shapes, determinism, Dryden statistics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mock_autopilot.disturbance import (ConstantWind, Disturbances, DrydenWind, OneMinusCosineGust,
                                        SinusoidDisturbance)
from mock_autopilot.settings import DisturbanceSettings, DrydenSettings, GustSettings, SinusoidSettings


def test_sinusoid_channels():
    s = SinusoidSettings(offset=(1, 0, 0, 0, 0, 0.1), amplitude=(0, 2, 0, 0.3, 0, 0),
                         omega_rad_s=(0, 1.0, 0, 2.0, 0, 0), phase_rad=(0, 0, 0, math.pi / 2, 0, 0))
    d = SinusoidDisturbance(s)
    f, tau = d.update(0.5)
    assert f == pytest.approx((1.0, 2 * math.sin(0.5), 0.0))
    assert tau == pytest.approx((0.3 * math.cos(1.0), 0.0, 0.1))


def test_constant_wind():
    assert ConstantWind((1.0, -2.0, 0.0)).update(3.0, (0, 0, 0)) == (1.0, -2.0, 0.0)


def test_gust_shape_peak_at_mid_duration():
    g = OneMinusCosineGust(GustSettings(start_s=2.0, duration_s=4.0, peak_ned_m_s=(3.0, 0.0, -1.0)))
    assert g.update(1.9) == (0.0, 0.0, 0.0)
    assert g.update(6.1) == (0.0, 0.0, 0.0)
    ts = np.linspace(2.0, 6.0, 401)
    north = np.array([g.update(t)[0] for t in ts])
    assert ts[int(np.argmax(north))] == pytest.approx(4.0)
    assert g.update(4.0) == pytest.approx((3.0, 0.0, -1.0))
    assert g.update(3.0)[0] == pytest.approx(1.5)


def _run(dry: DrydenWind, n: int) -> np.ndarray:
    return np.array([dry.step() for _ in range(n)])


def test_dryden_deterministic_by_seed():
    s = DrydenSettings(enabled=True)
    a = _run(DrydenWind(s, seed=7, dt_s=0.01), 5000)
    b = _run(DrydenWind(s, seed=7, dt_s=0.01), 5000)
    c = _run(DrydenWind(s, seed=8, dt_s=0.01), 5000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_dryden_update_steps_with_time():
    s = DrydenSettings(enabled=True)
    a = DrydenWind(s, seed=3, dt_s=0.001)
    b = DrydenWind(s, seed=3, dt_s=0.001)
    for k in range(1, 101):
        a.update(k * 0.001)
    b.update(0.1)   # catches up by whole steps
    assert a.update(0.1) == b.update(0.1)
    assert a._steps == 100


def test_dryden_std_approaches_sigma():
    s = DrydenSettings(enabled=True, sigma_m_s=(1.0, 0.8, 0.5), length_scale_m=(20.0, 20.0, 10.0),
                       airspeed_m_s=10.0)
    # correlation times 2 s and 1 s; 4000 s of samples at 0.05 s
    w = _run(DrydenWind(s, seed=11, dt_s=0.05), 80000)
    std = w.std(axis=0)
    assert std == pytest.approx([1.0, 0.8, 0.5], rel=0.1)
    assert abs(w.mean(axis=0)).max() < 0.1


def test_disturbances_from_settings_combine():
    ds = DisturbanceSettings(sinusoid=SinusoidSettings(offset=(0.5, 0, 0, 0, 0, 0)), wind_ned_m_s=(1.0, 0.0, 0.0),
                             gust=GustSettings(start_s=1.0, duration_s=2.0, peak_ned_m_s=(0.0, 2.0, 0.0)),
                             dryden=DrydenSettings(enabled=True))
    d1 = Disturbances.from_settings(ds, seed=5, dt_s=0.001)
    d2 = Disturbances.from_settings(ds, seed=5, dt_s=0.001)
    for k in range(2500):
        r1 = d1.update(k * 0.001, (0.0, 0.0, -1.0))
        r2 = d2.update(k * 0.001, (0.0, 0.0, -1.0))
        assert r1 == r2
    f, tau, wind = d1.update(2.0, (0, 0, 0))
    assert f == (0.5, 0.0, 0.0) and tau == (0.0, 0.0, 0.0)
    assert wind[0] == pytest.approx(1.0, abs=0.5)   # mean wind + small turbulence
    assert wind[1] == pytest.approx(2.0, abs=0.5)   # gust peak
    assert Disturbances.from_settings(DisturbanceSettings(), seed=1, dt_s=0.001).is_zero
