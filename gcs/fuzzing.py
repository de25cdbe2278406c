"""Hostile input for the ground station's byte-level entry points (tests and ``benchmarks/fuzz_gcs.py``).

Entry points: a vehicle link (bytes -> :meth:`gcs.links.Link.feed` -> the station's vehicle
dispatch -> :class:`gcs.vehicle.VehicleState`) and the joystick link (bytes -> MANUAL_CONTROL ->
:class:`gcs.human.HumanInput`). :class:`Target` wires a real :class:`gcs.station.GroundStation`
to transport-less links, so inputs go through exactly the code a UDP datagram goes through.

:func:`make_input` draws one input from a seeded generator: random bytes, valid MAVLink 1 and 2
frames of the messages the ground station reads (HEARTBEAT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
ATTITUDE, COMMAND_ACK, MANUAL_CONTROL, SYS_STATUS, EXTENDED_SYS_STATE, GPS_RAW_INT, STATUSTEXT...)
with extreme fields (NaN, +-inf, huge floats, integer extremes), then optionally truncated,
bit-flipped, given a wrong CRC, a huge length byte or an unknown message id, or concatenated.

:meth:`Target.check` is the invariant: no handler raised, every position, velocity and heading the
control law could read is finite and in range, the human stick is within [-1, 1] and its velocity
within ``max_speed_m_s``, only configured system ids became vehicles.
"""

from __future__ import annotations

import math
import random
import struct
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.human import HumanInput
from gcs.links import Link
from gcs.station import GroundStation
from mavio.geo import TangentPlane
from mavio.urls import parse_url

PLANE = TangentPlane(47.397742, 8.545594, 488.0)
SYSTEM_IDS = (1, 2, 3)
FLOATS = (math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38, 0.0, -0.0, 1e-45, 1.0, -1.0, 1e6, 7.0)


def _ints(bits: int, signed: bool) -> tuple[int, ...]:
    if signed:
        lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        lo, hi = 0, (1 << bits) - 1
    return (lo, hi, 0, 1, -1 if signed else 2, lo + 1, hi - 1)


def _f(rng: random.Random) -> float:
    return rng.choice(FLOATS) if rng.random() < 0.5 else rng.uniform(-1e3, 1e3)


def _i(rng: random.Random, bits: int, signed: bool = False) -> int:
    if rng.random() < 0.5:
        return rng.choice(_ints(bits, signed))
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return rng.randint(lo, hi)


def random_message(rng: random.Random) -> Any:
    """One message of a type the ground station reads, with extreme field values."""
    k = rng.randrange(11)
    tb = _i(rng, 32)
    if k == 0:
        return mavlink2.MAVLink_heartbeat_message(_i(rng, 8), _i(rng, 8), _i(rng, 8), _i(rng, 32), _i(rng, 8), 3)
    if k == 1:
        return mavlink2.MAVLink_global_position_int_message(
            tb, _i(rng, 32, True), _i(rng, 32, True), _i(rng, 32, True), _i(rng, 32, True),
            _i(rng, 16, True), _i(rng, 16, True), _i(rng, 16, True), _i(rng, 16))
    if k == 2:
        return mavlink2.MAVLink_local_position_ned_message(tb, *(_f(rng) for _ in range(6)))
    if k == 3:
        return mavlink2.MAVLink_attitude_message(tb, *(_f(rng) for _ in range(6)))
    if k == 4:
        return mavlink2.MAVLink_command_ack_message(_i(rng, 16), _i(rng, 8), _i(rng, 8), _i(rng, 32, True),
                                                     _i(rng, 8), _i(rng, 8))
    if k == 5:
        return mavlink2.MAVLink_manual_control_message(_i(rng, 8), _i(rng, 16, True), _i(rng, 16, True),
                                                        _i(rng, 16, True), _i(rng, 16, True), _i(rng, 16))
    if k == 6:
        return mavlink2.MAVLink_sys_status_message(*(_i(rng, 32) for _ in range(3)), _i(rng, 16), _i(rng, 16),
                                                    _i(rng, 16), _i(rng, 16, True), *(_i(rng, 16) for _ in range(6)))
    if k == 7:
        return mavlink2.MAVLink_extended_sys_state_message(_i(rng, 8), _i(rng, 8))
    if k == 8:
        return mavlink2.MAVLink_gps_raw_int_message(_i(rng, 64), _i(rng, 8), _i(rng, 32, True), _i(rng, 32, True),
                                                     _i(rng, 32, True), _i(rng, 16), _i(rng, 16), _i(rng, 16),
                                                     _i(rng, 16), _i(rng, 8))
    if k == 9:
        text = bytes(rng.randrange(256) for _ in range(rng.randrange(51)))
        return mavlink2.MAVLink_statustext_message(_i(rng, 8), text)
    return mavlink2.MAVLink_param_value_message(bytes(rng.randrange(256) for _ in range(16)), _f(rng),
                                                 _i(rng, 16), _i(rng, 16), _i(rng, 8))


