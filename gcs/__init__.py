"""The ground station: the only place where MAVLink meets the control law (``formation gcs``).

- ``links``      pymavlink-style URLs -> non-blocking asyncio transports, one MAVLink 2 codec per link
- ``vehicle``    per-vehicle state in the mission ENU frame, the vehicle's own clock
- ``commands``   COMMAND_LONG with ACK matching, timeout, bounded retries, ``CommandError``
- ``adapters``   one strategy per autopilot (ArduPilot, PX4): modes, arming, take-off, land, setpoints
- ``station``    links, routing by system id, discovery, GCS heartbeat
- ``forward``    relay to a user interface (QGroundControl), replies routed by target system
- ``human``      MANUAL_CONTROL -> human velocity u(t) (allow-list, deadband, frames, staleness)
- ``supervisor`` bound ratio, pair distance, geofence, stale telemetry, mode -> warn / hold / land
- ``loop``       control ticks paced by the vehicles' clock
- ``mission``    the state machine, the control tick and the safe-state procedure
- ``status``     the live status line (the run directory of ``--run-dir`` is :mod:`rundir`)
- ``cli``        ``formation gcs`` arguments and exit codes

May import: ``control`` (the law), ``scenario``, ``mavio``, ``rundir``, the standard library, numpy,
numba, pymavlink. Never imports ``sim`` (vehicles are reached only through MAVLink bytes) or ``formation``.
"""
