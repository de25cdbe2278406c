"""The real SITLs' MAVLink port layouts, written once for the simulator (which serves them) and the
ground station and demo (which connect to them).

- ``px4``: PX4 SITL's API/offboard link. ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` starts
  ``mavlink start -x -u $((14580+i)) ... -m onboard -o $((14540+i))`` for instance i, with the remote
  port capped at 14549 for every instance above 9. PX4 binds 14580+i and sends to 127.0.0.1:14540+i
  before it has heard anyone (``Mavlink::init_udp``); a client listens there (``udpin:127.0.0.1:14540``,
  MAVSDK's ``udpin://0.0.0.0:14540``).
- ``ardupilot``: ArduPilot SITL's SERIAL0, a TCP server on 5760 + 10 i
  (``libraries/AP_HAL_SITL/SITL_cmdline.cpp``: ``_base_port += instance * 10``; SERIAL0 is ``tcp:0``);
  a client connects (``tcp:127.0.0.1:5760``, MAVProxy's ``--master tcp:127.0.0.1:5760``).
- ``base``: this project's own layout, vehicle i listens on UDP BASE_PORT + i and answers whoever
  sends to it (a ``udpout:127.0.0.1:BASE_PORT+i`` client).
"""

from __future__ import annotations

LAYOUTS = ("px4", "ardupilot", "base")
DEFAULT_BASE_PORT = 14540  # the ``base`` layout's first port

PX4_LOCAL_BASE = 14580  # PX4 binds 14580 + i
PX4_REMOTE_BASE = 14540  # and sends to 14540 + i ...
PX4_REMOTE_LAST = 14549  # ... capped here for every instance i > 9 (px4-rc.mavlink)
ARDUPILOT_BASE = 5760  # SITL_cmdline.cpp BASE_PORT
ARDUPILOT_STEP = 10  # ports per instance


def default_layout(autopilot: str) -> str:
    """The layout a real SITL of this autopilot has (``px4`` or ``ardupilot``)."""
    if autopilot not in ("px4", "ardupilot"):
        raise ValueError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
    return autopilot


def px4_local_port(i: int) -> int:
    """The UDP port PX4 SITL instance i binds (its API/offboard link)."""
    return PX4_LOCAL_BASE + i


def px4_remote_port(i: int) -> int:
    """The UDP port PX4 SITL instance i sends to on 127.0.0.1 until a partner talks to it."""
    return min(PX4_REMOTE_BASE + i, PX4_REMOTE_LAST)


def ardupilot_port(i: int) -> int:
    """The TCP port of ArduPilot SITL instance i's SERIAL0."""
    return ARDUPILOT_BASE + ARDUPILOT_STEP * i


def client_urls(layout: str, n: int, base_port: int = DEFAULT_BASE_PORT) -> list[str]:
    """The pymavlink URLs a ground station opens to reach ``n`` vehicles of a layout, one per link.

    ``px4``: vehicles 9 and up all send to 14549, so one ``udpin`` link there carries them all (the
    vehicles are told apart by system id), and the list is shorter than ``n`` when ``n`` > 10."""
    if n < 1:
        raise ValueError(f"need at least one vehicle, got {n}")
    if layout == "px4":
        return list(dict.fromkeys(f"udpin:127.0.0.1:{px4_remote_port(i)}" for i in range(n)))
    if layout == "ardupilot":
        return [f"tcp:127.0.0.1:{ardupilot_port(i)}" for i in range(n)]
    if layout == "base":
        return [f"udpout:127.0.0.1:{base_port + i}" for i in range(n)]
    raise ValueError(f"port layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
