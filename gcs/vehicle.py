"""Per-vehicle state in the mission frame (ENU metres around the scenario origin).

Positions come from GLOBAL_POSITION_INT projected onto the scenario origin (:mod:`mavio.geo`: local
tangent plane, equirectangular with the WGS-84 meridional radius M and prime-vertical radius N at the
origin latitude: x = N cos(lat0) dlon, y = M dlat, z = alt_amsl - origin_alt), or, with
``position_source: local``, from LOCAL_POSITION_NED plus the vehicle's configured ENU offset.
Yaw comes from ATTITUDE (NED, radians from north, clockwise), armed and mode from HEARTBEAT.

Every message updates the vehicle's own clock (``time_boot_ms``): the ground station paces its
control loop and its mission timeouts by that clock, never by packet arrival.

The hot state (position, velocity, attitude, sequence-number loss, refusal counts and the clock) is
a row of a :class:`gcs.telemetry.FleetTable`, which the ground station's receive kernel updates
directly from the datagrams; :class:`VehicleState` reads it through properties, and applies what
reaches it in Python with the same compiled update (:func:`gcs.telemetry.apply`).

Hostile or corrupted values never reach the control law: a message with a non-finite float or an
out-of-range field (:func:`invalid_reason`: latitude beyond +-90 deg, an altitude outside -1..100 km,
a speed above 100 m/s, a local position beyond 100 km, an attitude angle beyond +-2 pi, ...) is
refused as a whole, counted in ``rejected`` by message type, and does not count as telemetry (so a
vehicle sending only garbage goes stale and is treated as lost).
"""

from __future__ import annotations

import asyncio
import math
import operator
import time
from collections import deque
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs import telemetry
from gcs.types import PayloadSender
from mavio.geo import TangentPlane

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_LANDED_STATE_ON_GROUND = 1


MAX_PREDICT_S = 0.2  # a position is extrapolated with its velocity at most this far


LOSS_WINDOW_PACKETS = telemetry.LOSS_WINDOW_PACKETS  # sequence-number loss estimate over this many arrivals


# The hot telemetry is checked (gcs.telemetry.check) and applied as values in the message's field
# order (what gcs.codec decodes without building a message object): (time_boot_ms, lat, lon, alt,
# relative_alt, vx, vy, vz, hdg), (time_boot_ms, x, y, z, vx, vy, vz) and (time_boot_ms, roll, pitch,
# yaw, rollspeed, pitchspeed, yawspeed).
_REASONS = {
    telemetry.BAD_LATLON: "lat/lon out of range ({1:.0f}, {2:.0f})",
    telemetry.BAD_ALT: "altitude out of range ({3:.0f}, {4:.0f} mm)",
    telemetry.BAD_SPEED: "velocity out of range ({5:.0f}, {6:.0f}, {7:.0f} cm/s)",
    telemetry.NONFINITE_LOCAL: "non-finite position or velocity",
    telemetry.BAD_LOCAL: "position or velocity out of range",
    telemetry.NONFINITE_ATT: "non-finite attitude",
    telemetry.BAD_ANGLE: "attitude angle beyond +-2 pi",
}


def _hot_values(values: Any, msgid: int) -> np.ndarray:
    """The float64 values gcs.telemetry takes; a value that is no number becomes NaN (refused)."""
    try:
        return telemetry.values_array(values)
    except ValueError:
        return np.full(9 if msgid == telemetry.MSG_GLOBAL_POSITION_INT else 7, np.nan)


def _hot_reason(msgid: int, values: Any) -> str | None:
    v = _hot_values(values, msgid)
    code = telemetry.check(msgid, v)
    if code == telemetry.OK:
        return None
    if code in (telemetry.BAD_LATLON, telemetry.BAD_ALT, telemetry.BAD_SPEED) and not np.all(np.isfinite(v[:8])):
        return "non-finite position"
    return _REASONS[code].format(*v)


def _check_gps_raw(msg: Any) -> str | None:
    return f"fix_type {msg.fix_type} unknown" if msg.fix_type > 8 else None


def _check_ext_state(msg: Any) -> str | None:
    return f"landed_state {msg.landed_state} unknown" if msg.landed_state > 4 else None


_CHECKS = {"GPS_RAW_INT": _check_gps_raw, "EXTENDED_SYS_STATE": _check_ext_state}


def invalid_reason(msg: Any) -> str | None:
    """Why a telemetry message is unusable (None: fine). Only the types the ground station reads."""
    hot = _FIELD_TYPES.get(msg.get_type())
    if hot is not None:
        return _hot_reason(hot.msgid, hot.values(msg))
    check = _CHECKS.get(msg.get_type())
    return check(msg) if check is not None else None


