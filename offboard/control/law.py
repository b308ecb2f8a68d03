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
"""
from __future__ import annotations

import numpy as np

from ..frames import body_rates_to_euler_rates, quat_to_euler, quat_to_rotation, rotation_to_quat
from .allocation import Allocator
from .model import UnifiedModel
from .observer import DisturbanceObserver
from .reference_filter import SecondOrderReferenceFilter
from .sliding import sliding_surface, switching, wrap_angle_error
from .types import ControlOutput, Reference, VehicleState


class SlidingModeGains:
    """Per-channel gains (x, y, z, roll, pitch, yaw) as numpy vectors."""

    def __init__(self, lambda_per_s, k_switch, boundary_layer, kappa, k_linear_per_s=(0.0,) * 6) -> None:
        self.lambda_per_s = np.asarray(lambda_per_s, dtype=float)
        self.k_switch = np.asarray(k_switch, dtype=float)
        self.boundary_layer = np.asarray(boundary_layer, dtype=float)
        self.kappa = np.asarray(kappa, dtype=float)
        self.k_linear_per_s = np.asarray(k_linear_per_s, dtype=float)


def generalized_coordinates(state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    """(q, q') = ([p_ned, roll, pitch, yaw], [v_ned, Euler rates]) of a state sample."""
    eta = quat_to_euler(state.quaternion)
    eta_dot = body_rates_to_euler_rates(eta[0], eta[1], state.rates_frd_rad_s)
    return (np.concatenate((state.position_ned_m, eta)), np.concatenate((state.velocity_ned_m_s, eta_dot)))


class SlidingModeController:
    """SMC (switching 'sat', no observer) or SMC+DO (switching 'tanh', with observer)."""

    def __init__(self, model: UnifiedModel, gains: SlidingModeGains, allocator: Allocator,
                 observer: DisturbanceObserver | None, switching_mode: str, output: str = "torque",
                 attitude_filter_rad_s: float = 30.0) -> None:
        if output not in ("torque", "attitude"):
            raise ValueError(f"unknown output {output!r}")
        self.model, self.gains, self.allocator = model, gains, allocator
        self.observer = observer
        self.switching_mode = switching_mode
        self.output = output
        self.attitude_filter = SecondOrderReferenceFilter(attitude_filter_rad_s, 2)
        self._t_prev: float | None = None
        self.channels = slice(0, 6) if output == "torque" else slice(0, 3)

    def reset(self) -> None:
        """Drop all history (observer included), e.g. when the autopilot takes control back."""
        self._t_prev = None
        self.attitude_filter.reset()
        if self.observer is not None:
            self.observer.reset()

    def _law(self, sl: slice, m_block, c_qd, g, e, e_dot, qd_ddot, d_hat) -> tuple[np.ndarray, np.ndarray]:
        gn = self.gains
        s = sliding_surface(e, e_dot, gn.lambda_per_s[sl])
        sw = switching(s, self.switching_mode, gn.boundary_layer[sl], gn.kappa[sl])
        acc = qd_ddot - gn.lambda_per_s[sl] * e_dot - gn.k_linear_per_s[sl] * s - gn.k_switch[sl] * sw
        u = (m_block * acc if np.ndim(m_block) == 0 else m_block @ acc) + c_qd + g - d_hat
        return u, s

    def generalized_law(self, q: np.ndarray, q_dot: np.ndarray, q_d: np.ndarray, q_d_dot: np.ndarray,
                        q_d_ddot: np.ndarray, d_hat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The paper's law on all six channels of the fully actuated model (no allocation): (u, s)."""
        d_hat = np.zeros(6) if d_hat is None else d_hat
        e = wrap_angle_error(q - q_d)
        e_dot = q_dot - q_d_dot
        m_eta, c_qd, _, _ = self.model.rotational_terms(q[3:], q_dot[3:])
        u_p, s_p = self._law(slice(0, 3), self.model.mass_kg, 0.0, self.model.gravity_vector[:3], e[:3],
                             e_dot[:3], q_d_ddot[:3], d_hat[:3])
        u_eta, s_eta = self._law(slice(3, 6), m_eta, c_qd, 0.0, e[3:], e_dot[3:], q_d_ddot[3:], d_hat[3:])
        return np.concatenate((u_p, u_eta)), np.concatenate((s_p, s_eta))

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        """One tick: state sample at t_s (s, autopilot time) and reference -> setpoint and diagnostics."""
        dt_s = 0.0 if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        q, q_dot = generalized_coordinates(state)
        d_hat = np.zeros(6)
        if self.observer is not None:
            d_hat = self.observer.update(t_s, q, q_dot, state.acceleration_ned_m_s2).copy()

        # translational channels
        e_p = q[:3] - ref.position_ned_m
        e_p_dot = q_dot[:3] - ref.velocity_ned_m_s
        u = np.zeros(6)
        s = np.zeros(6)
        u[:3], s[:3] = self._law(slice(0, 3), self.model.mass_kg, 0.0, self.model.gravity_vector[:3], e_p, e_p_dot,
                                 ref.acceleration_ned_m_s2, d_hat[:3])
        thrust_n, r_sp, limited = self.allocator.thrust_and_attitude(u[:3], ref.yaw_rad)
        eta_sp = quat_to_euler(rotation_to_quat(r_sp))
        q_d = np.concatenate((ref.position_ned_m, eta_sp))
        q_d[5] = ref.yaw_rad
        rotation = quat_to_rotation(state.quaternion)
        torque = np.zeros(3)

        if self.output == "torque":
            rp, rp_dot, rp_ddot = self.attitude_filter.update(eta_sp[:2], dt_s)
            q_d[3:5] = rp
            eta_d_dot = np.array([rp_dot[0], rp_dot[1], ref.yaw_rate_rad_s])
            eta_d_ddot = np.array([rp_ddot[0], rp_ddot[1], ref.yaw_acceleration_rad_s2])
            m_eta, c_qd, _, w = self.model.rotational_terms(q[3:], q_dot[3:])
            e_eta = wrap_angle_error(np.concatenate((np.zeros(3), q[3:] - q_d[3:])))[3:]
            u[3:], s[3:] = self._law(slice(3, 6), m_eta, c_qd, 0.0, e_eta, q_dot[3:] - eta_d_dot, eta_d_ddot,
                                     d_hat[3:])
            torque_req = np.linalg.solve(w.T, u[3:])
            thrust_n, torque, limited_t = self.allocator.thrust_and_torque(thrust_n, torque_req)
            limited = limited or limited_t
            u_applied = np.concatenate((-thrust_n * rotation[:, 2], w.T @ torque))
        else:
            u_applied = np.concatenate((-thrust_n * rotation[:, 2], np.zeros(3)))

        if self.observer is not None:
            self.observer.record_input(u_applied)
        error = wrap_angle_error(q - q_d)
        return ControlOutput(
            t_s=t_s, output=self.output, u=u, u_applied=u_applied, d_hat=d_hat, s=s, error=error, q_d=q_d,
            thrust_n=thrust_n, thrust_normalized=self.allocator.normalized_thrust(thrust_n),
            attitude_sp=rotation_to_quat(r_sp), torque_frd_n_m=torque, saturated=limited)
