"""The compiled receive and send paths (gcs.telemetry) against the Python paths they stand in for,
over real UDP sockets on 127.0.0.1 (ports 38000-38199)."""

from __future__ import annotations

import asyncio
import math
import socket

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v10 import ardupilotmega as m1
from pymavlink.dialects.v20 import ardupilotmega as m2

from gcs import telemetry
from gcs.adapters import SETPOINT_MSG_ID, ArduPilot
from gcs.commands import Commander
from gcs.links import Link, after_receive, open_link, send_payloads
from gcs.station import GroundStation
from gcs.vehicle import fleet_positions, fleet_yaws
from mavio.geo import TangentPlane
from mavio.urls import parse_url
from rundir.tlog import TlogWriter

PLANE = TangentPlane(47.0, 8.0, 400.0)


def _datagrams(sysid: int = 1, n: int = 60, t0_ms: int = 1000, enu=(3.0, 4.0, 5.0)) -> list[bytes]:
    """A vehicle's telemetry: GLOBAL_POSITION_INT + ATTITUDE every 20 ms, a HEARTBEAT every tenth datagram
    (its custom mode counting up), a gimbal's HEARTBEAT (component 154: not the autopilot's), one refused
    ATTITUDE (NaN) and one datagram lost (the sequence numbers tell)."""
    lat, lon, alt = PLANE.to_geodetic(np.array(enu))
    tx = m2.MAVLink(None, sysid, 1)
    gimbal = m2.MAVLink(None, sysid, 154)
    out = []
    for k in range(n):
        msgs = [m2.MAVLink_heartbeat_message(2, 3, 128 | 1, 4 + k, 4, 3)] if k % 10 == 0 else []
        msgs += [m2.MAVLink_global_position_int_message(t0_ms + 20 * k, round(lat * 1e7), round(lon * 1e7),
                                                        round(alt * 1000), 5000, 100 + k, -200, -50, 0),
                 m2.MAVLink_attitude_message(t0_ms + 20 * k, 0.1, -0.2, 1.2 + 0.001 * k, 0, 0, 0.05)]
        if k == 30:
            msgs.append(m2.MAVLink_attitude_message(t0_ms + 600, math.nan, 0, 0, 0, 0, 0))
        buf = b""
        for m in msgs:
            buf += m.pack(tx)
            tx.seq = (tx.seq + 1) % 256
        if k == 15:
            buf += m2.MAVLink_heartbeat_message(26, 8, 0, 77, 0, 3).pack(gimbal)
        if k != 40:
            out.append(buf)
    return out


def _state(station: GroundStation, sysid: int = 1) -> tuple:
    v = station.by_sysid[sysid]
    return (v.position_enu.tolist(), v.velocity_enu.tolist(), v.position_t_s, v.relative_alt_m, v.yaw_ned_rad,
            v.roll_rad, v.pitch_rad, v.yaw_rate_rad_s, v.positions_received, v.seq_lost, v.seq_received,
            v.recent_loss, v.rejected, v.clock.latest_s, len(v.clock._samples), v.heartbeats, v.base_mode,
            v.custom_mode, v.autopilot, v.mav_type, v.system_status, v.link.rx_messages, v.link.rx_bad,
            sorted(v.last_wall))


def _python_path(datagrams: list[bytes]) -> GroundStation:
    station = GroundStation((1,), PLANE, event=lambda s: None)
    link = station.attach_vehicle_link(Link("udpin:127.0.0.1:9", parse_url("udpin:127.0.0.1:9"), 255))
    station.links = [link]
    for d in datagrams:
        link.feed(d, ("127.0.0.1", 5000))
    return station


