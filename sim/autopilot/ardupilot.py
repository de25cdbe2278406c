"""ArduCopter emulation: modes, arming, GUIDED setpoints, failsafe timers (ArduCopter 4.5 behaviour).

Modes (custom_mode): STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16 (flown
like LOITER), BRAKE 17 (hold). AUTO 3 is refused: the simulator keeps no missions (MISSION_COUNT 0),
and ArduCopter refuses AUTO without a mission. Other mode numbers are refused.

Without MANUAL_CONTROL the sticks are centred with the throttle low, like SITL's RC: LOITER and
ALT_HOLD descend and land, STABILIZE has no thrust. In GUIDED the pilot's x/y are ignored but the
yaw stick turns the vehicle. MANUAL_CONTROL with z < 0 is dropped whole. MANUAL_CONTROL is accepted only from the
MAV_GCS_SYSID sender, addressed to this vehicle, and goes stale after RC_OVERRIDE_TIME.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.base import Autopilot
from sim.autopilot.common import RATE_KINDS, Behaviour, Phase, Setpoint, SetpointKind, wrap_pi, yaw_to_ned

STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE = 0, 2, 3, 4, 5, 6, 9, 16, 17
MODE_NAMES = {STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER",
              RTL: "RTL", LAND: "LAND", POSHOLD: "POSHOLD", BRAKE: "BRAKE"}
MODE_NUMBERS = {v: k for k, v in MODE_NAMES.items()}
POSITION_MODES = {GUIDED, LOITER, RTL, POSHOLD, BRAKE}
GUIDED_FLAG_MODES = {AUTO, GUIDED, LOITER, RTL, POSHOLD, BRAKE}  # ArduCopter sets MAV_MODE_FLAG_GUIDED_ENABLED
LOCAL_FRAMES = {m2.MAV_FRAME_LOCAL_NED, m2.MAV_FRAME_LOCAL_OFFSET_NED, m2.MAV_FRAME_BODY_NED,
                m2.MAV_FRAME_BODY_OFFSET_NED}
GLOBAL_AMSL_FRAMES = {m2.MAV_FRAME_GLOBAL, m2.MAV_FRAME_GLOBAL_INT}
GLOBAL_REL_FRAMES = {m2.MAV_FRAME_GLOBAL_RELATIVE_ALT, m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
GUIDED_FLYING = frozenset({Behaviour.HOLD, Behaviour.SETPOINT, Behaviour.CARROT})  # the pilot's yaw stick works


class ArduCopter(Autopilot):
    MAV_AUTOPILOT = m2.MAV_AUTOPILOT_ARDUPILOTMEGA
    NAME = "ardupilot"
    LAND_DETECT_S = 1.0
    FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255  # 4.5.0 official
    CAPABILITIES = (m2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | m2.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | m2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
    REFUSED_RESULT = m2.MAV_RESULT_FAILED
    TEXT_NOT_READY = "PreArm: Need Position Estimate"
    TEXT_NOT_LANDED = "Arm: Vehicle not landed"
    TEXT_NOT_LEVEL = "PreArm: Leaning"
    DISARM_IN_AIR_TEXT = "Disarm: vehicle in the air (force with 21196)"

    def _init_mode(self) -> None:
        self.mode = STABILIZE

    def mode_name(self, mode: int) -> str:
        return MODE_NAMES.get(mode, str(mode))

    def mode_number(self, name: str) -> int | None:
        return MODE_NUMBERS.get(name.upper())

    def gcs_sysid(self) -> int:
        return int(self.params.get("MAV_GCS_SYSID"))

    def on_MANUAL_CONTROL(self, msg: m2.MAVLink_manual_control_message, src: tuple[int, int]) -> None:
        if msg.z < 0:
            return  # ArduCopter drops the whole packet when z (throttle) is negative
        super().on_MANUAL_CONTROL(msg, src)

    def on_param_changed(self, name: str) -> None:
        if name in ("SYSID_THISMAV", "MAV_SYSID"):
            self.set_sysid(int(self.params.get("MAV_SYSID")))

    def heartbeat_fields(self) -> tuple[int, int, int]:
        base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m2.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | m2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in GUIDED_FLAG_MODES:
            base |= m2.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= m2.MAV_MODE_FLAG_SAFETY_ARMED
        status = m2.MAV_STATE_ACTIVE if self.in_air else m2.MAV_STATE_STANDBY
        return base, self.mode, status

    # ------------------------------------------------------------------ limits
    def land_speed_m_s(self, height_m: float) -> float:
        p = self.params.get
        if height_m > p("LAND_ALT_LOW") / 100.0:
            high = p("LAND_SPEED_HIGH") or p("WPNAV_SPEED_DN")
            return high / 100.0
        return p("LAND_SPEED") / 100.0

    def rtl_profile(self) -> tuple[float, float, float, float]:
        p = self.params.get
        speed = p("RTL_SPEED") or p("WPNAV_SPEED")
        return p("RTL_ALT") / 100.0, p("WPNAV_SPEED_UP") / 100.0, speed / 100.0, p("RTL_LOIT_TIME") / 1000.0

    def manual_limits(self) -> tuple[float, float, float, float, float]:
        p = self.params.get
        up = p("PILOT_SPEED_UP") / 100.0
        down = (p("PILOT_SPEED_DN") or p("PILOT_SPEED_UP")) / 100.0
        return (p("LOIT_SPEED") / 100.0, up, down, math.radians(p("PILOT_Y_RATE")),
                math.radians(p("ANGLE_MAX") / 100.0))

    def follow_course(self) -> bool:
        return int(self.params.get("WP_YAW_BEHAVIOR")) != 0

    # ------------------------------------------------------------------ arming
    def arming_refusal(self) -> str | None:
        if int(self.params.get("ARMING_CHECK")) == 0:
            s = self.state
            if s is not None and (self.in_air or not s.landed):
                return self.TEXT_NOT_LANDED  # even with checks off: arming a falling vehicle is not a pre-arm matter
            return None
        return super().arming_refusal()

    def mode_arming_refusal(self) -> str | None:
        if self.mode in (RTL, LAND, AUTO):
            return "Arm: Mode not armable"
        if self.mode == STABILIZE and self.manual is not None and self.sticks()[2] > 0.05:
            return "Arm: Throttle too high"
        return None

    def on_landed(self) -> None:
        if self.mode in (LAND, RTL) and self.armed:
            self.disarm("land complete")
        self.go_ground()

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int) -> str | None:
        """Switch mode; returns the refusal text or None."""
        if mode not in MODE_NAMES:
            return f"Flight mode change failed: unknown mode {mode}"
        if mode == AUTO:
            return "Flight mode change failed: AUTO needs a mission (none stored)"
        if mode in POSITION_MODES and self.t < self.ready_delay_s:
            return f"Flight mode change failed: {MODE_NAMES[mode]} requires position"
        if mode == self.mode:
            return None
        old = self.mode
        self.mode = mode
        self.setpoint = None
        self.phase = Phase.NONE
        if mode == GUIDED or mode == BRAKE:
            self.go_hold()
        elif mode == RTL:
            self.start_rtl()
        elif mode == LAND:
            self.start_land()
        else:
            self.behaviour = Behaviour.MANUAL
            self.carrot = None
            if not self.in_air:
                self.go_ground()
        self.heartbeat_now()
        self.event("mode", {"from": MODE_NAMES.get(old, str(old)), "to": MODE_NAMES[mode]})
        return None

    def _mode_cmd(self, base_mode: float, custom: float, src: tuple[int, int], command: int) -> None:
        if not (math.isfinite(base_mode) and math.isfinite(custom)
                and int(base_mode) & m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            self.refuse("mode", "Set mode: only custom modes (base_mode bit 1) are supported")
            self.ack(command, m2.MAV_RESULT_UNSUPPORTED, src)
            return
        why = self.set_mode(int(custom))
        if why is not None:
            self.refuse("mode", why)
            self.ack(command, m2.MAV_RESULT_FAILED, src)
            return
        self.ack(command, m2.MAV_RESULT_ACCEPTED, src)

    def cmd_do_set_mode(self, p: list[float], src: tuple[int, int], frame: int | None) -> None:
        self._mode_cmd(p[0], p[1], src, m2.MAV_CMD_DO_SET_MODE)

    def on_SET_MODE(self, msg: m2.MAVLink_set_mode_message, src: tuple[int, int]) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self._mode_cmd(msg.base_mode, msg.custom_mode, src, m2.MAVLINK_MSG_ID_SET_MODE)

    def cmd_takeoff(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        """``GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF`` (ArduCopter/GCS_Mavlink.cpp): COMMAND_INT in a
        frame other than GLOBAL_RELATIVE_ALT is DENIED; every refusal of ``Mode::do_user_takeoff``
        (takeoff.cpp: not armed, not landed, the mode cannot take off, the altitude not above the
        vehicle) is FAILED. (ArduCopter also takes off in LOITER, POSHOLD and ALT_HOLD; here only
        GUIDED does.)"""
        if frame is not None and frame != m2.MAV_FRAME_GLOBAL_RELATIVE_ALT:
            self.refuse("takeoff", f"Takeoff refused: frame {frame} (use 3, GLOBAL_RELATIVE_ALT)")
            return m2.MAV_RESULT_DENIED
        alt = p[6]
        if not math.isfinite(alt) or alt <= 0.0 or alt > 1000.0:
            self.refuse("takeoff", f"Takeoff refused: altitude {alt} m must be in (0, 1000]")
            return m2.MAV_RESULT_FAILED
        if self.mode != GUIDED:
            self.refuse("takeoff", "Takeoff refused: not in GUIDED")
            return m2.MAV_RESULT_FAILED
        if not self.armed:
            self.refuse("takeoff", "Takeoff refused: not armed")
            return m2.MAV_RESULT_FAILED
        if self.in_air:
            self.refuse("takeoff", "Takeoff refused: already flying")
            return m2.MAV_RESULT_FAILED
        self.start_takeoff(alt, self.params.get("WPNAV_SPEED_UP") / 100.0)
        return m2.MAV_RESULT_ACCEPTED

    def cmd_land(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        why = self.set_mode(LAND)
        if why is not None:
            self.refuse("land", why)
            return m2.MAV_RESULT_FAILED
        return m2.MAV_RESULT_ACCEPTED

    def cmd_rtl(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        why = self.set_mode(RTL)
        if why is not None:
            self.refuse("rtl", why)
            return m2.MAV_RESULT_FAILED
        return m2.MAV_RESULT_ACCEPTED

    def cmd_condition_yaw(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        angle, _, direction, relative = p[0], p[1], p[2], p[3]
        if not (math.isfinite(angle) and math.isfinite(relative)):
            self.refuse("condition_yaw", "CONDITION_YAW refused: angle not finite")
            return m2.MAV_RESULT_DENIED
        if self.mode != GUIDED or not self.in_air:
            self.refuse("condition_yaw", "CONDITION_YAW refused: only in GUIDED, in flight")
            return m2.MAV_RESULT_FAILED
        if relative >= 0.5:
            target = self.yaw + math.copysign(math.radians(abs(angle)), -1.0 if direction < 0 else 1.0)
        else:
            target = math.radians(angle)
        target = wrap_pi(target)
        self.carrot_yaw = target
        if self.behaviour == Behaviour.SETPOINT and self.setpoint is not None:
            self.setpoint.yaw, self.setpoint.yaw_rate = target, None
        elif self.behaviour == Behaviour.HOLD:
            self.fleet.set_target(self.index, yaw_rad=target)
            self._fleet_targets = None
        return m2.MAV_RESULT_ACCEPTED

    def cmd_reposition(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        change_mode = math.isfinite(p[1]) and int(p[1]) & m2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if self.mode != GUIDED and not change_mode:
            self.refuse("reposition", "Reposition refused: not in GUIDED")
            return m2.MAV_RESULT_DENIED
        if not (self.armed and self.in_air):
            self.refuse("reposition", "Reposition refused: not flying")
            return m2.MAV_RESULT_FAILED
        goal = self.reposition_goal(p, frame, relative_alt_default=True)
        if goal is None:
            self.refuse("reposition", "Reposition refused: invalid location")
            return m2.MAV_RESULT_DENIED
        if self.mode != GUIDED:
            why = self.set_mode(GUIDED)
            if why is not None:
                self.refuse("reposition", why)
                return m2.MAV_RESULT_FAILED
        g = self.params.get
        dz = goal[2] - self.pos[2]
        vz = (g("WPNAV_SPEED_DN") if dz > 0 else g("WPNAV_SPEED_UP")) / 100.0
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else g("WPNAV_SPEED") / 100.0
        self.setpoint = None
        self.go_carrot(goal, speed, vz, Phase.GOTO)
        if math.isfinite(p[3]):
            self.carrot_yaw = wrap_pi(math.radians(p[3]))
        return m2.MAV_RESULT_ACCEPTED

    COMMANDS = dict(Autopilot.COMMANDS)
    COMMANDS.update({
        m2.MAV_CMD_CONDITION_YAW: cmd_condition_yaw,
        m2.MAV_CMD_DO_REPOSITION: cmd_reposition,
        m2.MAV_CMD_DO_SET_MODE: cmd_do_set_mode,
        m2.MAV_CMD_NAV_TAKEOFF: cmd_takeoff,
        m2.MAV_CMD_NAV_LAND: cmd_land,
        m2.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_rtl,
    })

    # ------------------------------------------------------------------ setpoints
    def on_SET_POSITION_TARGET_LOCAL_NED(self, msg: m2.MAVLink_set_position_target_local_ned_message,
                                         src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        frame = msg.coordinate_frame
        if frame not in LOCAL_FRAMES:
            self._invalid_setpoint(f"frame {frame} not supported (use 1, 7, 8 or 9)")
            return
        yaw0 = self.yaw if self.state is not None else 0.0
        body = frame in (m2.MAV_FRAME_BODY_NED, m2.MAV_FRAME_BODY_OFFSET_NED)
        rot = (lambda a, b: yaw_to_ned(a, b, yaw0)) if body else (lambda a, b: (a, b))
        pn, pe = rot(msg.x, msg.y)
        if frame == m2.MAV_FRAME_LOCAL_NED:
            base = self.home_ned
        else:
            base = self.pos if self.state is not None else self.home_ned
        pos = [base[0] + pn, base[1] + pe, base[2] + msg.z]
        vel = list(rot(msg.vx, msg.vy)) + [msg.vz]
        acc = list(rot(msg.afx, msg.afy)) + [msg.afz]
        yaw = msg.yaw + yaw0 if body else msg.yaw
        self._setpoint(msg.type_mask, pos, vel, acc, yaw, msg.yaw_rate)

    def on_SET_POSITION_TARGET_GLOBAL_INT(self, msg: m2.MAVLink_set_position_target_global_int_message,
                                          src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        frame = msg.coordinate_frame
        if frame in GLOBAL_AMSL_FRAMES:
            alt = msg.alt
        elif frame in GLOBAL_REL_FRAMES:
            alt = msg.alt + self.home_geo[2]
        else:
            self._invalid_setpoint(f"frame {frame} not supported (use 0, 3, 5 or 6)")
            return
        pos = self.geodetic_to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt)
        self._setpoint(msg.type_mask, pos, [msg.vx, msg.vy, msg.vz], [msg.afx, msg.afy, msg.afz], msg.yaw,
                       msg.yaw_rate)

    def _invalid_setpoint(self, why: str) -> None:
        self.counters["setpoints"] += 1
        if self.mode != GUIDED:
            self.counters["setpoints_dropped"] += 1
            return
        self._refuse_setpoint(why + ": holding")
        if self.in_air:
            self.go_hold()

    def _setpoint(self, mask: int, pos: list[float], vel: list[float], acc: list[float], yaw: float,
                  yaw_rate: float) -> None:
        self.counters["setpoints"] += 1
        if self.mode != GUIDED:
            self.counters["setpoints_dropped"] += 1  # ArduCopter drops them silently outside GUIDED
            return
        use_pos, use_vel, use_acc, use_yaw, use_rate, force = self.decode_mask(mask)
        if force and use_acc:
            self.counters["setpoints_dropped"] += 1  # force setpoints are ignored, as ArduCopter does
            return
        kind: SetpointKind | None
        if use_pos and not use_vel:
            kind = SetpointKind.POS if not use_acc else None
        elif use_pos and use_vel:
            kind = SetpointKind.POSVEL
        elif use_vel:
            kind = SetpointKind.VEL
        elif use_acc:
            kind = SetpointKind.ACC
        else:
            kind = None
        if kind is None:
            self._invalid_setpoint(f"type_mask {mask} selects nothing usable")
            return
        p = pos if use_pos else None
        v = vel if use_vel else None
        a = acc if use_acc else None
        y = yaw if use_yaw else None
        r = yaw_rate if (use_rate and not use_yaw) else None
        why = self._check_setpoint(p, v, a, y, r)
        if why is not None:
            self._refuse_setpoint(why)
            return
        if not self.in_air:
            self.counters["setpoints_dropped"] += 1  # landed in GUIDED: NAV_TAKEOFF first
            self._refuse_setpoint("landed, take off first (NAV_TAKEOFF)")
            return
        self.use_setpoint(Setpoint(kind, p, v, a, y, r, self.t))

    # ------------------------------------------------------------------ the tick
    def _tick_mode(self, dt: float) -> None:
        p = self.params.get
        if self.manual is not None and self.t - self.manual_t > p("RC_OVERRIDE_TIME"):
            self.manual = None
            self.event("manual_control_timeout", None)
        self._auto_disarm(p("DISARM_DELAY"), p("DISARM_DELAY"))
        if self.state is None:
            return
        mode = self.mode
        if not self.armed:
            if self.behaviour != Behaviour.GROUND:
                self.go_ground()
            return
        if mode in (LOITER, POSHOLD):
            self._tick_manual_vel(dt)
            return
        if mode == ALT_HOLD:
            self._tick_manual_att(dt, direct_thrust=False)
            return
        if mode == STABILIZE:
            self._tick_manual_att(dt, direct_thrust=True)
            return
        b = self.behaviour
        if b == Behaviour.CARROT:
            self._tick_carrot(dt)
        elif b == Behaviour.SETPOINT:
            sp = self.setpoint
            assert sp is not None
            if sp.kind in RATE_KINDS and self.t - sp.t_rx > p("GUID_TIMEOUT"):
                self.event("setpoint_timeout", {"kind": str(sp.kind), "age_s": round(self.t - sp.t_rx, 3)})
                self.go_hold()
            else:
                self._tick_setpoint(dt)
        elif b == Behaviour.GROUND and self.in_air:
            # airborne without a plan (e.g. armed again while falling, or bounced): hold
            self.go_hold()
        elif b == Behaviour.HOLD and not self.in_air:
            self.go_ground()
        if mode == GUIDED and self.in_air and self.behaviour in GUIDED_FLYING:
            self._pilot_yaw_in_guided()

    _pilot_yawing = False

    def _pilot_yaw_in_guided(self) -> None:
        """GUIDED ignores the pilot's x/y but the yaw stick turns the vehicle (as ArduCopter)."""
        r = self.manual[3] if self.manual is not None else 0.0
        if abs(r) >= 0.05:
            self.fleet.set_target(self.index, yaw_rate_rad_s=r * math.radians(self.params.get("PILOT_Y_RATE")))
            self._fleet_targets = None
            self._pilot_yawing = True
        elif self._pilot_yawing:
            self._pilot_yawing = False
            self.carrot_yaw = self.yaw  # keep the heading the pilot left it at
            self.fleet.set_target(self.index, yaw_rad=self.yaw)
            self._fleet_targets = None
