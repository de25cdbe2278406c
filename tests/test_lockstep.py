"""Lockstep between `formation sim --lockstep` and `formation gcs --lockstep`, the ground station's
timing watchdog, and the escort of a lost vehicle: unit level (in-process simulator on ports
36650-36699, fake clocks), numbers asserted."""

from __future__ import annotations

import asyncio
import socket
import time
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2

from gcs.loop import Pacer
from gcs.mission import Escort, Mission
from gcs.telemetry import FleetTable
from gcs.vehicle import VehicleClock
from scenario.world import default_world
from sim.server import SimServer

PORT = 36650


def _send(sock: socket.socket, port: int, msg) -> None:
    sock.sendto(msg.pack(m2.MAVLink(None, srcSystem=255, srcComponent=190)), ("127.0.0.1", port))


def _setpoint(stamp_s: float):
    return m2.MAVLink_set_position_target_local_ned_message(round(stamp_s * 1000), 1, 1, 8, 1479, 0, 0, 0,
                                                            0, 0, 0, 0, 0, 0, 0, 0)


def _wait_sim(srv: SimServer, cond, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return False


def test_simulator_waits_for_the_ground_station_then_runs_free_when_it_is_gone():
    srv = SimServer(default_world(2), base_port=PORT, speedup=20.0, quiet=True, lockstep=True,
                    lockstep_lead_s=0.1, lockstep_wait_s=2.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        srv.start()
        time.sleep(0.3)
        assert srv.t_s == 0.0  # no ground station yet: time has not started
        _send(sock, PORT, m2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        assert _wait_sim(srv, lambda: srv.t_s > 2.0)  # free at 20x while nobody stamps
        t0 = srv.t_s
        _send(sock, PORT + 1, _setpoint(round(t0, 3)))  # a stamp on any vehicle's socket gates every vehicle
        time.sleep(0.3)  # 6 s of vehicle time at 20x if it ran free
        held = srv.t_s
        assert t0 <= held <= t0 + 0.1 + srv.chunk_s + 1e-9
        for k in range(1, 6):  # the ground station answers: time moves exactly as far as it allows
            stamp_ms = round((t0 + 0.05 * k) * 1000)
            _send(sock, PORT, m2.MAVLink_system_time_message(0, stamp_ms))
            assert _wait_sim(srv, lambda s=stamp_ms: srv.t_s >= s / 1000 + 0.1 - srv.chunk_s - 1e-9)
            time.sleep(0.05)
            assert srv.t_s <= stamp_ms / 1000 + 0.1 + 1e-9
        before = srv.stats["lockstep_releases"]
        assert _wait_sim(srv, lambda: srv.t_s > t0 + 2.0, 8.0)  # silent for 2 s wall: runs free again
        assert srv.stats["lockstep_releases"] == before + 1
        assert srv.stats["lockstep_waits"] > 0
        released = [e for e in srv.events if e["kind"] == "lockstep_released"]
        assert released and released[-1]["detail"]["last_setpoint_s"] == pytest.approx(t0 + 0.25, abs=2e-3)
        # a stamp from the future (a forged or confused sender) does not open the gate
        now = srv.t_s
        _send(sock, PORT, _setpoint(now + 100.0))
        time.sleep(0.05)
        assert srv._gate_s < now + 100.0
    finally:
        sock.close()
        srv.stop()
        srv.close()


def test_lockstep_clock_reads_the_newest_reported_time_of_any_vehicle():
    table = FleetTable(4)
    clocks = [VehicleClock(table=table, row=table.allocate()) for _ in range(3)]
    wall = time.monotonic()
    for k in range(20):  # vehicle 0 and 1 report at 10x; vehicle 2 stopped at 1.0 s
        for j, c in enumerate(clocks):
            t = 1.0 if j == 2 and k > 10 else 0.1 * k
            c.add(int(t * 1000), wall - 0.2 + 0.01 * k)
    free = clocks[0].now_s()
    assert free > 1.9  # extrapolated with the wall clock
    table.lockstep = True
    assert clocks[0].now_s() == pytest.approx(1.9) and clocks[2].now_s() == pytest.approx(1.9)
    assert table.clock_now(np.arange(3), wall + 100.0) == pytest.approx([1.9] * 3)  # wall time plays no part


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0
        self.rate = 1.0
        self.valid = True

    def now_s(self) -> float:
        return self.t


def test_pacer_reports_lateness_and_runs_of_skipped_ticks():
    asyncio.run(_pacer_lateness())


async def _pacer_lateness() -> None:
    clock = _Clock()
    pacer = Pacer(clock, 20.0)
    clock.t = 1.0
    t, _ = await pacer.next_tick()
    assert t == pytest.approx(1.0) and pacer.late_s == pytest.approx(0.0) and pacer.late_run == 0
    clock.t = 1.23  # planned 1.05: 0.18 s late, three ticks skipped
    t, dt = await pacer.next_tick()
    assert pacer.late_s == pytest.approx(0.18) and pacer.skipped == 3 and pacer.late_run == 1
    assert t == pytest.approx(1.20) and dt == pytest.approx(0.20)
    tolerant = Pacer(clock, 20.0, late_tolerance_s=0.15)  # lockstep: quantization is flown, not skipped
    clock.t = 2.0
    await tolerant.next_tick()
    clock.t = 2.14
    t, dt = await tolerant.next_tick()
    assert t == pytest.approx(2.05) and tolerant.skipped == 0 and tolerant.late_s == pytest.approx(0.09)


def _watch(late_s: float, late_run: int, streaming: bool = True) -> list:
    flagged: list = []
    m = SimpleNamespace(pacer=SimpleNamespace(late_s=late_s, late_run=late_run, skipped=late_run),
                        supervise=True, abort=None, stream_mode="formation", _streamed_last_tick=streaming,
                        scenario=SimpleNamespace(safety=SimpleNamespace(max_tick_late_s=0.25, max_late_ticks=3)),
                        opt=SimpleNamespace(lockstep=False),
                        flag_abort=lambda level, why: flagged.append((level, why)),
                        positions=lambda: np.zeros((2, 3)), hold_positions=None)
    Mission._watch_timing(m)
    if flagged:  # the late tick itself already holds
        assert m.stream_mode == "hold" and m.hold_positions is not None
    return flagged


def test_watchdog_holds_on_a_late_tick_or_a_run_of_skipped_ticks_only_while_streaming():
    assert _watch(0.2, 2) == []
    (level, why), = _watch(0.30, 0)
    assert level.name == "HOLD" and "0.300 s late" in why and "max_tick_late_s = 0.25" in why
    (level, why), = _watch(0.1, 3)
    assert "3 control ticks in a row came late" in why
    assert _watch(5.0, 10, streaming=False) == []  # the first tick of a stream after a pause


def test_escort_flies_the_lost_vehicles_last_setpoint_until_its_timeout_then_zero():
    n = 3
    vel = np.array([1.5, 0.0, 0.0])
    start = np.array([[0.0, 0.0, 5.0], [2.0, 0.0, 5.0], [0.0, 2.0, 5.0]])
    vehicles = [SimpleNamespace(sysid=k + 1, velocity_enu=vel.copy()) for k in range(n)]
    events: list[str] = []
    m = SimpleNamespace(_escort=Escort(1, vel, 10.0, 10.8, start, [1]), vehicles=vehicles,
                        opt=SimpleNamespace(hover_gain_per_s=0.8, hover_speed_m_s=1.0), event=events.append,
                        faulty=set(), hold_positions=None, commanded=set(range(n)))
    m._clear_of_faulty = lambda targets, p: targets
    # on its predicted path: everyone gets its velocity (the lost one too, in case it still hears us)
    p = start + vel * 0.5
    v = Mission._escort_velocity(m, 10.5, p)
    assert v == pytest.approx(np.tile(vel, (n, 1)))
    # an escort 0.2 m behind its moving target is pulled along, the lost one is not corrected
    p2 = p.copy()
    p2[0, 0] -= 0.2
    v = Mission._escort_velocity(m, 10.5, p2)
    assert v[0, 0] > vel[0] and v[1] == pytest.approx(vel) and v[2] == pytest.approx(vel)
    # after its timeout: a plain 0 for all (their autopilots brake like its own does) until stopped
    assert Mission._escort_velocity(m, 10.9, p) == pytest.approx(np.zeros((n, 3)))
    for veh in vehicles:
        veh.velocity_enu = np.zeros(3)
    Mission._escort_velocity(m, 11.5, p)
    assert m._escort is None and m.hold_positions == pytest.approx(p)  # hold where each stopped
    assert "predicted stop passed" in events[-1]


def test_hold_targets_are_pushed_apart_horizontally_and_the_fixed_one_stays():
    from gcs.loop import separate

    t = np.array([[0.0, 0.0, 5.0], [0.3, 0.0, 5.0], [0.0, 0.2, 5.0], [5.0, 5.0, 5.0]])
    out = separate(t, 1.0, np.array([False, True, True, True]))
    assert out[0] == pytest.approx(t[0]) and out[3] == pytest.approx(t[3])
    assert out[:, 2] == pytest.approx(t[:, 2])  # never pushed up or down
    a, b = np.triu_indices(4, 1)
    assert np.linalg.norm(out[a] - out[b], axis=1).min() >= 1.0 - 1e-6


def _lost_mission(ages, reported_t, now=20.0, sigma_clear=3.0):
    """A Mission stand-in with 3 vehicles in a row 2 m apart along east, all flying 1 m/s north."""
    vel = np.array([0.0, 1.0, 0.0])
    pos = np.array([[0.0, 0.0, 10.0], [2.0, 0.0, 10.0], [4.0, 0.0, 10.0]])
    clock = SimpleNamespace(now_s=lambda: now)
    vehicles = [SimpleNamespace(sysid=k + 1, velocity_enu=vel.copy(), position_enu=pos[k].copy(),
                                position_t_s=reported_t[k], clock=clock) for k in range(3)]
    events: list[str] = []
    sc = SimpleNamespace(vehicles=SimpleNamespace(brake_accel_m_s2=2.5),
                         safety=SimpleNamespace(land_clearance_m=sigma_clear), formation=SimpleNamespace(d_low_m=1.6),
                         workspace=SimpleNamespace(obstacles=()))
    m = SimpleNamespace(vehicles=vehicles, faulty=set(), lost={}, event=events.append, t_engage=0.0, scenario=sc,
                        position_ages=lambda: list(ages), positions=lambda: pos.copy(),
                        setpoint_timeout_s=lambda sysid: 1.1, _cmd_hist=[(reported_t[1], np.tile(vel, (3, 1)))],
                        commanded=set(range(3)), down=set(), recovering=False)
    m._predict_lost = lambda k: Mission._predict_lost(m, k)
    m._avoid_points = lambda p: Mission._avoid_points(m, p)
    m._obstacle_columns = lambda t, movable: Mission._obstacle_columns(m, t, movable)
    return m, pos, events


def test_a_late_position_when_the_hold_begins_is_escorted_and_the_others_land_clear_of_its_stop():
    """A position 0.3 s old (past LATE_POSITION_S, short of the 0.5 s silence): its vehicle may fly its last
    formation setpoint for the setpoint timeout; it is escorted, and the hold targets keep the others
    land_clearance_m (horizontally) from where it is predicted to stop: last report + 1.1 s x 1 m/s + v^2/2a."""
    from gcs.supervisor import LATE_POSITION_S

    assert LATE_POSITION_S < 0.3 < 0.5
    m, pos, events = _lost_mission([0.0, 0.3, 0.0], [20.0, 19.7, 20.0])
    e = Mission._plan_escort(m)
    assert e is not None and e.lost_vehicle == 1 and e.lost == [1]
    assert e.velocity == pytest.approx([0.0, 1.0, 0.0]) and e.t_stop == pytest.approx(19.7 + 1.1)
    stop = m.lost[1].stop_enu
    assert stop == pytest.approx(pos[1] + [0.0, 1.1 + 1.0 / 5.0, 0.0])
    assert "not heard for 0.30 s" in events[-1]
    targets = Mission._clear_of_faulty(m, pos.copy(), pos)
    for k in (0, 2):
        assert float(np.linalg.norm(targets[k, :2] - stop[:2])) >= 3.0 - 1e-9
    assert targets[1] == pytest.approx(stop)  # never driven: it may not hear us
    # heard again (a fresh position): the others keep clear of where it is, not of the prediction
    m.position_ages = lambda: [0.0, 0.05, 0.0]
    assert Mission._avoid_points(m, pos)[1] == pytest.approx(pos[1])


def test_during_a_hold_only_a_vehicle_last_heard_before_it_is_escorted():
    m, _, _ = _lost_mission([0.0, 0.4, 0.0], [20.0, 19.6, 20.0])
    assert Mission._plan_escort(m, reported_before=19.5) is None  # it heard the hold: its setpoint is a hold
    assert m.lost == {}
    e = Mission._plan_escort(m, reported_before=19.65)
    assert e is not None and e.lost_vehicle == 1
    # every vehicle late: no escort (nobody to move with), a plain hold
    m2, _, _ = _lost_mission([0.4, 0.4, 0.4], [19.6, 19.6, 19.6])
    assert Mission._plan_escort(m2) is None
