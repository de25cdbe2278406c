"""Hostile and malformed input at the ground station's byte-level entry points, signing, keygen and the
joystick port binding (no sockets except where named; ports 36000-36099)."""

from __future__ import annotations

import argparse
import math
import os
import stat
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m2
from support.fuzz_gcs import KINDS, Target, make_input

from formation import keygen
from gcs.cli import is_loopback_url
from gcs.forward import Forwarder
from gcs.links import new_codec
from mavio.signing import SIGNING_EPOCH_UNIX_S as SIGNING_EPOCH_S

KEY = bytes(range(32))


def frame(msg, sysid=1, comp=1, key=None, ts=None, v1=False, link_id=0):
    mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = ts if ts is not None else int((time.time() - SIGNING_EPOCH_S) * 1e5)
    return bytes(msg.pack(mav, force_mavlink1=v1))


def heartbeat():
    return m2.MAVLink_heartbeat_message(2, 3, 1 | 16 | 64, 4, 3, 3)


def gpi(lat=473977420, lon=85455940, alt=498000, tb=1000):
    return m2.MAVLink_global_position_int_message(tb, lat, lon, alt, 10000, 0, 0, 0, 0)


# -- fuzzing (the long run is benchmarks/fuzz_gcs.py) ---------------------------------------------

@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(("vehicle", "joystick")), st.binary(max_size=300)), max_size=8))
def test_random_bytes_never_crash_or_corrupt(inputs):
    t = Target()
    t.feed("vehicle", frame(heartbeat()))  # vehicle 1 exists, so its handlers are reached
    for entry, data in inputs:
        t.feed(entry, data)
        t.check()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from(KINDS), st.booleans())
def test_mutated_mavlink_frames_never_crash_or_corrupt(seed, kind, signed):
    rng = np.random.default_rng(seed)
    t = Target(KEY if signed else None)
    for sysid in (1, 2, 3):
        t.feed("vehicle", frame(heartbeat(), sysid, key=KEY if signed else None))
    for _ in range(30):
        for entry in ("vehicle", "joystick"):
            t.feed(entry, make_input(rng, kind)[1])
            t.check()
    if signed:  # nothing unsigned got through
        assert set(t.station.by_sysid) == {1, 2, 3}
        assert t.human.accepted == 0


def test_nan_and_out_of_range_telemetry_refused_and_counted():
    t = Target()
    t.feed("vehicle", frame(heartbeat()))
    t.feed("vehicle", frame(gpi()))
    t.feed("vehicle", frame(m2.MAVLink_attitude_message(1000, 0.0, 0.0, 0.5, 0, 0, 0)))
    v = t.station.by_sysid[1]
    good = v.position_enu.copy()
    assert np.allclose(good, [0.0, 0.0, 10.0], atol=1e-6) and v.yaw_ned_rad == 0.5
    t.feed("vehicle", frame(m2.MAVLink_attitude_message(1100, math.nan, 0.0, math.inf, 0, 0, 0)))
    t.feed("vehicle", frame(m2.MAVLink_attitude_message(1100, 0.0, 0.0, 1e30, 0, 0, 0)))
    t.feed("vehicle", frame(gpi(lat=2_000_000_000)))  # 200 deg
    t.feed("vehicle", frame(gpi(alt=-2_000_000_000)))
    t.feed("vehicle", frame(m2.MAVLink_global_position_int_message(1100, 473977420, 85455940, 498000, 0,
                                                                   32767, 0, 0, 0)))  # 327 m/s
    t.feed("vehicle", frame(m2.MAVLink_local_position_ned_message(1100, math.nan, 0, 0, 0, 0, 0)))
    assert np.array_equal(v.position_enu, good) and v.yaw_ned_rad == 0.5  # nothing reached the state
    assert v.rejected == {"ATTITUDE": 2, "GLOBAL_POSITION_INT": 3, "LOCAL_POSITION_NED": 1}
    assert t.counters()["invalid_values"] == 6
    assert v.last_wall["GLOBAL_POSITION_INT"] < time.monotonic()  # a refused message is not telemetry
    t.check()


def test_mavlink1_frames_are_decoded_and_unknown_systems_ignored():
    t = Target()
    t.feed("vehicle", frame(heartbeat(), v1=True))
    t.feed("vehicle", frame(gpi(), v1=True))
    assert t.station.by_sysid[1].position_enu is not None
    t.feed("vehicle", frame(heartbeat(), sysid=99))  # not in vehicles.system_ids
    t.feed("vehicle", frame(gpi(), sysid=99))
    assert set(t.station.by_sysid) == {1}
    assert t.counters()["unknown_system"] == 2


