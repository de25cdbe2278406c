"""A small kinematic stand-in for ArduCopter / PX4 over real UDP, for the ground-station tests.

It behaves like MAVLINK.md's vehicle contract where the ground station depends on it: streams
nothing but HEARTBEAT until asked (SET_MESSAGE_INTERVAL), one COMMAND_ACK per command (UNSUPPORTED
for unknown ones), GUIDED/OFFBOARD rules, heading-frame velocity setpoints rotated by yaw only,
GUID_TIMEOUT / COM_OF_LOSS_T (REAL32 parameters the ground station may PARAM_SET; the fake echoes a
PARAM_SET with PARAM_VALUE like both autopilots), take-off, LAND with auto-disarm, its own clock
(time_boot_ms) running ``speedup`` times faster than the wall clock. Faults for tests: go silent,
switch mode, refuse a command, drop or mishandle parameter requests (``param_fault``).

The tests at the bottom check the fake itself against plain pymavlink, so the ground-station
tests built on it mean something.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from mavio.geo import TangentPlane

GUIDED, LAND, LOITER = 4, 9, 5
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_RTL = (4 << 16) | (5 << 24)
PX4_AUTO_TAKEOFF = (4 << 16) | (2 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


class FakeVehicle:
    def __init__(self, sysid: int, port: int, start_enu: np.ndarray, plane: TangentPlane,
                 autopilot: str = "ardupilot", yaw_ned_rad: float = 0.0, ready_after_s: float = 2.0) -> None:
        self.sysid = sysid
        self.port = port
        self.plane = plane
        self.autopilot = autopilot
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.pos = np.array(start_enu, dtype=float)
        self.ground_z = float(start_enu[2])
        self.vel = np.zeros(3)
        self.vel_cmd = np.zeros(3)
        self.yaw = yaw_ned_rad
        self.armed = False
        self.custom_mode = 0 if autopilot == "ardupilot" else (3 << 16)  # STABILIZE / POSCTL
        self.takeoff_alt: float | None = None
        self.last_sp_t = -math.inf
        self.last_sp_wall = -math.inf  # time.monotonic() of that setpoint
        self.sp_count_before_offboard = 0
        self.t = 0.0
        self.ready_after_s = ready_after_s
        self.intervals: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self.next_hb = 0.0
        self.peer: tuple[str, int] | None = None
        self.silent_from_s = math.inf  # stop sending and answering from this vehicle time
        self.switch_mode_at_s: tuple[float, int] | None = None
        self.refuse: dict[int, int] = {}  # command -> MAV_RESULT to answer instead
        self.commands: list[tuple[float, int, tuple]] = []
        self.setpoints: list[tuple[float, int, int, tuple[float, float, float]]] = []
        self.manual_control: list = []
        self.events: list[tuple[float, str]] = []
        self.sock: socket.socket | None = None
        self.params: dict[str, float] = {"MAV_GCS_SYSID": 255.0, "SYSID_MYGCS": 255.0}
        self.timeout_param = "GUID_TIMEOUT" if autopilot == "ardupilot" else "COM_OF_LOSS_T"
        self.params[self.timeout_param] = 3.0 if autopilot == "ardupilot" else 1.0  # the autopilots' defaults
        self.real_params = {"GUID_TIMEOUT", "COM_OF_LOSS_T"}
        if autopilot == "px4":
            self.params["COM_OBL_RC_ACT"] = 0.0  # PX4's default (Position: Return without RC), INT32 bytewise
        # parameter faults: None; "silent" (PARAM_SET unanswered); "refuse" (answered with the unchanged
        # value); "lie" (echoes the new value, keeps the old one); "no-read" (PARAM_REQUEST_READ unanswered)
        # (both for the setpoint timeout parameter only)
        self.param_fault: str | None = None
        self.drop_param = {"PARAM_SET": 0, "PARAM_REQUEST_READ": 0}  # the next this many of each are lost
        self.param_sets: list[tuple[float, str, float, bool]] = []  # (t, name, value, armed) of each PARAM_SET

    # -- I/O --------------------------------------------------------------------------------
    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        s.bind(("127.0.0.1", self.port))
        s.setblocking(False)
        self.sock = s

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def send(self, msg) -> None:
        if self.peer is None or self.sock is None or self.t >= self.silent_from_s:
            return
        try:
            self.sock.sendto(msg.pack(self.mav), self.peer)
            self.mav.seq = (self.mav.seq + 1) % 256
        except OSError:
            pass

    def poll(self) -> None:
        while self.sock is not None:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if self.t >= self.silent_from_s:
                continue
            self.peer = addr
            for m in self.rx.parse_buffer(data) or []:
                self.handle(m)

    # -- behaviour --------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.t >= self.ready_after_s

    def in_offboard(self) -> bool:
        return self.custom_mode == (GUIDED if self.autopilot == "ardupilot" else PX4_OFFBOARD)

    def flying_setpoints(self) -> bool:
        """Armed in GUIDED / OFFBOARD with setpoints received, and still listening."""
        return self.armed and self.in_offboard() and self.last_sp_t > -math.inf and self.t < self.silent_from_s

    def ack(self, command: int, result: int) -> None:
        self.send(mavlink2.MAVLink_command_ack_message(command, result, 0, 0, 255, 190))

    def handle(self, m) -> None:
        t = m.get_type()
        if t == "COMMAND_LONG":
            if m.target_system not in (0, self.sysid):
                return
            p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            self.commands.append((self.t, m.command, p))
            if m.command in self.refuse:
                self.ack(m.command, self.refuse[m.command])
                return
            self.ack(m.command, self.command(m.command, p))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if m.target_system != self.sysid:
                return
            self.setpoints.append((self.t, m.coordinate_frame, m.type_mask, (m.vx, m.vy, m.vz)))
            ok_frames = (8, 9) if self.autopilot == "ardupilot" else (8,)
            if self.autopilot == "px4" and not self.in_offboard():
                self.sp_count_before_offboard += 1
                self.last_sp_t, self.last_sp_wall = self.t, time.monotonic()
                return
            if not self.in_offboard():
                return  # ArduCopter drops setpoints outside GUIDED silently
            if m.coordinate_frame not in ok_frames or m.type_mask != 1479:
                self.vel_cmd = np.zeros(3)
                return
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            north = c * m.vx - s * m.vy
            east = s * m.vx + c * m.vy
            self.vel_cmd = np.array([east, north, -m.vz])
            self.last_sp_t, self.last_sp_wall = self.t, time.monotonic()
            self.takeoff_alt = None
        elif t in ("PARAM_REQUEST_READ", "PARAM_SET") and m.target_system == self.sysid:
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if name == self.timeout_param and self.drop_param[t] > 0:
                self.drop_param[t] -= 1
                return
            if name not in self.params:
                return  # ArduPilot answers nothing for an unknown name
            fault = self.param_fault if name == self.timeout_param else None
            if t == "PARAM_SET":
                self.param_sets.append((self.t, name, float(m.param_value), self.armed))
                if fault == "silent":
                    return
                if fault == "lie":
                    self.send_param(name, float(m.param_value))
                    return
                if fault != "refuse":
                    self.params[name] = float(m.param_value)
            elif fault == "no-read":
                return
            self.send_param(name, self.params[name])
        elif t == "MANUAL_CONTROL":
            self.manual_control.append(m)

    def px4_int(self, name: str) -> int:
        """An INT32 parameter of the PX4 fake, stored as the wire carries it (bytewise in the float)."""
        return int(struct.unpack("<i", struct.pack("<f", self.params[name]))[0])

    def send_param(self, name: str, value: float) -> None:
        names = sorted(self.params)
        self.send(mavlink2.MAVLink_param_value_message(name.encode(), value, 9 if name in self.real_params else 6,
                                                       len(names), names.index(name)))

    def command(self, cmd: int, p: tuple) -> int:
        if cmd == 511:
            msg_id, interval_us = int(p[0]), p[1]
            if interval_us < 0:
                self.intervals.pop(msg_id, None)
            else:
                self.intervals[msg_id] = interval_us / 1e6
                self.next_due[msg_id] = self.t
            return 0
        if cmd == 176:
            if self.autopilot == "ardupilot":
                mode = int(p[1])
                if mode not in (0, 2, GUIDED, LOITER, LAND, 6):
                    return 4
                self.set_mode(mode)
                return 0
            main, sub = int(p[1]), int(p[2])
            mode = (main << 16) | (sub << 24)
            if mode == PX4_OFFBOARD and (self.t - self.last_sp_t > 0.5 or self.sp_count_before_offboard < 3):
                return 4  # PX4: needs setpoints streaming first
            self.set_mode(mode)
            return 0
        if cmd == 400:
            if p[0] == 1:
                if not self.ready or self.pos[2] > self.ground_z + 0.1:
                    return 4
                self.armed = True
                self.events.append((self.t, "armed"))
                self.next_hb = self.t
                return 0
            if self.pos[2] > self.ground_z + 0.1 and p[1] != 21196:
                return 4
            self.armed = False
            self.events.append((self.t, "disarmed"))
            return 0
        if cmd == 22:
            if not self.armed:
                return 4
            if self.autopilot == "ardupilot":
                if self.custom_mode != GUIDED:
                    return 4
                self.takeoff_alt = self.ground_z + p[6]
            else:
                self.takeoff_alt = p[6] - self.plane.alt0_m
                self.set_mode(PX4_AUTO_TAKEOFF)
            return 0
        return 3  # UNSUPPORTED

    def set_mode(self, mode: int) -> None:
        if mode != self.custom_mode:
            self.events.append((self.t, f"mode {mode}"))
        self.custom_mode = mode
        self.next_hb = self.t  # heartbeat at once after a mode change
        if not self.in_offboard():
            self.vel_cmd = np.zeros(3)

    def step(self, dt: float) -> None:
        self.t += dt
        if self.switch_mode_at_s is not None and self.t >= self.switch_mode_at_s[0]:
            self.set_mode(self.switch_mode_at_s[1])
            self.switch_mode_at_s = None
        target = np.zeros(3)
        land_modes = (LAND,) if self.autopilot == "ardupilot" else (PX4_AUTO_LAND,)
        if self.armed:
            if self.custom_mode in land_modes:
                target = np.array([0.0, 0.0, -0.7])
            elif self.takeoff_alt is not None:
                err = self.takeoff_alt - self.pos[2]
                target = np.array([0.0, 0.0, float(np.clip(1.5 * err, -1.5, 1.5))])
                if abs(err) < 0.1 and self.autopilot == "px4" and self.custom_mode == PX4_AUTO_TAKEOFF:
                    self.set_mode(PX4_AUTO_LOITER)
                    self.takeoff_alt = None
            elif self.in_offboard():
                timeout = self.params[self.timeout_param]
                target = self.vel_cmd if self.t - self.last_sp_t <= timeout else np.zeros(3)
                if self.autopilot == "px4" and self.t - self.last_sp_t > timeout:
                    # COM_OBL_RC_ACT 5 holds; anything else without RC flies home (NAV_RCL_ACT's default)
                    self.set_mode(PX4_AUTO_LOITER if self.px4_int("COM_OBL_RC_ACT") == 5 else PX4_AUTO_RTL)
        self.vel += (target - self.vel) * min(1.0, dt / 0.15)
        self.pos += self.vel * dt
        if self.pos[2] <= self.ground_z:
            self.pos[2] = self.ground_z
            self.vel[2] = max(self.vel[2], 0.0)
            if self.armed and self.custom_mode in land_modes:
                self.armed = False  # auto-disarm after landing
                self.events.append((self.t, "landed+disarmed"))
        self.telemetry()

    def on_ground(self) -> bool:
        return self.pos[2] <= self.ground_z + 0.05

    def telemetry(self) -> None:
        tb = int(self.t * 1000)
        if self.t >= self.next_hb:
            base = 1 | 16 | 64 | (128 if self.armed else 0)
            ap = 3 if self.autopilot == "ardupilot" else 12
            self.send(mavlink2.MAVLink_heartbeat_message(2, ap, base, self.custom_mode, 4 if self.armed else 3, 3))
            self.next_hb = self.t + 1.0
        for msg_id, interval in self.intervals.items():
            if self.t < self.next_due.get(msg_id, 0.0) or interval <= 0:
                continue
            self.next_due[msg_id] = self.next_due.get(msg_id, self.t) + interval
            if self.next_due[msg_id] < self.t:
                self.next_due[msg_id] = self.t + interval
            msg = self.make(msg_id, tb)
            if msg is not None:
                self.send(msg)

    def make(self, msg_id: int, tb: int):
        m = mavlink2
        if msg_id == m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.plane.to_geodetic(self.pos)
            v = self.vel
            return m.MAVLink_global_position_int_message(tb, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                         int(round(alt * 1000)),
                                                         int(round((self.pos[2] - self.ground_z) * 1000)),
                                                         int(v[1] * 100), int(v[0] * 100), int(-v[2] * 100), 0)
        if msg_id == m.MAVLINK_MSG_ID_ATTITUDE:
            return m.MAVLink_attitude_message(tb, 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0)
        if msg_id == m.MAVLINK_MSG_ID_SYS_STATUS:
            health = 0x10000000 if self.ready else 0
            return m.MAVLink_sys_status_message(0x10000000, 0x10000000, health, 0, 12000, 0, -1, 0, 0, 0, 0, 0, 0)
        if msg_id == m.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self.plane.to_geodetic(self.pos)
            return m.MAVLink_gps_raw_int_message(tb * 1000, 3 if self.ready else 1, int(lat * 1e7), int(lon * 1e7),
                                                 int(alt * 1000), 100, 100, 0, 0, 10)
        if msg_id == m.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            flags = (1 | 2 | 4 | 8 | 16 | 32 | 512) if self.ready else 1
            return m.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.1)
        if msg_id == m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return m.MAVLink_extended_sys_state_message(0, 1 if self.on_ground() else 2)
        if msg_id == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            d = self.pos - np.array([self.pos[0], self.pos[1], self.ground_z]) * 0  # local origin = (0,0,0)
            return m.MAVLink_local_position_ned_message(tb, d[1], d[0], -d[2], self.vel[1], self.vel[0], -self.vel[2])
        return None


class FakeFleet:
    """Several fake vehicles sharing one clock, stepped by an asyncio task."""

    def __init__(self, vehicles: list[FakeVehicle], speedup: float = 10.0, dt_s: float = 0.01) -> None:
        self.vehicles = vehicles
        self.speedup = speedup
        self.dt_s = dt_s
        self._task: asyncio.Task | None = None
        self.max_pair_m: float = math.inf

    async def __aenter__(self) -> FakeFleet:
        for v in self.vehicles:
            v.open()
        self._task = asyncio.create_task(self._run())
        return self

    async def __aexit__(self, *exc) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        for v in self.vehicles:
            v.close()

    #: at most this much fake time per turn of the loop: a ground station starved of CPU in the same event
    #: loop sees its vehicles' clock slow down (as with `formation sim --lockstep`) instead of jumping ahead
    #: past their setpoint timeouts, so what a test asserts does not depend on how busy the machine is
    MAX_CATCH_UP_S = 0.05
    #: and they wait for it, like `formation sim --lockstep`: while a vehicle flies streamed setpoints, the
    #: fleet's clock leads the newest of them by at most LEAD_S of fake time (well inside every setpoint
    #: timeout the tests use, >= 1 s), for at most WAIT_WALL_S of wall time, so that a ground station that
    #: yields to the loop many times a tick cannot be outrun by a busy machine; one that stopped streaming
    #: on purpose costs that wait once
    LEAD_S = 0.3
    WAIT_WALL_S = 1.0

    def _limit(self) -> float:
        """The fake time the fleet may run to before it waits for the ground station's next setpoint."""
        now = time.monotonic()
        return min((v.last_sp_t + self.LEAD_S for v in self.vehicles
                    if v.flying_setpoints() and now - v.last_sp_wall < self.WAIT_WALL_S), default=math.inf)

    async def _run(self) -> None:
        wall0 = time.monotonic()
        t = 0.0
        while True:
            target = (time.monotonic() - wall0) * self.speedup
            if target > t + self.MAX_CATCH_UP_S:  # behind: slow the fake clock down, do not jump
                wall0 += (target - t - self.MAX_CATCH_UP_S) / self.speedup
                target = t + self.MAX_CATCH_UP_S
            while t < target:
                for v in self.vehicles:
                    v.poll()
                if t >= self._limit():
                    break  # waiting for the ground station
                for v in self.vehicles:
                    v.step(self.dt_s)
                t += self.dt_s
                self._check_pairs()
            await asyncio.sleep(0.002)

    def _check_pairs(self) -> None:
        p = np.array([v.pos for v in self.vehicles])
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 1e9
        self.max_pair_m = min(self.max_pair_m, float(d.min()))


