"""Disturbances and wind for the mock vehicle (RotorPy style: each model has `update`).

Forces are world NED (N), torques body FRD (N m), wind velocities NED (m/s, where the air moves to; the wind acts
through the vehicle's drag model). Random models take a seed and a fixed step and are deterministic for a given
seed and step count. Values come back as tuples of Python floats (cheap in the 1 kHz loop; np.asarray them freely).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from offboard.settings import DisturbanceSettings, DrydenSettings, GustSettings, SinusoidSettings

Vec3f = tuple[float, float, float]
_ZERO: Vec3f = (0.0, 0.0, 0.0)


class SinusoidDisturbance:
    """Paper-style slowly varying lumped disturbance: offset + amplitude sin(omega t + phase) per channel;
    channels 0-2 force NED (N), 3-5 torque FRD (N m)."""

    def __init__(self, settings: SinusoidSettings) -> None:
        self.settings = settings
        self._off = tuple(float(v) for v in settings.offset)
        self._amp = tuple(float(v) for v in settings.amplitude)
        self._om = tuple(float(v) for v in settings.omega_rad_s)
        self._ph = tuple(float(v) for v in settings.phase_rad)
        self._active = [i for i in range(6) if self._amp[i] != 0.0]
        self.is_zero = not self._active and not any(self._off)

    def update(self, t_s: float) -> tuple[Vec3f, Vec3f]:
        """(force_ned_n, torque_frd_n_m) at time t_s."""
        d = list(self._off)
        for i in self._active:
            d[i] += self._amp[i] * math.sin(self._om[i] * t_s + self._ph[i])
        return (d[0], d[1], d[2]), (d[3], d[4], d[5])


class ConstantWind:
    """Steady wind (m/s, NED)."""

    def __init__(self, wind_ned_m_s: Sequence[float]) -> None:
        self.wind_ned_m_s: Vec3f = tuple(float(v) for v in wind_ned_m_s)  # type: ignore[assignment]
        self.is_zero = not any(self.wind_ned_m_s)

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        return self.wind_ned_m_s


class OneMinusCosineGust:
    """Discrete 1-cosine gust: v(t) = peak/2 (1 - cos(2 pi (t - start)/duration)) during the gust, else 0."""

    def __init__(self, settings: GustSettings) -> None:
        self.settings = settings
        self._start = float(settings.start_s)
        self._dur = float(settings.duration_s)
        self._peak = tuple(float(v) for v in settings.peak_ned_m_s)
        self.is_zero = not any(self._peak)

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        tau = t_s - self._start
        if self.is_zero or tau <= 0.0 or tau >= self._dur:
            return _ZERO
        k = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / self._dur))
        return (k * self._peak[0], k * self._peak[1], k * self._peak[2])


class DrydenWind:
    """Dryden turbulence (MIL-F-8785C low-altitude forms) as discrete shaping filters on seeded white noise.

    North uses the longitudinal form sigma sqrt(2 L / (pi V)) / (1 + (L/V) s) (exact Gauss-Markov
    discretization); east and down use the lateral/vertical form with (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2,
    realized as sqrt(3)/(1 + T s) + (1 - sqrt(3))/(1 + T s)^2 with two first-order stages. Each filter's output
    gain is set so that its stationary standard deviation is exactly sigma (discrete Lyapunov equation).
    `update(t)` advances the filters by whole steps of dt_s up to t (one step per call in a 1 kHz loop)."""

    _BLOCK = 4096

    def __init__(self, settings: DrydenSettings, seed: int, dt_s: float) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s: {dt_s!r} must be > 0")
        self.settings = settings
        self.dt_s = float(dt_s)
        self._rng = np.random.default_rng(seed)
        v = float(settings.airspeed_m_s)
        self._a = []
        for axis in range(3):
            tc = float(settings.length_scale_m[axis]) / v
            self._a.append(math.exp(-self.dt_s / tc))
        sig = [float(s) for s in settings.sigma_m_s]
        # north: x' = a x + sqrt(1 - a^2) n, unit variance
        a0 = self._a[0]
        self._g0 = math.sqrt(1.0 - a0 * a0)
        self._k = [sig[0], 0.0, 0.0]
        # east/down: y1' = a y1 + (1 - a) n; y2' = a y2 + (1 - a) y1; out = sqrt3 y1 + (1 - sqrt3) y2
        r3 = math.sqrt(3.0)
        for axis in (1, 2):
            a = self._a[axis]
            f = np.array([[a, 0.0], [1.0 - a, a]])
            g = np.array([[1.0 - a], [0.0]])
            h = np.array([r3, 1.0 - r3])
            p = np.linalg.solve(np.eye(4) - np.kron(f, f), (g @ g.T).reshape(4)).reshape(2, 2)
            var = float(h @ p @ h)
            self._k[axis] = sig[axis] / math.sqrt(var) if var > 0.0 else 0.0
        self._r3 = r3
        self.reset()

    def reset(self) -> None:
        """Restart the filters at rest (the noise sequence continues)."""
        self._x0 = 0.0
        self._y = [[0.0, 0.0], [0.0, 0.0]]
        self._t_s = 0.0
        self._steps = 0
        self._noise = np.empty((0, 3))
        self._ni = 0
        self._value: Vec3f = _ZERO

    def _next_noise(self) -> tuple[float, float, float]:
        if self._ni >= len(self._noise):
            self._noise = self._rng.standard_normal((self._BLOCK, 3))
            self._ni = 0
        n = self._noise[self._ni]
        self._ni += 1
        return float(n[0]), float(n[1]), float(n[2])

    def step(self) -> Vec3f:
        """Advance one dt_s; returns the turbulence velocity (m/s, NED)."""
        n0, n1, n2 = self._next_noise()
        a0 = self._a[0]
        self._x0 = a0 * self._x0 + self._g0 * n0
        out = [self._k[0] * self._x0, 0.0, 0.0]
        for j, n in ((1, n1), (2, n2)):
            a = self._a[j]
            y = self._y[j - 1]
            y1 = a * y[0] + (1.0 - a) * n
            y2 = a * y[1] + (1.0 - a) * y[0]
            y[0], y[1] = y1, y2
            out[j] = self._k[j] * (self._r3 * y1 + (1.0 - self._r3) * y2)
        self._steps += 1
        self._t_s = self._steps * self.dt_s
        self._value = (out[0], out[1], out[2])
        return self._value

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        """Turbulence at time t_s (advances by whole steps; never goes back)."""
        while self._t_s + 0.5 * self.dt_s <= t_s:
            self.step()
        return self._value


class Disturbances:
    """Everything the world does to the vehicle: sinusoidal force/torque, constant wind, gust, Dryden."""

    def __init__(self, sinusoid: SinusoidDisturbance | None = None, wind: ConstantWind | None = None,
                 gust: OneMinusCosineGust | None = None, dryden: DrydenWind | None = None) -> None:
        self.sinusoid = sinusoid if sinusoid is not None and not sinusoid.is_zero else None
        self.wind = wind if wind is not None and not wind.is_zero else None
        self.gust = gust if gust is not None and not gust.is_zero else None
        self.dryden = dryden

    @classmethod
    def from_settings(cls, settings: DisturbanceSettings, seed: int, dt_s: float) -> "Disturbances":
        return cls(sinusoid=SinusoidDisturbance(settings.sinusoid),
                   wind=ConstantWind(settings.wind_ned_m_s),
                   gust=OneMinusCosineGust(settings.gust),
                   dryden=DrydenWind(settings.dryden, seed, dt_s) if settings.dryden.enabled else None)

    @property
    def is_zero(self) -> bool:
        return self.sinusoid is None and self.wind is None and self.gust is None and self.dryden is None

    def update(self, t_s: float, position_ned_m: Sequence[float] = _ZERO) -> tuple[Vec3f, Vec3f, Vec3f]:
        """(force_ned_n, torque_frd_n_m, wind_ned_m_s) at time t_s and position (m, NED)."""
        force, torque = (_ZERO, _ZERO) if self.sinusoid is None else self.sinusoid.update(t_s)
        wx = wy = wz = 0.0
        for model in (self.wind, self.gust, self.dryden):
            if model is not None:
                w = model.update(t_s, position_ned_m)
                wx += w[0]
                wy += w[1]
                wz += w[2]
        return force, torque, (wx, wy, wz)
