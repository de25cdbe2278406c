"""Per-vehicle autopilot emulation behind one interface: :class:`Autopilot`.

``AUTOPILOTS`` maps the ``--autopilot`` names to the classes and their parameter tables. The modules:
``base`` (the composed :class:`Autopilot`), ``services``, ``telemetry``, ``behaviour``,
``land_detector``, ``battery``, ``common`` (state snapshot and enums), and the flavours ``ardupilot``
and ``px4``.
"""

from __future__ import annotations

from collections.abc import Callable

from sim.autopilot.ardupilot import ArduCopter
from sim.autopilot.base import Autopilot
from sim.autopilot.common import Behaviour, Phase, SetpointKind, VehicleState
from sim.autopilot.land_detector import LandedState
from sim.autopilot.px4 import PX4
from sim.autopilot.telemetry import TelemetryNoise
from sim.params_mav import ParamTable, ardupilot_params, px4_params

AUTOPILOTS: dict[str, tuple[type[Autopilot], Callable[[int], ParamTable]]] = {
    "ardupilot": (ArduCopter, ardupilot_params),
    "px4": (PX4, px4_params),
}

__all__ = ["AUTOPILOTS", "ArduCopter", "Autopilot", "Behaviour", "LandedState", "PX4", "Phase", "SetpointKind",
           "TelemetryNoise", "VehicleState"]
