"""Human input from MANUAL_CONTROL (a joystick through QGroundControl or a scripted sender).

Accepted only when the packet's ``target`` is the leader's system id (or 0 = broadcast; after the
leader was lost and another elected, :meth:`HumanInput.new_leader`, the old leaders' ids too, so the
operator's joystick keeps working without being re-addressed) and its
sender system id is in the allow-list (default: 255, as ArduPilot's MAV_GCS_SYSID). QGroundControl
conventions: x forward, y right, r yaw in -1000..1000 and z thrust in 0..1000 with 500 neutral;
each axis is divided by 1000 (z: (z - 500) / 500), a deadband is removed (and the rest rescaled so
the command stays continuous), and the stick vector is scaled to ``human.max_speed_m_s``.

Frames: ``heading`` means x/y are in the leader's heading frame (forward, right); ``world`` means x
is north and y is east (the stick's forward pointing north). z is up in both. Output is ENU.
Out-of-range values (any axis beyond -1000..1000, z below 0) drop the whole packet (counted in
``rejected_value``); they are never clamped. r (yaw) is range-checked but not used: the formation
keeps a constant heading. The operator lives in wall time, so staleness (``human.timeout_s``) is
measured in wall seconds: no packet for that long means zero input.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np


def _deadband(x: float, band: float) -> float:
    if abs(x) <= band:
        return 0.0
    return math.copysign((abs(x) - band) / (1.0 - band), x)


class HumanInput:
    """Latest joystick command with its acceptance rules and counters."""

    def __init__(self, leader_sysid: int, max_speed_m_s: float, frame: str, timeout_s: float,
                 deadband: float, allowed_senders: tuple[int, ...] = (255,)) -> None:
        if frame not in ("heading", "world"):
            raise ValueError(f"human frame must be heading or world, got {frame!r}")
        self.leader_sysid = leader_sysid
        self.targets = {0, leader_sysid}  # MANUAL_CONTROL target ids steering the leader
        self.max_speed_m_s = max_speed_m_s
        self.frame = frame
        self.timeout_s = timeout_s
        self.deadband = deadband
        self.allowed_senders = tuple(allowed_senders)
        self.accepted = 0
        self.rejected_sender = 0
        self.rejected_target = 0
        self.rejected_value = 0
        self._stick = np.zeros(3)  # forward, right, up in [-1, 1] after the deadband
        self._wall: float | None = None
        self.last_source = ""

    @property
    def rejected(self) -> int:
        return self.rejected_sender + self.rejected_target + self.rejected_value

    def handle(self, msg: Any, source: str = "", wall_s: float | None = None) -> bool:
        """Feed one MANUAL_CONTROL; returns whether it was accepted."""
        if msg.get_srcSystem() not in self.allowed_senders:
            self.rejected_sender += 1
            return False
        if msg.target not in self.targets:
            self.rejected_target += 1
            return False
        if not (-1000 <= msg.x <= 1000 and -1000 <= msg.y <= 1000 and 0 <= msg.z <= 1000
                and -1000 <= msg.r <= 1000):
            # dropped, not clamped: an out-of-range axis means a broken or hostile sender, and clamping
            # would turn it into full stick; ArduCopter drops the whole packet when z < 0, too. The
            # previous command stays until human.timeout_s, then the input is zero.
            self.rejected_value += 1
            return False
        b = self.deadband
        self._stick = np.array([_deadband(msg.x / 1000.0, b), _deadband(msg.y / 1000.0, b),
                                _deadband((msg.z - 500) / 500.0, b)])
        self._wall = time.monotonic() if wall_s is None else wall_s
        self.accepted += 1
        self.last_source = source
        return True

    def new_leader(self, sysid: int) -> None:
        """Another vehicle leads (the leader was lost): it takes the human input; packets addressed to
        the old leader still steer, so the operator's joystick keeps working."""
        self.leader_sysid = sysid
        self.targets.add(sysid)

    def active(self, wall_s: float | None = None) -> bool:
        now = time.monotonic() if wall_s is None else wall_s
        return self._wall is not None and now - self._wall <= self.timeout_s and bool(np.any(self._stick))

    def velocity_enu(self, leader_yaw_ned_rad: float | None, wall_s: float | None = None) -> np.ndarray:
        """u(t) in the mission frame (ENU m/s); zero when stale or centred."""
        if not self.active(wall_s):
            return np.zeros(3)
        fwd, right, up = self._stick
        if self.frame == "heading":
            psi = 0.0 if leader_yaw_ned_rad is None else leader_yaw_ned_rad
        else:
            psi = 0.0  # stick forward = north
        c, s = math.cos(psi), math.sin(psi)
        north = c * fwd - s * right
        east = s * fwd + c * right
        u = np.array([east, north, up]) * self.max_speed_m_s
        speed = float(np.linalg.norm(u))
        if speed > self.max_speed_m_s:
            u *= self.max_speed_m_s / speed
        return u

    def counters(self) -> dict[str, int]:
        return {"accepted": self.accepted, "rejected_sender": self.rejected_sender,
                "rejected_target": self.rejected_target, "rejected_value": self.rejected_value}
