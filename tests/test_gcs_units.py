"""Unit tests of the ground station's pieces: URLs and transports, tlog, projection and clock,
commands, human input, supervisor, forwarding. Sockets only on 127.0.0.1 ports 26200-26399."""

from __future__ import annotations

import asyncio
import math
import os
import socket
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m2

from gcs.commands import Commander, CommandError, CommandTimeoutError
from gcs.forward import Forwarder
from gcs.human import HumanInput
from gcs.links import open_link
from gcs.loop import Pacer, goto_velocity
from gcs.supervisor import Level, Supervisor, VehicleHealth
from gcs.vehicle import VehicleClock, VehicleState
from mavio.errors import LinkError
from mavio.geo import TangentPlane
from mavio.signing import signing_timestamp
from mavio.urls import parse_url
from rundir.tlog import TlogWriter

VEH = m2.MAVLink(None, srcSystem=7, srcComponent=1)


# -- URLs and links -------------------------------------------------------------------------------

def test_parse_url_kinds_and_errors():
    assert parse_url("udpin:127.0.0.1:14600").kind == "udpin"
    a = parse_url("udpout:127.0.0.1:14540")
    assert (a.kind, a.host, a.port) == ("udpout", "127.0.0.1", 14540)
    assert parse_url("tcp:127.0.0.1:5760").kind == "tcp"
    s = parse_url("/dev/ttyUSB0,57600")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 57600)
    assert parse_url("serial:///dev/ttyACM0:115200").baud == 115200
    with pytest.raises(LinkError, match="port 'x' is not an integer"):
        parse_url("udpout:127.0.0.1:x")
    with pytest.raises(LinkError, match="out of range"):
        parse_url("tcp:127.0.0.1:70000")
    assert parse_url("/dev/ttyUSB0").baud == 115200  # pymavlink's default
    with pytest.raises(LinkError, match="unsupported baud rate 1234"):
        parse_url("/dev/ttyUSB0,1234")
    with pytest.raises(LinkError, match="unknown link type"):
        parse_url("http://x")


def test_udpin_replies_to_last_peer_and_counts_bad_bytes():
    async def main():
        got = []
        link = await open_link("udpin:127.0.0.1:26200", 255, lambda lk, m: got.append(m))
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        # before any peer: nothing can be sent, and that is counted
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        assert link.tx_dropped == 1
        s.sendto(m2.MAVLink_heartbeat_message(2, 3, 0, 4, 3, 3).pack(VEH) + b"\xfd\x01garbage", ("127.0.0.1", 26200))
        await asyncio.sleep(0.1)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].get_srcSystem() == 7
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.sleep(0.05)
        data = s.recv(1000)
        msg = m2.MAVLink(None).parse_buffer(data)[0]
        assert msg.get_srcSystem() == 255 and msg.type == 6
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.sleep(0.05)
        assert m2.MAVLink(None).parse_buffer(s.recv(1000))[0].get_seq() == msg.get_seq() + 1
        assert link.tx_messages == 2 and link.rx_messages == 1
        link.close()
        s.close()

    asyncio.run(main())


