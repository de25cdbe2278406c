"""Autopilot logic driven in-process on the simulated clock (no wall-clock pacing, no client).

The server's sockets are bound (ports 24000-24999) but nobody talks to them; commands go straight to
the autopilot objects, so every figure here is exact simulated time.
"""

from __future__ import annotations

import math
import os

import pytest

from scenario.world import default_world
from sim.autopilot import ArduCopter, px4
from sim.autopilot import ardupilot as apm
from sim.autopilot.common import Setpoint
from sim.server import SimError, SimServer

_port = [24500 + (os.getpid() % 40) * 10]


@pytest.fixture
def sim():
    made: list[SimServer] = []

    def make(autopilot: str = "ardupilot", count: int = 1) -> SimServer:
        for _ in range(40):
            port = _port[0]
            _port[0] = 24500 + (_port[0] - 24500 + 10) % 490
            srv = SimServer(default_world(count), autopilot=autopilot, base_port=port, ready_delay_s=0.5,
                            quiet=True)
            try:
                srv.open()
            except SimError:
                srv.close()
                continue
            made.append(srv)
            return srv
        raise RuntimeError("no free ports")

    yield make
    for s in made:
        s.close()


def run_s(srv: SimServer, seconds: float) -> None:
    srv.step_chunks(int(round(seconds / srv.chunk_s)))


def hover(srv: SimServer, height: float = 5.0) -> ArduCopter:
    ap = srv.autopilots[0]
    run_s(srv, 0.6)
    if isinstance(ap, ArduCopter):
        assert ap.set_mode(apm.GUIDED) is None
        ap.arm()
        ap.start_takeoff(height, 2.5)
    else:
        ap.arm()
        ap._takeoff_height = height
        ap._enter(px4.TAKEOFF)
        ap._begin_takeoff(height)
    run_s(srv, 6.0)
    assert ap.height_m() == pytest.approx(height, abs=0.1)
    return ap


def test_alt_hold_holds_height_and_flies_attitude(sim):
    srv = sim()
    ap = hover(srv)
    ap.accept_manual(0, 0, 500, 0)
    assert ap.set_mode(apm.ALT_HOLD) is None
    for _ in range(30):
        ap.accept_manual(0, 0, 500, 0)
        run_s(srv, 0.1)
    assert ap.height_m() == pytest.approx(5.0, abs=0.3)
    for _ in range(20):  # roll right half stick: accelerates east (nose north)
        ap.accept_manual(0, 500, 500, 0)
        run_s(srv, 0.1)
    s = ap.state
    assert s.vel[1] > 1.0 and abs(s.vel[0]) < 0.5
    assert s.euler[0] == pytest.approx(0.5 * math.radians(30.0), abs=0.03)  # half of ANGLE_MAX
    assert ap.height_m() == pytest.approx(5.0, abs=0.5)


def test_stabilize_without_pilot_throttle_falls_like_sitl(sim):
    srv = sim()
    ap = hover(srv, 3.0)
    assert ap.set_mode(apm.STABILIZE) is None  # no MANUAL_CONTROL: throttle low, as SITL's RC
    run_s(srv, 1.0)
    assert ap.height_m() < 1.0


def test_mode_refusals_ardupilot(sim):
    srv = sim()
    ap = srv.autopilots[0]
    assert "requires position" in ap.set_mode(apm.GUIDED)  # before the EKF is ready
    run_s(srv, 0.6)
    assert "mission" in ap.set_mode(apm.AUTO)
    assert "unknown mode" in ap.set_mode(1)
    assert ap.set_mode(apm.RTL) is None
    assert ap.arming_refusal() == "Arm: Mode not armable"
    assert ap.set_mode(apm.LOITER) is None and ap.arming_refusal() is None


def test_guided_timeout_follows_param_and_position_targets_never_expire(sim):
    srv = sim()
    ap = hover(srv)
    ap.params.set("GUID_TIMEOUT", 1.0)
    ap.use_setpoint(Setpoint("vel", None, [1.0, 0.0, 0.0], None, None, 0.0, ap.t))
    t0 = ap.t
    run_s(srv, 0.9)
    assert ap.behaviour == "setpoint"
    run_s(srv, 0.2)
    assert ap.behaviour == "hold"
    ev = [e for e in srv.events if e["kind"] == "setpoint_timeout"]
    assert ev and ev[0]["t_s"] - t0 == pytest.approx(1.0, abs=0.011)
    ap.use_setpoint(Setpoint("pos", [0.0, 0.0, -6.0], None, None, None, None, ap.t))
    run_s(srv, 10.0)
    assert ap.behaviour == "setpoint" and ap.height_m() == pytest.approx(6.0, abs=0.05)