async def _over_udp(port: int, datagrams: list[bytes], pause_every: int = 1, tlog=None,
                    before=None) -> tuple[GroundStation, Link]:
    """A station on udpin:port, fed ``datagrams`` from one vehicle socket (the loop runs after every
    ``pause_every`` datagrams, so several arrive in one batch when it is > 1)."""
    station = GroundStation((1, 2), PLANE, event=lambda s: None, tlog=tlog)
    await station.open_vehicle_links([f"udpin:127.0.0.1:{port}"])
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", port + 1))
    try:
        for k, d in enumerate(datagrams):
            veh.sendto(d, ("127.0.0.1", port))
            if k == 0 or (k + 1) % pause_every == 0:
                await asyncio.sleep(0.002)
            if k == 0 and before is not None:
                await before(station)
        await asyncio.sleep(0.05)
    finally:
        veh.close()
    return station, station.links[0]


def _fast_count(link: Link) -> int:
    lane, fd = link._lane()
    return int(lane.rx[fd, 0])


def test_the_kernel_leaves_the_same_state_as_the_python_path():
    data = _datagrams()
    ref = _state(_python_path(data))

    async def main():
        station, link = await _over_udp(38000, data)
        got, fast = _state(station), _fast_count(link)
        station.close()
        return got, fast, link.rx_messages

    got, fast, rx_after_close = asyncio.run(main())
    assert got == ref
    assert ref[9] == 3 and ref[12] == {"ATTITUDE": 1} and ref[8] == 59
    assert ref[15] == 5 and ref[17] == 4 + 50 and ref[18] == 3 and ref[19] == 2  # the autopilot's heartbeats only
    # 59 datagrams arrive: 118 telemetry messages, 5 heartbeats, the gimbal's and the refused attitude; all
    # but the first datagram (the discovery, 3 messages) are the kernel's
    assert got[21] == 125 and fast == 125 - 3
    assert rx_after_close == got[21]  # the kernel's count stays with the link after its socket is gone


def test_a_batch_keeps_each_vehicles_order_when_part_of_it_goes_to_python():
    """Datagrams queued together: one with a HEARTBEAT goes to Python, the later ones must not be
    applied before it (the last position wins, the clock never goes back)."""
    data = _datagrams(n=30)
    ref = _state(_python_path(data))

    async def main():
        station, _ = await _over_udp(38010, data, pause_every=15)
        return _state(station)

    assert asyncio.run(main()) == ref


