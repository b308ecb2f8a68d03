"""An unmodified MAVSDK 4.x (native binding) client flight against a PX4 SITL, here the mock.

    python tests/integration/mavsdk_client_script.py [udpin://0.0.0.0:14540]

Finds the autopilot, reads position / attitude / armed / flight mode / in-air, arms, starts offboard with
attitude setpoints, climbs to 2 m, stops offboard (which puts PX4 in Hold) and checks it holds in the air.
Prints one JSON line with what it saw; exit 0 on success, 1 on failure.
"""
from __future__ import annotations

import asyncio
import json
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

CLIMB_TO_M = 2.0
HOVER_THRUST = 0.6
CLIMB_THRUST = 0.7


async def fly(url: str) -> dict:
    seen: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(url)
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        if system is None:
            raise RuntimeError("no autopilot found")
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await asyncio.sleep(1.0)                                   # let telemetry arrive
        pos = await telemetry.position()
        att = await telemetry.attitude_euler()
        seen["start"] = dict(rel_alt_m=pos.relative_altitude_m, lat=pos.latitude_deg, lon=pos.longitude_deg,
                             roll_deg=att.roll_deg, yaw_deg=att.yaw_deg, armed=await telemetry.armed(),
                             mode=(await telemetry.flight_mode()).name, in_air=await telemetry.in_air())

        await action.arm()
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, CLIMB_THRUST))
        await offboard.start()
        t0 = time.monotonic()
        while True:
            pos = await telemetry.position()
            if pos.relative_altitude_m >= CLIMB_TO_M:
                break
            if time.monotonic() - t0 > 15.0:
                raise RuntimeError(f"did not climb to {CLIMB_TO_M} m (at {pos.relative_altitude_m:.2f} m)")
            await asyncio.sleep(0.05)
        seen["climbed"] = dict(rel_alt_m=pos.relative_altitude_m, mode=(await telemetry.flight_mode()).name,
                               armed=await telemetry.armed(), in_air=await telemetry.in_air())
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, HOVER_THRUST))
        await offboard.stop()                                      # PX4: switches to Hold
        t0 = time.monotonic()
        while (await telemetry.flight_mode()) != FlightMode.HOLD and time.monotonic() - t0 < 5.0:
            await asyncio.sleep(0.1)
        await asyncio.sleep(2.0)
        pos = await telemetry.position()
        seen["after_stop"] = dict(rel_alt_m=pos.relative_altitude_m, mode=(await telemetry.flight_mode()).name,
                                  armed=await telemetry.armed(), in_air=await telemetry.in_air())
    return seen


def main() -> int:
    url = sys.argv[1] if len(sys.argv) > 1 else "udpin://0.0.0.0:14540"
    try:
        seen = asyncio.run(fly(url))
    except Exception as exc:                                       # report, do not trace back
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1
    ok = (seen["start"]["armed"] is False and seen["start"]["in_air"] is False
          and seen["climbed"]["mode"] == "OFFBOARD" and seen["after_stop"]["mode"] == "HOLD"
          and seen["after_stop"]["in_air"] and seen["after_stop"]["armed"]
          and seen["after_stop"]["rel_alt_m"] > 1.0)
    print(json.dumps(seen), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