def test_course_following_turns_the_nose_at_60_deg_per_s(sim):
    srv = sim()
    ap = hover(srv)
    yaw0 = ap.yaw
    ap.use_setpoint(Setpoint("vel", None, [0.0, 1.0, 0.0], None, None, None, ap.t))  # east, yaw free
    run_s(srv, 0.5)
    assert math.radians(5.0) < ap.yaw - yaw0 <= math.radians(30.0)  # turning, no faster than 60 deg/s
    run_s(srv, 2.0)
    assert ap.yaw == pytest.approx(math.pi / 2, abs=math.radians(3.0))
    ap.params.set("WP_YAW_BEHAVIOR", 0)
    ap.use_setpoint(Setpoint("vel", None, [-1.0, 0.0, 0.0], None, None, None, ap.t))  # south, keep nose
    run_s(srv, 1.5)
    assert ap.yaw == pytest.approx(math.pi / 2, abs=math.radians(3.0))


def test_px4_manual_control_loss_triggers_return(sim):
    srv = sim("px4")
    ap = hover(srv)
    ap.params.set("RTL_RETURN_ALT", 6.0)
    assert "manual control" in ap.set_mode(px4.px4_mode(px4.POSCTL))
    ap.accept_manual(0, 0, 500, 0)
    assert ap.set_mode(px4.px4_mode(px4.POSCTL)) is None
    for _ in range(10):
        ap.accept_manual(0, 0, 500, 0)
        run_s(srv, 0.1)
    assert ap.mode == px4.px4_mode(px4.POSCTL)
    run_s(srv, 0.6)  # COM_RC_LOSS_T = 0.5 s
    assert ap.mode == px4.RTL
    assert any(e["kind"] == "mode" and e["detail"].get("reason") == "manual control lost" for e in srv.events)


def test_px4_takeoff_altitude_is_amsl_with_minimum(sim):
    srv = sim("px4")
    ap = srv.autopilots[0]
    run_s(srv, 0.6)
    ap.arm()
    # an ArduPilot habit (param7 = 5, meant relative) is an AMSL altitude below home: minimum used
    assert ap.cmd_takeoff([0, 0, 0, 0, 0, 0, 5.0], (255, 190), None) == 0
    run_s(srv, 6.0)
    assert ap.height_m() == pytest.approx(2.5, abs=0.1)  # MIS_TAKEOFF_ALT
    assert ap.mode == px4.HOLD