def test_manual_control_out_of_range_is_dropped_not_clamped():
    t = Target()
    ok = m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0)
    t.feed("joystick", frame(ok, 255, 190))
    assert t.human.accepted == 1 and t.human.velocity_enu(0.0)[1] == pytest.approx(1.5)
    for x, y, z, r in ((1001, 0, 500, 0), (0, -32768, 500, 0), (0, 0, -1, 0), (0, 0, 1001, 0), (0, 0, 500, 32767)):
        t.feed("joystick", frame(m2.MAVLink_manual_control_message(1, x, y, z, r, 0), 255, 190))
    assert t.human.rejected_value == 5 and t.human.accepted == 1
    assert t.human.velocity_enu(0.0)[1] == pytest.approx(1.5)  # the last good command, until its timeout
    t.feed("joystick", frame(ok, 42, 190))  # a stranger
    t.feed("joystick", frame(m2.MAVLink_manual_control_message(7, 1000, 0, 500, 0, 0), 255, 190))  # not the leader
    c = t.counters()
    assert (c["manual_control_value"], c["manual_control_sender"], c["manual_control_target"]) == (5, 1, 1)


def test_commands_for_unknown_system_ids_are_not_routed():
    sent = []
    links = {1: ["link1"]}
    fw = Forwarder(lambda target: links.get(target, []) if target else ["link1"], lambda *a: False)

    class L:
        url = "udpin:127.0.0.1:1"

    mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    for target in (1, 42, 200):
        msg = m2.MAVLink_command_long_message(target, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        msg.pack(mav)
        fw._vehicle_links = lambda tg: [type("V", (), {"send_raw": lambda self, b, t: sent.append(t)})()] \
            if tg == 1 else []
        fw.on_message(L(), msg)
    assert sent == [1] and fw.unroutable_in == 2 and fw.routed_in == 1


# -- signing ----------------------------------------------------------------------------------

def test_signing_rejects_unsigned_wrong_key_and_replays_and_counts_them():
    t = Target(KEY)
    ts = int((time.time() - SIGNING_EPOCH_S) * 1e5)
    t.feed("vehicle", frame(heartbeat(), key=KEY, ts=ts))
    assert set(t.station.by_sysid) == {1}
    old = frame(gpi(tb=1000), key=KEY, ts=ts + 10)
    t.feed("vehicle", old)
    v = t.station.by_sysid[1]
    assert v.position_enu is not None
    t.feed("vehicle", frame(gpi(lat=473987420, tb=2000), key=KEY, ts=ts + 20))
    y = v.position_enu[1]
    t.feed("vehicle", old)  # replay of an old signed packet
    t.feed("vehicle", frame(gpi(lat=0), key=bytes(32), ts=ts + 30))  # wrong key
    t.feed("vehicle", frame(gpi(lat=0)))  # unsigned
    t.feed("joystick", frame(m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0), 255, 190))  # unsigned
    t.feed("joystick", frame(m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0), 255, 190, key=bytes(32)))
    assert v.position_enu[1] == y and t.human.accepted == 0
    c = t.counters()
    assert (c["signing_replay"], c["signing_bad_signature"], c["signing_unsigned"]) == (1, 2, 2)
    assert c["undecodable"] == 0
    # a signed MANUAL_CONTROL is accepted
    t.feed("joystick", frame(m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0), 255, 190, key=KEY, ts=ts))
    assert t.human.accepted == 1


def test_forged_future_timestamp_cannot_lock_out_the_genuine_stream():
    # pymavlink stores a stream's timestamp before it checks the signature; our codec does not
    t = Target(KEY)
    ts = int((time.time() - SIGNING_EPOCH_S) * 1e5)
    t.feed("vehicle", frame(heartbeat(), key=KEY, ts=ts))
    t.feed("vehicle", frame(heartbeat(), key=bytes(32), ts=2**47))  # forged, far future
    t.feed("vehicle", frame(gpi(), key=KEY, ts=ts + 1))
    assert t.station.by_sysid[1].position_enu is not None
    assert t.counters()["signing_bad_signature"] == 1


