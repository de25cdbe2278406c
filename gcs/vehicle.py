"""Per-vehicle state in the mission frame (ENU metres around the scenario origin).

Positions come from GLOBAL_POSITION_INT projected onto the scenario origin (local tangent plane,
equirectangular with the WGS-84 meridional radius M and prime-vertical radius N at the origin
latitude: x = N cos(lat0) dlon, y = M dlat, z = alt_amsl - origin_alt), or, with
``position_source: local``, from LOCAL_POSITION_NED plus the vehicle's configured ENU offset.
Yaw comes from ATTITUDE (NED, radians from north, clockwise), armed and mode from HEARTBEAT.

Every message updates the vehicle's own clock (``time_boot_ms``): the ground station paces its
control loop and its mission timeouts by that clock, never by packet arrival.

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
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_LANDED_STATE_ON_GROUND = 1


@dataclass(frozen=True)
class TangentPlane:
    """Forward/inverse equirectangular projection around a geodetic origin."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    @cached_property
    def radii_m(self) -> tuple[float, float]:
        s = math.sin(math.radians(self.lat0_deg))
        w = 1.0 - WGS84_E2 * s * s
        m = WGS84_A_M * (1.0 - WGS84_E2) / w ** 1.5  # meridional
        n = WGS84_A_M / math.sqrt(w)  # prime vertical
        return m, n

    @cached_property
    def _metres_per_degree(self) -> tuple[float, float]:
        """(east per degree of longitude, north per degree of latitude): every position costs two products."""
        m, n = self.radii_m
        return math.radians(1.0) * n * math.cos(math.radians(self.lat0_deg)), math.radians(1.0) * m

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        east, north = self._metres_per_degree
        return np.array(((lon_deg - self.lon0_deg) * east, (lat_deg - self.lat0_deg) * north, alt_m - self.alt0_m))

    def to_geodetic(self, enu: np.ndarray) -> tuple[float, float, float]:
        east, north = self._metres_per_degree
        return self.lat0_deg + enu[1] / north, self.lon0_deg + enu[0] / east, self.alt0_m + enu[2]


MAX_PREDICT_S = 0.2  # a position is extrapolated with its velocity at most this far


MAX_ABS_ALT_MM = 100_000_000  # 100 km
MIN_ALT_MM = -1_000_000  # -1 km (AMSL: the Dead Sea is at -430 m)
MAX_SPEED_CM_S = 10_000  # 100 m/s
MAX_LOCAL_M = 100_000.0  # 100 km from the EKF origin
MAX_SPEED_M_S = 100.0
LOSS_WINDOW_PACKETS = 200  # sequence-number loss estimate over this many arrivals


def _finite(*xs: Any) -> bool:
    try:
        return all(map(math.isfinite, xs))
    except (TypeError, ValueError, OverflowError):
        return False


# The hot telemetry is checked and applied as value tuples in the message's field order (what
# gcs.codec decodes without building a message object): (time_boot_ms, lat, lon, alt, relative_alt,
# vx, vy, vz, hdg), (time_boot_ms, x, y, z, vx, vy, vz) and (time_boot_ms, roll, pitch, yaw, rollspeed,
# pitchspeed, yawspeed).
def _check_global_position(f: tuple) -> str | None:
    _, lat, lon, alt, rel, vx, vy, vz = f[:8]
    if not -900_000_000 <= lat <= 900_000_000 or not -1_800_000_000 <= lon <= 1_800_000_000:
        return f"lat/lon out of range ({lat}, {lon})"
    if not MIN_ALT_MM <= alt <= MAX_ABS_ALT_MM or not -MAX_ABS_ALT_MM <= rel <= MAX_ABS_ALT_MM:
        return f"altitude out of range ({alt}, {rel} mm)"
    if max(abs(vx), abs(vy), abs(vz)) > MAX_SPEED_CM_S:
        return f"velocity out of range ({vx}, {vy}, {vz} cm/s)"
    return None


def _check_local_position(f: tuple) -> str | None:
    _, x, y, z, vx, vy, vz = f
    if not _finite(x, y, z, vx, vy, vz):
        return "non-finite position or velocity"
    if max(abs(x), abs(y), abs(z)) > MAX_LOCAL_M or max(abs(vx), abs(vy), abs(vz)) > MAX_SPEED_M_S:
        return "position or velocity out of range"
    return None


