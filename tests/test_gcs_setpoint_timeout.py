"""The ground station sets each vehicle's setpoint timeout (GUID_TIMEOUT / COM_OF_LOSS_T) to
``safety.setpoint_timeout_s`` before arming, confirms it, refuses to fly when it cannot, and restores the
vehicle's own value after landing (gcs.setpoint_timeout). UDP ports 36400-36449 on 127.0.0.1.

Against ``formation sim`` (a subprocess, stopped by PID) for both autopilots, and against the fake
vehicles of test_gcs_fakevehicle for the refusals, packet loss, --keep-setpoint-timeout and re-attach."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_gcs_fakevehicle import FakeFleet, fleet_for

from gcs.cli import fly
from gcs.mission import ExitCode
from scenario import parse_scenario

FORMATION = str(Path(sys.executable).with_name("formation"))


def short_scenario(tmp_path: Path, setpoint_timeout_s: float | None = None,
                   waypoint: tuple[float, float, float] = (6.0, 3.0, 7.0)) -> object:
    """Scenario 1 with one nearby waypoint and a short hold (about 40 s of vehicle time)."""
    raw = yaml.safe_load(Path("configs/scenario1.yaml").read_text())
    raw["navigation"]["waypoints_m"] = [list(waypoint)]
    raw["navigation"]["hold_after_last_s"] = 2.0
    raw["simulation"]["max_duration_s"] = 60.0
    raw.setdefault("gcs", {})["ready_timeout_s"] = 20.0
    # these tests pin the hold-and-land reaction to a lost vehicle (tests/test_gcs_fly_on_e2e.py: continue)
    raw.setdefault("safety", {})["on_vehicle_loss"] = "land_all"
    if setpoint_timeout_s is not None:
        raw["safety"]["setpoint_timeout_s"] = setpoint_timeout_s
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(raw))
    return parse_scenario(raw, str(path))


def urls(port: int, n: int = 5) -> list[str]:
    return [f"udpout:127.0.0.1:{port + k}" for k in range(n)]


def events_of(out: Path) -> str:
    return (out / "events.log").read_text()


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


# -- against formation sim --------------------------------------------------------------------------


def start_sim(tmp_path: Path, world: str, port: int, autopilot: str, speedup: float) -> subprocess.Popen:
    return subprocess.Popen([FORMATION, "sim", world, "--count", "5", "--speedup", str(speedup),
                             "--ports", "base", "--base-port", str(port), "--autopilot", autopilot,
                             "--run-dir", str(tmp_path / "T")],
                            stdout=open(tmp_path / "sim.out", "w"), stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def fly_against_sim(tmp_path: Path, sc, port: int, autopilot: str, speedup: float = 4.0) -> tuple[int, list[dict]]:
    sim = start_sim(tmp_path, sc.path, port, autopilot, speedup)
    try:
        code = asyncio.run(asyncio.wait_for(fly(sc, urls(port), "auto", None, [], str(tmp_path / "G"),
                                                discover_timeout_s=15.0, status=False), 150))
    finally:
        stop(sim)
    events = [json.loads(line) for line in (tmp_path / "T" / "events.jsonl").read_text().splitlines() if line]
    return code, events


@pytest.mark.parametrize("autopilot,param,default,value,port", [
    ("ardupilot", "GUID_TIMEOUT", 3.0, 1.0, 36400),
    ("px4", "COM_OF_LOSS_T", 1.0, 1.5, 36405),
])
def test_sim_flies_with_the_scenario_timeout_and_gets_its_own_back(tmp_path, autopilot, param, default, value, port):
    sc = short_scenario(tmp_path, value, waypoint=(1.5, 0.0, 6.0))  # 1.5 m from the start: a short flight
    code, events = fly_against_sim(tmp_path, sc, port, autopilot)
    log = events_of(tmp_path / "G")
    # landed and disarmed, whether the mission completed or aborted (the restore follows either)
    assert code in (ExitCode.OK, ExitCode.ABORTED), log[-3000:]
    assert "all vehicles landed and disarmed" in log, log[-3000:]
    for i in range(5):
        mine = [e for e in events if e["id"] == i and (e["kind"] in ("armed", "disarmed") or
                                                       (e["kind"] == "param_set" and e["detail"]["name"] == param))]
        kinds = [(e["kind"], e["detail"]["value"] if e["kind"] == "param_set" else None) for e in mine]
        # set before arming, untouched while armed (the sim's param is the scenario's value all flight), restored
        assert kinds == [("param_set", pytest.approx(value)), ("armed", None), ("disarmed", None),
                         ("param_set", pytest.approx(default))], kinds
        assert f"vehicle {i + 1}: {param} {default:g} -> {value:g} s (confirmed)" in log
        assert f"vehicle {i + 1}: {param} {value:g} -> {default:g} s (restored, confirmed)" in log
    st = summary_of(tmp_path / "G")["setpoint_timeout"]
    assert st["param"] == param and st["set"] == value and st["kept"] is False
    assert st["previous"] == {str(k): pytest.approx(default) for k in range(1, 6)}
    assert st["confirmed"] == st["restored"] == [1, 2, 3, 4, 5] and st["refused"] is None
    if autopilot == "px4":  # the offboard-loss action: Hold while armed, PX4's own default (0, Return) after
        for i in range(5):
            acts = [(e["kind"], e["detail"]["value"] if e["kind"] == "param_set" else None) for e in events
                    if e["id"] == i and (e["kind"] in ("armed", "disarmed") or
                                         (e["kind"] == "param_set" and e["detail"]["name"] == "COM_OBL_RC_ACT"))]
            assert acts == [("param_set", 5), ("armed", None), ("disarmed", None), ("param_set", 0)], acts
            assert f"vehicle {i + 1}: COM_OBL_RC_ACT 0 -> 5 (Hold, confirmed)" in log
            assert f"vehicle {i + 1}: COM_OBL_RC_ACT 5 -> 0 (restored, confirmed)" in log
        assert st["loss_action"] == {"param": ["COM_OBL_RC_ACT"], "set": [5],
                                     "previous": {str(k): 0 for k in range(1, 6)},
                                     "touched": [1, 2, 3, 4, 5], "restored": [1, 2, 3, 4, 5]}
    else:
        assert "loss_action" not in st  # ArduCopter's GUIDED always stops and holds
    # the order in the ground station's log: confirmed before the first arming, restored after the last disarm
    assert log.index("(confirmed)") < log.index(": armed")
    assert log.rindex("(restored, confirmed)") > log.index("disarmed:")


def test_sim_refuses_an_out_of_range_value_and_nothing_is_armed(tmp_path):
    sc = short_scenario(tmp_path, 100.0)  # GUID_TIMEOUT range 0.1..60 in the simulator
    code, events = fly_against_sim(tmp_path, sc, 36415, "ardupilot")
    log = events_of(tmp_path / "G")
    assert code == ExitCode.STARTUP, log[-3000:]
    assert not [e for e in events if e["kind"] == "armed"]
    assert not [e for e in events if e["kind"] == "param_set"]  # nothing changed on any vehicle
    assert ("refusing to fly, nothing armed: vehicle 1: GUID_TIMEOUT: PARAM_SET 100 refused: the vehicle "
            "answered 3") in log
    assert "STATUSTEXT 'Param set refused: GUID_TIMEOUT: 100 outside range" in log  # (50 characters)
    st = summary_of(tmp_path / "G")["setpoint_timeout"]
    assert st["confirmed"] == [] and "GUID_TIMEOUT" in st["refused"]


# -- against fake vehicles --------------------------------------------------------------------------


def fly_fakes(sc, port: int, out: Path, autopilot: str = "ardupilot", setup=None, keep: bool = False,
              speedup: float = 10.0, during=None):
    fakes = fleet_for(sc, port, autopilot)
    if setup:
        setup(fakes)

    async def main():
        async with FakeFleet(fakes, speedup=speedup):
            task = asyncio.create_task(fly(sc, urls(port), "auto", None, [], str(out), discover_timeout_s=10.0,
                                           status=False, keep_setpoint_timeout=keep))
            if during is not None:
                await during(fakes)
            return await asyncio.wait_for(task, 90)

    return asyncio.run(main()), fakes


def test_refusals_name_vehicle_parameter_and_what_happened_and_nothing_is_armed(tmp_path):
    sc = short_scenario(tmp_path)

    def setup(fakes):
        fakes[1].param_fault = "silent"  # never answers PARAM_SET
        fakes[2].param_fault = "refuse"  # answers with its unchanged value
        fakes[3].param_fault = "lie"  # echoes the new value, reads back the old one
        fakes[4].param_fault = "no-read"  # never answers PARAM_REQUEST_READ

    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36410, out, setup=setup)
    log = events_of(out)
    assert code == ExitCode.STARTUP, log
    assert not any(f.armed for f in fakes)
    assert not [c for f in fakes for c in f.commands if c[1] in (176, 400, 22)]  # no mode change, arm, take-off
    assert "refusing to fly, nothing armed" in log
    assert "vehicle 2: GUID_TIMEOUT: no answer to PARAM_SET 1.1 (10 attempts" in log
    assert "vehicle 3: GUID_TIMEOUT: PARAM_SET 1.1 refused: the vehicle answered 3 (10 of 10 attempts" in log
    assert "vehicle 4: GUID_TIMEOUT: PARAM_SET 1.1 echoed, but it reads back 3" in log
    assert "vehicle 5: GUID_TIMEOUT: no answer to PARAM_REQUEST_READ (10 attempts" in log
    assert "vehicle 1: GUID_TIMEOUT 3 -> 1.1 s (confirmed)" in log
    # what was touched is restored (vehicle 5 was never set), failures only logged
    assert "vehicle 1: GUID_TIMEOUT 1.1 -> 3 s (restored, confirmed)" in log
    assert "warning: vehicle 2: GUID_TIMEOUT not restored to 3 s: vehicle 2: GUID_TIMEOUT: no answer" in log
    assert all(f.params["GUID_TIMEOUT"] == 3.0 for f in fakes)
    assert not fakes[4].param_sets
    st = summary_of(out)["setpoint_timeout"]
    assert st["confirmed"] == [1] and st["restored"] == [1, 3, 4] and list(st["not_restored"]) == ["2"]
    assert st["previous"] == {"1": 3.0, "2": 3.0, "3": 3.0, "4": 3.0}
    assert summary_of(out)["exit_reason"].startswith("refusing to fly, nothing armed: vehicle 2: GUID_TIMEOUT")


def test_lossy_parameter_link_is_retried_and_an_abort_that_landed_them_restores(tmp_path):
    sc = short_scenario(tmp_path, 2.0)

    def setup(fakes):
        for f in fakes:
            f.drop_param.update({"PARAM_SET": 2, "PARAM_REQUEST_READ": 3})

    async def during(fakes):  # once it flies, a pilot takes vehicle 3 over in LOITER: all land
        while not (fakes[2].armed and fakes[2].pos[2] > fakes[2].ground_z + 1.0):
            await asyncio.sleep(0.01)
        fakes[2].switch_mode_at_s = (fakes[2].t + 1.0, 5)

    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36420, out, setup=setup, during=during)
    log = events_of(out)
    assert code == ExitCode.ABORTED, log
    assert "all vehicles landed and disarmed" in log
    for k, f in enumerate(fakes):
        assert not f.armed and f.on_ground()
        armed_t = next(t for t, e in f.events if e == "armed")
        down_t = next(t for t, e in f.events if e in ("landed+disarmed", "disarmed"))
        sets = [(t, v) for t, n, v, _ in f.param_sets if n == "GUID_TIMEOUT"]
        # three reads and two PARAM_SETs were lost (retried), the third set 2 s; after landing 3 s again
        assert f.drop_param == {"PARAM_SET": 0, "PARAM_REQUEST_READ": 0}
        assert [v for _, v in sets] == [2.0, 3.0], sets
        assert sets[0][0] < armed_t and sets[1][0] > down_t
        assert f.params["GUID_TIMEOUT"] == 3.0
        assert f"vehicle {k + 1}: GUID_TIMEOUT 3 -> 2 s (confirmed)" in log
        assert f"vehicle {k + 1}: GUID_TIMEOUT 2 -> 3 s (restored, confirmed)" in log
    st = summary_of(out)["setpoint_timeout"]
    assert st["restored"] == [1, 2, 3, 4, 5] and st["set"] == 2.0


def test_keep_refuses_a_vehicle_value_that_fails_the_blind_flight_check(tmp_path):
    # the fakes keep ArduPilot's default GUID_TIMEOUT = 3 s; with scenario 1's v_rel and braking the vehicles
    # could drift into contact before they stop when the ground station is lost
    sc = short_scenario(tmp_path)
    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36425, out, keep=True)
    log = events_of(out)
    assert code == ExitCode.STARTUP, log
    assert not any(f.armed for f in fakes)
    assert not [s for f in fakes for s in f.param_sets]  # --keep-setpoint-timeout sets nothing
    assert not [c for f in fakes for c in f.commands if c[1] in (176, 400)]
    for k in range(5):
        assert (f"vehicle {k + 1}: its own GUID_TIMEOUT = 3 s (--keep-setpoint-timeout) fails "
                "check blind_flight_gcs_lost: ") in log
    st = summary_of(out)["setpoint_timeout"]
    assert st["kept"] is True and st["set"] is None and st["restored"] == []
    assert st["failed_checks"]["1"][0]["name"] == "blind_flight_gcs_lost"


def test_keep_takes_a_value_that_passes_and_sets_nothing(tmp_path, monkeypatch):
    import control.checks

    seen = []

    class F:
        def __init__(self, ok):
            self.ok, self.name, self.detail = ok, "stub", "stub check"

    def stub(scenario, setpoint_timeout_s=None):
        seen.append(setpoint_timeout_s)
        return [F(True), F(setpoint_timeout_s <= 2.0)]

    monkeypatch.setattr(control.checks, "physical_findings", stub)
    sc = short_scenario(tmp_path)

    def setup(fakes):
        for f in fakes:
            f.params["GUID_TIMEOUT"] = 1.5
        fakes[4].refuse[176] = 4  # then GUIDED is refused: the mission stops before arming

    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36435, out, setup=setup, keep=True)
    log = events_of(out)
    assert code == ExitCode.STARTUP, log
    assert seen == [1.5]  # judged once per value
    assert "vehicle 3: GUID_TIMEOUT = 1.5 s kept (--keep-setpoint-timeout; checks pass)" in log
    assert "MAV_CMD_DO_SET_MODE (176) failed" in log
    assert not [s for f in fakes for s in f.param_sets]
    assert all(f.params["GUID_TIMEOUT"] == 1.5 for f in fakes)
    st = summary_of(out)["setpoint_timeout"]
    assert st["kept"] is True and st["previous"] == {str(k): 1.5 for k in range(1, 6)} and st["restored"] == []


def test_keep_refuses_a_px4_whose_offboard_loss_would_fly_home(tmp_path):
    """COM_OF_LOSS_T passes the checks, but COM_OBL_RC_ACT is PX4's default 0 (Position, which without RC is
    NAV_RCL_ACT = Return): kept, a lost setpoint stream would fly it home instead of holding: refused."""
    sc = short_scenario(tmp_path)

    def setup(fakes):
        for f in fakes:
            f.params["COM_OF_LOSS_T"] = sc.safety.setpoint_timeout_s  # the scenario's own: the checks pass
        fakes[2].params["COM_OBL_RC_ACT"] = float(np.frombuffer(np.int32(5).tobytes(), np.float32)[0])  # Hold

    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36445, out, autopilot="px4", setup=setup, keep=True)
    log = events_of(out)
    assert code == ExitCode.STARTUP, log
    assert ("vehicle 1: its own COM_OBL_RC_ACT = 0 (--keep-setpoint-timeout): a lost setpoint stream would not "
            "make it stop and hold; set COM_OBL_RC_ACT = 5 (Hold)") in log
    assert "vehicle 3: COM_OBL_RC_ACT = 5 (Hold) already" in log
    assert not [s for f in fakes for s in f.param_sets]  # --keep-setpoint-timeout sets nothing
    assert not any(f.armed for f in fakes)
    st = summary_of(out)["setpoint_timeout"]
    assert st["loss_action"]["previous"] == {"1": 0, "2": 0, "3": 5, "4": 0, "5": 0}
    assert st["loss_action"]["touched"] == []


def test_px4_int32_parameters_go_bytewise_and_arducopter_ones_as_numbers():
    """PX4 carries INT32 parameter values bytewise in PARAM_VALUE's float (the sim and its PARAM_VALUE too);
    ArduPilot as the number (a C cast)."""
    from gcs.adapters import PX4, ArduPilot

    px4, apm = PX4(None), ArduPilot(None)  # type: ignore[arg-type]  # no commands sent here
    wire = px4.int_param_value(5)
    assert np.float32(wire).tobytes() == np.int32(5).tobytes() and px4.int_from_param(wire) == 5
    assert px4.int_from_param(px4.int_param_value(-3)) == -3 and px4.int_param_value(0) == 0.0
    assert apm.int_param_value(5) == 5.0 and apm.int_from_param(5.0) == 5


def test_reattach_sets_the_timeout_while_landing_them_and_restores_it_after(tmp_path):
    sc = short_scenario(tmp_path)

    def setup(fakes):
        for f in fakes:  # a previous ground station died with them in the air, in GUIDED
            f.armed, f.custom_mode = True, 4
            f.pos[2] += 3.0

    out = tmp_path / "run"
    code, fakes = fly_fakes(sc, 36440, out, setup=setup)
    log = events_of(out)
    assert code == ExitCode.ABORTED, log
    assert "re-attach: vehicle(s) [1, 2, 3, 4, 5] already armed" in log
    for k, f in enumerate(fakes):
        assert not f.armed and f.on_ground()
        sets = [(v, armed) for _, n, v, armed in f.param_sets if n == "GUID_TIMEOUT"]
        assert sets == [(pytest.approx(1.1), True), (3.0, False)]  # the scenario's value while flying, its own after
        assert f"vehicle {k + 1}: GUID_TIMEOUT 3 -> 1.1 s (confirmed)" in log
        assert f"vehicle {k + 1}: GUID_TIMEOUT 1.1 -> 3 s (restored, confirmed)" in log
    st = summary_of(out)["setpoint_timeout"]
    assert summary_of(out)["reattached"] is True and st["restored"] == [1, 2, 3, 4, 5]
