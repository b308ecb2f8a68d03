"""The paper spiral flown with the real `offboard fly` CLI on real PX4 SITL (SIH quadrotor, EKF2), a fresh boot
per flight: SMC and SMC+DO, calm and in a 3 m/s north wind. Each flight must end with exit 0, the vehicle landed,
disarmed and upright (the autopilot's own ATTITUDE after disarm), and tracking within a sane bound.

Run: PX4_SITL_BUILD=path/to/build/px4_sitl_default python -m pytest -q tests/sitl -m px4_sitl (docs/sitl.md)."""
from __future__ import annotations

import pytest

from sitl_harness import ROOT, Px4Sitl, fly, mission_variant, observe, px4_build, px4_speed

pytestmark = pytest.mark.px4_sitl

UPRIGHT_DEG = 10.0
RMSE_BOUND_M = 1.0          # PX4 SIH: 0.05-0.4 m calm, SMC in a 3 m/s wind up to 0.85 m; catches a broken loop


CASES = [("spiral", law, wind) for law in ("smc", "smc_do") for wind in (0.0, 3.0)] + \
        [("px4_sih", "smc_do", 0.0)]     # the SIH mission once (CI time; tests of its numbers are elsewhere)


@pytest.mark.parametrize("mission_name,law,wind_n_m_s", CASES,
                         ids=[f"{m}-{law}-{'wind3n' if w else 'calm'}" for m, law, w in CASES])
def test_spiral_lands_upright(tmp_path, mission_name, law, wind_n_m_s):
    build = px4_build()
    src = ROOT / "configs" / "missions" / f"{mission_name}.yaml"
    mission = mission_variant(src, tmp_path, law=law)
    with Px4Sitl(build, tmp_path / "px4", speed_factor=px4_speed(), wind_ned_m_s=(wind_n_m_s, 0.0, 0.0)) as px4:
        f = fly(mission, px4.connect, tmp_path, timeout_s=200.0)
        after = observe(f"udpin:0.0.0.0:{14540 + px4.instance}", 1.5)
    assert f.code == 0, f.describe()
    assert "landed and disarmed" in f.output, f.describe()
    assert after.armed is False, f"still armed after the flight\n{f.describe()}"
    assert after.landed_state == 1, f"PX4 landed_state {after.landed_state} (1 = on ground)\n{f.describe()}"
    assert after.tilt_deg is not None and after.tilt_deg <= UPRIGHT_DEG, \
        f"tilt after disarm {after.tilt_deg} deg\n{f.describe()}"
    assert f.summary is not None
    rmse = f.summary["rmse_position_after_5s_m"]
    assert rmse < RMSE_BOUND_M, f"RMSE after 5 s {rmse:.3f} m\n{f.describe()}"
    landing = f.summary.get("landing", {})
    assert landing.get("upright") is True, landing
