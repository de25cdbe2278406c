"""The land detector: when an armed vehicle counts as in the air, and when it has landed again.

Contract: :class:`LandDetector` is fed the true :class:`~sim.autopilot.common.VehicleState` every
tick with the autopilot's own ``armed`` / ``in_air`` flags and returns the transitions it saw
(:class:`LandEvent`); the autopilot owns ``in_air`` and acts on them (events, hooks). The floor
contact flag alone is not enough: within ``GROUND_BAND_M`` of the floor and slow counts as on the
ground (the physics' contact flag can flicker while motors press on the floor), and "landed" needs
``detect_s`` of continuous ground contact.

:class:`LandedState` is what EXTENDED_SYS_STATE reports (the MAV_LANDED_STATE values on the wire).
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum

from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.common import Phase, VehicleState

GROUND_BAND_M = 0.05  # the land detector's height band above the floor
GROUND_SPEED_M_S = 0.3  # slower than this near the floor counts as on the ground
HARD_IMPACT_M_S = 2.0  # touchdown faster than this is logged as a ground impact


class LandedState(IntEnum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE), as sent on the wire."""

    UNDEFINED = m2.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = m2.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = m2.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = m2.MAV_LANDED_STATE_TAKEOFF
    LANDING = m2.MAV_LANDED_STATE_LANDING


def landed_state(in_air: bool, phase: Phase) -> LandedState:
    """The reported landed state of a vehicle in the air or not, in a flight phase."""
    if not in_air:
        return LandedState.ON_GROUND
    if phase is Phase.TAKEOFF:
        return LandedState.TAKEOFF
    if phase is Phase.LAND:
        return LandedState.LANDING
    return LandedState.IN_AIR


class LandEvent(Enum):
    """A transition the detector saw in one tick."""

    AIRBORNE = "airborne"  # armed and off the ground: the autopilot sets in_air
    TOUCHDOWN = "touchdown"  # ground contact began (in the air or not): check the impact speed
    LANDED = "landed"  # in the air and on the ground for detect_s: the autopilot clears in_air


_NONE: tuple[LandEvent, ...] = ()
_AIRBORNE = (LandEvent.AIRBORNE,)
_TOUCHDOWN = (LandEvent.TOUCHDOWN,)
_LANDED = (LandEvent.LANDED,)
_TOUCHDOWN_LANDED = (LandEvent.TOUCHDOWN, LandEvent.LANDED)


class LandDetector:
    """Ground-contact timer over the true state; ``detect_s`` is the flavour's LAND_DETECT_S."""

    __slots__ = ("detect_s", "floor_down_m", "ground_since")

    def __init__(self, detect_s: float, floor_down_m: float) -> None:
        self.detect_s = detect_s
        self.floor_down_m = floor_down_m  # the floor's NED down coordinate
        self.ground_since: float | None = 0.0  # start of the current ground contact (None: off the ground)

    def update(self, s: VehicleState, t: float, armed: bool, in_air: bool) -> tuple[LandEvent, ...]:
        """The transitions at time ``t`` (most ticks: none)."""
        vel = s.vel
        near_floor = self.floor_down_m - s.pos[2] < GROUND_BAND_M and math.hypot(*vel) < GROUND_SPEED_M_S
        if not (s.landed or near_floor):
            self.ground_since = None
            return _AIRBORNE if not in_air and armed else _NONE
        since = self.ground_since
        touchdown = since is None
        if since is None:
            since = self.ground_since = t
        if in_air and t - since >= self.detect_s:
            return _TOUCHDOWN_LANDED if touchdown else _LANDED
        return _TOUCHDOWN if touchdown else _NONE
