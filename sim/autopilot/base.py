"""One vehicle's autopilot: the parts below composed into :class:`Autopilot`, which ArduPilot and PX4 refine.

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

The four jobs live in their own modules:

* :mod:`sim.autopilot.services` - parameters, streams, mission stubs, timesync, FTP, signing
  (:class:`~sim.autopilot.services.MavlinkServices`, owned as ``services``);
* :mod:`sim.autopilot.telemetry` - the estimate, the encoders, the stream timing
  (:class:`~sim.autopilot.telemetry.TelemetryEncoders`, a mixin; the
  :class:`~sim.autopilot.telemetry.StreamScheduler` owned as ``streams``);
* :mod:`sim.autopilot.behaviour` - arming and the flight behaviours
  (:class:`~sim.autopilot.behaviour.FlightBehaviours`, a mixin);
* :mod:`sim.autopilot.land_detector` and :mod:`sim.autopilot.battery` (owned as ``land_detector``
  and ``battery``).

This module keeps the vehicle's identity and link (sysid, outbox, STATUSTEXT, COMMAND_ACK), the
message and command dispatch (every handled message is an ``on_<MESSAGE>`` method of the autopilot
class, the services' ones as forwarders a flavour may override), the flavour hooks and the per-chunk
:meth:`Autopilot.update`.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from typing import ClassVar

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu, ned_to_enu
from sim.autopilot.battery import Battery, motor_current_a
from sim.autopilot.behaviour import FlightBehaviours
from sim.autopilot.common import (
    EventDetail,
    VehicleState,
)
from sim.autopilot.land_detector import HARD_IMPACT_M_S, LandDetector, LandEvent
from sim.autopilot.services import MavlinkServices, Source
from sim.autopilot.telemetry import TelemetryEncoders, TelemetryNoise
from sim.fleet import Fleet
from sim.params_mav import ParamTable
from sim.signing import SimMAVLink

m2 = mavlink2

STATUSTEXT_LEN = 50

EventSink = Callable[[int, str, EventDetail], None]  # (vehicle index, kind, detail): the server's event log
Handler = Callable[[mavlink2.MAVLink_message, Source], None]
# command id -> handler(autopilot, params 1..7, source, COMMAND_INT frame or None); a result is ACKed
# by the caller, None: the handler acked itself (to order the ACK before a reply)
Command = Callable[..., int | None]

_HANDLER_NAME = re.compile(r"on_[A-Z][A-Z0-9_]*")


@functools.cache
def _handler_names(cls: type) -> tuple[str, ...]:
    """The ``on_<MESSAGE>`` attributes of a class (message names are upper case; hooks are not)."""
    return tuple(n for n in dir(cls) if _HANDLER_NAME.fullmatch(n))


_SERVICE_HANDLERS = frozenset(_handler_names(MavlinkServices))


class _Outbox:
    """File-like sink for pymavlink's ``MAVLink.send`` (which also advances the sequence number)."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, buf: bytes | bytearray) -> None:
        self.packets.append(bytes(buf))


