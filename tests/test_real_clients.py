"""Scripts written for a real SITL, run unchanged against ``formation sim`` on the SITLs' own ports.

The clients are the real ones (dev dependencies): MAVSDK-Python (``mavsdk<4``, with its bundled
``mavsdk_server``), MAVProxy and pymavlink's mavutil; their scripts are in ``tests/clients``. Every
process runs in this test session's network namespace on the fixed SITL ports (PX4: UDP 14580+i ->
14540+i; ArduPilot: TCP 5760+10i), one test at a time, and is stopped by its PID (a client script by
its process group: MAVSDK starts ``mavsdk_server`` beside it). Figures come from what the clients
saw and from the simulator's truth log. The port layouts' own rules (PX4's partner locking, the TCP
server's one-client-at-a-time) are checked in-process at the end, without wall-clock pacing.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as m2

from mavio.ports import ardupilot_port, client_urls, px4_local_port, px4_remote_port
from rundir import load_trajectory, read_events
from scenario.world import default_world
from sim.server import SimServer

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = ROOT / "tests" / "clients"
BIN = Path(sys.executable).parent
FORMATION = str(BIN / "formation")
PY = sys.executable
MAVSDK_SPEEDUP = 3.0  # MAVSDK's timeouts are wall-clock: a faster vehicle only answers sooner


def start_sim(tmp: Path, *args: str) -> subprocess.Popen:
    """``formation sim ARGS --run-dir tmp/T``, returned once it serves (its start-up line is printed)."""
    with open(tmp / "sim.out", "w") as out:  # the child keeps its own copy of the descriptor
        proc = subprocess.Popen([FORMATION, "sim", *args, "--run-dir", str(tmp / "T")], stdout=out,
                                stderr=subprocess.STDOUT)
    end = time.monotonic() + 60.0  # a fresh checkout loads (compiles) the physics kernel first
    while time.monotonic() < end:
        if "Ctrl-C to stop" in (tmp / "sim.out").read_text():
            return proc
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    stop(proc)
    raise AssertionError(f"formation sim did not start: {(tmp / 'sim.out').read_text()[-2000:]}")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def run_client(args: list[str], timeout_s: float, stdin: str | None = None) -> subprocess.CompletedProcess:
    """A client in its own process group (so a helper it starts, mavsdk_server, goes with it)."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.PIPE if stdin is not None else subprocess.DEVNULL,
                            start_new_session=True, cwd=ROOT)
    try:
        out, _ = proc.communicate(stdin, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        raise AssertionError(f"{args[1]} timed out after {timeout_s} s: {out[-3000:]}") from None
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # what it left running (mavsdk_server)
        except ProcessLookupError:
            pass
    return subprocess.CompletedProcess(args, proc.returncode, out, "")


def last_json(out: str) -> dict:
    for line in reversed(out.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no result line: {out[-3000:]}")


def truth_events(tmp: Path) -> list[dict]:
    return list(read_events(tmp / "T" / "events.jsonl"))


# -- MAVSDK ----------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("autopilot, url, extra", [
    ("px4", "udpin://127.0.0.1:14540", []),  # a udp://:14540 script, bound to loopback
    ("ardupilot", "tcpout://127.0.0.1:5760", ["streams"]),  # ArduCopter streams nothing until asked
])
def test_mavsdk_offboard_flow(tmp_path: Path, autopilot: str, url: str, extra: list[str]) -> None:
    sim = start_sim(tmp_path, "--autopilot", autopilot, "--speedup", f"{MAVSDK_SPEEDUP:g}", "--ready-delay-s", "1")
    try:
        r = run_client([PY, "-W", "ignore", str(CLIENTS / "mavsdk_offboard.py"), url, "5", *extra], 90.0)
    finally:
        stop(sim)
    assert r.returncode == 0, r.stdout[-3000:]
    seen = last_json(r.stdout)
    # 1 m/s north for 5 wall s = 5 x speed-up simulated s (less the start, more the stop's braking)
    flown = 5.0 * MAVSDK_SPEEDUP
    assert 0.8 * flown < seen["north_m"] < 1.1 * flown and abs(seen["east_m"]) < 0.5, seen
    assert seen["modes"] == ["OFFBOARD"], seen  # MAVSDK's name for GUIDED too
    assert seen["landed"]
    ev = truth_events(tmp_path)
    assert not [e for e in ev if e["kind"] == "refused" and e["detail"]["what"] == "mode"], ev
    modes = [e["detail"]["to"] for e in ev if e["kind"] == "mode"]
    assert ("OFFBOARD" if autopilot == "px4" else "GUIDED") in modes and modes[-1] in ("AUTO.LAND", "LAND"), modes
    traj = load_trajectory(tmp_path / "T" / "trajectory.csv", 1)
    assert traj.positions_m[-1, 0, 2] < 0.2  # back on the ground (mission ENU z)
    assert traj.positions_m[:, 0, 1].max() > 0.8 * flown  # flew north (mission ENU y)


