"""Scripted faults (silent, motor, mode, gust) applied by the simulator at their simulated time.

In-process (no sockets): a ground station from :mod:`support.fuzz_sim` (tests/support) drives an offline server.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m2
from support.fuzz_sim import OfflineGCS, take_off_for_fuzz

from scenario.adapt import world_from_scenario
from scenario.model import Fault
from scenario.world import default_world
from sim.server import SimError, SimServer


def _server(faults, count: int = 1, autopilot: str = "ardupilot") -> tuple[SimServer, OfflineGCS]:
    srv = SimServer(default_world(count), autopilot=autopilot, quiet=True, ready_delay_s=0.5, faults=faults)
    srv.step_offline(1)
    return srv, OfflineGCS(srv, 0)


def _faults(srv: SimServer, phase: str = "start") -> list[dict]:
    return [e for e in srv.events if e["kind"] == "fault" and e["detail"]["phase"] == phase]


def _velocity(gcs: OfflineGCS, vn: float) -> None:
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, m2.MAV_FRAME_LOCAL_NED, 1479, 0, 0, 0, vn, 0,
                                                          0, 0, 0, 0, 0, 0))


def test_world_from_scenario_carries_faults(scenario1):
    faults = (Fault(3.0, "silent", 1, 2.0), Fault(1.0, "gust", None, 1.0, velocity_m_s=(1.0, 0.0, 0.0)))
    w = world_from_scenario(dataclasses.replace(scenario1, faults=faults))
    assert w.faults == faults
    srv = SimServer(w, quiet=True)
    assert [f.kind for f in srv.faults.pending] == ["gust", "silent"]  # sorted by time
    assert world_from_scenario(scenario1).faults == ()


def test_unknown_mode_or_vehicle_refused_at_start():
    with pytest.raises(SimError, match="not a mode of the ardupilot"):
        SimServer(default_world(1), quiet=True, faults=[Fault(1.0, "mode", 0, mode="OFFBOARD")])
    with pytest.raises(SimError, match="vehicle must be an index"):
        SimServer(default_world(1), quiet=True, faults=[Fault(1.0, "silent", 3)])


def test_silent_vehicle_flies_on_its_own_timeout_then_talks_again():
    srv, gcs = _server([Fault(8.0, "silent", 0, 5.0)])
    take_off_for_fuzz(gcs, "ardupilot")
    ap = srv.autopilots[0]
    gcs.wait(lambda g: srv.t_s >= 7.0, 5.0)
    gcs.run_for(1.0, 0.1, lambda: _velocity(gcs, 1.0))  # streaming until the radio dies at 8.0 s
    assert srv.t_s == pytest.approx(8.0, abs=0.011)
    last_rx = ap.setpoint.t_rx
    assert last_rx < 8.0
    received, commands = gcs.received, ap.counters["commands"]
    # the ground station keeps sending: the vehicle hears nothing and sends nothing
    gcs.run_for(4.5, 0.1, lambda: _velocity(gcs, 1.0))
    assert gcs.received == received
    assert ap.setpoint is None or ap.setpoint.t_rx == last_rx
    gcs.send(gcs.mav.command_long_encode(1, 1, m2.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0))
    gcs.collect()
    assert ap.counters["commands"] == commands and gcs.acks[-1].command != m2.MAV_CMD_USER_1
    # its own GUID_TIMEOUT (3 s after the last setpoint it heard) stopped it
    timeout = [e for e in srv.events if e["kind"] == "setpoint_timeout"]
    assert len(timeout) == 1 and timeout[0]["t_s"] - last_rx == pytest.approx(3.0, abs=0.011)
    assert np.linalg.norm(srv.fleet.vel_ned[0]) < 0.2 and ap.mode == 4 and ap.in_air
    assert srv.stats["silent_dropped"] > 0
    # the fault ends at 13.0 s: answers again
    gcs.wait(lambda g: srv.t_s >= 13.0, 2.0)
    assert gcs.command(m2.MAV_CMD_USER_1) == m2.MAV_RESULT_UNSUPPORTED
    gcs.run_for(1.1)
    assert gcs.received > received
    start, end = _faults(srv), _faults(srv, "end")
    assert start[0]["t_s"] == pytest.approx(8.0, abs=0.011) and start[0]["detail"]["fault"] == "silent"
    assert end[0]["t_s"] == pytest.approx(13.0, abs=0.011)


def test_silent_for_good():
    srv, gcs = _server([Fault(1.0, "silent", 0)])
    gcs.run_for(1.0)
    n = gcs.received
    gcs.run_for(5.0)
    assert gcs.received == n
    assert _faults(srv, "end") == []
    assert srv.faults.silent(0)


def test_deferred_faults_count_from_arming():
    """--faults-on-sigusr1: nothing fires before arm_faults(); then t_s counts from the arming time."""
    srv = SimServer(default_world(1), quiet=True, ready_delay_s=0.5, faults=[Fault(1.0, "silent", 0, duration_s=1.0)],
                    faults_on_signal=True)
    srv.step_offline(1)
    gcs = OfflineGCS(srv, 0)
    gcs.run_for(3.0)  # well past t_s = 1 s: still talking, nothing started
    assert _faults(srv) == [] and not srv.faults.silent(0) and srv.faults.t_ref_s is None
    srv.arm_faults()
    gcs.run_for(0.5)
    armed = [e for e in srv.events if e["kind"] == "faults_armed"]
    assert len(armed) == 1 and armed[0]["detail"]["faults"] == 1
    t_ref = armed[0]["detail"]["t_ref_s"]
    assert 3.0 <= t_ref <= 3.1  # the first physics chunk after the call
    gcs.run_for(2.5)
    start, end = _faults(srv)[0], _faults(srv, "end")[0]
    assert start["t_s"] == pytest.approx(t_ref + 1.0, abs=0.011) and end["t_s"] == pytest.approx(t_ref + 2.0, abs=0.011)
    srv.arm_faults()  # arming twice changes nothing
    gcs.run_for(0.1)
    assert len([e for e in srv.events if e["kind"] == "faults_armed"]) == 1


def test_motor_fault_drops_thrust_and_recovers():
    srv, gcs = _server([Fault(6.0, "motor", 0, 1.0, motor=2, thrust_factor=0.5)])
    take_off_for_fuzz(gcs, "ardupilot")
    gcs.wait(lambda g: srv.t_s >= 5.9, 3.0)
    z0 = srv.fleet.pos_ned[0, 2]
    gcs.run_for(0.11)
    np.testing.assert_allclose(srv.fleet.motor_health[0], [1.0, 1.0, 0.5, 1.0])
    ev = _faults(srv)
    assert ev[0]["detail"] == {"fault": "motor", "t_s": 6.0, "duration_s": 1.0, "motor": 2, "thrust_factor": 0.5,
                               "phase": "start"}
    gcs.run_for(0.3)
    assert srv.fleet.pos_ned[0, 2] - z0 > 0.02  # it sags (NED z grows) while the controller catches up
    gcs.wait(lambda g: srv.t_s >= 7.0, 1.0)
    gcs.run_for(0.02)
    np.testing.assert_allclose(srv.fleet.motor_health[0], [1.0, 1.0, 1.0, 1.0])
    assert len(_faults(srv, "end")) == 1


@pytest.mark.parametrize("autopilot, mode, custom", [("ardupilot", "LOITER", 5), ("px4", "POSCTL", 3 << 16)])
def test_mode_fault_pilot_takes_over(autopilot, mode, custom):
    srv, gcs = _server([Fault(9.0, "mode", 0, mode=mode)], autopilot=autopilot)
    take_off_for_fuzz(gcs, autopilot)
    gcs.wait(lambda g: srv.t_s >= 9.0, 6.0)
    gcs.run_for(0.02)
    ap = srv.autopilots[0]
    assert ap.mode == custom
    assert gcs.last["HEARTBEAT"].custom_mode == custom  # the heartbeat shows it at once
    ev = _faults(srv)[0]
    assert ev["detail"]["result"] == "applied" and ev["detail"]["mode"] == mode
    # sticks centred, throttle mid: it holds its height
    z = srv.fleet.pos_ned[0, 2]
    gcs.run_for(3.0)
    assert abs(srv.fleet.pos_ned[0, 2] - z) < 0.3 and ap.in_air
    assert any(e["kind"] == "mode" and e["detail"]["to"] == ap.mode_name(custom) for e in srv.events)


def test_mode_fault_refused_is_logged():
    srv, gcs = _server([Fault(0.1, "mode", 0, mode="LOITER")])  # before the position estimate (0.5 s)
    gcs.run_for(0.2)
    ev = _faults(srv)[0]
    assert ev["detail"]["result"].startswith("refused: Flight mode change failed")
    assert srv.autopilots[0].mode == 0


def test_gust_on_one_vehicle_then_all():
    faults = [Fault(2.0, "gust", 1, 1.0, velocity_m_s=(5.0, 0.0, 1.0)),
              Fault(2.5, "gust", None, 1.0, velocity_m_s=(0.0, 2.0, 0.0))]
    srv, gcs = _server(faults, count=2)
    gcs.wait(lambda g: srv.t_s >= 2.2, 3.0)
    w = srv.fleet.wind_ned
    np.testing.assert_allclose(w[0], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(w[1], [0.0, 5.0, -1.0])  # ENU (5, 0, 1) is NED (0, 5, -1)
    gcs.wait(lambda g: srv.t_s >= 2.7, 1.0)
    w = srv.fleet.wind_ned
    np.testing.assert_allclose(w[0], [2.0, 0.0, 0.0])
    np.testing.assert_allclose(w[1], [2.0, 5.0, -1.0])  # overlapping gusts add up
    gcs.wait(lambda g: srv.t_s >= 3.6, 1.0)
    np.testing.assert_allclose(srv.fleet.wind_ned, 0.0, atol=1e-12)
    assert [e["id"] for e in _faults(srv)] == [1, None]
    assert len(_faults(srv, "end")) == 2


def test_gust_pushes_a_hovering_vehicle():
    srv, gcs = _server([Fault(7.0, "gust", 0, 2.0, velocity_m_s=(8.0, 0.0, 0.0))])
    take_off_for_fuzz(gcs, "ardupilot")
    gcs.wait(lambda g: srv.t_s >= 6.9, 3.0)
    e0 = srv.fleet.pos_ned[0, 1]
    gcs.run_for(1.0)
    pushed = srv.fleet.pos_ned[0, 1] - e0
    assert pushed > 0.05  # pushed east before the position loop fights back
    assert math.isfinite(pushed)
