"""The MAVLink services every vehicle offers besides flying: parameters, mission/fence/rally stubs,
message-interval streams, REQUEST_MESSAGE, TIMESYNC, FTP (a NAK) and SETUP_SIGNING.

Contract: one :class:`MavlinkServices` per vehicle, owned by the autopilot (``services``), which
hands it the messages it has an ``on_<MESSAGE>`` handler for (through forwarders on the autopilot
class that a flavour may override) and every COMMAND_LONG / COMMAND_INT of :attr:`COMMANDS` that the
autopilot's own command table (the flavour's) does not take. The services reach the vehicle only through the
:class:`ServiceHost` protocol (the autopilot implements it): they send packets, refuse with a
STATUSTEXT + event, read the arming state and the clock, change stream rates and ask for one-shot
encoders; they never touch the flight state. Nothing here runs per tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar, Protocol

from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.common import EventDetail, finite, int_param
from sim.autopilot.telemetry import DATA_STREAM_GROUPS, STREAM_BY_ID, STREAMS, StreamScheduler
from sim.params_mav import ParamError, ParamTable
from sim.signing import SimMAVLink

Source = tuple[int, int]  # (system id, component id) of a message's sender
FTP_NAK = 129
FTP_ERR_FAIL = 1


class PacketSender(Protocol):
    """Where outgoing messages go (the autopilot's link: encode with ``mav``, then ``send``)."""

    mav: SimMAVLink

    def send(self, msg: m2.MAVLink_message) -> None: ...


class ServiceHost(PacketSender, Protocol):
    """What the services need from the vehicle (implemented by :class:`sim.autopilot.base.Autopilot`)."""

    SIGNING_LOCKED_WHEN_ARMED: ClassVar[bool]
    params: ParamTable
    streams: StreamScheduler
    counters: dict[str, int]
    t: float
    armed: bool

    @property
    def sysid(self) -> int: ...

    def for_me(self, target_system: int, target_component: int | None = None) -> bool: ...

    def statustext(self, text: str, severity: int = ...) -> None: ...

    def refuse(self, kind: str, text: str, severity: int = ...) -> None: ...

    def event(self, kind: str, detail: EventDetail = None) -> None: ...

    def ack(self, command: int, result: int, src: Source) -> None: ...

    def on_param_changed(self, name: str) -> None: ...

    def set_stream(self, name: str, interval_s: float) -> None: ...

    def one_shot_sender(self, mid: int) -> Callable[[], None] | None: ...


class MavlinkServices:
    """Parameters, stream rates, mission stubs, timesync, FTP and signing of one vehicle."""

    __slots__ = ("host",)

    def __init__(self, host: ServiceHost) -> None:
        self.host = host

    # ------------------------------------------------------------------ stream commands
    def cmd_set_message_interval(self, p: list[float], src: Source, frame: int | None) -> int:
        mid = int_param(p[0])
        name = STREAM_BY_ID.get(mid) if mid is not None else None  # None: not a stream
        if name is None or not finite(p[1]):
            return m2.MAV_RESULT_UNSUPPORTED if name is None else m2.MAV_RESULT_DENIED
        us = p[1]
        h = self.host
        if us < -0.5:
            h.set_stream(name, 0.0)
        elif us < 0.5:
            rate = STREAMS[name][1]
            h.set_stream(name, 1.0 / rate if rate > 0 else 0.0)
        else:
            h.set_stream(name, us * 1e-6)
        return m2.MAV_RESULT_ACCEPTED

    def cmd_get_message_interval(self, p: list[float], src: Source, frame: int | None) -> None:
        mid = int_param(p[0])
        name = STREAM_BY_ID.get(mid) if mid is not None else None
        h = self.host
        if mid == m2.MAVLINK_MSG_ID_HEARTBEAT:
            interval = 1_000_000
        elif name is None:
            h.ack(m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_RESULT_UNSUPPORTED, src)
            return None
        else:
            iv = h.streams.interval(name)
            interval = int(round(iv * 1e6)) if iv > 0 else -1
        h.ack(m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_RESULT_ACCEPTED, src)
        h.send(h.mav.message_interval_encode(mid, interval))
        return None

    def cmd_request_message(self, p: list[float], src: Source, frame: int | None) -> None:
        h = self.host
        mid = int(p[0]) if finite(p[0]) else -1
        sender = h.one_shot_sender(mid)
        if sender is None:
            h.ack(m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_RESULT_UNSUPPORTED, src)
            return None
        h.ack(m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_RESULT_ACCEPTED, src)
        sender()
        return None

    def cmd_autopilot_capabilities(self, p: list[float], src: Source, frame: int | None) -> None:
        h = self.host
        h.ack(m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, m2.MAV_RESULT_ACCEPTED, src)
        if p[0] >= 0.5:
            sender = h.one_shot_sender(m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert sender is not None
            sender()
        return None

    def cmd_get_home(self, p: list[float], src: Source, frame: int | None) -> None:
        h = self.host
        h.ack(m2.MAV_CMD_GET_HOME_POSITION, m2.MAV_RESULT_ACCEPTED, src)
        sender = h.one_shot_sender(m2.MAVLINK_MSG_ID_HOME_POSITION)
        assert sender is not None
        sender()
        return None

    # command id -> handler(services, params 1..7, source, COMMAND_INT frame or None); a result is
    # ACKed by the caller, None: the handler acked itself (to order the ACK before a reply)
    COMMANDS: ClassVar[dict[int, Callable[[MavlinkServices, list[float], Source, int | None], int | None]]] = {
        m2.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_set_message_interval,
        m2.MAV_CMD_GET_MESSAGE_INTERVAL: cmd_get_message_interval,
        m2.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
        m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_autopilot_capabilities,
        m2.MAV_CMD_GET_HOME_POSITION: cmd_get_home,
    }

    def on_REQUEST_DATA_STREAM(self, msg: m2.MAVLink_request_data_stream_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        sid = msg.req_stream_id
        names: tuple[str, ...]
        if sid == m2.MAV_DATA_STREAM_ALL:
            names = tuple(n for g in DATA_STREAM_GROUPS.values() for n in g)
        else:
            names = DATA_STREAM_GROUPS.get(sid, ())
        rate = msg.req_message_rate
        for n in names:
            h.set_stream(n, 1.0 / rate if msg.start_stop and rate > 0 else 0.0)

    # ------------------------------------------------------------------ parameters
    def send_param(self, name: str) -> None:
        h = self.host
        t = h.params
        h.send(h.mav.param_value_encode(name.encode(), t.encode(name), t.spec(name).mav_type, t.count,
                                        t.index(name)))

    def on_PARAM_REQUEST_LIST(self, msg: m2.MAVLink_param_request_list_message, src: Source) -> None:
        if not self.host.for_me(msg.target_system, msg.target_component):
            return
        for name in self.host.params.names:
            self.send_param(name)

    def on_PARAM_REQUEST_READ(self, msg: m2.MAVLink_param_request_read_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        try:
            if msg.param_index >= 0:
                name = h.params.name_at(msg.param_index)
            else:
                name = msg.param_id
                h.params.index(name)
        except ParamError as exc:
            h.statustext(f"Param read: {exc}", m2.MAV_SEVERITY_WARNING)
            return
        self.send_param(name)

    def on_PARAM_SET(self, msg: m2.MAVLink_param_set_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        name = msg.param_id
        params = h.params
        if name not in params:
            h.counters["param_set_refused"] += 1
            h.refuse("param_set", f"Param set: unknown parameter {name}")
            return
        try:
            value = params.decode(name, msg.param_value, msg.param_type)
            changed = params.set(name, value)
        except ParamError as exc:
            h.counters["param_set_refused"] += 1
            h.refuse("param_set", f"Param set refused: {exc}")
            self.send_param(name)  # the unchanged value: the setter sees it did not take
            return
        for n in changed or [name]:
            self.send_param(n)  # before a system-id change takes effect: the setter hears the old id
        h.on_param_changed(name)
        if changed:
            h.event("param_set", {"name": name, "value": params.get(name)})

    # ------------------------------------------------------------------ missions: an empty store
    def on_MISSION_REQUEST_LIST(self, msg: m2.MAVLink_mission_request_list_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        h.send(h.mav.mission_count_encode(src[0], src[1], 0, msg.mission_type))

    def on_MISSION_CLEAR_ALL(self, msg: m2.MAVLink_mission_clear_all_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        h.send(h.mav.mission_ack_encode(src[0], src[1], m2.MAV_MISSION_ACCEPTED, msg.mission_type))

    def on_MISSION_COUNT(self, msg: m2.MAVLink_mission_count_message, src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        if msg.count == 0:
            result = m2.MAV_MISSION_ACCEPTED
        else:
            result = m2.MAV_MISSION_UNSUPPORTED
            h.refuse("mission_upload", "Mission upload not supported by the simulator")
        h.send(h.mav.mission_ack_encode(src[0], src[1], result, msg.mission_type))

    def _mission_bad_seq(self, msg: m2.MAVLink_mission_request_int_message | m2.MAVLink_mission_request_message,
                         src: Source) -> None:
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        h.send(h.mav.mission_ack_encode(src[0], src[1], m2.MAV_MISSION_INVALID_SEQUENCE,
                                        getattr(msg, "mission_type", 0)))

    on_MISSION_REQUEST_INT = _mission_bad_seq
    on_MISSION_REQUEST = _mission_bad_seq

    # ------------------------------------------------------------------ timesync, FTP
    def on_TIMESYNC(self, msg: m2.MAVLink_timesync_message, src: Source) -> None:
        if msg.tc1 == 0:
            h = self.host
            h.send(h.mav.timesync_encode(int(h.t * 1e9), msg.ts1))

    def on_FILE_TRANSFER_PROTOCOL(self, msg: m2.MAVLink_file_transfer_protocol_message, src: Source) -> None:
        h = self.host
        if msg.target_system not in (0, h.sysid):
            return
        req = bytes(msg.payload)
        seq = int.from_bytes(req[0:2], "little")
        # NAK for whatever was asked, error Fail: FTP is not supported here
        nak = bytearray(251)
        nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        nak[2] = req[2] if len(req) > 2 else 0
        nak[3] = FTP_NAK
        nak[4] = 1
        nak[5] = req[3] if len(req) > 3 else 0
        nak[12] = FTP_ERR_FAIL
        h.send(h.mav.file_transfer_protocol_encode(0, src[0], src[1], list(nak)))

    # ------------------------------------------------------------------ signing (MAVLink 2)
    def on_SETUP_SIGNING(self, msg: m2.MAVLink_setup_signing_message, src: Source) -> None:
        """Install (or, with an all-zero key, remove) the link's secret key.

        While a key is set, outgoing packets are signed and unsigned or badly signed incoming
        packets are dropped (only RADIO_STATUS passes), as ArduPilot does on a network port:
        telemetry keeps flowing, commands from an unsigned ground station are ignored.
        """
        h = self.host
        if not h.for_me(msg.target_system, msg.target_component):
            return
        if h.armed and h.SIGNING_LOCKED_WHEN_ARMED:
            h.refuse("signing", "Signing: key change refused while armed")
            return
        key = bytes(msg.secret_key)
        mav = h.mav
        sg = mav.signing
        if not any(key):
            mav.disable_signing()
            h.event("signing", {"enabled": False, "by": "SETUP_SIGNING"})
            return
        mav.enable_signing(key)
        sg.timestamp = max(sg.timestamp, int(msg.initial_timestamp))
        h.event("signing", {"enabled": True, "by": "SETUP_SIGNING"})