def _pack(msg: Any, rng: random.Random, v1: bool) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=rng.choice((1, 2, 3, 99, 255, 0)), srcComponent=rng.choice((1, 1, 190, 0)))
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    mav.seq = rng.randrange(256)
    try:
        return bytes(msg.pack(mav, force_mavlink1=v1))
    except (struct.error, OverflowError, ValueError, TypeError, mavlink2.MAVError):
        return b""


KINDS = ("random", "valid_v2", "valid_v1", "truncated", "bitflip", "bad_crc", "huge_len", "unknown_id", "concat")


def make_input(rng: random.Random, kind: str | None = None) -> tuple[str, bytes]:
    """(kind, bytes) for one datagram."""
    kind = kind or rng.choice(KINDS)
    if kind == "random":
        return kind, bytes(rng.randrange(256) for _ in range(rng.randrange(300)))
    v1 = kind == "valid_v1" or (kind not in ("valid_v2", "unknown_id") and rng.random() < 0.3)
    buf = bytearray(_pack(random_message(rng), rng, v1))
    if not buf:
        return kind, b""
    if kind == "truncated":
        buf = buf[:rng.randrange(len(buf))]
    elif kind == "bitflip":
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
    elif kind == "bad_crc":
        i = len(buf) - 1 - rng.randrange(2)
        buf[i] ^= rng.randint(1, 255)
    elif kind == "huge_len":
        buf[1] = 255
    elif kind == "unknown_id" and buf[0] == 0xFD:
        mid = rng.choice((0xFFFFFF, 0x123456, 4242, 60000, 12999))
        buf[7:10] = mid.to_bytes(3, "little")
    elif kind == "concat":
        buf += make_input(rng)[1] + make_input(rng, "valid_v2")[1]
    return kind, bytes(buf)


class Target:
    """A ground station with transport-less vehicle and joystick links."""

    def __init__(self, key: bytes | None = None) -> None:
        self.human = HumanInput(SYSTEM_IDS[0], 1.5, "world", 0.5, 0.05)
        self.station = GroundStation(SYSTEM_IDS, PLANE, human=self.human, key=key, event=lambda _s: None)
        self.vehicle_link = self.station.attach_vehicle_link(
            Link("udpin:127.0.0.1:1", parse_url("udpin:127.0.0.1:1"), 255, None, key=key))
        self.joystick_link = Link("udpin:127.0.0.1:2", parse_url("udpin:127.0.0.1:2"), 255,
                                  self.station._on_joystick_message, key=key, link_id=1)
        self.station.links.append(self.vehicle_link)
        self.station.joystick_links.append(self.joystick_link)

    def feed(self, entry: str, data: bytes) -> None:
        link = self.vehicle_link if entry == "vehicle" else self.joystick_link
        link.feed(data, ("127.0.0.1", 9))

    def check(self) -> None:
        """Raise AssertionError when any invariant is broken."""
        for link in (self.vehicle_link, self.joystick_link):
            assert link.handler_errors == 0, f"{link.url}: a handler raised"
        assert set(self.station.by_sysid) <= set(SYSTEM_IDS), sorted(self.station.by_sysid)
        for v in self.station.by_sysid.values():
            if v.position_enu is not None:
                assert np.all(np.isfinite(v.position_enu)), v.position_enu
                assert np.all(np.abs(v.position_enu) < 2.1e7), v.position_enu
            assert np.all(np.isfinite(v.velocity_enu)) and np.all(np.abs(v.velocity_enu) <= 100.0 + 1e-9)
            assert v.yaw_ned_rad is None or math.isfinite(v.yaw_ned_rad)
            assert math.isfinite(v.tilt_rad)
            assert math.isfinite(v.clock.now_s())
        stick = self.human._stick
        assert np.all(np.isfinite(stick)) and np.all(np.abs(stick) <= 1.0 + 1e-12), stick
        u = self.human.velocity_enu(0.3)
        assert np.all(np.isfinite(u)) and np.linalg.norm(u) <= self.human.max_speed_m_s + 1e-9

    def counters(self) -> dict[str, int]:
        return self.station.rejected_counters()
