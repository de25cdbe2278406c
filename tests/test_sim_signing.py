"""MAVLink 2 signing from boot (``formation sim --key FILE``): key files, refusals by kind, replays.

Ports 34500-34999.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import pytest  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402
from support.fuzz_sim import OfflineGCS  # noqa: E402

from mavio.errors import KeyFileError  # noqa: E402
from mavio.keys import key_file_warning, load_key  # noqa: E402
from mavio.signing import signing_timestamp as now_10us  # noqa: E402
from scenario.world import default_world  # noqa: E402
from sim import cli  # noqa: E402
from sim.server import SimError, SimServer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(100, 132))
OTHER = bytes(range(1, 33))


def _key_file(tmp_path: Path, data: bytes, mode: int = 0o600) -> Path:
    p = tmp_path / "swarm.key"
    p.write_bytes(data)
    p.chmod(mode)
    return p


def test_load_key_raw_and_hex(tmp_path):
    assert load_key(_key_file(tmp_path, KEY)) == KEY
    assert load_key(_key_file(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    assert load_key(_key_file(tmp_path, KEY.hex().upper().encode())) == KEY


@pytest.mark.parametrize("data", [KEY[:31], KEY + b"x", b"zz" * 32, KEY.hex().encode()[:-1]])
def test_load_key_refuses_bad_files_without_leaking(tmp_path, data):
    with pytest.raises(KeyFileError, match="expected 32 raw bytes or 64 hex digits") as exc:
        load_key(_key_file(tmp_path, data))
    assert KEY.hex()[:8] not in str(exc.value) and KEY.hex()[:8].upper() not in str(exc.value)
    with pytest.raises(KeyFileError, match="cannot read key file"):
        load_key(tmp_path / "missing.key")


def test_fingerprint_matches_formation_keygen():
    from formation.keygen import fingerprint as keygen_fingerprint
    from mavio.keys import fingerprint

    assert fingerprint(KEY) == keygen_fingerprint(KEY) and KEY.hex()[:16] not in fingerprint(KEY)


def test_key_file_permission_warning(tmp_path):
    assert key_file_warning(_key_file(tmp_path, KEY, 0o600)) is None
    assert "chmod 600" in key_file_warning(_key_file(tmp_path, KEY, 0o644))


def _signed_server(autopilot: str = "ardupilot") -> SimServer:
    srv = SimServer(default_world(1), autopilot=autopilot, quiet=True, ready_delay_s=0.5, signing_key=KEY)
    srv.step_offline(1)
    return srv


def _cmd(gcs: OfflineGCS, cmd: int = m2.MAV_CMD_USER_1) -> int:
    """Send a COMMAND_LONG; the number of ACKs for it."""
    n = len(gcs.acks)
    gcs.send(gcs.mav.command_long_encode(1, 1, cmd, 0, 0, 0, 0, 0, 0, 0, 0))
    gcs.step(1)
    return sum(1 for a in gcs.acks[n:] if a.command == cmd)


def test_only_correctly_signed_input_is_accepted_and_refusals_counted():
    srv = _signed_server()
    good = OfflineGCS(srv, 0, key=KEY)
    good.step(10)
    assert good.received > 0 and good.mav.signing.goodsig_count == good.received  # telemetry signed
    assert _cmd(good) == 1
    unsigned = OfflineGCS(srv, 0, sysid=254)
    assert _cmd(unsigned) == 0
    wrong = OfflineGCS(srv, 0, key=OTHER, sysid=253)
    assert _cmd(wrong) == 0
    rej = srv.rejections()
    assert rej["unsigned"] == 1 and rej["bad_signature"] == 1 and rej["replay"] == 0
    # unsigned MANUAL_CONTROL and setpoints are refused too
    unsigned.send(unsigned.mav.manual_control_encode(1, 0, 0, 800, 0, 0))
    unsigned.send(unsigned.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 1479, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0))
    ap = srv.autopilots[0]
    assert ap.manual is None and ap.counters["setpoints"] == 0
    assert srv.rejections()["unsigned"] == 3
    assert srv.link_stats(0)["signing"]["rejected"] == 4


def test_replays_are_refused():
    srv = _signed_server()
    gcs = OfflineGCS(srv, 0, key=KEY)
    frame = gcs.mav.command_long_encode(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
    n = len(gcs.acks)
    srv.receive(0, frame)
    srv.receive(0, frame)  # the same signed packet again
    gcs.step(1)
    assert len(gcs.acks) - n == 1
    assert srv.rejections()["replay"] == 1
    # a packet recorded long ago (timestamp an hour old) from a stream the vehicle has not seen: refused
    old = OfflineGCS(srv, 0, key=KEY, sysid=250)
    old.mav.signing.timestamp = now_10us() - 3600 * 100_000
    assert _cmd(old) == 0
    assert srv.rejections()["replay"] == 2
    assert _cmd(gcs) == 1  # the genuine ground station is unaffected


def test_forged_future_timestamp_does_not_lock_out_the_ground_station():
    """pymavlink records a stream's timestamp before checking the signature; the simulator does not."""
    srv = _signed_server()
    gcs = OfflineGCS(srv, 0, key=KEY)
    assert _cmd(gcs) == 1
    forger = OfflineGCS(srv, 0, key=OTHER)  # same stream (link 0, system 255, component 190)
    forger.mav.signing.timestamp = now_10us() + 10**12
    assert _cmd(forger) == 0
    assert srv.rejections()["bad_signature"] == 1
    assert _cmd(gcs) == 1


