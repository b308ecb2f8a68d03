"""Vectorized Monte-Carlo simulation: N vehicles of one scenario in one numpy state (the batch twin of `sim.py`).

`run_batch(scenario, law, params)` flies N copies of the scenario at once, each with its own true mass, inertia,
model errors (nominal mass / inertia / hover-thrust scales, as `MismatchSettings`) and disturbance seed, with the
controller vectorized too (`offboard.control.batch`). Vehicle i gives the same time series as
`run_scenario(params.vehicle_scenario(scenario, i), law)` (to rounding; tested to 1e-9).

Shared by all vehicles: the reference, the gains, the geometry and limits, the deterministic disturbances
(sinusoid, constant wind, gust); per vehicle: the Dryden turbulence (seeded). Output 'torque' (the paper's
experiment) only: the attitude output's PX4-like inner loop is not vectorized. World NED, body FRD, SI units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Callable, Optional, Sequence

import numpy as np

from offboard.build import LAWS, build_trajectory, check_feasible
from offboard.control.batch import BatchAllocator, BatchObserver, BatchSlidingModeController
from offboard.control.law import SlidingModeGains
from offboard.frames import GRAVITY_M_S2
from offboard.settings import ControllerSettings, DrydenSettings, DisturbanceSettings, Scenario, VehicleSettings

from .batch_dynamics import BatchDynamics, BatchMixer
from .disturbance import ConstantWind, DrydenWind, OneMinusCosineGust, SinusoidDisturbance


# --- per-vehicle parameters ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BatchParameters:
    """Truth and model errors of N vehicles (arrays of length N; inertia (N, 3)).

    mass_kg, inertia_kg_m2: the simulated truth; mass_scale, inertia_scale, hover_thrust_scale: the controller's
    nominal model = truth times these (as `MismatchSettings`); seed: the vehicle's disturbance seed."""
    mass_kg: np.ndarray
    inertia_kg_m2: np.ndarray
    mass_scale: np.ndarray
    inertia_scale: np.ndarray
    hover_thrust_scale: np.ndarray
    seed: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.mass_kg)
        for name in ("mass_kg", "mass_scale", "inertia_scale", "hover_thrust_scale", "seed"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name}: shape {np.shape(getattr(self, name))}, expected ({n},)")
        if np.shape(self.inertia_kg_m2) != (n, 3):
            raise ValueError(f"inertia_kg_m2: shape {np.shape(self.inertia_kg_m2)}, expected ({n}, 3)")

    @property
    def n(self) -> int:
        return len(self.mass_kg)

    @classmethod
    def of_scenario(cls, scenario: Scenario, n: int) -> "BatchParameters":
        """N identical copies of the scenario's own vehicle, mismatch and seed."""
        v, mm = scenario.vehicle, scenario.file.mismatch
        return cls(mass_kg=np.full(n, float(v.mass_kg)), inertia_kg_m2=np.tile(np.asarray(v.inertia_kg_m2, float),
                                                                                (n, 1)),
                   mass_scale=np.full(n, float(mm.mass_scale)), inertia_scale=np.full(n, float(mm.inertia_scale)),
                   hover_thrust_scale=np.full(n, float(mm.hover_thrust_scale)),
                   seed=np.full(n, int(scenario.file.seed), dtype=np.int64))

    def tiled(self, k: int) -> "BatchParameters":
        """The N vehicles k times over (k N vehicles), e.g. to fly the same runs with k controllers at once."""
        return BatchParameters(**{f: np.concatenate([getattr(self, f)] * k) for f in
                                  ("mass_kg", "inertia_kg_m2", "mass_scale", "inertia_scale", "hover_thrust_scale",
                                   "seed")})

    def subset(self, index) -> "BatchParameters":
        """The vehicles at index (slice or index array)."""
        return BatchParameters(**{f: np.asarray(getattr(self, f))[index] for f in
                                  ("mass_kg", "inertia_kg_m2", "mass_scale", "inertia_scale", "hover_thrust_scale",
                                   "seed")})

    def vehicle_scenario(self, scenario: Scenario, i: int) -> Scenario:
        """The single-vehicle scenario equal to vehicle i (for `run_scenario`, e.g. to replay one sweep run)."""
        sf = scenario.file
        vehicle = replace(scenario.vehicle, mass_kg=float(self.mass_kg[i]),
                          inertia_kg_m2=tuple(float(x) for x in self.inertia_kg_m2[i]))
        mismatch = replace(sf.mismatch, mass_scale=float(self.mass_scale[i]),
                           inertia_scale=float(self.inertia_scale[i]),
                           hover_thrust_scale=float(self.hover_thrust_scale[i]))
        return replace(scenario, vehicle=vehicle, file=replace(sf, seed=int(self.seed[i]), mismatch=mismatch))