def test_udpin_with_several_systems_sends_each_its_own_messages():
    async def main():
        link = await open_link("udpin:127.0.0.1:26203", 255, lambda lk, m: None)
        socks = {}
        for sysid in (1, 2):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
            mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
            s.sendto(m2.MAVLink_heartbeat_message(2, 3, 0, 4, 3, 3).pack(mav), ("127.0.0.1", 26203))
            socks[sysid] = s
        await asyncio.sleep(0.1)
        link.send(m2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        link.send(m2.MAVLink_command_long_message(2, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0))
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # broadcast: both
        await asyncio.sleep(0.1)
        got = {}
        for sysid, s in socks.items():
            rx = m2.MAVLink(None)
            msgs = []
            while True:
                try:
                    msgs += rx.parse_buffer(s.recv(1000)) or []
                except BlockingIOError:
                    break
            got[sysid] = [(m.get_type(), getattr(m, "command", None)) for m in msgs]
            s.close()
        link.close()
        return got

    got = asyncio.run(main())
    assert got == {1: [("COMMAND_LONG", 400), ("HEARTBEAT", None)], 2: [("COMMAND_LONG", 176), ("HEARTBEAT", None)]}


def test_signed_link_accepts_only_correctly_signed_input(tmp_path):
    from mavio.keys import load_key as load_signing_key

    key = bytes(range(32))
    (tmp_path / "k.hex").write_text(key.hex() + "\n")
    assert load_signing_key(str(tmp_path / "k.hex")) == key
    (tmp_path / "bad").write_bytes(b"short")
    with pytest.raises(LinkError, match="must hold exactly 32 bytes"):
        load_signing_key(str(tmp_path / "bad"))

    async def main():
        got = []
        link = await open_link("udpin:127.0.0.1:26204", 255, lambda lk, m: got.append(m.get_srcSystem()), key=key,
                               link_id=3)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        for sysid, k in ((1, key), (2, None), (3, bytes(32))):  # right key, unsigned, wrong key
            mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
            if k is not None:
                mav.signing.secret_key = k
                mav.signing.sign_outgoing = True
                mav.signing.timestamp = signing_timestamp()  # 10 us since 2015
            s.sendto(m2.MAVLink_heartbeat_message(2, 3, 0, 4, 3, 3).pack(mav), ("127.0.0.1", 26204))
        await asyncio.sleep(0.1)
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.sleep(0.05)
        reply = s.recv(1000)
        stats = link.stats()
        link.close()
        s.close()
        return got, reply, stats

    got, reply, stats = asyncio.run(main())
    assert got == [1]
    assert stats["rx_bad"] == 2 and stats["rx_bad_signature"] == 1 and stats["rx_unsigned_rejected"] >= 1
    # what we send is signed (incompat flag 1, 13-byte signature, link id 3) and verifies with the key
    assert reply[2] & 1 and reply[-13] == 3
    rx = m2.MAVLink(None)
    rx.signing.secret_key = key
    assert rx.parse_buffer(reply)[0].get_type() == "HEARTBEAT" and rx.signing.goodsig_count == 1


def test_tcp_and_serial_links_carry_mavlink():
    async def main():
        got = []
        server_rx = []

        async def serve(reader, writer):
            writer.write(m2.MAVLink_heartbeat_message(2, 3, 0, 4, 3, 3).pack(VEH))
            await writer.drain()
            server_rx.append(await reader.read(1000))
            writer.close()

        server = await asyncio.start_server(serve, "127.0.0.1", 26201)
        link = await open_link("tcp:127.0.0.1:26201", 255, lambda lk, m: got.append(m))
        link.send(m2.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        await asyncio.sleep(0.2)
        assert got and got[0].get_type() == "HEARTBEAT"
        assert m2.MAVLink(None).parse_buffer(server_rx[0])[0].command == 400
        link.close()
        server.close()

        # serial: a pseudo-terminal stands in for a radio
        master, slave = os.openpty()
        ser_got = []
        link = await open_link(f"{os.ttyname(slave)},57600", 255, lambda lk, m: ser_got.append(m))
        os.write(master, m2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(VEH))
        link.send(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.sleep(0.2)
        assert ser_got and ser_got[0].autopilot == 12
        assert m2.MAVLink(None).parse_buffer(os.read(master, 1000))[0].type == 6
        link.close()
        os.close(master)
        os.close(slave)

    asyncio.run(main())


def test_tcp_link_reconnects_after_the_peer_drops_it():
    async def main():
        got = []
        accepted = []

        async def serve(reader, writer):
            accepted.append(1)
            writer.write(m2.MAVLink_heartbeat_message(2, 3, 0, len(accepted), 3, 3).pack(VEH))
            await writer.drain()
            if len(accepted) == 1:
                writer.close()  # the first connection drops at once
            else:
                await reader.read(1000)

        server = await asyncio.start_server(serve, "127.0.0.1", 26205)
        link = await open_link("tcp:127.0.0.1:26205", 255, lambda lk, m: got.append(m.custom_mode))
        for _ in range(40):
            await asyncio.sleep(0.05)
            if len(got) >= 2:
                break
        reconnects = link.reconnects
        link.close()
        server.close()
        return got, reconnects

    got, reconnects = asyncio.run(main())
    assert got == [1, 2] and reconnects == 1


def test_open_link_errors_name_the_url():
    async def main():
        with pytest.raises(LinkError, match="tcp:127.0.0.1:26202: cannot connect"):
            await open_link("tcp:127.0.0.1:26202", connect_timeout_s=0.2)
        with pytest.raises(LinkError, match="/dev/nonexistent-tty,57600: cannot open"):
            await open_link("/dev/nonexistent-tty,57600")

    asyncio.run(main())


def test_tlog_is_readable_by_pymavlink(tmp_path):
    path = tmp_path / "t.tlog"
    w = TlogWriter(path)
    mav = m2.MAVLink(None, srcSystem=3, srcComponent=1)
    for k in range(5):
        w.write(m2.MAVLink_attitude_message(1000 * k, 0, 0, 0.1 * k, 0, 0, 0).pack(mav), t_wall_s=1.7e9 + k)
    w.close()
    mlog = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := mlog.recv_match(type="ATTITUDE")) is not None:
        msgs.append(m)
    assert [round(m.yaw, 3) for m in msgs] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert msgs[2]._timestamp == pytest.approx(1.7e9 + 2, abs=1e-5)


# -- state --------------------------------------------------------------------------------------

def test_tangent_plane_matches_wgs84_radii_and_round_trips():
    plane = TangentPlane(47.397742, 8.545594, 488.0)
    m, n = plane.radii_m
    e2 = 6.69437999014e-3
    assert n / m == pytest.approx(1 + e2 * math.cos(math.radians(47.397742)) ** 2 / (1 - e2), rel=1e-9)
    # one arc-second of latitude is about 30.9 m at this latitude
    assert plane.to_enu(47.397742 + 1 / 3600, 8.545594, 488.0)[1] == pytest.approx(30.88, abs=0.05)
    p = np.array([12.3, -45.6, 7.8])
    assert plane.to_enu(*plane.to_geodetic(p)) == pytest.approx(p, abs=1e-6)


def test_vehicle_clock_estimates_speedup_and_ignores_late_packets():
    c = VehicleClock()
    for k in range(200):
        wall = 100.0 + 0.01 * k
        delay = 0.004 if k % 3 else 0.0  # jitter: some packets late by 4 ms wall
        c.add(int((5.0 + 5 * (wall - 100.0)) * 1000), wall + delay)
    assert c.rate == pytest.approx(5.0, rel=0.02)
    assert c.now_s(102.0) == pytest.approx(15.0, abs=0.03)
    c.add(1000, 102.1)  # reboot: time_boot_ms went back
    assert c.resets == 1 and c.latest_s == 1.0


def test_vehicle_state_from_messages():
    plane = TangentPlane(47.0, 8.0, 400.0)
    v = VehicleState(7, None, plane)
    lat, lon, alt = plane.to_geodetic(np.array([3.0, 4.0, 5.0]))
    mav = m2.MAVLink(None, srcSystem=7, srcComponent=1)
    for msg in (m2.MAVLink_heartbeat_message(2, 3, 128 | 1, 4, 4, 3),
                m2.MAVLink_global_position_int_message(2000, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                                                       5000, 100, -200, -50, 0),
                m2.MAVLink_attitude_message(2010, 0, 0, 1.2, 0, 0, 0)):
        msg.pack(mav)
        v.handle(msg, wall_s=10.0)
    assert v.armed and v.custom_mode == 4
    assert v.position_enu == pytest.approx([3.0, 4.0, 5.0], abs=0.02)
    assert v.velocity_enu == pytest.approx([-2.0, 1.0, 0.5])  # NED cm/s -> ENU m/s
    assert v.yaw_ned_rad == pytest.approx(1.2)
    assert v.age_s("ATTITUDE", 10.5) == pytest.approx(0.5) and math.isinf(v.age_s("SYS_STATUS"))
    # local position with an offset (motion capture)
    w = VehicleState(8, None, plane, local_offset_enu=np.array([10.0, 0.0, 0.0]))
    w.handle(m2.MAVLink_local_position_ned_message(100, 1.0, 2.0, -3.0, 0, 0, 0), wall_s=1.0)
    assert w.position_enu == pytest.approx([12.0, 1.0, 3.0])


def test_pacer_ticks_on_vehicle_time_and_skips_late_ticks():
    class FakeClock:
        rate = 1.0
        t = 0.0

        def now_s(self):
            return self.t

    c = FakeClock()
    p = Pacer(c, 20.0)

    async def main():
        c.t = 10.0
        t0, _ = await p.next_tick()
        c.t = 10.06
        t1, dt1 = await p.next_tick()
        c.t = 10.31  # the ground station stalled for 5 ticks
        t2, dt2 = await p.next_tick()
        return t0, t1, dt1, t2, dt2

    t0, t1, dt1, t2, dt2 = asyncio.run(main())
    assert t0 == pytest.approx(10.0) and t1 == pytest.approx(10.05) and dt1 == pytest.approx(0.05)
    assert t2 == pytest.approx(10.3) and dt2 == pytest.approx(0.25) and p.skipped == 4


def test_goto_velocity_saturates():
    v = goto_velocity(np.zeros((2, 3)), np.array([[10.0, 0, 0], [0.1, 0, 0]]), 0.8, 1.0)
    assert v == pytest.approx(np.array([[1.0, 0, 0], [0.08, 0, 0]]))


# -- commands -----------------------------------------------------------------------------------

class AckLink:
    """A link whose 'vehicle' answers commands through a script."""

    def __init__(self, commander, script):
        self.commander = commander
        self.script = list(script)  # per send: None (silence) or a MAV_RESULT
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)
        r = self.script.pop(0) if self.script else None
        if r is not None:
            ack = m2.MAVLink_command_ack_message(msg.command, r, 0, 0, 255, 190)
            asyncio.get_running_loop().call_soon(self.commander.handle_ack, msg.target_system, ack)


def test_command_retries_then_succeeds_and_increments_confirmation():
    c = Commander(timeout_s=0.05, retries=3)
    link = AckLink(c, [None, None, 0])
    ack = asyncio.run(c.command(link, 3, 400, (1,)))
    assert ack.result == 0
    assert [m.confirmation for m in link.sent] == [0, 1, 2]


def test_command_errors_are_typed_and_name_vehicle_command_result():
    c = Commander(timeout_s=0.03, retries=2)
    with pytest.raises(CommandTimeoutError, match=r"vehicle 3: MAV_CMD_COMPONENT_ARM_DISARM \(400\) failed: no ACK "
                                                  r"after 3 attempts") as ei:
        asyncio.run(c.command(AckLink(c, []), 3, 400, (1,)))
    assert isinstance(ei.value, TimeoutError) and ei.value.result is None and ei.value.vehicle == 3
    link = AckLink(c, [4])
    with pytest.raises(CommandError, match="MAV_RESULT_FAILED after 1 attempt") as ei:
        asyncio.run(c.command(link, 5, 176, (1, 4)))
    assert ei.value.result == 4 and ei.value.command == 176 and len(link.sent) == 1
    # TEMPORARILY_REJECTED is retried; IN_PROGRESS keeps waiting for the final answer
    assert asyncio.run(c.command(AckLink(c, [1, 0]), 5, 22, ())).result == 0

    class Progress(AckLink):
        def send(self, msg):
            self.sent.append(msg)
            loop = asyncio.get_running_loop()
            loop.call_soon(c.handle_ack, 5, m2.MAVLink_command_ack_message(msg.command, 5, 0, 0, 255, 190))
            loop.call_later(0.05, c.handle_ack, 5, m2.MAVLink_command_ack_message(msg.command, 0, 0, 0, 255, 190))

    pl = Progress(c, [])
    assert asyncio.run(c.command(pl, 5, 22, ())).result == 0 and len(pl.sent) == 1
    with pytest.raises(ValueError, match="7 parameters"):
        asyncio.run(c.command(pl, 5, 22, tuple(range(8))))


# -- human input --------------------------------------------------------------------------------

def manual(sender: int, target: int, x=0, y=0, z=500, r=0):
    msg = m2.MAVLink_manual_control_message(target, x, y, z, r, 0)
    msg.pack(m2.MAVLink(None, srcSystem=sender, srcComponent=190))
    return msg


def test_human_input_acceptance_rules_and_counters():
    h = HumanInput(leader_sysid=1, max_speed_m_s=1.5, frame="world", timeout_s=0.5, deadband=0.05)
    assert not h.handle(manual(254, 1, x=1000), wall_s=0.0)  # sender not allowed
    assert not h.handle(manual(255, 2, x=1000), wall_s=0.0)  # addressed to a follower
    assert not h.handle(manual(255, 1, x=1000, z=-1), wall_s=0.0)  # ArduCopter drops z < 0 too
    assert h.velocity_enu(0.0, wall_s=0.0) == pytest.approx(np.zeros(3))
    assert h.handle(manual(255, 1, x=1000), wall_s=0.0)
    assert h.handle(manual(255, 0, x=1000), wall_s=0.0)  # broadcast target
    assert h.counters() == {"accepted": 2, "rejected_sender": 1, "rejected_target": 1, "rejected_value": 1}
    # world frame: stick forward = north
    assert h.velocity_enu(1.0, wall_s=0.1) == pytest.approx([0.0, 1.5, 0.0])
    # stale after timeout_s
    assert h.velocity_enu(1.0, wall_s=0.6) == pytest.approx(np.zeros(3))


def test_human_input_deadband_frames_and_speed_limit():
    h = HumanInput(1, 2.0, "heading", 0.5, 0.1)
    h.handle(manual(255, 1, x=50, y=-80, z=540), wall_s=0.0)  # all inside the deadband
    assert not h.active(0.0) and h.velocity_enu(0.0, 0.0) == pytest.approx(np.zeros(3))
    h.handle(manual(255, 1, x=550), wall_s=0.0)  # half stick -> (0.55 - 0.1) / 0.9 = 0.5
    # heading frame, leader yaw 90 deg (facing east): forward = east
    assert h.velocity_enu(math.pi / 2, 0.0) == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)
    h.handle(manual(255, 1, y=1000, z=1000), wall_s=0.0)  # right + full up, facing east -> south + up
    u = h.velocity_enu(math.pi / 2, 0.0)
    assert np.linalg.norm(u) == pytest.approx(2.0)
    assert u == pytest.approx([0.0, -math.sqrt(2), math.sqrt(2)], abs=1e-9)
    with pytest.raises(ValueError, match="heading or world"):
        HumanInput(1, 1.0, "body", 0.5, 0.1)