def test_signed_setup_signing_cannot_be_replaced_unsigned():
    srv = _signed_server("px4")
    rogue = OfflineGCS(srv, 0, sysid=254)
    rogue.send(rogue.mav.setup_signing_encode(1, 1, [0] * 32, 0))  # unsigned: try to turn signing off
    assert srv.autopilots[0].mav.signing_enabled
    assert srv.rejections()["unsigned"] == 1


def test_bad_key_length_refused():
    with pytest.raises(SimError, match="32 bytes"):
        SimServer(default_world(1), quiet=True, signing_key=b"short")


def test_cli_key_logs_no_key_material(tmp_path, capsys):
    key_file = _key_file(tmp_path, KEY.hex().encode() + b"\n", 0o644)
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    log = tmp_path / "log"
    for k in range(20):
        args = parser.parse_args(["--key", str(key_file), "--run-dir", str(log), "--ports", "base", "--base-port",
                                  str(34500 + (os.getpid() % 40 + k) * 7)])
        srv = cli.build_server(args)
        try:
            srv.open()
            break
        except SimError:
            srv.close()
    else:
        pytest.skip("ports taken")
    assert srv.signing_at_boot and all(ap.mav.signing_enabled for ap in srv.autopilots)
    srv.step_chunks(10)
    srv.close()
    err = capsys.readouterr().err
    assert "chmod 600" in err
    text = (log / "events.jsonl").read_text()
    events = [json.loads(x) for x in text.splitlines()]
    from mavio.keys import fingerprint

    assert any(e["kind"] == "signing" and e["detail"] == {"enabled": True, "by": "key file",
                                                          "fingerprint": fingerprint(KEY)} for e in events)
    for needle in (KEY.hex(), KEY.hex().upper(), str(list(KEY))[1:40]):
        assert needle not in text and needle not in err


def test_formation_sim_key_over_udp(tmp_path):
    """End to end with pymavlink's own signing (what a ground station uses): signed commands answered,
    unsigned ignored, telemetry signed."""
    from pymavlink import mavutil

    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")  # MAVLink 2 (signing) even if another test loaded MAVLink 1
    key_file = _key_file(tmp_path, KEY)
    for attempt in range(5):
        port = 34900 + 10 * attempt + os.getpid() % 5 * 2
        proc = subprocess.Popen([str(ROOT / ".venv" / "bin" / "formation"), "sim", "--key", str(key_file),
                                 "--ports", "base", "--base-port", str(port), "--speedup", "5",
                                 "--ready-delay-s", "0.5"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        signed = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        plain = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
        try:
            signed.setup_signing(KEY, sign_outgoing=True)
            acks = {"signed": 0, "plain": 0}
            signed_flags = 0
            end = time.monotonic() + 15.0
            sent = 0
            while time.monotonic() < end and (acks["signed"] == 0 or not signed_flags):
                signed.mav.command_long_send(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
                plain.mav.command_long_send(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
                sent += 1
                for name, conn in (("signed", signed), ("plain", plain)):
                    msg = conn.recv_match(blocking=True, timeout=0.1)
                    while msg is not None:
                        if msg.get_type() == "COMMAND_ACK" and msg.command == m2.MAV_CMD_USER_1 \
                                and msg.target_system == conn.mav.srcSystem:  # (every peer hears every ACK)
                            acks[name] += 1
                        if name == "signed" and msg.get_srcSystem() == 1:
                            signed_flags |= msg.get_header().incompat_flags
                        msg = conn.recv_match(blocking=False)
            if acks["signed"] == 0 and proc.poll() is not None:
                out, err = proc.communicate()
                if "in use" in err:
                    continue
                raise AssertionError(err)
        finally:
            signed.close()
            plain.close()
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=10)
        assert acks["signed"] >= 1 and acks["plain"] == 0
        assert signed_flags & 1  # MAVLINK_IFLAG_SIGNED
        assert "signing on from boot" in out and "unsigned" in out  # the summary counts the refusals
        assert KEY.hex() not in out + err
        return
    pytest.skip("no free port range for the subprocess")
