"""The mock's model of the autopilot's state estimate (PX4: EKF2) between the simulated truth and the telemetry.

PX4 SIH's telemetry is EKF2's estimate, not SIH's truth (../shared/px4-sih-data: position error std 0.08-0.3 m,
velocity error 0.1-0.3 m/s, inconsistent with the position error's derivative, correlation times of seconds;
attitude error about 1 deg on roll/pitch and a slowly varying heading offset; one reset about 2 s after
lift-off, announced by ODOMETRY's reset_counter). This module makes such an estimate from the truth:

    position_est = position + e_p - latency * velocity
    velocity_est = velocity + e_v + white noise (+ d e_p / dt: velocity_error_follows_position)
    q_est        = q (x) exp(-latency * rates / 2) (x) exp(e_att / 2)      (body-frame error, FRD)

e_p, e_v and e_att are first-order Gauss-Markov processes per axis (std, correlation time), stepped
exactly on a fixed grid of `step_s` (x_k+1 = a x_k + std sqrt(1 - a^2) n_k, a = exp(-step/tau)), then through a
first-order smoothing stage (`error_smoothing_s`: EKF2's errors are smooth over a fraction of a second, a
Gauss-Markov process alone is rough at all scales and moves a step response's 5 % point by tens of ms). EKF2's
velocity error is partly the rate of change of its position error (what a controller on the estimate sees as a
velocity it has to correct is only the rest: d(position_est)/dt - velocity_est, 0.13-0.21 m/s std in the dataset);
`velocity_error_follows_position` adds that rate, e_v is then the independent rest. The white noise
comes in blocks from a seeded numpy Generator (the same stream for any call pattern: the grid, not the calls,
decides what is drawn), so the estimate is deterministic for a seed in lockstep. The autopilot's own loops fly on
the estimated attitude (Plant.set_attitude_error), the streams report the estimate (streams.py).

The math is compiled (offboard.jit.njit) on a parameter vector (`EST_P_*`) and a state vector (`EST_X_*`).
"""
from __future__ import annotations

import math

import numpy as np

from offboard.frames import quat_multiply_tuple
from offboard.jit import njit

from .dynamics import X_ON_GROUND, X_POS_NED_M, X_QUAT, X_RATES_FRD_RAD_S, X_VEL_NED_M_S
from .settings import EstimatorSettings

# parameter slots (3 each unless noted): the processes' a = exp(-step / tau) and b = std sqrt(1 - a^2)
EST_P_POS_A = 0
EST_P_POS_B = 3
EST_P_VEL_A = 6
EST_P_VEL_B = 9
EST_P_VEL_WHITE = 12
EST_P_ATT_A = 15
EST_P_ATT_B = 18
EST_P_LATENCY_S = 21    # 1
EST_P_STEP_S = 22       # 1
EST_P_SMOOTH_A = 23     # 1: factor of the 2nd stage (exp(-step / error_smoothing_s); 0: none)
EST_P_VEL_FOLLOWS = 24  # 1: 1.0 = the velocity error includes the (smoothed) position error's rate of change
EST_NP = 25
# state slots
EST_X_POS_ERR = 0       # 3: m, NED
EST_X_VEL_ERR = 3       # 3: m/s, NED (Gauss-Markov part)
EST_X_VEL_WHITE = 6     # 3: m/s, this step's white noise
EST_X_ATT_ERR = 9       # 3: rad, body roll/pitch/yaw axes
EST_X_T_NEXT = 12       # the next grid time to step at, s
EST_X_ROW = 13          # next unread row of the noise block
EST_X_SMOOTH = 14       # 9: the position, velocity and attitude errors through the smoothing stage
EST_X_POS_RATE = 23     # 3: rate of change of the smoothed position error over the last step, m/s
EST_NX = 26
EST_NOISE_COLS = 12