def fleet_for(scenario, base_port: int, autopilot: str = "ardupilot", yaws: list[float] | None = None,
              ready_after_s: float = 2.0) -> list[FakeVehicle]:
    o = scenario.origin
    plane = TangentPlane(o.latitude_deg, o.longitude_deg, o.altitude_m)
    ground = scenario.ground_positions()
    return [FakeVehicle(sid, base_port + k, ground[k], plane, autopilot,
                        (yaws[k] if yaws else 0.0), ready_after_s)
            for k, sid in enumerate(scenario.vehicles.system_ids)]


# ---------------------------------------------------------------------------------------------
# The fake against plain pymavlink


def test_fake_vehicle_streams_only_when_asked_and_rotates_heading_frame():
    from scenario import load_scenario

    sc = load_scenario("configs/scenario1.yaml")
    fv = fleet_for(sc, 26990, yaws=[math.pi / 2] * 5)[:1]

    async def main():
        async with FakeFleet(fv, speedup=20.0):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.settimeout(0.5)
            mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
            rx = mavlink2.MAVLink(None)

            def send(m):
                s.sendto(m.pack(mav), ("127.0.0.1", 26990))

            def drain(seconds):
                end = time.monotonic() + seconds
                got = []
                while time.monotonic() < end:
                    try:
                        data, _ = s.recvfrom(65536)
                    except TimeoutError:
                        continue
                    got += rx.parse_buffer(data) or []
                return got

            send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            got = await asyncio.to_thread(drain, 0.3)
            assert {m.get_type() for m in got} == {"HEARTBEAT"}
            send(mavlink2.MAVLink_command_long_message(1, 1, 511, 0, 33, 1e5, 0, 0, 0, 0, 0))
            send(mavlink2.MAVLink_command_long_message(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
            got = await asyncio.to_thread(drain, 0.3)
            acks = {m.command: m.result for m in got if m.get_type() == "COMMAND_ACK"}
            assert acks == {511: 0, 31000: 3}
            assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in got) > 5
            for cmd in ((176, 1, 4), (400, 1), (22, 0, 0, 0, 0, 0, 0, 3.0)):
                send(mavlink2.MAVLink_command_long_message(1, 1, cmd[0], 0, *(cmd[1:] + (0,) * (8 - len(cmd)))))
            await asyncio.sleep(0.4)
            assert fv[0].armed and fv[0].pos[2] > 2.0
            x0 = fv[0].pos.copy()
            for _ in range(20):  # forward 1 m/s with yaw 90 deg = east
                send(mavlink2.MAVLink_set_position_target_local_ned_message(0, 1, 1, 8, 1479, 0, 0, 0, 1.0, 0, 0,
                                                                            0, 0, 0, 0, 0))
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.1)
            d = fv[0].pos - x0
            assert d[0] > 0.5 and abs(d[1]) < 0.05
            s.close()

    asyncio.run(main())