# -- MAVProxy --------------------------------------------------------------------------------------


@pytest.mark.slow
def test_mavproxy_sees_five_vehicles_sets_guided_arms_and_reads_parameters(tmp_path: Path) -> None:
    n = 5
    sim = start_sim(tmp_path, "--count", str(n), "--ready-delay-s", "0.5")
    # MAVProxy's --cmd runs before the first heartbeat: commands go on stdin, paced (it reads them
    # with input(); end of input stops it). It fetches a vehicle's parameters when it is first selected,
    # so they are shown in a second round.
    script = ["sleep 2.5"]
    for k in range(1, n + 1):
        script += [f"echo 'vehicle {k}'", "sleep 0.3", "echo 'mode GUIDED'", "sleep 0.3", "echo 'arm throttle'",
                   "sleep 0.3"]
    for k in range(1, n + 1):
        script += [f"echo 'vehicle {k}'", "sleep 0.2", "echo 'param show SYSID_THISMAV'", "sleep 0.2"]
    feeder = subprocess.Popen(["sh", "-c", "; ".join(script) + "; sleep 1"], stdout=subprocess.PIPE)
    masters = [f"--master={u}" for u in client_urls("ardupilot", n)]
    try:
        proc = subprocess.Popen([str(BIN / "mavproxy.py"), *masters, "--no-state"], stdin=feeder.stdout,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                                start_new_session=True)
        assert feeder.stdout is not None
        feeder.stdout.close()
        try:
            out, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
    finally:
        if feeder.poll() is None:
            feeder.kill()
        feeder.wait(5)
        stop(sim)
    for k in range(1, n + 1):
        assert f"Detected vehicle {k}:1 on link {k - 1}" in out, out[-3000:]
        assert f"SYSID_THISMAV    {k}.0" in out, out[-3000:]  # read back from vehicle k
    assert out.count("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED") == n, out[-3000:]
    assert out.count("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED") == n, out[-3000:]
    assert out.count(f"Received {24} parameters") == n  # each vehicle's whole table, fetched at connect
    armed = {e["id"] for e in truth_events(tmp_path) if e["kind"] == "armed"}
    modes = {e["id"] for e in truth_events(tmp_path) if e["kind"] == "mode" and e["detail"]["to"] == "GUIDED"}
    assert armed == modes == set(range(n))


# -- mavutil ---------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavutil_script_takes_off_and_lands(tmp_path: Path, autopilot: str) -> None:
    sim = start_sim(tmp_path, "--autopilot", autopilot, "--speedup", "8", "--ready-delay-s", "1")
    try:
        r = run_client([PY, str(CLIENTS / "mavutil_takeoff_land.py"), autopilot], 60.0)
    finally:
        stop(sim)
    assert r.returncode == 0, r.stdout[-3000:]
    seen = last_json(r.stdout)
    assert seen["takeoff_result"] == seen["land_result"] == m2.MAV_RESULT_ACCEPTED
    assert seen["top_m"] > 4.6 and seen["final_m"] < 0.3 and seen["disarmed"], seen
    traj = load_trajectory(tmp_path / "T" / "trajectory.csv", 1)
    assert 4.6 < traj.positions_m[:, 0, 2].max() < 6.0 and traj.positions_m[-1, 0, 2] < 0.2


# -- formation demo on each layout -------------------------------------------------------------------