@njit
def estimator_advance(p: np.ndarray, x: np.ndarray, noise: np.ndarray, t_s: float) -> bool:
    """Step the error processes over every grid time up to t_s; True if the noise block ran out first (refill it
    and call again), False when done."""
    while x[EST_X_T_NEXT] <= t_s + 1e-9:
        row = int(x[EST_X_ROW])
        if row >= noise.shape[0]:
            return True
        for i in range(3):
            x[EST_X_POS_ERR + i] = p[EST_P_POS_A + i] * x[EST_X_POS_ERR + i] + p[EST_P_POS_B + i] * noise[row, i]
            x[EST_X_VEL_ERR + i] = (p[EST_P_VEL_A + i] * x[EST_X_VEL_ERR + i]
                                    + p[EST_P_VEL_B + i] * noise[row, 3 + i])
            x[EST_X_VEL_WHITE + i] = p[EST_P_VEL_WHITE + i] * noise[row, 6 + i]
            x[EST_X_ATT_ERR + i] = (p[EST_P_ATT_A + i] * x[EST_X_ATT_ERR + i]
                                    + p[EST_P_ATT_B + i] * noise[row, 9 + i])
        a = p[EST_P_SMOOTH_A]
        for i in range(9):
            before = x[EST_X_SMOOTH + i]
            x[EST_X_SMOOTH + i] = a * before + (1.0 - a) * x[EST_X_POS_ERR + (i if i < 6 else i + 3)]
            if i < 3:
                x[EST_X_POS_RATE + i] = (x[EST_X_SMOOTH + i] - before) / p[EST_P_STEP_S]
        x[EST_X_ROW] = row + 1
        x[EST_X_T_NEXT] += p[EST_P_STEP_S]
    return False


@njit
def _rotvec_quat(vx: float, vy: float, vz: float) -> tuple[float, float, float, float]:
    """Unit quaternion of the rotation vector v (rad)."""
    a = math.sqrt(vx * vx + vy * vy + vz * vz)
    if a < 1e-12:
        return (1.0, 0.5 * vx, 0.5 * vy, 0.5 * vz)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), s * vx, s * vy, s * vz)


@njit
def attitude_error_quat(x: np.ndarray) -> tuple[float, float, float, float]:
    """The attitude error of state x as a unit quaternion (body frame)."""
    a = EST_X_SMOOTH + 6
    return _rotvec_quat(x[a], x[a + 1], x[a + 2])


@njit
def estimate_into(p: np.ndarray, x: np.ndarray, truth: np.ndarray, out: np.ndarray) -> None:
    """out (the layout of the rigid body's state, dynamics.X_*) = truth with position, velocity and attitude
    replaced by their estimates."""
    for i in range(truth.shape[0]):
        out[i] = truth[i]
    lat = p[EST_P_LATENCY_S]
    for i in range(3):
        v = truth[X_VEL_NED_M_S + i]
        out[X_POS_NED_M + i] = truth[X_POS_NED_M + i] - lat * v + x[EST_X_SMOOTH + i]
        out[X_VEL_NED_M_S + i] = (v + x[EST_X_SMOOTH + 3 + i] + x[EST_X_VEL_WHITE + i]
                                  + p[EST_P_VEL_FOLLOWS] * x[EST_X_POS_RATE + i])
    q = (truth[X_QUAT], truth[X_QUAT + 1], truth[X_QUAT + 2], truth[X_QUAT + 3])
    if lat > 0.0:
        w = X_RATES_FRD_RAD_S
        q = quat_multiply_tuple(q, _rotvec_quat(-lat * truth[w], -lat * truth[w + 1], -lat * truth[w + 2]))
    q = quat_multiply_tuple(q, attitude_error_quat(x))
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    for i in range(4):
        out[X_QUAT + i] = q[i] / n


def is_modelled(settings: EstimatorSettings) -> bool:
    """False when the settings make the estimate the truth (all stds and the latency zero, no reset)."""
    return (any(v > 0.0 for v in (*settings.position_error_std_m, *settings.velocity_error_std_m_s,
                                  *settings.velocity_noise_m_s, *settings.attitude_error_std_deg))
            or settings.latency_s > 0.0 or settings.reset_after_liftoff_s > 0.0)


