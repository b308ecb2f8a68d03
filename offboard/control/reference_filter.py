"""Critically damped second-order filter that turns a stepwise reference into a smooth one with derivatives.

Used in torque output for the roll/pitch references that the translational allocation produces: the unified law
needs eta_d, eta_d' and eta_d''. Exact discretization for a reference held over the step, so any dt works.

The step (`filter_update`) is compiled with numba (`offboard.jit.njit`) and works on a float state array (layout
below); `SecondOrderReferenceFilter` holds that array and calls it, the compiled controller tick calls it directly.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

# layout of the state array of n channels: [initialized, x (n), x' (n), x'' (n)]
FILTER_INITIALIZED = 0          # 0.0: start at the first reference seen; 1.0: running
FILTER_X = 1                    # x_i at FILTER_X + i, x_i' at FILTER_X + n + i, x_i'' at FILTER_X + 2 n + i


def filter_state_size(n: int) -> int:
    """Length of the state array of an n-channel filter."""
    return FILTER_X + 3 * n


@njit
def filter_update(omega_rad_s: float, state: np.ndarray, r, dt_s: float) -> None:
    """Advance the filter in `state` by dt_s (s) toward r (n values, held over the step): x'' = w^2 (r - x) - 2 w x'.
    x, x' and x'' (after the step) are written into `state`."""
    n = (len(state) - FILTER_X) // 3
    x0, v0, a0 = FILTER_X, FILTER_X + n, FILTER_X + 2 * n
    if state[FILTER_INITIALIZED] == 0.0:          # start at rest at the first reference
        for i in range(n):
            state[x0 + i] = r[i]
            state[v0 + i] = 0.0
        state[FILTER_INITIALIZED] = 1.0
    w = omega_rad_s
    e = math.exp(-w * dt_s) if dt_s > 0.0 else 1.0
    for i in range(n):
        ri = float(r[i])
        x, v = float(state[x0 + i]), float(state[v0 + i])
        if dt_s > 0.0:
            y0 = x - ri
            b = v + w * y0
            x = ri + (y0 + b * dt_s) * e
            v = (b - w * (y0 + b * dt_s)) * e
        state[x0 + i] = x
        state[v0 + i] = v
        state[a0 + i] = w * w * (ri - x) - 2.0 * w * v


@njit
def filter_output(state: np.ndarray, i: int) -> tuple[float, float, float]:
    """(x, x', x'') of channel i after the last update."""
    n = (len(state) - FILTER_X) // 3
    return float(state[FILTER_X + i]), float(state[FILTER_X + n + i]), float(state[FILTER_X + 2 * n + i])


class SecondOrderReferenceFilter:
    """x'' = w^2 (r - x) - 2 w x' per channel, w in rad/s."""

    def __init__(self, omega_rad_s: float, n: int) -> None:
        self.omega = float(omega_rad_s)
        self.n = n
        self.state = np.zeros(filter_state_size(n))
        self.reset()

    def reset(self, value=None) -> None:
        """Start at `value` at rest; None: start at the first reference seen."""
        self.state[:] = 0.0
        if value is not None:
            self.state[FILTER_X:FILTER_X + self.n] = [float(v) for v in value]
            self.state[FILTER_INITIALIZED] = 1.0

    @property
    def initialized(self) -> bool:
        return bool(self.state[FILTER_INITIALIZED])

    @property
    def x(self) -> list:
        return self.state[FILTER_X:FILTER_X + self.n].tolist()

    @property
    def v(self) -> list:
        return self.state[FILTER_X + self.n:FILTER_X + 2 * self.n].tolist()

    def update(self, r, dt_s: float) -> tuple[tuple, tuple, tuple]:
        """Advance by dt_s toward r (n values); returns (x, x', x'') as tuples."""
        filter_update(self.omega, self.state, np.array(r, dtype=float), float(dt_s))
        n, values = self.n, self.state[FILTER_X:].tolist()
        return tuple(values[:n]), tuple(values[n:2 * n]), tuple(values[2 * n:])
