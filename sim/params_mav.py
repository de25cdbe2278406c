"""The MAVLink parameter table of a simulated autopilot (ArduCopter or PX4 names).

Only parameters the simulator actually honours are listed (plus the system-id pairs that ground
stations read). Values are range-checked on PARAM_SET: a value out of range, not finite or not an
integer for an integer parameter is refused (the autopilot answers with the unchanged value and a
STATUSTEXT saying why).

Wire encoding of PARAM_VALUE.param_value: ArduPilot casts integers to float (C cast,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST); PX4 copies the bytes of an int32 into the float
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

# MAV_PARAM_TYPE
UINT8, INT8, UINT16, INT16, UINT32, INT32, REAL32 = 1, 2, 3, 4, 5, 6, 9
_INT_TYPES = {UINT8, INT8, UINT16, INT16, UINT32, INT32}


class ParamError(ValueError):
    """A parameter that does not exist, or a value it cannot take."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    mav_type: int
    minimum: float
    maximum: float
    units: str = ""
    doc: str = ""

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than 16 characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")


class ParamTable:
    """Ordered parameters with values; index order is the order of ``specs``.

    ``linked`` groups names that are one setting under two names (ArduPilot renamed SYSID_THISMAV to
    MAV_SYSID and SYSID_MYGCS to MAV_GCS_SYSID; both are listed so ground stations find either).
    """

    def __init__(self, specs: Sequence[ParamSpec], bytewise: bool,
                 linked: Sequence[tuple[str, ...]] = ()) -> None:
        self._specs = {s.name: s for s in specs}
        if len(self._specs) != len(specs):
            raise ValueError("duplicate parameter names")
        self.names: tuple[str, ...] = tuple(s.name for s in specs)
        self._index = {n: k for k, n in enumerate(self.names)}
        self._values: dict[str, float] = {s.name: s.default for s in specs}
        self.bytewise = bytewise
        self._links: dict[str, tuple[str, ...]] = {}
        for group in linked:
            for n in group:
                if n not in self._specs:
                    raise ValueError(f"linked parameter {n} is not in the table")
                self._links[n] = tuple(group)

    @property
    def count(self) -> int:
        return len(self.names)

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name}") from None

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self.names):
            raise ParamError(f"parameter index {index} out of range 0..{len(self.names) - 1}")
        return self.names[index]

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name}") from None

    def get(self, name: str) -> float:
        return self._values[name]

    def set(self, name: str, value: float) -> list[str]:
        """Set a value (checked); returns every name whose value changed (linked names included)."""
        spec = self.spec(name)
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"{name}: value must be finite, got {value}")
        if spec.mav_type in _INT_TYPES:
            if abs(v - round(v)) > 1e-6:
                raise ParamError(f"{name}: integer parameter, got {value}")
            v = float(round(v))
        if not spec.minimum <= v <= spec.maximum:
            raise ParamError(f"{name}: {value:g} outside range {spec.minimum:g}..{spec.maximum:g}")
        changed = []
        for n in self._links.get(name, (name,)):
            if self._values[n] != v:
                changed.append(n)
            self._values[n] = v
        return changed

    def encode(self, name: str) -> float:
        """The float that goes into PARAM_VALUE.param_value."""
        spec = self._specs[name]
        v = self._values[name]
        if self.bytewise and spec.mav_type in _INT_TYPES:
            fmt = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}[spec.mav_type]
            raw = struct.pack(fmt, int(v)).ljust(4, b"\0")
            return struct.unpack("<f", raw)[0]
        return v

    def decode(self, name: str, wire: float, wire_type: int | None = None) -> float:
        """The value a PARAM_SET means (inverse of :meth:`encode`)."""
        spec = self.spec(name)
        t = spec.mav_type if wire_type is None or wire_type == 0 else wire_type
        if self.bytewise and t in _INT_TYPES:
            raw = struct.pack("<f", wire)
            fmt = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}[t]
            size = struct.calcsize(fmt)
            return float(struct.unpack(fmt, raw[:size])[0])
        return float(wire)