class VehicleClock:
    """Estimates a vehicle's clock (time_boot_ms) at any wall time.

    The rate (simulator speed-up; 1 for real vehicles) is the least-squares slope of vehicle time
    against wall time over the samples of the last ``window_s`` wall seconds (at most
    ``max_samples``), refitted every ``FIT_PERIOD_S``; the offset takes the least-delayed sample in
    the window (the largest ``vehicle_s - rate * wall_s``) so that network jitter does not make the
    clock run ahead. Both are kept up to date in O(1) per sample (running sums for the slope, a
    sliding maximum for the offset): a ground station adds a sample for every stamped message of
    every vehicle, and a refit over the whole window each time cost 4 us a message. The state is a
    row of the vehicle's :class:`gcs.telemetry.FleetTable` (or of a table of the clock's own when
    none is given), updated by :func:`gcs.telemetry.clock_add`, which the receive kernel calls too.
    """

    FIT_PERIOD_S = telemetry.FIT_PERIOD_S
    REKEY_S = telemetry.REKEY_S

    def __init__(self, window_s: float = 6.0, max_samples: int = 400,
                 table: telemetry.FleetTable | None = None, row: int | None = None) -> None:
        if table is None:
            table = telemetry.FleetTable(1, window_s, max_samples)
            row = table.allocate()
        elif row is None:
            raise ValueError("a VehicleClock on a shared table needs its row")
        self._table = table
        self._row = row

    @property
    def table(self) -> telemetry.FleetTable:
        return self._table

    @property
    def window_s(self) -> float:
        return self._table.window_s

    @property
    def max_samples(self) -> int:
        return self._table.max_samples

    @property
    def valid(self) -> bool:
        return bool(self._table.i[self._row, telemetry.S_N])

    @property
    def latest_s(self) -> float:
        t, r = self._table, self._row
        n = t.i[r, telemetry.S_N]
        return float(t.samples[r, (t.i[r, telemetry.S_HEAD] + n - 1) % t.samples.shape[1], 1]) if n else 0.0

    @property
    def rate(self) -> float:
        return float(self._table.f[self._row, telemetry.RATE])

    @property
    def _offset(self) -> float:
        return float(self._table.f[self._row, telemetry.OFFSET])

    @property
    def resets(self) -> int:
        return int(self._table.i[self._row, telemetry.RESETS])

    @property
    def _samples(self) -> list[tuple[float, float]]:
        """(wall_s, vehicle_s) in the window, oldest first."""
        return self._table.clock_samples(self._row)

    def add(self, time_boot_ms: int, wall_s: float) -> None:
        self._table.clock_add(self._row, time_boot_ms, wall_s)

    def now_s(self, wall_s: float | None = None) -> float:
        """Estimated vehicle time (s since boot) at ``wall_s`` (default: now)."""
        t, r = self._table, self._row
        if not t.i[r, telemetry.S_N]:
            return 0.0
        if t.lockstep:
            return t.latest_s()
        wall = time.monotonic() if wall_s is None else wall_s
        return float(t.f[r, telemetry.RATE] * wall + t.f[r, telemetry.OFFSET])


