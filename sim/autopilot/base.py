"""What ArduPilot and PX4 have in common: MAVLink plumbing, telemetry, parameters, flight behaviours.

One :class:`Autopilot` per vehicle. The server calls :meth:`Autopilot.handle` for every decoded
message addressed to the vehicle and :meth:`Autopilot.update` after every physics chunk with a
:class:`VehicleState` snapshot; outgoing packets collect in an outbox the server drains.

All timers run on the simulated clock (``t_s``, seconds since boot); ``time_boot_ms`` in every
message is that clock. The autopilot talks to the vehicle model only through
:class:`sim.fleet.Fleet` modes and targets (world NED); frame work for MAVLink (the vehicle's own
local NED around its home, WGS-84 positions) happens here.

Handled messages: COMMAND_LONG / COMMAND_INT (one COMMAND_ACK each; UNSUPPORTED for unknown
commands), SET_MODE, SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, MANUAL_CONTROL, PARAM_REQUEST_LIST /
_READ / PARAM_SET, REQUEST_DATA_STREAM, MISSION_REQUEST_LIST / _CLEAR_ALL / _COUNT / _REQUEST(_INT)
(an empty store for mission, fence and rally), TIMESYNC, FILE_TRANSFER_PROTOCOL (always a NAK) and
SETUP_SIGNING. Commands: 400 arm/disarm (21196 forces), 176 mode, 22 takeoff, 21 land, 20 RTL, 511 /
510 message interval, 512 request message, 520 capabilities, 410 home. Anything addressed to another
system id, or to a component other than 0 or 1, is ignored. ArduCopter adds 115 CONDITION_YAW (GUIDED);
both take 192 DO_REPOSITION (ArduCopter: GUIDED, COMMAND_LONG altitude relative to home; PX4: Hold,
COMMAND_LONG altitude AMSL; COMMAND_INT by its frame).

The flight behaviours drive the position controller with a "carrot": a position target moved at
the commanded speed with velocity feed-forward, never more than ``CARROT_LEAD_M`` ahead of the
vehicle. Stick input, takeoff, landing and return-to-launch are all carrots, so stopping the
carrot is a position hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu, ned_to_enu
from sim.estimator import DEFAULT_POSITION_NOISE, PositionErrorLevel, PositionErrorModel, position_noise_level
from sim.fleet import Fleet, Mode
from sim.params_mav import ParamError, ParamTable
from sim.signing import SimMAVLink

m2 = mavlink2

CARROT_LEAD_M = 3.0  # the carrot waits when it gets this far ahead of the vehicle
MANUAL_ACCEL_M_S2 = 2.5  # stick commands ramp at this rate
CARROT_DECEL_M_S2 = 1.0  # the carrot brakes into its goal at this rate (no overshoot on arrival)
MAX_STREAM_HZ = 100.0  # one message per autopilot tick at most
BATTERY_CAPACITY_MAH = 5000.0
BATTERY_CELLS = 4
STATUSTEXT_LEN = 50
ABSURD_POSITION_M = 10_000.0  # setpoints further than this from home are refused
ABSURD_SPEED_M_S = 50.0
ABSURD_ACCEL_M_S2 = 50.0
ABSURD_YAW_RATE_RAD_S = 20.0
GROUND_BAND_M = 0.05  # the land detector's height band above the floor
HARD_IMPACT_M_S = 2.0  # touchdown faster than this is logged as a ground impact
AUTO_YAW_RATE_RAD_S = math.radians(60.0)  # how fast the nose turns into the direction of travel

# SET_POSITION_TARGET type_mask bits (POSITION_TARGET_TYPEMASK)
TM_POS = 0b111
TM_VEL = 0b111 << 3
TM_ACC = 0b111 << 6
TM_FORCE = 1 << 9
TM_YAW = 1 << 10
TM_YAW_RATE = 1 << 11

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


def int_param(v: float) -> int | None:
    """A command parameter as an int (None when it is NaN or infinite, which ``int()`` cannot take)."""
    return int(v) if math.isfinite(v) else None


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_to_ned(x: float, y: float, yaw: float) -> tuple[float, float]:
    """Rotate a horizontal (forward, right) vector by heading ``yaw`` into (north, east)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * x - s * y, s * x + c * y


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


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


@dataclass(frozen=True)
class TelemetryNoise:
    """What the vehicle reports against the truth (``SimServer(noise=...)``, ``formation sim``).

    ``position``: the estimator-like position error model of :mod:`sim.estimator`, a preset name
    (``"none"``, ``"rtk"``, ``"gps"``; default :data:`sim.estimator.DEFAULT_POSITION_NOISE`) or a
    :class:`sim.estimator.PositionErrorLevel`: per vehicle a Gauss-Markov wander plus white noise in
    simulated time, seeded from the simulator's seed and the vehicle index. Every reported position
    (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD altitude) is truth + that error;
    velocities stay truthful; the vehicle's own controllers keep using the truth.

    On top of it, the older per-message extras (``--gps-noise`` / ``--gps-quantum``): white noise on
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


class _Outbox:
    """File-like sink for pymavlink's ``MAVLink.send`` (which also advances the sequence number)."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, buf: bytes | bytearray) -> None:
        self.packets.append(bytes(buf))


