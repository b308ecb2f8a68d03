"""Critically damped second-order filter that turns a stepwise reference into a smooth one with derivatives.

Used in torque output for the roll/pitch references that the translational allocation produces: the unified law
needs eta_d, eta_d' and eta_d''. Exact discretization for a reference held over the step, so any dt works.
"""
from __future__ import annotations

import math

import numpy as np


class SecondOrderReferenceFilter:
    """x'' = w^2 (r - x) - 2 w x' per channel, w in rad/s."""

    def __init__(self, omega_rad_s: float, n: int) -> None:
        self.omega = float(omega_rad_s)
        self.x = np.zeros(n)
        self.v = np.zeros(n)
        self.initialized = False

    def reset(self, value: np.ndarray | None = None) -> None:
        self.initialized = value is not None
        if value is not None:
            self.x = np.array(value, dtype=float)
            self.v = np.zeros_like(self.x)

    def update(self, r: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by dt_s toward r; returns (x, x', x'')."""
        r = np.asarray(r, dtype=float)
        if not self.initialized:
            self.reset(r)
        w = self.omega
        if dt_s > 0.0:
            y0 = self.x - r
            b = self.v + w * y0
            e = math.exp(-w * dt_s)
            self.x = r + (y0 + b * dt_s) * e
            self.v = (b - w * (y0 + b * dt_s)) * e
        acc = w * w * (r - self.x) - 2.0 * w * self.v
        return self.x.copy(), self.v.copy(), acc
