"""PX4 emulation: custom_mode encoding, OFFBOARD rules, failsafes (PX4 v1.14 behaviour).

custom_mode = main << 16 | sub << 24. Main modes MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, OFFBOARD 6,
STABILIZED 7; AUTO sub modes TAKEOFF 2, LOITER 3 ("Hold"), MISSION 4 (cannot run: no missions), RTL 5,
LAND 6. ACRO and the others are refused.

* Mode switches (DO_SET_MODE, SET_MODE) follow ``UserModeIntention::change()``
  (``src/modules/commander/UserModeIntention.cpp``): while disarmed every supported mode is accepted
  (``always_allow = force || !isArmed()``), OFFBOARD included with no setpoint at all; armed, the mode
  must be able to run (``HealthAndArmingChecks::canRun``), and a refused switch answers
  MAV_RESULT_TEMPORARILY_REJECTED with a STATUSTEXT (``Commander::handle_command``,
  ``VEHICLE_CMD_DO_SET_MODE``: ``TRANSITION_DENIED`` -> ``VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED``).
  LAND is forced, so always accepted. Arming in a mode that cannot run is refused.
* The offboard signal (``OffboardChecks::checkAndReport()``,
  ``src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp``): present while the newest
  SET_POSITION_TARGET_LOCAL_NED (frames 1 and 8) or SET_POSITION_TARGET_GLOBAL_INT (frames 5 and 6)
  that used a position, velocity or acceleration is younger than COM_OF_LOSS_T and the estimate it
  needs is valid (position: local position; velocity: local velocity; here both after the ready
  delay). There is no minimum streaming time or rate: one setpoint is enough. OFFBOARD needs it to
  run (``mode_requirements.cpp``: ``mode_req_offboard_signal``). (PX4 runs the check at 10 Hz, so its
  verdict may lag a setpoint by up to 0.1 s; the simulator judges at once.)
* Offboard loss: armed in OFFBOARD, the signal lost switches at once, with a STATUSTEXT, to the
  COM_OBL_RC_ACT fallback (``Failsafe::checkModeFallback`` and ``fromOffboardLossActParam`` in
  ``src/modules/commander/failsafe/failsafe.cpp``, added ``cannotBeDeferred``: no COM_FAIL_ACT_T
  delay): 0 Position, 1 Altitude, 2 Stabilized, each of which without valid manual control becomes
  the NAV_RCL_ACT action (``manualControlLossFallbackAction``); 3 Return, 4 Land, 5 Hold (6 Terminate
  and 7 Disarm are not modelled). The default is PX4's, 0 (so Return, NAV_RCL_ACT's default, without
  RC); the ground station sets 5, Hold, the stop its safety checks assume (gcs.setpoint_timeout). (PX4 keeps OFFBOARD
  as the intended mode and returns to it when setpoints come back; the simulator stays in the
  fallback.) Disarmed, no failsafe acts (``FailsafeBase::getSelectedAction``: ``if (!state.armed)
  action = None``).
* NAV_TAKEOFF: param7 is an AMSL altitude (NaN: MIS_TAKEOFF_ALT above home), at least
  MIS_TAKEOFF_ALT above home; the vehicle climbs in AUTO.TAKEOFF and then switches to Hold.
* Manual modes need MANUAL_CONTROL (from MAV_GCS_SYSID, i.e. 255) no older than COM_RC_LOSS_T; in
  flight its loss triggers NAV_RCL_ACT (Hold, Return or Land).
* In BODY_NED (8) velocity and acceleration are rotated by yaw; a position is an offset from the
  current position rotated by yaw. Yaw is absolute in both frames.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as m2

from sim.autopilot.base import Autopilot
from sim.autopilot.common import Behaviour, Phase, Setpoint, SetpointKind, yaw_to_ned


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD_MAIN, STABILIZED = 1, 2, 3, 4, 5, 6, 7
TAKEOFF = px4_mode(AUTO, 2)
HOLD = px4_mode(AUTO, 3)
MISSION = px4_mode(AUTO, 4)
RTL = px4_mode(AUTO, 5)
LAND = px4_mode(AUTO, 6)
OFFBOARD = px4_mode(OFFBOARD_MAIN)
MODE_NAMES = {px4_mode(MANUAL): "MANUAL", px4_mode(ALTCTL): "ALTCTL", px4_mode(POSCTL): "POSCTL",
              px4_mode(STABILIZED): "STABILIZED", TAKEOFF: "AUTO.TAKEOFF", HOLD: "AUTO.LOITER",
              MISSION: "AUTO.MISSION", RTL: "AUTO.RTL", LAND: "AUTO.LAND", OFFBOARD: "OFFBOARD"}
MODE_NUMBERS = {v: k for k, v in MODE_NAMES.items()}
MODE_NUMBERS.update({"HOLD": HOLD, "LOITER": HOLD, "POSITION": px4_mode(POSCTL), "ALTITUDE": px4_mode(ALTCTL),
                     "RTL": RTL, "RETURN": RTL, "LAND": LAND, "TAKEOFF": TAKEOFF, "MISSION": MISSION})
MANUAL_MODES = {px4_mode(MANUAL), px4_mode(ALTCTL), px4_mode(POSCTL), px4_mode(STABILIZED)}
AUTO_MODES = {TAKEOFF, HOLD, MISSION, RTL, LAND, OFFBOARD}


class PX4(Autopilot):
    MAV_AUTOPILOT = m2.MAV_AUTOPILOT_PX4
    NAME = "px4"
    LAND_DETECT_S = 0.5
    FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # v1.14.0 release
    CAPABILITIES = (m2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | m2.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | m2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | m2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
    REFUSED_RESULT = m2.MAV_RESULT_TEMPORARILY_REJECTED
    TEXT_NOT_READY = "Arming denied: position estimate not ready"
    TEXT_NOT_LANDED = "Arming denied: vehicle not landed"
    TEXT_NOT_LEVEL = "Arming denied: vehicle not level"
    DISARM_IN_AIR_TEXT = "Disarming denied: not landed (force with 21196)"
    SIGNING_LOCKED_WHEN_ARMED = True

    def _init_mode(self) -> None:
        self.mode = HOLD
        self.sp_last_t = -1e9  # when the newest usable offboard setpoint arrived (offboard_control_mode)
        self.pending: Setpoint | None = None  # latest setpoint, used when OFFBOARD engages

    def mode_name(self, mode: int) -> str:
        return MODE_NAMES.get(mode, hex(mode))

    def mode_number(self, name: str) -> int | None:
        return MODE_NUMBERS.get(name.upper())

    def on_param_changed(self, name: str) -> None:
        if name == "MAV_SYS_ID":
            self.set_sysid(int(self.params.get("MAV_SYS_ID")))

    def heartbeat_fields(self) -> tuple[int, int, int]:
        base = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        main = (self.mode >> 16) & 0xFF
        if self.mode in AUTO_MODES:
            base |= m2.MAV_MODE_FLAG_AUTO_ENABLED | m2.MAV_MODE_FLAG_STABILIZE_ENABLED \
                | m2.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            base |= m2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | m2.MAV_MODE_FLAG_STABILIZE_ENABLED
            if main == POSCTL:
                base |= m2.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= m2.MAV_MODE_FLAG_SAFETY_ARMED
        status = m2.MAV_STATE_ACTIVE if self.armed else m2.MAV_STATE_STANDBY
        return base, self.mode, status

    # ------------------------------------------------------------------ limits
    def land_speed_m_s(self, height_m: float) -> float:
        p = self.params.get
        return p("MPC_Z_V_AUTO_DN") if height_m > p("MPC_LAND_ALT1") else p("MPC_LAND_SPEED")

    def rtl_profile(self) -> tuple[float, float, float, float]:
        p = self.params.get
        return p("RTL_RETURN_ALT"), p("MPC_Z_V_AUTO_UP"), p("MPC_XY_CRUISE"), p("RTL_LAND_DELAY")

    def manual_limits(self) -> tuple[float, float, float, float, float]:
        p = self.params.get
        return (p("MPC_VEL_MANUAL"), p("MPC_Z_VEL_MAX_UP"), p("MPC_Z_VEL_MAX_DN"),
                math.radians(p("MPC_MAN_Y_MAX")), math.radians(p("MPC_MAN_TILT_MAX")))

    def manual_valid(self) -> bool:
        if self.manual is None and self.rc_sticks is not None:
            return True  # a pilot who took over with an RC transmitter (scripted mode fault)
        return self.manual is not None and self.t - self.manual_t <= self.params.get("COM_RC_LOSS_T")

    def estimate_valid(self) -> bool:
        """Local position and velocity valid (the EKF is ready after the ready delay)."""
        return self.t >= self.ready_delay_s

    def offboard_signal(self) -> bool:
        """``OffboardChecks::checkAndReport()`` (offboardCheck.cpp): the newest setpoint is younger than
        COM_OF_LOSS_T (``now < timestamp + COM_OF_LOSS_T``) and the estimate it needs is valid. No
        minimum streaming time and no minimum rate."""
        sp = self.pending
        if sp is None or not self.t < self.sp_last_t + self.params.get("COM_OF_LOSS_T"):
            return False
        if sp.pos is not None or sp.vel is not None:
            return self.estimate_valid()
        return True  # acceleration needs only the attitude, always valid here

    def offboard_loss_mode(self) -> int:
        """The COM_OBL_RC_ACT fallback (``fromOffboardLossActParam``); a manual one without valid manual
        control becomes the NAV_RCL_ACT action (``manualControlLossFallbackAction``)."""
        p = self.params.get
        act = int(p("COM_OBL_RC_ACT"))
        manual = {0: px4_mode(POSCTL), 1: px4_mode(ALTCTL), 2: px4_mode(STABILIZED)}.get(act)
        if manual is not None:
            return manual if self.manual_valid() else {1: HOLD, 2: RTL, 3: LAND}[int(p("NAV_RCL_ACT"))]
        return {3: RTL, 4: LAND, 5: HOLD}[act]

    def can_run(self, mode: int) -> str | None:
        """Why ``mode`` cannot run now (``HealthAndArmingChecks::canRun``; mode_requirements.cpp), or None."""
        name = MODE_NAMES[mode]
        if mode == MISSION:
            return "Switching to Mission is currently not available: no mission"
        if mode in MANUAL_MODES and not self.manual_valid():
            return f"Switching to {name} is currently not available: no manual control"
        if mode not in (px4_mode(MANUAL), px4_mode(STABILIZED)) and not self.estimate_valid():
            return f"Switching to {name} is currently not available: no position estimate"
        if mode == OFFBOARD and not self.offboard_signal():
            return "Switching to Offboard is currently not available: no offboard signal"
        return None

    # ------------------------------------------------------------------ arming
    def mode_arming_refusal(self) -> str | None:
        if self.mode in (RTL, LAND, MISSION):
            return f"Arming denied: not possible in {MODE_NAMES[self.mode]}"
        if self.mode in MANUAL_MODES and not self.manual_valid():
            return "Arming denied: manual control lost"
        if self.mode in MANUAL_MODES and self.sticks()[2] > 0.2 and (self.mode >> 16) in (MANUAL, STABILIZED):
            return "Arming denied: throttle above center"
        if self.mode == OFFBOARD and not self.offboard_signal():
            return "Arming denied: No offboard signal"  # modeCheck.cpp, event check_modes_offboard_signal
        return None

    def on_armed(self) -> None:
        if self.mode == TAKEOFF:
            self._begin_takeoff(self._takeoff_height)

    def on_landed(self) -> None:
        self.go_ground()

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int) -> str | None:
        """``UserModeIntention::change()``: any supported mode while disarmed; armed, one that can run
        (LAND is forced). Returns the refusal text or None."""
        name = MODE_NAMES.get(mode)
        if name is None:
            return f"Switching to mode {hex(mode)} is not supported"
        if self.armed and mode != LAND:
            why = self.can_run(mode)
            if why is not None:
                return why
        if mode == self.mode:
            return None
        self._enter(mode)
        return None

    def _enter(self, mode: int, reason: str | None = None) -> None:
        old = self.mode
        self.mode = mode
        self.phase = Phase.NONE
        self.setpoint = None
        if mode == HOLD:
            self.go_hold()
        elif mode == RTL:
            self.start_rtl()
        elif mode == LAND:
            self.start_land()
        elif mode == OFFBOARD:
            if self.pending is not None:
                self._offboard_apply(self.pending)
        elif mode == TAKEOFF:
            pass
        else:
            self.behaviour = Behaviour.MANUAL
            self.carrot = None
            if not self.in_air:
                self.go_ground()
        self.heartbeat_now()
        detail = {"from": MODE_NAMES.get(old, hex(old)), "to": MODE_NAMES[mode]}
        if reason:
            detail["reason"] = reason
        self.event("mode", detail)

    def cmd_do_set_mode(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        if not (all(math.isfinite(v) for v in p[:3]) and int(p[0]) & m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            self.refuse("mode", "Set mode: only custom modes (base_mode bit 1) are supported")
            return m2.MAV_RESULT_UNSUPPORTED
        main, sub = int(p[1]), int(p[2])
        mode = px4_mode(main, sub if main == AUTO else 0)
        why = self.set_mode(mode)
        if why is not None:
            self.refuse("mode", why)
            return m2.MAV_RESULT_TEMPORARILY_REJECTED
        return m2.MAV_RESULT_ACCEPTED

    def on_SET_MODE(self, msg: m2.MAVLink_set_mode_message, src: tuple[int, int]) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        result = self.cmd_do_set_mode([float(msg.base_mode), float(main), float(sub), 0, 0, 0, 0], src, None)
        self.ack(m2.MAV_CMD_DO_SET_MODE, result, src)

    def cmd_takeoff(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        min_h = self.params.get("MIS_TAKEOFF_ALT")
        amsl = p[6]
        if math.isnan(amsl):
            height = min_h
        elif not math.isfinite(amsl):
            self.refuse("takeoff", "Takeoff denied: altitude not finite")
            return m2.MAV_RESULT_DENIED
        else:
            height = amsl - self.home_geo[2]
            if height < min_h:
                self.statustext(f"Using minimum takeoff altitude: {min_h:.2f} m", m2.MAV_SEVERITY_INFO)
                height = min_h
        if height > 1000.0:
            self.refuse("takeoff", f"Takeoff denied: {height:.0f} m above home is too high")
            return m2.MAV_RESULT_DENIED
        if self.t < self.ready_delay_s:
            self.refuse("takeoff", "Takeoff denied: no position estimate")
            return m2.MAV_RESULT_TEMPORARILY_REJECTED
        self._takeoff_height = height
        if self.mode != TAKEOFF:
            self._enter(TAKEOFF)
        if self.armed:
            self._begin_takeoff(height)
        return m2.MAV_RESULT_ACCEPTED

    _takeoff_height = 2.5

    def _begin_takeoff(self, height: float) -> None:
        self.start_takeoff(height, self.params.get("MPC_TKO_SPEED"))

    def on_takeoff_complete(self) -> None:
        self._enter(HOLD)

    def cmd_land(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        why = self.set_mode(LAND)
        if why is not None:
            self.refuse("land", why)
            return m2.MAV_RESULT_TEMPORARILY_REJECTED
        return m2.MAV_RESULT_ACCEPTED

    def cmd_rtl(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        why = self.set_mode(RTL)
        if why is not None:
            self.refuse("rtl", why)
            return m2.MAV_RESULT_TEMPORARILY_REJECTED
        return m2.MAV_RESULT_ACCEPTED

    def cmd_reposition(self, p: list[float], src: tuple[int, int], frame: int | None) -> int:
        if not (self.armed and self.in_air):
            self.refuse("reposition", "Reposition denied: not flying")
            return m2.MAV_RESULT_TEMPORARILY_REJECTED
        goal = self.reposition_goal(p, frame, relative_alt_default=False)
        if goal is None:
            self.refuse("reposition", "Reposition denied: invalid location")
            return m2.MAV_RESULT_DENIED
        if self.mode != HOLD:
            self._enter(HOLD, reason="reposition")
        g = self.params.get
        vz = g("MPC_Z_V_AUTO_DN") if goal[2] > self.pos[2] else g("MPC_Z_V_AUTO_UP")
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else g("MPC_XY_CRUISE")
        self.go_carrot(goal, speed, vz, Phase.GOTO)
        if math.isfinite(p[3]):
            self.carrot_yaw = math.radians(p[3])
        return m2.MAV_RESULT_ACCEPTED

    COMMANDS = dict(Autopilot.COMMANDS)
    COMMANDS.update({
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
        self.counters["setpoints"] += 1
        frame = msg.coordinate_frame
        if frame not in (m2.MAV_FRAME_LOCAL_NED, m2.MAV_FRAME_BODY_NED):
            self._refuse_setpoint(f"frame {frame} not supported (use 1 or 8)")
            return
        yaw0 = self.yaw if self.state is not None else 0.0
        if frame == m2.MAV_FRAME_BODY_NED:
            pn, pe = yaw_to_ned(msg.x, msg.y, yaw0)
            here = self.pos if self.state is not None else self.home_ned
            pos = [here[0] + pn, here[1] + pe, here[2] + msg.z]
            vel = list(yaw_to_ned(msg.vx, msg.vy, yaw0)) + [msg.vz]
            acc = list(yaw_to_ned(msg.afx, msg.afy, yaw0)) + [msg.afz]
        else:
            h = self.home_ned
            pos = [h[0] + msg.x, h[1] + msg.y, h[2] + msg.z]
            vel = [msg.vx, msg.vy, msg.vz]
            acc = [msg.afx, msg.afy, msg.afz]
        self._setpoint(msg.type_mask, pos, vel, acc, msg.yaw, msg.yaw_rate)

    def on_SET_POSITION_TARGET_GLOBAL_INT(self, msg: m2.MAVLink_set_position_target_global_int_message,
                                          src: tuple[int, int]) -> None:
        if not self.for_me(msg.target_system, msg.target_component):
            return
        self.counters["setpoints"] += 1
        frame = msg.coordinate_frame
        if frame == m2.MAV_FRAME_GLOBAL_INT:
            alt = msg.alt
        elif frame == m2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
            alt = msg.alt + self.home_geo[2]
        else:
            self._refuse_setpoint(f"frame {frame} not supported (use 5 or 6)")
            return
        pos = self.geodetic_to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt)
        self._setpoint(msg.type_mask, pos, [msg.vx, msg.vy, msg.vz], [msg.afx, msg.afy, msg.afz], msg.yaw,
                       msg.yaw_rate)

    def _setpoint(self, mask: int, pos: list[float], vel: list[float], acc: list[float], yaw: float,
                  yaw_rate: float) -> None:
        use_pos, use_vel, use_acc, use_yaw, use_rate, force = self.decode_mask(mask)
        if force or not (use_pos or use_vel or use_acc):
            self._refuse_setpoint(f"type_mask {mask} not supported")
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
        kind = SetpointKind.POSVEL if (p is not None and v is not None) else SetpointKind.POS if p is not None \
            else SetpointKind.VEL if v is not None else SetpointKind.ACC
        sp = Setpoint(kind, p, v, a, y, r, self.t)
        self.sp_last_t = self.t
        self.pending = sp
        if self.mode == OFFBOARD:
            self._offboard_apply(sp)

    def _offboard_apply(self, sp: Setpoint) -> None:
        if not self.in_air:
            climbs = (sp.vel is not None and sp.vel[2] < -0.2) or \
                (sp.pos is not None and sp.pos[2] < self.pos[2] - 0.3) or \
                (sp.acc is not None and sp.acc[2] < -0.5)
            if not climbs or not self.armed:
                self.setpoint = sp  # kept; the vehicle stays on the ground
                if self.behaviour != Behaviour.GROUND:
                    self.go_ground()
                return
        self.use_setpoint(sp)

    # ------------------------------------------------------------------ the tick
    def _tick_mode(self, dt: float) -> None:
        p = self.params.get
        if self.manual is not None and not self.manual_valid():
            self.manual = None
            self.event("manual_control_timeout", None)
            if self.mode in MANUAL_MODES and self.in_air:
                act = int(p("NAV_RCL_ACT"))
                target = {1: HOLD, 2: RTL, 3: LAND}[act]
                self.statustext("Failsafe: manual control lost", m2.MAV_SEVERITY_CRITICAL)
                self._enter(target, reason="manual control lost")
        self._auto_disarm(p("COM_DISARM_PRFLT"), p("COM_DISARM_LAND"))
        if self.state is None:
            return
        mode = self.mode
        if mode == OFFBOARD and self.armed and not self.offboard_signal():
            target = self.offboard_loss_mode()
            self.statustext(f"Failsafe: offboard setpoints lost, switching to {MODE_NAMES[target]}",
                            m2.MAV_SEVERITY_CRITICAL)
            self.event("setpoint_timeout", {"kind": "offboard", "age_s": round(self.t - self.sp_last_t, 3)})
            self._enter(target, reason="offboard loss")
            return
        if not self.armed:
            if self.behaviour != Behaviour.GROUND:
                self.go_ground()
            return
        main = (mode >> 16) & 0xFF
        if mode in MANUAL_MODES:
            if main == POSCTL:
                self._tick_manual_vel(dt)
            else:
                self._tick_manual_att(dt, direct_thrust=main in (MANUAL, STABILIZED))
            return
        b = self.behaviour
        if mode == OFFBOARD and self.setpoint is not None and b == Behaviour.GROUND and self.in_air is False:
            self._offboard_apply(self.setpoint)
            b = self.behaviour
        if b == Behaviour.CARROT:
            self._tick_carrot(dt)
        elif b == Behaviour.SETPOINT:
            self._tick_setpoint(dt)
        elif b == Behaviour.GROUND and self.in_air:
            self.go_hold()
        elif b == Behaviour.HOLD and not self.in_air:
            self.go_ground()
