"""A pymavlink (mavutil) script as written for a real SITL: take off to 5 m, land, disarm.

Usage: python mavutil_takeoff_land.py px4|ardupilot [URL]  (default URLs: PX4 SITL's
``udpin:127.0.0.1:14540``, ArduPilot SITL's ``tcp:127.0.0.1:5760``). Prints one JSON line for the test.
"""

import json
import math
import sys
import time

from pymavlink import mavutil

TAKEOFF_M = 5.0


def wait(m, kind: str, ok, timeout_s: float = 30.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = m.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None and ok(msg):
            return msg
    raise SystemExit(f"timed out waiting for {kind}")


def command(m, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(m.target_system, m.target_component, cmd, 0, *p)
    return wait(m, "COMMAND_ACK", lambda a: a.command == cmd, 5.0).result


def main(autopilot: str, url: str) -> dict:
    m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    m.wait_heartbeat(timeout=30)
    if autopilot == "ardupilot":  # ArduCopter streams nothing until asked
        m.mav.request_data_stream_send(m.target_system, m.target_component, mavutil.mavlink.MAV_DATA_STREAM_ALL,
                                       10, 1)
        wait(m, "GPS_RAW_INT", lambda g: g.fix_type >= 3)
        m.set_mode("GUIDED")
        wait(m, "HEARTBEAT", lambda h: h.custom_mode == 4)
    home = wait(m, "GLOBAL_POSITION_INT", lambda g: True)
    for _ in range(60):  # pre-arm checks (EKF) may still be running
        if command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
            break
        time.sleep(0.5)
    else:
        raise SystemExit("arming refused")
    # ArduCopter: param7 is the altitude above home; PX4: AMSL (NaN would mean MIS_TAKEOFF_ALT)
    alt = TAKEOFF_M if autopilot == "ardupilot" else home.alt / 1000.0 + TAKEOFF_M
    takeoff = command(m, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
    top = wait(m, "GLOBAL_POSITION_INT", lambda g: g.relative_alt > (TAKEOFF_M - 0.3) * 1000.0, 60.0)
    land = command(m, mavutil.mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)
    wait(m, "HEARTBEAT", lambda h: h.get_srcComponent() == 1
         and not h.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 60.0)
    last = wait(m, "GLOBAL_POSITION_INT", lambda g: True)
    return {"takeoff_result": takeoff, "land_result": land, "top_m": top.relative_alt / 1000.0,
            "final_m": last.relative_alt / 1000.0, "disarmed": True}


if __name__ == "__main__":
    ap = sys.argv[1]
    default = {"px4": "udpin:127.0.0.1:14540", "ardupilot": "tcp:127.0.0.1:5760"}[ap]
    print(json.dumps(main(ap, sys.argv[2] if len(sys.argv) > 2 else default)), flush=True)
