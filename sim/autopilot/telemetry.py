"""Telemetry: what the vehicle reports (the estimate and its noise), the encoders, the stream timing.

Contract:

* :class:`TelemetryNoise` says how reported positions differ from the truth.
* :class:`StreamScheduler` (owned by the autopilot as ``streams``) keeps the active message-interval
  streams and sends each when due: :meth:`StreamScheduler.run` on the simulated clock, with the
  encoders bound once (no per-message lookup by name).
* :class:`TelemetryEncoders` is a mixin of :class:`sim.autopilot.base.Autopilot`: one ``send_<NAME>``
  per message (HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD,
  SYS_STATUS, EXTENDED_SYS_STATE, BATTERY_STATUS, SYSTEM_TIME, HOME_POSITION, AUTOPILOT_VERSION).
  A mixin rather than an owned object because every encoder reads a different slice of the whole
  vehicle (truth, estimate, flavour mode and arming state, land detector, battery, home, fleet
  thrust), because the flavours override the inputs (``heartbeat_fields``, ``arming_refusal``), and
  because the per-tick encoders must stay one bound-method call each. The attributes it reads from
  the autopilot are declared below the class docstring.

Only telemetry goes through :meth:`TelemetryEncoders._reported`; the vehicle's own controllers use
the truth (``state``). All timestamps are the simulated clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m2

from mavio.geo import GeoOrigin
from sim.autopilot.battery import BATTERY_CELLS, IDLE_CURRENT_A, Battery, motor_current_a
from sim.autopilot.common import Phase, VehicleState, wrap_pi
from sim.autopilot.land_detector import LandedState, landed_state
from sim.estimator import DEFAULT_POSITION_NOISE, PositionErrorLevel, PositionErrorModel, position_noise_level
from sim.fleet import Fleet
from sim.signing import SimMAVLink

MAX_STREAM_HZ = 100.0  # one message per autopilot tick at most
HEARTBEAT_INTERVAL_S = 1.0

# stream name -> (message id, default rate Hz)
STREAMS: dict[str, tuple[int, float]] = {
    "ATTITUDE": (m2.MAVLINK_MSG_ID_ATTITUDE, 20.0),
    "ATTITUDE_QUATERNION": (m2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20.0),
    "LOCAL_POSITION_NED": (m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0),
    "GLOBAL_POSITION_INT": (m2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0),
    "GPS_RAW_INT": (m2.MAVLINK_MSG_ID_GPS_RAW_INT, 5.0),
    "VFR_HUD": (m2.MAVLINK_MSG_ID_VFR_HUD, 4.0),
    "SYS_STATUS": (m2.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
    "EXTENDED_SYS_STATE": (m2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
    "BATTERY_STATUS": (m2.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0),
    "SYSTEM_TIME": (m2.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    "HOME_POSITION": (m2.MAVLINK_MSG_ID_HOME_POSITION, 0.0),  # on request, or when asked to stream
}
STREAM_BY_ID = {mid: name for name, (mid, _) in STREAMS.items()}
BOOT_STREAMS = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD",
                "SYS_STATUS", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "SYSTEM_TIME")
# ArduPilot's REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) -> our streams
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    m2.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE"),
    m2.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    m2.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    m2.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    m2.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "BATTERY_STATUS"),
}

SENSORS_PRESENT = (m2.MAV_SYS_STATUS_SENSOR_3D_GYRO | m2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | m2.MAV_SYS_STATUS_SENSOR_3D_MAG | m2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | m2.MAV_SYS_STATUS_SENSOR_GPS | m2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                   | m2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | m2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                   | m2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                   | m2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | m2.MAV_SYS_STATUS_AHRS | m2.MAV_SYS_STATUS_SENSOR_BATTERY | m2.MAV_SYS_STATUS_PREARM_CHECK)


@dataclass(frozen=True)
class TelemetryNoise:
    """What the vehicle reports against the truth (``SimServer(noise=...)``, ``formation sim``).

    ``position``: the estimator-like position error model of :mod:`sim.estimator`, a preset name
    (``"none"``, ``"rtk"``, ``"gps"``; default :data:`sim.estimator.DEFAULT_POSITION_NOISE`) or a
    :class:`sim.estimator.PositionErrorLevel`: per vehicle a Gauss-Markov wander plus white noise in
    simulated time, seeded from the simulator's seed and the vehicle index. Every reported position
    (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD altitude) is truth + that error;
    velocities stay truthful; the vehicle's own controllers keep using the truth.

    On top of it, the older per-message extras (``--gps-noise-m`` / ``--gps-quantum-m``): white noise on
    position, velocity and attitude drawn for every message from the vehicle's generator (seeded, but a
    new draw per message, so not a function of simulated time alone), and reported positions rounded to
    ``position_quantum_m``.
    """

    position_sigma_m: float = 0.0  # extra white noise per message on horizontal and vertical position
    velocity_sigma_m_s: float = 0.0
    attitude_sigma_rad: float = 0.0
    position_quantum_m: float = 0.0  # reported positions rounded to this step (0: none)
    position: str | PositionErrorLevel = DEFAULT_POSITION_NOISE  # the estimate's error model (sim/estimator.py)

    def __post_init__(self) -> None:
        for k in ("position_sigma_m", "velocity_sigma_m_s", "attitude_sigma_rad", "position_quantum_m"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be finite and >= 0, got {v}")
        position_noise_level(self.position)  # an unknown preset name fails here

    @property
    def level(self) -> PositionErrorLevel:
        """The position error model's level."""
        return position_noise_level(self.position)

    @property
    def per_message_active(self) -> bool:
        """Whether any of the per-message extras is on."""
        return any((self.position_sigma_m, self.velocity_sigma_m_s, self.attitude_sigma_rad,
                    self.position_quantum_m))

    @property
    def active(self) -> bool:
        return self.per_message_active or self.level.active


