"""One strategy class per autopilot: modes, arming, take-off, landing and the velocity setpoint.

Both share one interface (:class:`Autopilot`), so the mission code never tests for a flavour.
Mode changes are confirmed by the next heartbeats' ``custom_mode`` and arming by bit 128 of
``base_mode``; timeouts of those confirmations run in the vehicle's clock.

Velocity setpoints go as SET_POSITION_TARGET_LOCAL_NED in the heading frame (eq. 21: rotated by
yaw only; forward, right, down) with mask 1479 = velocity + yaw rate, yaw rate 0: the formation
keeps a constant heading instead of turning the nose into the direction of travel.
"""

from __future__ import annotations

import asyncio
import logging
import math
import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import FAST
from gcs.commands import Commander, CommandError
from gcs.vehicle import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, VehicleState

log = logging.getLogger("gcs.adapters")

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ARM_FORCE_MAGIC = 21196

MIN_ACK_WAIT_S = 0.2  # wall seconds an attempt waits for its COMMAND_ACK at any speed-up
MASK_VELOCITY_YAW_RATE = 1479  # 0x05C7: ignore position, acceleration and yaw; use velocity + yaw rate
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9
SETPOINT_MSG_ID = mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
_SETPOINT = mavlink2.MAVLink_set_position_target_local_ned_message.unpacker  # wire order
# the same layout as a numpy record, for a whole fleet's setpoints at once (velocity_payloads)
_SETPOINT_RECORD = np.dtype([("time_boot_ms", "<u4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"),
                             ("vy", "<f4"), ("vz", "<f4"), ("afx", "<f4"), ("afy", "<f4"), ("afz", "<f4"),
                             ("yaw", "<f4"), ("yaw_rate", "<f4"), ("type_mask", "<u2"), ("target_system", "u1"),
                             ("target_component", "u1"), ("coordinate_frame", "u1")])
if _SETPOINT_RECORD.itemsize != _SETPOINT.size or _SETPOINT.format != "<IfffffffffffHBBB":
    raise ImportError(f"SET_POSITION_TARGET_LOCAL_NED is laid out as {_SETPOINT.format}, "
                      "not as velocity_payloads packs it")

EKF_REQUIRED = 1 | 2 | 16 | 512  # attitude, horizontal velocity, absolute position, predicted position
MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 6, 9


class VehicleTimeoutError(TimeoutError):
    """A vehicle did not reach a state within a timeout (vehicle clock)."""

    def __init__(self, vehicle: int, what: str, timeout_s: float, detail: str = "") -> None:
        self.vehicle = vehicle
        self.what = what
        super().__init__(f"vehicle {vehicle}: {what} not reached within {timeout_s:g} s"
                         + (f" ({detail})" if detail else ""))


async def wait_until(v: VehicleState, cond: Callable[[], bool], timeout_s: float, what: str,
                     detail: Callable[[], str] | None = None, poll_wall_s: float = 0.005) -> None:
    """Wait until ``cond()`` holds; ``timeout_s`` counts in the vehicle's clock (which the ground
    station extrapolates when packets stop, so a silent vehicle still times out)."""
    start = v.clock.now_s()
    wall0 = asyncio.get_running_loop().time()
    while not cond():
        elapsed = v.clock.now_s() - start if v.clock.valid else asyncio.get_running_loop().time() - wall0
        if elapsed > timeout_s:
            raise VehicleTimeoutError(v.sysid, what, timeout_s, detail() if detail else "")
        await asyncio.sleep(poll_wall_s)


class ParamError(RuntimeError):
    """A parameter that could not be read, set or confirmed; the message names vehicle, parameter and what
    happened."""

    def __init__(self, vehicle: int, param: str, what: str) -> None:
        self.vehicle = vehicle
        self.param = param
        self.what = what
        super().__init__(f"vehicle {vehicle}: {param}: {what}")


def same_float32(a: float, b: float) -> bool:
    """Whether two parameter values are one REAL32 (PARAM_VALUE carries a float32; 1e-6 relative slack)."""
    fa, fb = float(np.float32(a)), float(np.float32(b))
    return math.isfinite(fa) and math.isfinite(fb) and abs(fa - fb) <= 1e-6 * max(1.0, abs(fa), abs(fb))


