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

Compiled (numba, `offboard.jit.njit`): the auxiliary-form step (`observer_step`), the relaxation toward a measured
disturbance shared by both forms (`observer_relax`) and `observer_record`, on a float state array (slots OBS_*)
and a parameter array (rows OBS_GAIN_PER_S, OBS_D_MAX, OBS_ESTIMATED). The controller tick calls them inside its
compiled kernel. Plain Python, feeding the same state: the acceleration form, and with input_delay_s > 0 the
history of recorded inputs and the delayed input of each step (put into the state as a one-step override).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..jit import njit
from .model import ModelTerms, UnifiedModel, float6, lumped_disturbance, model_terms

# rows of DisturbanceObserver.params (3 x 6, one column per channel x, y, z, roll, pitch, yaw)
OBS_GAIN_PER_S = 0              # L (1/s)
OBS_D_MAX = 1                   # bound of |d^| (N, N m)
OBS_ESTIMATED = 2               # 1.0: channel estimated, 0.0: d^ stays 0

# slots of DisturbanceObserver.state; blocks of 6 start at the slot named
OBS_D = 0                       # d^ (6; N and N m, generalized)
OBS_PREV_VALID = 6              # 1.0 once a finite sample was taken
OBS_PREV_T = 7                  # its time (s)
OBS_PREV_Q_DOT = 8              # its q' (6)
OBS_PREV_P = 14                 # its momentum p = M q' (6)
OBS_PREV_H = 20                 # its explained rate h (6)
OBS_U_VALID = 26                # 1.0 once a finite input was recorded
OBS_U_LAST = 27                 # the last recorded input (6)
OBS_U_OVERRIDE = 33             # 1.0: the next step uses OBS_U_STEP instead of OBS_U_LAST (input delay), then 0.0
OBS_U_STEP = 34                 # (6)
OBS_REJECTED = 40               # count of rejected samples and inputs
OBS_STATE_SIZE = 41

_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit
def _sum6(v) -> float:
    """v[0] + ... + v[5] in that order (as the built-in sum; an overflow to inf counts as non-finite)."""
    total = 0.0
    for i in range(6):
        total += v[i]
    return total


@njit
def observer_estimate(state: np.ndarray) -> tuple:
    """d^ from the state, as 6 floats."""
    return (float(state[OBS_D]), float(state[OBS_D + 1]), float(state[OBS_D + 2]), float(state[OBS_D + 3]),
            float(state[OBS_D + 4]), float(state[OBS_D + 5]))


@njit
def observer_relax(params: np.ndarray, state: np.ndarray, dt_s: float, measured) -> tuple:
    """Relax d^ over dt_s (s) toward the step's measured disturbance (6): d^ <- a d^ + (1 - a) m, a = exp(-L dt),
    clipped to +-d_max, on the estimated channels; a non-finite measurement is rejected (counted). Returns d^."""
    total = 0.0
    for i in range(6):
        if params[OBS_ESTIMATED, i] != 0.0:
            total += measured[i]
    if not math.isfinite(total):
        state[OBS_REJECTED] += 1.0
        return observer_estimate(state)
    for i in range(6):
        if params[OBS_ESTIMATED, i] != 0.0:
            a = math.exp(-float(params[OBS_GAIN_PER_S, i]) * dt_s)
            lim = float(params[OBS_D_MAX, i])
            v = a * float(state[OBS_D + i]) + (1.0 - a) * measured[i]
            state[OBS_D + i] = -lim if v < -lim else lim if v > lim else v
    return observer_estimate(state)


@njit
def observer_take_sample(state: np.ndarray, t_s: float, q, q_dot, momentum, explained_rate) -> tuple:
    """Store a sample (t_s; q, q', p, h: 6 each) as the previous one and say what to do with the step it closes:
    (dt_s, u_step) with dt_s > 0 the step to make with the input u_step applied over it, dt_s = 0 none (no
    previous sample or input yet, or rejected and counted: non-finite sample, time not increasing)."""
    u_step = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    use = OBS_U_STEP if state[OBS_U_OVERRIDE] != 0.0 else OBS_U_LAST
    state[OBS_U_OVERRIDE] = 0.0
    if not math.isfinite(_sum6(q) + _sum6(q_dot)):
        state[OBS_REJECTED] += 1.0
        return 0.0, u_step
    have_step = state[OBS_PREV_VALID] != 0.0 and state[OBS_U_VALID] != 0.0
    dt_s = t_s - float(state[OBS_PREV_T])
    state[OBS_PREV_VALID] = 1.0
    state[OBS_PREV_T] = t_s
    for i in range(6):
        state[OBS_PREV_Q_DOT + i] = q_dot[i]
        state[OBS_PREV_P + i] = momentum[i]
        state[OBS_PREV_H + i] = explained_rate[i]
    if not have_step:
        return 0.0, u_step
    if not dt_s > 0.0:
        state[OBS_REJECTED] += 1.0
        return 0.0, u_step
    u_step = (float(state[use]), float(state[use + 1]), float(state[use + 2]), float(state[use + 3]),
              float(state[use + 4]), float(state[use + 5]))
    return dt_s, u_step


