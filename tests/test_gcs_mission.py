"""The whole ground station (links, adapters, mission, loop, supervisor, run directory) against the
fake vehicles of test_gcs_fakevehicle over real UDP on 127.0.0.1 (ports 26000-26199).

Each test's mission is flown by the module fixture ``missions`` in a worker process (see there), and
the test asserts on what its own mission returned."""

from __future__ import annotations

import asyncio
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink import mavutil
from side_by_side import Runs, wanted
from test_gcs_fakevehicle import FakeFleet, fleet_for

from gcs.cli import fly
from gcs.mission import ExitCode
from scenario import parse_scenario


def short_scenario(tmp_path: Path, **gcs_overrides) -> object:
    """Scenario 1 with one nearby waypoint and a short hold: a whole mission in ~40 s vehicle time."""
    raw = yaml.safe_load(Path("configs/scenario1.yaml").read_text())
    raw["navigation"]["waypoints_m"] = [[6.0, 3.0, 7.0]]
    raw["navigation"]["hold_after_last_s"] = 3.0
    raw["simulation"]["max_duration_s"] = 60.0
    raw.setdefault("gcs", {}).update({"ready_timeout_s": 20.0, **gcs_overrides})
    # the fake vehicles share this process's event loop at speed-up 5-10: ticks come late by more than a
    # real flight's budget without anything being at stake here (the watchdog has tests of its own)
    raw.setdefault("safety", {}).update({"max_tick_late_s": 5.0, "max_late_ticks": 1000})
    # these tests pin the hold-and-land reaction to a lost vehicle (tests/test_gcs_fly_on_e2e.py: continue)
    raw["safety"]["on_vehicle_loss"] = "land_all"
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(raw))
    return parse_scenario(raw, str(path))


def run_mission(sc, port: int, out: Path, autopilot: str = "ardupilot", speedup: float = 10.0, setup=None,
                yaws=None, during=None):
    fakes = fleet_for(sc, port, autopilot, yaws=yaws)
    if setup:
        setup(fakes)

    async def main():
        async with FakeFleet(fakes, speedup=speedup) as fleet:
            task = asyncio.create_task(fly(sc, [f"udpout:127.0.0.1:{port + k}" for k in range(len(fakes))],
                                           "auto", None, [], str(out), discover_timeout_s=10.0, status=False))
            if during is not None:
                await during(fakes)
            code = await asyncio.wait_for(task, 120)
            return code, fleet.max_pair_m

    code, min_pair = asyncio.run(main())
    return code, fakes, min_pair


