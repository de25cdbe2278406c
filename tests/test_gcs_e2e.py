"""End to end: ``formation sim`` and ``formation gcs`` as separate processes over UDP on 127.0.0.1
(ports 26400-26499), scenario 1, figures checked from the simulator's truth log."""

from __future__ import annotations

import functools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2
from side_by_side import Runs, wanted

from control.ppc import distance_uncertainty
from formation.metrics import summarize
from rundir import load_trajectory
from scenario import load_scenario

pytestmark = pytest.mark.slow

FORMATION = str(Path(sys.executable).with_name("formation"))
SCENARIO = "configs/scenario1.yaml"
SPEEDUP = 5
FULL = [("ardupilot", 26400), ("px4", 26420)]  # (autopilot, base port) of the complete flights
# Each flight (two processes, ~0.4 of a core, mostly waiting on the simulated clock) runs in the
# module fixture ``flights``, WORKERS at a time, each on its own ports and core (see side_by_side);
# every test asserts on its own flight (figures as in the serial run: waypoint times within 0.05 s,
# bound ratio 0.032-0.034 with the old noise-free default; with GPS-grade estimates the truth bound ratio
# is 0.55-0.56 and the final truth edge error 0.61-0.62 m, the estimates' own error).
WORKERS = 2


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def start_sim(tmp: Path, port: int, autopilot: str = "ardupilot", *extra: str) -> subprocess.Popen:
    return subprocess.Popen([FORMATION, "sim", SCENARIO, "--count", "5", "--speedup", str(SPEEDUP),
                             "--ports", "base", "--base-port", str(port), "--autopilot", autopilot,
                             "--run-dir", str(tmp / "T"), "--lockstep", *extra],
                            stdout=open(tmp / "sim.out", "w"), stderr=subprocess.STDOUT)


def gcs_cmd(tmp: Path, port: int, *extra: str) -> list[str]:
    cmd = [FORMATION, "gcs", SCENARIO, "--run-dir", str(tmp / "G"), "--lockstep"]
    for k in range(5):
        cmd += ["--vehicle", f"udpout:127.0.0.1:{port + k}"]
    return cmd + list(extra)


def truth_summary(tmp: Path) -> tuple[dict, dict, list[dict]]:
    sc = load_scenario(SCENARIO)
    g = json.loads((tmp / "G" / "summary.json").read_text())
    te, tl = g["t_engage_vehicle_s"], g["t_land_s"]
    truth = summarize(load_trajectory(tmp / "T" / "trajectory.csv", 5), sc, t_engage_s=te, t_end_s=te + tl,
                      source="truth")
    events = [json.loads(line) for line in (tmp / "T" / "events.jsonl").read_text().splitlines() if line]
    return g, truth, events


def assert_scenario1_figures(truth: dict, events: list[dict]) -> None:
    sc = load_scenario(SCENARIO)
    f = sc.formation
    print("truth:", json.dumps(truth))  # shown by pytest when an assertion below fails
    assert truth["mission_complete"] is True and None not in truth["waypoints_reached_s"]
    assert truth["max_bound_ratio"] < 1.0
    assert truth["min_pair_distance_m"] > f.d_low_m
    assert truth["max_leader_distance_m"] <= f.enclosing_radius_m
    assert truth["min_obstacle_clearance_m"] > 0.0
    assert truth["min_altitude_m"] >= sc.workspace.floor_z_m
    # the law holds the estimated edges (to 0.15 m, as without position noise); the true edge is off from
    # the estimated one by the estimates' own error, up to u = 3 sqrt(2) vehicles.position_sigma_m
    assert truth["final_edge_error_max_m"] <= distance_uncertainty(sc.vehicles.position_sigma_m) + 0.15
    assert not [e for e in events if e["kind"] in ("contact", "ground_impact")]