def _gains_per_vehicle(ctrls: Sequence[ControllerSettings], n: int) -> tuple[SimpleNamespace, np.ndarray]:
    """Gains (6, N) of N controller files (a tuning generation in one batch) and their observer gains (6, N).
    Everything else (observer form and bound, allocation limits) must be the same in all of them."""
    if len(ctrls) != n:
        raise ValueError(f"controllers: {len(ctrls)} controller settings for {n} vehicles")
    first = ctrls[0]
    for c in ctrls[1:]:
        if (c.allocation != first.allocation or c.observer.form != first.observer.form
                or c.observer.d_max != first.observer.d_max):
            raise ValueError("controllers: the vehicles of one batch may differ in their gains only (observer "
                             "form, d_max and allocation must be equal)")
    keys = ("lambda_per_s", "k_switch", "boundary_layer", "kappa", "k_linear_per_s")
    gains = SimpleNamespace(**{k: np.array([getattr(c, k) for c in ctrls], dtype=float).T for k in keys})
    return gains, np.array([c.observer.gain_per_s for c in ctrls], dtype=float).T


def build_batch_controller(vehicle: VehicleSettings, ctrl: ControllerSettings | Sequence[ControllerSettings], law,
                           output: str, params: BatchParameters) -> BatchSlidingModeController:
    """`offboard.build.build_controller` for N vehicles: nominal model = truth times the parameter scales.
    law: 'smc' | 'smc_do' for all, or a sequence of N of them (a mixed batch); ctrl: one controller file for all,
    or a sequence of N that differ in their gains (e.g. the candidates of a tuning generation)."""
    laws = [law] if isinstance(law, str) else list(law)
    bad = sorted({x for x in laws if x not in LAWS})
    if bad:
        raise ValueError(f"unknown controller {bad[0]!r} (choose from {', '.join(LAWS)})")
    if not isinstance(law, str) and len(laws) != params.n:
        raise ValueError(f"law: {len(laws)} laws for {params.n} vehicles")
    with_do = np.array([x == "smc_do" for x in laws]) if not isinstance(law, str) else np.full(params.n,
                                                                                              law == "smc_do")
    mass = params.mass_kg * params.mass_scale
    inertia = np.asarray(params.inertia_kg_m2, dtype=float) * params.inertia_scale[:, None]
    if isinstance(ctrl, ControllerSettings):
        gains = SlidingModeGains(ctrl.lambda_per_s, ctrl.k_switch, ctrl.boundary_layer, ctrl.kappa,
                                 ctrl.k_linear_per_s)
        observer_gain = np.asarray(ctrl.observer.gain_per_s, dtype=float)
    else:
        gains, observer_gain = _gains_per_vehicle(ctrl, params.n)
        ctrl = ctrl[0]
    true_hover = params.mass_kg * GRAVITY_M_S2 / vehicle.max_total_thrust_n
    hover = true_hover * params.hover_thrust_scale
    max_rotor_n = mass * GRAVITY_M_S2 / (4.0 * hover)
    al = ctrl.allocation
    allocator = BatchAllocator(mass, max_rotor_n, vehicle.rotor_x_m, vehicle.rotor_y_m,
                               vehicle.yaw_moment_per_thrust_m, math.radians(vehicle.tilt_max_deg), hover,
                               al.thrust_min_fraction, al.thrust_max_fraction)
    observer = None
    if with_do.any():
        ob = ctrl.observer
        if ob.form != "auxiliary":
            raise ValueError(f"observer.form: the batch simulator has the 'auxiliary' form only, not {ob.form!r}")
        channels = (0, 1, 2, 3, 4, 5) if output == "torque" else (0, 1, 2)
        observer = BatchObserver(params.n, observer_gain, ob.d_max, channels)
    return BatchSlidingModeController(mass, inertia, gains, allocator, observer, with_do, output,
                                      al.attitude_filter_rad_s)