MIN_RETRIES = 9  # idempotent commands (mode, arm, take-off, land, message intervals) over a lossy link:
# at 30 % loss each way an attempt fails with p = 0.51, ten attempts with p = 0.001


class Autopilot:
    """Interface and the parts both autopilots share."""

    name = "generic"
    offboard_mode_name = "?"
    setpoint_timeout_param: str | None = None  # REAL32 s: no new velocity setpoint for this long -> the vehicle stops
    # INT32 (name, value, its meaning) that makes that stop a stop-and-hold, where a parameter chooses the
    # reaction (ArduCopter's GUIDED always holds): set and restored with the timeout (gcs.setpoint_timeout)
    loss_action_param: tuple[str, int, str] | None = None
    velocity_frame = MAV_FRAME_BODY_NED
    mode_before_arm = True  # switch to the offboard mode before arming (ArduPilot GUIDED)
    prestream_s = 0.0  # setpoints that must stream before switching to the offboard mode
    confirm_s = 3.0  # vehicle seconds to see a mode/arm change in the heartbeat

    def __init__(self, commander: Commander) -> None:
        self.commander = commander

    def _retries(self) -> int:
        return max(self.commander.retries, MIN_RETRIES)

    def _persist(self, v: VehicleState) -> dict[str, Any]:
        return {"retries": self._retries(), "timeout_s": self._timeout(v)}

    def _timeout(self, v: VehicleState) -> float:
        """The ACK timeout (gcs.command_timeout_s) in the vehicle's clock: a simulator at --speedup K
        auto-disarms K times sooner after an unanswered arm, so each attempt waits K times less wall time,
        but at least MIN_ACK_WAIT_S: the network and the vehicle's processing take wall time, not sim time
        (50 ms was too short on a loaded 2-core machine at speed-up 8: every attempt timed out)."""
        rate = v.clock.rate if v.clock.valid else 1.0
        return max(self.commander.timeout_s / max(rate, 1.0), MIN_ACK_WAIT_S)

    # -- modes --------------------------------------------------------------------------------
    def mode_name(self, v: VehicleState) -> str:
        raise NotImplementedError

    def in_offboard(self, v: VehicleState) -> bool:
        raise NotImplementedError

    def in_land(self, v: VehicleState) -> bool:
        raise NotImplementedError

    async def set_offboard(self, v: VehicleState) -> None:
        raise NotImplementedError

    async def land(self, v: VehicleState) -> None:
        raise NotImplementedError

    async def _set_mode(self, v: VehicleState, params: tuple[float, ...], check: Callable[[], bool],
                        name: str) -> None:
        await self.commander.command(v.link, v.sysid, MAV_CMD_DO_SET_MODE, params, **self._persist(v))
        await wait_until(v, check, self.confirm_s, f"mode {name} in heartbeat",
                         lambda: f"heartbeat mode is {self.mode_name(v)}")

    # -- arming -------------------------------------------------------------------------------
    async def arm(self, v: VehicleState) -> None:
        await self.commander.command(v.link, v.sysid, MAV_CMD_COMPONENT_ARM_DISARM, (1,), **self._persist(v))
        await wait_until(v, lambda: v.armed, self.confirm_s, "armed (base_mode bit 128)")

    async def disarm(self, v: VehicleState, force: bool = False) -> None:
        if not v.armed:
            return
        await self.commander.command(v.link, v.sysid, MAV_CMD_COMPONENT_ARM_DISARM,
                                     (0, ARM_FORCE_MAGIC if force else 0), **self._persist(v))
        await wait_until(v, lambda: not v.armed, self.confirm_s, "disarmed (base_mode bit 128)")

    async def takeoff(self, v: VehicleState, altitude_m: float) -> None:
        raise NotImplementedError

    async def _takeoff_command(self, v: VehicleState, params: tuple[float, ...]) -> None:
        """NAV_TAKEOFF, retried. A lost ACK makes the retry reach a vehicle that is already climbing,
        which refuses it: a refusal of a retry counts as accepted when the vehicle is leaving the
        ground (EXTENDED_SYS_STATE landed_state TAKEOFF or IN_AIR, or 0.2 m above home)."""
        try:
            await self.commander.command(v.link, v.sysid, MAV_CMD_NAV_TAKEOFF, params, **self._persist(v))
        except CommandError as exc:
            if exc.attempts < 2 or exc.result is None:
                raise
            try:
                await wait_until(v, lambda: v.landed_state in (2, 3) or (v.relative_alt_m or 0.0) > 0.2,
                                 self.confirm_s, "leaving the ground after a refused take-off retry")
            except VehicleTimeoutError:
                raise exc from None
            log.info("vehicle %d: take-off retry refused (%s) but the vehicle is climbing", v.sysid, exc)

    # -- telemetry and readiness --------------------------------------------------------------
    def telemetry(self, rate_hz: float, local: bool) -> dict[str, float]:
        """Message name -> rate (Hz) this ground station needs."""
        fast = max(rate_hz, 10.0)
        out = {"GLOBAL_POSITION_INT": fast, "ATTITUDE": fast, "SYS_STATUS": 2.0, "GPS_RAW_INT": 2.0,
               "EXTENDED_SYS_STATE": 2.0}
        if local:
            out["LOCAL_POSITION_NED"] = fast
        return out

    optional_telemetry: frozenset[str] = frozenset()

    async def request_telemetry(self, v: VehicleState, rate_hz: float, local: bool) -> list[str]:
        """SET_MESSAGE_INTERVAL for each message; returns the optional ones the vehicle refused."""
        refused: list[str] = []
        for name, hz in self.telemetry(rate_hz, local).items():
            msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")
            try:
                await self.commander.command(v.link, v.sysid, MAV_CMD_SET_MESSAGE_INTERVAL,
                                             (msg_id, 1e6 / hz), **self._persist(v))
            except CommandError as exc:
                if name in self.optional_telemetry and exc.result is not None:
                    refused.append(name)
                    continue
                raise
        return refused

    def readiness(self, v: VehicleState, need_ekf: bool) -> list[str]:
        """What still keeps the vehicle from being ready to arm (empty = ready)."""
        missing = []
        if v.position_enu is None:
            missing.append("no position")
        if v.yaw_ned_rad is None:
            missing.append("no attitude")
        if not v.gps_ok:
            missing.append(f"GPS fix type {v.gps_fix_type} < 3")
        if not v.prearm_ok:
            missing.append("pre-arm checks not passed (SYS_STATUS)")
        if need_ekf and (v.ekf_flags is None or v.ekf_flags & EKF_REQUIRED != EKF_REQUIRED):
            missing.append(f"EKF flags {v.ekf_flags} lack {EKF_REQUIRED}")
        return missing

    async def read_param(self, v: VehicleState, names: tuple[str, ...], timeout_s: float = 1.0,
                         retries: int = 2) -> tuple[str, float] | None:
        """The first of ``names`` the vehicle has (PARAM_REQUEST_READ -> PARAM_VALUE), else None."""
        for name in names:
            for _ in range(retries + 1):
                fut = v.wait_message("PARAM_VALUE", lambda m, n=name: _param_name(m) == n)
                v.link.send(mavlink2.MAVLink_param_request_read_message(v.sysid, 1, name.encode(), -1))
                try:
                    msg = await asyncio.wait_for(fut, timeout_s)
                except TimeoutError:
                    continue
                return name, float(msg.param_value)
        return None

    async def get_param(self, v: VehicleState, name: str) -> float:
        """One parameter by name (PARAM_REQUEST_READ -> PARAM_VALUE), retried like a command (at least
        MIN_RETRIES times, each attempt waiting the ACK timeout of :meth:`_timeout`); ParamError if the
        vehicle never answers (an unknown name goes unanswered on ArduPilot)."""
        n = 1 + self._retries()
        for _ in range(n):
            fut = v.wait_message("PARAM_VALUE", lambda m: _param_name(m) == name)
            v.link.send(mavlink2.MAVLink_param_request_read_message(v.sysid, 1, name.encode(), -1))
            try:
                msg = await asyncio.wait_for(fut, self._timeout(v))
            except TimeoutError:
                continue
            return float(msg.param_value)
        raise ParamError(v.sysid, name, f"no answer to PARAM_REQUEST_READ ({n} attempts, "
                                        f"{self._timeout(v):.2g} s each)")

    def int_param_value(self, value: int) -> float:
        """An INT32 parameter's value as PARAM_SET / PARAM_VALUE carry it: ArduPilot sends the number as a
        float (a C cast); PX4 overrides this (bytewise)."""
        return float(value)

    def int_from_param(self, value: float) -> int:
        """The INT32 a PARAM_VALUE's ``param_value`` carries (the inverse of :meth:`int_param_value`)."""
        return int(round(value))

    async def get_int_param(self, v: VehicleState, name: str) -> int:
        """An INT32 parameter by name, decoded as this autopilot encodes it; ParamError as :meth:`get_param`."""
        return self.int_from_param(await self.get_param(v, name))

    async def set_int_param(self, v: VehicleState, name: str, value: int) -> int:
        """:meth:`set_param` for an INT32 parameter: sent encoded as this autopilot reads it, the echo and the
        read back compared as integers. Returns the value read back."""
        back = await self.set_param(v, name, self.int_param_value(value), MAV_PARAM_TYPE_INT32,
                                    same=lambda got: self.int_from_param(got) == value, shown=str(value))
        return self.int_from_param(back)

    async def set_param(self, v: VehicleState, name: str, value: float,
                        param_type: int = MAV_PARAM_TYPE_REAL32, same: Callable[[float], bool] | None = None,
                        shown: str | None = None) -> float:
        """PARAM_SET ``name`` = ``value`` and confirm it twice: by the PARAM_VALUE the autopilot answers a
        PARAM_SET with (ArduPilot and PX4 both do) and by a read back (PARAM_REQUEST_READ), each compared as
        a float32 (or by ``same``, for values that are not numbers on the wire; ``shown`` names the value in
        errors). A missing echo is retried like a command; an echo of another value (refused, e.g. out of
        range, or a late answer to an earlier request) is sent again, and raises ParamError once every
        attempt saw one. Returns the value read back (as the wire carries it)."""
        want = float(np.float32(value))
        if same is None:
            def same(got: float) -> bool:
                return same_float32(got, want)
        said_value = shown if shown is not None else f"{want:g}"
        n = 1 + self._retries()
        others: list[float] = []
        said = v.wait_message("STATUSTEXT", lambda m: name in _text(m))  # why, if the autopilot says
        echoed = False
        for _ in range(n):
            fut = v.wait_message("PARAM_VALUE", lambda m: _param_name(m) == name)
            v.link.send(mavlink2.MAVLink_param_set_message(v.sysid, 1, name.encode(), want, param_type))
            try:
                msg = await asyncio.wait_for(fut, self._timeout(v))
            except TimeoutError:
                continue
            if same(float(msg.param_value)):
                echoed = True
                break
            others.append(float(msg.param_value))
        hint = f"; STATUSTEXT {_text(said.result())!r}" if said.done() else ""
        said.cancel()
        if not echoed:
            if others:
                raise ParamError(v.sysid, name, f"PARAM_SET {said_value} refused: the vehicle answered "
                                                f"{self._shown(others[-1], shown)} ({len(others)} of {n} attempts; "
                                                f"out of range?){hint}")
            raise ParamError(v.sysid, name, f"no answer to PARAM_SET {said_value} ({n} attempts, "
                                            f"{self._timeout(v):.2g} s each){hint}")
        try:
            back = await self.get_param(v, name)
        except ParamError as exc:
            raise ParamError(v.sysid, name,
                             f"PARAM_SET {said_value} echoed, but {exc.what} for the read back") from None
        if not same(back):
            raise ParamError(v.sysid, name,
                             f"PARAM_SET {said_value} echoed, but it reads back {self._shown(back, shown)}")
        return back

    def _shown(self, wire: float, shown: str | None) -> str:
        """A PARAM_VALUE's value for an error message: an INT32 (``shown`` given) decoded, else the float."""
        return str(self.int_from_param(wire)) if shown is not None else f"{wire:g}"

    async def gcs_sysid_warning(self, v: VehicleState, gcs_sysid: int) -> str | None:
        """A warning when the vehicle expects another ground-station system id (None: fine or unknown)."""
        return None

    # -- setpoints ----------------------------------------------------------------------------
    def velocity_payload(self, v: VehicleState, v_frd: Sequence[float] | np.ndarray, time_boot_ms: int) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED (``SETPOINT_MSG_ID``) as its wire-order payload, for
        ``link.send_payload``: at 200 vehicles x 50 Hz a message object per setpoint cost 1 ms a tick."""
        return _SETPOINT.pack(time_boot_ms & 0xFFFFFFFF, 0.0, 0.0, 0.0, v_frd[0], v_frd[1], v_frd[2], 0.0, 0.0, 0.0,
                              0.0, 0.0, MASK_VELOCITY_YAW_RATE, v.sysid, 1, self.velocity_frame)

    def velocity_message(self, v: VehicleState, v_frd: np.ndarray, time_boot_ms: int) -> Any:
        """The same setpoint as a pymavlink message object."""
        cls = mavlink2.MAVLink_set_position_target_local_ned_message
        return cls(*FAST[SETPOINT_MSG_ID].field_order(_SETPOINT.unpack(self.velocity_payload(v, v_frd, time_boot_ms))))


def velocity_payloads(vehicles: Sequence[VehicleState], adapters: Sequence[Autopilot], v_frd: np.ndarray,
                      time_boot_ms: np.ndarray) -> np.ndarray:
    """:meth:`Autopilot.velocity_payload` of every vehicle as the rows of one (n, 53) byte array (for
    :func:`gcs.links.send_payload_rows`): 200 struct packs a tick cost 0.15 ms more."""
    rec = np.zeros(len(vehicles), dtype=_SETPOINT_RECORD)
    rec["time_boot_ms"] = np.asarray(time_boot_ms, dtype=np.int64) & 0xFFFFFFFF
    v_frd = np.asarray(v_frd, dtype=float).reshape(-1, 3)
    rec["vx"], rec["vy"], rec["vz"] = v_frd[:, 0], v_frd[:, 1], v_frd[:, 2]
    rec["type_mask"] = MASK_VELOCITY_YAW_RATE
    rec["target_system"] = [v.sysid for v in vehicles]
    rec["target_component"] = 1
    rec["coordinate_frame"] = [a.velocity_frame for a in adapters]
    return rec.view(np.uint8).reshape(len(vehicles), _SETPOINT_RECORD.itemsize)


class ArduPilot(Autopilot):
    """ArduCopter: GUIDED (4) before arming, NAV_TAKEOFF right after arming, LAND (9)."""

    name = "ardupilot"
    offboard_mode_name = "GUIDED"
    setpoint_timeout_param = "GUID_TIMEOUT"  # GUIDED velocity/acceleration target timeout (default 3 s)
    velocity_frame = MAV_FRAME_BODY_OFFSET_NED
    GUIDED = 4
    LAND = 9
    MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
             16: "POSHOLD", 17: "BRAKE"}
    optional_telemetry = frozenset({"EKF_STATUS_REPORT"})

    def mode_name(self, v: VehicleState) -> str:
        return self.MODES.get(v.custom_mode, f"MODE_{v.custom_mode}")

    async def gcs_sysid_warning(self, v: VehicleState, gcs_sysid: int) -> str | None:
        # ArduPilot's GCS failsafe and MANUAL_CONTROL listen to MAV_GCS_SYSID (SYSID_MYGCS before 4.6)
        got = await self.read_param(v, ("MAV_GCS_SYSID", "SYSID_MYGCS"))
        if got is None:
            return f"vehicle {v.sysid}: could not read MAV_GCS_SYSID / SYSID_MYGCS"
        name, value = got
        if int(value) != gcs_sysid:
            return (f"vehicle {v.sysid}: {name} = {int(value)} but this ground station is system {gcs_sysid}: "
                    "its GCS failsafe will not see our heartbeats")
        return None

    def in_offboard(self, v: VehicleState) -> bool:
        return v.custom_mode == self.GUIDED

    def in_land(self, v: VehicleState) -> bool:
        return v.custom_mode == self.LAND

    def telemetry(self, rate_hz: float, local: bool) -> dict[str, float]:
        out = super().telemetry(rate_hz, local)
        out["EKF_STATUS_REPORT"] = 2.0
        return out

    async def set_offboard(self, v: VehicleState) -> None:
        await self._set_mode(v, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.GUIDED),
                             lambda: self.in_offboard(v), "GUIDED")

    async def land(self, v: VehicleState) -> None:
        await self._set_mode(v, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.LAND), lambda: self.in_land(v), "LAND")

    async def takeoff(self, v: VehicleState, altitude_m: float) -> None:
        # ArduCopter in GUIDED: param7 is the altitude above home
        await self._takeoff_command(v, (0, 0, 0, 0, 0, 0, altitude_m))


class PX4(Autopilot):
    """PX4: arm, NAV_TAKEOFF (AUTO.TAKEOFF), then stream setpoints and switch to OFFBOARD."""

    name = "px4"
    offboard_mode_name = "OFFBOARD"
    setpoint_timeout_param = "COM_OF_LOSS_T"  # offboard setpoint loss time before the failsafe (default 1 s)
    # failsafe.cpp fromOffboardLossActParam: 5 = Hold. PX4's default 0 (Position) becomes the NAV_RCL_ACT
    # action without RC or joystick: Return by default, a climb and a flight home instead of a stop
    loss_action_param = ("COM_OBL_RC_ACT", 5, "Hold")
    velocity_frame = MAV_FRAME_BODY_NED
    mode_before_arm = False
    prestream_s = 1.0
    OFFBOARD = 6
    AUTO = 4
    AUTO_LAND = 6
    MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
    AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}

    def int_param_value(self, value: int) -> float:
        # PX4 sends integer parameters bytewise in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        return float(struct.unpack("<f", struct.pack("<i", value))[0])

    def int_from_param(self, value: float) -> int:
        return int(struct.unpack("<i", struct.pack("<f", value))[0])

    @staticmethod
    def _main_sub(v: VehicleState) -> tuple[int, int]:
        return (v.custom_mode >> 16) & 0xFF, (v.custom_mode >> 24) & 0xFF

    def mode_name(self, v: VehicleState) -> str:
        main, sub = self._main_sub(v)
        name = self.MAIN.get(main, f"MAIN_{main}")
        if main == self.AUTO:
            name += "." + self.AUTO_SUB.get(sub, f"SUB_{sub}")
        return name

    def in_offboard(self, v: VehicleState) -> bool:
        return self._main_sub(v)[0] == self.OFFBOARD

    def in_land(self, v: VehicleState) -> bool:
        return self._main_sub(v) == (self.AUTO, self.AUTO_LAND)

    async def set_offboard(self, v: VehicleState) -> None:
        await self._set_mode(v, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.OFFBOARD, 0),
                             lambda: self.in_offboard(v), "OFFBOARD")

    async def land(self, v: VehicleState) -> None:
        await self._set_mode(v, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.AUTO, self.AUTO_LAND),
                             lambda: self.in_land(v), "AUTO.LAND")

    async def takeoff(self, v: VehicleState, altitude_m: float) -> None:
        # PX4: param7 is AMSL; NaN yaw/lat/lon keep the current ones
        if v.position_enu is None:
            raise VehicleTimeoutError(v.sysid, "position before take-off", 0.0)
        amsl = v.plane.alt0_m + float(v.position_enu[2]) + altitude_m
        nan = math.nan
        await self._takeoff_command(v, (-1, 0, 0, nan, nan, nan, amsl))


def _text(msg: Any) -> str:
    text = msg.text
    if isinstance(text, bytes):
        text = text.decode(errors="replace")
    return text.rstrip("\x00")


def _param_name(msg: Any) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode(errors="replace")
    return pid.rstrip("\x00")


ADAPTERS: dict[str, type[Autopilot]] = {"ardupilot": ArduPilot, "px4": PX4}


def adapter_for(autopilot_id: int | None, choice: str, commander: Commander) -> Autopilot:
    """The strategy for ``--autopilot`` (``auto`` picks it from the heartbeat's autopilot field)."""
    if choice != "auto":
        return ADAPTERS[choice](commander)
    if autopilot_id == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilot(commander)
    if autopilot_id == MAV_AUTOPILOT_PX4:
        return PX4(commander)
    raise ValueError(f"cannot pick an autopilot strategy for MAV_AUTOPILOT {autopilot_id}; "
                     f"use --autopilot ardupilot or px4")
