"""The ground station's fast MAVLink path against pymavlink itself, and the O(1) vehicle clock against
a plain least-squares fit."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from gcs.adapters import SETPOINT_MSG_ID, ArduPilot
from gcs.codec import FAST, decode_datagram, encode, pack_payload, to_message
from gcs.commands import Commander
from gcs.links import Link, new_codec
from gcs.station import GroundStation
from gcs.vehicle import VehicleClock
from mavio.geo import TangentPlane
from mavio.urls import parse_url

_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
           "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
           "int64_t": (-2**63, 2**63 - 1)}


def _random_message(cls, rng: np.random.Generator, zeros: bool = False):
    args = []
    for t in cls.fieldtypes:
        if zeros and rng.random() < 0.5:
            args.append(0 if t in _RANGES else 0.0)
        elif t in _RANGES:
            lo, hi = _RANGES[t]
            args.append(int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64)))
        else:  # float / double: values a float32 holds exactly
            args.append(float(np.float32(rng.normal() * 100.0)))
    return cls(*args)


def _same(a, b) -> None:
    assert a.get_type() == b.get_type()
    assert a.to_dict() == b.to_dict()
    assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
    assert a.get_header().__dict__ == b.get_header().__dict__
    assert a.get_crc() == b.get_crc() and a.get_signed() == b.get_signed() == False  # noqa: E712
    assert a == b


def test_every_fast_message_type_decodes_and_encodes_exactly_as_pymavlink():
    rng = np.random.default_rng(7)
    assert {0, 1, 24, 30, 32, 33, 77, 84, 193, 245} <= set(FAST)
    assert 253 not in FAST and 22 not in FAST  # strings and arrays stay with pymavlink
    tx_ref, tx_fast = m2.MAVLink(None, 42, 1), m2.MAVLink(None, 42, 1)
    checked = 0
    for cls in (FAST[i].cls for i in sorted(FAST)):
        for zeros in (False, True):  # zeros: MAVLink 2 trims the payload's trailing zero bytes
            msg = _random_message(cls, rng, zeros)
            ref = msg.pack(tx_ref)
            assert encode(tx_fast, msg) == ref, cls.msgname
            tx_ref.seq = tx_fast.seq = (tx_ref.seq + 1) % 256
            fast, slow = new_codec(255), new_codec(255)
            got, want = decode_datagram(fast, ref), slow.parse_buffer(ref)
            assert len(got) == len(want) == 1, cls.msgname
            _same(got[0], want[0])
            assert fast.total_packets_received == slow.total_packets_received == 1
            assert fast.total_bytes_received == slow.total_bytes_received == len(ref)
            checked += 1
    assert checked == 2 * len(FAST) and checked > 300


def test_a_mixed_datagram_gives_what_pymavlink_gives():
    tx = m2.MAVLink(None, 3, 1)
    parts = [m2.MAVLink_global_position_int_message(1000, 473977420, 85455940, 508000, 20000, 3, -4, 5, 0),
             m2.MAVLink_statustext_message(4, b"PreArm: hello"),  # a string: pymavlink's path
             m2.MAVLink_attitude_message(1000, 0.01, -0.02, 0.3, 0.0, 0.0, 0.1),
             m2.MAVLink_param_value_message(b"SYSID_THISMAV", 3.0, 9, 900, 1)]
    frames = []
    for p in parts:
        frames.append(p.pack(tx))
        tx.seq += 1
    bad_crc = bytearray(frames[2])
    bad_crc[-1] ^= 0xFF
    v1 = m2.MAVLink(None, 3, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    v1_frame = m2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(v1, force_mavlink1=True)
    for data in (b"".join(frames), b"\x00\x01garbage" + b"".join(frames), frames[0] + bytes(bad_crc) + frames[3],
                 v1_frame + frames[0], frames[0] + b"\xfd\x09\x02" + frames[2]):  # bad incompat flags
        fast, slow = new_codec(255), new_codec(255)
        got, want = decode_datagram(fast, data), slow.parse_buffer(data) or []
        assert [m.get_type() for m in got] == [m.get_type() for m in want]
        for a, b in zip(got, want, strict=True):
            if a.get_type() == "BAD_DATA":
                assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
            else:
                assert a.to_dict() == b.to_dict() and a.get_seq() == b.get_seq()
        assert fast.total_packets_received == slow.total_packets_received


def test_a_frame_cut_off_by_the_datagram_end_is_dropped_not_glued_to_the_next():
    tx = m2.MAVLink(None, 3, 1)
    a = m2.MAVLink_global_position_int_message(1000, 1, 2, 3, 4, 5, 6, 7, 8).pack(tx)
    b = m2.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(tx)
    rx = new_codec(255)
    first = decode_datagram(rx, a + b[:20])
    assert [m.get_type() for m in first] == ["GLOBAL_POSITION_INT", "BAD_DATA"]
    assert rx.buf_len() == 0
    second = decode_datagram(rx, b[20:] + b)  # the rest of the cut frame, then a whole one
    assert [m.get_type() for m in second][-1] == "ATTITUDE" and "GLOBAL_POSITION_INT" not in str(second)


def test_extension_fields_from_a_newer_sender_are_cut_like_pymavlink_does():
    tx = m2.MAVLink(None, 3, 1)
    msg = m2.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.5)
    frame = bytearray(msg.pack(tx))
    payload = bytes(frame[10:-2]) + b"\x01\x02\x03\x04"  # 4 bytes of a field this dialect does not know
    header = bytes((0xFD, len(payload))) + bytes(frame[2:10])
    from fastcrc import crc16
    crc = crc16.mcrf4xx(bytes((msg.crc_extra,)), crc16.mcrf4xx(header[1:] + payload, 0xFFFF))
    data = header + payload + struct.pack("<H", crc)
    got, want = decode_datagram(new_codec(255), data), new_codec(255).parse_buffer(data)
    assert got[0].to_dict() == want[0].to_dict() and got[0].yawspeed == pytest.approx(0.5)


def test_the_hot_telemetry_comes_as_values_in_field_order_and_in_order():
    tx = m2.MAVLink(None, 9, 1)
    hb = m2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
    gpi = m2.MAVLink_global_position_int_message(1000, 11, 22, 33, 44, 5, 6, 7, 8)
    data = b""
    for m in (hb, gpi, hb):
        data += m.pack(tx)
        tx.seq += 1
    got = decode_datagram(new_codec(255), data, frozenset({33}))
    assert [type(m) is tuple for m in got] == [False, True, False]
    assert got[1][:5] == (33, 9, 1, 1, (1000, 11, 22, 33, 44, 5, 6, 7, 8))
    _same(to_message(got[1]), new_codec(255).parse_buffer(data)[1])
    # HEARTBEAT's wire order differs from its field order (custom_mode comes first on the wire)
    (item,) = decode_datagram(new_codec(255), data[:12 + 9], frozenset({0}))
    assert item[4] == (2, 3, 0, 0, 4, 3)


def test_the_station_sees_the_same_state_through_values_and_through_objects():
    plane = TangentPlane(47.0, 8.0, 400.0)
    lat, lon, alt = plane.to_geodetic(np.array([3.0, 4.0, 5.0]))
    tx = m2.MAVLink(None, 1, 1)
    frames = []
    for k in range(60):
        msgs = [m2.MAVLink_heartbeat_message(2, 3, 128 | 1, 4, 4, 3)] if k % 10 == 0 else []
        msgs += [m2.MAVLink_global_position_int_message(1000 + 20 * k, round(lat * 1e7), round(lon * 1e7),
                                                        round(alt * 1000), 5000, 100, -200, -50, 0),
                 m2.MAVLink_attitude_message(1000 + 20 * k, 0.1, -0.2, 1.2, 0, 0, 0.05)]
        if k == 30:
            msgs.append(m2.MAVLink_attitude_message(1600, math.nan, 0, 0, 0, 0, 0))  # refused
        buf = b""
        for m in msgs:
            buf += m.pack(tx)
            tx.seq = (tx.seq + 1) % 256
        if k != 40:  # one datagram lost: the sequence numbers tell
            frames.append(buf)
    states = []
    for fields in (True, False):
        station = GroundStation((1,), plane, event=lambda s: None)
        link = station.attach_vehicle_link(Link("udpin:127.0.0.1:9", parse_url("udpin:127.0.0.1:9"), 255))
        if not fields:
            link.on_fields = None
        station.links = [link]
        for k, f in enumerate(frames):
            link.feed(f, ("127.0.0.1", 5000))
            if k == 0:
                assert 1 in station.by_sysid
        v = station.by_sysid[1]
        states.append((v.position_enu.tolist(), v.velocity_enu.tolist(), v.yaw_ned_rad, v.roll_rad, v.yaw_rate_rad_s,
                       v.positions_received, v.seq_lost, v.seq_received, dict(v.rejected), v.clock.latest_s,
                       v.heartbeats, link.rx_messages, sorted(v.last_wall)))
    assert states[0] == states[1]
    assert states[0][0] == pytest.approx([3.0, 4.0, 5.0], abs=0.02)
    assert states[0][6] == 3 and states[0][8] == {"ATTITUDE": 1}  # the lost datagram held 3 messages


def test_setpoint_payloads_pack_like_pymavlink_signed_or_not():
    class V:
        sysid = 3

    a = ArduPilot(Commander())
    frd = np.array([1.0, -2.5, 0.25])
    payload = a.velocity_payload(V(), frd, 123456)
    ref = m2.MAVLink_set_position_target_local_ned_message(123456, 3, 1, 9, 1479, 0, 0, 0, 1.0, -2.5, 0.25,
                                                           0, 0, 0, 0, 0)
    assert pack_payload(m2.MAVLink(None, 255, 190), SETPOINT_MSG_ID, payload) == ref.pack(m2.MAVLink(None, 255, 190))
    assert a.velocity_message(V(), frd, 123456).to_dict() == ref.to_dict()
    key = bytes(range(32))
    signed = pack_payload(new_codec(255, key=key), SETPOINT_MSG_ID, payload)
    rx = new_codec(255, key=key)
    (msg,) = rx.parse_buffer(signed)
    assert msg.get_signed() and msg.to_dict() == ref.to_dict()


def _window(c: VehicleClock) -> tuple[np.ndarray, np.ndarray]:
    w = np.array([s[0] for s in c._samples])
    v = np.array([s[1] for s in c._samples])
    return w, v


@pytest.mark.parametrize("jitter_s", [0.0, 0.002, 0.01, 0.03])
def test_vehicle_clock_matches_a_full_least_squares_fit_and_the_window_maximum(jitter_s):
    rng = np.random.default_rng(3)
    c = VehicleClock()
    worst_rate, worst_offset = 0.0, 0.0
    for k in range(50 * 40):  # 40 s at 50 Hz, speed-up 1 then 4 after 20 s
        speed = 1.0 if k < 1000 else 4.0
        vehicle_s = 10.0 + 0.02 * k
        wall = 1000.0 + (0.02 * k if k < 1000 else 20.0 + 0.02 * (k - 1000) / speed) + rng.uniform(0, jitter_s)
        c.add(int(round(vehicle_s * 1000)), wall)
        if k % 10 == 9 and k > 100 and not 1000 <= k < 1450:  # away from start-up and the speed-up change
            w, v = _window(c)
            fit = np.polyfit(w - w[0], v - v[0], 1)[0]
            worst_rate = max(worst_rate, abs(c.rate - fit) / fit)
            worst_offset = max(worst_offset, abs(np.max(v - c.rate * w) - c._offset))
    assert c.rate == pytest.approx(4.0, rel=0.01)
    assert worst_rate < 0.002  # refitted every 0.2 s: at most that old
    assert worst_offset <= VehicleClock.REKEY_S  # the least-delayed sample, within the bound it is kept to
    assert worst_offset < 0.001 + 0.1 * jitter_s  # and in practice much closer


def test_vehicle_clock_skips_a_second_sample_of_the_same_instant_and_survives_a_reboot():
    c = VehicleClock()
    for k in range(100):
        c.add(1000 + 20 * k, 5.0 + 0.02 * k)
        c.add(1000 + 20 * k, 5.0 + 0.02 * k + 0.0001)  # the ATTITUDE of the same frame
    assert len(c._samples) == 100
    assert c.now_s(7.0) == pytest.approx(3.0, abs=1e-3)
    c.add(500, 7.1)
    assert c.resets == 1 and c.latest_s == 0.5 and c.now_s(7.1) == pytest.approx(0.5)


def test_udp_links_share_one_epoll_reader_and_leave_nothing_behind():
    import asyncio
    import socket

    from gcs.links import _UdpHub, open_link

    ports = [26490, 26491, 26492]  # inside the gcs tests' range

    async def main() -> None:
        got: dict[str, list[int]] = {}
        links = [await open_link(f"udpin:127.0.0.1:{p}", on_message=lambda link, m: got.setdefault(
            link.url, []).append(m.get_seq())) for p in ports]
        loop = asyncio.get_running_loop()
        assert len({id(link._transport._hub) for link in links}) == 1 and loop in _UdpHub._hubs
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = m2.MAVLink(None, 5, 1)
        for k in range(30):  # a backlog of 10 datagrams a socket: read in turn, in order, all of them
            buf = m2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav)
            mav.seq = (mav.seq + 1) % 256
            tx.sendto(buf, ("127.0.0.1", ports[k % 3]))
        for _ in range(100):
            await asyncio.sleep(0.01)
            if sum(map(len, got.values())) == 30:
                break
        assert [got[link.url] for link in links] == [list(range(i, 30, 3)) for i in range(3)]
        links[0].close()
        tx.sendto(m2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mav), ("127.0.0.1", ports[1]))
        await asyncio.sleep(0.05)
        assert len(got[links[1].url]) == 11
        for link in links[1:]:
            link.close()
        assert loop not in _UdpHub._hubs
        tx.close()

    asyncio.run(main())
