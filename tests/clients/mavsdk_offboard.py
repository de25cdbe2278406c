"""A MAVSDK-Python script as written for a real SITL (the classic ``mavsdk`` gRPC API, ``mavsdk<4``):
arm, take off, set a velocity, ``offboard.start()`` at once, fly, ``offboard.stop()``, land.

Usage: python mavsdk_offboard.py URL FLY_S [streams]  (e.g. ``udpin://127.0.0.1:14540`` for PX4 SITL,
``tcpout://127.0.0.1:5760 5 streams`` for ArduPilot SITL). ``streams``: ask for the telemetry first
(``telemetry.set_rate_*``, SET_MESSAGE_INTERVAL): ArduCopter's SERIAL0 streams nothing until asked (its
SRx_ defaults are 0, ``GCS_MAVLINK_Parameters.cpp``), and MAVSDK does not ask by itself. Prints one
JSON line of what it saw, for the test.
"""

import asyncio
import json
import sys
import time

from mavsdk import System
from mavsdk.action import ActionError
from mavsdk.offboard import VelocityNedYaw
from mavsdk.telemetry import FixType


async def wait_for(gen, ok, what: str, timeout_s: float = 30.0):
    async def first():
        async for item in gen:
            if ok(item):
                return item

    try:
        return await asyncio.wait_for(first(), timeout_s)
    except TimeoutError:
        raise SystemExit(f"timed out waiting for {what}") from None


async def main(url: str, fly_s: float, streams: bool) -> dict:
    drone = System()
    await drone.connect(system_address=url)
    await wait_for(drone.core.connection_state(), lambda s: s.is_connected, "a connection")
    if streams:
        t = drone.telemetry
        for set_rate in (t.set_rate_gps_info, t.set_rate_battery, t.set_rate_position, t.set_rate_home,
                         t.set_rate_position_velocity_ned, t.set_rate_in_air):
            await set_rate(5.0)
        # without SYS_STATUS (no MAVSDK rate call asks for it) health() stays false: wait for a 3D fix
        await wait_for(t.gps_info(), lambda g: g.fix_type == FixType.FIX_3D, "a 3D fix")
        await wait_for(t.home(), lambda h: True, "home")
    else:
        await wait_for(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok,
                       "global position and home")
    for _ in range(60):  # ArduCopter refuses until its pre-arm checks pass (EKF, GPS): retry, as users do
        try:
            await drone.action.arm()
            break
        except ActionError:
            await asyncio.sleep(0.5)
    else:
        raise SystemExit("arming refused for 30 s")
    await drone.action.takeoff()
    await wait_for(drone.telemetry.position(), lambda p: p.relative_altitude_m > 1.5, "the climb")
    start = await wait_for(drone.telemetry.position_velocity_ned(), lambda p: True, "a position")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()  # at once: no priming stream
    t0 = time.monotonic()
    modes = set()
    while time.monotonic() - t0 < fly_s:
        modes.add(str(await wait_for(drone.telemetry.flight_mode(), lambda m: True, "the flight mode")))
        await asyncio.sleep(0.2)
    end = await wait_for(drone.telemetry.position_velocity_ned(), lambda p: True, "a position")
    await drone.offboard.stop()
    await drone.action.land()
    await wait_for(drone.telemetry.in_air(), lambda a: not a, "the landing", 60.0)
    await wait_for(drone.telemetry.armed(), lambda a: not a, "the disarm", 30.0)
    return {"north_m": end.position.north_m - start.position.north_m,
            "east_m": end.position.east_m - start.position.east_m,
            "modes": sorted(modes), "landed": True}


if __name__ == "__main__":
    result = asyncio.run(main(sys.argv[1], float(sys.argv[2]), sys.argv[3:] == ["streams"]))
    print(json.dumps(result), flush=True)
    sys.exit(0)