class JoystickSpammer(threading.Thread):
    """MANUAL_CONTROL that must change nothing: from a stranger to the leader, and from 255 to a follower."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.stop_flag = threading.Event()

    def run(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger = m2.MAVLink(None, srcSystem=42, srcComponent=190)
        gcs = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        while not self.stop_flag.wait(0.04):
            s.sendto(m2.MAVLink_manual_control_message(1, 1000, 0, 500, 0, 0).pack(stranger), ("127.0.0.1", self.port))
            s.sendto(m2.MAVLink_manual_control_message(2, 0, 1000, 500, 0, 0).pack(gcs), ("127.0.0.1", self.port))
        s.close()


def fly_scenario1(tmp_path: Path, autopilot: str, port: int) -> subprocess.CompletedProcess:
    sim = start_sim(tmp_path, port, autopilot)
    spam = JoystickSpammer(port + 19)
    try:
        spam.start()
        cmd = gcs_cmd(tmp_path, port, "--autopilot", "auto", "--joystick", f"udpin:127.0.0.1:{port + 19}")
        return subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    finally:
        spam.stop_flag.set()
        stop(sim)


@pytest.mark.parametrize("autopilot,port", FULL)
def test_scenario1_flies_to_completion_over_mavlink(flights, autopilot, port):
    tmp_path, gcs = flights[autopilot]
    events_log = (tmp_path / "G" / "events.log").read_text()
    assert gcs.returncode == 0, events_log[-3000:] + gcs.stderr[-2000:]
    g, truth, events = truth_summary(tmp_path)
    print("gcs summary:", json.dumps(g))
    assert_scenario1_figures(truth, events)
    assert g["autopilots"] == [autopilot] * 5
    # the ground station's estimates agree with the truth
    assert g["mission_complete"] is True
    assert np.allclose(g["waypoints_reached_s"], truth["waypoints_reached_s"], atol=0.5)
    # the rejected joystick changed nothing
    assert g["human"]["accepted"] == 0 and g["human"]["rejected_sender"] > 50 and g["human"]["rejected_target"] > 50
    assert g["human_input_s"] == 0.0
    assert "landed" in events_log and "-> done: mission complete; all vehicles landed and disarmed" in events_log
    assert sum(e["kind"] == "disarmed" for e in events) == 5


def fly_sigkill(tmp_path: Path, port: int) -> float:
    """Signed flight; the ground station is SIGKILLed at waypoint 1. Returns the (monotonic) kill time."""
    key = tmp_path / "signing.key"
    key.write_bytes(bytes(range(100, 132)))
    key.chmod(0o600)
    sim = start_sim(tmp_path, port, "ardupilot", "--key", str(key))
    gcs = subprocess.Popen(gcs_cmd(tmp_path, port, "--joystick", "none", "--key", str(key)),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        log = tmp_path / "G" / "events.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if log.exists() and "waypoint 1/3 reached" in log.read_text():
                break
            time.sleep(0.2)
        else:
            pytest.fail("the mission did not reach waypoint 1")
        os.kill(gcs.pid, signal.SIGKILL)
        gcs.wait(10)
        killed_wall = time.monotonic()
        # GUID_TIMEOUT 3 s + slowing down 1 s + margin, in simulated seconds
        time.sleep(6.0 / SPEEDUP + 1.0)
    finally:
        stop(gcs)
        stop(sim)
    return killed_wall


def test_sigkill_midflight_leaves_vehicles_holding(flights):
    """Also flown with MAVLink 2 signing on both sides: the vehicles accept only signed commands."""
    tmp_path, killed_wall = flights["sigkill"]
    assert killed_wall > 0
    events = [json.loads(line) for line in (tmp_path / "T" / "events.jsonl").read_text().splitlines() if line]
    timeouts = {e["id"] for e in events if e["kind"] == "setpoint_timeout"}
    assert timeouts == {0, 1, 2, 3, 4}
    assert not [e for e in events if e["kind"] in ("contact", "ground_impact")]
    traj = load_trajectory(tmp_path / "T" / "trajectory.csv", 5)
    t_timeout = max(e["t_s"] for e in events if e["kind"] == "setpoint_timeout")
    late = traj.t_s > t_timeout + 1.5
    assert late.sum() > 5
    v = np.linalg.norm(np.diff(traj.positions_m[late], axis=0), axis=-1) / np.diff(traj.t_s[late])[:, None]
    assert float(v[-5:].max()) < 0.3  # stopped and holding
    assert float(traj.positions_m[late][..., 2].min()) > 1.0  # still in the air, not fallen


class CuttableProxy(threading.Thread):
    """UDP relay between the ground station and one simulated vehicle; ``cut()`` silences the vehicle."""

    def __init__(self, listen_port: int, vehicle_port: int) -> None:
        super().__init__(daemon=True)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", listen_port))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.connect(("127.0.0.1", vehicle_port))
        self.front.settimeout(0.05)
        self.back.settimeout(0.0)
        self.gcs_addr = None
        self.cut_flag = threading.Event()
        self.stop_flag = threading.Event()

    def cut(self) -> None:
        self.cut_flag.set()

    def run(self) -> None:
        import select

        while not self.stop_flag.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if self.cut_flag.is_set():
                    continue
                if s is self.front:
                    self.gcs_addr = addr
                    self.back.send(data)
                elif self.gcs_addr is not None:
                    self.front.sendto(data, self.gcs_addr)
        self.front.close()
        self.back.close()


def fly_silent(tmp_path: Path, port: int) -> tuple[int, Path]:
    proxy = CuttableProxy(port + 10, port + 2)  # vehicle 3 (index 2) through the proxy
    sim = start_sim(tmp_path, port)
    proxy.start()
    urls = [f"udpout:127.0.0.1:{port + k}" for k in range(5)]
    urls[2] = f"udpout:127.0.0.1:{port + 10}"
    # this test pins the hold-and-land reaction (tests/test_gcs_fly_on_e2e.py flies continue, the default)
    from formation.bench_faults import write_scenario

    land_all = write_scenario(tmp_path / "land_all.yaml", (), Path(SCENARIO), "land_all")
    cmd = [FORMATION, "gcs", str(land_all), "--run-dir", str(tmp_path / "G"), "--joystick", "none", "--lockstep"]
    for u in urls:
        cmd += ["--vehicle", u]
    gcs = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        log = tmp_path / "G" / "events.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and gcs.poll() is None:
            if log.exists() and "waypoint 1/3 reached" in log.read_text():
                break
            time.sleep(0.1)
        proxy.cut()
        code = gcs.wait(120)
        time.sleep(1.0)
    finally:
        stop(gcs)
        stop(sim)
        proxy.stop_flag.set()
    return code, log


def test_vehicle_silent_midflight_makes_all_hold_and_land(flights):
    tmp_path, (code, log) = flights["silent"]
    events_log = log.read_text()
    assert code == 4, events_log[-3000:]  # vehicle 3 cannot be confirmed landed
    # a frozen position breaks the edge bounds within a fraction of a second, before stale_telemetry_s
    assert "vehicle 3 lost: no position" in events_log or "late positions: vehicle 3" in events_log
    assert "-> abort-hold" in events_log and "-> land" in events_log
    events = [json.loads(line) for line in (tmp_path / "T" / "events.jsonl").read_text().splitlines() if line]
    disarmed = {e["id"] for e in events if e["kind"] == "disarmed"}
    assert disarmed == {0, 1, 3, 4}
    assert 2 in {e["id"] for e in events if e["kind"] == "setpoint_timeout"}  # the silent one stopped by itself
    assert not [e for e in events if e["kind"] in ("contact", "ground_impact")]
    traj = load_trajectory(tmp_path / "T" / "trajectory.csv", 5)
    p = traj.positions_m
    a, b = np.triu_indices(5, 1)
    assert float(np.linalg.norm(p[:, a] - p[:, b], axis=-1).min()) > load_scenario(SCENARIO).formation.d_low_m


# -- the flights, side by side -------------------------------------------------------------------


def _flights_of(item: pytest.Item) -> list[str]:
    callspec = getattr(item, "callspec", None)
    if callspec is not None and "autopilot" in callspec.params:
        return [callspec.params["autopilot"]]
    return {"test_sigkill_midflight_leaves_vehicles_holding": ["sigkill"],
            "test_vehicle_silent_midflight_makes_all_hold_and_land": ["silent"]}.get(item.originalname, [])


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory):
    """name -> (its directory, what its flight returned), for the flights the selected tests read."""
    names = wanted(request, __file__, _flights_of)
    plan = {**{a: functools.partial(fly_scenario1, autopilot=a, port=p) for a, p in FULL},  # longest first
            "silent": functools.partial(fly_silent, port=26460), "sigkill": functools.partial(fly_sigkill, port=26440)}

    def job(name):
        d = tmp_path_factory.mktemp(name)
        return lambda: (d, plan[name](d))

    with Runs({name: job(name) for name in plan if name in names}, WORKERS, pin=True) as runs:
        yield runs