# --- disturbances --------------------------------------------------------------------------------------------------

class BatchDryden:
    """`DrydenWind` for N vehicles, each with its own seeded noise (same streams as N scalar filters)."""

    def __init__(self, settings: DrydenSettings, seeds: np.ndarray, dt_s: float, chunk: int = 512) -> None:
        ref = DrydenWind(settings, 0, dt_s)   # the filter constants, computed once by the scalar model
        self.dt_s = ref.dt_s
        self._a, self._g0, self._k, self._r3 = list(ref._a), ref._g0, list(ref._k), ref._r3
        self._rngs = [np.random.default_rng(int(s)) for s in seeds]
        self.n = n = len(self._rngs)
        self._chunk = int(chunk)
        self._noise = np.empty((n, self._chunk, 3))   # per vehicle its own contiguous stretch of its stream
        self._ni = self._chunk
        self._x0 = np.zeros(n)
        self._y1 = np.zeros((2, n))     # first stage, east and down
        self._y2 = np.zeros((2, n))     # second stage
        self._a12 = np.array(self._a[1:])[:, None]
        self._b12 = 1.0 - self._a12
        self._k12 = np.array(self._k[1:])[:, None]
        self._steps = 0
        self._t_s = 0.0
        self.value = np.zeros((3, n))

    def step(self) -> np.ndarray:
        """Advance one dt_s; the turbulence velocity (3, N) (m/s, NED)."""
        if self._ni >= self._chunk:
            for i, rng in enumerate(self._rngs):
                rng.standard_normal(out=self._noise[i])
            self._ni = 0
        noise = self._noise[:, self._ni, :].T      # (3, N)
        self._ni += 1
        out = np.empty((3, self.n))
        self._x0 *= self._a[0]
        self._x0 += self._g0 * noise[0]
        np.multiply(self._k[0], self._x0, out=out[0])
        # east and down together: y1' = a y1 + (1 - a) n; y2' = a y2 + (1 - a) y1; out = k (r3 y1 + (1 - r3) y2)
        a, b, k, r3 = self._a12, self._b12, self._k12, self._r3
        y1, y2 = self._y1, self._y2
        y2 *= a
        y2 += b * y1
        y1 *= a
        y1 += b * noise[1:]
        o = out[1:]
        np.multiply(r3, y1, out=o)
        o += (1.0 - r3) * y2
        o *= k
        self._steps += 1
        self._t_s = self._steps * self.dt_s
        self.value = out
        return out

    def update(self, t_s: float) -> np.ndarray:
        while self._t_s + 0.5 * self.dt_s <= t_s:
            self.step()
        return self.value


