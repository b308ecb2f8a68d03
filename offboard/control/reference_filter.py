"""Critically damped second-order filter that turns a stepwise reference into a smooth one with derivatives.

Used in torque output for the roll/pitch references that the translational allocation produces: the unified law
needs eta_d, eta_d' and eta_d''. Exact discretization for a reference held over the step, so any dt works.
"""
from __future__ import annotations

import math


class SecondOrderReferenceFilter:
    """x'' = w^2 (r - x) - 2 w x' per channel, w in rad/s."""

    def __init__(self, omega_rad_s: float, n: int) -> None:
        self.omega = float(omega_rad_s)
        self.n = n
        self.reset()

    def reset(self, value=None) -> None:
        """Start at `value` at rest; None: start at the first reference seen."""
        self.initialized = value is not None
        self.x = [0.0] * self.n if value is None else [float(v) for v in value]
        self.v = [0.0] * self.n

    def update(self, r, dt_s: float) -> tuple[tuple, tuple, tuple]:
        """Advance by dt_s toward r (n values); returns (x, x', x'') as tuples."""
        if not self.initialized:
            self.reset(r)
        w = self.omega
        e = math.exp(-w * dt_s) if dt_s > 0.0 else 1.0
        acc = []
        for i in range(self.n):
            ri = float(r[i])
            if dt_s > 0.0:
                y0 = self.x[i] - ri
                b = self.v[i] + w * y0
                self.x[i] = ri + (y0 + b * dt_s) * e
                self.v[i] = (b - w * (y0 + b * dt_s)) * e
            acc.append(w * w * (ri - self.x[i]) - 2.0 * w * self.v[i])
        return tuple(self.x), tuple(self.v), tuple(acc)