class VehicleState:
    """What the ground station knows about one vehicle (updated from its messages)."""

    def __init__(self, sysid: int, link: PayloadSender, plane: TangentPlane,
                 local_offset_enu: np.ndarray | None = None) -> None:
        self.sysid = sysid
        self.link = link
        self.plane = plane
        self.local_offset_enu = local_offset_enu
        # the hot state lives in a row of the link's fleet table (filled by the receive kernel), or of our own
        fleet_table = getattr(link, "fleet_table", None)
        table = fleet_table() if callable(fleet_table) else None
        self._table: telemetry.FleetTable = table if table is not None else telemetry.FleetTable(1)
        self._row = self._table.allocate(plane.lat0_deg, plane.lon0_deg, plane.alt0_m, plane.metres_per_degree,
                                         local_offset_enu)
        self.clock = VehicleClock(table=self._table, row=self._row)
        self._rejected_other: dict[str, int] = {}  # message type -> refused (the hot types count in the table)
        self.sensors_present = 0
        self.sensors_health = 0
        self.gps_fix_type = 0
        self.ekf_flags: int | None = None
        self.landed_state: int | None = None
        self._last_wall_other: dict[str, float] = {}  # message type -> wall arrival (the hot types: the table)
        self.statustext: deque[str] = deque(maxlen=20)
        self.acks: list[Any] = []
        self._hb_waiters: list[asyncio.Future] = []
        self._msg_waiters: list[tuple[str, Any, asyncio.Future]] = []

    @property
    def fleet_row(self) -> tuple[telemetry.FleetTable, int]:
        """The table and row that hold this vehicle's hot state."""
        return self._table, self._row

    # -- the hot state, in the table ----------------------------------------------------------
    def _f(self, col: int) -> float:
        return float(self._table.f[self._row, col])

    def _i(self, col: int) -> int:
        return int(self._table.i[self._row, col])

    @property
    def position_enu(self) -> np.ndarray | None:
        if not self._table.i[self._row, telemetry.HAS_POS]:
            return None
        return self._table.f[self._row, telemetry.POS_X:telemetry.POS_Z + 1].copy()

    @property
    def velocity_enu(self) -> np.ndarray:
        return self._table.f[self._row, telemetry.VEL_X:telemetry.VEL_Z + 1].copy()

    @property
    def position_t_s(self) -> float:
        """Vehicle time of the position sample."""
        return self._f(telemetry.POS_T)

    @property
    def positions_received(self) -> int:
        return self._i(telemetry.POS_RX)

    @property
    def relative_alt_m(self) -> float | None:
        v = self._f(telemetry.REL_ALT)
        return None if math.isnan(v) else v

    @property
    def yaw_ned_rad(self) -> float | None:
        v = self._f(telemetry.YAW)
        return None if math.isnan(v) else v

    @property
    def roll_rad(self) -> float:
        return self._f(telemetry.ROLL)

    @property
    def pitch_rad(self) -> float:
        return self._f(telemetry.PITCH)

    @property
    def yaw_rate_rad_s(self) -> float:
        return self._f(telemetry.YAW_RATE)

    @property
    def seq_lost(self) -> int:
        """Autopilot packets missing from its sequence numbers (downlink loss)."""
        return self._i(telemetry.SEQ_LOST)

    @property
    def seq_received(self) -> int:
        return self._i(telemetry.SEQ_RX)

    # HEARTBEAT (the autopilot's: component 1)
    @property
    def autopilot(self) -> int | None:
        v = self._i(telemetry.HB_AUTOPILOT)
        return None if v < 0 else v

    @property
    def mav_type(self) -> int | None:
        v = self._i(telemetry.HB_TYPE)
        return None if v < 0 else v

    @property
    def base_mode(self) -> int:
        return self._i(telemetry.HB_BASE_MODE)

    @property
    def custom_mode(self) -> int:
        return self._i(telemetry.HB_CUSTOM_MODE)

    @property
    def system_status(self) -> int:
        return self._i(telemetry.HB_STATUS)

    @property
    def heartbeats(self) -> int:
        return self._i(telemetry.HB_COUNT)

    @property
    def rejected(self) -> dict[str, int]:
        """Message type -> refused (invalid values)."""
        out = dict(self._rejected_other)
        for name, col in _REJECTED_COLUMNS:
            n = self._i(col)
            if n:
                out[name] = n
        return out

    @property
    def last_wall(self) -> dict[str, float]:
        """Message type -> wall arrival (monotonic) of the last one."""
        out = dict(self._last_wall_other)
        for name, col in _WALL_COLUMNS:
            t = self._f(col)
            if not math.isnan(t):
                out[name] = t
        return out

    def __repr__(self) -> str:
        return f"Vehicle(sysid={self.sysid}, link={getattr(self.link, 'url', self.link)})"

    # -- derived ------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def gps_ok(self) -> bool:
        return self.gps_fix_type >= 3

    @property
    def prearm_ok(self) -> bool:
        return bool(self.sensors_health & MAV_SYS_STATUS_PREARM_CHECK)

    def age_s(self, msg_type: str, wall_s: float | None = None) -> float:
        """Wall seconds since the last message of that type (inf if never)."""
        t = self.last_wall.get(msg_type)
        if t is None:
            return math.inf
        return (time.monotonic() if wall_s is None else wall_s) - t

    def link_age_s(self, wall_s: float | None = None) -> float:
        if not self.last_wall:
            return math.inf
        return (time.monotonic() if wall_s is None else wall_s) - max(self.last_wall.values())

    def predicted_position(self, vehicle_now_s: float) -> np.ndarray | None:
        """Position extrapolated with the reported velocity to ``vehicle_now_s`` (at most 0.2 s)."""
        if self.position_enu is None:
            return None
        dt = min(max(vehicle_now_s - self.position_t_s, 0.0), MAX_PREDICT_S)
        return self.position_enu + self.velocity_enu * dt

    # -- heartbeat waiters --------------------------------------------------------------------
    def next_heartbeat(self) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        self._hb_waiters.append(fut)
        self._table.i[self._row, telemetry.HB_WANTS] = 1  # heartbeats come to Python, which resolves it
        return fut

    def wait_message(self, msg_type: str, predicate: Any = None) -> asyncio.Future:
        """A future for the next message of ``msg_type`` (for which ``predicate(msg)`` holds).
        Register it before sending the request that it answers."""
        fut = asyncio.get_running_loop().create_future()
        self._msg_waiters.append((msg_type, predicate, fut))
        self._table.i[self._row, telemetry.WANTS] = 1  # the receive kernel leaves this vehicle to Python
        return fut

    # -- message dispatch ---------------------------------------------------------------------
    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def _count_seq(self, component: int, seq: int) -> None:
        t = self._table
        telemetry.count_seq(t.i, t.gaps, self._row, component, seq)

    @property
    def recent_loss(self) -> float:
        """Fraction of the autopilot's last packets (up to LOSS_WINDOW_PACKETS) that never arrived."""
        n = self._i(telemetry.GAPS_N)
        if n < LOSS_WINDOW_PACKETS // 2:
            return 0.0
        lost = self._i(telemetry.GAPS_SUM)
        return lost / (lost + n)

    def handle(self, msg: Any, wall_s: float | None = None) -> None:
        wall = time.monotonic() if wall_s is None else wall_s
        mtype = msg.get_type()
        hot = _FIELD_TYPES.get(mtype)
        if hot is not None:  # the same path as the ground station's decoder takes without an object
            self.handle_fields(hot.msgid, msg.get_srcComponent(), msg.get_seq(), hot.values(msg), wall, msg)
            return
        if mtype == "HEARTBEAT":  # gcs.telemetry.apply_heartbeat, the update the receive kernel makes
            t = self._table
            telemetry.apply_heartbeat(t.f, t.i, t.gaps, self._row, msg.get_srcComponent(), msg.get_seq(),
                                      msg.custom_mode, msg.type, msg.autopilot, msg.base_mode, msg.system_status,
                                      wall)
        else:
            self._count_seq(msg.get_srcComponent(), msg.get_seq())
        check, handler = _HANDLERS.get(mtype, _NO_HANDLER)
        if check is not None and check(msg) is not None:
            self._rejected_other[mtype] = self._rejected_other.get(mtype, 0) + 1
            return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.clock.add(tb, wall)
        if mtype != "HEARTBEAT":
            self._last_wall_other[mtype] = wall
        if handler is not None:
            handler(self, msg)
        if self._msg_waiters:
            self._wake_waiters(mtype, msg)

    def handle_fields(self, msgid: int, component: int, seq: int, values: tuple, wall_s: float,
                      msg: Any = None) -> None:
        """GLOBAL_POSITION_INT, LOCAL_POSITION_NED or ATTITUDE as its values in field order (``msg``: the
        message object, if there is one, for :meth:`wait_message`): :func:`gcs.telemetry.apply`, the
        update the receive kernel makes."""
        refused = self._table.apply(self._row, msgid, component, seq, _hot_values(values, msgid), wall_s)
        if not refused and self._msg_waiters and msg is not None:
            self._wake_waiters(_FIELD_IDS[msgid].name, msg)

    @property
    def wants_messages(self) -> bool:
        """Someone waits for a message object (:meth:`wait_message`): decode into objects."""
        return bool(self._msg_waiters)

    def _wake_waiters(self, mtype: str, msg: Any) -> None:
        keep = []
        for entry in self._msg_waiters:
            want, pred, fut = entry
            if fut.done():
                continue
            if want == mtype and (pred is None or pred(msg)):
                fut.set_result(msg)
            else:
                keep.append(entry)
        self._msg_waiters = keep
        self._table.i[self._row, telemetry.WANTS] = bool(keep)

    def _on_heartbeat(self, msg: Any) -> None:
        waiters, self._hb_waiters = self._hb_waiters, []
        self._table.i[self._row, telemetry.HB_WANTS] = 0
        for fut in waiters:
            if not fut.done():
                fut.set_result(msg)

    @property
    def tilt_rad(self) -> float:
        """Angle between the body z axis and the vertical."""
        c = math.cos(self.roll_rad) * math.cos(self.pitch_rad)
        return math.acos(max(-1.0, min(1.0, c)))

    def _on_sys_status(self, msg: Any) -> None:
        self.sensors_present = msg.onboard_control_sensors_present
        self.sensors_health = msg.onboard_control_sensors_health

    def _on_gps_raw(self, msg: Any) -> None:
        self.gps_fix_type = msg.fix_type

    def _on_ekf(self, msg: Any) -> None:
        self.ekf_flags = msg.flags

    def _on_ext_state(self, msg: Any) -> None:
        self.landed_state = msg.landed_state

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        self.statustext.append(text.rstrip("\x00"))