def test_corrupt_signed_and_mavlink1_datagrams_go_to_python_and_are_counted_there():
    good = _datagrams(n=3)
    gpi = m2.MAVLink_global_position_int_message(5000, 0, 0, 0, 0, 0, 0, 0, 0).pack(m2.MAVLink(None, 1, 1))
    bad_crc = gpi[:-1] + bytes([gpi[-1] ^ 0xFF])
    mav1 = m1.MAVLink_global_position_int_message(6000, 0, 0, 0, 0, 0, 0, 0, 0).pack(m1.MAVLink(None, 1, 1))
    signer = m2.MAVLink(None, 1, 1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signed = m2.MAVLink_global_position_int_message(7000, 0, 0, 0, 0, 0, 0, 0, 0).pack(signer)
    cut = good[1][:-3]
    data = good + [bad_crc, mav1, signed, cut, b"\x00garbage"]
    ref = _state(_python_path(data))

    async def main():
        station, link = await _over_udp(38020, data)
        return _state(station), _fast_count(link)

    got, fast = asyncio.run(main())
    assert got == ref
    assert fast == 2 * 2  # the two good datagrams after the discovery; everything after them is pymavlink's
    assert got[22] >= 2  # bad CRC and the cut frame: BAD_DATA


def test_a_message_waiter_gets_its_object_and_the_vehicle_returns_to_the_kernel():
    data = _datagrams(n=40)
    box = {}

    async def before(station):
        v = station.by_sysid[1]
        box["fut"] = v.wait_message("ATTITUDE", lambda m: m.time_boot_ms >= 1100)
        box["hb"] = v.next_heartbeat()
        box["table"], box["row"] = v.fleet_row

    async def main():
        station, link = await _over_udp(38030, data, before=before)
        return box["fut"].result(), box["hb"].result(), _fast_count(link)

    msg, hb, fast = asyncio.run(main())
    assert msg.get_type() == "ATTITUDE" and msg.time_boot_ms == 1100
    assert hb.get_type() == "HEARTBEAT" and hb.custom_mode == 14  # the one at k = 10
    assert box["table"].i[box["row"], telemetry.WANTS] == 0 and box["table"].i[box["row"], telemetry.HB_WANTS] == 0
    assert fast > 40  # back on the fast lane after the waiter had its message


def test_every_frame_the_kernel_takes_is_in_the_tlog(tmp_path):
    data = _datagrams(n=30)
    path = tmp_path / "t.tlog"

    async def main():
        tlog = TlogWriter(path)
        station, link = await _over_udp(38040, data, tlog=tlog)
        fast = _fast_count(link)
        station.close()
        tlog.close()
        return link.rx_messages, link.tx_messages, fast

    rx, tx, fast = asyncio.run(main())
    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    seen = {"from_vehicle": 0, "to_vehicle": 0}
    while (m := mlog.recv_msg()) is not None:
        seen["from_vehicle" if m.get_srcSystem() == 1 else "to_vehicle"] += 1
    assert seen["from_vehicle"] == rx == 2 * 30 + 3 + 1  # 30 datagrams, 3 heartbeats, the gimbal's
    assert seen["to_vehicle"] == tx
    assert fast == rx - 3  # all but the discovery datagram


def test_two_vehicles_on_one_port_from_two_addresses_are_both_right():
    """A udpin link that two vehicles talk to from different ports: no single peer, so Python decodes."""
    a, b = _datagrams(1, n=20), _datagrams(2, n=20, enu=(-7.0, 1.0, 9.0))

    async def main():
        station = GroundStation((1, 2), PLANE, event=lambda s: None)
        await station.open_vehicle_links(["udpin:127.0.0.1:38050"])
        s1, s2 = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        s1.bind(("127.0.0.1", 38051))
        s2.bind(("127.0.0.1", 38052))
        for da, db in zip(a, b, strict=True):
            s1.sendto(da, ("127.0.0.1", 38050))
            s2.sendto(db, ("127.0.0.1", 38050))
            await asyncio.sleep(0.002)
        await asyncio.sleep(0.05)
        s1.close()
        s2.close()
        return station, _fast_count(station.links[0])

    station, fast = asyncio.run(main())
    v1, v2 = station.by_sysid[1], station.by_sysid[2]
    assert v1.position_enu == pytest.approx([3.0, 4.0, 5.0], abs=0.02)
    assert v2.position_enu == pytest.approx([-7.0, 1.0, 9.0], abs=0.02)
    assert v1.positions_received == 20 and v2.positions_received == 20 and v1.seq_lost == v2.seq_lost == 0
    assert station.links[0]._peer_of == {1: ("127.0.0.1", 38051), 2: ("127.0.0.1", 38052)}
    assert fast == 0


def test_send_payloads_sends_what_send_payload_sends():
    a = ArduPilot(Commander())

    class V:
        def __init__(self, sysid):
            self.sysid = sysid

    async def main():
        vehicles = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
        for k, s in enumerate(vehicles):
            s.bind(("127.0.0.1", 38110 + k))
            s.settimeout(2.0)
        links = [await open_link(f"udpin:127.0.0.1:{38100 + k}") for k in range(4)]
        links.append(await open_link("udpout:127.0.0.1:38113"))
        idle = await open_link("udpin:127.0.0.1:38104")  # nobody has talked to it: nowhere to send
        for k in range(3):
            vehicles[k].sendto(b"hello", ("127.0.0.1", 38100 + k))
        await asyncio.sleep(0.05)
        everyone = links[:3] + [links[4], idle]
        payloads = [a.velocity_payload(V(k + 1), (0.5 * k, -1.0, 0.25), 1000 + k) for k in range(5)]
        got = []
        for rnd in range(2):  # first the compiled loop, then link by link: the same bytes, sequence numbers on
            if rnd == 0:
                send_payloads(everyone, SETPOINT_MSG_ID, payloads, [1, 2, 3, 4, 5])
            else:
                for link, p, t in zip(everyone, payloads, [1, 2, 3, 4, 5], strict=True):
                    link.send_payload(SETPOINT_MSG_ID, p, t)
            got.append([vehicles[k].recv(512) for k in (0, 1, 2, 3)])
        for link in links + [idle]:
            link.close()
        for s in vehicles:
            s.close()
        return got, [(link.tx_messages, link.tx_dropped, link.mav.seq) for link in everyone]

    got, counts = asyncio.run(main())
    first, second = got
    for f, s in zip(first, second, strict=True):
        assert f[4] + 1 == s[4] and f[:4] == s[:4] and f[5:-2] == s[5:-2]
        (msg,) = m2.MAVLink(None, 255, 190).parse_buffer(f)
        assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert counts == [(2, 0, 2)] * 4 + [(0, 2, 2)]


def test_the_fleet_helpers_read_the_table_and_the_listener_runs_after_each_batch():
    calls = []

    async def main():
        remove = after_receive(lambda: calls.append(1))
        station, _ = await _over_udp(38060, _datagrams(n=10))
        remove()
        n = len(calls)
        await _over_udp(38070, _datagrams(n=3))
        assert len(calls) == n
        return station

    station = asyncio.run(main())
    v = station.by_sysid[1]
    assert len(calls) >= 9
    assert fleet_yaws([v]).tolist() == [v.yaw_ned_rad]
    pos = fleet_positions([v], 0.0, wall_s=v.last_wall["GLOBAL_POSITION_INT"])
    assert pos[0] == pytest.approx(v.position_enu, abs=0.05)


def test_a_table_grows_without_moving_its_rows():
    t = telemetry.FleetTable(1)
    rows = [t.allocate(47.0, 8.0, 400.0, PLANE.metres_per_degree) for _ in range(20)]
    v = np.array([1000, 470000000, 80000000, 400000, 0, 100, 0, 0, 0], dtype=float)
    for r in rows:
        v[0] += 20
        assert t.apply(r, telemetry.MSG_GLOBAL_POSITION_INT, 1, r, v, 1.0 + r) == telemetry.OK
    assert t.rows == 20 and len(t.f) >= 20
    assert t.f[rows, telemetry.POS_T].tolist() == pytest.approx([1.02 + 0.02 * r for r in rows], abs=1e-12)
    assert np.all(t.i[rows, telemetry.HAS_POS] == 1)


def test_velocity_payloads_are_the_bytes_velocity_payload_packs_for_each_autopilot():
    from gcs.adapters import PX4, velocity_payloads
    from gcs.links import send_payload_rows

    class V:
        def __init__(self, sysid):
            self.sysid = sysid

    vs = [V(k + 1) for k in range(4)]
    adapters = [ArduPilot(Commander()), PX4(Commander()), ArduPilot(Commander()), PX4(Commander())]
    frd = np.array([[0.5, -1.0, 0.25], [1e-9, 0.0, -3.0], [12.5, 7.0, 0.0], [-0.1, 0.2, 0.3]])
    stamps = np.array([0, 1000, 2**32 + 5, 123456789])
    rows = velocity_payloads(vs, adapters, frd, stamps)
    assert rows.shape == (4, 53)
    for k in range(4):
        assert rows[k].tobytes() == adapters[k].velocity_payload(vs[k], frd[k], int(stamps[k]))
    with pytest.raises(ValueError, match="3 payloads of 53 bytes expected"):
        send_payload_rows([None] * 3, SETPOINT_MSG_ID, rows, [1, 2, 3])