def read_csv(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def stripped(fakes):
    """The fakes without their MAVLink objects (which do not pickle): the tests read only their state."""
    for f in fakes:
        f.mav = f.rx = None
    return fakes


def fly_short(tmp_path, autopilot, port):
    sc = short_scenario(tmp_path)
    out = tmp_path / "run"
    # yaw 90 deg on some vehicles: eq. 21 must rotate their commands
    yaws = [0.0, math.pi / 2, -math.pi / 2, math.pi, 0.3]
    code, fakes, min_pair = run_mission(sc, port, out, autopilot, yaws=yaws)
    return sc, out, code, stripped(fakes), min_pair


SHORT = [("ardupilot", 26000), ("px4", 26010)]


@pytest.mark.parametrize("autopilot,port", SHORT)
def test_short_mission_completes_lands_and_writes_run_dir(missions, autopilot, port):
    sc, out, code, fakes, min_pair = missions[f"short-{autopilot}"]
    events = (out / "events.log").read_text()
    assert code == ExitCode.OK, events
    assert all(not f.armed and f.on_ground() for f in fakes)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mission_complete"] is True and summary["source"] == "estimate"
    assert summary["max_bound_ratio"] < 1.0
    assert summary["min_pair_distance_m"] > sc.formation.d_low_m
    assert min_pair > sc.formation.d_low_m  # from the fakes' truth, including take-off and landing
    # mission order in the log
    order = ["-> telemetry", "-> health", "-> arm+takeoff", "-> climb", "-> hover", "-> check", "-> engaged",
             "-> hold-last", "-> land", "-> disarm", "-> done"]
    idx = [events.index(s) for s in order]
    assert idx == sorted(idx)
    # the fakes were asked for telemetry before anything else, and flew in their heading frame
    lead = fakes[0]
    assert lead.commands[0][1] == 511
    sps = [s for f in fakes for s in f.setpoints]
    assert {s[2] for s in sps} == {1479}
    assert {s[1] for s in sps} == ({9} if autopilot == "ardupilot" else {8})
    # truth: the formation centroid reached the waypoint (tolerance 1 m) while the mission ran
    wp = np.array(sc.navigation.waypoints_m[0])
    traj = read_csv(out / "trajectory.csv")
    assert set(traj[:, 1].astype(int)) == set(range(5))
    t_vals = np.unique(traj[:, 0])
    assert t_vals[0] == 0.0 and t_vals[-1] == pytest.approx(summary["t_land_s"], abs=0.5)
    cent = np.array([traj[traj[:, 0] == t][:, 2:5].mean(axis=0) for t in t_vals[t_vals >= 0]])
    assert np.min(np.linalg.norm(cent - wp, axis=1)) <= 1.0
    edges = read_csv(out / "edges.csv")
    assert edges.shape[1] == 8 and len(edges) > 10 * len(sc.formation.edges)  # the last column: segment
    cmds = read_csv(out / "commands.csv")
    assert cmds.shape[1] == 9
    assert (out / "scenario.yaml").read_text() == Path(sc.path).read_text()
    # the tlog holds traffic both ways and pymavlink reads it
    mlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    kinds = {}
    while (m := mlog.recv_match()) is not None:
        kinds[(m.get_srcSystem(), m.get_type())] = kinds.get((m.get_srcSystem(), m.get_type()), 0) + 1
    assert kinds[(255, "SET_POSITION_TARGET_LOCAL_NED")] > 100
    assert kinds[(1, "GLOBAL_POSITION_INT")] > 100
    assert kinds[(255, "HEARTBEAT")] >= 3


def fly_silent(tmp_path):
    sc = short_scenario(tmp_path)
    sc_long = sc  # the silent vehicle is detected within stale_telemetry_s (1 s)
    out = tmp_path / "run"

    def setup(fakes):
        fakes[3].silent_from_s = 25.0  # well after take-off (ready 2 s, climb ~5 s)

    code, fakes, min_pair = run_mission(sc_long, 26020, out, setup=setup)
    return sc, out, code, stripped(fakes), min_pair


def test_vehicle_that_goes_silent_makes_all_hold_and_land(missions):
    sc, out, code, fakes, min_pair = missions["silent"]
    events = (out / "events.log").read_text()
    assert code == ExitCode.NOT_LANDED, events  # vehicle 4 cannot be confirmed down
    assert "vehicle 4 lost: no position" in events
    assert "-> abort-hold" in events and "-> land" in events
    others = [f for k, f in enumerate(fakes) if k != 3]
    assert all(not f.armed and f.on_ground() for f in others)
    assert all(f.custom_mode == 9 for f in others)
    assert min_pair > sc.formation.d_low_m
    # vehicle 4 got no setpoints after landing began: it stops by its own GUID_TIMEOUT
    summary = json.loads((out / "summary.json").read_text())
    assert "vehicle 4 lost" in summary["exit_reason"]


def fly_out_of_guided(tmp_path):
    sc = short_scenario(tmp_path)
    out = tmp_path / "run"

    def setup(fakes):
        fakes[2].switch_mode_at_s = (26.0, 5)  # a pilot takes over in LOITER
        fakes[1].params["MAV_GCS_SYSID"] = 200.0  # expects another ground station: warned, not fatal

    code, fakes, min_pair = run_mission(sc, 26030, out, setup=setup)
    return sc, out, code, stripped(fakes), min_pair


def test_vehicle_switched_out_of_guided_makes_all_land(missions):
    sc, out, code, fakes, min_pair = missions["out-of-guided"]
    events = (out / "events.log").read_text()
    assert code == ExitCode.ABORTED, events
    assert "vehicle 3 lost: left the offboard mode (now LOITER)" in events
    assert "warning: vehicle 2: MAV_GCS_SYSID = 200 but this ground station is system 255" in events
    assert events.count("MAV_GCS_SYSID") == 1
    assert all(not f.armed and f.on_ground() for f in fakes)
    assert min_pair > sc.formation.d_low_m


def fly_refused_arm(tmp_path):
    sc = short_scenario(tmp_path)
    out = tmp_path / "run"

    def setup(fakes):
        fakes[1].refuse[400] = 4  # MAV_RESULT_FAILED

    code, fakes, _ = run_mission(sc, 26040, out, setup=setup)
    return out, code, stripped(fakes)


def test_refused_arm_lands_the_others_and_names_the_vehicle(missions):
    out, code, fakes = missions["refused-arm"]
    events = (out / "events.log").read_text()
    assert code == ExitCode.ABORTED, events
    assert "vehicle 2: MAV_CMD_COMPONENT_ARM_DISARM (400) failed: MAV_RESULT_FAILED" in events
    assert all(not f.armed and f.on_ground() for f in fakes)


def fly_missing_vehicle(tmp_path):
    sc = short_scenario(tmp_path)
    fakes = fleet_for(sc, 26050)[:4]

    async def main():
        async with FakeFleet(fakes, speedup=10.0):
            return await fly(sc, [f"udpout:127.0.0.1:{26050 + k}" for k in range(5)], "auto", None, [],
                             str(tmp_path / "run"), discover_timeout_s=1.5, status=False)

    return tmp_path, asyncio.run(main()), stripped(fakes)


def test_missing_vehicle_is_a_startup_error_naming_it(missions):
    tmp_path, code, fakes = missions["missing-vehicle"]
    assert code == ExitCode.STARTUP
    events = (tmp_path / "run" / "events.log").read_text()
    assert "system id(s) [5]" in events
    assert all(not f.armed for f in fakes)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["mission_complete"] is False and "system id(s) [5]" in summary["exit_reason"]


def fly_same_sysid(tmp_path):
    sc = short_scenario(tmp_path)
    fakes = fleet_for(sc, 26060)
    fakes[4].sysid = 2
    fakes[4].mav = type(fakes[4].mav)(None, srcSystem=2, srcComponent=1)

    async def main():
        async with FakeFleet(fakes, speedup=10.0):
            return await fly(sc, [f"udpout:127.0.0.1:{26060 + k}" for k in range(5)], "auto", None, [],
                             str(tmp_path / "run"), discover_timeout_s=3.0, status=False)

    return tmp_path, asyncio.run(main()), stripped(fakes)


def test_same_sysid_on_two_links_is_a_startup_error_naming_both(missions):
    tmp_path, code, fakes = missions["same-sysid"]
    assert code == ExitCode.STARTUP
    events = (tmp_path / "run" / "events.log").read_text()
    assert "system id 2 is on two links: udpout:127.0.0.1:26061 and udpout:127.0.0.1:26064" in events
    assert all(not f.armed for f in fakes)


def _joystick_sender(port: int, sender: int, target: int, x: int = 0, y: int = 0, replies: list | None = None):
    """A scripted MANUAL_CONTROL sender at 25 Hz (wall), like QGroundControl with a joystick; collects
    the ground station's NAMED_VALUE_FLOAT mission_t replies."""
    import socket

    from pymavlink.dialects.v20 import ardupilotmega as m2

    async def during(fakes):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setblocking(False)
        mav = m2.MAVLink(None, srcSystem=sender, srcComponent=190)
        rx = m2.MAVLink(None)
        try:
            stop_at = None
            for _ in range(25 * 8):
                if stop_at is None and replies:
                    stop_at = asyncio.get_running_loop().time() + 0.8  # push for ~4 s of mission time
                if stop_at is not None and asyncio.get_running_loop().time() > stop_at:
                    break
                s.sendto(m2.MAVLink_manual_control_message(target, x, y, 500, 0, 0).pack(mav), ("127.0.0.1", port))
                mav.seq = (mav.seq + 1) % 256
                await asyncio.sleep(0.04)
                while True:
                    try:
                        data = s.recv(65536)
                    except BlockingIOError:
                        break
                    for m in rx.parse_buffer(data) or []:
                        if replies is not None and m.get_type() == "NAMED_VALUE_FLOAT":
                            replies.append((m.name, m.value))
        finally:
            s.close()

    return during


def run_with_joystick(sc, port: int, out: Path, during):
    fakes = fleet_for(sc, port)

    async def main():
        async with FakeFleet(fakes, speedup=5.0):
            task = asyncio.create_task(fly(sc, [f"udpout:127.0.0.1:{port + k}" for k in range(5)], "auto",
                                           f"udpin:127.0.0.1:{port + 9}", [], str(out), discover_timeout_s=10.0,
                                           status=False))
            sender = asyncio.create_task(during(fakes))
            code = await asyncio.wait_for(task, 120)
            sender.cancel()
            return code

    return asyncio.run(main())


JOYSTICK = [("accepted", 26100, 255, 1), ("follower", 26110, 255, 2), ("stranger", 26120, 42, 1)]


def fly_with_joystick(tmp_path, port, sender, target):
    sc = short_scenario(tmp_path)
    out = tmp_path / "run"
    replies = []
    code = run_with_joystick(sc, port, out, _joystick_sender(port + 9, sender, target, x=1000, replies=replies))
    return sc, out, code, replies


def test_manual_control_changes_route_only_from_allowed_sender_to_leader(missions):
    results = {}
    replies: dict[str, list] = {}
    for name, _, _, _ in JOYSTICK:  # (the three missions were flown side by side, each on its own ports)
        sc, out, code, replies[name] = missions[f"joystick-{name}"]
        assert code == ExitCode.OK, (out / "events.log").read_text()
        cmds = read_csv(out / "commands.csv")
        traj = read_csv(out / "trajectory.csv")
        lead = traj[(traj[:, 1] == 0) & (traj[:, 0] >= 0)]
        results[name] = (json.loads((out / "summary.json").read_text()), cmds[cmds[:, 1] == 0], lead)
    acc, fol, stra = results["accepted"], results["follower"], results["stranger"]
    assert acc[0]["human"]["accepted"] > 20 and acc[0]["human_input_s"] > 1.0
    # world frame: stick forward = north = +y in ENU, at human.max_speed_m_s
    assert np.max(acc[1][:, 6]) == pytest.approx(sc.human.max_speed_m_s)
    assert fol[0]["human"]["accepted"] == 0 and fol[0]["human"]["rejected_target"] > 20
    assert stra[0]["human"]["accepted"] == 0 and stra[0]["human"]["rejected_sender"] > 20
    for rejected in (fol, stra):
        assert np.all(rejected[1][:, 5:8] == 0.0) and rejected[0]["human_input_s"] == 0.0
    # every sender hears the mission clock once the formation is engaged (formation joystick --clock gcs)
    t = [v for n, v in replies["accepted"] if n == "mission_t"]
    # (the sender pushes for 0.8 s wall at 25 Hz after the first reply: about 20, fewer on a loaded machine)
    assert len(t) >= 10 and t == sorted(t) and t[0] >= -0.1
    # stale input stops mattering: zero within human.timeout_s (wall; x5 in mission time here) of the last packet
    cmds = acc[1]
    t_last = t[-1]
    after = cmds[cmds[:, 0] > t_last + sc.human.timeout_s * 5.0 + 0.5]
    assert len(after) > 10 and np.all(after[:, 5:8] == 0.0)
    assert np.any(cmds[cmds[:, 0] <= t_last][:, 6] > 0)
    # the route: pushed north, the leader goes further north than without the push
    assert np.max(acc[2][:, 3]) > max(np.max(fol[2][:, 3]), np.max(stra[2][:, 3])) + 1.0


# -- the missions, side by side ------------------------------------------------------------------
# Each mission is bound by the wall clock (fake vehicles at speed-up 5-10; ~0.2 of a core each), but
# the ground station and the fakes compute in the interpreter that flies them: in threads, missions
# would share one GIL and bend the wall-clock figures (side by side in threads, the joystick test's
# count of mission_t replies within 0.8 s fell from 21 to 17 of the > 20 it needs). So each mission
# runs in a worker process of its own, WORKERS at a time, on its own ports, and returns what its test
# reads (the fakes' state, the exit code, its directories).
WORKERS = 4


def _missions_of(item: pytest.Item) -> list[str]:
    callspec = getattr(item, "callspec", None)
    if callspec is not None and "autopilot" in callspec.params:
        return [f"short-{callspec.params['autopilot']}"]
    return {"test_vehicle_that_goes_silent_makes_all_hold_and_land": ["silent"],
            "test_vehicle_switched_out_of_guided_makes_all_land": ["out-of-guided"],
            "test_refused_arm_lands_the_others_and_names_the_vehicle": ["refused-arm"],
            "test_missing_vehicle_is_a_startup_error_naming_it": ["missing-vehicle"],
            "test_same_sysid_on_two_links_is_a_startup_error_naming_both": ["same-sysid"],
            "test_manual_control_changes_route_only_from_allowed_sender_to_leader":
                [f"joystick-{name}" for name, _, _, _ in JOYSTICK]}.get(item.originalname, [])


@pytest.fixture(scope="module")
def missions(request, tmp_path_factory):
    names = wanted(request, __file__, _missions_of)
    # longest first (wall s: ~7.5 each joystick mission, 7 silent, 4.6 short, 4, 3, 2, 1.5)
    plan = {**{f"joystick-{name}": functools.partial(fly_with_joystick, port=port, sender=sender, target=target)
               for name, port, sender, target in JOYSTICK},
            "silent": fly_silent,
            **{f"short-{a}": functools.partial(fly_short, autopilot=a, port=p) for a, p in SHORT},
            "out-of-guided": fly_out_of_guided, "same-sysid": fly_same_sysid, "refused-arm": fly_refused_arm,
            "missing-vehicle": fly_missing_vehicle}
    jobs = {name: functools.partial(fn, tmp_path_factory.mktemp(name)) for name, fn in plan.items() if name in names}
    with Runs(jobs, WORKERS, processes=True) as runs:
        yield runs