def ardupilot_params(sysid: int) -> ParamTable:
    """ArduCopter-named parameters (units as ArduCopter: cm, cm/s, centidegrees where it uses them)."""
    s = [
        ParamSpec("SYSID_THISMAV", sysid, INT16, 1, 255, "", "this vehicle's MAVLink system id (applies at once)"),
        ParamSpec("MAV_SYSID", sysid, INT16, 1, 255, "", "new name of SYSID_THISMAV"),
        ParamSpec("SYSID_MYGCS", 255, INT16, 1, 255, "", "system id whose MANUAL_CONTROL is accepted"),
        ParamSpec("MAV_GCS_SYSID", 255, INT16, 1, 255, "", "new name of SYSID_MYGCS"),
        ParamSpec("FRAME_CLASS", 1, INT8, 1, 1, "", "1 = quad (the only frame simulated)"),
        ParamSpec("GUID_TIMEOUT", 3.0, REAL32, 0.1, 60.0, "s", "GUIDED velocity/accel target timeout"),
        ParamSpec("WP_YAW_BEHAVIOR", 2, INT8, 0, 3, "", "0 never change yaw, else face direction of travel"),
        ParamSpec("DISARM_DELAY", 10, INT8, 0, 127, "s", "auto-disarm when landed this long (0: off)"),
        ParamSpec("ARMING_CHECK", 1, INT32, 0, 0x7FFFFFFF, "", "0 skips pre-arm checks"),
        ParamSpec("ANGLE_MAX", 3000, INT16, 1000, 8000, "cdeg", "max lean angle"),
        ParamSpec("PILOT_SPEED_UP", 250, INT16, 50, 500, "cm/s", "max pilot climb rate"),
        ParamSpec("PILOT_SPEED_DN", 0, INT16, 0, 500, "cm/s", "max pilot descent rate (0: PILOT_SPEED_UP)"),
        ParamSpec("PILOT_Y_RATE", 202.5, REAL32, 1.0, 360.0, "deg/s", "pilot yaw rate at full stick"),
        ParamSpec("LOIT_SPEED", 1250, REAL32, 20, 3500, "cm/s", "LOITER max horizontal speed"),
        ParamSpec("WPNAV_SPEED", 1000, REAL32, 20, 2000, "cm/s", "horizontal speed in RTL"),
        ParamSpec("WPNAV_SPEED_UP", 250, REAL32, 10, 1000, "cm/s", "climb rate in takeoff and RTL"),
        ParamSpec("WPNAV_SPEED_DN", 150, REAL32, 10, 500, "cm/s", "descent rate in RTL above LAND_ALT_LOW"),
        ParamSpec("RTL_ALT", 1500, INT32, 200, 300000, "cm", "RTL climbs at least to this height"),
        ParamSpec("RTL_LOIT_TIME", 5000, INT32, 0, 60000, "ms", "RTL hover above home before landing"),
        ParamSpec("RTL_SPEED", 0, INT16, 0, 2000, "cm/s", "RTL horizontal speed (0: WPNAV_SPEED)"),
        ParamSpec("LAND_SPEED", 50, INT16, 30, 200, "cm/s", "final descent rate"),
        ParamSpec("LAND_SPEED_HIGH", 0, INT16, 0, 500, "cm/s", "descent rate above LAND_ALT_LOW (0: WPNAV_SPEED_DN)"),
        ParamSpec("LAND_ALT_LOW", 1000, INT16, 100, 10000, "cm", "height where the final descent starts"),
        ParamSpec("RC_OVERRIDE_TIME", 3.0, REAL32, 0.1, 120.0, "s", "MANUAL_CONTROL counts as stale after this"),
    ]
    return ParamTable(s, bytewise=False, linked=[("SYSID_THISMAV", "MAV_SYSID"), ("SYSID_MYGCS", "MAV_GCS_SYSID")])


def px4_params(sysid: int) -> ParamTable:
    """PX4-named parameters (SI units as PX4)."""
    s = [
        ParamSpec("MAV_SYS_ID", sysid, INT32, 1, 250, "", "this vehicle's MAVLink system id (applies at once)"),
        ParamSpec("COM_OF_LOSS_T", 1.0, REAL32, 0.0, 60.0, "s", "offboard setpoint loss timeout"),
        # PX4's default 0 (Position, which without manual control becomes NAV_RCL_ACT: Return), so a ground
        # station that does not set 5 (Hold) sees what a real PX4 does (gcs.setpoint_timeout sets it)
        ParamSpec("COM_OBL_RC_ACT", 0, INT32, 0, 5, "", "offboard loss: 0 Position, 1 Altitude, 2 Stabilized "
                  "(without manual control: NAV_RCL_ACT), 3 Return, 4 Land, 5 Hold"),
        ParamSpec("COM_DISARM_PRFLT", 10.0, REAL32, -1.0, 20.0, "s", "disarm if no takeoff (<= 0: off)"),
        ParamSpec("COM_DISARM_LAND", 2.0, REAL32, -1.0, 20.0, "s", "disarm after landing (<= 0: off)"),
        ParamSpec("COM_RC_LOSS_T", 0.5, REAL32, 0.0, 35.0, "s", "manual control loss timeout"),
        ParamSpec("NAV_RCL_ACT", 2, INT32, 1, 3, "", "manual control loss action: 1 Hold, 2 Return, 3 Land"),
        ParamSpec("MIS_TAKEOFF_ALT", 2.5, REAL32, 0.0, 80.0, "m", "minimum takeoff height above home"),
        ParamSpec("MPC_TKO_SPEED", 1.5, REAL32, 1.0, 5.0, "m/s", "takeoff climb rate"),
        ParamSpec("MPC_LAND_SPEED", 0.7, REAL32, 0.6, 3.0, "m/s", "final landing descent rate"),
        ParamSpec("MPC_LAND_ALT1", 10.0, REAL32, 0.0, 122.0, "m", "below this height descend at MPC_LAND_SPEED"),
        ParamSpec("MPC_Z_V_AUTO_DN", 1.5, REAL32, 0.5, 4.0, "m/s", "auto descent rate above MPC_LAND_ALT1"),
        ParamSpec("MPC_Z_V_AUTO_UP", 3.0, REAL32, 0.5, 8.0, "m/s", "auto climb rate"),
        ParamSpec("MPC_XY_CRUISE", 5.0, REAL32, 3.0, 20.0, "m/s", "horizontal speed in Return"),
        ParamSpec("MPC_VEL_MANUAL", 10.0, REAL32, 3.0, 20.0, "m/s", "Position-mode max speed at full stick"),
        ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, REAL32, 0.5, 8.0, "m/s", "max manual climb rate"),
        ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, REAL32, 0.5, 4.0, "m/s", "max manual descent rate"),
        ParamSpec("MPC_MAN_TILT_MAX", 35.0, REAL32, 0.0, 90.0, "deg", "max tilt in manual modes"),
        ParamSpec("MPC_MAN_Y_MAX", 150.0, REAL32, 0.0, 400.0, "deg/s", "max manual yaw rate"),
        ParamSpec("RTL_RETURN_ALT", 60.0, REAL32, 0.0, 150.0, "m", "Return climbs at least to this height"),
        ParamSpec("RTL_LAND_DELAY", 0.0, REAL32, 0.0, 300.0, "s", "Return hover above home before landing"),
    ]
    return ParamTable(s, bytewise=True)
