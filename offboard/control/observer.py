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

Input delay (`input_delay_s`, default 0 = off): over a link with latency the input recorded at sample t_k acts at
the vehicle only from t_k + tau (tau = state sample stamp -> setpoint active, in autopilot time), so over a step
[t_{k-1}, t_k] an older input is active. Feeding the newest one would put the input's fast changes into d^ (and,
through the law, into the next input: a delayed integral loop that rings). With tau > 0 the observer keeps the
recorded inputs with their sample times and uses the time average, over the step, of the input active then
(piecewise constant, each from its sample time + tau until the next one's).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .model import ModelTerms, UnifiedModel


class DisturbanceObserver:
    """d^ for the channels in `channels` (indices into x, y, z, roll, pitch, yaw); the others stay 0."""

    def __init__(self, model: UnifiedModel, gain_per_s, d_max, form: str = "auxiliary",
                 channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5)) -> None:
        if form not in ("auxiliary", "acceleration"):
            raise ValueError(f"unknown observer form {form!r}")
        self.model = model
        self.gain_per_s = tuple(float(g) for g in gain_per_s)
        self.d_max = tuple(float(v) for v in d_max)
        self.form = form
        self.channels = tuple(sorted(set(channels)))
        self.rejected_samples = 0
        self.input_delay_s = 0.0          # s; > 0: inputs act tau after the sample they answer (see module doc)
        self._decay_dt = -1.0
        self._decay: tuple = ()
        self.reset()

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimate (6; N for x, y, z and N m for roll, pitch, yaw, generalized)."""
        return np.array(self._d)

    def reset(self, d_hat0=None) -> None:
        """Forget the history (e.g. when control is handed back to the autopilot)."""
        self._d = [0.0] * 6
        if d_hat0 is not None:
            for i in self.channels:
                self._d[i] = min(max(float(d_hat0[i]), -self.d_max[i]), self.d_max[i])
        self._prev: tuple | None = None      # (t_s, q_dot, momentum, explained_rate)
        self._u_prev: tuple | None = None
        self._u_hist: deque = deque()        # (sample time s, input) with input_delay_s > 0, oldest first

    def update(self, t_s: float, q, q_dot, acceleration_ned_m_s2=None, terms: ModelTerms | None = None
               ) -> tuple:
        """Advance to the sample at t_s (s) and return d^ (6 floats; N and N m, generalized).

        `acceleration_ned_m_s2` (measured) is used by the acceleration form only; without it, and for the angles
        always, q'' is the finite difference of q'. `terms` are the model terms at (q, q') if already computed."""
        if not math.isfinite(sum(q) + sum(q_dot)):
            self.rejected_samples += 1
            return tuple(self._d)
        if terms is None:
            terms = self.model.terms(q, q_dot)
        p, h = terms.momentum, terms.explained_rate
        prev, u_prev = self._prev, self._u_prev
        if self.input_delay_s > 0.0 and prev is not None and u_prev is not None and t_s > prev[0]:
            u_prev = self._delayed_input(prev[0], t_s)
        self._prev = (t_s, q_dot if isinstance(q_dot, tuple) else tuple(q_dot), p, h)
        if prev is None or u_prev is None:
            return tuple(self._d)
        dt_s = t_s - prev[0]
        if not dt_s > 0.0:
            self.rejected_samples += 1
            return tuple(self._d)
        if dt_s != self._decay_dt:
            self._decay_dt = dt_s
            self._decay = tuple(math.exp(-g * dt_s) for g in self.gain_per_s)
        if self.form == "auxiliary":
            pp, hp = prev[2], prev[3]
            inv_dt = 1.0 / dt_s
            measured = [(p[i] - pp[i]) * inv_dt - u_prev[i] - 0.5 * (h[i] + hp[i]) for i in self.channels]
        else:
            qdp = prev[1]
            q_ddot = [(q_dot[i] - qdp[i]) / dt_s for i in range(6)]
            if acceleration_ned_m_s2 is not None:
                q_ddot[:3] = [float(a) for a in acceleration_ned_m_s2]
            lumped = self.model.lumped_disturbance(q, q_dot, q_ddot, u_prev).tolist()
            measured = [lumped[i] for i in self.channels]
        if not math.isfinite(sum(measured)):
            self.rejected_samples += 1
            return tuple(self._d)
        d, a, lim = self._d, self._decay, self.d_max
        for i, mi in zip(self.channels, measured):
            v = a[i] * d[i] + (1.0 - a[i]) * mi
            d[i] = -lim[i] if v < -lim[i] else lim[i] if v > lim[i] else v
        return tuple(d)

    def record_input(self, u_applied) -> None:
        """The generalized input actually applied from the last sample until the next one (with input_delay_s:
        from the last sample + tau on)."""
        u = tuple(u_applied) if isinstance(u_applied, tuple) else tuple(float(v) for v in u_applied)
        if math.isfinite(sum(u)):
            self._u_prev = u
            if self.input_delay_s > 0.0 and self._prev is not None:
                self._u_hist.append((self._prev[0], u))
        else:
            self.rejected_samples += 1

    def _delayed_input(self, t0_s: float, t1_s: float) -> tuple:
        """Time average over [t0_s, t1_s] of the input active at the vehicle: the one recorded at the latest
        sample time <= t - input_delay_s (the oldest one kept before the first of them acts)."""
        h, tau = self._u_hist, self.input_delay_s
        if not h:
            return self._u_prev
        a, b = t0_s - tau, t1_s - tau               # the interval in sample times
        while len(h) > 1 and h[1][0] <= a:           # entries superseded before the interval: not needed again
            h.popleft()
        if len(h) == 1 or h[1][0] >= b:
            return h[0][1]
        n = len(self._u_prev)
        acc = [0.0] * n
        for j in range(len(h)):
            tj, uj = h[j]
            lo = a if j == 0 else max(a, tj)
            hi = h[j + 1][0] if j + 1 < len(h) else b
            if hi > b:
                hi = b
            w = hi - lo
            if w > 0.0:
                for i in range(n):
                    acc[i] += w * uj[i]
            if hi >= b:
                break
        inv = 1.0 / (b - a)
        return tuple(v * inv for v in acc)


def decay_factor(gain_per_s: float, elapsed_s: float) -> float:
    """Expected fraction of a constant-disturbance estimate error left after elapsed_s: exp(-L t) (eq. 15)."""
    return math.exp(-gain_per_s * elapsed_s)
