"""``formation gcs`` as a process: argument errors, SIGTERM = hold/land/disarm/exit, --forward.
Fake vehicles from test_gcs_fakevehicle; UDP on 127.0.0.1 ports 26300-26399."""

from __future__ import annotations

import asyncio
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2
from test_gcs_fakevehicle import FakeFleet, fleet_for
from test_gcs_mission import short_scenario

from gcs.cli import fly
from gcs.mission import ExitCode

FORMATION = str(Path(sys.executable).with_name("formation"))


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([FORMATION, "gcs", *args], capture_output=True, text=True, timeout=60)


def test_cli_rejects_bad_input_with_usage_code(tmp_path):
    r = run_cli(str(tmp_path / "missing.yaml"))
    assert r.returncode == ExitCode.USAGE and "cannot read file" in r.stderr
    r = run_cli("configs/scenario1.yaml", "--vehicle", "udpout:127.0.0.1:notaport")
    assert r.returncode == ExitCode.USAGE and "port 'notaport' is not an integer" in r.stderr
    r = run_cli("configs/scenario1.yaml", "--vehicle", "udpout:127.0.0.1:26300", "--vehicle", "udpout:127.0.0.1:26300")
    assert r.returncode == ExitCode.USAGE and "given twice" in r.stderr
    r = run_cli("configs/scenario1.yaml", "--sysid", "0")
    assert r.returncode == ExitCode.USAGE and "--sysid" in r.stderr
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "summary.json").write_text("{}")
    r = run_cli("configs/scenario1.yaml", "--run-dir", str(tmp_path / "old"))
    assert r.returncode == ExitCode.USAGE and "already holds a run (summary.json)" in r.stderr
    assert (tmp_path / "old" / "summary.json").read_text() == "{}"
    r = run_cli("configs/scenario1.yaml", "--joystick", "ftp:nowhere")
    assert r.returncode == ExitCode.USAGE and "unknown link type" in r.stderr


def test_sigterm_midflight_holds_lands_disarms_and_exits_130(tmp_path):
    sc = short_scenario(tmp_path)
    raw = Path(sc.path).read_text().replace("- - 6.0\n    - 3.0\n    - 7.0", "- - 16.0\n    - 3.0\n    - 7.0")
    Path(sc.path).write_text(raw)  # a farther waypoint: still flying when the signal comes
    port = 26310
    fakes = fleet_for(sc, port)
    out = tmp_path / "run"

    async def main():
        async with FakeFleet(fakes, speedup=5.0):
            args = [FORMATION, "gcs", sc.path, "--run-dir", str(out), "--joystick", "none"]
            for k in range(5):
                args += ["--vehicle", f"udpout:127.0.0.1:{port + k}"]
            proc = await asyncio.create_subprocess_exec(*args, stdout=asyncio.subprocess.DEVNULL,
                                                        stderr=asyncio.subprocess.DEVNULL)
            try:
                for _ in range(600):
                    await asyncio.sleep(0.05)
                    log = out / "events.log"
                    if log.exists() and "-> engaged" in log.read_text():
                        break
                await asyncio.sleep(0.5)
                assert all(f.armed and not f.on_ground() for f in fakes)
                proc.send_signal(signal.SIGTERM)
                return await asyncio.wait_for(proc.wait(), 60)
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()

    code = asyncio.run(main())
    events = (out / "events.log").read_text()
    assert code == ExitCode.INTERRUPTED, events
    assert "SIGTERM: hold, land, disarm, exit" in events and "-> abort-hold" in events and "-> land" in events
    assert all(not f.armed and f.on_ground() for f in fakes)
    assert (out / "summary.json").exists()


def test_forward_relays_vehicles_and_routes_replies_by_target(tmp_path):
    sc = short_scenario(tmp_path)
    port = 26320
    fakes = fleet_for(sc, port)
    ui = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ui.bind(("127.0.0.1", port + 9))
    ui.setblocking(False)
    qgc = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    seen: dict[int, int] = {}

    async def user_interface():
        rx = m2.MAVLink(None)
        rx.robust_parsing = True
        peer = None
        sent = False
        loop = asyncio.get_running_loop()
        while True:
            try:
                data, peer = await loop.sock_recvfrom(ui, 65536)
            except OSError:
                return
            for msg in rx.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    seen[msg.get_srcSystem()] = seen.get(msg.get_srcSystem(), 0) + 1
            if peer is not None and not sent and len(seen) == 5:
                # a request for vehicle 3 only, and a joystick packet for the leader
                ui.sendto(m2.MAVLink_command_long_message(3, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0).pack(qgc), peer)
                qgc.seq += 1
                ui.sendto(m2.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0).pack(qgc), peer)
                sent = True

    async def main():
        async with FakeFleet(fakes, speedup=10.0):
            task = asyncio.create_task(user_interface())
            code = await fly(sc, [f"udpout:127.0.0.1:{port + k}" for k in range(5)], "auto", None,
                             [f"udpout:127.0.0.1:{port + 9}"], str(tmp_path / "run"), discover_timeout_s=10.0,
                             status=False)
            task.cancel()
            return code

    try:
        code = asyncio.run(main())
    finally:
        ui.close()
    assert code == ExitCode.OK
    assert set(seen) == {1, 2, 3, 4, 5} and min(seen.values()) >= 3
    requests = [[c for c in f.commands if c[1] == 512] for f in fakes]
    assert [len(r) for r in requests] == [0, 0, 1, 0, 0]
    assert not any(f.manual_control for f in fakes)  # MANUAL_CONTROL became human input instead
    import json
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["human"]["accepted"] == 1


@pytest.mark.parametrize("source", ["local"])
def test_local_position_source_flies_with_offsets(tmp_path, source):
    import yaml

    from scenario import parse_scenario

    sc0 = short_scenario(tmp_path)
    raw = yaml.safe_load(Path(sc0.path).read_text())
    raw["vehicles"]["position_source"] = source
    raw["vehicles"]["local_offsets_m"] = [[0.0, 0.0, 0.0]] * 5  # the fakes share one local origin
    path = tmp_path / "local.yaml"
    path.write_text(yaml.safe_dump(raw))
    sc = parse_scenario(raw, str(path))
    port = 26330
    fakes = fleet_for(sc, port)

    async def main():
        async with FakeFleet(fakes, speedup=10.0):
            return await fly(sc, [f"udpout:127.0.0.1:{port + k}" for k in range(5)], "auto", None, [],
                             str(tmp_path / "run"), discover_timeout_s=10.0, status=False)

    assert asyncio.run(main()) == ExitCode.OK
    asked = {int(c[2][0]) for c in fakes[0].commands if c[1] == 511}
    assert m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED in asked