_NO_POSITION = np.full(3, np.nan)


def _shared_rows(vehicles: list[VehicleState]) -> tuple[telemetry.FleetTable, np.ndarray] | None:
    """(table, rows) when every vehicle's hot state is a row of one table (and its clock that row's)."""
    if not vehicles or type(vehicles[0]) is not VehicleState:
        return None
    table = vehicles[0]._table
    if not all(type(v) is VehicleState and v._table is table and type(v.clock) is VehicleClock for v in vehicles):
        return None
    return table, np.fromiter((v._row for v in vehicles), dtype=np.intp, count=len(vehicles))


def fleet_yaws(vehicles: list[VehicleState]) -> np.ndarray:
    """(n,) ATTITUDE yaw (NED, rad) of every vehicle, NaN where none has arrived yet."""
    shared = _shared_rows(vehicles)
    if shared is not None:
        return shared[0].f[shared[1], telemetry.YAW].copy()
    return np.array([np.nan if v.yaw_ned_rad is None else v.yaw_ned_rad for v in vehicles], dtype=float)


def fleet_positions(vehicles: list[VehicleState], ahead_s: float = 0.0, wall_s: float | None = None) -> np.ndarray:
    """(n, 3) positions, each extrapolated with its velocity to its own clock's now + ``ahead_s`` (at
    most MAX_PREDICT_S): :meth:`VehicleState.predicted_position` for the whole fleet in one numpy
    expression (a row of NaN: no position yet)."""
    wall = time.monotonic() if wall_s is None else wall_s
    shared = _shared_rows(vehicles)
    if shared is not None:
        table, rows = shared
        f = table.f[rows]
        pos = np.where(table.i[rows, telemetry.HAS_POS, None] > 0, f[:, telemetry.POS_X:telemetry.POS_Z + 1], np.nan)
        vel = f[:, telemetry.VEL_X:telemetry.VEL_Z + 1]
        dt = table.clock_now(rows, wall) - f[:, telemetry.POS_T] + ahead_s
    else:  # vehicles of several tables, or stand-ins
        pos = np.array([_NO_POSITION if v.position_enu is None else v.position_enu for v in vehicles]).reshape(-1, 3)
        vel = np.array([v.velocity_enu for v in vehicles]).reshape(-1, 3)
        dt = np.array([v.clock.now_s(wall) - v.position_t_s for v in vehicles]) + ahead_s
    return pos + vel * np.clip(dt, 0.0, MAX_PREDICT_S)[:, None]