def test_outgoing_packets_are_signed_and_never_carry_the_key():
    mav = new_codec(255, key=KEY, link_id=2)
    buf = bytes(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))
    assert buf[2] & 1 and buf[-13] == 2 and KEY not in buf and KEY.hex().encode() not in buf


# -- keygen -----------------------------------------------------------------------------------

def test_keygen_creates_private_key_refuses_overwrite_and_prints_only_a_fingerprint(tmp_path, capsys):
    path = tmp_path / "k.key"
    assert keygen.run(argparse.Namespace(file=str(path), force=False)) == 0
    out = capsys.readouterr().out
    key = path.read_bytes()
    assert len(key) == 32 and stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert keygen.fingerprint(key) in out and key.hex() not in out and len(keygen.fingerprint(key)) == 16
    assert keygen.run(argparse.Namespace(file=str(path), force=False)) == 1
    assert path.read_bytes() == key and "exists" in capsys.readouterr().err
    assert keygen.run(argparse.Namespace(file=str(path), force=True)) == 0
    assert path.read_bytes() != key and stat.S_IMODE(os.stat(path).st_mode) == 0o600
    # never through a symlink
    target = tmp_path / "elsewhere"
    link = tmp_path / "link.key"
    link.symlink_to(target)
    assert keygen.run(argparse.Namespace(file=str(link), force=False)) == 1 and not target.exists()


def test_keygen_key_loads_in_the_ground_station(tmp_path):
    from mavio.keys import load_key as load_signing_key

    keygen.write_key(str(tmp_path / "k"))
    assert len(load_signing_key(str(tmp_path / "k"))) == 32


# -- joystick port binding --------------------------------------------------------------------

def test_joystick_port_loopback_check():
    assert is_loopback_url("udpin:127.0.0.1:14600") and is_loopback_url("udpin:127.5.0.1:1")
    assert is_loopback_url("udpin:localhost:14600") and is_loopback_url("/dev/ttyUSB0,57600")
    assert not is_loopback_url("udpin:0.0.0.0:14600") and not is_loopback_url("udpin:192.168.1.5:14600")
    assert not is_loopback_url("udpin:example.org:14600")


def test_exposed_joystick_port_needs_the_flag(tmp_path, capsys):
    from gcs import cli

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    code = cli.run(p.parse_args(["configs/scenario1.yaml", "--joystick", "udpin:0.0.0.0:36050"]))
    assert code == 2 and "--joystick-expose" in capsys.readouterr().err


# -- supervisor rules for lost vehicles (thresholds: stale_telemetry_s and gcs.supervisor constants) --

def test_supervisor_calls_silent_spinning_tilted_and_badly_linked_vehicles_lost():
    from types import SimpleNamespace

    from gcs.supervisor import Level, Supervisor, VehicleHealth
    from scenario.model import Safety

    safety = Safety(warn_bound_ratio=0.8, hold_bound_ratio=0.9, land_bound_ratio=0.97, min_pair_distance_m=0.5,
                    stale_telemetry_s=1.0, geofence_margin_m=1.0, max_tilt_deg=45.0, tracking_error_xy_m_s=2.0,
                    tracking_error_z_m_s=1.0, max_yaw_rate_rad_s=0.5, tracking_time_s=1.0, max_link_loss=0.2)
    s = Supervisor(safety, SimpleNamespace(center_m=(0.0, 0.0, 10.0), radius_m=20.0, floor_z_m=0.0))
    p = np.array([[0.0, 0, 10], [2.0, 0, 10], [0, 2.0, 10]])

    def h(**kw):
        out = [VehicleHealth(k + 1, 0.05, True, "GUIDED") for k in range(3)]
        out[1] = VehicleHealth(2, kw.pop("age", 0.05), True, "GUIDED", **kw)
        return out

    assert s.check(p, h()).level == Level.OK
    assert s.check(p, h(age=0.49)).level == Level.OK
    d = s.check(p, h(age=0.51))
    assert d.level == Level.HOLD
    assert "vehicle 2 lost: no position for 0.51 s (> stale_telemetry_s/2 = 0.5)" in d.reasons[0]
    assert "tilted 52 deg" in s.check(p, h(tilt_rad=0.9)).reasons[0]
    assert s.check(p, h(tilt_rad=0.7)).level == Level.OK
    d = s.check(p, h(not_following_s=1.0, tracking_error="yaw rate 0.8 rad/s"))
    assert d.level == Level.HOLD and "not following its velocity command for 1.0 s (yaw rate 0.8" in d.reasons[0]
    assert s.check(p, h(not_following_s=0.9)).level == Level.OK
    assert "link degraded: 25 % of its packets lost" in s.check(p, h(link_loss=0.25)).reasons[0]
    assert s.check(p, h(link_loss=0.15)).level == Level.OK
    # a land-level bound ratio on an edge with a late position holds first
    d = s.check(p, h(age=0.3), 0.99, (1, 0))
    assert d.level == Level.HOLD and "on a late position: hold first" in d.reasons[0]
    assert s.check(p, h(), 0.99, (1, 0)).level == Level.LAND


