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
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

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

    @property
    def radii_m(self) -> tuple[float, float]:
        s = math.sin(math.radians(self.lat0_deg))
        w = 1.0 - WGS84_E2 * s * s
        m = WGS84_A_M * (1.0 - WGS84_E2) / w ** 1.5  # meridional
        n = WGS84_A_M / math.sqrt(w)  # prime vertical
        return m, n

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        m, n = self.radii_m
        x = math.radians(lon_deg - self.lon0_deg) * n * math.cos(math.radians(self.lat0_deg))
        y = math.radians(lat_deg - self.lat0_deg) * m
        return np.array([x, y, alt_m - self.alt0_m])

    def to_geodetic(self, enu: np.ndarray) -> tuple[float, float, float]:
        m, n = self.radii_m
        lat = self.lat0_deg + math.degrees(enu[1] / m)
        lon = self.lon0_deg + math.degrees(enu[0] / (n * math.cos(math.radians(self.lat0_deg))))
        return lat, lon, self.alt0_m + enu[2]


MAX_ABS_ALT_MM = 100_000_000  # 100 km
MIN_ALT_MM = -1_000_000  # -1 km (AMSL: the Dead Sea is at -430 m)
MAX_SPEED_CM_S = 10_000  # 100 m/s
MAX_LOCAL_M = 100_000.0  # 100 km from the EKF origin
MAX_SPEED_M_S = 100.0
LOSS_WINDOW_PACKETS = 200  # sequence-number loss estimate over this many arrivals


def _finite(*xs: Any) -> bool:
    try:
        return all(math.isfinite(float(x)) for x in xs)
    except (TypeError, ValueError, OverflowError):
        return False


def invalid_reason(msg: Any) -> str | None:
    """Why a telemetry message is unusable (None: fine). Only the types the ground station reads."""
    t = msg.get_type()
    if t == "GLOBAL_POSITION_INT":
        if not -900_000_000 <= msg.lat <= 900_000_000 or not -1_800_000_000 <= msg.lon <= 1_800_000_000:
            return f"lat/lon out of range ({msg.lat}, {msg.lon})"
        if not MIN_ALT_MM <= msg.alt <= MAX_ABS_ALT_MM or not -MAX_ABS_ALT_MM <= msg.relative_alt <= MAX_ABS_ALT_MM:
            return f"altitude out of range ({msg.alt}, {msg.relative_alt} mm)"
        if max(abs(msg.vx), abs(msg.vy), abs(msg.vz)) > MAX_SPEED_CM_S:
            return f"velocity out of range ({msg.vx}, {msg.vy}, {msg.vz} cm/s)"
    elif t == "LOCAL_POSITION_NED":
        if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz):
            return "non-finite position or velocity"
        if max(abs(msg.x), abs(msg.y), abs(msg.z)) > MAX_LOCAL_M or max(abs(msg.vx), abs(msg.vy),
                                                                       abs(msg.vz)) > MAX_SPEED_M_S:
            return "position or velocity out of range"
    elif t == "ATTITUDE":
        if not _finite(msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed):
            return "non-finite attitude"
        if max(abs(msg.roll), abs(msg.pitch), abs(msg.yaw)) > 2 * math.pi + 1e-6:
            return "attitude angle beyond +-2 pi"
    elif t == "GPS_RAW_INT":
        if msg.fix_type > 8:
            return f"fix_type {msg.fix_type} unknown"
    elif t == "EXTENDED_SYS_STATE":
        if msg.landed_state > 4:
            return f"landed_state {msg.landed_state} unknown"
    return None