# -- supervisor ---------------------------------------------------------------------------------

def make_supervisor():
    from scenario.model import Safety

    safety = Safety(warn_bound_ratio=0.8, hold_bound_ratio=0.9, land_bound_ratio=0.97, min_pair_distance_m=0.5,
                    stale_telemetry_s=1.0, geofence_margin_m=1.0, max_tilt_deg=45.0, tracking_error_xy_m_s=2.0,
                    tracking_error_z_m_s=1.0, max_yaw_rate_rad_s=0.5, tracking_time_s=1.0, max_link_loss=0.2)
    ws = SimpleNamespace(center_m=(0.0, 0.0, 10.0), radius_m=20.0, floor_z_m=0.0)
    return Supervisor(safety, ws)


def ok_health(n=3):
    return [VehicleHealth(k + 1, 0.1, True, "GUIDED") for k in range(n)]


def test_supervisor_escalates_with_reasons():
    s = make_supervisor()
    p = np.array([[0.0, 0, 10], [2.0, 0, 10], [0, 2.0, 10]])
    assert s.check(p, ok_health(), 0.5).level == Level.OK
    d = s.check(p, ok_health(), 0.85, (1, 0))
    assert d.level == Level.WARN and "on edge (1, 0)" in d.reasons[0]
    assert s.check(p, ok_health(), 0.86).level == Level.OK  # warned once per crossing
    assert s.check(p, ok_health(), 0.92).level == Level.HOLD
    assert s.check(p, ok_health(), 0.98).level == Level.LAND
    h = ok_health()
    h[1] = VehicleHealth(2, 1.5, True, "GUIDED")
    d = s.check(p, h)
    assert d.level == Level.HOLD and "vehicle 2 lost: no position for 1.5 s" in d.reasons[0]
    h[1] = VehicleHealth(2, 0.4, True, "GUIDED")  # late but not yet stale: named in the bound-ratio reason
    late = "bound ratio 0.950 >= hold_bound_ratio 0.9 (late positions: vehicle 2 0.40 s)"
    assert s.check(p, h, 0.95).reasons == [late]
    h[1] = VehicleHealth(2, 0.1, False, "LOITER")
    assert "vehicle 2 lost: left the offboard mode (now LOITER)" in s.check(p, h).reasons[0]
    assert s.check(p, h, check_modes=False).level == Level.OK
    close = p.copy()
    close[1] = [0.3, 0, 10]
    assert "pair distance 1-2 = 0.30 m" in s.check(close, ok_health()).reasons[0]
    out = p.copy()
    out[2] = [0, 19.5, 10]  # inside the sphere but inside the margin
    assert "geofence: vehicle 3" in s.check(out, ok_health()).reasons[0]
    low = p.copy()
    low[0, 2] = 0.5
    assert "below the floor" in s.check(low, ok_health()).reasons[0]


