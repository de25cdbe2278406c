"""The autopilot's shared vocabulary: the state snapshot, the state enums and small math helpers.

Contract: nothing here holds state or talks to the link; every other module of :mod:`sim.autopilot`
may import from here (and nothing here imports from them).

The enums are string enums where their values are compared with strings (tests, events) so the
values stay exactly what the plain strings were; :class:`Phase` is internal and a plain ``Enum``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any

# what an event carries next to its kind (JSON-able; the server writes it with ``default=str``)
EventDetail = dict[str, Any] | None


class Behaviour(StrEnum):
    """What drives the vehicle model now (the flight state). Values equal the strings they replaced."""

    GROUND = "ground"  # motors off or idle on the floor
    HOLD = "hold"  # braking to / holding a position and heading (loiter / hold)
    CARROT = "carrot"  # following a moving target (take-off, land, RTL, go-to)
    SETPOINT = "setpoint"  # a guided / offboard setpoint
    MANUAL = "manual"  # a manual mode was just entered; its tick picks MANUAL_VEL / MANUAL_ATT
    MANUAL_VEL = "manual_vel"  # sticks command velocities (LOITER / POSHOLD / POSCTL)
    MANUAL_ATT = "manual_att"  # sticks command attitude (STABILIZE / ALT_HOLD / MANUAL / ALTCTL)


class Phase(Enum):
    """Sub-state of a carrot behaviour (take-off, land, return-to-launch, go-to)."""

    NONE = ""
    TAKEOFF = "takeoff"
    HOVER = "hover"  # take-off complete
    LAND = "land"
    RTL_CLIMB = "rtl_climb"
    RTL_RETURN = "rtl_return"
    RTL_LOITER = "rtl_loiter"
    GOTO = "goto"  # DO_REPOSITION


class SetpointKind(StrEnum):
    """Which part of a SET_POSITION_TARGET_* drives the vehicle (values as the strings they replaced)."""

    POS = "pos"
    POSVEL = "posvel"
    VEL = "vel"
    ACC = "acc"


POSITION_KINDS = frozenset({SetpointKind.POS, SetpointKind.POSVEL})  # flown by the position controller
RATE_KINDS = frozenset({SetpointKind.VEL, SetpointKind.ACC})  # these expire (GUID_TIMEOUT)


@dataclass
class VehicleState:
    """One vehicle's true state after a physics chunk (plain floats, world NED)."""

    t_s: float
    pos: list[float]
    vel: list[float]
    euler: list[float]  # roll, pitch, yaw rad
    rates: list[float]  # body FRD rad/s
    quat: list[float]  # w x y z
    landed: bool
    motor_mean_rad_s: float


@dataclass
class Setpoint:
    """A guided/offboard target, already converted to world NED at receipt."""

    kind: SetpointKind
    pos: list[float] | None
    vel: list[float] | None
    acc: list[float] | None
    yaw: float | None  # absolute heading rad, or None
    yaw_rate: float | None  # rad/s, or None
    t_rx: float


def int_param(v: float) -> int | None:
    """A command parameter as an int (None when it is NaN or infinite, which ``int()`` cannot take)."""
    return int(v) if math.isfinite(v) else None


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_to_ned(x: float, y: float, yaw: float) -> tuple[float, float]:
    """Rotate a horizontal (forward, right) vector by heading ``yaw`` into (north, east)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)