class StreamScheduler:
    """The active message-interval streams of one vehicle and when each is next due.

    ``senders`` maps every name of :data:`STREAMS` to its encoder (bound once). Streams are sent in
    the order they were first activated; an interval is at least ``1 / MAX_STREAM_HZ``. Vehicles are
    spread a little (``spread_s``, a millisecond per index) so they do not all send on one tick.
    """

    __slots__ = ("intervals", "next_due", "first_due", "_senders", "_spread_s")

    def __init__(self, senders: Mapping[str, Callable[[], None]], spread_s: float) -> None:
        self.intervals: dict[str, float] = {}  # name -> interval s (only active streams)
        self.next_due: dict[str, float] = {}
        self.first_due = 0.0  # the earliest of next_due: most ticks send no stream (callers test it)
        self._senders = senders
        self._spread_s = spread_s

    def set(self, name: str, interval_s: float, t: float) -> None:
        """Stream ``name`` every ``interval_s`` from ``t`` on (<= 0: stop it)."""
        if interval_s <= 0:
            self.intervals.pop(name, None)
            self.next_due.pop(name, None)
            return
        interval_s = max(interval_s, 1.0 / MAX_STREAM_HZ)
        self.intervals[name] = interval_s
        self.next_due[name] = due = t + self._spread_s % interval_s
        self.first_due = min(self.first_due, due)

    def interval(self, name: str) -> float:
        """The stream's interval in seconds (0: not streaming)."""
        return self.intervals.get(name, 0.0)

    def run(self, t: float) -> None:
        """Send every stream due at ``t`` (callers skip this while ``t + 1e-9 < first_due``)."""
        first = math.inf
        next_due, senders = self.next_due, self._senders
        for name, iv in self.intervals.items():
            due = next_due[name]
            if t + 1e-9 >= due:
                senders[name]()
                due += iv
                next_due[name] = due = due if due > t else t + iv
            first = min(first, due)
        self.first_due = first