def test_px4_offboard_global_int_setpoints_and_loss_to_hold(sim):
    import numpy as np
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from mavio.geo import enu_to_geodetic

    srv = sim("px4")
    ap = hover(srv)
    ap.params.set("COM_OBL_RC_ACT", 5)  # Hold on offboard loss (PX4's default 0 flies home without RC)
    lat, lon, _ = enu_to_geodetic(np.array([2.0, -3.0, 0.0]), srv.world.origin)
    msg = m2.MAVLink_set_position_target_global_int_message(0, 1, 1, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                            0b1101_1111_1000, int(round(lat * 1e7)),
                                                            int(round(lon * 1e7)), 6.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert "no offboard signal" in ap.set_mode(px4.OFFBOARD)  # armed and flying, no setpoint yet
    ap.on_SET_POSITION_TARGET_GLOBAL_INT(msg, (255, 190))
    assert ap.set_mode(px4.OFFBOARD) is None  # one setpoint is enough (offboardCheck.cpp)
    for _ in range(80):
        ap.on_SET_POSITION_TARGET_GLOBAL_INT(msg, (255, 190))
        run_s(srv, 0.1)
    assert ap.pos == pytest.approx([-3.0, 2.0, -6.0], abs=0.1)  # NED of ENU (2, -3, 6)
    run_s(srv, 1.05)  # COM_OF_LOSS_T
    assert ap.mode == px4.HOLD


def test_guided_yaw_stick_turns_and_x_y_are_ignored(sim):
    srv = sim()
    ap = hover(srv)
    p0, yaw0 = list(ap.pos), ap.yaw
    for _ in range(10):  # full right yaw and full forward pitch for 1 s
        ap.accept_manual(1000, 0, 500, 1000)
        run_s(srv, 0.1)
    turned = ap.yaw - yaw0
    assert math.radians(60.0) < turned <= math.radians(202.5)  # PILOT_Y_RATE 202.5 deg/s, yaw torque limits it
    for _ in range(10):
        ap.accept_manual(0, 0, 500, 0)
        run_s(srv, 0.1)
    assert math.dist(ap.pos, p0) < 0.2  # x/y sticks ignored in GUIDED
    held = ap.yaw
    run_s(srv, 1.0)
    assert ap.yaw == pytest.approx(held, abs=math.radians(2.0))


def test_condition_yaw_and_reposition_ardupilot(sim):
    import numpy as np

    from mavio.geo import enu_to_geodetic

    srv = sim()
    ap = hover(srv)
    src = (255, 190)
    assert ap.cmd_condition_yaw([90.0, 0, 1, 0, 0, 0, 0], src, None) == 0
    run_s(srv, 3.0)
    assert ap.yaw == pytest.approx(math.pi / 2, abs=math.radians(2.0))
    assert ap.cmd_condition_yaw([45.0, 0, -1, 1, 0, 0, 0], src, None) == 0  # 45 deg counter-clockwise
    run_s(srv, 3.0)
    assert ap.yaw == pytest.approx(math.pi / 4, abs=math.radians(2.0))
    lat, lon, _ = enu_to_geodetic(np.array([5.0, 10.0, 0.0]), srv.world.origin)
    assert ap.cmd_reposition([-1, 0, 0, math.nan, lat, lon, 8.0], src, None) == 0  # COMMAND_LONG: relative alt
    run_s(srv, 12.0)
    assert ap.pos == pytest.approx([10.0, 5.0, -8.0], abs=0.1)
    assert ap.cmd_reposition([-1, 0, 0, math.nan, math.inf, lon, 8.0], src, None) == 2  # DENIED


def test_reposition_px4_command_int_amsl(sim):
    import numpy as np

    from mavio.geo import enu_to_geodetic

    srv = sim("px4")
    ap = hover(srv)
    lat, lon, alt = enu_to_geodetic(np.array([-4.0, 3.0, 7.0]), srv.world.origin)
    p = [-1, 0, 0, 180.0, float(round(lat * 1e7)), float(round(lon * 1e7)), alt]
    assert ap.cmd_reposition(p, (255, 190), 5) == 0  # frame 5: GLOBAL_INT, AMSL
    run_s(srv, 10.0)
    assert ap.pos == pytest.approx([3.0, -4.0, -7.0], abs=0.1)
    assert abs(ap.yaw) == pytest.approx(math.pi, abs=math.radians(2.0))
    assert ap.mode == px4.HOLD


def test_px4_offboard_switch_rules_follow_px4s_code(sim):
    """UserModeIntention::change (any mode while disarmed), offboardCheck.cpp (one setpoint younger than
    COM_OF_LOSS_T is a signal, no priming), Commander DO_SET_MODE (a refusal is TEMPORARILY_REJECTED)."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    srv = sim("px4")
    ap = srv.autopilots[0]
    ap.params.set("COM_OBL_RC_ACT", 5)  # Hold on offboard loss (PX4's default 0 flies home without RC)
    src = (245, 190)  # MAVSDK's ids
    run_s(srv, 0.6)

    def set_mode(main: int, sub: int = 0) -> int:
        base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m2.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
        return ap.cmd_do_set_mode([float(base), float(main), float(sub), 0, 0, 0, 0], src, None)

    def velocity_setpoint(vz: float) -> None:
        ap.on_SET_POSITION_TARGET_LOCAL_NED(m2.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, m2.MAV_FRAME_LOCAL_NED, 0x09C7, 0, 0, 0, 0.0, 0.0, vz, 0, 0, 0, 0.0, 0), src)

    # disarmed: OFFBOARD is accepted with no setpoint at all, and no failsafe acts
    assert set_mode(px4.OFFBOARD_MAIN) == m2.MAV_RESULT_ACCEPTED and ap.mode == px4.OFFBOARD
    run_s(srv, 1.5)
    assert ap.mode == px4.OFFBOARD
    assert ap.arming_refusal() == "Arming denied: No offboard signal"  # modeCheck.cpp
    velocity_setpoint(0.0)
    assert ap.arming_refusal() is None  # one setpoint is a signal
    assert set_mode(px4.AUTO, 3) == m2.MAV_RESULT_ACCEPTED and ap.mode == px4.HOLD
    ap.arm()
    run_s(srv, 1.05)  # the setpoint is now older than COM_OF_LOSS_T (1 s)
    # armed: refused without a fresh signal, answered TEMPORARILY_REJECTED (never DENIED)
    assert set_mode(px4.OFFBOARD_MAIN) == m2.MAV_RESULT_TEMPORARILY_REJECTED and ap.mode == px4.HOLD
    velocity_setpoint(-1.0)  # then one climb setpoint: accepted at once, and the vehicle climbs
    assert set_mode(px4.OFFBOARD_MAIN) == m2.MAV_RESULT_ACCEPTED and ap.mode == px4.OFFBOARD
    for _ in range(20):
        velocity_setpoint(-1.0)
        run_s(srv, 0.1)
    assert ap.height_m() > 1.0
    run_s(srv, 0.85)  # the newest setpoint is 0.95 s old
    assert ap.mode == px4.OFFBOARD  # signal still within COM_OF_LOSS_T
    run_s(srv, 0.1)
    assert ap.mode == px4.HOLD  # lost: armed, it holds at once
    assert set_mode(px4.AUTO, 6) == m2.MAV_RESULT_ACCEPTED and ap.mode == px4.LAND  # LAND is forced


def test_ardupilot_takeoff_refusals_are_answered_as_arducopter_does(sim):
    """GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF: a COMMAND_INT frame other than GLOBAL_RELATIVE_ALT
    is DENIED; what Mode::do_user_takeoff refuses (a bad altitude, not in a take-off mode) is FAILED."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    srv = sim()
    ap = srv.autopilots[0]
    run_s(srv, 0.6)
    src = (255, 190)
    assert ap.set_mode(apm.GUIDED) is None
    ap.arm()
    assert ap.cmd_takeoff([0, 0, 0, 0, 0, 0, 0.0], src, None) == m2.MAV_RESULT_FAILED
    assert ap.cmd_takeoff([0, 0, 0, 0, 0, 0, math.nan], src, None) == m2.MAV_RESULT_FAILED
    assert ap.cmd_takeoff([0, 0, 0, 0, 0, 0, 5.0], src, m2.MAV_FRAME_GLOBAL) == m2.MAV_RESULT_DENIED
    assert ap.cmd_takeoff([0, 0, 0, 0, 0, 0, 5.0], src, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT) == m2.MAV_RESULT_ACCEPTED
    run_s(srv, 5.0)
    assert ap.height_m() == pytest.approx(5.0, abs=0.3)


@pytest.mark.parametrize("obl, rcl, expected", [(5, 2, "AUTO.LOITER"), (0, 2, "AUTO.RTL"), (0, 3, "AUTO.LAND"),
                                                (4, 2, "AUTO.LAND"), (3, 1, "AUTO.RTL")])
def test_px4_offboard_loss_takes_the_com_obl_rc_act_fallback(sim, obl, rcl, expected):
    """failsafe.cpp: fromOffboardLossActParam; Position (0) without manual control -> NAV_RCL_ACT."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    srv = sim("px4")
    ap = hover(srv)
    ap.params.set("COM_OBL_RC_ACT", obl)
    ap.params.set("NAV_RCL_ACT", rcl)
    msg = m2.MAVLink_set_position_target_local_ned_message(0, 1, 1, m2.MAV_FRAME_LOCAL_NED, 0x09C7, 0, 0, 0,
                                                           0.0, 0.0, 0.0, 0, 0, 0, 0.0, 0)
    ap.on_SET_POSITION_TARGET_LOCAL_NED(msg, (255, 190))
    assert ap.set_mode(px4.OFFBOARD) is None
    run_s(srv, 0.95)
    assert ap.mode == px4.OFFBOARD
    run_s(srv, 0.1)
    assert ap.mode_name(ap.mode) == expected