def _check_attitude(f: tuple) -> str | None:
    _, roll, pitch, yaw, p, q, r = f
    if not _finite(roll, pitch, yaw, p, q, r):
        return "non-finite attitude"
    if max(abs(roll), abs(pitch), abs(yaw)) > 2 * math.pi + 1e-6:
        return "attitude angle beyond +-2 pi"
    return None


def _check_gps_raw(msg: Any) -> str | None:
    return f"fix_type {msg.fix_type} unknown" if msg.fix_type > 8 else None


def _check_ext_state(msg: Any) -> str | None:
    return f"landed_state {msg.landed_state} unknown" if msg.landed_state > 4 else None


_CHECKS = {"GPS_RAW_INT": _check_gps_raw, "EXTENDED_SYS_STATE": _check_ext_state}


def invalid_reason(msg: Any) -> str | None:
    """Why a telemetry message is unusable (None: fine). Only the types the ground station reads."""
    hot = _FIELD_TYPES.get(msg.get_type())
    if hot is not None:
        return hot.check(hot.values(msg))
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
    every vehicle, and a refit over the whole window each time cost 4 us a message.
    """

    FIT_PERIOD_S = 0.2
    # the sliding maximum is rebuilt when the rate has moved enough to put the offset up to this much below the
    # exact window maximum (rate change x window); at 30 ms of arrival jitter that is a rebuild every few seconds
    REKEY_S = 5e-3

    def __init__(self, window_s: float = 6.0, max_samples: int = 400) -> None:
        self.window_s = window_s
        self.max_samples = max_samples
        self._samples: deque[tuple[float, float]] = deque()  # (wall_s, vehicle_s)
        # candidates for the window's least-delayed sample: (wall_s, vehicle_s, key), keys decreasing,
        # key = vehicle_s - _key_rate * wall_s
        self._peaks: deque[tuple[float, float, float]] = deque()
        self._key_rate = 1.0
        self.rate = 1.0
        self._offset = 0.0
        self.resets = 0
        self._fit_at = -math.inf
        self._mean_w = self._mean_v = self._c_ww = self._c_wv = 0.0  # Welford sums over _samples

    @property
    def valid(self) -> bool:
        return bool(self._samples)

    @property
    def latest_s(self) -> float:
        return self._samples[-1][1] if self._samples else 0.0

    def add(self, time_boot_ms: int, wall_s: float) -> None:
        t = time_boot_ms / 1000.0
        samples = self._samples
        if samples:
            last = samples[-1][1]
            if t + 1.0 < last:
                self._clear()  # the vehicle rebooted
                self.resets += 1
            elif t <= last:
                return  # reordered packet, or a second message of the same instant (adds nothing)
        self._push(wall_s, t)
        cutoff = wall_s - self.window_s
        while len(samples) > 2 and (samples[0][0] < cutoff or len(samples) > self.max_samples):
            self._pop()
        if wall_s - self._fit_at > self.FIT_PERIOD_S or len(samples) < 20:
            self._fit_rate()
            self._fit_at = wall_s
        peaks = self._peaks
        key = t - self._key_rate * wall_s
        while peaks and peaks[-1][2] <= key:
            peaks.pop()
        peaks.append((wall_s, t, key))
        first_wall = samples[0][0]
        while peaks[0][0] < first_wall:
            peaks.popleft()
        w, v, _ = peaks[0]
        self._offset = v - self.rate * w

    def _clear(self) -> None:
        self._samples.clear()
        self._peaks.clear()
        self._mean_w = self._mean_v = self._c_ww = self._c_wv = 0.0

    def _push(self, w: float, v: float) -> None:
        self._samples.append((w, v))
        n = len(self._samples)
        dw = w - self._mean_w
        self._mean_w += dw / n
        self._mean_v += (v - self._mean_v) / n
        self._c_wv += dw * (v - self._mean_v)
        self._c_ww += dw * (w - self._mean_w)

    def _pop(self) -> None:
        w, v = self._samples.popleft()
        n = len(self._samples)  # after the removal
        mean_w = self._mean_w - (w - self._mean_w) / n
        mean_v = self._mean_v - (v - self._mean_v) / n
        self._c_wv -= (w - mean_w) * (v - self._mean_v)
        self._c_ww -= (w - mean_w) * (w - self._mean_w)
        self._mean_w, self._mean_v = mean_w, mean_v

    def _fit_rate(self) -> None:
        s = self._samples
        if len(s) >= 5 and s[-1][0] - s[0][0] > 0.5 and self._c_ww > 0.0:
            a = self._c_wv / self._c_ww
            if 0.01 < a < 1000.0:
                self.rate = a
        if abs(self.rate - self._key_rate) * self.window_s > self.REKEY_S:  # start-up or a new speed-up
            self._key_rate = self.rate
            self._peaks.clear()
            for w, v in s:
                key = v - self.rate * w
                while self._peaks and self._peaks[-1][2] <= key:
                    self._peaks.pop()
                self._peaks.append((w, v, key))

    def now_s(self, wall_s: float | None = None) -> float:
        """Estimated vehicle time (s since boot) at ``wall_s`` (default: now)."""
        if not self._samples:
            return 0.0
        wall = time.monotonic() if wall_s is None else wall_s
        return self.rate * wall + self._offset


class VehicleState:
    """What the ground station knows about one vehicle (updated from its messages)."""

    def __init__(self, sysid: int, link: Any, plane: TangentPlane,
                 local_offset_enu: np.ndarray | None = None) -> None:
        self.sysid = sysid
        self.link = link
        self.plane = plane
        self.local_offset_enu = local_offset_enu
        self.autopilot: int | None = None
        self.mav_type: int | None = None
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = 0
        self.heartbeats = 0
        self.clock = VehicleClock()
        self.position_enu: np.ndarray | None = None
        self.velocity_enu = np.zeros(3)
        self.position_t_s = 0.0  # vehicle time of the position sample
        self.positions_received = 0
        self.relative_alt_m: float | None = None
        self.yaw_ned_rad: float | None = None
        self.roll_rad = 0.0
        self.yaw_rate_rad_s = 0.0
        self.pitch_rad = 0.0
        self.rejected: dict[str, int] = {}  # message type -> refused (invalid values)
        self.seq_lost = 0  # autopilot packets missing from its sequence numbers (downlink loss)
        self.seq_received = 0
        self._last_seq: int | None = None
        self._gaps: deque[int] = deque(maxlen=LOSS_WINDOW_PACKETS)  # packets missing before each arrival
        self.sensors_present = 0
        self.sensors_health = 0
        self.gps_fix_type = 0
        self.ekf_flags: int | None = None
        self.landed_state: int | None = None
        self.last_wall: dict[str, float] = {}  # message type -> wall arrival (monotonic)
        self.statustext: deque[str] = deque(maxlen=20)
        self.acks: list[Any] = []
        self._hb_waiters: list[asyncio.Future] = []
        self._msg_waiters: list[tuple[str, Any, asyncio.Future]] = []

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
        return fut

    def wait_message(self, msg_type: str, predicate: Any = None) -> asyncio.Future:
        """A future for the next message of ``msg_type`` (for which ``predicate(msg)`` holds).
        Register it before sending the request that it answers."""
        fut = asyncio.get_running_loop().create_future()
        self._msg_waiters.append((msg_type, predicate, fut))
        return fut

    # -- message dispatch ---------------------------------------------------------------------
    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def _count_seq(self, component: int, seq: int) -> None:
        if component != 1:
            return
        if self._last_seq is not None:
            gap = (seq - self._last_seq) % 256
            if gap == 0 or gap >= 128:
                return  # duplicate or late (reordered) packet: neither lost nor new
            self.seq_lost += gap - 1
            self._gaps.append(gap - 1)
        self._last_seq = seq
        self.seq_received += 1

    @property
    def recent_loss(self) -> float:
        """Fraction of the autopilot's last packets (up to LOSS_WINDOW_PACKETS) that never arrived."""
        if len(self._gaps) < LOSS_WINDOW_PACKETS // 2:
            return 0.0
        lost = sum(self._gaps)
        return lost / (lost + len(self._gaps))

    def handle(self, msg: Any, wall_s: float | None = None) -> None:
        wall = time.monotonic() if wall_s is None else wall_s
        mtype = msg.get_type()
        hot = _FIELD_TYPES.get(mtype)
        if hot is not None:  # the same path as the ground station's decoder takes without an object
            self.handle_fields(hot.msgid, msg.get_srcComponent(), msg.get_seq(), hot.values(msg), wall, msg)
            return
        self._count_seq(msg.get_srcComponent(), msg.get_seq())
        check, handler = _HANDLERS.get(mtype, _NO_HANDLER)
        if check is not None and check(msg) is not None:
            self.rejected[mtype] = self.rejected.get(mtype, 0) + 1
            return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.clock.add(tb, wall)
        self.last_wall[mtype] = wall
        if handler is not None:
            handler(self, msg)
        if self._msg_waiters:
            self._wake_waiters(mtype, msg)

    def handle_fields(self, msgid: int, component: int, seq: int, values: tuple, wall_s: float,
                      msg: Any = None) -> None:
        """GLOBAL_POSITION_INT, LOCAL_POSITION_NED or ATTITUDE as its values in field order (``msg``: the
        message object, if there is one, for :meth:`wait_message`)."""
        hot = _FIELD_IDS[msgid]
        self._count_seq(component, seq)
        if hot.check(values) is not None:
            self.rejected[hot.name] = self.rejected.get(hot.name, 0) + 1
            return
        self.clock.add(values[0], wall_s)
        self.last_wall[hot.name] = wall_s
        hot.apply(self, values)
        if self._msg_waiters and msg is not None:
            self._wake_waiters(hot.name, msg)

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

    def _on_heartbeat(self, msg: Any) -> None:
        self.autopilot = msg.autopilot
        self.mav_type = msg.type
        self.base_mode = msg.base_mode
        self.custom_mode = msg.custom_mode
        self.system_status = msg.system_status
        self.heartbeats += 1
        waiters, self._hb_waiters = self._hb_waiters, []
        for fut in waiters:
            if not fut.done():
                fut.set_result(msg)

    def _on_global_position(self, f: tuple) -> None:
        tb, lat, lon, alt, rel, vx, vy, vz = f[:8]
        self.relative_alt_m = rel / 1000.0
        if self.local_offset_enu is not None:
            return
        self.position_enu = self.plane.to_enu(lat * 1e-7, lon * 1e-7, alt / 1000.0)
        self.velocity_enu = np.array((vy * 0.01, vx * 0.01, vz * -0.01))  # NED cm/s
        self.position_t_s = tb / 1000.0
        self.positions_received += 1

    def _on_local_position(self, f: tuple) -> None:
        if self.local_offset_enu is None:
            return
        tb, x, y, z, vx, vy, vz = f
        self.position_enu = np.array((y, x, -z)) + self.local_offset_enu
        self.velocity_enu = np.array((vy, vx, -vz))
        self.position_t_s = tb / 1000.0
        self.positions_received += 1

    def _on_attitude(self, f: tuple) -> None:
        _, roll, pitch, yaw, _, _, yawspeed = f
        self.yaw_ned_rad = float(yaw)
        self.roll_rad = float(roll)
        self.pitch_rad = float(pitch)
        self.yaw_rate_rad_s = float(yawspeed)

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