def test_sequence_numbers_give_the_downlink_loss():
    t = Target()
    mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(400):
        buf = bytes((heartbeat() if k == 0 else gpi(tb=k)).pack(mav))
        mav.seq = (mav.seq + 1) % 256
        if k % 4 != 3:  # every fourth packet lost
            t.feed("vehicle", buf)
    v = t.station.by_sysid[1]
    assert v.recent_loss == pytest.approx(0.25, abs=0.01) and v.seq_lost == 99


def test_unknown_message_ids_cannot_bypass_signing():
    # pymavlink decodes an unknown message id before it checks the signature: dropped and counted
    t = Target(KEY)
    ts = int((time.time() - SIGNING_EPOCH_S) * 1e5)
    t.feed("vehicle", frame(heartbeat(), key=KEY, ts=ts))
    before = dict(t.station.by_sysid[1].last_wall)
    buf = bytearray(frame(gpi()))
    buf[7:10] = (4242).to_bytes(3, "little")
    t.feed("vehicle", bytes(buf))
    assert t.station.by_sysid[1].last_wall == before
    assert t.counters()["signing_unverifiable"] == 1


def test_joystick_binding_is_logged_and_exposure_warns_without_signing(tmp_path, monkeypatch):
    from gcs import cli

    def events_of(out, *extra):
        p = argparse.ArgumentParser()
        cli.add_arguments(p)
        code = cli.run(p.parse_args(["configs/scenario1.yaml", "--run-dir", str(out), "--discover-timeout-s", "0.3",
                                     "--vehicle", "udpout:127.0.0.1:36053", *extra]))
        return code, (out / "events.log").read_text()

    code, log = events_of(tmp_path / "a", "--joystick", "udpin:127.0.0.1:36051")
    assert code == 3 and "joystick port udpin:127.0.0.1:36051: loopback only" in log
    # pretend 127.0.0.1 were another interface (no test opens a port beyond loopback)
    monkeypatch.setattr(cli, "is_loopback_url", lambda url: False)
    code, log = events_of(tmp_path / "b", "--joystick", "udpin:127.0.0.1:36052", "--joystick-expose")
    assert code == 3 and "EXPOSED beyond loopback" in log
    assert "warning: the joystick port is exposed and signing is off" in log


def test_supervisor_thresholds_come_from_the_scenario():
    import dataclasses
    from pathlib import Path
    from types import SimpleNamespace

    from gcs.supervisor import Level, Supervisor, VehicleHealth
    from scenario import load_scenario

    base = load_scenario(Path(__file__).resolve().parents[1] / "configs" / "scenario1.yaml").safety
    ws = SimpleNamespace(center_m=(0.0, 0.0, 10.0), radius_m=20.0, floor_z_m=0.0)
    p = np.array([[0.0, 0, 10], [2.0, 0, 10]])
    lossy = [VehicleHealth(1, 0.05, True, "GUIDED", link_loss=0.3), VehicleHealth(2, 0.05, True, "GUIDED")]
    tilted = [VehicleHealth(1, 0.05, True, "GUIDED", tilt_rad=np.radians(50)), VehicleHealth(2, 0.05, True, "GUIDED")]
    assert Supervisor(base, ws).check(p, lossy).level == Level.HOLD  # default max_link_loss 0.2
    assert Supervisor(base, ws).check(p, tilted).level == Level.HOLD  # default max_tilt_deg 45
    loose = dataclasses.replace(base, max_link_loss=0.5, max_tilt_deg=60.0)
    assert Supervisor(loose, ws).check(p, lossy).level == Level.OK
    assert Supervisor(loose, ws).check(p, tilted).level == Level.OK