class Estimator:
    """EKF-like estimate of one mock vehicle: `advance(t_s, truth)` steps the error processes to t_s (and makes
    the scheduled reset), `estimate(truth)` gives the estimated state vector, `reset_counter` is ODOMETRY's."""

    _BLOCK = 2048   # noise rows drawn at a time

    def __init__(self, settings: EstimatorSettings, seed: int) -> None:
        self.settings = settings
        step = float(settings.step_s)
        p = np.zeros(EST_NP)

        def ab(std, tau):
            a = [math.exp(-step / float(t)) for t in tau]
            return a, [float(s) * math.sqrt(1.0 - ai * ai) for s, ai in zip(std, a)]

        p[EST_P_POS_A:EST_P_POS_A + 3], p[EST_P_POS_B:EST_P_POS_B + 3] = ab(settings.position_error_std_m,
                                                                              settings.position_error_tau_s)
        p[EST_P_VEL_A:EST_P_VEL_A + 3], p[EST_P_VEL_B:EST_P_VEL_B + 3] = ab(settings.velocity_error_std_m_s,
                                                                              settings.velocity_error_tau_s)
        p[EST_P_VEL_WHITE:EST_P_VEL_WHITE + 3] = [float(v) for v in settings.velocity_noise_m_s]
        p[EST_P_ATT_A:EST_P_ATT_A + 3], p[EST_P_ATT_B:EST_P_ATT_B + 3] = ab(
            [math.radians(float(v)) for v in settings.attitude_error_std_deg], settings.attitude_error_tau_s)
        p[EST_P_LATENCY_S] = float(settings.latency_s)
        p[EST_P_STEP_S] = step
        smooth = float(settings.error_smoothing_s)
        p[EST_P_SMOOTH_A] = math.exp(-step / smooth) if smooth > 0.0 else 0.0
        if settings.velocity_error_follows_position and not smooth > 0.0:
            raise ValueError("estimator.velocity_error_follows_position needs error_smoothing_s > 0 (the rate of "
                             "change of an unsmoothed Gauss-Markov process is white noise)")
        p[EST_P_VEL_FOLLOWS] = 1.0 if settings.velocity_error_follows_position else 0.0
        self.params = p
        self._rng = np.random.default_rng([int(seed), 0xE5717])
        self.noise = np.empty((self._BLOCK, EST_NOISE_COLS))
        self.x = np.zeros(EST_NX)
        # start in the processes' stationary distribution (a flight does not begin with a perfect estimate)
        first = self._rng.standard_normal(EST_NOISE_COLS)
        for i in range(3):
            self.x[EST_X_POS_ERR + i] = float(settings.position_error_std_m[i]) * first[i]
            self.x[EST_X_VEL_ERR + i] = float(settings.velocity_error_std_m_s[i]) * first[3 + i]
            self.x[EST_X_ATT_ERR + i] = math.radians(float(settings.attitude_error_std_deg[i])) * first[9 + i]
        self.x[EST_X_SMOOTH:EST_X_SMOOTH + 6] = self.x[EST_X_POS_ERR:EST_X_POS_ERR + 6]
        self.x[EST_X_SMOOTH + 6:EST_X_SMOOTH + 9] = self.x[EST_X_ATT_ERR:EST_X_ATT_ERR + 3]
        self.refill_noise()
        self.reset_counter = int(settings.reset_counter_at_boot)
        self._liftoff_s: float | None = None
        self._reset_done = settings.reset_after_liftoff_s <= 0.0
        self._out = np.zeros(0)

    def refill_noise(self) -> None:
        """Next block of the seeded white noise (the kernel ran out)."""
        self._rng.standard_normal(out=self.noise)
        self.x[EST_X_ROW] = 0.0

    def advance(self, t_s: float, truth: np.ndarray | None = None) -> None:
        """Step the error processes up to t_s; with the truth (dynamics.x) also watch for the first lift-off and
        make the scheduled reset."""
        while estimator_advance(self.params, self.x, self.noise, float(t_s)):
            self.refill_noise()
        if self._reset_done or truth is None:
            return
        if self._liftoff_s is None:
            if truth[X_ON_GROUND] == 0.0:
                self._liftoff_s = float(t_s)
        elif t_s >= self._liftoff_s + self.settings.reset_after_liftoff_s:
            self._reset_done = True
            self.reset_counter = (self.reset_counter + 1) % 256
            jump = float(self.settings.reset_position_jump_m)
            if jump > 0.0:
                j = jump * self._rng.standard_normal(3)
                self.x[EST_X_POS_ERR:EST_X_POS_ERR + 3] += j
                self.x[EST_X_SMOOTH:EST_X_SMOOTH + 3] += j        # a reset is a jump, not smoothed

    @property
    def attitude_error_quat(self) -> tuple[float, float, float, float]:
        """The attitude error as a unit quaternion (body frame): q_est = q_true (x) this."""
        return attitude_error_quat(self.x)

    def estimate(self, truth: np.ndarray) -> np.ndarray:
        """The estimated state vector (layout dynamics.X_*; a buffer reused by the next call)."""
        if self._out.shape[0] != truth.shape[0]:
            self._out = np.zeros(truth.shape[0])
        estimate_into(self.params, self.x, truth, self._out)
        return self._out