class Autopilot(TelemetryEncoders, FlightBehaviours):
    """Common base; subclasses set the autopilot id, modes, parameters and quirks."""

    MAV_AUTOPILOT = m2.MAV_AUTOPILOT_GENERIC
    NAME = "generic"
    LAND_DETECT_S = 1.0
    FLIGHT_SW_VERSION = 0
    CAPABILITIES = 0
    SIGNING_LOCKED_WHEN_ARMED: ClassVar[bool] = False

    def __init__(self, index: int, sysid: int, fleet: Fleet, home_ned: np.ndarray, origin: GeoOrigin,
                 params: ParamTable, emit: EventSink, *, boot_unix_s: float,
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
        self.outbox = _Outbox()
        self.mav = SimMAVLink(self.outbox, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        home_enu = ned_to_enu(np.asarray(self.home_ned))
        self.home_geo = [float(v) for v in enu_to_geodetic(home_enu, origin)]
        self.home_enu = [float(v) for v in home_enu]
        self._m_per_rad = origin.radii_m()

        self.t = 0.0
        self.state: VehicleState | None = None
        self.mode = 0
        self.in_air = False  # the land detector's verdict (set from its events in update)
        self.counters = {"setpoints": 0, "setpoints_refused": 0, "setpoints_dropped": 0, "commands": 0,
                         "unsupported_commands": 0, "commands_refused": 0, "not_for_me": 0,
                         "manual_dropped": 0, "param_set_refused": 0}
        self._statustext_id = 0
        self.land_detector = LandDetector(self.LAND_DETECT_S, fleet.ground_down_m)
        self.battery = Battery()
        self.services = MavlinkServices(self)
        self._init_behaviour()
        self._init_telemetry(noise, rng, noise_seed, stream_on_boot)
        self._handlers = self._handler_table()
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

    def on_param_changed(self, name: str) -> None:
        """A PARAM_SET took (after the PARAM_VALUE replies)."""

    # ------------------------------------------------------------------ identity and link
    @property
    def sysid(self) -> int:
        return self.mav.srcSystem

    def set_sysid(self, sysid: int) -> None:
        self.mav.srcSystem = int(sysid)

    def event(self, kind: str, detail: EventDetail = None) -> None:
        self._emit(self.index, kind, detail)

    def drain(self) -> list[bytes]:
        p = self.outbox.packets
        self.outbox.packets = []
        return p

    def send(self, msg: mavlink2.MAVLink_message) -> None:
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

    def ack(self, command: int, result: int, src: Source) -> None:
        if result != m2.MAV_RESULT_ACCEPTED:
            self.counters["commands_refused"] += 1
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> list[float]:
        enu = geodetic_to_enu(np.array([lat_deg, lon_deg, alt_amsl_m]), self.origin)
        return [float(enu[1]), float(enu[0]), float(-enu[2])]

    # ------------------------------------------------------------------ message handling
    def _handler_table(self) -> dict[str, Handler]:
        """Message name -> bound handler, one dict lookup per received message. A services message
        whose forwarder below is not overridden goes straight to the services' handler."""
        cls: type = type(self)
        table: dict[str, Handler] = {}
        for n in _handler_names(cls):
            if n in _SERVICE_HANDLERS and getattr(cls, n) is getattr(Autopilot, n):
                table[n[3:]] = getattr(self.services, n)
            else:
                table[n[3:]] = getattr(self, n)
        return table

    def handle(self, msg: mavlink2.MAVLink_message) -> None:
        """One decoded message from the link (already known to come from another system)."""
        fn = self._handlers.get(msg.get_type())
        if fn is not None:
            fn(msg, (msg.get_srcSystem(), msg.get_srcComponent()))

    def for_me(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid) or not (target_component is None or target_component in (0, 1)):
            self.counters["not_for_me"] += 1
            return False
        return True

    def on_COMMAND_LONG(self, msg: mavlink2.MAVLink_command_long_message, src: Source) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg.command, p, src, None)

    def on_COMMAND_INT(self, msg: mavlink2.MAVLink_command_int_message, src: Source) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(msg.command, p, src, msg.frame)

    def _command(self, command: int, p: list[float], src: Source, frame: int | None) -> None:
        """The autopilot's own table (:attr:`COMMANDS`, the flavour's) first, then the services'."""
        self.counters["commands"] += 1
        fn = self.COMMANDS.get(command)
        if fn is not None:
            result = fn(self, p, src, frame)
        else:
            sfn = MavlinkServices.COMMANDS.get(command)
            if sfn is None:
                self.counters["unsupported_commands"] += 1
                self.ack(command, m2.MAV_RESULT_UNSUPPORTED, src)
                return
            result = sfn(self.services, p, src, frame)
        if result is not None:  # None: the handler acked itself (to order the ACK before a reply)
            self.ack(command, result, src)

    COMMANDS: ClassVar[dict[int, Command]] = {
        m2.MAV_CMD_COMPONENT_ARM_DISARM: FlightBehaviours.cmd_arm,
    }

    # the services' messages, forwarded (the handler table skips a forwarder a flavour does not
    # override): every handled message stays an ``on_<MESSAGE>`` of the autopilot class, callable
    # and overridable there and listed by introspection (tests/support/fuzz_sim.py: message_types)
    def on_REQUEST_DATA_STREAM(self, msg: mavlink2.MAVLink_request_data_stream_message, src: Source) -> None:
        self.services.on_REQUEST_DATA_STREAM(msg, src)

    def on_PARAM_REQUEST_LIST(self, msg: mavlink2.MAVLink_param_request_list_message, src: Source) -> None:
        self.services.on_PARAM_REQUEST_LIST(msg, src)

    def on_PARAM_REQUEST_READ(self, msg: mavlink2.MAVLink_param_request_read_message, src: Source) -> None:
        self.services.on_PARAM_REQUEST_READ(msg, src)

    def on_PARAM_SET(self, msg: mavlink2.MAVLink_param_set_message, src: Source) -> None:
        self.services.on_PARAM_SET(msg, src)

    def on_MISSION_REQUEST_LIST(self, msg: mavlink2.MAVLink_mission_request_list_message, src: Source) -> None:
        self.services.on_MISSION_REQUEST_LIST(msg, src)

    def on_MISSION_CLEAR_ALL(self, msg: mavlink2.MAVLink_mission_clear_all_message, src: Source) -> None:
        self.services.on_MISSION_CLEAR_ALL(msg, src)

    def on_MISSION_COUNT(self, msg: mavlink2.MAVLink_mission_count_message, src: Source) -> None:
        self.services.on_MISSION_COUNT(msg, src)

    def on_MISSION_REQUEST(self, msg: mavlink2.MAVLink_mission_request_message, src: Source) -> None:
        self.services.on_MISSION_REQUEST(msg, src)

    def on_MISSION_REQUEST_INT(self, msg: mavlink2.MAVLink_mission_request_int_message, src: Source) -> None:
        self.services.on_MISSION_REQUEST_INT(msg, src)

    def on_TIMESYNC(self, msg: mavlink2.MAVLink_timesync_message, src: Source) -> None:
        self.services.on_TIMESYNC(msg, src)

    def on_FILE_TRANSFER_PROTOCOL(self, msg: mavlink2.MAVLink_file_transfer_protocol_message, src: Source) -> None:
        self.services.on_FILE_TRANSFER_PROTOCOL(msg, src)

    def on_SETUP_SIGNING(self, msg: mavlink2.MAVLink_setup_signing_message, src: Source) -> None:
        self.services.on_SETUP_SIGNING(msg, src)

    # ------------------------------------------------------------------ the per-chunk update
    def update(self, state: VehicleState) -> None:
        dt = max(0.0, state.t_s - self.t)
        self.t = state.t_s
        self.state = state
        for ev in self.land_detector.update(state, self.t, self.armed, self.in_air):
            self._land_event(ev)
        if self.armed:
            self.battery.drain(motor_current_a(state.motor_mean_rad_s), dt)
        self._tick_mode(dt)
        self._telemetry()

    def _land_event(self, ev: LandEvent) -> None:
        if ev is LandEvent.AIRBORNE:
            self.in_air = True
            self.event("airborne", {"height_m": round(self.height_m(), 3)})
        elif ev is LandEvent.TOUCHDOWN:
            speed = self.touchdown_speed()
            if speed > HARD_IMPACT_M_S:
                self.event("ground_impact", {"speed_m_s": round(speed, 2), "armed": self.armed})
        else:
            self.in_air = False
            self.landed_time = self.t
            self.event("landed", {"mode": self.mode_name(self.mode)})
            self.on_landed()

    def touchdown_speed(self) -> float:
        return float(self.fleet.touchdown_speed_m_s[self.index])

