"""Disturbances and wind for the mock vehicle (RotorPy style: each model has `update`).

Forces are world NED (N), torques body FRD (N m), wind velocities NED (m/s, where the air moves to; the wind acts
through the vehicle's drag model). Random models take a seed and a fixed step and are deterministic for a given
seed and step count. Values come back as tuples of Python floats (np.asarray them freely).

The math is compiled (offboard.jit.njit) on float parameter vectors (`*_P_*` slots) and, for the Dryden filters,
a state vector (`DRY_X_*`); `disturbance_update` evaluates all models at once and is what `mock_autopilot.plant`
calls from its compiled step, its result being an explicit input of the rigid body. The random numbers stay in
numpy: the Dryden model draws its white noise in blocks from its seeded `numpy.random.Generator` (the same
stream as one draw per step) and the kernels only read the block.
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

from offboard.jit import njit

from .settings import DisturbanceSettings, DrydenSettings, GustSettings, SinusoidSettings

Vec3f = tuple[float, float, float]
_ZERO: Vec3f = (0.0, 0.0, 0.0)


def _floats(v: Sequence[float]) -> list[float]:
    return [float(c) for c in v]


# --- sinusoid ------------------------------------------------------------------------------------------------------

# SinusoidDisturbance.params slots, 6 channels each: force NED (N) 0-2, torque FRD (N m) 3-5
SIN_P_OFFSET = 0
SIN_P_AMPLITUDE = 6
SIN_P_OMEGA_RAD_S = 12
SIN_P_PHASE_RAD = 18
SIN_NP = 24


@njit
def _sinusoid_channel(p: np.ndarray, i: int, t_s: float) -> float:
    v = p[SIN_P_OFFSET + i]
    amplitude = p[SIN_P_AMPLITUDE + i]
    if amplitude != 0.0:
        v += amplitude * math.sin(p[SIN_P_OMEGA_RAD_S + i] * t_s + p[SIN_P_PHASE_RAD + i])
    return v


@njit
def sinusoid_value(p: np.ndarray, t_s: float) -> tuple[Vec3f, Vec3f]:
    """(force_ned_n, torque_frd_n_m) of the sinusoid with parameters p (SIN_P_*) at time t_s."""
    return ((_sinusoid_channel(p, 0, t_s), _sinusoid_channel(p, 1, t_s), _sinusoid_channel(p, 2, t_s)),
            (_sinusoid_channel(p, 3, t_s), _sinusoid_channel(p, 4, t_s), _sinusoid_channel(p, 5, t_s)))


class SinusoidDisturbance:
    """Paper-style slowly varying lumped disturbance: offset + amplitude sin(omega t + phase) per channel;
    channels 0-2 force NED (N), 3-5 torque FRD (N m)."""

    def __init__(self, settings: SinusoidSettings) -> None:
        self.settings = settings
        p = np.zeros(SIN_NP)
        p[SIN_P_OFFSET:SIN_P_OFFSET + 6] = _floats(settings.offset)
        p[SIN_P_AMPLITUDE:SIN_P_AMPLITUDE + 6] = _floats(settings.amplitude)
        p[SIN_P_OMEGA_RAD_S:SIN_P_OMEGA_RAD_S + 6] = _floats(settings.omega_rad_s)
        p[SIN_P_PHASE_RAD:SIN_P_PHASE_RAD + 6] = _floats(settings.phase_rad)
        self.params = p
        self.is_zero = not p[SIN_P_OFFSET:SIN_P_AMPLITUDE + 6].any()

    def update(self, t_s: float) -> tuple[Vec3f, Vec3f]:
        """(force_ned_n, torque_frd_n_m) at time t_s."""
        return sinusoid_value(self.params, float(t_s))


# --- steady wind and gust ------------------------------------------------------------------------------------------

class ConstantWind:
    """Steady wind (m/s, NED)."""

    def __init__(self, wind_ned_m_s: Sequence[float]) -> None:
        self.wind_ned_m_s: Vec3f = tuple(float(v) for v in wind_ned_m_s)  # type: ignore[assignment]
        self.is_zero = not any(self.wind_ned_m_s)

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        return self.wind_ned_m_s


# OneMinusCosineGust.params slots
GUST_P_START_S = 0
GUST_P_DURATION_S = 1
GUST_P_PEAK_NED_M_S = 2     # 3
GUST_NP = 5


@njit
def gust_value(p: np.ndarray, t_s: float) -> Vec3f:
    """Wind (m/s, NED) of the 1-cosine gust with parameters p (GUST_P_*) at time t_s."""
    peak_n, peak_e, peak_d = p[GUST_P_PEAK_NED_M_S], p[GUST_P_PEAK_NED_M_S + 1], p[GUST_P_PEAK_NED_M_S + 2]
    duration = p[GUST_P_DURATION_S]
    tau = t_s - p[GUST_P_START_S]
    if (peak_n == 0.0 and peak_e == 0.0 and peak_d == 0.0) or tau <= 0.0 or tau >= duration:
        return (0.0, 0.0, 0.0)
    k = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / duration))
    return (k * peak_n, k * peak_e, k * peak_d)


class OneMinusCosineGust:
    """Discrete 1-cosine gust: v(t) = peak/2 (1 - cos(2 pi (t - start)/duration)) during the gust, else 0."""

    def __init__(self, settings: GustSettings) -> None:
        self.settings = settings
        p = np.zeros(GUST_NP)
        p[GUST_P_START_S] = settings.start_s
        p[GUST_P_DURATION_S] = settings.duration_s
        p[GUST_P_PEAK_NED_M_S:GUST_P_PEAK_NED_M_S + 3] = _floats(settings.peak_ned_m_s)
        self.params = p
        self.is_zero = not p[GUST_P_PEAK_NED_M_S:GUST_P_PEAK_NED_M_S + 3].any()

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        return gust_value(self.params, float(t_s))


# --- Dryden turbulence ---------------------------------------------------------------------------------------------

# DrydenWind.params slots
DRY_P_A = 0                 # 3: per-step pole exp(-dt V / L), north, east, down
DRY_P_G0 = 3                # north input gain sqrt(1 - a^2)
DRY_P_K = 4                 # 3: output gains (stationary std = sigma)
DRY_P_R3 = 7                # sqrt(3)
DRY_P_DT_S = 8
DRY_NP = 9
# DrydenWind.x slots
DRY_X_NORTH = 0             # north first-order state
DRY_X_EAST = 1              # 2: east stages y1, y2
DRY_X_DOWN = 3              # 2: down stages y1, y2
DRY_X_T_S = 5               # filter time = steps * dt
DRY_X_STEPS = 6
DRY_X_NOISE_ROW = 7         # next unread row of the noise block (= block length: exhausted)
DRY_X_VALUE = 8             # 3: turbulence velocity, m/s NED
DRY_NX = 11


@njit
def dryden_step(p: np.ndarray, x: np.ndarray, noise: np.ndarray) -> Vec3f:
    """Advance the filters one dt on the next noise row (the caller makes sure there is one); returns the
    turbulence velocity (m/s, NED)."""
    row = int(x[DRY_X_NOISE_ROW])
    x[DRY_X_NOISE_ROW] = row + 1
    x0 = p[DRY_P_A] * x[DRY_X_NORTH] + p[DRY_P_G0] * noise[row, 0]
    x[DRY_X_NORTH] = x0
    x[DRY_X_VALUE] = p[DRY_P_K] * x0
    r3 = p[DRY_P_R3]
    for axis in range(1, 3):
        a = p[DRY_P_A + axis]
        s = DRY_X_EAST if axis == 1 else DRY_X_DOWN
        y1 = a * x[s] + (1.0 - a) * noise[row, axis]
        y2 = a * x[s + 1] + (1.0 - a) * x[s]
        x[s], x[s + 1] = y1, y2
        x[DRY_X_VALUE + axis] = p[DRY_P_K + axis] * (r3 * y1 + (1.0 - r3) * y2)
    x[DRY_X_STEPS] += 1.0
    x[DRY_X_T_S] = x[DRY_X_STEPS] * p[DRY_P_DT_S]
    return (x[DRY_X_VALUE], x[DRY_X_VALUE + 1], x[DRY_X_VALUE + 2])


@njit
def dryden_update(p: np.ndarray, x: np.ndarray, noise: np.ndarray, t_s: float) -> bool:
    """Advance by whole steps up to t_s (never back). True if it stopped because the noise block ran out:
    refill it and call again (the steps done so far stay done)."""
    while x[DRY_X_T_S] + 0.5 * p[DRY_P_DT_S] <= t_s:
        if x[DRY_X_NOISE_ROW] >= noise.shape[0]:
            return True
        dryden_step(p, x, noise)
    return False


@functools.lru_cache(maxsize=64)
def _lateral_variance(a: float) -> float:
    """Stationary variance of the lateral/vertical Dryden output (sqrt3 y1 + (1 - sqrt3) y2) for unit white noise
    through y1' = a y1 + (1 - a) n, y2' = a y2 + (1 - a) y1 (discrete Lyapunov equation; cached: a batch builds
    the same filter for every vehicle)."""
    r3 = math.sqrt(3.0)
    f = np.array([[a, 0.0], [1.0 - a, a]])
    g = np.array([[1.0 - a], [0.0]])
    h = np.array([r3, 1.0 - r3])
    p = np.linalg.solve(np.eye(4) - np.kron(f, f), (g @ g.T).reshape(4)).reshape(2, 2)
    return float(h @ p @ h)


class DrydenWind:
    """Dryden turbulence (MIL-F-8785C low-altitude forms) as discrete shaping filters on seeded white noise.

    North uses the longitudinal form sigma sqrt(2 L / (pi V)) / (1 + (L/V) s) (exact Gauss-Markov
    discretization); east and down use the lateral/vertical form with (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2,
    realized as sqrt(3)/(1 + T s) + (1 - sqrt(3))/(1 + T s)^2 with two first-order stages. Each filter's output
    gain is set so that its stationary standard deviation is exactly sigma (discrete Lyapunov equation).
    `update(t)` advances the filters by whole steps of dt_s up to t (one step per call in a 1 kHz loop)."""

    _BLOCK = 4096   # noise rows drawn at a time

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
            var = _lateral_variance(self._a[axis])
            self._k[axis] = sig[axis] / math.sqrt(var) if var > 0.0 else 0.0
        self._r3 = r3
        p = np.zeros(DRY_NP)
        p[DRY_P_A:DRY_P_A + 3] = self._a
        p[DRY_P_G0] = self._g0
        p[DRY_P_K:DRY_P_K + 3] = self._k
        p[DRY_P_R3] = r3
        p[DRY_P_DT_S] = self.dt_s
        self.params = p
        self.x = np.zeros(DRY_NX)
        self.noise = np.empty((self._BLOCK, 3))   # filled by refill_noise, read by the kernels
        self.reset()

    def reset(self) -> None:
        """Restart the filters at rest (the noise sequence continues with a fresh block)."""
        self.x[:] = 0.0
        self.x[DRY_X_NOISE_ROW] = self._BLOCK

    def refill_noise(self) -> None:
        """Next block of the seeded white noise (the kernels ran out)."""
        self._rng.standard_normal(out=self.noise)
        self.x[DRY_X_NOISE_ROW] = 0.0

    @property
    def _steps(self) -> int:
        return int(self.x[DRY_X_STEPS])

    @property
    def value(self) -> Vec3f:
        """Turbulence velocity (m/s, NED) after the last step."""
        return tuple(self.x[DRY_X_VALUE:DRY_X_VALUE + 3].tolist())  # type: ignore[return-value]

    def step(self) -> Vec3f:
        """Advance one dt_s; returns the turbulence velocity (m/s, NED)."""
        if self.x[DRY_X_NOISE_ROW] >= self._BLOCK:
            self.refill_noise()
        return dryden_step(self.params, self.x, self.noise)

    def update(self, t_s: float, position_ned_m: Sequence[float] | None = None) -> Vec3f:
        """Turbulence at time t_s (advances by whole steps; never goes back)."""
        while dryden_update(self.params, self.x, self.noise, float(t_s)):
            self.refill_noise()
        return self.value


# --- all together --------------------------------------------------------------------------------------------------

# Disturbances.params slots: which models are on, then each model's parameters
DIST_P_HAS_SINUSOID = 0
DIST_P_HAS_WIND = 1
DIST_P_HAS_GUST = 2
DIST_P_HAS_DRYDEN = 3
DIST_P_SINUSOID = 4                         # SIN_NP
DIST_P_WIND_NED_M_S = DIST_P_SINUSOID + SIN_NP   # 3
DIST_P_GUST = DIST_P_WIND_NED_M_S + 3       # GUST_NP
DIST_P_DRYDEN = DIST_P_GUST + GUST_NP       # DRY_NP
DIST_NP = DIST_P_DRYDEN + DRY_NP


@njit
def disturbance_update(p: np.ndarray, dryden_x: np.ndarray, noise: np.ndarray,
                       t_s: float) -> tuple[bool, Vec3f, Vec3f, Vec3f]:
    """(noise block ran out, force_ned_n, torque_frd_n_m, wind_ned_m_s) at time t_s for the models of p
    (DIST_P_*), the Dryden state dryden_x (DRY_X_*) and its noise block. When the block ran out nothing else was
    evaluated: refill it and call again."""
    has_dryden = p[DIST_P_HAS_DRYDEN] != 0.0
    if has_dryden and dryden_update(p[DIST_P_DRYDEN:DIST_P_DRYDEN + DRY_NP], dryden_x, noise, t_s):
        return True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    force = (0.0, 0.0, 0.0)
    torque = (0.0, 0.0, 0.0)
    if p[DIST_P_HAS_SINUSOID] != 0.0:
        force, torque = sinusoid_value(p[DIST_P_SINUSOID:DIST_P_SINUSOID + SIN_NP], t_s)
    wx = wy = wz = 0.0
    if p[DIST_P_HAS_WIND] != 0.0:
        wx += p[DIST_P_WIND_NED_M_S]
        wy += p[DIST_P_WIND_NED_M_S + 1]
        wz += p[DIST_P_WIND_NED_M_S + 2]
    if p[DIST_P_HAS_GUST] != 0.0:
        gx, gy, gz = gust_value(p[DIST_P_GUST:DIST_P_GUST + GUST_NP], t_s)
        wx += gx
        wy += gy
        wz += gz
    if has_dryden:
        wx += dryden_x[DRY_X_VALUE]
        wy += dryden_x[DRY_X_VALUE + 1]
        wz += dryden_x[DRY_X_VALUE + 2]
    return False, force, torque, (wx, wy, wz)


class Disturbances:
    """Everything the world does to the vehicle: sinusoidal force/torque, constant wind, gust, Dryden.

    `params`, `dryden_x` and `noise` are what the compiled `disturbance_update` reads (taken from the models at
    construction); `refill_noise` supplies the next noise block when it reports the block ran out."""

    def __init__(self, sinusoid: SinusoidDisturbance | None = None, wind: ConstantWind | None = None,
                 gust: OneMinusCosineGust | None = None, dryden: DrydenWind | None = None) -> None:
        self.sinusoid = sinusoid if sinusoid is not None and not sinusoid.is_zero else None
        self.wind = wind if wind is not None and not wind.is_zero else None
        self.gust = gust if gust is not None and not gust.is_zero else None
        self.dryden = dryden
        p = np.zeros(DIST_NP)
        if self.sinusoid is not None:
            p[DIST_P_HAS_SINUSOID] = 1.0
            p[DIST_P_SINUSOID:DIST_P_SINUSOID + SIN_NP] = self.sinusoid.params
        if self.wind is not None:
            p[DIST_P_HAS_WIND] = 1.0
            p[DIST_P_WIND_NED_M_S:DIST_P_WIND_NED_M_S + 3] = self.wind.wind_ned_m_s
        if self.gust is not None:
            p[DIST_P_HAS_GUST] = 1.0
            p[DIST_P_GUST:DIST_P_GUST + GUST_NP] = self.gust.params
        if dryden is not None:
            p[DIST_P_HAS_DRYDEN] = 1.0
            p[DIST_P_DRYDEN:DIST_P_DRYDEN + DRY_NP] = dryden.params
            self.dryden_x, self.noise = dryden.x, dryden.noise
        else:
            self.dryden_x, self.noise = np.zeros(DRY_NX), np.empty((0, 3))
        self.params = p

    @classmethod
    def from_settings(cls, settings: DisturbanceSettings, seed: int, dt_s: float) -> "Disturbances":
        return cls(sinusoid=SinusoidDisturbance(settings.sinusoid),
                   wind=ConstantWind(settings.wind_ned_m_s),
                   gust=OneMinusCosineGust(settings.gust),
                   dryden=DrydenWind(settings.dryden, seed, dt_s) if settings.dryden.enabled else None)

    @property
    def is_zero(self) -> bool:
        return self.sinusoid is None and self.wind is None and self.gust is None and self.dryden is None

    def refill_noise(self) -> None:
        """Next Dryden noise block (see `disturbance_update`)."""
        if self.dryden is not None:
            self.dryden.refill_noise()

    def update(self, t_s: float, position_ned_m: Sequence[float] = _ZERO) -> tuple[Vec3f, Vec3f, Vec3f]:
        """(force_ned_n, torque_frd_n_m, wind_ned_m_s) at time t_s and position (m, NED)."""
        while True:
            ran_out, force, torque, wind = disturbance_update(self.params, self.dryden_x, self.noise, float(t_s))
            if not ran_out:
                return force, torque, wind
            self.refill_noise()