class TelemetryEncoders:
    """The telemetry half of :class:`sim.autopilot.base.Autopilot` (a mixin; see the module docstring)."""

    # what the encoders read from the autopilot
    MAV_AUTOPILOT: int
    FLIGHT_SW_VERSION: int
    CAPABILITIES: int
    index: int
    mav: SimMAVLink
    fleet: Fleet
    origin: GeoOrigin
    home_ned: list[float]
    t: float
    state: VehicleState | None
    armed: bool
    in_air: bool
    phase: Phase
    ready_delay_s: float
    boot_unix_s: float
    battery: Battery
    streams: StreamScheduler
    _m_per_rad: tuple[float, float]

    if TYPE_CHECKING:  # and calls (the autopilot, the flavour, the flight behaviours provide them)
        def send(self, msg: m2.MAVLink_message) -> None: ...
        def heartbeat_fields(self) -> tuple[int, int, int]: ...
        def arming_refusal(self) -> str | None: ...

    def _init_telemetry(self, noise: TelemetryNoise | None, rng: np.random.Generator | None,
                        noise_seed: int | None, stream_on_boot: bool) -> None:
        nz = noise if noise is not None else TelemetryNoise()
        self.noise = nz if nz.per_message_active else None  # the per-message extras, if any
        self.rng = rng if rng is not None else np.random.default_rng(self.index)
        # the estimate's error (sim/estimator.py), seeded from the simulator's seed (the fleet's) + index
        level = nz.level
        seed = noise_seed if noise_seed is not None else getattr(self.fleet, "seed", 0)
        self.position_level = level
        self.position_error = PositionErrorModel(level, seed, self.index) if level.active else None
        self._hb_due = 0.0
        self._hb_now = True
        senders = {name: getattr(self, "send_" + name) for name in STREAMS}
        self.streams = StreamScheduler(senders, self.index * 0.001)
        if stream_on_boot:
            for name in BOOT_STREAMS:
                self.streams.set(name, 1.0 / STREAMS[name][1], self.t)

    # ------------------------------------------------------------------ timing
    @property
    def time_boot_ms(self) -> int:
        return int(self.t * 1000.0) & 0xFFFFFFFF

    def heartbeat_now(self) -> None:
        """Send a HEARTBEAT on the next tick (a mode or arming change)."""
        self._hb_now = True

    def _telemetry(self) -> None:
        """The per-tick send: the 1 Hz HEARTBEAT (or an early one) and the streams that are due."""
        t = self.t
        if self._hb_now or t >= self._hb_due:
            self.send_heartbeat()
            self._hb_now = False
            self._hb_due = t + HEARTBEAT_INTERVAL_S
        sch = self.streams
        if t + 1e-9 >= sch.first_due:
            sch.run(t)

    def set_stream(self, name: str, interval_s: float) -> None:
        """Stream ``name`` (a key of :data:`STREAMS`) every ``interval_s`` from now (<= 0: stop)."""
        self.streams.set(name, interval_s, self.t)

    def one_shot_sender(self, mid: int) -> Callable[[], None] | None:
        """The encoder of message id ``mid`` for REQUEST_MESSAGE (None: not one we send)."""
        if mid == m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.send_autopilot_version
        if mid == m2.MAVLINK_MSG_ID_HEARTBEAT:
            return self.send_heartbeat
        name = STREAM_BY_ID.get(mid)
        if name is not None:
            sender: Callable[[], None] = getattr(self, "send_" + name)
            return sender
        return None

    # ------------------------------------------------------------------ the estimate
    def position_error_ned(self) -> list[float]:
        """The estimate's error now (N, E, D metres; reported = truth + this, before per-message extras)."""
        pe = self.position_error
        return pe.error_ned(self.t) if pe is not None else [0.0, 0.0, 0.0]

    def _reported(self) -> tuple[list[float], list[float], list[float]]:
        """(pos NED, vel NED, euler) as reported: the estimate (truth + the position error model of
        :mod:`sim.estimator`, a function of simulated time), then the optional per-message extras
        (white noise, quantization). Only telemetry goes through here: the vehicle's own controllers
        use the truth (``self.state``); velocities are the truth (plus the per-message extra)."""
        s = self.state
        assert s is not None
        pos, vel, eul = s.pos, s.vel, s.euler
        pe = self.position_error
        if pe is not None:
            e = pe.error_ned(self.t)
            pos = [pos[0] + e[0], pos[1] + e[1], pos[2] + e[2]]
        nz = self.noise
        if nz is None:
            return pos, vel, eul
        r = self.rng
        pos = [p + nz.position_sigma_m * e for p, e in zip(pos, r.standard_normal(3), strict=True)]
        if nz.position_quantum_m > 0:
            q = nz.position_quantum_m
            pos = [round(p / q) * q for p in pos]
        vel = [v + nz.velocity_sigma_m_s * e for v, e in zip(vel, r.standard_normal(3), strict=True)]
        eul = [a + nz.attitude_sigma_rad * e for a, e in zip(eul, r.standard_normal(3), strict=True)]
        eul[2] = wrap_pi(eul[2])
        return pos, vel, eul

    def _geo(self, pos_ned: list[float]) -> tuple[int, int, int, int]:
        """(lat e7, lon e7, alt AMSL mm, relative alt mm) of a world-NED position."""
        m, n_cos = self._m_per_rad
        lat = self.origin.latitude_deg + math.degrees(pos_ned[0] / m)
        lon = self.origin.longitude_deg + math.degrees(pos_ned[1] / n_cos)
        alt = self.origin.altitude_m - pos_ned[2]
        return (int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0)),
                int(round((self.home_ned[2] - pos_ned[2]) * 1000.0)))

    def gps_ok(self) -> bool:
        return self.t >= 0.5 * self.ready_delay_s

    def prearm_ok(self) -> bool:
        return self.arming_refusal() is None or self.armed

    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state (a :class:`~sim.autopilot.land_detector.LandedState`)."""
        return landed_state(self.in_air, self.phase)

    def _battery(self) -> tuple[float, float, int]:
        """(voltage V, current A, remaining %) now."""
        if self.armed:
            assert self.state is not None
            return self.battery.reading(motor_current_a(self.state.motor_mean_rad_s))
        return self.battery.reading(IDLE_CURRENT_A)

    # ------------------------------------------------------------------ the encoders
    def send_heartbeat(self) -> None:
        base, custom, status = self.heartbeat_fields()
        self.send(self.mav.heartbeat_encode(m2.MAV_TYPE_QUADROTOR, self.MAV_AUTOPILOT, base, custom, status))

    def send_ATTITUDE(self) -> None:
        s = self.state
        assert s is not None
        _, _, e = self._reported()
        r = s.rates
        self.send(self.mav.attitude_encode(self.time_boot_ms, e[0], e[1], e[2], r[0], r[1], r[2]))

    def send_ATTITUDE_QUATERNION(self) -> None:
        s = self.state
        assert s is not None
        q, r = s.quat, s.rates
        self.send(self.mav.attitude_quaternion_encode(self.time_boot_ms, q[0], q[1], q[2], q[3],
                                                      r[0], r[1], r[2]))

    def send_LOCAL_POSITION_NED(self) -> None:
        p, v, _ = self._reported()
        h = self.home_ned
        self.send(self.mav.local_position_ned_encode(self.time_boot_ms, p[0] - h[0], p[1] - h[1],
                                                     p[2] - h[2], v[0], v[1], v[2]))

    def send_GLOBAL_POSITION_INT(self) -> None:
        p, v, e = self._reported()
        lat, lon, alt, rel = self._geo(p)
        hdg = int(round(math.degrees(e[2]) * 100.0)) % 36000
        cm = lambda x: max(-32768, min(32767, int(round(x * 100.0))))  # noqa: E731
        self.send(self.mav.global_position_int_encode(self.time_boot_ms, lat, lon, alt, rel, cm(v[0]),
                                                      cm(v[1]), cm(v[2]), hdg))

    def send_GPS_RAW_INT(self) -> None:
        # Position: the same estimate as GLOBAL_POSITION_INT (one error model for GPS and EKF). eph / epv
        # are HDOP / VDOP x 100 (unitless, satellite geometry) as both ArduPilot (AP_GPS) and PX4 (the
        # GPS_RAW_INT stream) send them; the accuracy goes in h_acc / v_acc (mm, 1 sigma), from the
        # position error level (the "none" level keeps the 300 / 500 mm it always claimed).
        p, v, _ = self._reported()
        lat, lon, alt, _ = self._geo(p)
        fix = 3 if self.gps_ok() else 0
        gs = math.hypot(v[0], v[1])
        cog = int(round(math.degrees(math.atan2(v[1], v[0])) * 100.0)) % 36000 if gs > 0.2 else 65535
        lv = self.position_level
        h_acc, v_acc = int(round(lv.reported_h_acc_m * 1000.0)), int(round(lv.reported_v_acc_m * 1000.0))
        self.send(self.mav.gps_raw_int_encode(int(self.t * 1e6), fix, lat, lon, alt, 80, 120,
                                              int(round(gs * 100.0)), cog, 14 if fix else 0,
                                              alt, h_acc, v_acc, 100, 0, 0))

    def send_VFR_HUD(self) -> None:
        p, v, e = self._reported()
        gs = math.hypot(v[0], v[1])
        hdg = int(round(math.degrees(e[2]))) % 360
        thr = int(round(100.0 * float(self.fleet.thrust_cmd_n[self.index]) / self.fleet.params.max_thrust_n))
        alt = self.origin.altitude_m - p[2]
        self.send(self.mav.vfr_hud_encode(gs, gs, hdg, max(0, min(100, thr)), alt, -v[2]))

    def send_SYS_STATUS(self) -> None:
        ready = self.t >= self.ready_delay_s
        health = SENSORS_PRESENT
        if not ready:
            health &= ~(m2.MAV_SYS_STATUS_AHRS | m2.MAV_SYS_STATUS_SENSOR_GPS)
        if not self.prearm_ok():
            health &= ~m2.MAV_SYS_STATUS_PREARM_CHECK
        volt, cur, rem = self._battery()
        self.send(self.mav.sys_status_encode(SENSORS_PRESENT, SENSORS_PRESENT, health, 100,
                                             int(volt * 1000), int(cur * 100), rem, 0, 0, 0, 0, 0, 0))

    def send_BATTERY_STATUS(self) -> None:
        volt, cur, rem = self._battery()
        cell = int(volt * 1000 / BATTERY_CELLS)
        cells = [cell] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
        self.send(self.mav.battery_status_encode(0, m2.MAV_BATTERY_FUNCTION_ALL, m2.MAV_BATTERY_TYPE_LIPO,
                                                 32767, cells, int(cur * 100), int(self.battery.energy_mah),
                                                 -1, rem))

    def send_EXTENDED_SYS_STATE(self) -> None:
        self.send(self.mav.extended_sys_state_encode(m2.MAV_VTOL_STATE_UNDEFINED, self.landed_state()))

    def send_SYSTEM_TIME(self) -> None:
        unix_us = int((self.boot_unix_s + self.t) * 1e6)
        self.send(self.mav.system_time_encode(unix_us, self.time_boot_ms))

    def send_HOME_POSITION(self) -> None:
        lat, lon, alt, _ = self._geo(self.home_ned)
        self.send(self.mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                0.0, 0.0, 0.0, int(self.t * 1e6)))

    def send_autopilot_version(self) -> None:
        uid = 0x5349_4D00_0000_0000 | self.index
        self.send(self.mav.autopilot_version_encode(self.CAPABILITIES, self.FLIGHT_SW_VERSION, 0, 0, 0,
                                                    [0] * 8, [0] * 8, [0] * 8, 0, 0, uid))
