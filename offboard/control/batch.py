"""The SMC / SMC+DO law of `law.py` for N vehicles at once (pure numpy, no I/O).

Same formulas and discretizations as `SlidingModeController`, `DisturbanceObserver` (auxiliary form),
`Allocator` (tilt, thrust and rotor limits) and `SecondOrderReferenceFilter`, written on arrays; where the scalar
code branches per vehicle, masks select. Layout is component-major: a 3-vector per vehicle has shape (3, N), a
3x3 matrix per vehicle (3, 3, N), per-vehicle scalars (N,). The reference is shared by all vehicles.
Per-vehicle nominal model: mass (kg), principal inertia (kg m^2) and hover thrust (PX4 normalized); gains,
geometry and limits are shared. World NED, body FRD, SI units; generalized order x, y, z, roll, pitch, yaw.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..frames import GRAVITY_M_S2
from .law import SlidingModeGains
from .types import Reference

_TWO_PI = 2.0 * np.pi


# --- small batched helpers -----------------------------------------------------------------------------------------

def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (3, N) of quaternions (4, N) [w, x, y, z] (as frames.quat_to_euler)."""
    w, x, y, z = q
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rotation_to_quat(m: np.ndarray) -> np.ndarray:
    """Quaternions (4, N), w >= 0, of rotation matrices (3, 3, N) (Shepperd, as frames.rotation_to_quat)."""
    n = m.shape[2]
    q = np.empty((4, n))
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    b0 = tr > 0.0
    b1 = ~b0 & (m[0, 0] > m[1, 1]) & (m[0, 0] > m[2, 2])
    b2 = ~b0 & ~b1 & (m[1, 1] > m[2, 2])
    b3 = ~b0 & ~b1 & ~b2
    if b0.all():
        s = 2.0 * np.sqrt(tr + 1.0)
        q[0] = 0.25 * s
        q[1] = (m[2, 1] - m[1, 2]) / s
        q[2] = (m[0, 2] - m[2, 0]) / s
        q[3] = (m[1, 0] - m[0, 1]) / s
    else:
        for sel, (i, j, k) in ((b0, None), (b1, (0, 1, 2)), (b2, (1, 0, 2)), (b3, (2, 0, 1))):
            if not sel.any():
                continue
            mm = m[:, :, sel]
            if i is None:
                s = 2.0 * np.sqrt(mm[0, 0] + mm[1, 1] + mm[2, 2] + 1.0)
                qs = [0.25 * s, (mm[2, 1] - mm[1, 2]) / s, (mm[0, 2] - mm[2, 0]) / s, (mm[1, 0] - mm[0, 1]) / s]
            elif i == 0:
                s = 2.0 * np.sqrt(1.0 + mm[0, 0] - mm[1, 1] - mm[2, 2])
                qs = [(mm[2, 1] - mm[1, 2]) / s, 0.25 * s, (mm[0, 1] + mm[1, 0]) / s, (mm[0, 2] + mm[2, 0]) / s]
            elif i == 1:
                s = 2.0 * np.sqrt(1.0 + mm[1, 1] - mm[0, 0] - mm[2, 2])
                qs = [(mm[0, 2] - mm[2, 0]) / s, (mm[0, 1] + mm[1, 0]) / s, 0.25 * s, (mm[1, 2] + mm[2, 1]) / s]
            else:
                s = 2.0 * np.sqrt(1.0 + mm[2, 2] - mm[0, 0] - mm[1, 1])
                qs = [(mm[1, 0] - mm[0, 1]) / s, (mm[0, 2] + mm[2, 0]) / s, (mm[1, 2] + mm[2, 1]) / s, 0.25 * s]
            q[:, sel] = np.array(qs)
    # frames.quat_normalize: unit norm, w >= 0
    q /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q *= np.where(q[0] < 0.0, -1.0, 1.0)
    return q


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (as sliding.wrap_angle_error)."""
    return (x + np.pi) % _TWO_PI - np.pi


def _per_vehicle(gain, n: int) -> np.ndarray:
    """A per-channel gain (6,) shared by all vehicles as a column (6, 1), or one per vehicle (6, N) as is."""
    g = np.asarray(gain, dtype=float)
    if g.ndim == 1:
        return g[:, None]
    if g.shape != (6, n):
        raise ValueError(f"per-vehicle gains: shape {g.shape}, expected (6,) or (6, {n})")
    return g


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M v for (3, 3, N) and (3, N)."""
    return np.einsum("ijn,jn->in", m, v)


def matTvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M^T v for (3, 3, N) and (3, N)."""
    return np.einsum("jin,jn->in", m, v)


# --- the nominal model ---------------------------------------------------------------------------------------------

@dataclass
class RotationalTerms:
    """The rotational block of `UnifiedModel` at one tick, per vehicle."""
    cr: np.ndarray
    sr: np.ndarray
    cp: np.ndarray
    sp: np.ndarray
    w: np.ndarray          # W(eta) (3, 3, N): omega_frd = W eta'
    m_eta: np.ndarray      # W^T J W (3, 3, N)
    c_qd: np.ndarray       # C eta' (3, N)
    m_dot_qd: np.ndarray   # M' eta' (3, N)


def rotational_terms(inertia: np.ndarray, roll: np.ndarray, pitch: np.ndarray, eta_dot: np.ndarray
                     ) -> RotationalTerms:
    """`UnifiedModel.rotational_terms` for N vehicles; inertia (3, N) principal moments."""
    n = roll.shape[0]
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    droll, dpitch = eta_dot[0], eta_dot[1]
    w = np.zeros((3, 3, n))
    w[0, 0] = 1.0
    w[0, 2] = -sp
    w[1, 1] = cr
    w[1, 2] = sr * cp
    w[2, 1] = -sr
    w[2, 2] = cr * cp
    wd = np.zeros((3, 3, n))
    wd[0, 2] = -cp * dpitch
    wd[1, 1] = -sr * droll
    wd[1, 2] = cr * cp * droll - sr * sp * dpitch
    wd[2, 1] = -cr * droll
    wd[2, 2] = -sr * cp * droll - cr * sp * dpitch
    j = inertia[:, None, :]
    jw = j * w                                   # J W (J diagonal: row scaling)
    m_eta = np.einsum("kin,kjn->ijn", w, jw)     # W^T J W
    omega = matvec(w, eta_dot)
    h = matvec(jw, eta_dot)
    gyro = np.array([omega[1] * h[2] - omega[2] * h[1], omega[2] * h[0] - omega[0] * h[2],
                     omega[0] * h[1] - omega[1] * h[0]])
    j_wd_qd = inertia * matvec(wd, eta_dot)
    c_qd = matTvec(w, j_wd_qd + gyro)
    m_dot_qd = matTvec(wd, h) + matTvec(w, j_wd_qd)   # (W'^T J W + W^T J W') eta'
    return RotationalTerms(cr, sr, cp, sp, w, m_eta, c_qd, m_dot_qd)


# --- allocation ----------------------------------------------------------------------------------------------------

class BatchAllocator:
    """`Allocator` for N vehicles: per-vehicle nominal mass, rotor limit and hover thrust, shared geometry."""

    def __init__(self, mass_kg: np.ndarray, max_thrust_per_rotor_n: np.ndarray, rotor_x_m: float, rotor_y_m: float,
                 yaw_moment_per_thrust_m: float, tilt_max_rad: float, hover_thrust: np.ndarray,
                 thrust_min_fraction: float = 0.05, thrust_max_fraction: float = 0.95) -> None:
        self.mass_kg = np.asarray(mass_kg, dtype=float)
        self.rotor_max_n = np.asarray(max_thrust_per_rotor_n, dtype=float)
        self.max_total_n = 4.0 * self.rotor_max_n
        self.thrust_min_n = thrust_min_fraction * self.max_total_n
        self.thrust_max_n = thrust_max_fraction * self.max_total_n
        self._thrust_max_sq = self.thrust_max_n ** 2
        self.tan_tilt_max = math.tan(tilt_max_rad)
        self.hover_thrust = np.asarray(hover_thrust, dtype=float)
        self.weight_n = self.mass_kg * GRAVITY_M_S2
        self.rx, self.ry, self.km = float(rotor_x_m), float(rotor_y_m), float(yaw_moment_per_thrust_m)

    def thrust_and_attitude(self, force_ned_n: np.ndarray, yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Thrust (N,) and desired rotation R_sp (3, 3, N) for the thrust forces u_p (3, N)."""
        fn, fe, fd = force_ned_n
        f_up = -fd
        bad = ~(np.isfinite(fn) & np.isfinite(fe) & np.isfinite(f_up))
        if bad.any():
            fn, fe, f_up = np.where(bad, 0.0, fn), np.where(bad, 0.0, fe), np.where(bad, self.weight_n, f_up)
        f_up = np.minimum(np.maximum(f_up, self.thrust_min_n), self.thrust_max_n)
        f_h = np.hypot(fn, fe)
        f_h_max = np.minimum(f_up * self.tan_tilt_max, np.sqrt(np.maximum(self._thrust_max_sq - f_up ** 2, 0.0)))
        over = f_h > f_h_max
        if over.any():
            scale = np.where(over, f_h_max / np.where(over, f_h, 1.0), 1.0)
            fn, fe, f_h = fn * scale, fe * scale, np.where(over, f_h_max, f_h)
        thrust_n = np.sqrt(f_up * f_up + f_h * f_h)
        zb0, zb1, zb2 = -fn / thrust_n, -fe / thrust_n, f_up / thrust_n
        yc0, yc1 = -math.sin(yaw_rad), math.cos(yaw_rad)   # yc2 = 0
        xb0 = yc1 * zb2
        xb1 = -(yc0 * zb2)
        xb2 = yc0 * zb1 - yc1 * zb0
        nrm = np.sqrt(xb0 * xb0 + xb1 * xb1 + xb2 * xb2)
        xb0, xb1, xb2 = xb0 / nrm, xb1 / nrm, xb2 / nrm
        r_sp = np.empty((3, 3, fn.shape[0]))
        r_sp[0, 0], r_sp[1, 0], r_sp[2, 0] = xb0, xb1, xb2
        r_sp[0, 1] = zb1 * xb2 - zb2 * xb1
        r_sp[1, 1] = zb2 * xb0 - zb0 * xb2
        r_sp[2, 1] = zb0 * xb1 - zb1 * xb0
        r_sp[0, 2], r_sp[1, 2], r_sp[2, 2] = zb0, zb1, zb2
        return thrust_n, r_sp

    def normalized_thrust(self, thrust_n: np.ndarray) -> np.ndarray:
        """PX4 normalized collective thrust in [0, 1] with hover_thrust at m g."""
        return np.minimum(np.maximum(thrust_n / self.weight_n * self.hover_thrust, 0.0), 1.0)

    def _rotors(self, t: np.ndarray, tx, ty, tz) -> np.ndarray:
        a, b = tx / (4.0 * self.ry), ty / (4.0 * self.rx)
        c = tz / (4.0 * self.km) if self.km > 0 else 0.0 * tz
        ta, tb = t - a, t + a
        return np.array([ta + b + c, tb - b + c, tb + b - c, ta - b - c])

    def thrust_and_torque(self, thrust_n: np.ndarray, torque_frd_n_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The thrust/torque pairs the rotors can make (yaw reduced first, then roll/pitch scaled)."""
        tx, ty, tz = torque_frd_n_m
        rotors = self._rotors(thrust_n / 4.0, tx, ty, tz)
        hi = self.rotor_max_n
        ok = (rotors.min(axis=0) >= 0.0) & (rotors.max(axis=0) <= hi)
        if ok.all():
            return thrust_n, torque_frd_n_m
        thrust_n = thrust_n.copy()
        tau = np.array(torque_frd_n_m, dtype=float)
        idx = np.flatnonzero(~ok)
        thrust_n[idx], tau[:, idx] = self._limit(thrust_n[idx], tau[:, idx], hi[idx])
        return thrust_n, tau

    def _limit(self, thrust_n: np.ndarray, tau: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The saturated branch of Allocator.thrust_and_torque on a subset."""
        lo = 0.0
        t = thrust_n / 4.0
        zero = np.zeros_like(t)
        rp = self._rotors(zero, tau[0], tau[1], zero)
        room = np.minimum(t - lo, hi - t)
        span = np.abs(rp).max(axis=0)
        fit = span > room
        mid = fit & (span > 0.5 * (hi - lo))
        shift = fit & ~mid
        if mid.any():
            tau[:2, mid] *= 0.5 * (hi[mid] - lo) / span[mid]
            t[mid] = 0.5 * (hi[mid] + lo)
        if shift.any():
            t[shift] = np.minimum(np.maximum(t[shift], lo + span[shift]), hi[shift] - span[shift])
        if fit.any():
            rp = self._rotors(zero, tau[0], tau[1], zero)
        if self.km > 0:
            yaw = tau[2] != 0.0
            if yaw.any():
                unit = 1.0 / (4.0 * self.km)
                per = np.array([unit, unit, -unit, -unit])[:, None] * tau[2]
                base = t + rp
                k = np.where(per > 0, (hi - base) / np.where(per > 0, per, 1.0),
                             np.where(per < 0, (lo - base) / np.where(per < 0, per, 1.0), 1.0))
                k = np.minimum(k.min(axis=0), 1.0)
                tau[2] = np.where(yaw, tau[2] * np.maximum(k, 0.0), tau[2])
        return 4.0 * t, tau


# --- observer and reference filter ---------------------------------------------------------------------------------

class BatchObserver:
    """`DisturbanceObserver` (auxiliary form) for N vehicles: d^ (6, N); channels outside `channels` stay 0."""

    def __init__(self, n: int, gain_per_s, d_max, channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5)) -> None:
        self.gain_per_s = _per_vehicle(gain_per_s, n)
        self.d_max = np.asarray(d_max, dtype=float)[:, None]
        self.mask = np.zeros((6, 1), dtype=bool)
        self.mask[list(channels)] = True
        self.n = n
        self.rejected_samples = np.zeros(n, dtype=int)
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.d_hat = np.zeros((6, n))
        self._t_prev = np.zeros(n)
        self._p_prev = np.zeros((6, n))
        self._h_prev = np.zeros((6, n))
        self._has_prev = np.zeros(n, dtype=bool)
        self._u_prev = np.zeros((6, n))
        self._has_u = np.zeros(n, dtype=bool)

    def update(self, t_s: float, finite: np.ndarray, p: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Advance to the sample at t_s: finite (N,) = the state sample is usable, p = M q' and
        h = -C q' - G + M' q' (6, N). Returns d^ (6, N)."""
        self.rejected_samples += ~finite
        use = finite & self._has_prev & self._has_u
        dt = t_s - self._t_prev
        if finite.all():
            self._t_prev[:] = t_s
        else:
            self._t_prev[finite] = t_s
        if use.any():
            step = use & (dt > 0.0)
            self.rejected_samples += use & ~step
            d_same = dt[0] if (dt == dt[0]).all() else None
            with np.errstate(divide="ignore", invalid="ignore"):
                if d_same is not None:
                    measured = (p - self._p_prev) / d_same - self._u_prev - 0.5 * (h + self._h_prev)
                    a = np.exp(-self.gain_per_s * d_same)
                else:
                    measured = (p - self._p_prev) / dt - self._u_prev - 0.5 * (h + self._h_prev)
                    a = np.exp(-self.gain_per_s * dt)
            good = np.isfinite(np.where(self.mask, measured, 0.0)).all(axis=0)
            self.rejected_samples += step & ~good
            step &= good
            d = a * self.d_hat + (1.0 - a) * measured
            d = np.where(self.mask, d, 0.0)
            d = np.minimum(np.maximum(d, -self.d_max), self.d_max)
            self.d_hat = d if step.all() else np.where(step, d, self.d_hat)
        if finite.all():
            self._p_prev, self._h_prev = p, h
            self._has_prev[:] = True
        else:
            self._p_prev = np.where(finite, p, self._p_prev)
            self._h_prev = np.where(finite, h, self._h_prev)
            self._has_prev |= finite
        return self.d_hat

    def record_input(self, u_applied: np.ndarray) -> None:
        """The generalized input (6, N) applied from the last sample until the next one."""
        ok = np.isfinite(u_applied).all(axis=0)
        self.rejected_samples += ~ok
        self._u_prev = u_applied.copy() if ok.all() else np.where(ok, u_applied, self._u_prev)
        self._has_u |= ok


class BatchReferenceFilter:
    """`SecondOrderReferenceFilter` for (k, N) channels: x'' = w^2 (r - x) - 2 w x'."""

    def __init__(self, omega_rad_s: float) -> None:
        self.omega = float(omega_rad_s)
        self.initialized = False

    def update(self, r: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.initialized:
            self.x, self.v = r.copy(), np.zeros_like(r)
            self.initialized = True
        w = self.omega
        if dt_s > 0.0:
            y0 = self.x - r
            b = self.v + w * y0
            e = math.exp(-w * dt_s)
            y = y0 + b * dt_s
            self.x = r + y * e
            self.v = (b - w * y) * e
        acc = w * w * (r - self.x) - 2.0 * w * self.v
        return self.x, self.v, acc


# --- the law -------------------------------------------------------------------------------------------------------

@dataclass
class BatchOutput:
    """One tick for N vehicles (arrays (k, N)): what `ControlOutput` carries, the parts the batch needs."""
    t_s: float
    u: np.ndarray                 # (6, N) asked for
    u_applied: np.ndarray         # (6, N) delivered (fed to the observer)
    d_hat: np.ndarray             # (6, N)
    s: np.ndarray                 # (6, N)
    q_d: np.ndarray               # (6, N)
    thrust_n: np.ndarray          # (N,)
    thrust_normalized: np.ndarray  # (N,)
    attitude_sp: np.ndarray       # (4, N) quaternion FRD -> NED
    torque_frd_n_m: np.ndarray    # (3, N)


class BatchSlidingModeController:
    """SMC ('sat' switching, no observer) or SMC+DO ('tanh' + observer) for N vehicles; output 'torque' (the
    unified 6-channel law) or 'attitude' (translational channels only).

    Mixed batches: switching_mode may be a per-vehicle bool array (True = 'tanh'); then the observer's estimate
    is used by the 'tanh' vehicles only (the others see d^ = 0, as SMC), so SMC and SMC+DO fly in one batch."""

    def __init__(self, mass_kg: np.ndarray, inertia_kg_m2: np.ndarray, gains: SlidingModeGains,
                 allocator: BatchAllocator, observer: BatchObserver | None, switching_mode,
                 output: str = "torque", attitude_filter_rad_s: float = 30.0) -> None:
        if output not in ("torque", "attitude"):
            raise ValueError(f"unknown output {output!r}")
        self._tanh_mask = None
        if not isinstance(switching_mode, str):
            self._tanh_mask = np.asarray(switching_mode, dtype=bool)
            if self._tanh_mask.all() or not self._tanh_mask.any():
                switching_mode, self._tanh_mask = ("tanh" if self._tanh_mask.all() else "sat"), None
            else:
                switching_mode = "mixed"
        if switching_mode not in ("sat", "tanh", "mixed"):
            raise ValueError(f"unknown switching mode {switching_mode!r}")
        self.mass_kg = np.asarray(mass_kg, dtype=float)
        self.n = self.mass_kg.shape[0]
        self.inertia = np.ascontiguousarray(np.asarray(inertia_kg_m2, dtype=float).T)   # (3, N)
        self.gravity_z = -self.mass_kg * GRAVITY_M_S2
        self.gains, self.allocator, self.observer = gains, allocator, observer
        self.switching_mode, self.output = switching_mode, output
        col = {k: _per_vehicle(getattr(gains, k), self.n)
               for k in ("lambda_per_s", "k_switch", "boundary_layer", "kappa", "k_linear_per_s")}
        self._lam, self._ks, self._phi, self._kappa, self._kl = (col["lambda_per_s"], col["k_switch"],
                                                                 col["boundary_layer"], col["kappa"],
                                                                 col["k_linear_per_s"])
        self.attitude_filter = BatchReferenceFilter(attitude_filter_rad_s)
        self._t_prev: float | None = None

    def _law(self, sl: slice, e, e_dot, qd_ddot) -> tuple[np.ndarray, np.ndarray]:
        """(acceleration demand, s) of SlidingModeController._law before the model terms."""
        lam = self._lam[sl]
        s = e_dot + lam * e
        if self.switching_mode == "sat":
            sw = np.clip(s / self._phi[sl], -1.0, 1.0)
        elif self.switching_mode == "tanh":
            sw = np.tanh(self._kappa[sl] * s)
        else:
            sw = np.where(self._tanh_mask, np.tanh(self._kappa[sl] * s), np.clip(s / self._phi[sl], -1.0, 1.0))
        acc = qd_ddot - lam * e_dot - self._kl[sl] * s - self._ks[sl] * sw
        return acc, s

    def update(self, t_s: float, position_ned_m: np.ndarray, velocity_ned_m_s: np.ndarray,
               quaternion: np.ndarray, rates_frd_rad_s: np.ndarray, ref: Reference) -> BatchOutput:
        """One tick for N state samples (3, N) / (4, N) at t_s and the shared reference."""
        dt_s = 0.0 if self._t_prev is None else max(t_s - self._t_prev, 0.0)
        self._t_prev = t_s
        n = self.n
        # generalized coordinates (law.generalized_coordinates)
        eta = quat_to_euler(quaternion)
        roll, pitch = eta[0], eta[1]
        rt_cr, rt_sr = np.cos(roll), np.sin(roll)
        tp = np.tan(pitch)
        p_, q_, r_ = rates_frd_rad_s
        eta_dot = np.array([p_ + rt_sr * tp * q_ + rt_cr * tp * r_, rt_cr * q_ - rt_sr * r_,
                            (rt_sr * q_ + rt_cr * r_) / np.cos(pitch)])
        rot = rotational_terms(self.inertia, roll, pitch, eta_dot) if self.output == "torque" or \
            self.observer is not None else None

        d_hat = np.zeros((6, n))
        if self.observer is not None:
            finite = (np.isfinite(position_ned_m).all(axis=0) & np.isfinite(eta).all(axis=0)
                      & np.isfinite(velocity_ned_m_s).all(axis=0) & np.isfinite(eta_dot).all(axis=0))
            mom = np.empty((6, n))
            mom[:3] = self.mass_kg * velocity_ned_m_s
            mom[3:] = matvec(rot.m_eta, eta_dot)
            h = np.zeros((6, n))
            h[2] = -self.gravity_z
            h[3:] = rot.m_dot_qd - rot.c_qd
            d_hat = self.observer.update(t_s, finite, mom, h).copy()
            if self._tanh_mask is not None:
                d_hat *= self._tanh_mask   # SMC vehicles of a mixed batch fly without the estimate

        # translational channels
        e_p = position_ned_m - ref.position_ned_m[:, None]
        e_p_dot = velocity_ned_m_s - ref.velocity_ned_m_s[:, None]
        u = np.zeros((6, n))
        s = np.zeros((6, n))
        acc, s[:3] = self._law(slice(0, 3), e_p, e_p_dot, ref.acceleration_ned_m_s2[:, None])
        u[:3] = self.mass_kg * acc + 0.0
        u[2] += self.gravity_z
        u[:3] -= d_hat[:3]
        al = self.allocator
        thrust_n, r_sp = al.thrust_and_attitude(u[:3], ref.yaw_rad)
        att_sp = rotation_to_quat(r_sp)
        eta_sp = quat_to_euler(att_sp)
        q_d = np.empty((6, n))
        q_d[:3] = ref.position_ned_m[:, None]
        q_d[3:5] = eta_sp[:2]
        q_d[5] = ref.yaw_rad
        qw, qx, qy, qz = quaternion
        z_axis = np.array([2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)])
        u_applied = np.zeros((6, n))
        torque = np.zeros((3, n))
        if self.output == "torque":
            rp, rp_dot, rp_ddot = self.attitude_filter.update(eta_sp[:2], dt_s)
            q_d[3:5] = rp
            eta_d_dot = np.empty((3, n))
            eta_d_dot[:2] = rp_dot
            eta_d_dot[2] = ref.yaw_rate_rad_s
            eta_d_ddot = np.empty((3, n))
            eta_d_ddot[:2] = rp_ddot
            eta_d_ddot[2] = ref.yaw_acceleration_rad_s2
            e_eta = wrap_angle(eta - q_d[3:])
            acc, s[3:] = self._law(slice(3, 6), e_eta, eta_dot - eta_d_dot, eta_d_ddot)
            u[3:] = matvec(rot.m_eta, acc) + rot.c_qd + 0.0 - d_hat[3:]
            torque_req = _solve_wt(rot, u[3:])
            thrust_n, torque = al.thrust_and_torque(thrust_n, torque_req)
            u_applied[3:] = matTvec(rot.w, torque)
        u_applied[:3] = -thrust_n * z_axis
        if self.observer is not None:
            self.observer.record_input(u_applied)
        return BatchOutput(t_s=t_s, u=u, u_applied=u_applied, d_hat=d_hat, s=s, q_d=q_d, thrust_n=thrust_n,
                           thrust_normalized=al.normalized_thrust(thrust_n), attitude_sp=att_sp,
                           torque_frd_n_m=torque)


def _solve_wt(rot: RotationalTerms, u: np.ndarray) -> np.ndarray:
    """tau with W^T tau = u (W^T = [[1, 0, 0], [0, cr, -sr], [-sp, sr cp, cr cp]]), in closed form."""
    cr, sr, cp, sp = rot.cr, rot.sr, rot.cp, rot.sp
    x = (u[2] + sp * u[0]) / cp
    return np.array([u[0], cr * u[1] + sr * x, cr * x - sr * u[1]])
