"""Issue 13's acceptance on real PX4 v1.16 SITL (SIH, EKF2), flown as a user flies it: the shipped mission
configs/missions/px4_sih.yaml with `offboard fly`, SMC and SMC+DO, calm and in a 3 m/s north wind, speed factor 2,
a fresh boot per flight. RMSE after 5 s of the autopilot's position estimate against the reference:
calm SMC+DO <= 0.08 m, below SMC, <= 1/5 of PX4's own position controller; wind SMC+DO <= 0.12 m, below SMC,
<= 1/4 of PX4's own. PX4's own figures are the ones measured on this build (../shared/sitl/README.md: 0.44-0.73 m
calm over four boots, 0.51 m in the wind); the bound takes the best of them.

Run: PX4_SITL_BUILD=path/to/build/px4_sitl_default python -m pytest -q tests/sitl/test_px4_sih_acceptance.py"""
from __future__ import annotations

import pytest


pytestmark = pytest.mark.px4_sitl

PX4_OWN_M = {"calm": 0.44, "wind3n": 0.51}       # PX4's position controller fed the same spiral (best boot)
TARGET_M = {"calm": 0.08, "wind3n": 0.12}
PX4_SHARE = {"calm": 1 / 5, "wind3n": 1 / 4}
WIND_N = {"calm": 0.0, "wind3n": 3.0}


@pytest.fixture(scope="module")
def flights(px4_sih_flight):
    """RMSE after 5 s of each (law, case) flight (the session's shared PX4 SIH flights, speed factor 2)."""
    out = {}
    for case in ("calm", "wind3n"):
        for law in ("smc", "smc_do"):
            f = px4_sih_flight(law, WIND_N[case]).flight
            assert f.code == 0 and f.summary is not None, f.describe()
            out[law, case] = f.summary["rmse_position_after_5s_m"]
            print(f"PX4 SIH {case} {law}: RMSE after 5 s {out[law, case]:.4f} m")
    return out


@pytest.mark.parametrize("case", ["calm", "wind3n"])
def test_smc_do_meets_the_target_beats_smc_and_px4s_own(flights, case):
    do, smc = flights["smc_do", case], flights["smc", case]
    assert do <= TARGET_M[case], f"{case}: SMC+DO {do:.3f} m > {TARGET_M[case]} m"
    assert do < smc, f"{case}: SMC+DO {do:.3f} m not below SMC {smc:.3f} m"
    assert do <= PX4_SHARE[case] * PX4_OWN_M[case], f"{case}: SMC+DO {do:.3f} m vs PX4's own {PX4_OWN_M[case]} m"
