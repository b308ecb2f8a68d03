"""SMC (paper eq. 13) and SMC+DO (eq. 16) on the unified model, in the stable form.

    s = e' + Lambda e
    u = M(q) (q_d'' - Lambda e' - K_s s - K sw(s)) + C(q, q') q' + G(q) - d^

with sw = sat(s/phi) for SMC and tanh(kappa s) for SMC+DO, d^ = 0 for SMC. Then M s' = -M (K_s s + K sw(s)) + d~,
so in the nominal case (d~ = 0) V = s^T s / 2 has V' = -s^T K_s s - s^T K sw(s) <= 0 (the paper's eqs. 17-19 with
the sign slips fixed). K and K_s act through M (accelerations), which keeps V' negative for the non-diagonal
rotational M as well.

`SlidingModeController.update(t, state, ref)` is the duck-typed controller interface (RotorPy style). Two outputs:
- 'torque': the full unified 6-channel law: translational u_p -> thrust + desired roll/pitch (allocation), the
  desired roll/pitch smoothed into references with derivatives, rotational u_eta -> body torques;
- 'attitude': the translational channels only; attitude + normalized thrust for the autopilot's inner loop.

The tick is written in scalar math (3-vectors as floats): numpy's per-call cost dominates on vectors this short.
"""
from __future__ import annotations

import math

import numpy as np

from ..frames import quat_to_euler_tuple, rotation_to_quat_tuple
from .allocation import Allocator
from .model import UnifiedModel
from .observer import DisturbanceObserver
from .reference_filter import SecondOrderReferenceFilter
from .sliding import wrap_angle_error
from .types import ControlOutput, Reference, VehicleState

TWO_PI = 2.0 * math.pi


class SlidingModeGains:
    """Per-channel gains (x, y, z, roll, pitch, yaw)."""

    def __init__(self, lambda_per_s, k_switch, boundary_layer, kappa, k_linear_per_s=(0.0,) * 6) -> None:
        self.lambda_per_s = tuple(float(v) for v in lambda_per_s)
        self.k_switch = tuple(float(v) for v in k_switch)
        self.boundary_layer = tuple(float(v) for v in boundary_layer)
        self.kappa = tuple(float(v) for v in kappa)
        self.k_linear_per_s = tuple(float(v) for v in k_linear_per_s)