@dataclass
class Carrot:
    """A moving position target: ``pos`` walks to ``goal`` at ``speed`` m/s (per axis group)."""

    pos: list[float]
    goal: list[float]
    speed_xy: float
    speed_z: float

    def advance(self, dt: float, vehicle_pos: list[float]) -> list[float]:
        """Move towards the goal; return the velocity feed-forward (NED)."""
        ff = [0.0, 0.0, 0.0]
        lead = math.dist(self.pos, vehicle_pos)
        if lead > CARROT_LEAD_M:
            return ff
        dx, dy = self.goal[0] - self.pos[0], self.goal[1] - self.pos[1]
        dxy = math.hypot(dx, dy)
        if dxy > 1e-9:
            v = min(self.speed_xy, math.sqrt(2.0 * CARROT_DECEL_M_S2 * dxy))  # slow down to stop on the goal
            step = min(v * dt, dxy)
            self.pos[0] += dx / dxy * step
            self.pos[1] += dy / dxy * step
            if step < dxy:
                ff[0], ff[1] = dx / dxy * v, dy / dxy * v
        dz = self.goal[2] - self.pos[2]
        if abs(dz) > 1e-9:
            v = min(self.speed_z, math.sqrt(2.0 * CARROT_DECEL_M_S2 * abs(dz)))
            step = min(v * dt, abs(dz))
            self.pos[2] += math.copysign(step, dz)
            if step < abs(dz):
                ff[2] = math.copysign(v, dz)
        return ff

    @property
    def arrived(self) -> bool:
        return self.pos == self.goal or math.dist(self.pos, self.goal) < 1e-6


@dataclass
class Setpoint:
    """A guided/offboard target, already converted to world NED at receipt."""

    kind: str  # "pos", "posvel", "vel", "acc"
    pos: list[float] | None
    vel: list[float] | None
    acc: list[float] | None
    yaw: float | None  # absolute heading rad, or None
    yaw_rate: float | None  # rad/s, or None
    t_rx: float