# -- forwarding ---------------------------------------------------------------------------------

class RawLink:
    def __init__(self, url):
        self.url = url
        self.raw = []

    def send_raw(self, buf, target=None):
        self.raw.append(bytes(buf))


def test_forward_routes_by_target_and_turns_manual_control_into_human_input():
    v1, v2, ui = RawLink("v1"), RawLink("v2"), RawLink("ui")
    links = {1: [v1], 2: [v2], 0: [v1, v2]}
    human = []
    f = Forwarder(lambda t: links.get(t, []), lambda msg, src, link: human.append((msg.x, src, link)) or True)
    f.add(ui)
    gcs = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    cmd = m2.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    cmd.pack(gcs)
    f.on_message(ui, cmd)
    assert len(v2.raw) == 1 and not v1.raw and v2.raw[0] == cmd.get_msgbuf()
    hb = m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    hb.pack(gcs)
    f.on_message(ui, hb)  # no target: every vehicle
    assert len(v1.raw) == 1 and len(v2.raw) == 2
    f.on_message(ui, manual(255, 1, x=300))
    assert human == [(300, "forward ui", ui)] and len(v1.raw) == 1  # never reaches a vehicle
    other = m2.MAVLink_command_long_message(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    other.pack(gcs)
    f.on_message(ui, other)
    assert f.unroutable_in == 1
    att = m2.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0)
    att.pack(VEH)
    f.relay_out(att)
    assert ui.raw == [att.get_msgbuf()]