class VehicleClock:
    """Estimates a vehicle's clock (time_boot_ms) at any wall time.

    The rate (simulator speed-up; 1 for real vehicles) is a least-squares fit over the samples of
    the last ``window_s`` wall seconds; the offset takes the least-delayed sample in the window so
    that network jitter does not make the clock run ahead.
    """

    def __init__(self, window_s: float = 6.0, max_samples: int = 400) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque(maxlen=max_samples)  # (wall_s, vehicle_s)
        self.rate = 1.0
        self._offset = 0.0
        self.resets = 0
        self._fit_at = 0.0

    @property
    def valid(self) -> bool:
        return bool(self._samples)

    @property
    def latest_s(self) -> float:
        return self._samples[-1][1] if self._samples else 0.0

    def add(self, time_boot_ms: int, wall_s: float) -> None:
        t = time_boot_ms / 1000.0
        if self._samples and t + 1.0 < self._samples[-1][1]:
            self._samples.clear()  # the vehicle rebooted
            self.resets += 1
        if self._samples and t < self._samples[-1][1]:
            return  # reordered packet
        self._samples.append((wall_s, t))
        while self._samples and self._samples[0][0] < wall_s - self.window_s and len(self._samples) > 2:
            self._samples.popleft()
        if wall_s - self._fit_at > 0.2 or len(self._samples) < 20:
            self._fit()
            self._fit_at = wall_s
        else:
            self._offset = max(self._offset, t - self.rate * wall_s)

    def _fit(self) -> None:
        w = np.array([s[0] for s in self._samples])
        v = np.array([s[1] for s in self._samples])
        if len(w) >= 5 and w[-1] - w[0] > 0.5:
            a = np.polyfit(w - w[0], v - v[0], 1)[0]
            if 0.01 < a < 1000.0:
                self.rate = float(a)
        self._offset = float(np.max(v - self.rate * w))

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
        self.last_vehicle_s: dict[str, float] = {}  # message type -> vehicle time when it arrived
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
        dt = min(max(vehicle_now_s - self.position_t_s, 0.0), 0.2)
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

    def _count_seq(self, msg: Any) -> None:
        if msg.get_srcComponent() != 1:
            return
        seq = msg.get_seq()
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
        self._count_seq(msg)
        if invalid_reason(msg) is not None:
            self.rejected[mtype] = self.rejected.get(mtype, 0) + 1
            return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.clock.add(tb, wall)
        self.last_wall[mtype] = wall
        self.last_vehicle_s[mtype] = self.clock.now_s(wall)
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            handler(self, msg)
        if self._msg_waiters:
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

    def _on_global_position(self, msg: Any) -> None:
        if self.local_offset_enu is not None:
            self.relative_alt_m = msg.relative_alt / 1000.0
            return
        self.position_enu = self.plane.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt / 1000.0)
        # GLOBAL_POSITION_INT velocity is NED cm/s
        self.velocity_enu = np.array([msg.vy, msg.vx, -msg.vz]) / 100.0
        self.position_t_s = msg.time_boot_ms / 1000.0
        self.relative_alt_m = msg.relative_alt / 1000.0
        self.positions_received += 1

    def _on_local_position(self, msg: Any) -> None:
        if self.local_offset_enu is None:
            return
        self.position_enu = np.array([msg.y, msg.x, -msg.z]) + self.local_offset_enu
        self.velocity_enu = np.array([msg.vy, msg.vx, -msg.vz])
        self.position_t_s = msg.time_boot_ms / 1000.0
        self.positions_received += 1

    def _on_attitude(self, msg: Any) -> None:
        self.yaw_ned_rad = float(msg.yaw)
        self.roll_rad = float(msg.roll)
        self.pitch_rad = float(msg.pitch)
        self.yaw_rate_rad_s = float(msg.yawspeed)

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


_HANDLERS = {
    "HEARTBEAT": VehicleState._on_heartbeat,
    "GLOBAL_POSITION_INT": VehicleState._on_global_position,
    "LOCAL_POSITION_NED": VehicleState._on_local_position,
    "ATTITUDE": VehicleState._on_attitude,
    "SYS_STATUS": VehicleState._on_sys_status,
    "GPS_RAW_INT": VehicleState._on_gps_raw,
    "EKF_STATUS_REPORT": VehicleState._on_ekf,
    "EXTENDED_SYS_STATE": VehicleState._on_ext_state,
    "STATUSTEXT": VehicleState._on_statustext,
}