@pytest.mark.slow
def test_demo_flies_on_the_px4_and_ardupilot_layouts(tmp_path: Path) -> None:
    """A one-waypoint variant of scenario 1, both layouts side by side (their ports do not overlap)."""
    d = yaml.safe_load((ROOT / "configs" / "scenario1.yaml").read_text())
    d["name"] = "short"
    d["navigation"]["waypoints_m"] = [[4.0, 0.0, 6.0]]
    d["navigation"]["hold_after_last_s"] = 2.0
    d["simulation"]["max_duration_s"] = 60
    config = tmp_path / "short.yaml"
    config.write_text(yaml.safe_dump(d))
    procs = {}
    for k, autopilot in enumerate(("px4", "ardupilot")):
        procs[autopilot] = subprocess.Popen(
            [FORMATION, "demo", str(config), "--autopilot", autopilot, "--speedup", "10",
             "--run-dir", str(tmp_path / autopilot), "--quiet", "--joystick-port", str(14600 + k)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    outs = {}
    for autopilot, p in procs.items():
        try:
            outs[autopilot] = p.communicate(timeout=180)[0]
        finally:
            stop(p)
    for autopilot in procs:
        assert procs[autopilot].returncode == 0, outs[autopilot][-3000:]
        s = json.loads((tmp_path / autopilot / "summary.json").read_text())
        assert s["mission_complete"] and s["contacts"] == 0 and s["max_bound_ratio"] < 0.5, s
        sim_out = (tmp_path / autopilot / "sim.log").read_text()
        layout = "14580->14540" if autopilot == "px4" else "tcp:5760"
        assert layout in sim_out, sim_out[:2000]


# -- the layouts' rules, in-process ------------------------------------------------------------------


def _frames(mav: m2.MAVLink, data: bytes) -> list:
    return [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


def _drain(mav: m2.MAVLink, s: socket.socket) -> list:
    """Every frame waiting on a socket (it must have a timeout)."""
    got: list = []
    while True:
        try:
            got += _frames(mav, s.recvfrom(65535)[0])
        except TimeoutError:
            return got


def test_px4_layout_pushes_from_boot_then_answers_only_its_first_partner() -> None:
    srv = SimServer(default_world(2), autopilot="px4", ports="px4", quiet=True, ready_delay_s=0.5)
    remote = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i, s in enumerate(remote):
            s.bind(("127.0.0.1", px4_remote_port(i)))
            s.settimeout(2.0)
        other.bind(("127.0.0.1", 0))
        other.settimeout(0.3)
        srv.step_chunks(110)  # 1.1 s: boot heartbeats and streams, nobody has spoken yet
        mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        for i, s in enumerate(remote):
            data, addr = s.recvfrom(65535)
            assert addr == ("127.0.0.1", px4_local_port(i))  # from 14580+i to 14540+i, unasked
            assert {m.get_srcSystem() for m in _frames(mav, data)} == {i + 1}
        assert [px4_remote_port(i) for i in (0, 9, 10, 40)] == [14540, 14549, 14549, 14549]
        # a client on another port speaks first: PX4 locks onto it and stops pushing to 14541
        ping = m2.MAVLink(None, srcSystem=250, srcComponent=190)
        other.sendto(ping.heartbeat_encode(6, 8, 0, 0, 0).pack(ping), ("127.0.0.1", px4_local_port(1)))
        srv.step_chunks(5)
        while True:  # drain what 14541 got before the lock
            remote[1].settimeout(0.05)
            try:
                remote[1].recvfrom(65535)
            except TimeoutError:
                break
        srv.step_chunks(120)
        with pytest.raises(TimeoutError):
            remote[1].recvfrom(65535)
        assert {m.get_srcSystem() for m in _drain(mav, other)} == {2}
        # a second client's command is still carried out, but the answer goes to the partner
        arm = ping.command_long_encode(2, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        remote[1].sendto(arm.pack(ping), ("127.0.0.1", px4_local_port(1)))
        srv.step_chunks(5)
        assert srv.autopilots[1].armed
        acks = [m for m in _drain(mav, other) if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [(m2.MAV_CMD_COMPONENT_ARM_DISARM, m2.MAV_RESULT_ACCEPTED)]
        with pytest.raises(TimeoutError):
            remote[1].recvfrom(65535)
        # vehicle 0 still pushes to 14540 (its own partner is unset)
        remote[0].settimeout(2.0)
        assert remote[0].recvfrom(65535)[1] == ("127.0.0.1", px4_local_port(0))
    finally:
        srv.close()
        for s in [*remote, other]:
            s.close()


def _tcp_client(port: int) -> socket.socket:
    c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    c.setblocking(False)
    return c


def _read_all(srv: SimServer, c: socket.socket, chunks: int) -> bytes:
    """Step the simulator ``chunks`` chunks, collecting what the client receives meanwhile."""
    got = b""
    for k in range(chunks + 5):  # a few more for the last bytes in flight (nothing is stepped then)
        if k < chunks:
            srv.step_chunks(1)
        else:
            time.sleep(0.01)
        try:
            while d := c.recv(65536):
                got += d
        except BlockingIOError:
            pass
    return got


def test_ardupilot_layout_serves_one_tcp_client_at_a_time_and_a_reconnect() -> None:
    srv = SimServer(default_world(2), autopilot="ardupilot", ports="ardupilot", quiet=True, ready_delay_s=0.5)
    srv.open()
    mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        assert [srv.port_of(i) for i in range(2)] == [ardupilot_port(0), ardupilot_port(1)] == [5760, 5770]
        a = _tcp_client(5760)
        b = _tcp_client(5760)  # waits in the backlog: SITL serves one client per port
        hb = [m for m in _frames(mav, _read_all(srv, a, 110)) if m.get_type() == "HEARTBEAT"]
        assert len(hb) >= 1 and {m.get_srcSystem() for m in hb} == {1}
        assert _read_all(srv, b, 5) == b""
        # a request split over two TCP segments is put together
        req = mav.param_request_read_encode(1, 1, b"SYSID_THISMAV", -1).pack(mav)
        a.sendall(req[:7])
        srv.step_chunks(2)
        a.sendall(req[7:])
        pv = [m for m in _frames(mav, _read_all(srv, a, 5)) if m.get_type() == "PARAM_VALUE"]
        assert [(m.param_id, m.param_value) for m in pv] == [("SYSID_THISMAV", 1.0)]
        a.close()  # the first client leaves: the waiting one is served
        got = _frames(mav, _read_all(srv, b, 110))
        assert any(m.get_type() == "HEARTBEAT" for m in got)
        b.close()
        c = _tcp_client(5760)  # and a client that reconnects later
        assert any(m.get_type() == "HEARTBEAT" for m in _frames(mav, _read_all(srv, c, 110)))
        c.close()
        assert srv.ports[0].connections == 3
        assert srv.rejections(0)["truncated"] == 0
    finally:
        srv.close()


def test_lockstep_repeats_the_boot_heartbeat_for_a_listening_client(tmp_path: Path) -> None:
    """In lockstep vehicle time waits for the first ground-station datagram; a client that listens
    first (udpin on the px4 layout) must still hear the vehicle, so its boot HEARTBEAT is repeated."""
    sim = start_sim(tmp_path, "--autopilot", "px4", "--lockstep")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        time.sleep(1.5)  # the client comes up after the first boot heartbeat went out
        s.bind(("127.0.0.1", 14540))
        s.settimeout(3.0)
        mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        hb = [m for m in _frames(mav, s.recvfrom(65535)[0]) if m.get_type() == "HEARTBEAT"]
        assert hb and hb[0].get_srcSystem() == 1 and hb[0].custom_mode == 4 << 16 | 3 << 24  # AUTO.LOITER
    finally:
        s.close()
        stop(sim)
    assert "stopped at t = 0.00 s simulated" in (tmp_path / "sim.out").read_text()  # time never started


def test_client_urls_follow_the_layouts() -> None:
    assert client_urls("px4", 12)[-3:] == ["udpin:127.0.0.1:14547", "udpin:127.0.0.1:14548",
                                          "udpin:127.0.0.1:14549"]  # 9, 10, 11 share 14549: 10 links
    assert len(client_urls("px4", 12)) == 10
    assert client_urls("ardupilot", 3) == ["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770", "tcp:127.0.0.1:5780"]
    assert client_urls("base", 2, 15000) == ["udpout:127.0.0.1:15000", "udpout:127.0.0.1:15001"]
    with pytest.raises(ValueError, match="port layout"):
        client_urls("qgc", 1)
    assert np.array_equal(np.diff([ardupilot_port(i) for i in range(5)]), [10] * 4)


def test_tcp_stream_splitter_resyncs_past_stray_markers_and_bad_crcs() -> None:
    """A stray 0xFD / 0xFE byte on the TCP stream (or a frame whose CRC fails) must not hold back or swallow
    the frames behind it: the splitter drops such a marker and hands on the valid frames at once."""
    from sim.transport import FrameSplitter

    mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = bytes(m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))

    def parsed(data: bytes) -> list[str]:
        rx = m2.MAVLink(None)
        rx.robust_parsing = True
        return [m.get_type() for m in rx.parse_buffer(data) or []]

    s = FrameSplitter()
    out = s.feed(b"\xfd" + hb)  # the stray marker claims 253 payload bytes; a whole heartbeat follows
    assert parsed(out) == ["HEARTBEAT"] and s.pending == 0 and s.stray_markers == 1
    bad = bytearray(hb)
    bad[-1] ^= 0xFF  # a heartbeat with a broken CRC, then a good one
    out = s.feed(bytes(bad) + hb)
    assert parsed(out).count("HEARTBEAT") == 1 and s.pending == 0 and s.stray_markers == 2
    assert s.feed(hb[:7]) == b"" and s.pending == 7  # an unfinished frame waits for the rest
    assert parsed(s.feed(hb[7:])) == ["HEARTBEAT"] and s.pending == 0
    assert s.feed(b"\xfe") == b"" and s.pending == 1  # a lone marker waits: it may start a frame
