"""The compiled controller tick (numba) against the same source run as plain Python, on a recorded closed-loop
state stream with the awkward cases written in (non-finite samples, a repeated time stamp, saturation, yaw
wrap-around, a reset)."""
import dataclasses
import functools
import math
import sys

import numpy as np
import pytest

from offboard.build import build_controller, build_trajectory
from offboard.control import law
from offboard.control.observer import DisturbanceObserver
from offboard.jit import COMPILED

from compiled_helpers import uncompiled
from mock_autopilot.settings import load_scenario

SCENARIO = "configs/scenarios/paper_spiral.yaml"
KERNEL_MODULES = ("offboard.frames", "offboard.control.model", "offboard.control.allocation",
                  "offboard.control.observer", "offboard.control.reference_filter", "offboard.control.law")
N_TICKS = 400
DT_S = 0.004


@functools.lru_cache(maxsize=1)
def recorded_stream() -> tuple:
    """(t, state, reference) of a closed-loop flight (SMC+DO, torque, disturbed paper spiral on the mock plant at
    250 Hz), then the special cases written over some samples."""
    from mock_autopilot.disturbance import Disturbances
    from mock_autopilot.plant import Plant
    from mock_autopilot.sim import send_setpoint, to_vehicle_state
    sc = load_scenario(SCENARIO)
    traj = build_trajectory(sc.file.trajectory, sc.path)
    ref0 = traj.sample(0.0)
    plant = Plant(sc.vehicle, Disturbances.from_settings(sc.file.disturbance, 1, 0.001),
                  position_ned_m=ref0.position_ned_m, yaw_rad=ref0.yaw_rad)
    plant.dynamics.reset(ref0.position_ned_m, ref0.yaw_rad, motor_thrust_n=[sc.vehicle.mass_kg * 9.80665 / 4] * 4)
    ctrl = build_controller(sc.vehicle, sc.controller, "smc_do", "torque")
    max_torque = np.asarray(sc.vehicle.max_torque_frd_n_m)
    rows = []
    for k in range(N_TICKS):
        t = k * DT_S
        state, ref = to_vehicle_state(plant.state), traj.sample(t)
        send_setpoint(plant, ctrl.update(t, state, ref), max_torque)
        for _ in range(4):
            plant.step()
        if k == 50:                                        # non-finite sample: rejected by the observer
            state = dataclasses.replace(state, position_ned_m=np.full(3, np.nan))
        if k in (80, 81):                                  # repeated time stamp
            t = 79 * DT_S
        if 120 <= k < 140:                                 # far off: thrust, tilt and rotor limits
            state = dataclasses.replace(state, position_ned_m=state.position_ned_m + np.array([9.0, -7.0, 6.0]),
                                        rates_frd_rad_s=state.rates_frd_rad_s * 8.0)
        if k == 160:
            state = dataclasses.replace(state, rates_frd_rad_s=np.array([np.inf, 0.0, 0.0]))
        if 200 <= k < 220:                                 # yaw error past pi
            ref = dataclasses.replace(ref, yaw_rad=ref.yaw_rad + 3.0)
        rows.append((t, state, ref))
    return tuple(rows)


def controller(law_name: str, output: str, variant: str):
    sc = load_scenario(SCENARIO)
    ctrl = build_controller(sc.vehicle, sc.controller, law_name, output)
    if variant in ("acceleration", "channels"):
        o = ctrl.observer
        form, channels = ("acceleration", o.channels) if variant == "acceleration" else ("auxiliary", (0, 2, 5))
        obs = DisturbanceObserver(ctrl.model, o.gain_per_s, o.d_max, form, channels)
        ctrl = law.SlidingModeController(ctrl.model, ctrl.gains, ctrl.allocator, obs, ctrl.switching_mode, output,
                                         sc.controller.allocation.attitude_filter_rad_s)
    if variant == "delay":
        ctrl.observer.input_delay_s = 0.0123
    return ctrl


def run(ctrl, rows) -> tuple[np.ndarray, int]:
    out = []
    for k, (t, s, r) in enumerate(rows):
        if k == 300:
            ctrl.reset()
        o = ctrl.update(t, s, r)
        out.append(np.concatenate([o.u, o.u_applied, o.d_hat, o.s, o.error, o.q_d, o.attitude_sp, o.torque_frd_n_m,
                                   [o.thrust_n, o.thrust_normalized, float(o.saturated)]]))
    rejected = -1 if ctrl.observer is None else ctrl.observer.rejected_samples
    return np.array(out), rejected


CASES = [("smc", "torque", "plain"), ("smc", "attitude", "plain"), ("smc_do", "torque", "plain"),
         ("smc_do", "attitude", "plain"), ("smc_do", "torque", "acceleration"), ("smc_do", "torque", "delay"),
         ("smc_do", "attitude", "channels")]


@pytest.mark.skipif(not COMPILED, reason="numba not installed or NUMBA_DISABLE_JIT set: nothing compiled to compare")
@pytest.mark.parametrize("law_name,output,variant", CASES)
def test_compiled_tick_equals_the_python_source(monkeypatch, law_name, output, variant):
    rows = recorded_stream()
    compiled, rejected_c = run(controller(law_name, output, variant), rows)
    assert law.tick.signatures, "the tick ran uncompiled"
    uncompiled(monkeypatch, KERNEL_MODULES)
    assert not hasattr(law.tick, "signatures")
    python, rejected_p = run(controller(law_name, output, variant), rows)
    assert rejected_c == rejected_p
    if law_name == "smc_do":
        assert rejected_c >= 3                      # NaN position, repeated stamp, inf rate
    assert np.array_equal(np.isnan(compiled), np.isnan(python))
    assert np.all(np.isfinite(compiled[:, 12:18]))  # d^ never NaN
    # numba's libm calls (atan2, asin, exp, ...) may differ from CPython's in the last bit
    np.testing.assert_allclose(compiled, python, rtol=1e-9, atol=1e-9)
    assert compiled[:, -1].any()                    # the stream reaches the limits


@pytest.mark.skipif(not COMPILED, reason="numba not installed or NUMBA_DISABLE_JIT set")
def test_kernel_helpers_are_compiled():
    import numba
    for name in KERNEL_MODULES:
        compiled = [a for a, v in vars(sys.modules[name]).items() if isinstance(v, numba.core.dispatcher.Dispatcher)]
        assert compiled, name
    assert math.isclose(law.wrap_pi(3.5), 3.5 - 2.0 * math.pi)