@njit
def observer_step(params: np.ndarray, state: np.ndarray, t_s: float, q, q_dot, momentum, explained_rate) -> tuple:
    """Auxiliary form: advance to the sample at t_s (s) with generalized coordinates q, q' and the model's momentum
    p and explained rate h there (6 each, from `model_terms`); returns d^ (6; N, N m, generalized)."""
    # momentum and explained rate of the previous sample, before this one replaces them
    pp = (float(state[OBS_PREV_P]), float(state[OBS_PREV_P + 1]), float(state[OBS_PREV_P + 2]),
          float(state[OBS_PREV_P + 3]), float(state[OBS_PREV_P + 4]), float(state[OBS_PREV_P + 5]))
    hp = (float(state[OBS_PREV_H]), float(state[OBS_PREV_H + 1]), float(state[OBS_PREV_H + 2]),
          float(state[OBS_PREV_H + 3]), float(state[OBS_PREV_H + 4]), float(state[OBS_PREV_H + 5]))
    dt_s, u = observer_take_sample(state, t_s, q, q_dot, momentum, explained_rate)
    if not dt_s > 0.0:
        return observer_estimate(state)
    # the step's mean disturbance: momentum increment minus what the input and the model explain (trapezoid)
    inv_dt = 1.0 / dt_s
    p, h = momentum, explained_rate
    measured = ((p[0] - pp[0]) * inv_dt - u[0] - 0.5 * (h[0] + hp[0]),
                (p[1] - pp[1]) * inv_dt - u[1] - 0.5 * (h[1] + hp[1]),
                (p[2] - pp[2]) * inv_dt - u[2] - 0.5 * (h[2] + hp[2]),
                (p[3] - pp[3]) * inv_dt - u[3] - 0.5 * (h[3] + hp[3]),
                (p[4] - pp[4]) * inv_dt - u[4] - 0.5 * (h[4] + hp[4]),
                (p[5] - pp[5]) * inv_dt - u[5] - 0.5 * (h[5] + hp[5]))
    return observer_relax(params, state, dt_s, measured)


