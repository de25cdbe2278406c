"""The live view without a browser: the address rule (loopback by default, a public address refused
without the flag, by every command that serves the page), a taken port refused instead of moved, the
page's messages never reaching the flight's process, the ground station's feed bounded in rate, and the
replay's frames equal to the run directory's rows."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenario import load_scenario
from view import Frame, ViewAddressError, check_view_binding, parse_view_address, scene_from_scenario
from view.address import DEFAULT_VIEW, is_loopback_host

ROOT = Path(__file__).resolve().parents[1]
FORMATION = str(Path(sys.executable).with_name("formation"))
SCENARIO = ROOT / "configs" / "scenario1.yaml"


@pytest.fixture(scope="module")
def scene():
    return scene_from_scenario(load_scenario(SCENARIO))


def test_addresses_parse_and_default_to_loopback() -> None:
    assert DEFAULT_VIEW == "127.0.0.1:8080"
    assert parse_view_address(DEFAULT_VIEW) == ("127.0.0.1", 8080)
    assert parse_view_address("8081") == ("127.0.0.1", 8081)  # a bare port stays on loopback
    assert parse_view_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    for bad, what in (("http", "must be a number"), ("127.0.0.1:70000", "not in 1..65535"),
                      ("[::1]:8080", "IPv6"), (":8080", "empty host"), ("1:2:3", "IPv6")):
        with pytest.raises(ViewAddressError, match=what):
            parse_view_address(bad)
    assert is_loopback_host("127.0.0.1") and is_loopback_host("127.9.9.9") and is_loopback_host("localhost")
    assert not is_loopback_host("0.0.0.0") and not is_loopback_host("192.168.1.5")
    assert not is_loopback_host("example.org")  # a name may resolve anywhere


def test_a_public_address_needs_the_flag() -> None:
    check_view_binding("127.0.0.1", expose=False)
    for host in ("0.0.0.0", "10.1.2.3", "myhost"):
        with pytest.raises(ViewAddressError, match="--view-expose"):
            check_view_binding(host, expose=False)
        check_view_binding(host, expose=True)


@pytest.mark.parametrize("argv", [
    ["gcs", str(SCENARIO), "--view", "0.0.0.0:8080"],
    ["demo", "1", "--view", "0.0.0.0:8080"],
    ["sim", str(SCENARIO), "--view", "0.0.0.0:8080"],
    ["report", str(ROOT / "configs"), "--view", "0.0.0.0:8080"],
])
def test_every_command_refuses_a_public_view_without_the_flag(argv: list[str], tmp_path: Path) -> None:
    if argv[0] == "report":  # a run directory, so that only the address can be what is refused
        (tmp_path / "trajectory.csv").write_text("t_s,id,x_m,y_m,z_m\n")
        argv = ["report", str(tmp_path), *argv[2:]]
    r = subprocess.run([FORMATION, *argv], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "not a loopback address" in r.stderr and "--view-expose" in r.stderr
    assert "Traceback" not in r.stderr


def _listening_hosts(port: int) -> set[str]:
    """Local addresses of the TCP sockets listening on ``port`` (from /proc/net/tcp)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, _, state = line.split()[1], line.split()[2], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":  # LISTEN
            out.add(socket.inet_ntoa(bytes.fromhex(addr)[::-1]))
    return out


def test_the_view_binds_loopback_refuses_a_taken_port_and_hears_nothing_from_the_page(scene) -> None:
    """The view process listens on 127.0.0.1 only; a second view on its port is refused (viser would move to
    the next port by itself); and what a page sends (junk, GUI updates, camera moves) never comes back up the
    pipe to the flight's process, the only way out of the view."""
    import msgspec
    import viser
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    from view.process import ViewProcess
    from view.server import ViewError

    host, port = parse_view_address(DEFAULT_VIEW)
    v = ViewProcess(scene, host, port)
    v.start()
    try:
        assert _listening_hosts(port) == {"127.0.0.1"}
        with pytest.raises(ViewError, match="port in use"):
            ViewProcess(scene, host, port).start()
        v.offer(Frame(t_s=0.0, positions_m=np.zeros((5, 3))))
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                     open_timeout=20) as ws:
            ws.recv(timeout=20)  # the scene arrives: the page is connected as a browser would be
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": "x", "updates": {"value": 1}}))
            ws.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", "wxyz": [1, 0, 0, 0],
                                            "position": [0, 0, 0], "fov": 1.0, "near": 0.1, "far": 100.0,
                                            "image_height": 10, "image_width": 10, "look_at": [0, 0, 0],
                                            "up_direction": [0, 0, 1]}))
            try:
                ws.send(b"\x00junk\xff")  # viser may close the connection on this: fine
            except ConnectionClosed:
                pass
        assert not v._conn.poll(1.0), "the view process sent something towards the flight"
        v.offer(Frame(t_s=1.0, positions_m=np.ones((5, 3))))
        assert v._proc.is_alive()
    finally:
        v.close()
    assert v._proc.exitcode == 0


