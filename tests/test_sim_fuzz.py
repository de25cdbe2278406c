"""Hostile and malformed input on the simulator's vehicle ports (short run; the long one is
``benchmarks/fuzz_sim.py``). Entry point: ``SimServer.handle_datagram``, in-process, plus a short run
over a real UDP socket. Ports 35000-35499.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m2
from support import fuzz_sim as fz
from support.hostile import INT_RANGES

from scenario.world import default_world
from sim.autopilot import AUTOPILOTS
from sim.server import SimError, SimServer

FUZZ_SETTINGS = settings(max_examples=300, deadline=None, database=None, derandomize=True,
                         suppress_health_check=list(HealthCheck))


def _field(code: str, count: int, name: str) -> st.SearchStrategy:
    if code == "s":
        return st.binary(max_size=count)
    if code == "c":
        return st.binary(min_size=1, max_size=1)
    if code == "f":
        return st.floats(width=32, allow_nan=True, allow_infinity=True)
    if code == "d":
        return st.floats(allow_nan=True, allow_infinity=True)
    lo, hi = INT_RANGES[code]
    full = st.integers(lo, hi)
    if name in ("target_system", "target", "target_component"):
        return st.one_of(st.sampled_from([0, 1]), full)
    if name == "command":
        return st.one_of(st.sampled_from(fz.COMMANDS), full)
    return full


def _offline(autopilot: str) -> SimServer:
    srv = SimServer(default_world(1), autopilot=autopilot, quiet=True, ready_delay_s=0.5)
    srv.step_offline(1)
    return srv


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_hypothesis_fuzz_then_state_intact_and_normal_flight(autopilot):
    cls, make_params = AUTOPILOTS[autopilot]
    srv = _offline(autopilot)
    types = fz.message_types(cls)
    ff = fz.FrameFactory(types, seed=1)
    counter = {"n": 0}

    def feed(dg: bytes) -> None:
        srv.handle_datagram(0, dg, None)  # must never raise
        counter["n"] += 1
        if counter["n"] % 20 == 0:
            srv.step_offline(1)
            srv.take_offline(0)

    @FUZZ_SETTINGS
    @given(st.data())
    def fields(data):  # every handled message with arbitrary field values, MAVLink 1 or 2
        t = data.draw(st.sampled_from(types), label="type")
        args = []
        for name, code, count in ff.layout[t]:
            n = 1 if code in "sc" else count
            args.extend(data.draw(_field(code, count, name), label=name) for _ in range(n))
        if t in fz.PROTECTED:
            args[1] = 77  # SETUP_SIGNING: never to this vehicle (it would lock the test out)
        payload = struct.pack(ff.classes[t].unpacker.format, *args)
        feed(ff.frame(t, payload, mavlink1=data.draw(st.booleans(), label="v1")))

    @FUZZ_SETTINGS
    @given(st.lists(st.tuples(st.sampled_from(fz.MUTATIONS[:11]), st.integers(0, 2**32 - 1)), min_size=1,
                    max_size=8))
    def mutations(items):  # truncation, bit flips, bad CRC, huge lengths, unknown ids, garbage, ...
        for kind, seed in items:
            ff.rng = np.random.default_rng(seed)
            feed(fz.mutate(ff, srv.autopilots[0].sysid, kind))

    @FUZZ_SETTINGS
    @given(st.binary(max_size=600))
    def raw(data):
        feed(data)

    fields()
    mutations()
    raw()
    rej = srv.rejections()
    assert counter["n"] > 900
    assert srv.stats["handler_errors"] == 0, [e for e in srv.events if e["kind"] == "handler_error"][:3]
    for kind in ("bad_crc", "truncated", "unknown_msgid", "bad_prefix", "not_for_me"):
        assert rej[kind] > 0, kind
    gcs = fz.OfflineGCS(srv, 0)
    fz.restore(gcs, make_params, 1)
    fz.check_vehicle_state(srv, 0, make_params, 1, signing=False)
    figures = fz.fly_normal_sequence(gcs, autopilot)
    assert abs(figures["velocity_north_m_s"] - 1.0) < 0.15


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_campaign_in_flight_with_signing(autopilot):
    r = fz.run_campaign(autopilot, 3000, seed=3, key=bytes(range(40, 72)))
    assert r["crashes"] == 0
    for kind in ("unsigned", "bad_signature", "replay", "bad_crc"):
        assert r["rejected"][kind] > 0, kind
    assert r["accepted"] > 0 and r["flight"]["land_s"] > 0


def test_a_truncated_frame_is_not_glued_to_the_next_datagram():
    srv = _offline("ardupilot")
    gcs = fz.OfflineGCS(srv, 0)
    frame = gcs.mav.command_long_encode(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
    srv.handle_datagram(0, frame[:20])
    assert srv.rejections()["truncated"] == 1
    n = len(gcs.acks)
    srv.handle_datagram(0, frame)
    gcs.collect()
    assert len(gcs.acks) == n + 1
    # a huge length byte with too few bytes behind it: also discarded at the datagram's end
    srv.handle_datagram(0, b"\xfd\xff" + frame[2:])
    srv.handle_datagram(0, frame)
    gcs.collect()
    assert len(gcs.acks) == n + 2 and srv.rejections()["truncated"] == 2


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_non_finite_command_parameters_get_exactly_one_ack(autopilot):
    srv = _offline(autopilot)
    gcs = fz.OfflineGCS(srv, 0)
    for cmd in (m2.MAV_CMD_SET_MESSAGE_INTERVAL, m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_CMD_DO_SET_MODE,
                m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_CMD_NAV_TAKEOFF, m2.MAV_CMD_DO_REPOSITION,
                m2.MAV_CMD_COMPONENT_ARM_DISARM):
        for bad in (math.nan, math.inf, -math.inf):
            assert gcs.command(cmd, bad, bad, bad, bad, bad, bad, bad) != m2.MAV_RESULT_ACCEPTED or \
                cmd == m2.MAV_CMD_COMPONENT_ARM_DISARM  # NaN arm flag means "disarm": already disarmed
    assert srv.stats["handler_errors"] == 0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_semantically_bad_setpoints_refused_like_an_autopilot(autopilot):
    srv = _offline(autopilot)
    gcs = fz.OfflineGCS(srv, 0)
    fz.take_off_for_fuzz(gcs, autopilot)
    ap = srv.autopilots[0]
    before = ap.counters["setpoints_refused"]
    texts = len(gcs.statustexts)
    for vel in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (80.0, 0.0, 0.0), (3.4e38, 0.0, 0.0)):
        gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, m2.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0,
                                                              *vel, 0, 0, 0, 0, 0))
        gcs.step(1)
        gcs.run_for(1.0)  # one STATUSTEXT a second at most
    assert ap.counters["setpoints_refused"] - before == 4
    assert sum("Setpoint refused" in t for t in gcs.statustexts[texts:]) == 4
    assert np.linalg.norm(srv.fleet.vel_ned[0]) < 0.2  # it did not fly off
    assert srv.rejections()["setpoints_refused"] >= 4


def test_commands_for_other_systems_ignored_and_manual_control_clamped():
    srv = _offline("ardupilot")
    gcs = fz.OfflineGCS(srv, 0)
    ap = srv.autopilots[0]
    for target in (2, 37, 254):
        gcs.send(gcs.mav.command_long_encode(target, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0))
        gcs.send(gcs.mav.param_set_encode(target, 1, b"GUID_TIMEOUT", 9.0, 9))
    gcs.send(gcs.mav.command_long_encode(1, 5, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0))
    gcs.step(1)
    assert not ap.armed and ap.params.get("GUID_TIMEOUT") == 3.0 and gcs.acks == []
    assert ap.counters["not_for_me"] == 7
    gcs.send(gcs.mav.manual_control_encode(1, 32767, -32768, 32767, 5000, 0))
    assert ap.manual == (1.0, -1.0, 1.0, 1.0)  # clamped to the stick range
    gcs.send(gcs.mav.manual_control_encode(1, 0, 0, -1, 0, 0))  # z < 0: ArduCopter drops the packet
    assert ap.manual == (1.0, -1.0, 1.0, 1.0)


def test_fuzz_over_the_socket_then_answers_and_logs_rejections(tmp_path):
    import json

    from sim.autopilot import ArduCopter

    srv = None
    for k in range(30):
        port = 35000 + (os.getpid() % 40 + k) * 11
        srv = SimServer(default_world(1), base_port=port, speedup=5.0, quiet=True, ready_delay_s=0.5,
                        log_dir=tmp_path)
        try:
            srv.start()
            break
        except SimError:
            srv.close()
    else:
        pytest.skip("no free port")
    ff = fz.FrameFactory(fz.message_types(ArduCopter), seed=9)
    rng = np.random.default_rng(9)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        for k in range(2000):
            s.sendto(fz.mutate(ff, 1, fz.MUTATIONS[int(rng.integers(11))]), ("127.0.0.1", port))
            if k % 100 == 99:
                time.sleep(0.005)
        mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        mav.robust_parsing = True
        s.settimeout(0.1)
        acks = 0
        end = time.monotonic() + 20.0
        sent_at = None
        last, last_change = -1, time.monotonic()
        while time.monotonic() < end:
            if sent_at is None:  # once the server has read its backlog (0.5 s wall without a new datagram)
                n = srv.stats["rx_datagrams"]
                if n != last:
                    last, last_change = n, time.monotonic()
            if sent_at is None and time.monotonic() - last_change > 0.5:
                s.sendto(mav.command_long_encode(srv.autopilots[0].sysid, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0,
                                                 0, 0).pack(mav), ("127.0.0.1", port))
                sent_at = srv.t_s
            try:
                data = s.recv(65535)
            except OSError:
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK" and msg.command == m2.MAV_CMD_USER_1:
                    acks += 1
            if acks and srv.t_s - sent_at > 1.0:
                break
    finally:
        s.close()
        srv.stop()
    assert srv.stats["rx_datagrams"] >= 1900  # loopback UDP may drop a few of a burst
    assert acks == 1 and srv.stats["handler_errors"] == 0
    rej = srv.rejections()
    assert rej["bad_crc"] > 0 and rej["truncated"] > 0
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    (stats,) = [e for e in events if e["kind"] == "link_stats"]
    assert stats["detail"]["rejected"]["bad_crc"] == rej["bad_crc"]