class BatchDisturbances:
    """`Disturbances` for N vehicles: shared sinusoid / wind / gust, per-vehicle Dryden."""

    _ZERO = np.zeros((3, 1))

    def __init__(self, settings: DisturbanceSettings, seeds: np.ndarray, dt_s: float) -> None:
        sin = SinusoidDisturbance(settings.sinusoid)
        wind = ConstantWind(settings.wind_ned_m_s)
        gust = OneMinusCosineGust(settings.gust)
        self.sinusoid = None if sin.is_zero else sin
        self.wind = None if wind.is_zero else wind
        self.gust = None if gust.is_zero else gust
        self.dryden = BatchDryden(settings.dryden, seeds, dt_s) if settings.dryden.enabled else None

    def update(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(force (3, 1) N NED, torque (3, 1) N m FRD, wind (3, 1) or (3, N) m/s NED) at t_s."""
        z = self._ZERO
        force = torque = z
        if self.sinusoid is not None:
            f, tq = self.sinusoid.update(t_s)
            force, torque = np.array(f)[:, None], np.array(tq)[:, None]
        if self.wind is None and self.gust is None and self.dryden is None:
            return force, torque, z
        w = [0.0, 0.0, 0.0]
        for model in (self.wind, self.gust):
            if model is not None:
                m = model.update(t_s)
                w = [w[0] + m[0], w[1] + m[1], w[2] + m[2]]
        wind = np.array(w)[:, None]
        if self.dryden is not None:
            wind = wind + self.dryden.update(t_s)
        return force, torque, wind


# --- the run -------------------------------------------------------------------------------------------------------

@dataclass
class BatchResult:
    """One row per controller tick. error_norm_m: |p - p_ref| (T, N); with record, position_ned_m (T, N, 3) and
    d_hat (T, N, 6). Per vehicle (N,): saturation_share, the share of ticks whose translational demand the
    allocation could not deliver (collective thrust limit, tilt limit or rotor limits); command_chatter, the RMS
    tick-to-tick change of the command sent (normalized thrust and normalized torques, 1 = full scale)."""
    controller: str
    output: str
    dt_s: float
    t_s: np.ndarray
    reference_ned_m: np.ndarray
    error_norm_m: np.ndarray
    position_ned_m: Optional[np.ndarray] = None
    d_hat: Optional[np.ndarray] = None
    saturation_share: Optional[np.ndarray] = None
    command_chatter: Optional[np.ndarray] = None

    def metrics(self, settle_s: float = 5.0) -> dict[str, np.ndarray]:
        """Per-vehicle arrays (N,): RMSE of the 3-D position error over the run and for t >= settle_s, and the
        largest error (m), as `offboard.report.metrics`; and saturation_share, command_chatter (see the class)."""
        e = self.error_norm_m
        late = self.t_s >= settle_s
        with np.errstate(invalid="ignore"):
            out = {"rmse_position_m": np.sqrt(np.mean(np.square(e), axis=0)),
                   "rmse_position_after_5s_m": (np.sqrt(np.mean(np.square(e[late]), axis=0)) if late.any()
                                                else np.full(e.shape[1], np.nan)),
                   "max_position_error_m": np.max(e, axis=0)}
        if self.saturation_share is not None:
            out["saturation_share"] = self.saturation_share
        if self.command_chatter is not None:
            out["command_chatter"] = self.command_chatter
        return out


def run_batch(scenario: Scenario, law, params: BatchParameters, output: str | None = None,
              record: bool = False, progress: Callable[[int, int], None] | None = None,
              controllers: Sequence[ControllerSettings] | None = None) -> BatchResult:
    """Fly params.n vehicles of the scenario with controller `law` ('smc' | 'smc_do', or a sequence of N of them:
    both laws in one batch, which amortizes numpy's per-call cost over more vehicles).
    controllers: N controller settings that differ in their gains only (vehicle i flies controllers[i]); default
    the scenario's controller file for all.

    The scenario's vehicle mass/inertia, mismatch and seed are replaced by params (see `BatchParameters`).
    progress(done_ticks, total_ticks) is called about every 1% of the run."""
    sf, vehicle = scenario.file, scenario.vehicle
    output = output or sf.output
    if output != "torque":
        raise ValueError(f"output: the batch simulator flies 'torque' only, not {output!r}")
    traj = build_trajectory(sf.trajectory, scenario.path, sf.duration_s)
    check_feasible(traj, sf.trajectory, vehicle, scenario.controller, sf.duration_s, scenario.path)
    n = params.n
    ctrl = build_batch_controller(vehicle, scenario.controller if controllers is None else controllers, law,
                                  output, params)
    dist = BatchDisturbances(sf.disturbance, params.seed, sf.physics_dt_s)
    dyn = BatchDynamics(vehicle, params.mass_kg, params.inertia_kg_m2)
    mixer = BatchMixer(vehicle)
    ref0 = traj.sample(0.0)
    dyn.reset(ref0.position_ned_m, ref0.yaw_rad, params.mass_kg * GRAVITY_M_S2 / 4.0)
    nominal_max_torque = np.asarray(vehicle.max_torque_frd_n_m, dtype=float)[:, None]
    thrust_full = vehicle.max_total_thrust_n

    n_ticks = int(round(sf.duration_s / sf.dt_s))
    n_sub = int(round(sf.dt_s / sf.physics_dt_s))
    pdt = sf.physics_dt_s
    t_arr = np.empty(n_ticks)
    refs = np.empty((n_ticks, 3))
    err = np.empty((n_ticks, n))
    pos_rec = np.empty((n_ticks, n, 3)) if record else None
    dh_rec = np.empty((n_ticks, n, 6)) if record else None
    every = max(1, n_ticks // 100)
    sat_ticks = np.zeros(n)
    chatter_sq = np.zeros(n)
    cmd_prev = None
    for k in range(n_ticks):
        t = k * sf.dt_s
        ref = traj.sample(t)
        pos = dyn.position
        e = pos - ref.position_ned_m[:, None]
        err[k] = np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        t_arr[k] = t
        refs[k] = ref.position_ned_m
        out = ctrl.update(t, pos, dyn.velocity, dyn.quaternion, dyn.rates, ref)
        if record:
            pos_rec[k] = pos.T
            dh_rec[k] = out.d_hat.T
        # the MAVLink intake of the torque setpoint (Plant.set_torque_target), then the mixer: both are constant
        # until the next tick, so the motor commands are too
        v = out.torque_frd_n_m / nominal_max_torque
        v = np.where(np.isnan(v), 1.0, np.clip(v, -1.0, 1.0)) * nominal_max_torque
        tn = out.thrust_normalized
        tn = np.where(tn > 0.0, np.minimum(tn, 1.0), 0.0)
        cmd = mixer.mix(tn * thrust_full, v)
        # saturation: the thrust vector allocated (along the setpoint's body z) against the translational demand
        qw, qx, qy, qz = out.attitude_sp
        f = out.u[:3]
        fx = f[0] + out.thrust_n * (2.0 * (qx * qz + qw * qy))
        fy = f[1] + out.thrust_n * (2.0 * (qy * qz - qw * qx))
        fz = f[2] + out.thrust_n * (1.0 - 2.0 * (qx * qx + qy * qy))
        sat_ticks += ~(np.sqrt(fx * fx + fy * fy + fz * fz) <= 1e-6 * (np.sqrt(f[0] * f[0] + f[1] * f[1]
                                                                              + f[2] * f[2]) + 1.0))
        cmd_now = np.concatenate((tn[None, :], v / nominal_max_torque))
        if cmd_prev is not None:
            chatter_sq += np.square(cmd_now - cmd_prev).sum(axis=0)
        cmd_prev = cmd_now
        for _ in range(n_sub):
            force, torque, wind = dist.update(dyn.t_s)
            dyn.step(pdt, cmd, force, torque, wind)
        if progress is not None and ((k + 1) % every == 0 or k + 1 == n_ticks):
            progress(k + 1, n_ticks)
    return BatchResult(controller=law if isinstance(law, str) else ",".join(dict.fromkeys(law)), output=output, dt_s=sf.dt_s, t_s=t_arr, reference_ned_m=refs,
                       error_norm_m=err, position_ned_m=pos_rec, d_hat=dh_rec,
                       saturation_share=sat_ticks / n_ticks,
                       command_chatter=np.sqrt(chatter_sq / max(n_ticks - 1, 1)))
