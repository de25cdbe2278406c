"""Hostile input for the ground station's byte-level entry points (tests and ``benchmarks/fuzz_gcs.py``).

Test support code (see :mod:`support`), built on the shared generator :mod:`support.hostile`.

Entry points: a vehicle link (bytes -> :meth:`gcs.links.Link.feed` -> the station's vehicle
dispatch -> :class:`gcs.vehicle.VehicleState`) and the joystick link (bytes -> MANUAL_CONTROL ->
:class:`gcs.human.HumanInput`). :class:`Target` wires a real :class:`gcs.station.GroundStation`
to transport-less links, so inputs go through exactly the code a UDP datagram goes through.

:func:`make_input` draws one input of a :data:`KINDS` kind from a seeded generator: random bytes, valid
MAVLink 1 and 2 frames of the messages the ground station reads (:data:`TYPES`: HEARTBEAT,
GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE, COMMAND_ACK, MANUAL_CONTROL, SYS_STATUS,
EXTENDED_SYS_STATE, GPS_RAW_INT, STATUSTEXT, PARAM_VALUE) with :mod:`support.hostile`'s extreme fields
(NaN, +-inf, huge floats, integer extremes) from assorted senders, then optionally truncated,
bit-flipped, given a wrong CRC, a huge length byte or an unknown message id, or concatenated.

:meth:`Target.check` is the invariant: no handler raised, every position, velocity and heading the
control law could read is finite and in range, the human stick is within [-1, 1] and its velocity
within ``max_speed_m_s``, only configured system ids became vehicles.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.human import HumanInput
from gcs.links import Link
from gcs.station import GroundStation
from mavio.geo import TangentPlane
from mavio.urls import parse_url
from support import hostile

PLANE = TangentPlane(47.397742, 8.545594, 488.0)
SYSTEM_IDS = (1, 2, 3)
TYPES = ("HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "COMMAND_ACK", "MANUAL_CONTROL",
         "SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT", "STATUSTEXT", "PARAM_VALUE")
CLASSES = tuple(hostile.message_class(t) for t in TYPES)
SENDERS = (1, 2, 3, 99, 255, 0)  # source system ids: configured vehicles, strangers, a ground station, 0
COMPONENTS = (1, 1, 190, 0)

#: input kinds -> the :data:`support.hostile.FRAME_MUTATIONS` they apply to one frame
FRAME_KINDS = {"truncated": "truncate", "bitflip": "bitflip", "bad_crc": "bad_crc", "huge_len": "huge_length",
               "unknown_id": "unknown_id"}
KINDS = ("random", "valid_v2", "valid_v1", "truncated", "bitflip", "bad_crc", "huge_len", "unknown_id", "concat")


def random_frame(rng: np.random.Generator, v1: bool) -> bytes:
    """A valid frame of one of :data:`TYPES` with extreme fields, from an assorted sender, any sequence."""
    cls = hostile.pick(rng, CLASSES)
    payload = hostile.random_payload(rng, cls)
    src = (hostile.pick(rng, SENDERS), hostile.pick(rng, COMPONENTS))
    return hostile.frame(cls, payload, int(rng.integers(256)), src, mavlink1=v1)


def make_input(rng: np.random.Generator, kind: str | None = None) -> tuple[str, bytes]:
    """(kind, bytes) for one datagram; ``kind`` (one of :data:`KINDS`) drawn when not given.

    ``random`` is random bytes; ``valid_v2`` / ``valid_v1`` a valid frame; the :data:`FRAME_KINDS` a
    frame (MAVLink 1 three times in ten, except ``unknown_id``) so mutated; ``concat`` such a frame,
    any input and a valid MAVLink 2 frame in one datagram."""
    kind = kind or hostile.pick(rng, KINDS)
    if kind == "random":
        return kind, hostile.random_bytes(rng)
    v1 = kind == "valid_v1" or (kind not in ("valid_v2", "unknown_id") and rng.random() < 0.3)
    buf = random_frame(rng, v1)
    if kind in FRAME_KINDS:
        buf = hostile.mutate_frame(rng, buf, FRAME_KINDS[kind])
    elif kind == "concat":
        buf = hostile.concatenate([buf, make_input(rng)[1], make_input(rng, "valid_v2")[1]])
    elif kind not in ("valid_v2", "valid_v1"):
        raise ValueError(f"unknown input kind {kind!r}")
    return kind, buf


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