@njit
def observer_record(state: np.ndarray, u_applied) -> bool:
    """Record the generalized input (6) applied from the last sample on; a non-finite one is rejected (counted).
    True if recorded."""
    if not math.isfinite(_sum6(u_applied)):
        state[OBS_REJECTED] += 1.0
        return False
    for i in range(6):
        state[OBS_U_LAST + i] = u_applied[i]
    state[OBS_U_VALID] = 1.0
    return True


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
        self.params = np.zeros((3, 6))
        self.params[OBS_GAIN_PER_S] = self.gain_per_s
        self.params[OBS_D_MAX] = self.d_max
        self.params[OBS_ESTIMATED, list(self.channels)] = 1.0
        self.state = np.zeros(OBS_STATE_SIZE)
        self.input_delay_s = 0.0          # s; > 0: inputs act tau after the sample they answer (see module doc)
        self.reset()

    @property
    def d_hat(self) -> np.ndarray:
        """Current estimate (6; N for x, y, z and N m for roll, pitch, yaw, generalized)."""
        return self.state[OBS_D:OBS_D + 6].copy()

    @property
    def rejected_samples(self) -> int:
        """Non-finite samples, non-increasing sample times and non-finite inputs skipped so far."""
        return int(self.state[OBS_REJECTED])

    @rejected_samples.setter
    def rejected_samples(self, n: int) -> None:
        self.state[OBS_REJECTED] = n

    def reset(self, d_hat0=None) -> None:
        """Forget the history (e.g. when control is handed back to the autopilot)."""
        rejected = self.state[OBS_REJECTED]
        self.state[:] = 0.0
        self.state[OBS_REJECTED] = rejected
        if d_hat0 is not None:
            for i in self.channels:
                self.state[OBS_D + i] = min(max(float(d_hat0[i]), -self.d_max[i]), self.d_max[i])
        self._u_hist: deque = deque()        # (sample time s, input) with input_delay_s > 0, oldest first

    def update(self, t_s: float, q, q_dot, acceleration_ned_m_s2=None, terms: ModelTerms | None = None
               ) -> tuple:
        """Advance to the sample at t_s (s) and return d^ (6 floats; N and N m, generalized).

        `acceleration_ned_m_s2` (measured) is used by the acceleration form only; without it, and for the angles
        always, q'' is the finite difference of q'. `terms` are the model terms at (q, q') if already computed."""
        t_s, q, q_dot = float(t_s), float6(q), float6(q_dot)
        self.prepare_step(t_s)
        if self.form == "acceleration":
            return self._update_acceleration(t_s, q, q_dot, acceleration_ned_m_s2)
        if terms is None:
            terms = model_terms(self.model.params, q, q_dot)
        return observer_step(self.params, self.state, t_s, q, q_dot, terms.momentum, terms.explained_rate)

    def _update_acceleration(self, t_s: float, q: tuple, q_dot: tuple, acceleration_ned_m_s2) -> tuple:
        """The acceleration form (plain Python): q'' finite-differenced (measured acceleration for x, y, z if
        given), the measured disturbance is the model's lumped disturbance under the step's input."""
        qdp = self.state[OBS_PREV_Q_DOT:OBS_PREV_Q_DOT + 6].tolist()
        dt_s, u = observer_take_sample(self.state, t_s, q, q_dot, _ZERO6, _ZERO6)   # no momentum needed here
        if not dt_s > 0.0:
            return tuple(self.state[OBS_D:OBS_D + 6].tolist())
        q_ddot = [(q_dot[i] - qdp[i]) / dt_s for i in range(6)]
        if acceleration_ned_m_s2 is not None:
            q_ddot[:3] = [float(a) for a in acceleration_ned_m_s2]
        measured = lumped_disturbance(self.model.params, q, q_dot, tuple(q_ddot), u)
        return observer_relax(self.params, self.state, dt_s, measured)

    def prepare_step(self, t_s: float) -> None:
        """With input_delay_s > 0: make the coming step (to the sample at t_s) use the delayed input."""
        st = self.state
        if (self.input_delay_s > 0.0 and st[OBS_PREV_VALID] != 0.0 and st[OBS_U_VALID] != 0.0
                and t_s > st[OBS_PREV_T]):
            st[OBS_U_STEP:OBS_U_STEP + 6] = self._delayed_input(float(st[OBS_PREV_T]), t_s)
            st[OBS_U_OVERRIDE] = 1.0

    def record_input(self, u_applied) -> None:
        """The generalized input actually applied from the last sample until the next one (with input_delay_s:
        from the last sample + tau on)."""
        u = float6(u_applied)
        if observer_record(self.state, u):
            self.recorded(u)

    def recorded(self, u: tuple) -> None:
        """Keep the recorded input u (6 floats, finite) for the delayed input (input_delay_s > 0)."""
        if self.input_delay_s > 0.0 and self.state[OBS_PREV_VALID] != 0.0:
            self._u_hist.append((float(self.state[OBS_PREV_T]), u))

    def _delayed_input(self, t0_s: float, t1_s: float) -> tuple:
        """Time average over [t0_s, t1_s] of the input active at the vehicle: the one recorded at the latest
        sample time <= t - input_delay_s (the oldest one kept before the first of them acts)."""
        h, tau = self._u_hist, self.input_delay_s
        if not h:
            return tuple(self.state[OBS_U_LAST:OBS_U_LAST + 6].tolist())
        a, b = t0_s - tau, t1_s - tau               # the interval in sample times
        while len(h) > 1 and h[1][0] <= a:           # entries superseded before the interval: not needed again
            h.popleft()
        if len(h) == 1 or h[1][0] >= b:
            return h[0][1]
        acc = [0.0] * 6
        for j in range(len(h)):
            tj, uj = h[j]
            lo = a if j == 0 else max(a, tj)
            hi = h[j + 1][0] if j + 1 < len(h) else b
            if hi > b:
                hi = b
            w = hi - lo
            if w > 0.0:
                for i in range(6):
                    acc[i] += w * uj[i]
            if hi >= b:
                break
        inv = 1.0 / (b - a)
        return tuple(v * inv for v in acc)


def decay_factor(gain_per_s: float, elapsed_s: float) -> float:
    """Expected fraction of a constant-disturbance estimate error left after elapsed_s: exp(-L t) (eq. 15)."""
    return math.exp(-gain_per_s * elapsed_s)