class _Hot:
    """One hot telemetry type: its id, name and value tuple (in field order) of a message object."""

    def __init__(self, msgid: int, name: str, fieldnames: list[str]) -> None:
        self.msgid = msgid
        self.name = name
        self.values = operator.attrgetter(*fieldnames)  # message object -> value tuple in field order


_FIELD_IDS = {msgid: _Hot(msgid, name, mavlink2.mavlink_map[msgid].fieldnames)
              for msgid, name in telemetry.HOT_NAMES.items()}
_REJECTED_COLUMNS = (("GLOBAL_POSITION_INT", telemetry.REJ_GPI), ("LOCAL_POSITION_NED", telemetry.REJ_LPN),
                     ("ATTITUDE", telemetry.REJ_ATT))
_WALL_COLUMNS = (("GLOBAL_POSITION_INT", telemetry.WALL_GPI), ("LOCAL_POSITION_NED", telemetry.WALL_LPN),
                 ("ATTITUDE", telemetry.WALL_ATT), ("HEARTBEAT", telemetry.WALL_HB))
_FIELD_TYPES = {h.name: h for h in _FIELD_IDS.values()}
FIELD_MESSAGE_IDS = frozenset(_FIELD_IDS)  # what the ground station may hand to handle_fields

_HANDLERS = {  # message type -> (validity check or None, handler or None)
    "HEARTBEAT": (None, VehicleState._on_heartbeat),
    "SYS_STATUS": (None, VehicleState._on_sys_status),
    "GPS_RAW_INT": (_check_gps_raw, VehicleState._on_gps_raw),
    "EKF_STATUS_REPORT": (None, VehicleState._on_ekf),
    "EXTENDED_SYS_STATE": (_check_ext_state, VehicleState._on_ext_state),
    "STATUSTEXT": (None, VehicleState._on_statustext),
}
_NO_HANDLER = (None, None)
