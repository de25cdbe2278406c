"""The simulator's MAVLink side over real UDP sockets, driven with plain pymavlink (both autopilots).

Every test paces itself by the vehicle's clock (``time_boot_ms``), so the figures are in simulated
seconds whatever the speedup. Ports 24000-24999.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from mavio.geo import enu_to_geodetic, geodetic_to_enu  # noqa: E402
from scenario.adapt import world_from_scenario
from scenario.world import World, default_world  # noqa: E402
from sim import cli  # noqa: E402
from sim.autopilot import TelemetryNoise, VehicleState  # noqa: E402
from sim.server import SimError, SimServer  # noqa: E402

ml = mavutil.mavlink
WALL_TIMEOUT_S = 20.0


class Client:
    """One pymavlink ``udpout`` link to one simulated vehicle, as a ground station (sysid 255)."""

    def __init__(self, port: int, sysid: int = 1, source_system: int = 255) -> None:
        self.m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=source_system,
                                            source_component=190)
        self.sysid = sysid
        self.last: dict[str, Any] = {}
        self.statustexts: list[str] = []
        self.acks: list[Any] = []
        self.tb_ms = -1  # latest time_boot_ms seen from the vehicle
        self.heartbeats = 0
        self.inbox: list[Any] = []  # every message from the vehicle, in order
        self.cursor = 0  # wait() looks at inbox[cursor:], fly()/run_for() skip to the end

    def close(self) -> None:
        self.m.close()

    # ------------------------------------------------------------------ receiving
    def _take(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.sysid:
            return
        t = msg.get_type()
        self.last[t] = msg
        self.inbox.append(msg)
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.tb_ms = max(self.tb_ms, tb)
        if t == "STATUSTEXT":
            self.statustexts.append(msg.text)
        elif t == "COMMAND_ACK":
            self.acks.append(msg)
        elif t == "HEARTBEAT":
            self.heartbeats += 1

    def pump(self, timeout_s: float = 0.02) -> list[Any]:
        out = []
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            if msg.get_type() != "BAD_DATA":
                self._take(msg)
                out.append(msg)
            msg = self.m.recv_match(blocking=False)
        return out

    def wait(self, pred: Callable[[Any], bool], types: str | tuple[str, ...],
             wall_timeout_s: float = WALL_TIMEOUT_S) -> Any:
        """The first message of ``types`` after the cursor with ``pred(msg)``; consumes up to it."""
        types = (types,) if isinstance(types, str) else types
        end = time.monotonic() + wall_timeout_s
        while True:
            while self.cursor < len(self.inbox):
                msg = self.inbox[self.cursor]
                self.cursor += 1
                if msg.get_type() in types and pred(msg):
                    return msg
            if time.monotonic() > end:
                raise AssertionError(f"no {types} matching the condition within {wall_timeout_s} s wall")
            self.pump(0.05)

    def hello(self, wall_timeout_s: float = WALL_TIMEOUT_S) -> Any:
        """Heartbeat until the vehicle answers (it may still be starting up)."""
        end = time.monotonic() + wall_timeout_s
        while time.monotonic() < end:
            self.m.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            try:
                return self.wait(lambda m: True, "HEARTBEAT", wall_timeout_s=0.3)
            except AssertionError:
                continue
        raise AssertionError(f"no heartbeat from system {self.sysid} within {wall_timeout_s} s wall")

    def heartbeat(self) -> Any:
        """The next heartbeat after now."""
        n = self.heartbeats
        return self.wait(lambda m: self.heartbeats > n, "HEARTBEAT")

    # ------------------------------------------------------------------ sending
    def command(self, cmd: int, *params: float, target: int | None = None) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.acks)
        self.m.mav.command_long_send(self.sysid if target is None else target, 1, cmd, 0, *p)
        ack = self.wait(lambda m: len(self.acks) > n and m.command == cmd, "COMMAND_ACK")
        return int(ack.result)

    def stream(self, msg_ids: tuple[int, ...], hz: float) -> None:
        for mid in msg_ids:
            assert self.command(ml.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz) == ml.MAV_RESULT_ACCEPTED

    def setpoint(self, frame: int, mask: int, pos: tuple[float, float, float] = (0, 0, 0),
                 vel: tuple[float, float, float] = (0, 0, 0), acc: tuple[float, float, float] = (0, 0, 0),
                 yaw: float = 0.0, yaw_rate: float = 0.0) -> None:
        self.m.mav.set_position_target_local_ned_send(max(self.tb_ms, 0), self.sysid, 1, frame, mask, *pos,
                                                      *vel, *acc, yaw, yaw_rate)

    def fly(self, pred: Callable[[Client], bool], max_sim_s: float,
            every_ms: int | None = None, send: Callable[[], None] | None = None,
            wall_timeout_s: float = WALL_TIMEOUT_S) -> float:
        """Pump until ``pred(self)``; call ``send`` every ``every_ms`` of vehicle time. Returns the
        vehicle seconds it took; fails when that exceeds ``max_sim_s``."""
        self.pump(0.0)
        t0 = self.tb_ms
        assert t0 >= 0, "no time_boot_ms seen yet: request a stream first"
        next_send = t0
        end = time.monotonic() + wall_timeout_s
        while time.monotonic() < end:
            if send is not None and every_ms is not None and self.tb_ms >= next_send:
                send()
                next_send = self.tb_ms + every_ms
            self.pump(0.01)
            if pred(self):
                self.cursor = len(self.inbox)
                return (self.tb_ms - t0) / 1000.0
            if self.tb_ms - t0 > max_sim_s * 1000.0:
                raise AssertionError(f"condition not met within {max_sim_s} s of vehicle time")
        raise AssertionError(f"condition not met within {wall_timeout_s} s wall")

    def run_for(self, ms: int, every_ms: int | None = None, send: Callable[[], None] | None = None) -> None:
        """Pump for ``ms`` of vehicle time, calling ``send`` every ``every_ms``."""
        self.pump(0.0)
        end_tb, next_send = self.tb_ms + ms, self.tb_ms
        wall_end = time.monotonic() + WALL_TIMEOUT_S
        while self.tb_ms < end_tb:
            assert time.monotonic() < wall_end, "vehicle clock stalled"
            if send is not None and every_ms is not None and self.tb_ms >= next_send:
                send()
                next_send = self.tb_ms + every_ms
            self.pump(0.01)
        self.cursor = len(self.inbox)


# ------------------------------------------------------------------------------------------ tests

ROOT = Path(__file__).resolve().parents[1]
PX4_HOLD = 4 << 16 | 3 << 24
PX4_OFFBOARD = 6 << 16
GUIDED, LOITER = 4, 5
MASK_VEL_YAWRATE = 1479  # velocity + yaw rate (what MAVSDK sends)
MASK_VEL_YAW = 0b1001_1100_0111  # velocity + absolute yaw
ALL_STREAMS = (ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED, ml.MAVLINK_MSG_ID_ATTITUDE,
               ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ml.MAVLINK_MSG_ID_SYS_STATUS,
               ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)

# ports 24000-24999; start at a per-process offset and skip taken ones (parallel runs of this file)
_next_port = 24000 + (os.getpid() % 50) * 20


def _start_server(world: World, autopilot: str, speedup: float, **kw: Any) -> tuple[SimServer, int]:
    global _next_port
    for _ in range(50):
        port = _next_port
        _next_port = 24000 + (_next_port - 24000 + 10) % 990
        srv = SimServer(world, autopilot=autopilot, base_port=port, speedup=speedup, quiet=True, **kw)
        try:
            srv.start()
        except SimError:
            srv.close()
            continue
        return srv, port
    raise RuntimeError("no free UDP ports in 24000-24999")


@pytest.fixture
def make_server():
    servers: list[SimServer] = []

    def make(autopilot: str = "ardupilot", count: int = 1, speedup: float = 10.0, world: World | None = None,
             **kw: Any) -> tuple[SimServer, int]:
        kw.setdefault("ready_delay_s", 1.0)
        srv, port = _start_server(world or default_world(count), autopilot, speedup, **kw)
        servers.append(srv)
        return srv, port

    yield make
    for s in servers:
        s.stop()


@pytest.fixture
def clients():
    made: list[Client] = []

    def make(port: int, sysid: int = 1, source_system: int = 255) -> Client:
        c = Client(port, sysid, source_system)
        made.append(c)
        c.hello()
        c.stream(ALL_STREAMS, 20.0)
        c.wait(lambda m: True, "LOCAL_POSITION_NED")
        return c

    yield make
    for c in made:
        c.close()


def _ready(c: Client) -> None:
    c.wait(lambda m: m.onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK, "SYS_STATUS")


def _up(c: Client, autopilot: str, height: float = 5.0) -> float:
    """Mode, arm, take off; returns the vehicle seconds from the takeoff ACK to 5 +/- 0.3 m."""
    _ready(c)
    if autopilot == "ardupilot":
        assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, GUIDED) == ml.MAV_RESULT_ACCEPTED
        assert c.heartbeat().custom_mode == GUIDED
        assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ml.MAV_RESULT_ACCEPTED
        assert c.heartbeat().base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
        assert c.command(ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height) == ml.MAV_RESULT_ACCEPTED
    else:
        assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ml.MAV_RESULT_ACCEPTED
        assert c.heartbeat().base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
        home = c.last["GLOBAL_POSITION_INT"].alt / 1000.0
        assert c.command(ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                         home + height) == ml.MAV_RESULT_ACCEPTED
    return c.fly(lambda c: abs(-c.last["LOCAL_POSITION_NED"].z - height) <= 0.3, max_sim_s=10.0)


def _speed(c: Client) -> float:
    p = c.last["LOCAL_POSITION_NED"]
    return math.sqrt(p.vx**2 + p.vy**2 + p.vz**2)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_full_flight_over_udp(make_server, clients, autopilot):
    # exact telemetry (not the default GPS-grade estimate): this checks the protocol and the autopilot's
    # own control against centimetre bands on the reported position
    srv, port = make_server(autopilot, noise=TelemetryNoise(position="none"))
    c = clients(port)
    hb = c.last["HEARTBEAT"]
    assert hb.type == ml.MAV_TYPE_QUADROTOR
    assert hb.autopilot == (ml.MAV_AUTOPILOT_ARDUPILOTMEGA if autopilot == "ardupilot" else ml.MAV_AUTOPILOT_PX4)
    assert c.last["EXTENDED_SYS_STATE"].landed_state == ml.MAV_LANDED_STATE_ON_GROUND

    took = _up(c, autopilot)
    assert took <= 10.0
    # and it stays there (no overshoot out of the band) for 2 s
    t_end = c.tb_ms + 2000
    while c.tb_ms < t_end:
        c.pump(0.01)
        assert abs(-c.last["LOCAL_POSITION_NED"].z - 5.0) <= 0.3
    assert c.last["EXTENDED_SYS_STATE"].landed_state == ml.MAV_LANDED_STATE_IN_AIR
    assert c.last["HEARTBEAT"].system_status == ml.MAV_STATE_ACTIVE

    frame_body = ml.MAV_FRAME_BODY_NED if autopilot == "px4" else ml.MAV_FRAME_BODY_OFFSET_NED
    if autopilot == "px4":
        # OFFBOARD is refused before setpoints have streamed for about 1 s
        assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, 6, 0) == ml.MAV_RESULT_TEMPORARILY_REJECTED
        assert any("Offboard" in t for t in c.statustexts)

    def yaw_east() -> None:
        c.setpoint(ml.MAV_FRAME_LOCAL_NED, MASK_VEL_YAW, yaw=math.pi / 2)

    if autopilot == "px4":
        c.run_for(1300, 100, yaw_east)
        # keep streaming while the mode command is in flight, as a real offboard client does
        n = len(c.acks)
        c.m.mav.command_long_send(1, 1, ml.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        c.run_for(300, 100, yaw_east)
        assert [a.result for a in c.acks[n:] if a.command == ml.MAV_CMD_DO_SET_MODE] == [ml.MAV_RESULT_ACCEPTED]
        assert c.last["HEARTBEAT"].custom_mode == PX4_OFFBOARD
    # turn to face east (yaw 90 deg) while hovering
    c.fly(lambda c: abs(c.last["ATTITUDE"].yaw - math.pi / 2) < math.radians(2), max_sim_s=6.0, every_ms=100,
          send=yaw_east)

    # body-frame velocity: forward 1 m/s with the nose east flies east (yaw-only rotation)
    def forward() -> None:
        c.setpoint(frame_body, MASK_VEL_YAWRATE, vel=(1.0, 0.0, 0.0), yaw_rate=0.0)

    c.run_for(4000, 100, forward)
    p = c.last["LOCAL_POSITION_NED"]
    assert p.vy == pytest.approx(1.0, abs=0.15)  # east
    assert abs(p.vx) < 0.15  # not north
    assert abs(p.vz) < 0.15
    assert abs(c.last["ATTITUDE"].yaw - math.pi / 2) < math.radians(5)
    last_sent = c.tb_ms
    c.run_for(50)  # let a setpoint still in flight land before reading the vehicle's receive time
    ap = srv.autopilots[0]
    last_rx = ap.setpoint.t_rx if autopilot == "ardupilot" else ap.sp_last_t  # vehicle side, exact

    # stop sending: ArduPilot keeps the velocity for GUID_TIMEOUT (3 s) then stops and holds in GUIDED;
    # PX4 falls back to Hold after COM_OF_LOSS_T (1 s) with COM_OBL_RC_ACT = 5, as the ground station sets it
    if autopilot == "px4":
        ap.params.set("COM_OBL_RC_ACT", 5)
    timeout = 3.0 if autopilot == "ardupilot" else 1.0
    t_mid = last_sent + int(1000 * (timeout - 0.5))
    c.fly(lambda c: c.tb_ms >= t_mid, max_sim_s=timeout)
    assert c.last["LOCAL_POSITION_NED"].vy > 0.8  # still flying
    c.fly(lambda c: _speed(c) < 0.1, max_sim_s=4.0)
    stopped_after = (c.tb_ms - last_sent) / 1000.0
    assert timeout < stopped_after < timeout + 3.0
    hb = c.heartbeat()
    assert hb.custom_mode == (GUIDED if autopilot == "ardupilot" else PX4_HOLD)
    ev = [e for e in srv.events if e["kind"] == "setpoint_timeout"]
    assert len(ev) == 1 and ev[0]["t_s"] - last_rx == pytest.approx(timeout, abs=0.011)

    # land and disarm
    assert c.command(ml.MAV_CMD_NAV_LAND) == ml.MAV_RESULT_ACCEPTED
    c.fly(lambda c: not c.last["HEARTBEAT"].base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED, max_sim_s=20.0)
    assert abs(c.last["LOCAL_POSITION_NED"].z) < 0.05
    c.run_for(200)
    assert c.last["EXTENDED_SYS_STATE"].landed_state == ml.MAV_LANDED_STATE_ON_GROUND
    assert c.last["HEARTBEAT"].system_status == ml.MAV_STATE_STANDBY
    kinds = [e["kind"] for e in srv.events]
    for k in ("armed", "takeoff", "takeoff_complete", "landed", "disarmed"):
        assert k in kinds
    assert "ground_impact" not in kinds


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_arming_refused_in_the_air(make_server, clients, autopilot):
    srv, port = make_server(autopilot, speedup=4.0)
    c = clients(port)
    _up(c, autopilot, height=8.0)
    # emergency stop in flight, then try to arm while falling
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ml.MAV_RESULT_ACCEPTED
    assert -c.last["LOCAL_POSITION_NED"].z > 6.0
    refused = ml.MAV_RESULT_FAILED if autopilot == "ardupilot" else ml.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == refused
    assert any("not landed" in t for t in c.statustexts)
    c.fly(lambda c: any(e["kind"] == "ground_impact" for e in srv.events), max_sim_s=5.0)
    impact = next(e for e in srv.events if e["kind"] == "ground_impact")
    assert impact["detail"]["speed_m_s"] > 5.0  # about sqrt(2 g 8) less drag


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_disarm_in_flight_needs_force_and_arming_needs_ready(make_server, clients, autopilot):
    # 30 s of vehicle time before ready (3 s wall at speed-up 10): room for the client's checks below on a
    # loaded machine (3 s of vehicle time was 0.3 s wall, and a busy machine sometimes lost that race)
    srv, port = make_server(autopilot, ready_delay_s=30.0)
    c = clients(port)
    assert c.tb_ms < 30000
    assert not c.last["SYS_STATUS"].onboard_control_sensors_health & ml.MAV_SYS_STATUS_PREARM_CHECK
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ml.MAV_RESULT_ACCEPTED
    assert c.statustexts and ("PreArm" in c.statustexts[-1] or "denied" in c.statustexts[-1])
    _up(c, autopilot)
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 0) != ml.MAV_RESULT_ACCEPTED
    assert c.heartbeat().base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_parameters_list_read_set(make_server, clients, autopilot):
    srv, port = make_server(autopilot)
    c = clients(port)
    c.m.mav.param_request_list_send(1, 1)
    got: dict[int, Any] = {}
    c.wait(lambda m: got.setdefault(m.param_index, m) is not None and len(got) == m.param_count, "PARAM_VALUE")
    count = next(iter(got.values())).param_count
    assert sorted(got) == list(range(count))
    assert all(m.param_count == count for m in got.values())
    names = {m.param_id: m for m in got.values()}
    table = srv.autopilots[0].params
    if autopilot == "ardupilot":
        for n in ("SYSID_THISMAV", "MAV_SYSID", "FRAME_CLASS", "GUID_TIMEOUT", "WP_YAW_BEHAVIOR",
                  "MAV_GCS_SYSID", "SYSID_MYGCS"):
            assert n in names
        assert names["SYSID_THISMAV"].param_value == 1.0  # C cast
        assert names["GUID_TIMEOUT"].param_value == pytest.approx(3.0)
        name, new = "GUID_TIMEOUT", 2.5
    else:
        for n in ("MAV_SYS_ID", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT"):
            assert n in names
        # PX4 sends int32 parameters bytewise in the float
        raw = np.float32(names["MAV_SYS_ID"].param_value).tobytes()
        assert int.from_bytes(raw, "little", signed=True) == 1
        name, new = "COM_OF_LOSS_T", 0.5
    # read by name and by index
    c.m.mav.param_request_read_send(1, 1, name.encode(), -1)
    by_name = c.wait(lambda m: m.param_id == name, "PARAM_VALUE")
    c.m.mav.param_request_read_send(1, 1, b"", by_name.param_index)
    by_index = c.wait(lambda m: m.param_index == by_name.param_index, "PARAM_VALUE")
    assert by_index.param_id == name
    # set: answered by PARAM_VALUE with the new value, and it takes effect
    c.m.mav.param_set_send(1, 1, name.encode(), new, ml.MAV_PARAM_TYPE_REAL32)
    ans = c.wait(lambda m: m.param_id == name, "PARAM_VALUE")
    assert ans.param_value == pytest.approx(new)
    assert table.get(name) == pytest.approx(new)
    # out of range: refused, answered with the unchanged value and a STATUSTEXT
    c.m.mav.param_set_send(1, 1, name.encode(), 1e6, ml.MAV_PARAM_TYPE_REAL32)
    ans = c.wait(lambda m: m.param_id == name, "PARAM_VALUE")
    assert ans.param_value == pytest.approx(new)
    assert any("refused" in t for t in c.statustexts)


def test_sysid_alias_and_change(make_server, clients):
    srv, port = make_server("ardupilot")
    c = clients(port)
    c.m.mav.param_set_send(1, 1, b"SYSID_MYGCS", 200, ml.MAV_PARAM_TYPE_INT16)
    values = {}
    c.wait(lambda m: values.setdefault(m.param_id, m.param_value) is not None and len(values) == 2,
           "PARAM_VALUE")
    assert values == {"SYSID_MYGCS": 200.0, "MAV_GCS_SYSID": 200.0}
    c.m.mav.param_set_send(1, 1, b"MAV_SYSID", 7, ml.MAV_PARAM_TYPE_INT16)
    answered = c.wait(lambda m: m.param_id == "MAV_SYSID", "PARAM_VALUE")  # still from the old id
    assert answered.param_value == 7.0 and answered.get_srcSystem() == 1
    c.sysid = 7
    hb = c.wait(lambda m: True, "HEARTBEAT")
    assert hb.get_srcSystem() == 7


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_commands_acked_once_unknown_unsupported(make_server, clients, autopilot):
    # exact telemetry: HOME_POSITION is compared with GLOBAL_POSITION_INT to 2e-7 degrees (encoding, not flight)
    srv, port = make_server(autopilot, noise=TelemetryNoise(position="none"))
    c = clients(port)
    n = len(c.acks)
    assert c.command(ml.MAV_CMD_USER_1, 1, 2, 3) == ml.MAV_RESULT_UNSUPPORTED
    c.run_for(300)
    assert len(c.acks) == n + 1
    # addressed to another system: no answer at all
    c.m.mav.command_long_send(42, 1, ml.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
    c.run_for(300)
    assert len(c.acks) == n + 1
    # broadcast (sysid 0, component 0) is for everyone
    assert c.command(ml.MAV_CMD_USER_1, target=0) == ml.MAV_RESULT_UNSUPPORTED
    # AUTOPILOT_VERSION through REQUEST_MESSAGE (512) and 520, with honest capability bits
    assert c.command(ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ml.MAV_RESULT_ACCEPTED
    v = c.wait(lambda m: True, "AUTOPILOT_VERSION")
    for bit in (ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2, ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT, ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert v.capabilities & bit
    assert not v.capabilities & ml.MAV_PROTOCOL_CAPABILITY_FTP
    assert v.flight_sw_version >> 24 == (4 if autopilot == "ardupilot" else 1)
    assert c.command(ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ml.MAV_RESULT_ACCEPTED
    c.wait(lambda m: True, "AUTOPILOT_VERSION")
    # HOME_POSITION on request, at the vehicle's start
    assert c.command(ml.MAV_CMD_GET_HOME_POSITION) == ml.MAV_RESULT_ACCEPTED
    home = c.wait(lambda m: True, "HOME_POSITION")
    gpi = c.last["GLOBAL_POSITION_INT"]
    assert abs(home.latitude - gpi.lat) <= 2 and abs(home.longitude - gpi.lon) <= 2
    # COMMAND_INT goes through the same table
    c.m.mav.command_int_send(1, 1, 0, ml.MAV_CMD_USER_2, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert c.wait(lambda m: m.command == ml.MAV_CMD_USER_2, "COMMAND_ACK").result == ml.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_missions_timesync_ftp(make_server, clients, autopilot):
    srv, port = make_server(autopilot)
    c = clients(port)
    for mtype in (0, 1, 2):
        c.m.mav.mission_request_list_send(1, 1, mtype)
        msg = c.wait(lambda m, mtype=mtype: m.mission_type == mtype, "MISSION_COUNT")
        assert msg.count == 0 and msg.target_system == 255
    c.m.mav.mission_clear_all_send(1, 1, 0)
    assert c.wait(lambda m: True, "MISSION_ACK").type == ml.MAV_MISSION_ACCEPTED
    c.m.mav.mission_count_send(1, 1, 3, 0)
    assert c.wait(lambda m: True, "MISSION_ACK").type == ml.MAV_MISSION_UNSUPPORTED
    # TIMESYNC: tc1 = the vehicle's clock in ns, ts1 echoed
    c.m.mav.timesync_send(0, 123456789)
    ts = c.wait(lambda m: m.ts1 == 123456789, "TIMESYNC")
    assert abs(ts.tc1 / 1e6 - c.tb_ms) < 200
    # FTP: a quick NAK (opcode 129), so MAVProxy falls back to PARAM_REQUEST_LIST
    payload = [0] * 251
    payload[0], payload[3] = 5, 4  # seq 5, OpenFileRO
    c.m.mav.file_transfer_protocol_send(0, 1, 1, payload)
    ftp = c.wait(lambda m: True, "FILE_TRANSFER_PROTOCOL")
    assert ftp.payload[3] == 129 and ftp.payload[5] == 4 and ftp.payload[0] == 6


def test_streams_off_until_requested_ardupilot(make_server):
    srv, port = make_server("ardupilot")
    c = Client(port)
    try:
        c.hello()
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            c.pump(0.02)
        assert "ATTITUDE" not in c.last and "GLOBAL_POSITION_INT" not in c.last
        # MAVProxy style: REQUEST_DATA_STREAM POSITION at 5 Hz
        c.m.mav.request_data_stream_send(1, 1, ml.MAV_DATA_STREAM_POSITION, 5, 1)
        first = c.wait(lambda m: True, "GLOBAL_POSITION_INT")
        stamps = [first.time_boot_ms]
        while len(stamps) < 6:
            stamps.append(c.wait(lambda m: True, "GLOBAL_POSITION_INT").time_boot_ms)
        assert np.diff(stamps) == pytest.approx(200, abs=10)
        assert "ATTITUDE" not in c.last
        # SET_MESSAGE_INTERVAL -1 stops it; GET_MESSAGE_INTERVAL reports it
        assert c.command(ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1) == 0
        assert c.command(ml.MAV_CMD_GET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == 0
        assert c.wait(lambda m: True, "MESSAGE_INTERVAL").interval_us == -1
        assert c.command(ml.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == ml.MAV_RESULT_UNSUPPORTED
    finally:
        c.close()


def test_guided_setpoint_rules_ardupilot(make_server, clients):
    srv, port = make_server("ardupilot")
    c = clients(port)
    ap = srv.autopilots[0]
    _ready(c)
    # outside GUIDED: dropped silently
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 3527, vel=(1, 0, 0))
    c.run_for(200)
    assert ap.counters["setpoints_dropped"] == 1 and ap.behaviour == "ground"
    _up(c, "ardupilot")
    # non-finite or absurd values: refused with a STATUSTEXT, counted
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 3527, vel=(math.nan, 0, 0))
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 3527, vel=(400, 0, 0))
    c.run_for(300)
    assert ap.counters["setpoints_refused"] == 2
    assert any("non-finite velocity" in t for t in c.statustexts)
    # position target in LOCAL_NED (relative to home) is reached
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, pos=(3.0, -2.0, -6.0))
    c.fly(lambda c: math.dist((c.last["LOCAL_POSITION_NED"].x, c.last["LOCAL_POSITION_NED"].y,
                               c.last["LOCAL_POSITION_NED"].z), (3.0, -2.0, -6.0)) < 0.2, max_sim_s=15.0)
    # an unsupported frame makes it hold where it is
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 3527, vel=(0, 1.5, 0))
    c.run_for(1500)
    assert c.last["LOCAL_POSITION_NED"].vy > 1.0
    c.setpoint(ml.MAV_FRAME_BODY_FRD, 3527, vel=(0, 1.5, 0))
    c.fly(lambda c: _speed(c) < 0.1, max_sim_s=3.0)
    assert ap.behaviour == "hold"
    assert any("frame 12" in t for t in c.statustexts)


def test_manual_control_loiter_ardupilot(make_server, clients):
    srv, port = make_server("ardupilot")
    c = clients(port)
    _up(c, "ardupilot")

    def sticks(x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> Callable[[], None]:
        return lambda: c.m.mav.manual_control_send(1, x, y, z, r, 0)

    c.run_for(300, 50, sticks())  # throttle centred before LOITER, or it descends (as ArduCopter)
    assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, LOITER) == ml.MAV_RESULT_ACCEPTED
    z0 = c.last["LOCAL_POSITION_NED"].z
    # full forward stick from a sender that is not MAV_GCS_SYSID (255): ignored
    other = Client(port, source_system=254)
    try:
        def both() -> None:
            sticks()()
            other.m.mav.manual_control_send(1, 800, 0, 500, 0, 0)
        c.run_for(1500, 50, both)
        assert _speed(c) < 0.2
    finally:
        other.close()
    # pitch forward half stick, throttle centred: flies north (heading 0), holds altitude
    c.run_for(3000, 50, sticks(x=500))
    p = c.last["LOCAL_POSITION_NED"]
    assert p.vx > 3.0 and abs(p.vy) < 0.3
    assert abs(p.z - z0) < 0.5
    # sticks centred: stops and holds
    c.run_for(4000, 50, sticks())
    assert _speed(c) < 0.2 and abs(c.last["LOCAL_POSITION_NED"].z - z0) < 0.5
    # throttle up: climbs at about PILOT_SPEED_UP (2.5 m/s) at full stick
    c.run_for(1500, 50, sticks(z=1000))
    assert -c.last["LOCAL_POSITION_NED"].vz == pytest.approx(2.5, abs=0.3)


def test_auto_disarm_without_takeoff(make_server, clients):
    srv, port = make_server("ardupilot", speedup=20.0)
    c = clients(port)
    _ready(c)
    assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    armed_at = c.tb_ms
    c.fly(lambda c: not c.last["HEARTBEAT"].base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED, max_sim_s=12.0)
    assert (c.tb_ms - armed_at) / 1000 == pytest.approx(10.0, abs=0.3)  # DISARM_DELAY
    ev = [e for e in srv.events if e["kind"] == "disarmed"]
    assert ev[-1]["detail"]["reason"] == "auto: no takeoff"


def test_global_position_projects_to_mission_frame(make_server, clients):
    world = default_world(3)
    # exact telemetry: the projection onto the mission frame is checked to the millimetre, not an estimate
    srv, port = make_server("px4", world=world, noise=TelemetryNoise(position="none"))
    c = clients(port + 2, sysid=3)
    gpi = c.last["GLOBAL_POSITION_INT"]
    lpn = c.last["LOCAL_POSITION_NED"]
    assert abs(lpn.x) < 1e-3 and abs(lpn.y) < 1e-3  # own home
    enu = geodetic_to_enu(np.array([gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt / 1000]), world.origin)
    np.testing.assert_allclose(enu, world.ground_enu_m[2], atol=0.01)


def test_obstacle_contact_is_reported(make_server, clients):
    world = World(47.0, 8.0, 500.0, np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 4.0]]), np.array([1.0]),
                  0.0)
    # the reported altitude is compared with the contact geometry: the truth, not an estimate
    srv, port = make_server("ardupilot", world=world, speedup=10.0, noise=TelemetryNoise(position="none"))
    c = clients(port)
    _ready(c)
    assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, GUIDED) == 0
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert c.command(ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
    c.fly(lambda c: any(e["kind"] == "contact" for e in srv.events), max_sim_s=5.0)
    ev = next(e for e in srv.events if e["kind"] == "contact")
    assert ev["id"] == 0 and ev["detail"] == "obstacle 0"
    # vehicle sphere 0.4 m + obstacle 1 m around z = 4: first touch at 2.6 m
    assert -c.last["LOCAL_POSITION_NED"].z == pytest.approx(2.6, abs=0.3)


def _formation_sim(*args: str) -> subprocess.Popen:
    return subprocess.Popen([str(ROOT / ".venv" / "bin" / "formation"), "sim", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _stop(proc: subprocess.Popen) -> tuple[str, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return out, err


def test_formation_sim_subprocess_world_log_sigterm(tmp_path, scenario1):
    world = world_from_scenario(scenario1)
    log = tmp_path / "log"
    for attempt in range(5):
        port = 24900 + 20 * attempt + os.getpid() % 5 * 4
        proc = _formation_sim(str(ROOT / "configs" / "scenario1.yaml"), "--count", "3",
                              "--ports", "base", "--base-port", str(port), "--speedup", "5", "--run-dir", str(log),
                              "--autopilot", "px4", "--ready-delay-s", "0.5",
                              "--position-noise", "none")  # exact: the ground position is checked to 1 cm
        try:
            c = Client(port + 1, sysid=2)
            try:
                c.hello()
            except AssertionError:
                out, err = _stop(proc)
                if "in use" in err:
                    continue
                raise AssertionError(f"no heartbeat; stderr: {err}") from None
            try:
                # PX4 streams at boot; vehicle 1 stands at the scenario's ground position 1
                gpi = c.wait(lambda m: True, "GLOBAL_POSITION_INT")
                enu = geodetic_to_enu(np.array([gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt / 1000]), world.origin)
                np.testing.assert_allclose(enu, world.ground_enu_m[1], atol=0.01)
                assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ml.MAV_RESULT_ACCEPTED
                c.fly(lambda c: c.tb_ms > 2500, max_sim_s=5.0)
            finally:
                c.close()
        finally:
            out, err = _stop(proc)
        break
    else:
        pytest.skip("no free port range for the subprocess")
    assert proc.returncode == 130, err  # stopped by SIGTERM: the normal end of a run, as Ctrl-C
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["sysid", "port", "autopilot"]
    assert lines[2].split()[:3] == ["2", str(port + 1), "px4"]
    rows = (log / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "t_s,id,x_m,y_m,z_m"
    data = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    for i in range(3):
        t = data[data[:, 1] == i, 0]
        assert t[-1] >= 2.4 and np.max(np.diff(t)) <= 0.02 + 1e-9  # >= 50 Hz, sim time
        np.testing.assert_allclose(data[data[:, 1] == i][0, 2:], world.ground_enu_m[i], atol=1e-3)
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert all(set(e) == {"t_s", "id", "kind", "detail"} for e in events)
    assert any(e["kind"] == "armed" and e["id"] == 1 for e in events)


@pytest.mark.parametrize("args, message", [
    (["no/such/file.yaml"], "cannot read file"),
    (["--speedup", "-2"], "speedup"),
    (["--count", "0"], "--count"),
    (["--ports", "base", "--base-port", "65535", "--count", "3"], "port range"),
    (["--base-port", "15000"], "--base-port applies to --ports base only"),  # ardupilot: SITL's own ports
    (["--autopilot", "px4", "--ports", "px4", "--base-port", "15000"], "--ports base only"),
])
def test_cli_bad_arguments_exit_2(args, message, capsys):
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    assert cli.run(parser.parse_args(args)) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_plain_mavutil_helpers_work(make_server, autopilot):
    srv, port = make_server(autopilot)
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        m.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert m.wait_heartbeat(timeout=10) is not None
        assert m.target_system == 1  # target_component stays 0 (any component): accepted as well
        m.wait_heartbeat(timeout=10)  # past the ready delay
        m.wait_heartbeat(timeout=10)
        mode = "GUIDED" if autopilot == "ardupilot" else "LOITER"
        m.set_mode(mode)
        assert m.recv_match(type="COMMAND_ACK", blocking=True, timeout=10).result == ml.MAV_RESULT_ACCEPTED
        m.arducopter_arm()
        m.motors_armed_wait()
        m.wait_heartbeat(timeout=10)
        assert m.flightmode == mode and m.motors_armed()
        if autopilot == "px4":
            m.set_mode("POSCTL")  # needs manual control input: refused
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
            assert ack.result == ml.MAV_RESULT_TEMPORARILY_REJECTED
    finally:
        m.close()


def _set_param(c: Client, name: str, value: float) -> None:
    c.m.mav.param_set_send(1, 1, name.encode(), value, ml.MAV_PARAM_TYPE_REAL32)
    ans = c.wait(lambda m: m.param_id == name, "PARAM_VALUE")
    assert ans.param_value == pytest.approx(value)


def test_rtl_ardupilot_climbs_returns_lands_disarms(make_server, clients):
    # exact telemetry: the landing spot and the RTL altitude are checked on the reported position to 5 cm
    srv, port = make_server("ardupilot", speedup=20.0, noise=TelemetryNoise(position="none"))
    c = clients(port)
    for name, v in (("RTL_ALT", 800), ("RTL_LOIT_TIME", 1000), ("LAND_SPEED", 100), ("WP_YAW_BEHAVIOR", 0)):
        c.m.mav.param_set_send(1, 1, name.encode(), v, ml.MAV_PARAM_TYPE_INT32)
        assert c.wait(lambda m, name=name: m.param_id == name, "PARAM_VALUE").param_value == v
    _up(c, "ardupilot")
    c.setpoint(ml.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, pos=(6.0, 8.0, -5.0))
    c.fly(lambda c: math.hypot(c.last["LOCAL_POSITION_NED"].x - 6, c.last["LOCAL_POSITION_NED"].y - 8) < 0.3,
          max_sim_s=20.0)
    assert c.command(ml.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ml.MAV_RESULT_ACCEPTED
    assert c.heartbeat().custom_mode == 6
    top = [0.0]

    def done(c: Client) -> bool:
        top[0] = max(top[0], -c.last["LOCAL_POSITION_NED"].z)
        return not c.last["HEARTBEAT"].base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED

    c.fly(done, max_sim_s=40.0)
    p = c.last["LOCAL_POSITION_NED"]
    assert math.hypot(p.x, p.y) < 0.3 and abs(p.z) < 0.05
    assert top[0] == pytest.approx(8.0, abs=0.3)
    assert [e["detail"]["reason"] for e in srv.events if e["kind"] == "disarmed"] == ["land complete"]


def test_rtl_px4_and_disarm_after_landing(make_server, clients):
    srv, port = make_server("px4", speedup=20.0)
    c = clients(port)
    _set_param(c, "RTL_RETURN_ALT", 8.0)
    _up(c, "px4")
    assert c.command(ml.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ml.MAV_RESULT_ACCEPTED
    assert c.heartbeat().custom_mode == 4 << 16 | 5 << 24
    c.fly(lambda c: -c.last["LOCAL_POSITION_NED"].z > 7.7, max_sim_s=10.0)
    c.fly(lambda c: not c.last["HEARTBEAT"].base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED, max_sim_s=30.0)
    landed = next(e["t_s"] for e in srv.events if e["kind"] == "landed")
    disarmed = next(e for e in srv.events if e["kind"] == "disarmed")
    assert disarmed["t_s"] - landed == pytest.approx(2.0, abs=0.05)  # COM_DISARM_LAND
    assert disarmed["detail"]["reason"] == "auto: landed"


def test_global_int_setpoint_ardupilot(make_server, clients):
    world = default_world(1)
    srv, port = make_server("ardupilot", world=world)
    c = clients(port)
    _up(c, "ardupilot")
    lat, lon, _ = enu_to_geodetic(np.array([-3.0, 4.0, 0.0]), world.origin)  # 3 m west, 4 m north of home
    c.m.mav.set_position_target_global_int_send(0, 1, 1, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b1101_1111_1000,
                                                int(round(lat * 1e7)), int(round(lon * 1e7)), 7.0,
                                                0, 0, 0, 0, 0, 0, 0, 0)
    c.fly(lambda c: math.dist((c.last["LOCAL_POSITION_NED"].x, c.last["LOCAL_POSITION_NED"].y,
                               c.last["LOCAL_POSITION_NED"].z), (4.0, -3.0, -7.0)) < 0.15, max_sim_s=15.0)


def test_telemetry_noise_is_seeded_and_its_default_is_one_constant():
    def reported(noise: TelemetryNoise | None, seed: int) -> list[float]:
        srv = SimServer(default_world(1), base_port=24995, seed=seed, noise=noise, quiet=True)
        ap = srv.autopilots[0]
        ap.update(VehicleState(0.5, [1.0, 2.0, -3.0], [0.0] * 3, [0.0] * 3, [0.0] * 3, [1, 0, 0, 0], False, 0.0))
        return [v for vec in ap._reported()[:2] for v in vec]

    # no noise argument = TelemetryNoise() = the position error level sim.estimator.DEFAULT_POSITION_NOISE
    assert reported(None, 0) == reported(TelemetryNoise(), 0)
    assert reported(TelemetryNoise(position="none"), 0) == [1.0, 2.0, -3.0, 0.0, 0.0, 0.0]
    noisy = TelemetryNoise(position_sigma_m=0.5, velocity_sigma_m_s=0.1, position="none")
    a, b, other = reported(noisy, 3), reported(noisy, 3), reported(noisy, 4)
    assert a == b and a != other
    assert 0 < abs(a[0] - 1.0) < 3.0
    q = reported(TelemetryNoise(position_quantum_m=0.25, position="none"), 0)
    assert q[:3] == [1.0, 2.0, -3.0]
    q = reported(TelemetryNoise(position_quantum_m=0.3, position="none"), 0)
    assert q[:3] == pytest.approx([0.9, 2.1, -3.0])


def _start_subprocess(*args: str) -> tuple[subprocess.Popen, int]:
    for attempt in range(5):
        port = 24800 + 20 * attempt + os.getpid() % 5 * 4
        proc = _formation_sim("--ports", "base", "--base-port", str(port), *args)
        c = Client(port)
        try:
            c.hello(wall_timeout_s=15.0)
            return proc, port
        except AssertionError:
            out, err = _stop(proc)
            if "in use" not in err:
                raise AssertionError(f"no heartbeat; stderr: {err}") from None
        finally:
            c.close()
    pytest.skip("no free port range for the subprocess")


def test_killed_run_leaves_valid_log_rows_and_sigint_exits_130(tmp_path):
    log = tmp_path / "killed"
    proc, _ = _start_subprocess("--count", "2", "--speedup", "5", "--run-dir", str(log))
    time.sleep(1.0)
    proc.kill()
    proc.communicate(timeout=10)
    rows = (log / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "t_s,id,x_m,y_m,z_m" and len(rows) > 100
    for r in rows[1:]:
        t, i, x, y, z = r.split(",")
        float(t), float(x), float(y), float(z)
        assert i in ("0", "1")
    proc, _ = _start_subprocess("--count", "1", "--speedup", "2")
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 130, err
    assert "stopped at t =" in out


def test_signing_after_setup_unsigned_commands_are_ignored(make_server, clients):
    srv, port = make_server("ardupilot")
    c = clients(port)
    key = bytes(range(1, 33))
    c.m.mav.setup_signing_send(1, 1, list(key), 0)
    c.run_for(200)
    c.m.setup_signing(key, sign_outgoing=True)
    assert c.command(ml.MAV_CMD_USER_1) == ml.MAV_RESULT_UNSUPPORTED  # signed: answered
    unsigned = Client(port)
    try:
        unsigned.m.mav.heartbeat_send(6, 8, 0, 0, 0)
        unsigned.wait(lambda m: True, "LOCAL_POSITION_NED")  # telemetry still flows, signed
        n = len(unsigned.acks)
        unsigned.m.mav.command_long_send(1, 1, ml.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0)
        unsigned.run_for(500)
        assert len(unsigned.acks) == n  # ignored
        assert srv.autopilots[0].mav.signing.reject_count >= 2
        assert unsigned.last["LOCAL_POSITION_NED"].get_header().incompat_flags & 1  # MAVLINK_IFLAG_SIGNED
    finally:
        unsigned.close()