class Autopilot:
    """Common base; subclasses set the autopilot id, modes, parameters and quirks."""

    MAV_AUTOPILOT = m2.MAV_AUTOPILOT_GENERIC
    NAME = "generic"
    LAND_DETECT_S = 1.0
    FLIGHT_SW_VERSION = 0
    CAPABILITIES = 0

    def __init__(self, index: int, sysid: int, fleet: Fleet, home_ned: np.ndarray, origin: GeoOrigin,
                 params: ParamTable, emit: Callable[[int, str, Any], None], *, boot_unix_s: float,
                 ready_delay_s: float = 2.0, stream_on_boot: bool = True,
                 noise: TelemetryNoise | None = None, rng: np.random.Generator | None = None,
                 noise_seed: int | None = None) -> None:
        self.index = index
        self.fleet = fleet
        self.home_ned = [float(v) for v in home_ned]
        self.origin = origin
        self.params = params
        self._emit = emit
        self.boot_unix_s = boot_unix_s
        self.ready_delay_s = ready_delay_s
        nz = noise if noise is not None else TelemetryNoise()
        self.noise = nz if nz.per_message_active else None  # the per-message extras, if any
        self.rng = rng if rng is not None else np.random.default_rng(index)
        # the estimate's error (sim/estimator.py), seeded from the simulator's seed (the fleet's) + index
        level = nz.level
        seed = noise_seed if noise_seed is not None else getattr(fleet, "seed", 0)
        self.position_level = level
        self.position_error = PositionErrorModel(level, seed, index) if level.active else None
        self.outbox = _Outbox()
        self.mav = SimMAVLink(self.outbox, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        home_enu = ned_to_enu(np.asarray(self.home_ned))
        self.home_geo = [float(v) for v in enu_to_geodetic(home_enu, origin)]
        self.home_enu = [float(v) for v in home_enu]
        self._m_per_rad = origin.radii_m()

        self.t = 0.0
        self.state: VehicleState | None = None
        self.armed = False
        self.mode = 0
        self.in_air = False
        self._ground_since: float | None = 0.0
        self._air_since: float | None = None
        self.arm_time = -1.0
        self.landed_time = -1.0
        self.behaviour = "ground"  # ground | hold | carrot | setpoint | manual_vel | manual_att | idle_air
        self.carrot: Carrot | None = None
        self.carrot_yaw: float | None = None
        self.phase = ""  # sub-state of takeoff / land / rtl
        self.phase_t = 0.0
        self.setpoint: Setpoint | None = None
        self.manual: tuple[float, float, float, float] | None = None  # x, y, z, r normalized
        self.manual_t = -1e9
        self._man_vel = [0.0, 0.0, 0.0]
        self.counters = {"setpoints": 0, "setpoints_refused": 0, "setpoints_dropped": 0, "commands": 0,
                         "unsupported_commands": 0, "commands_refused": 0, "not_for_me": 0,
                         "manual_dropped": 0, "param_set_refused": 0}
        self.rc_sticks: tuple[float, float, float, float] | None = None  # a pilot's RC (mode faults)
        self._last_refusal_text_t = -1e9
        self._fleet_mode: Mode | None = None
        self._fleet_targets: dict[str, Any] | None = None
        self._hb_due = 0.0
        self._hb_now = True
        self.streams: dict[str, float] = {}  # name -> interval s (only active streams)
        self._next_due: dict[str, float] = {}
        self._first_due = 0.0  # the earliest of _next_due: most chunks send no stream
        if stream_on_boot:
            for name in BOOT_STREAMS:
                self._set_stream(name, 1.0 / STREAMS[name][1])
        self.energy_mah = 0.0
        self._statustext_id = 0
        self._init_mode()

    # ------------------------------------------------------------------ subclass hooks
    def _init_mode(self) -> None:
        raise NotImplementedError

    def heartbeat_fields(self) -> tuple[int, int, int]:
        """(base_mode, custom_mode, system_status)."""
        raise NotImplementedError

    def _tick_mode(self, dt: float) -> None:
        """Mode logic after the common checks (timeouts, failsafes)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ identity
    @property
    def sysid(self) -> int:
        return self.mav.srcSystem

    def set_sysid(self, sysid: int) -> None:
        self.mav.srcSystem = int(sysid)

    def event(self, kind: str, detail: Any = None) -> None:
        self._emit(self.index, kind, detail)

    def drain(self) -> list[bytes]:
        p = self.outbox.packets
        self.outbox.packets = []
        return p

    # ------------------------------------------------------------------ sending helpers
    @property
    def time_boot_ms(self) -> int:
        return int(self.t * 1000.0) & 0xFFFFFFFF

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def statustext(self, text: str, severity: int = m2.MAV_SEVERITY_WARNING) -> None:
        """STATUSTEXT, split into 50-character chunks with an id when longer (MAVLink 2)."""
        data = text.encode("ascii", errors="replace")
        if len(data) <= STATUSTEXT_LEN:
            self.send(self.mav.statustext_encode(severity, data))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[k:k + STATUSTEXT_LEN] for k in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            self.send(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq))

    def refuse(self, kind: str, text: str, severity: int = m2.MAV_SEVERITY_WARNING) -> None:
        """A refused request: STATUSTEXT + event."""
        self.statustext(text, severity)
        self.event("refused", {"what": kind, "reason": text})

    def ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        if result != m2.MAV_RESULT_ACCEPTED:
            self.counters["commands_refused"] += 1
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def heartbeat_now(self) -> None:
        self._hb_now = True

    # ------------------------------------------------------------------ fleet helpers
    def _fleet(self, mode: Mode, **targets: Any) -> None:
        # a hovering vehicle asks for the same targets every tick: skip the identical writes
        if targets and (targets != self._fleet_targets or mode != self._fleet_mode):
            self.fleet.set_target(self.index, **targets)
            self._fleet_targets = {k: list(v) if isinstance(v, list) else v for k, v in targets.items()}
        if mode != self._fleet_mode:
            self.fleet.set_mode(self.index, mode)
            self._fleet_mode = mode

    def _fleet_hold(self) -> None:
        self.fleet.hold(self.index)
        self._fleet_mode = Mode.POSITION
        self._fleet_targets = None

    @property
    def pos(self) -> list[float]:
        assert self.state is not None
        return self.state.pos

    @property
    def yaw(self) -> float:
        assert self.state is not None
        return self.state.euler[2]

    def height_m(self) -> float:
        """Height above home (positive up)."""
        return self.home_ned[2] - self.pos[2]

    # ------------------------------------------------------------------ behaviours
    def go_ground(self) -> None:
        self.behaviour = "ground"
        self.carrot = None
        self._apply_ground()

    def _apply_ground(self) -> None:
        self._fleet(Mode.IDLE if self.armed else Mode.OFF)

    def go_hold(self) -> None:
        """Brake to a stop and hold position and heading (a real autopilot's loiter/hold)."""
        self.carrot = None
        self.setpoint = None
        if not self.in_air:
            self.go_ground()
            return
        self.behaviour = "hold"
        self._fleet_hold()

    def go_carrot(self, goal: list[float], speed_xy: float, speed_z: float, phase: str,
                  start: list[float] | None = None) -> None:
        start = list(start if start is not None else self.pos)
        self.carrot = Carrot(start, list(goal), speed_xy, speed_z)
        self.carrot_yaw = self.yaw
        self.behaviour = "carrot"
        self.phase = phase
        self.phase_t = self.t

    def _run_carrot(self, dt: float) -> None:
        c = self.carrot
        assert c is not None
        ff = c.advance(dt, self.pos)
        self._fleet(Mode.POSITION, pos_ned=c.pos, vel_ned=ff, yaw_rad=self.carrot_yaw)

    # ------------------------------------------------------------------ message handling
    def handle(self, msg: Any) -> None:
        """One decoded message from the link (already known to come from another system)."""
        name = msg.get_type()
        fn = getattr(self, "on_" + name, None)
        if fn is not None:
            fn(msg, (msg.get_srcSystem(), msg.get_srcComponent()))

    def for_me(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid) or not (target_component is None or target_component in (0, 1)):
            self.counters["not_for_me"] += 1
            return False
        return True

    def on_COMMAND_LONG(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg.command, p, src, None)

    def on_COMMAND_INT(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(msg.command, p, src, msg.frame)

    def _command(self, command: int, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        self.counters["commands"] += 1
        fn = self.COMMANDS.get(command)
        if fn is None:
            self.counters["unsupported_commands"] += 1
            self.ack(command, m2.MAV_RESULT_UNSUPPORTED, src)
            return
        result = fn(self, p, src, frame)
        if result is not None:  # None: the handler acked itself (to order the ACK before a reply)
            self.ack(command, result, src)

    # commands shared by both autopilots -------------------------------------------------
    def cmd_arm(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        force = abs(p[1] - 21196.0) < 0.5
        if p[0] >= 0.5:
            if self.armed:
                return m2.MAV_RESULT_ACCEPTED
            reason = None if force else self.arming_refusal()
            if reason is not None:
                self.refuse("arm", reason, m2.MAV_SEVERITY_CRITICAL)
                return self.REFUSED_RESULT
            self.arm()
            return m2.MAV_RESULT_ACCEPTED
        if not self.armed:
            return m2.MAV_RESULT_ACCEPTED
        if self.in_air and not force:
            self.refuse("disarm", self.DISARM_IN_AIR_TEXT)
            return self.REFUSED_RESULT
        self.disarm("command" if not force else "forced")
        return m2.MAV_RESULT_ACCEPTED

    REFUSED_RESULT = m2.MAV_RESULT_FAILED
    DISARM_IN_AIR_TEXT = "Disarm refused: vehicle in the air (force with 21196)"

    def arming_refusal(self) -> str | None:
        """Why arming is unsafe now (None: it is safe)."""
        s = self.state
        if s is None or self.t < self.ready_delay_s:
            return self.TEXT_NOT_READY
        if not s.landed or self.in_air:
            return self.TEXT_NOT_LANDED
        if max(abs(s.euler[0]), abs(s.euler[1])) > math.radians(25.0):
            return self.TEXT_NOT_LEVEL
        return self.mode_arming_refusal()

    TEXT_NOT_READY = "PreArm: EKF not ready, waiting for position"
    TEXT_NOT_LANDED = "Arm: vehicle not landed"
    TEXT_NOT_LEVEL = "Arm: vehicle not level"

    def mode_arming_refusal(self) -> str | None:
        return None

    def arm(self) -> None:
        self.armed = True
        self.arm_time = self.t
        self.landed_time = -1.0
        self.heartbeat_now()
        self.event("armed", {"mode": self.mode_name(self.mode)})
        if self.behaviour == "ground":
            self._apply_ground()
        self.on_armed()

    def on_armed(self) -> None:
        pass

    def disarm(self, why: str) -> None:
        self.armed = False
        self.setpoint = None
        self.carrot = None
        self.behaviour = "ground"
        self._fleet(Mode.OFF)
        self.heartbeat_now()
        self.event("disarmed", {"reason": why, "in_air": self.in_air})

    def mode_name(self, mode: int) -> str:
        return str(mode)

    def cmd_set_message_interval(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        mid = int_param(p[0])
        name = STREAM_BY_ID.get(mid)
        if name is None or not _finite(p[1]):
            return m2.MAV_RESULT_UNSUPPORTED if name is None else m2.MAV_RESULT_DENIED
        us = p[1]
        if us < -0.5:
            self._set_stream(name, 0.0)
        elif us < 0.5:
            rate = STREAMS[name][1]
            self._set_stream(name, 1.0 / rate if rate > 0 else 0.0)
        else:
            self._set_stream(name, us * 1e-6)
        return m2.MAV_RESULT_ACCEPTED

    def cmd_get_message_interval(self, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        mid = int_param(p[0])
        name = STREAM_BY_ID.get(mid)
        if mid == m2.MAVLINK_MSG_ID_HEARTBEAT:
            interval = 1_000_000
        elif name is None:
            self.ack(m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_RESULT_UNSUPPORTED, src)
            return None
        else:
            iv = self.streams.get(name, 0.0)
            interval = int(round(iv * 1e6)) if iv > 0 else -1
        self.ack(m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_RESULT_ACCEPTED, src)
        self.send(self.mav.message_interval_encode(mid, interval))
        return None

    def cmd_request_message(self, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        mid = int(p[0]) if _finite(p[0]) else -1
        sender = self._one_shot(mid, src)
        if sender is None:
            self.ack(m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_RESULT_UNSUPPORTED, src)
            return None
        self.ack(m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_RESULT_ACCEPTED, src)
        sender()
        return None

    def _one_shot(self, mid: int, src: tuple[int, int]) -> Callable[[], None] | None:
        if mid == m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.send_autopilot_version
        if mid == m2.MAVLINK_MSG_ID_HEARTBEAT:
            return self.send_heartbeat
        name = STREAM_BY_ID.get(mid)
        if name is not None:
            return getattr(self, "send_" + name)
        return None

    def cmd_autopilot_capabilities(self, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        self.ack(m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, m2.MAV_RESULT_ACCEPTED, src)
        if p[0] >= 0.5:
            self.send_autopilot_version()
        return None

    def cmd_get_home(self, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        self.ack(m2.MAV_CMD_GET_HOME_POSITION, m2.MAV_RESULT_ACCEPTED, src)
        self.send_HOME_POSITION()
        return None

    # telemetry rates ----------------------------------------------------------------------
    def _set_stream(self, name: str, interval_s: float) -> None:
        if interval_s <= 0:
            self.streams.pop(name, None)
            self._next_due.pop(name, None)
            return
        interval_s = max(interval_s, 1.0 / MAX_STREAM_HZ)
        self.streams[name] = interval_s
        self._next_due[name] = due = self.t + (self.index * 0.001) % interval_s  # spread vehicles a little
        self._first_due = min(self._first_due, due)

    def on_REQUEST_DATA_STREAM(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        sid = msg.req_stream_id
        names: tuple[str, ...]
        if sid == m2.MAV_DATA_STREAM_ALL:
            names = tuple(n for g in DATA_STREAM_GROUPS.values() for n in g)
        else:
            names = DATA_STREAM_GROUPS.get(sid, ())
        rate = msg.req_message_rate
        for n in names:
            self._set_stream(n, 1.0 / rate if msg.start_stop and rate > 0 else 0.0)

    # parameters ---------------------------------------------------------------------------
    def send_param(self, name: str) -> None:
        t = self.params
        self.send(self.mav.param_value_encode(name.encode(), t.encode(name), t.spec(name).mav_type, t.count,
                                              t.index(name)))

    def on_PARAM_REQUEST_LIST(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        for name in self.params.names:
            self.send_param(name)

    def on_PARAM_REQUEST_READ(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        try:
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index)
            else:
                name = msg.param_id
                self.params.index(name)
        except ParamError as exc:
            self.statustext(f"Param read: {exc}", m2.MAV_SEVERITY_WARNING)
            return
        self.send_param(name)

    def on_PARAM_SET(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        name = msg.param_id
        if name not in self.params:
            self.counters["param_set_refused"] += 1
            self.refuse("param_set", f"Param set: unknown parameter {name}")
            return
        try:
            value = self.params.decode(name, msg.param_value, msg.param_type)
            changed = self.params.set(name, value)
        except ParamError as exc:
            self.counters["param_set_refused"] += 1
            self.refuse("param_set", f"Param set refused: {exc}")
            self.send_param(name)  # the unchanged value: the setter sees it did not take
            return
        for n in changed or [name]:
            self.send_param(n)  # before a system-id change takes effect: the setter hears the old id
        self.on_param_changed(name)
        if changed:
            self.event("param_set", {"name": name, "value": self.params.get(name)})

    def on_param_changed(self, name: str) -> None:
        pass

    # missions: an empty store for mission, fence and rally -----------------------------------
    def on_MISSION_REQUEST_LIST(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        self.send(self.mav.mission_count_encode(src[0], src[1], 0, msg.mission_type))

    def on_MISSION_CLEAR_ALL(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        self.send(self.mav.mission_ack_encode(src[0], src[1], m2.MAV_MISSION_ACCEPTED, msg.mission_type))

    def on_MISSION_COUNT(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        if msg.count == 0:
            result = m2.MAV_MISSION_ACCEPTED
        else:
            result = m2.MAV_MISSION_UNSUPPORTED
            self.refuse("mission_upload", "Mission upload not supported by the simulator")
        self.send(self.mav.mission_ack_encode(src[0], src[1], result, msg.mission_type))

    def _mission_bad_seq(self, msg: Any, src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        self.send(self.mav.mission_ack_encode(src[0], src[1], m2.MAV_MISSION_INVALID_SEQUENCE,
                                              getattr(msg, "mission_type", 0)))

    on_MISSION_REQUEST_INT = _mission_bad_seq
    on_MISSION_REQUEST = _mission_bad_seq

    # timesync, FTP ----------------------------------------------------------------------------
    def on_TIMESYNC(self, msg: Any, src: tuple[int, int]) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(self.t * 1e9), msg.ts1))

    def on_FILE_TRANSFER_PROTOCOL(self, msg: Any, src: tuple[int, int]) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        req = bytes(msg.payload)
        seq = int.from_bytes(req[0:2], "little")
        # NAK (opcode 129) for whatever was asked, error 1 = Fail: FTP is not supported here
        nak = bytearray(251)
        nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        nak[2] = req[2] if len(req) > 2 else 0
        nak[3] = 129
        nak[4] = 1
        nak[5] = req[3] if len(req) > 3 else 0
        nak[12] = 1
        self.send(self.mav.file_transfer_protocol_encode(0, src[0], src[1], list(nak)))

    # signing (MAVLink 2) -----------------------------------------------------------------------
    def on_SETUP_SIGNING(self, msg: Any, src: tuple[int, int]) -> None:
        """Install (or, with an all-zero key, remove) the link's secret key.

        While a key is set, outgoing packets are signed and unsigned or badly signed incoming
        packets are dropped (only RADIO_STATUS passes), as ArduPilot does on a network port:
        telemetry keeps flowing, commands from an unsigned ground station are ignored.
        """
        if not self.for_me(msg.target_system, msg.target_component):
            return
        if self.armed and self.SIGNING_LOCKED_WHEN_ARMED:
            self.refuse("signing", "Signing: key change refused while armed")
            return
        key = bytes(msg.secret_key)
        sg = self.mav.signing
        if not any(key):
            self.mav.disable_signing()
            self.event("signing", {"enabled": False, "by": "SETUP_SIGNING"})
            return
        self.mav.enable_signing(key)
        sg.timestamp = max(sg.timestamp, int(msg.initial_timestamp))
        self.event("signing", {"enabled": True, "by": "SETUP_SIGNING"})

    SIGNING_LOCKED_WHEN_ARMED = False

    # manual control ---------------------------------------------------------------------------
    def on_MANUAL_CONTROL(self, msg: Any, src: tuple[int, int]) -> None:
        if msg.target != self.sysid or src[0] != self.gcs_sysid():
            self.counters["manual_dropped"] += 1
            return
        if not _finite(msg.x, msg.y, msg.z, msg.r):
            self.counters["manual_dropped"] += 1
            return
        self.accept_manual(msg.x, msg.y, msg.z, msg.r)

    def accept_manual(self, x: float, y: float, z: float, r: float) -> None:
        clip = lambda v: max(-1.0, min(1.0, v / 1000.0))  # noqa: E731
        self.manual = (clip(x), clip(y), max(0.0, min(1.0, z / 1000.0)), clip(r))
        self.manual_t = self.t

    def gcs_sysid(self) -> int:
        return 255

    # setpoints ----------------------------------------------------------------------------------
    def _refuse_setpoint(self, why: str) -> None:
        self.counters["setpoints_refused"] += 1
        # a refused stream would flood the link and the events file: one text + event a second at most
        # (the counter has them all)
        if self.t - self._last_refusal_text_t >= 1.0:
            self._last_refusal_text_t = self.t
            self.refuse("setpoint", f"Setpoint refused: {why}")

    def _check_setpoint(self, pos: list[float] | None, vel: list[float] | None, acc: list[float] | None,
                        yaw: float | None, yaw_rate: float | None) -> str | None:
        for label, v in (("position", pos), ("velocity", vel), ("acceleration", acc)):
            if v is not None and not _finite(*v):
                return f"non-finite {label}"
        for label, v in (("yaw", yaw), ("yaw rate", yaw_rate)):
            if v is not None and not math.isfinite(v):
                return f"non-finite {label}"
        if pos is not None and math.dist(pos, self.home_ned) > ABSURD_POSITION_M:
            return f"position more than {ABSURD_POSITION_M:.0f} m from home"
        if vel is not None and math.hypot(*vel) > ABSURD_SPEED_M_S:
            return f"speed above {ABSURD_SPEED_M_S:.0f} m/s"
        if acc is not None and math.hypot(*acc) > ABSURD_ACCEL_M_S2:
            return f"acceleration above {ABSURD_ACCEL_M_S2:.0f} m/s^2"
        if yaw_rate is not None and abs(yaw_rate) > ABSURD_YAW_RATE_RAD_S:
            return f"yaw rate above {ABSURD_YAW_RATE_RAD_S:.0f} rad/s"
        return None

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> list[float]:
        enu = geodetic_to_enu(np.array([lat_deg, lon_deg, alt_amsl_m]), self.origin)
        return [float(enu[1]), float(enu[0]), float(-enu[2])]

    # ------------------------------------------------------------------ the per-chunk update
    def update(self, state: VehicleState) -> None:
        dt = max(0.0, state.t_s - self.t)
        self.t = state.t_s
        self.state = state
        self._track_ground(state)
        if self.armed:
            self.energy_mah += self._current_a() * dt / 3.6
        self._tick_mode(dt)
        self._telemetry()

    def _track_ground(self, s: VehicleState) -> None:
        # a land detector, not the contact flag alone: within 5 cm of the floor and slow counts as on
        # the ground (the physics' contact flag can flicker while motors press on the floor)
        near_floor = self.fleet.ground_down_m - s.pos[2] < GROUND_BAND_M and math.hypot(*s.vel) < 0.3
        if not (s.landed or near_floor):
            self._ground_since = None
            if not self.in_air and self.armed:
                if self._air_since is None:
                    self._air_since = self.t
                self.in_air = True
                self.event("airborne", {"height_m": round(self.height_m(), 3)})
            return
        self._air_since = None
        if self._ground_since is None:
            self._ground_since = self.t
            speed = self.touchdown_speed()
            if speed > HARD_IMPACT_M_S:
                self.event("ground_impact", {"speed_m_s": round(speed, 2), "armed": self.armed})
        if self.in_air and self.t - self._ground_since >= self.LAND_DETECT_S:
            self.in_air = False
            self.landed_time = self.t
            self.event("landed", {"mode": self.mode_name(self.mode)})
            self.on_landed()

    def on_landed(self) -> None:
        pass

    def touchdown_speed(self) -> float:
        return float(self.fleet.touchdown_speed_m_s[self.index])

    def _current_a(self) -> float:
        assert self.state is not None
        hover = 485.0
        ratio = self.state.motor_mean_rad_s / hover
        return 0.5 + 14.0 * ratio * ratio

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self) -> None:
        t = self.t
        if self._hb_now or t >= self._hb_due:
            self.send_heartbeat()
            self._hb_now = False
            self._hb_due = t + 1.0
        if t + 1e-9 < self._first_due:
            return
        first = math.inf
        for name, iv in self.streams.items():
            due = self._next_due[name]
            if t + 1e-9 >= due:
                getattr(self, "send_" + name)()
                due += iv
                self._next_due[name] = due = due if due > t else t + iv
            first = min(first, due)
        self._first_due = first

    def send_heartbeat(self) -> None:
        base, custom, status = self.heartbeat_fields()
        self.send(self.mav.heartbeat_encode(m2.MAV_TYPE_QUADROTOR, self.MAV_AUTOPILOT, base, custom, status))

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

    def gps_ok(self) -> bool:
        return self.t >= 0.5 * self.ready_delay_s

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

    def prearm_ok(self) -> bool:
        return self.arming_refusal() is None or self.armed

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

    def _battery(self) -> tuple[float, float, int]:
        frac = max(0.0, 1.0 - self.energy_mah / BATTERY_CAPACITY_MAH)
        cur = self._current_a() if self.armed else 0.3
        volt = BATTERY_CELLS * (3.5 + 0.7 * frac) - 0.01 * cur
        return volt, cur, int(round(100 * frac))

    def send_BATTERY_STATUS(self) -> None:
        volt, cur, rem = self._battery()
        cell = int(volt * 1000 / BATTERY_CELLS)
        cells = [cell] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
        self.send(self.mav.battery_status_encode(0, m2.MAV_BATTERY_FUNCTION_ALL, m2.MAV_BATTERY_TYPE_LIPO,
                                                 32767, cells, int(cur * 100), int(self.energy_mah), -1, rem))

    def landed_state(self) -> int:
        if not self.in_air:
            return m2.MAV_LANDED_STATE_ON_GROUND
        if self.phase == "takeoff":
            return m2.MAV_LANDED_STATE_TAKEOFF
        if self.phase == "land":
            return m2.MAV_LANDED_STATE_LANDING
        return m2.MAV_LANDED_STATE_IN_AIR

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

    # ------------------------------------------------------------------ flight behaviours (shared)
    def land_speed_m_s(self, height_m: float) -> float:
        raise NotImplementedError

    def rtl_profile(self) -> tuple[float, float, float, float]:
        """(return height m, climb m/s, horizontal speed m/s, hover before landing s)."""
        raise NotImplementedError

    def start_takeoff(self, height_above_ground_m: float, climb_m_s: float) -> None:
        p = self.pos
        goal = [p[0], p[1], p[2] - height_above_ground_m] if not self.in_air else \
            [p[0], p[1], self.home_ned[2] - height_above_ground_m]
        self.setpoint = None
        self.go_carrot(goal, 0.0, climb_m_s, "takeoff")
        self.event("takeoff", {"height_m": round(height_above_ground_m, 3)})

    def start_land(self) -> None:
        if not self.in_air:
            self.go_ground()
            return
        p = self.pos
        goal = [p[0], p[1], self.fleet.ground_down_m + 1.0]  # below the floor: keeps pressing on touchdown
        self.setpoint = None
        self.go_carrot(goal, 0.0, self.land_speed_m_s(self.height_m()), "land")
        self.carrot.pos = list(p)

    def start_rtl(self) -> None:
        if not self.in_air:
            self.go_ground()
            return
        alt, climb, _, _ = self.rtl_profile()
        p = self.pos
        z = min(p[2], self.home_ned[2] - alt)
        self.setpoint = None
        self.go_carrot([p[0], p[1], z], 0.0, climb, "rtl_climb")

    def _tick_carrot(self, dt: float) -> None:
        c = self.carrot
        assert c is not None
        ph = self.phase
        if ph == "land":
            c.speed_z = self.land_speed_m_s(self.height_m())
        self._run_carrot(dt)
        if ph == "takeoff":
            if c.arrived and abs(self.pos[2] - c.goal[2]) < 0.1:
                self.phase = "hover"
                self.event("takeoff_complete", {"height_m": round(self.height_m(), 3)})
                self.on_takeoff_complete()
        elif ph == "rtl_climb" and c.arrived:
            _, _, speed, _ = self.rtl_profile()
            c.goal = [self.home_ned[0], self.home_ned[1], c.goal[2]]
            c.speed_xy = speed
            self.phase, self.phase_t = "rtl_return", self.t
        elif ph == "rtl_return" and c.arrived:
            self.phase, self.phase_t = "rtl_loiter", self.t
        elif ph == "rtl_loiter" and self.t - self.phase_t >= self.rtl_profile()[3]:
            self.start_land()

    def on_takeoff_complete(self) -> None:
        pass

    def reposition_goal(self, p: list[float], frame: int | None,
                        relative_alt_default: bool) -> list[float] | None:
        """World-NED goal of a DO_REPOSITION (None: not finite). NaN lat/lon/alt keep the current value.

        COMMAND_INT carries lat/lon as 1e7 integers and names its frame; COMMAND_LONG carries degrees
        and its altitude is relative to home when ``relative_alt_default`` (ArduPilot) else AMSL (PX4).
        """
        here = self.pos
        lat, lon, alt = p[4], p[5], p[6]
        if frame is not None:
            lat, lon = lat * 1e-7, lon * 1e-7
            relative = frame in (m2.MAV_FRAME_GLOBAL_RELATIVE_ALT, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        else:
            relative = relative_alt_default
        cur_lat, cur_lon, cur_alt, cur_rel = self._geo(here)
        lat = cur_lat * 1e-7 if math.isnan(lat) else lat
        lon = cur_lon * 1e-7 if math.isnan(lon) else lon
        if math.isnan(alt):
            alt_amsl = cur_alt / 1000.0
        else:
            alt_amsl = alt + self.home_geo[2] if relative else alt
        if not _finite(lat, lon, alt_amsl) or abs(lat) > 90 or abs(lon) > 180:
            return None
        goal = self.geodetic_to_ned(lat, lon, alt_amsl)
        if math.dist(goal, self.home_ned) > ABSURD_POSITION_M:
            return None
        return goal

    # stick input -------------------------------------------------------------------------------
    def sticks(self) -> tuple[float, float, float, float]:
        """(x, y, throttle 0..1, r); with no pilot input: centred sticks, throttle low (as SITL's RC),
        or the RC of a pilot who took over (``rc_sticks``, set by a scripted mode fault)."""
        if self.manual is not None:
            return self.manual
        return self.rc_sticks if self.rc_sticks is not None else (0.0, 0.0, 0.0, 0.0)

    # pilot take-over (scripted mode faults) ----------------------------------------------------
    def mode_number(self, name: str) -> int | None:
        """custom_mode of a mode name (None: no such mode here)."""
        return None

    def pilot_set_mode(self, name: str) -> str | None:
        """A pilot flips the mode switch on an RC transmitter, sticks centred (throttle mid):
        the autopilot's own mode rules apply; returns the refusal text or None."""
        mode = self.mode_number(name)
        if mode is None:
            return f"unknown mode {name}"
        self.rc_sticks = (0.0, 0.0, 0.5, 0.0)
        why = self.set_mode(mode)
        if why is None:
            self.heartbeat_now()
        return why

    def set_mode(self, mode: int) -> str | None:
        raise NotImplementedError

    def climb_from_throttle(self, thr: float, up_m_s: float, down_m_s: float) -> float:
        d = thr - 0.5
        dz = 0.1
        if abs(d) <= dz:
            return 0.0
        k = (abs(d) - dz) / (0.5 - dz)
        return k * (up_m_s if d > 0 else -down_m_s)

    def manual_limits(self) -> tuple[float, float, float, float, float]:
        """(max speed m/s, climb m/s, descent m/s, yaw rate rad/s, max tilt rad)."""
        raise NotImplementedError

    def _tick_manual_vel(self, dt: float) -> None:
        x, y, thr, r = self.sticks()
        vmax, up, down, yaw_rate, _ = self.manual_limits()
        climb = self.climb_from_throttle(thr, up, down)
        if not self.armed:
            self.go_ground()
            return
        if not self.in_air and climb <= 0.0:
            if self.behaviour != "ground":
                self.go_ground()
            return
        if self.behaviour != "manual_vel" or self.carrot is None:
            self.behaviour = "manual_vel"
            self.carrot = Carrot(list(self.pos), list(self.pos), 0.0, 0.0)
            self.carrot_yaw = self.yaw
            self._man_vel = [0.0, 0.0, 0.0]
        dead = lambda v: 0.0 if abs(v) < 0.05 else v  # noqa: E731
        assert self.carrot_yaw is not None
        vn, ve = yaw_to_ned(dead(x) * vmax, dead(y) * vmax, self.carrot_yaw)
        # shape the stick command with an acceleration limit (as ArduCopter's LOIT_ACC_MAX does), so the
        # carrot never runs far ahead of a vehicle that cannot accelerate faster
        step = MANUAL_ACCEL_M_S2 * dt
        mv = self._man_vel
        for k, want in enumerate((vn, ve, -climb)):
            mv[k] += max(-step, min(step, want - mv[k]))
        ff = list(mv)
        c = self.carrot
        new = [c.pos[k] + ff[k] * dt for k in range(3)]
        if math.dist(new, self.pos) <= CARROT_LEAD_M:
            c.pos = new
        else:
            ff = [0.0, 0.0, 0.0]
        self.carrot_yaw = wrap_pi(self.carrot_yaw + dead(r) * yaw_rate * dt)
        self._fleet(Mode.POSITION, pos_ned=c.pos, vel_ned=ff, yaw_rad=self.carrot_yaw)

    def _tick_manual_att(self, dt: float, direct_thrust: bool) -> None:
        x, y, thr, r = self.sticks()
        _, up, down, yaw_rate, tilt = self.manual_limits()
        if not self.armed:
            self.go_ground()
            return
        if direct_thrust:
            hover = self.fleet.params.weight_n / self.fleet.params.max_thrust_n
            frac = thr / 0.5 * hover if thr <= 0.5 else hover + (thr - 0.5) / 0.5 * (1.0 - hover)
            lifting = thr > 0.05
            targets: dict[str, float] = {"thrust_frac": min(1.0, frac)}
        else:
            climb = self.climb_from_throttle(thr, up, down)
            lifting = climb > 0.0
            targets = {"climb_rate_m_s": climb}
        if not self.in_air and not lifting:
            if self.behaviour != "ground":
                self.go_ground()
            return
        self.behaviour = "manual_att"
        self.carrot = None
        self._fleet(Mode.ATTITUDE, roll_rad=y * tilt, pitch_rad=-x * tilt, yaw_rate_rad_s=r * yaw_rate,
                    **targets)

    # guided / offboard setpoints ---------------------------------------------------------------
    def follow_course(self) -> bool:
        """Turn the nose into the direction of travel when a setpoint leaves yaw free."""
        return False

    def _tick_setpoint(self, dt: float) -> None:
        sp = self.setpoint
        assert sp is not None
        yaw_kw: dict[str, float]
        if sp.yaw is not None:
            yaw_kw = {"yaw_rad": sp.yaw}
        elif sp.yaw_rate is not None:
            yaw_kw = {"yaw_rate_rad_s": sp.yaw_rate}
        else:
            desired = None
            if self.follow_course():
                if sp.kind in ("vel", "acc") and sp.vel is not None and math.hypot(sp.vel[0], sp.vel[1]) > 0.5:
                    desired = math.atan2(sp.vel[1], sp.vel[0])
                elif sp.pos is not None:
                    dn, de = sp.pos[0] - self.pos[0], sp.pos[1] - self.pos[1]
                    if math.hypot(dn, de) > 2.0:
                        desired = math.atan2(de, dn)
            if self.carrot_yaw is None:
                self.carrot_yaw = self.yaw
            if desired is not None:
                err = wrap_pi(desired - self.carrot_yaw)
                step = AUTO_YAW_RATE_RAD_S * dt
                self.carrot_yaw = wrap_pi(self.carrot_yaw + max(-step, min(step, err)))
            yaw_kw = {"yaw_rad": self.carrot_yaw}
        if sp.kind in ("pos", "posvel"):
            self._fleet(Mode.POSITION, pos_ned=sp.pos, vel_ned=sp.vel or [0.0, 0.0, 0.0], **yaw_kw)
        elif sp.kind == "vel":
            self._fleet(Mode.VELOCITY, vel_ned=sp.vel, **yaw_kw)
        else:
            self._fleet(Mode.ACCELERATION, acc_ned=sp.acc, **yaw_kw)

    def use_setpoint(self, sp: Setpoint) -> None:
        if self.setpoint is None or self.behaviour != "setpoint":
            self.carrot_yaw = self.yaw
        self.setpoint = sp
        self.behaviour = "setpoint"
        self.carrot = None
        self.phase = ""

    def decode_mask(self, mask: int) -> tuple[bool, bool, bool, bool, bool, bool] | None:
        """(use pos, use vel, use acc, use yaw, use yaw rate, force) or None if the mask means nothing."""
        use_pos = (mask & TM_POS) != TM_POS
        use_vel = (mask & TM_VEL) != TM_VEL
        use_acc = (mask & TM_ACC) != TM_ACC
        return (use_pos, use_vel, use_acc, not (mask & TM_YAW), not (mask & TM_YAW_RATE), bool(mask & TM_FORCE))

    # auto-disarm ---------------------------------------------------------------------------------
    def _auto_disarm(self, before_takeoff_s: float, after_landing_s: float) -> None:
        if not self.armed or self.in_air or self.behaviour != "ground":
            return
        if self.landed_time >= self.arm_time:
            delay, since, why = after_landing_s, self.landed_time, "auto: landed"
        else:
            delay, since, why = before_takeoff_s, self.arm_time, "auto: no takeoff"
        if delay > 0 and self.t - since >= delay:
            self.disarm(why)

    COMMANDS: dict[int, Callable[..., int | None]] = {
        m2.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm,
        m2.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_set_message_interval,
        m2.MAV_CMD_GET_MESSAGE_INTERVAL: cmd_get_message_interval,
        m2.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
        m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_autopilot_capabilities,
        m2.MAV_CMD_GET_HOME_POSITION: cmd_get_home,
    }