def test_wait_until_times_out_in_vehicle_time():
    from gcs.adapters import VehicleTimeoutError, wait_until

    class SteppingClock:  # every reading 0.5 vehicle seconds later, whatever the wall clock does
        valid = True
        t = 0.0

        def now_s(self):
            self.t += 0.5
            return self.t

    v = VehicleState(4, None, TangentPlane(0, 0, 0))
    v.clock = SteppingClock()
    calls = []

    async def main():
        with pytest.raises(VehicleTimeoutError, match="vehicle 4: thing not reached within 2 s"):
            await wait_until(v, lambda: calls.append(1) or False, 2.0, "thing", poll_wall_s=0.0)

    asyncio.run(main())
    assert len(calls) == 5  # checked at 0.5, 1.0, 1.5, 2.0 and 2.5 vehicle seconds


def test_position_ages_wait_for_the_fleet_before_calling_one_vehicle_lost():
    """After a short stall at speed-up 8, the first vehicle read looks 1.1 s ahead of the rest:
    none of them is lost until the others have delivered positions without it."""
    import time
    import types

    from gcs.mission import CONFIRM_SILENT_POSITIONS, Mission

    now = time.monotonic()
    vs = [types.SimpleNamespace(last_wall={"GLOBAL_POSITION_INT": now}, positions_received=10,
                                clock=types.SimpleNamespace(rate=8.0)) for _ in range(5)]
    m = types.SimpleNamespace(vehicles=vs, _pos_seen=[], _pos_snap=[], scenario=types.SimpleNamespace(
        vehicles=types.SimpleNamespace(position_source="global"),
        safety=types.SimpleNamespace(stale_telemetry_s=1.0)))
    assert Mission.position_ages(m) == [0.0] * 5
    for k, v in enumerate(vs):  # a 0.14 s stall; vehicle 5 is read first when it ends
        v.last_wall["GLOBAL_POSITION_INT"] = now + (0.14 if k == 4 else 0.0)
    vs[4].positions_received += 1
    ages = Mission.position_ages(m)
    assert max(ages) <= 0.5  # 0.14 s x 8 = 1.12 s of vehicle time, but not confirmed by the fleet
    # vehicle 1 really went silent: the others deliver CONFIRM_SILENT_POSITIONS positions without it
    for v in vs[1:]:
        v.positions_received += CONFIRM_SILENT_POSITIONS
        v.last_wall["GLOBAL_POSITION_INT"] = now + 0.2
    ages = Mission.position_ages(m)
    assert ages[0] == pytest.approx(0.2 * 8.0) and max(ages[1:]) == 0.0