def test_the_feed_hands_frames_at_a_bounded_rate() -> None:
    """The ground station's side: a tick costs a clock read between frames; at 8 Hz, 128 ticks of 1/64 s
    hand over 16 frames (every 8th tick), and the sink's return value is ignored (nothing flows back)."""
    from gcs.view_feed import ViewFeed

    now = [0.0]
    got: list[Frame] = []
    feed = ViewFeed(lambda f: got.append(f) or "ignored", rate_hz=8.0, clock=lambda: now[0])  # type: ignore[func-returns-value]
    built = []
    feed.frame = lambda m, t, p, out: built.append(t) or Frame(t_s=t, positions_m=p)  # type: ignore[method-assign,assignment]
    for k in range(128):
        now[0] = k / 64  # binary fractions: exact, so the test pins the rule and not float rounding
        feed.offer(None, k / 64, np.zeros((5, 3)), None)  # type: ignore[arg-type]
    assert len(got) == 16 and built == [k / 8 for k in range(16)]
    with pytest.raises(ValueError, match="rate_hz"):
        ViewFeed(got.append, rate_hz=0.0)


def test_the_simulators_feed_hands_the_truth() -> None:
    """``formation sim --view``: true positions (ENU), each vehicle's mode and armed state, the vehicles'
    clock; no link figures (the simulator has none to measure: nan, shown as '-')."""
    import math
    import types

    from sim.view_feed import TruthFeed

    aps = [types.SimpleNamespace(sysid=i + 1, mode=4, armed=i == 0, mode_name=lambda m: f"MODE{m}") for i in range(3)]
    server = types.SimpleNamespace(autopilots=aps)
    now = [0.0]
    got: list[Frame] = []
    feed = TruthFeed(got.append, rate_hz=4.0, clock=lambda: now[0])
    for k in range(16):
        now[0] = k / 16
        feed.offer(server, 10.0 + k / 16, np.tile([float(k), 2.0 * k, -3.0], (3, 1)))  # type: ignore[arg-type]
    assert [f.t_s for f in got] == [10.0, 10.25, 10.5, 10.75]
    f = got[1]
    assert f.source == "truth" and f.clock == "vehicle"
    assert f.positions_m[0].tolist() == [8.0, 4.0, 3.0]  # NED (north 4, east 8, down -3) -> ENU
    assert [(r.sysid, r.mode, r.armed) for r in f.vehicles] == [(1, "MODE4", True), (2, "MODE4", False),
                                                                (3, "MODE4", False)]
    assert all(math.isnan(r.link_age_s) and math.isnan(r.packet_loss) for r in f.vehicles)
    assert f.edge_ratio is None


def test_edges_are_coloured_by_their_bound_ratio() -> None:
    from view.server import ratio_rgb_array

    rgb = ratio_rgb_array(np.array([0.0, 0.5, 1.0, 2.0, np.nan]))
    assert rgb.tolist() == [[0, 255, 40], [255, 255, 40], [255, 0, 40], [255, 0, 40], [150, 150, 150]]


def test_a_fault_of_the_view_never_reaches_the_tick() -> None:
    """A sink (or frame) that raises stops the view, once, and the caller's tick goes on."""
    from gcs.view_feed import ViewFeed

    calls = []

    def broken(f: Frame) -> None:
        calls.append(f)
        raise RuntimeError("page gone")

    feed = ViewFeed(broken, rate_hz=100.0, clock=lambda: float(len(calls)))
    feed.frame = lambda m, t, p, out: Frame(t_s=t, positions_m=p)  # type: ignore[method-assign,assignment]
    for k in range(5):
        feed.offer(None, float(k), np.zeros((5, 3)), None)  # type: ignore[arg-type]
    assert len(calls) == 1 and feed.frames == 0


def test_the_replay_of_a_replanned_run_follows_its_segments(tmp_path: Path) -> None:
    """A run that lost its leader (on_vehicle_loss continue, in process): before the re-plan every edge
    and vehicle 0 leading; after it the lost vehicle's edges are NaN, the others equal edges.csv's rows
    of the new segment, and the elected leader leads."""
    import dataclasses

    from formation.simulate import run_simulation
    from rundir import read_edges, read_segments
    from scenario.model import Fault
    from view.replay import Replay

    sc = dataclasses.replace(load_scenario(SCENARIO), faults=(Fault(20.0, "silent", 0),))
    run_simulation(sc, tmp_path / "run", model="quadrotor", plots=False, progress=False)
    scene = scene_from_scenario(sc)
    rp = Replay(tmp_path / "run", scene)
    seg = read_segments(tmp_path / "run" / "segments.json")["segments"]
    assert len(seg) == 2 and seg[1]["leader"] != 0
    before, after = rp.frame_at(10.0), rp.frame_at(seg[1]["t0_s"] + 5.0)
    assert before.leader == 0 and after.leader == seg[1]["leader"]
    assert before.edge_error_m is not None and after.edge_error_m is not None
    assert np.all(np.isfinite(before.edge_error_m))
    dropped = (scene.edge_i == 0) | (scene.edge_j == 0)
    assert np.all(np.isnan(after.edge_error_m[dropped])) and np.all(np.isfinite(after.edge_error_m[~dropped]))
    e = read_edges(tmp_path / "run" / "edges.csv")
    at = (e["t_s"] == after.t_s) & (e["segment"] == 1)
    rows = {(int(i), int(j)): x for i, j, x in zip(e["i"][at], e["j"][at], e["error_m"][at], strict=True)}
    for k in np.flatnonzero(~dropped):
        a, b = int(scene.edge_i[k]), int(scene.edge_j[k])
        assert after.edge_error_m[k] == pytest.approx(rows.get((a, b), rows.get((b, a))))