def fleet_positions(vehicles: list[VehicleState], ahead_s: float = 0.0, wall_s: float | None = None) -> np.ndarray:
    """(n, 3) positions, each extrapolated with its velocity to its own clock's now + ``ahead_s`` (at
    most MAX_PREDICT_S): :meth:`VehicleState.predicted_position` for the whole fleet in one numpy
    expression (a row of NaN: no position yet)."""
    wall = time.monotonic() if wall_s is None else wall_s
    pos = np.array([_NO_POSITION if v.position_enu is None else v.position_enu for v in vehicles]).reshape(-1, 3)
    vel = np.array([v.velocity_enu for v in vehicles]).reshape(-1, 3)
    dt = np.array([v.clock.now_s(wall) - v.position_t_s for v in vehicles]) + ahead_s
    return pos + vel * np.clip(dt, 0.0, MAX_PREDICT_S)[:, None]


class _Hot:
    """One hot telemetry type: its check and update on the value tuple."""

    def __init__(self, msgid: int, name: str, fieldnames: list[str], check: Any, apply: Any) -> None:
        self.msgid = msgid
        self.name = name
        self.values = operator.attrgetter(*fieldnames)  # message object -> value tuple in field order
        self.check = check
        self.apply = apply


_FIELD_IDS = {
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _Hot(
        mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT",
        mavlink2.MAVLink_global_position_int_message.fieldnames, _check_global_position,
        VehicleState._on_global_position),
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _Hot(
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED",
        mavlink2.MAVLink_local_position_ned_message.fieldnames, _check_local_position,
        VehicleState._on_local_position),
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: _Hot(
        mavlink2.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE", mavlink2.MAVLink_attitude_message.fieldnames,
        _check_attitude, VehicleState._on_attitude),
}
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
