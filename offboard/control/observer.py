"""Linear disturbance observer (paper eq. 14) with error dynamics d~' = -L d~ + d' (eq. 15).

Two forms, same error dynamics:
- 'auxiliary' (default): the generalized-momentum (auxiliary-variable) form d^ = z + L p, p = M(q) q', which needs
  no measured acceleration. Discretized exactly for a disturbance that is constant over one step: the momentum
  increment over the step, minus what the applied input and the model explain (trapezoid over the step for the
  state-dependent terms), is the step's mean disturbance, and d^ relaxes to it with factor exp(-L dt).
- 'acceleration': the paper's form as printed, fed a measured q'' (finite-differenced for the angles).

The observer must see the input that was actually applied over the step (after thrust/tilt/motor saturation), not
the one the law asked for: `record_input` is called after allocation. The estimate is bounded channel-wise by d_max
(Assumption 1) and never becomes NaN: a non-finite sample is skipped and counted.
"""
from __future__ import annotations

import math

import numpy as np

from .model import UnifiedModel


class DisturbanceObserver:
    """d^ for the channels in `channels` (indices into x, y, z, roll, pitch, yaw); the others stay 0."""

    def __init__(self, model: UnifiedModel, gain_per_s, d_max, form: str = "auxiliary",
                 channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5)) -> None:
        if form not in ("auxiliary", "acceleration"):
            raise ValueError(f"unknown observer form {form!r}")
        self.model = model
        self.gain_per_s = np.asarray(gain_per_s, dtype=float)
        self.d_max = np.asarray(d_max, dtype=float)
        self.form = form
        self.mask = np.zeros(6, dtype=bool)
        self.mask[list(channels)] = True
        self.rejected_samples = 0
        self.reset()

    def reset(self, d_hat0: np.ndarray | None = None) -> None:
        """Forget the history (e.g. when control is handed back to the autopilot)."""
        self.d_hat = np.zeros(6) if d_hat0 is None else np.clip(np.asarray(d_hat0, float), -self.d_max, self.d_max)
        self.d_hat[~self.mask] = 0.0
        self._prev: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._u_prev: np.ndarray | None = None

    def _explained_rate(self, q: np.ndarray, q_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, h) with p = M q' and h = -C q' - G + M' q' (so p' = u + d + h)."""
        m_eta, c_qd, m_dot_qd, _ = self.model.rotational_terms(q[3:], q_dot[3:])
        p = np.concatenate((self.model.mass_kg * q_dot[:3], m_eta @ q_dot[3:]))
        h = np.concatenate((np.zeros(3), m_dot_qd - c_qd)) - self.model.gravity_vector
        return p, h

    def update(self, t_s: float, q: np.ndarray, q_dot: np.ndarray, acceleration_ned_m_s2: np.ndarray | None = None
               ) -> np.ndarray:
        """Advance to the sample at t_s (s) and return d^ (6; N and N m, generalized).

        `acceleration_ned_m_s2` (measured) is used by the acceleration form only; without it, and for the angles
        always, q'' is the finite difference of q'."""
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(q_dot))):
            self.rejected_samples += 1
            return self.d_hat
        p, h = self._explained_rate(q, q_dot)
        prev, u_prev = self._prev, self._u_prev
        self._prev = (t_s, q.copy(), q_dot.copy(), p, h)
        if prev is None or u_prev is None:
            return self.d_hat
        dt_s = t_s - prev[0]
        if not dt_s > 0.0:
            self.rejected_samples += 1
            return self.d_hat
        if self.form == "auxiliary":
            measured = (p - prev[3]) / dt_s - u_prev - 0.5 * (h + prev[4])
        else:
            q_ddot = (q_dot - prev[2]) / dt_s
            if acceleration_ned_m_s2 is not None:
                q_ddot[:3] = acceleration_ned_m_s2
            measured = self.model.lumped_disturbance(q, q_dot, q_ddot, u_prev)
        if not np.all(np.isfinite(measured[self.mask])):
            self.rejected_samples += 1
            return self.d_hat
        a = np.exp(-self.gain_per_s * dt_s)
        d = a * self.d_hat + (1.0 - a) * measured
        d[~self.mask] = 0.0
        self.d_hat = np.clip(d, -self.d_max, self.d_max)
        return self.d_hat

    def record_input(self, u_applied: np.ndarray) -> None:
        """The generalized input actually applied from the last sample until the next one."""
        u = np.asarray(u_applied, dtype=float)
        if np.all(np.isfinite(u)):
            self._u_prev = u.copy()
        else:
            self.rejected_samples += 1


def decay_factor(gain_per_s: float, elapsed_s: float) -> float:
    """Expected fraction of a constant-disturbance estimate error left after elapsed_s: exp(-L t) (eq. 15)."""
    return math.exp(-gain_per_s * elapsed_s)