def generalized_coordinates(state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    """(q, q') = ([p_ned, roll, pitch, yaw], [v_ned, Euler rates]) of a state sample."""
    q, q_dot = _generalized(state)
    return np.array(q), np.array(q_dot)


def _generalized(state: VehicleState) -> tuple[tuple, tuple]:
    qw, qx, qy, qz = _floats(state.quaternion)
    roll, pitch, yaw = quat_to_euler_tuple(qw, qx, qy, qz)
    p, q, r = _floats(state.rates_frd_rad_s)
    cr, sr, cp = math.cos(roll), math.sin(roll), math.cos(pitch)
    tp = math.sin(pitch) / cp
    eta_dot = (p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp)
    return tuple(_floats(state.position_ned_m)) + (roll, pitch, yaw), tuple(_floats(state.velocity_ned_m_s)) + eta_dot


def _floats(v) -> list:
    """Python floats of a vector (numpy scalars make every later operation several times slower)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


class SlidingModeController:
    """SMC (switching 'sat', no observer) or SMC+DO (switching 'tanh', with observer)."""

    def __init__(self, model: UnifiedModel, gains: SlidingModeGains, allocator: Allocator,
                 observer: DisturbanceObserver | None, switching_mode: str, output: str = "torque",
                 attitude_filter_rad_s: float = 30.0) -> None:
        if output not in ("torque", "attitude"):
            raise ValueError(f"unknown output {output!r}")
        if switching_mode not in ("sat", "tanh"):
            raise ValueError(f"unknown switching mode {switching_mode!r}")
        self.model, self.gains, self.allocator = model, gains, allocator
        self.observer = observer
        self.switching_mode = switching_mode
        self.output = output
        self.attitude_filter = SecondOrderReferenceFilter(attitude_filter_rad_s, 2)
        self._t_prev: float | None = None

    def reset(self) -> None:
        """Drop all history (observer included), e.g. when the autopilot takes control back."""
        self._t_prev = None
        self.attitude_filter.reset()
        if self.observer is not None:
            self.observer.reset()

    def _channel(self, i: int, e: float, e_dot: float, qd_ddot: float) -> tuple[float, float]:
        """(commanded acceleration, s) of channel i: q_d'' - Lambda e' - K_s s - K sw(s)."""
        g = self.gains
        s = e_dot + g.lambda_per_s[i] * e
        if self.switching_mode == "tanh":
            sw = math.tanh(g.kappa[i] * s)
        else:
            x = s / g.boundary_layer[i]
            sw = -1.0 if x < -1.0 else 1.0 if x > 1.0 else x
        return qd_ddot - g.lambda_per_s[i] * e_dot - g.k_linear_per_s[i] * s - g.k_switch[i] * sw, s

    def generalized_law(self, q, q_dot, q_d, q_d_dot, q_d_ddot, d_hat=None) -> tuple[np.ndarray, np.ndarray]:
        """The paper's law on all six channels of the fully actuated model (no allocation): (u, s)."""
        d = (0.0,) * 6 if d_hat is None else tuple(float(v) for v in d_hat)
        e = [float(q[i] - q_d[i]) for i in range(6)]
        for i in (3, 4, 5):
            e[i] = _wrap(e[i])
        acc, s = zip(*(self._channel(i, e[i], float(q_dot[i] - q_d_dot[i]), float(q_d_ddot[i])) for i in range(6)))
        t = self.model.terms(q, q_dot)
        tau = self.model.rotational_effort(t, acc[3:])
        rot = self.model.wt_mul(t.cr, t.sr, t.cp, t.sp, *tau)
        m = self.model.mass_kg
        u = (m * acc[0] - d[0], m * acc[1] - d[1], m * acc[2] - self.model.weight_n - d[2],
             rot[0] - d[3], rot[1] - d[4], rot[2] - d[5])
        return np.array(u), np.array(s)

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """One tick: state sample at t_s (s, autopilot time) and reference -> setpoint and diagnostics."""
        dt_s = 0.0 if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        model, alloc = self.model, self.allocator
        q, q_dot = _generalized(state)
        terms = model.terms(q, q_dot) if self.output == "torque" else model.translational_terms(q, q_dot)
        d = (0.0,) * 6
        if self.observer is not None:
            d = self.observer.update(t_s, q, q_dot, state.acceleration_ned_m_s2, terms)

        # translational channels -> thrust force u_p (NED) -> thrust + attitude setpoint
        rp, rv, ra = _floats(ref.position_ned_m), _floats(ref.velocity_ned_m_s), _floats(ref.acceleration_ned_m_s2)
        m = model.mass_kg
        a0, s0 = self._channel(0, q[0] - rp[0], q_dot[0] - rv[0], ra[0])
        a1, s1 = self._channel(1, q[1] - rp[1], q_dot[1] - rv[1], ra[1])
        a2, s2 = self._channel(2, q[2] - rp[2], q_dot[2] - rv[2], ra[2])
        u_p = (m * a0 - d[0], m * a1 - d[1], m * a2 - model.weight_n - d[2])
        yaw_ref = float(ref.yaw_rad)
        thrust_n, r_sp, limited = alloc.thrust_and_attitude_rows(u_p[0], u_p[1], u_p[2], yaw_ref)
        roll_sp = math.atan2(r_sp[7], r_sp[8])
        pitch_sp = math.asin(max(-1.0, min(1.0, -r_sp[6])))
        q_d = [rp[0], rp[1], rp[2], roll_sp, pitch_sp, yaw_ref]
        # body z axis of the measured attitude (third column of R): the applied thrust acts along it
        qw, qx, qy, qz = _floats(state.quaternion)
        bz = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
        torque = (0.0, 0.0, 0.0)
        u_eta = s_eta = (0.0, 0.0, 0.0)
        u_eta_applied = (0.0, 0.0, 0.0)

        if self.output == "torque":
            (fr, fp), (fr_d, fp_d), (fr_dd, fp_dd) = self.attitude_filter.update((roll_sp, pitch_sp), dt_s)
            q_d[3], q_d[4] = fr, fp
            a3, s3 = self._channel(3, _wrap(q[3] - fr), q_dot[3] - fr_d, fr_dd)
            a4, s4 = self._channel(4, _wrap(q[4] - fp), q_dot[4] - fp_d, fp_dd)
            a5, s5 = self._channel(5, _wrap(q[5] - yaw_ref), q_dot[5] - float(ref.yaw_rate_rad_s),
                                   float(ref.yaw_acceleration_rad_s2))
            s_eta = (s3, s4, s5)
            cr, sr, cp, sp = terms.cr, terms.sr, terms.cp, terms.sp
            tau_ff = model.rotational_effort(terms, (a3, a4, a5))
            g_ff = model.wt_mul(cr, sr, cp, sp, *tau_ff)
            u_eta = (g_ff[0] - d[3], g_ff[1] - d[4], g_ff[2] - d[5])
            comp = model.wt_solve(cr, sr, cp, sp, d[3], d[4], d[5])   # W^-T d^: the estimate as body torque
            torque_req = (tau_ff[0] - comp[0], tau_ff[1] - comp[1], tau_ff[2] - comp[2])
            thrust_n, torque, limited_t = alloc.thrust_and_torque(thrust_n, torque_req)
            limited = limited or limited_t
            u_eta_applied = model.wt_mul(cr, sr, cp, sp, *torque)

        u_applied = (-thrust_n * bz[0], -thrust_n * bz[1], -thrust_n * bz[2]) + u_eta_applied
        if self.observer is not None:
            self.observer.record_input(u_applied)
        error = [q[i] - q_d[i] for i in range(6)]
        for i in (3, 4, 5):
            error[i] = _wrap(error[i])
        return ControlOutput(t_s, self.output, u_p + u_eta, u_applied, d, (s0, s1, s2) + s_eta, error, q_d,
                             thrust_n, alloc.normalized_thrust(thrust_n), rotation_to_quat_tuple(*r_sp), torque,
                             limited)


__all__ = ["SlidingModeController", "SlidingModeGains", "generalized_coordinates", "wrap_angle_error"]
