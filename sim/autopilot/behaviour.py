"""The flight behaviours both flavours share: arming, take-off, land, RTL, hold, sticks, setpoints.

Contract: :class:`FlightBehaviours` is a mixin of :class:`sim.autopilot.base.Autopilot`. It keeps
the flight state (``armed``, ``behaviour``, ``phase``, ``carrot``, ``setpoint``, ``manual``) and
drives the vehicle model only through :class:`sim.fleet.Fleet` modes and targets (world NED). The
flavours (:mod:`sim.autopilot.ardupilot`, :mod:`sim.autopilot.px4`) call these building blocks from
their mode logic (``_tick_mode``, ``set_mode``) and fill in the hooks that raise
``NotImplementedError`` here (limits, profiles, mode rules).

A mixin rather than an owned object because this *is* the autopilot's flight state: the flavours
read and write it from their mode logic and command handlers (``self.behaviour``, ``self.setpoint``,
``self.carrot_yaw``...), override its hooks (``arming_refusal``, ``on_landed``, ``follow_course``...)
and the tests drive it on the autopilot (``ap.use_setpoint``, ``ap.start_takeoff``); an owned
object would need all of that forwarded. The narrow parts are owned objects: :class:`Carrot` here,
:class:`sim.autopilot.land_detector.LandDetector` and :class:`sim.autopilot.battery.Battery`.

The flight behaviours drive the position controller with a "carrot": a position target moved at
the commanded speed with velocity feed-forward, never more than ``CARROT_LEAD_M`` ahead of the
vehicle. Stick input, takeoff, landing and return-to-launch are all carrots, so stopping the
carrot is a position hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, TypedDict, Unpack

from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.common import (
    POSITION_KINDS,
    RATE_KINDS,
    Behaviour,
    EventDetail,
    Phase,
    Setpoint,
    SetpointKind,
    VehicleState,
    finite,
    wrap_pi,
    yaw_to_ned,
)
from sim.fleet import Fleet, Mode
from sim.params_mav import ParamTable

CARROT_LEAD_M = 3.0  # the carrot waits when it gets this far ahead of the vehicle
MANUAL_ACCEL_M_S2 = 2.5  # stick commands ramp at this rate
CARROT_DECEL_M_S2 = 1.0  # the carrot brakes into its goal at this rate (no overshoot on arrival)
ABSURD_POSITION_M = 10_000.0  # setpoints further than this from home are refused
ABSURD_SPEED_M_S = 50.0
ABSURD_ACCEL_M_S2 = 50.0
ABSURD_YAW_RATE_RAD_S = 20.0
AUTO_YAW_RATE_RAD_S = math.radians(60.0)  # how fast the nose turns into the direction of travel

# SET_POSITION_TARGET type_mask bits (POSITION_TARGET_TYPEMASK)
TM_POS = 0b111
TM_VEL = 0b111 << 3
TM_ACC = 0b111 << 6
TM_FORCE = 1 << 9
TM_YAW = 1 << 10
TM_YAW_RATE = 1 << 11



class FleetTargets(TypedDict, total=False):
    """The keywords of ``Fleet.set_target`` (``None`` leaves a target unchanged)."""

    pos_ned: list[float] | None
    vel_ned: list[float] | None
    acc_ned: list[float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    roll_rad: float | None
    pitch_rad: float | None
    climb_rate_m_s: float | None
    thrust_frac: float | None


Sticks = tuple[float, float, float, float]  # x, y, throttle 0..1, r (normalized)


@dataclass
class Carrot:
    """A moving position target: ``pos`` walks to ``goal`` at ``speed`` m/s (per axis group)."""

    pos: list[float]
    goal: list[float]
    speed_xy: float
    speed_z: float

    def advance(self, dt: float, vehicle_pos: list[float]) -> list[float]:
        """Move towards the goal; return the velocity feed-forward (NED)."""
        ff = [0.0, 0.0, 0.0]
        lead = math.dist(self.pos, vehicle_pos)
        if lead > CARROT_LEAD_M:
            return ff
        dx, dy = self.goal[0] - self.pos[0], self.goal[1] - self.pos[1]
        dxy = math.hypot(dx, dy)
        if dxy > 1e-9:
            v = min(self.speed_xy, math.sqrt(2.0 * CARROT_DECEL_M_S2 * dxy))  # slow down to stop on the goal
            step = min(v * dt, dxy)
            self.pos[0] += dx / dxy * step
            self.pos[1] += dy / dxy * step
            if step < dxy:
                ff[0], ff[1] = dx / dxy * v, dy / dxy * v
        dz = self.goal[2] - self.pos[2]
        if abs(dz) > 1e-9:
            v = min(self.speed_z, math.sqrt(2.0 * CARROT_DECEL_M_S2 * abs(dz)))
            step = min(v * dt, abs(dz))
            self.pos[2] += math.copysign(step, dz)
            if step < abs(dz):
                ff[2] = math.copysign(v, dz)
        return ff

    @property
    def arrived(self) -> bool:
        return self.pos == self.goal or math.dist(self.pos, self.goal) < 1e-6


class FlightBehaviours:
    """The flight half of :class:`sim.autopilot.base.Autopilot` (a mixin; see the module docstring)."""

    # what the behaviours read from the autopilot
    index: int
    fleet: Fleet
    params: ParamTable
    home_ned: list[float]
    home_geo: list[float]
    t: float
    state: VehicleState | None
    in_air: bool
    mode: int
    ready_delay_s: float
    counters: dict[str, int]

    if TYPE_CHECKING:  # and calls (the autopilot and its telemetry provide them)
        @property
        def sysid(self) -> int: ...
        def event(self, kind: str, detail: EventDetail = None) -> None: ...
        def refuse(self, kind: str, text: str, severity: int = ...) -> None: ...
        def heartbeat_now(self) -> None: ...
        def _geo(self, pos_ned: list[float]) -> tuple[int, int, int, int]: ...
        def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> list[float]: ...

    # refusal texts and the arming refusal's ACK result (the flavours set their autopilot's wording)
    REFUSED_RESULT: ClassVar[int] = m2.MAV_RESULT_FAILED
    DISARM_IN_AIR_TEXT: ClassVar[str] = "Disarm refused: vehicle in the air (force with 21196)"
    TEXT_NOT_READY: ClassVar[str] = "PreArm: EKF not ready, waiting for position"
    TEXT_NOT_LANDED: ClassVar[str] = "Arm: vehicle not landed"
    TEXT_NOT_LEVEL: ClassVar[str] = "Arm: vehicle not level"

    def _init_behaviour(self) -> None:
        self.armed = False
        self.arm_time = -1.0
        self.landed_time = -1.0
        self.behaviour = Behaviour.GROUND
        self.carrot: Carrot | None = None
        self.carrot_yaw: float | None = None
        self.phase = Phase.NONE  # sub-state of takeoff / land / rtl / goto
        self.phase_t = 0.0
        self.setpoint: Setpoint | None = None
        self.manual: Sticks | None = None  # the latest MANUAL_CONTROL, normalized
        self.manual_t = -1e9
        self._man_vel = [0.0, 0.0, 0.0]
        self.rc_sticks: Sticks | None = None  # a pilot's RC (mode faults)
        self._last_refusal_text_t = -1e9
        self._fleet_mode: Mode | None = None
        self._fleet_targets: dict[str, object] | None = None

    # ------------------------------------------------------------------ flavour hooks
    def land_speed_m_s(self, height_m: float) -> float:
        raise NotImplementedError

    def rtl_profile(self) -> tuple[float, float, float, float]:
        """(return height m, climb m/s, horizontal speed m/s, hover before landing s)."""
        raise NotImplementedError

    def manual_limits(self) -> tuple[float, float, float, float, float]:
        """(max speed m/s, climb m/s, descent m/s, yaw rate rad/s, max tilt rad)."""
        raise NotImplementedError

    def set_mode(self, mode: int) -> str | None:
        """Switch to custom_mode ``mode``; returns the refusal text or None."""
        raise NotImplementedError

    def mode_name(self, mode: int) -> str:
        return str(mode)

    def mode_number(self, name: str) -> int | None:
        """custom_mode of a mode name (None: no such mode here)."""
        return None

    def mode_arming_refusal(self) -> str | None:
        return None

    def follow_course(self) -> bool:
        """Turn the nose into the direction of travel when a setpoint leaves yaw free."""
        return False

    def gcs_sysid(self) -> int:
        return 255

    def on_armed(self) -> None:
        pass

    def on_landed(self) -> None:
        pass

    def on_takeoff_complete(self) -> None:
        pass

    # ------------------------------------------------------------------ fleet helpers
    def _fleet(self, mode: Mode, **targets: Unpack[FleetTargets]) -> None:
        # a hovering vehicle asks for the same targets every tick: skip the identical writes
        if targets and (targets != self._fleet_targets or mode != self._fleet_mode):
            self.fleet.set_target(self.index, **targets)
            self._fleet_targets = {k: list(v) if isinstance(v, list) else v for k, v in targets.items()}
        if mode != self._fleet_mode:
            self.fleet.set_mode(self.index, mode)
            self._fleet_mode = mode

    def _fleet_hold(self) -> None:
        self.fleet.hold(self.index)
        self._fleet_mode = Mode.POSITION
        self._fleet_targets = None

    @property
    def pos(self) -> list[float]:
        assert self.state is not None
        return self.state.pos

    @property
    def yaw(self) -> float:
        assert self.state is not None
        return self.state.euler[2]

    def height_m(self) -> float:
        """Height above home (positive up)."""
        return self.home_ned[2] - self.pos[2]

    # ------------------------------------------------------------------ ground, hold, carrot
    def go_ground(self) -> None:
        self.behaviour = Behaviour.GROUND
        self.carrot = None
        self._apply_ground()

    def _apply_ground(self) -> None:
        self._fleet(Mode.IDLE if self.armed else Mode.OFF)

    def go_hold(self) -> None:
        """Brake to a stop and hold position and heading (a real autopilot's loiter/hold)."""
        self.carrot = None
        self.setpoint = None
        if not self.in_air:
            self.go_ground()
            return
        self.behaviour = Behaviour.HOLD
        self._fleet_hold()

    def go_carrot(self, goal: list[float], speed_xy: float, speed_z: float, phase: Phase,
                  start: list[float] | None = None) -> None:
        start = list(start if start is not None else self.pos)
        self.carrot = Carrot(start, list(goal), speed_xy, speed_z)
        self.carrot_yaw = self.yaw
        self.behaviour = Behaviour.CARROT
        self.phase = phase
        self.phase_t = self.t

    def _run_carrot(self, dt: float) -> None:
        c = self.carrot
        assert c is not None
        ff = c.advance(dt, self.pos)
        self._fleet(Mode.POSITION, pos_ned=c.pos, vel_ned=ff, yaw_rad=self.carrot_yaw)

    # ------------------------------------------------------------------ arming
    def cmd_arm(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        force = abs(p[1] - 21196.0) < 0.5
        if p[0] >= 0.5:
            if self.armed:
                return m2.MAV_RESULT_ACCEPTED
            reason = None if force else self.arming_refusal()
            if reason is not None:
                self.refuse("arm", reason, m2.MAV_SEVERITY_CRITICAL)
                return self.REFUSED_RESULT
            self.arm()
            return m2.MAV_RESULT_ACCEPTED
        if not self.armed:
            return m2.MAV_RESULT_ACCEPTED
        if self.in_air and not force:
            self.refuse("disarm", self.DISARM_IN_AIR_TEXT)
            return self.REFUSED_RESULT
        self.disarm("command" if not force else "forced")
        return m2.MAV_RESULT_ACCEPTED

    def arming_refusal(self) -> str | None:
        """Why arming is unsafe now (None: it is safe)."""
        s = self.state
        if s is None or self.t < self.ready_delay_s:
            return self.TEXT_NOT_READY
        if not s.landed or self.in_air:
            return self.TEXT_NOT_LANDED
        if max(abs(s.euler[0]), abs(s.euler[1])) > math.radians(25.0):
            return self.TEXT_NOT_LEVEL
        return self.mode_arming_refusal()

    def arm(self) -> None:
        self.armed = True
        self.arm_time = self.t
        self.landed_time = -1.0
        self.heartbeat_now()
        self.event("armed", {"mode": self.mode_name(self.mode)})
        if self.behaviour == Behaviour.GROUND:
            self._apply_ground()
        self.on_armed()

    def disarm(self, why: str) -> None:
        self.armed = False
        self.setpoint = None
        self.carrot = None
        self.behaviour = Behaviour.GROUND
        self._fleet(Mode.OFF)
        self.heartbeat_now()
        self.event("disarmed", {"reason": why, "in_air": self.in_air})

    def _auto_disarm(self, before_takeoff_s: float, after_landing_s: float) -> None:
        if not self.armed or self.in_air or self.behaviour != Behaviour.GROUND:
            return
        if self.landed_time >= self.arm_time:
            delay, since, why = after_landing_s, self.landed_time, "auto: landed"
        else:
            delay, since, why = before_takeoff_s, self.arm_time, "auto: no takeoff"
        if delay > 0 and self.t - since >= delay:
            self.disarm(why)

    # ------------------------------------------------------------------ take-off, land, RTL, go-to
    def start_takeoff(self, height_above_ground_m: float, climb_m_s: float) -> None:
        p = self.pos
        goal = [p[0], p[1], p[2] - height_above_ground_m] if not self.in_air else \
            [p[0], p[1], self.home_ned[2] - height_above_ground_m]
        self.setpoint = None
        self.go_carrot(goal, 0.0, climb_m_s, Phase.TAKEOFF)
        self.event("takeoff", {"height_m": round(height_above_ground_m, 3)})

    def start_land(self) -> None:
        if not self.in_air:
            self.go_ground()
            return
        p = self.pos
        goal = [p[0], p[1], self.fleet.ground_down_m + 1.0]  # below the floor: keeps pressing on touchdown
        self.setpoint = None
        self.go_carrot(goal, 0.0, self.land_speed_m_s(self.height_m()), Phase.LAND)
        assert self.carrot is not None
        self.carrot.pos = list(p)

    def start_rtl(self) -> None:
        if not self.in_air:
            self.go_ground()
            return
        alt, climb, _, _ = self.rtl_profile()
        p = self.pos
        z = min(p[2], self.home_ned[2] - alt)
        self.setpoint = None
        self.go_carrot([p[0], p[1], z], 0.0, climb, Phase.RTL_CLIMB)

    def _tick_carrot(self, dt: float) -> None:
        c = self.carrot
        assert c is not None
        ph = self.phase
        if ph is Phase.LAND:
            c.speed_z = self.land_speed_m_s(self.height_m())
        self._run_carrot(dt)
        if ph is Phase.TAKEOFF:
            if c.arrived and abs(self.pos[2] - c.goal[2]) < 0.1:
                self.phase = Phase.HOVER
                self.event("takeoff_complete", {"height_m": round(self.height_m(), 3)})
                self.on_takeoff_complete()
        elif ph is Phase.RTL_CLIMB and c.arrived:
            _, _, speed, _ = self.rtl_profile()
            c.goal = [self.home_ned[0], self.home_ned[1], c.goal[2]]
            c.speed_xy = speed
            self.phase, self.phase_t = Phase.RTL_RETURN, self.t
        elif ph is Phase.RTL_RETURN and c.arrived:
            self.phase, self.phase_t = Phase.RTL_LOITER, self.t
        elif ph is Phase.RTL_LOITER and self.t - self.phase_t >= self.rtl_profile()[3]:
            self.start_land()

    def reposition_goal(self, p: list[float], frame: int | None,
                        relative_alt_default: bool) -> list[float] | None:
        """World-NED goal of a DO_REPOSITION (None: not finite). NaN lat/lon/alt keep the current value.

        COMMAND_INT carries lat/lon as 1e7 integers and names its frame; COMMAND_LONG carries degrees
        and its altitude is relative to home when ``relative_alt_default`` (ArduPilot) else AMSL (PX4).
        """
        here = self.pos
        lat, lon, alt = p[4], p[5], p[6]
        if frame is not None:
            lat, lon = lat * 1e-7, lon * 1e-7
            relative = frame in (m2.MAV_FRAME_GLOBAL_RELATIVE_ALT, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        else:
            relative = relative_alt_default
        cur_lat, cur_lon, cur_alt, cur_rel = self._geo(here)
        lat = cur_lat * 1e-7 if math.isnan(lat) else lat
        lon = cur_lon * 1e-7 if math.isnan(lon) else lon
        if math.isnan(alt):
            alt_amsl = cur_alt / 1000.0
        else:
            alt_amsl = alt + self.home_geo[2] if relative else alt
        if not finite(lat, lon, alt_amsl) or abs(lat) > 90 or abs(lon) > 180:
            return None
        goal = self.geodetic_to_ned(lat, lon, alt_amsl)
        if math.dist(goal, self.home_ned) > ABSURD_POSITION_M:
            return None
        return goal

    # ------------------------------------------------------------------ stick input
    def on_MANUAL_CONTROL(self, msg: m2.MAVLink_manual_control_message, src: tuple[int, int]) -> None:
        if msg.target != self.sysid or src[0] != self.gcs_sysid():
            self.counters["manual_dropped"] += 1
            return
        if not finite(msg.x, msg.y, msg.z, msg.r):
            self.counters["manual_dropped"] += 1
            return
        self.accept_manual(msg.x, msg.y, msg.z, msg.r)

    def accept_manual(self, x: float, y: float, z: float, r: float) -> None:
        clip = lambda v: max(-1.0, min(1.0, v / 1000.0))  # noqa: E731
        self.manual = (clip(x), clip(y), max(0.0, min(1.0, z / 1000.0)), clip(r))
        self.manual_t = self.t

    def sticks(self) -> Sticks:
        """(x, y, throttle 0..1, r); with no pilot input: centred sticks, throttle low (as SITL's RC),
        or the RC of a pilot who took over (``rc_sticks``, set by a scripted mode fault)."""
        if self.manual is not None:
            return self.manual
        return self.rc_sticks if self.rc_sticks is not None else (0.0, 0.0, 0.0, 0.0)

    def pilot_set_mode(self, name: str) -> str | None:
        """A pilot flips the mode switch on an RC transmitter, sticks centred (throttle mid):
        the autopilot's own mode rules apply; returns the refusal text or None."""
        mode = self.mode_number(name)
        if mode is None:
            return f"unknown mode {name}"
        self.rc_sticks = (0.0, 0.0, 0.5, 0.0)
        why = self.set_mode(mode)
        if why is None:
            self.heartbeat_now()
        return why

    def climb_from_throttle(self, thr: float, up_m_s: float, down_m_s: float) -> float:
        d = thr - 0.5
        dz = 0.1
        if abs(d) <= dz:
            return 0.0
        k = (abs(d) - dz) / (0.5 - dz)
        return k * (up_m_s if d > 0 else -down_m_s)

    def _tick_manual_vel(self, dt: float) -> None:
        x, y, thr, r = self.sticks()
        vmax, up, down, yaw_rate, _ = self.manual_limits()
        climb = self.climb_from_throttle(thr, up, down)
        if not self.armed:
            self.go_ground()
            return
        if not self.in_air and climb <= 0.0:
            if self.behaviour != Behaviour.GROUND:
                self.go_ground()
            return
        if self.behaviour != Behaviour.MANUAL_VEL or self.carrot is None:
            self.behaviour = Behaviour.MANUAL_VEL
            self.carrot = Carrot(list(self.pos), list(self.pos), 0.0, 0.0)
            self.carrot_yaw = self.yaw
            self._man_vel = [0.0, 0.0, 0.0]
        dead = lambda v: 0.0 if abs(v) < 0.05 else v  # noqa: E731
        assert self.carrot_yaw is not None
        vn, ve = yaw_to_ned(dead(x) * vmax, dead(y) * vmax, self.carrot_yaw)
        # shape the stick command with an acceleration limit (as ArduCopter's LOIT_ACC_MAX does), so the
        # carrot never runs far ahead of a vehicle that cannot accelerate faster
        step = MANUAL_ACCEL_M_S2 * dt
        mv = self._man_vel
        for k, want in enumerate((vn, ve, -climb)):
            mv[k] += max(-step, min(step, want - mv[k]))
        ff = list(mv)
        c = self.carrot
        new = [c.pos[k] + ff[k] * dt for k in range(3)]
        if math.dist(new, self.pos) <= CARROT_LEAD_M:
            c.pos = new
        else:
            ff = [0.0, 0.0, 0.0]
        self.carrot_yaw = wrap_pi(self.carrot_yaw + dead(r) * yaw_rate * dt)
        self._fleet(Mode.POSITION, pos_ned=c.pos, vel_ned=ff, yaw_rad=self.carrot_yaw)

    def _tick_manual_att(self, dt: float, direct_thrust: bool) -> None:
        x, y, thr, r = self.sticks()
        _, up, down, yaw_rate, tilt = self.manual_limits()
        if not self.armed:
            self.go_ground()
            return
        if direct_thrust:
            hover = self.fleet.params.weight_n / self.fleet.params.max_thrust_n
            frac = thr / 0.5 * hover if thr <= 0.5 else hover + (thr - 0.5) / 0.5 * (1.0 - hover)
            lifting = thr > 0.05
            targets: FleetTargets = {"thrust_frac": min(1.0, frac)}
        else:
            climb = self.climb_from_throttle(thr, up, down)
            lifting = climb > 0.0
            targets = {"climb_rate_m_s": climb}
        if not self.in_air and not lifting:
            if self.behaviour != Behaviour.GROUND:
                self.go_ground()
            return
        self.behaviour = Behaviour.MANUAL_ATT
        self.carrot = None
        targets["roll_rad"], targets["pitch_rad"] = y * tilt, -x * tilt
        targets["yaw_rate_rad_s"] = r * yaw_rate
        self._fleet(Mode.ATTITUDE, **targets)

    # ------------------------------------------------------------------ guided / offboard setpoints
    def _tick_setpoint(self, dt: float) -> None:
        sp = self.setpoint
        assert sp is not None
        yaw_kw: FleetTargets  # the heading target, then the setpoint's own
        if sp.yaw is not None:
            yaw_kw = {"yaw_rad": sp.yaw}
        elif sp.yaw_rate is not None:
            yaw_kw = {"yaw_rate_rad_s": sp.yaw_rate}
        else:
            desired = None
            if self.follow_course():
                if sp.kind in RATE_KINDS and sp.vel is not None and math.hypot(sp.vel[0], sp.vel[1]) > 0.5:
                    desired = math.atan2(sp.vel[1], sp.vel[0])
                elif sp.pos is not None:
                    dn, de = sp.pos[0] - self.pos[0], sp.pos[1] - self.pos[1]
                    if math.hypot(dn, de) > 2.0:
                        desired = math.atan2(de, dn)
            if self.carrot_yaw is None:
                self.carrot_yaw = self.yaw
            if desired is not None:
                err = wrap_pi(desired - self.carrot_yaw)
                step = AUTO_YAW_RATE_RAD_S * dt
                self.carrot_yaw = wrap_pi(self.carrot_yaw + max(-step, min(step, err)))
            yaw_kw = {"yaw_rad": self.carrot_yaw}
        kind = sp.kind
        if kind in POSITION_KINDS:
            yaw_kw["pos_ned"], yaw_kw["vel_ned"] = sp.pos, sp.vel or [0.0, 0.0, 0.0]
            self._fleet(Mode.POSITION, **yaw_kw)
        elif kind == SetpointKind.VEL:
            yaw_kw["vel_ned"] = sp.vel
            self._fleet(Mode.VELOCITY, **yaw_kw)
        else:
            yaw_kw["acc_ned"] = sp.acc
            self._fleet(Mode.ACCELERATION, **yaw_kw)

    def use_setpoint(self, sp: Setpoint) -> None:
        if self.setpoint is None or self.behaviour != Behaviour.SETPOINT:
            self.carrot_yaw = self.yaw
        self.setpoint = sp
        self.behaviour = Behaviour.SETPOINT
        self.carrot = None
        self.phase = Phase.NONE

    def decode_mask(self, mask: int) -> tuple[bool, bool, bool, bool, bool, bool]:
        """(use pos, use vel, use acc, use yaw, use yaw rate, force) of a type_mask."""
        use_pos = (mask & TM_POS) != TM_POS
        use_vel = (mask & TM_VEL) != TM_VEL
        use_acc = (mask & TM_ACC) != TM_ACC
        return (use_pos, use_vel, use_acc, not (mask & TM_YAW), not (mask & TM_YAW_RATE), bool(mask & TM_FORCE))

    def _refuse_setpoint(self, why: str) -> None:
        self.counters["setpoints_refused"] += 1
        # a refused stream would flood the link and the events file: one text + event a second at most
        # (the counter has them all)
        if self.t - self._last_refusal_text_t >= 1.0:
            self._last_refusal_text_t = self.t
            self.refuse("setpoint", f"Setpoint refused: {why}")

    def _check_setpoint(self, pos: list[float] | None, vel: list[float] | None, acc: list[float] | None,
                        yaw: float | None, yaw_rate: float | None) -> str | None:
        for label, v in (("position", pos), ("velocity", vel), ("acceleration", acc)):
            if v is not None and not finite(*v):
                return f"non-finite {label}"
        for label, w in (("yaw", yaw), ("yaw rate", yaw_rate)):
            if w is not None and not math.isfinite(w):
                return f"non-finite {label}"
        if pos is not None and math.dist(pos, self.home_ned) > ABSURD_POSITION_M:
            return f"position more than {ABSURD_POSITION_M:.0f} m from home"
        if vel is not None and math.hypot(*vel) > ABSURD_SPEED_M_S:
            return f"speed above {ABSURD_SPEED_M_S:.0f} m/s"
        if acc is not None and math.hypot(*acc) > ABSURD_ACCEL_M_S2:
            return f"acceleration above {ABSURD_ACCEL_M_S2:.0f} m/s^2"
        if yaw_rate is not None and abs(yaw_rate) > ABSURD_YAW_RATE_RAD_S:
            return f"yaw rate above {ABSURD_YAW_RATE_RAD_S:.0f} rad/s"
        return None
