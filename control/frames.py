"""Frame conventions, in one place.

- Mission frame: ENU metres around the scenario origin (x east, y north, z up). All of
  ``control/`` works in it.
- MAVLink local frames are NED (x north, y east, z down); yaw is a heading in NED: 0 = north,
  positive clockwise seen from above.
- Heading frame (what autopilots mean by "body" velocity, MAV_FRAME_BODY_NED = 8): the NED frame
  turned by yaw only: x forward (nose direction projected on the horizontal), y right, z down.
"""

from __future__ import annotations

import numpy as np

# v_ned = M_ENU_TO_NED @ v_enu (a swap of x/y and a sign flip of z; its own inverse)
M_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(..., 3) ENU vectors to NED."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """(..., 3) NED vectors to ENU (the same swap)."""
    return enu_to_ned(v)


def yaw_ned_to_enu(yaw_ned_rad: np.ndarray | float) -> np.ndarray | float:
    """NED heading (0 north, clockwise) to the ENU angle of the nose from the x (east) axis, counter-clockwise."""
    return np.pi / 2 - np.asarray(yaw_ned_rad)


def world_to_heading_frd(v_enu: np.ndarray, yaw_ned_rad: np.ndarray) -> np.ndarray:
    """Eq. 21 with the rotation reduced to yaw: world ENU velocities (n, 3) to heading-frame (fwd, right, down).

    Autopilots rotate BODY_NED velocity setpoints by yaw only (MAVLINK.md), so the inverse applied here
    uses yaw only too; roll and pitch of the vehicle do not enter.
    """
    v_ned = enu_to_ned(v_enu)
    c = np.cos(yaw_ned_rad)
    s = np.sin(yaw_ned_rad)
    fwd = c * v_ned[..., 0] + s * v_ned[..., 1]
    right = -s * v_ned[..., 0] + c * v_ned[..., 1]
    return np.stack([fwd, right, v_ned[..., 2]], axis=-1)


def heading_frd_to_world(v_frd: np.ndarray, yaw_ned_rad: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_heading_frd`: heading-frame (fwd, right, down) to world ENU."""
    v_frd = np.asarray(v_frd, dtype=float)
    c = np.cos(yaw_ned_rad)
    s = np.sin(yaw_ned_rad)
    north = c * v_frd[..., 0] - s * v_frd[..., 1]
    east = s * v_frd[..., 0] + c * v_frd[..., 1]
    return np.stack([east, north, -v_frd[..., 2]], axis=-1)
