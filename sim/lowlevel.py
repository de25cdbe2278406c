"""Cascaded low-level flight control (paper section 2.2, after hector_quadrotor), compiled with numba.

Per vehicle, at the physics rate, all in world NED / body FRD:

1. position P: ``v_sp = K_p (p_sp - p) + v_ff`` near the target and a square-root law farther out,
   so that the vehicle can always stop at 0.7 x the acceleration limit (POSITION; a braking hold first
   flies ``v_sp = 0`` and latches the position where the vehicle has stopped);
2. velocity limits: horizontal norm <= max_horizontal_speed, climb <= max_climb, descent <= max_descent;
   then reference shaping: a reference ``v_r`` follows ``v_sp`` with acceleration at most
   max_horizontal_accel / max_vertical_accel (a step becomes a ramp, as ArduPilot/PX4 shape setpoints);
3. velocity PI with feed-forward: ``a_sp = K_v (v_r - v) + K_i int(v_r - v) + dv_r/dt + C |v_r| v_r / m``
   (the last term: the vehicle's own drag in still air; wind is left to the integrator).
   ACCELERATION mode: ``a_sp = acc_ff``;
4. tilt + thrust: the thrust direction is ``g e_z - a_sp``; its horizontal part is scaled so the tilt
   stays within max_tilt (vertical has priority); thrust magnitude = projection of
   ``m (g e_z - a_sp)`` on the current body z axis, clipped to [0, max_thrust];
5. attitude P on the quaternion error (reduced attitude + heading) -> body rate setpoint, plus yaw-rate
   feed-forward, clipped to the rate limits;
6. rate PID (derivative on the measured rate) -> angular acceleration, times inertia plus the
   gyroscopic term and the drag moment at the rate setpoint -> torques clipped to max_torque_xy /
   max_torque_z;
7. mixer inverse ``w^2 = B^-1 [T, tau]``; when a rotor would leave [motor_min^2, motor_max^2] the yaw
   torque is reduced first, then rotor speeds are clipped.

ATTITUDE mode replaces 1-4: roll / pitch setpoints (clipped to max_tilt) with the heading setpoint,
and thrust from a climb-rate PI divided by cos(tilt) (ALT_HOLD) or ``thrust_frac * max_thrust``
(STABILIZE). Heading, all modes: hold ``yaw_rad``, or integrate ``yaw_rate_rad_s`` into the heading
setpoint, which may lead the measured heading by at most YAW_MAX_LEAD_RAD.

Anti-windup: integrators freeze while their loop saturates (tilt limit for horizontal velocity,
thrust limit for vertical, torque limit or rotor saturation for the rates), are clamped to a fixed magnitude, and are
reset while the vehicle is landed or the motors are OFF / IDLE.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sim.params import VehicleParams
from sim.physics import rot, yaw_of

# modes (values of sim.fleet.Mode)
M_OFF = 0
M_IDLE = 1
M_POSITION = 2
M_VELOCITY = 3
M_ACCELERATION = 4
M_ATTITUDE = 5

# controller parameter vector (see controller_vector)
C_MASS = 0
C_JX = 1
C_JY = 2
C_JZ = 3
C_G = 4
C_W_MIN = 5
C_W_MAX = 6
C_MAX_THRUST = 7
C_MAX_TXY = 8
C_MAX_TZ = 9
C_MAX_TILT = 10
C_MAX_VH = 11
C_MAX_CLIMB = 12
C_MAX_DESCENT = 13
C_MAX_YAW_RATE = 14
C_MAX_RP_RATE = 15
C_POS_KP_XY = 16
C_POS_KP_Z = 17
C_VEL_KP_XY = 18
C_VEL_KI_XY = 19
C_VEL_KP_Z = 20
C_VEL_KI_Z = 21
C_VEL_I_LIM = 22
C_ATT_KP_RP = 23
C_ATT_KP_YAW = 24
C_RATE_KP_RP = 25
C_RATE_KI_RP = 26
C_RATE_KD_RP = 27
C_RATE_KP_YAW = 28
C_RATE_KI_YAW = 29
C_RATE_I_LIM = 30
C_CD_XY = 31
C_CD_Z = 32
C_MAX_ACC_XY = 33
C_MAX_ACC_Z = 34
C_CM_XY = 35
C_CM_Z = 36
N_CONTROLLER = 37

# per-vehicle target columns (Fleet writes them, the kernel reads them)
T_POS = 0  # 0..2 position setpoint NED
T_VEL = 3  # 3..5 velocity setpoint / feed-forward NED
T_ACC = 6  # 6..8 acceleration feed-forward NED
T_YAW = 9  # heading setpoint (integrated from T_YAW_RATE when T_YAW_IS_RATE)
T_YAW_RATE = 10
T_YAW_IS_RATE = 11  # 1.0: follow yaw rate; 0.0: hold T_YAW
T_ROLL = 12
T_PITCH = 13
T_CLIMB = 14  # climb rate (up positive) for ATTITUDE mode
T_THRUST = 15  # thrust fraction of max_thrust for ATTITUDE mode; NaN: use T_CLIMB
T_BRAKE = 16  # 1.0: POSITION mode brakes to a stop, then holds where it stopped
N_TARGET = 17

# per-vehicle controller state columns
S_VEL_I = 0  # 0..2 velocity integral [m/s^2]
S_RATE_I = 3  # 3..5 rate integral [rad/s^2]
S_RATE_PREV = 6  # 6..8 previous measured rate
S_RATE_D = 9  # 9..11 filtered rate derivative
S_THRUST = 12  # last commanded total thrust [N]
S_VREF = 13  # 13..15 shaped velocity reference (acceleration-limited copy of the setpoint)
S_VREF_OK = 16  # 0.0: (re)start the reference at the measured velocity
N_STATE = 17

BRAKE_STOP_SPEED_M_S = 0.1  # a braking hold latches its position below this speed
RATE_D_FILTER_S = 0.004  # time constant of the rate-derivative low-pass
YAW_MAX_LEAD_RAD = 0.5  # a yaw-rate setpoint leads the heading by at most this much
STOP_ACCEL_FRACTION = 0.7  # the position loop plans its stops with this share of the acceleration limit


def controller_vector(p: VehicleParams) -> np.ndarray:
    """Pack the controller parameters for the compiled kernel (indices C_*)."""
    c = np.zeros(N_CONTROLLER)
    c[C_MASS] = p.mass_kg
    c[C_JX], c[C_JY], c[C_JZ] = p.inertia_kg_m2
    c[C_G] = p.gravity_m_s2
    c[C_W_MIN] = p.motor_min_rad_s
    c[C_W_MAX] = p.motor_max_rad_s
    c[C_MAX_THRUST] = p.max_thrust_n
    c[C_MAX_TXY] = p.max_torque_xy_n_m
    c[C_MAX_TZ] = p.max_torque_z_n_m
    c[C_MAX_TILT] = p.max_tilt_rad
    c[C_MAX_VH] = p.max_horizontal_speed_m_s
    c[C_MAX_CLIMB] = p.max_climb_m_s
    c[C_MAX_DESCENT] = p.max_descent_m_s
    c[C_MAX_YAW_RATE] = p.max_yaw_rate_rad_s
    c[C_MAX_RP_RATE] = p.max_roll_pitch_rate_rad_s
    c[C_POS_KP_XY] = p.pos_kp_xy_per_s
    c[C_POS_KP_Z] = p.pos_kp_z_per_s
    c[C_VEL_KP_XY] = p.vel_kp_xy_per_s
    c[C_VEL_KI_XY] = p.vel_ki_xy_per_s2
    c[C_VEL_KP_Z] = p.vel_kp_z_per_s
    c[C_VEL_KI_Z] = p.vel_ki_z_per_s2
    c[C_VEL_I_LIM] = p.vel_i_limit_m_s2
    c[C_ATT_KP_RP] = p.att_kp_rp_per_s
    c[C_ATT_KP_YAW] = p.att_kp_yaw_per_s
    c[C_RATE_KP_RP] = p.rate_kp_rp_per_s
    c[C_RATE_KI_RP] = p.rate_ki_rp_per_s2
    c[C_RATE_KD_RP] = p.rate_kd_rp
    c[C_RATE_KP_YAW] = p.rate_kp_yaw_per_s
    c[C_RATE_KI_YAW] = p.rate_ki_yaw_per_s2
    c[C_RATE_I_LIM] = p.rate_i_limit_rad_s2
    # the controller knows the vehicle's drag (not the wind): feed-forward on the velocity setpoint
    c[C_CD_XY] = p.drag_coeff_xy
    c[C_CD_Z] = p.drag_coeff_z
    c[C_MAX_ACC_XY] = p.max_horizontal_accel_m_s2
    c[C_MAX_ACC_Z] = p.max_vertical_accel_m_s2
    c[C_CM_XY] = p.drag_moment_coeff_xy
    c[C_CM_Z] = p.drag_moment_coeff_z
    return c


def mixer_inverse(p: VehicleParams) -> np.ndarray:
    """B^-1 (4, 4): rotor speeds squared from [T, tau_x, tau_y, tau_z]."""
    return np.linalg.inv(p.allocation_matrix())


@numba.njit(inline="always", error_model="numpy")
def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(inline="always", error_model="numpy")
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@numba.njit(inline="always", error_model="numpy")
def _sqrt_ctrl(err: float, kp: float, acc: float) -> float:
    """Velocity for a position error: ``kp * err`` up to ``acc / kp^2``, then ``sqrt(2 acc (|err| - d/2))``.

    The sqrt branch is the speed from which ``acc`` stops the vehicle in the remaining distance (as
    ArduPilot's sqrt controller); both branches meet with equal value and slope.
    """
    lin = acc / (kp * kp)
    a = abs(err)
    if a <= lin:
        return kp * err
    v = math.sqrt(2.0 * acc * (a - 0.5 * lin))
    return v if err > 0.0 else -v


@numba.njit(error_model="numpy")
def quat_from_rot(r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
                  r20: float, r21: float, r22: float) -> tuple:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, w >= 0)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


@numba.njit(error_model="numpy")
def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple:
    """Quaternion of ZYX Euler angles (yaw, then pitch, then roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)


@numba.njit(error_model="numpy")
def control_vehicle(i: int, dt: float, cp: np.ndarray, mix: np.ndarray, mode: np.ndarray,
                    tgt: np.ndarray, cst: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                    quat: np.ndarray, rates: np.ndarray, landed: np.ndarray,
                    motor_cmd: np.ndarray) -> None:
    """One control step of vehicle ``i``: writes ``motor_cmd[i]`` and updates ``cst[i]`` / ``tgt[i]``."""
    md = mode[i]
    if md == M_OFF or md == M_IDLE:
        w_idle = 0.0 if md == M_OFF else cp[C_W_MIN]
        for k in range(4):
            motor_cmd[i, k] = w_idle
        for k in range(N_STATE):
            cst[i, k] = 0.0
        return

    m = cp[C_MASS]
    g = cp[C_G]
    on_ground = landed[i]
    if on_ground:
        # no integration against the floor
        for k in range(6):
            cst[i, k] = 0.0

    # heading setpoint: hold T_YAW, or integrate the commanded yaw rate into it
    qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
    yaw_rate_ff = 0.0
    if tgt[i, T_YAW_IS_RATE] != 0.0:
        yaw_rate_ff = _clip(tgt[i, T_YAW_RATE], -cp[C_MAX_YAW_RATE], cp[C_MAX_YAW_RATE])
        # the setpoint may lead the heading by at most YAW_MAX_LEAD_RAD: a rate the vehicle cannot
        # reach (yaw authority) must not wind the setpoint round the circle
        yaw = yaw_of(qw, qx, qy, qz)
        lead = _clip(_wrap(tgt[i, T_YAW] + yaw_rate_ff * dt - yaw), -YAW_MAX_LEAD_RAD, YAW_MAX_LEAD_RAD)
        tgt[i, T_YAW] = _wrap(yaw + lead)
    yaw_sp = tgt[i, T_YAW]

    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot(qw, qx, qy, qz)
    vx, vy, vz = vel[i, 0], vel[i, 1], vel[i, 2]

    if md == M_ATTITUDE:
        cst[i, S_VREF_OK] = 0.0
        tilt = cp[C_MAX_TILT]
        dw, dx, dy, dz = quat_from_euler(_clip(tgt[i, T_ROLL], -tilt, tilt), _clip(tgt[i, T_PITCH], -tilt, tilt),
                                         yaw_sp)
        tf = tgt[i, T_THRUST]
        if tf == tf:  # not NaN: direct thrust (STABILIZE)
            thrust = _clip(tf, 0.0, 1.0) * cp[C_MAX_THRUST]
        else:  # climb-rate hold (ALT_HOLD)
            vz_sp = _clip(-tgt[i, T_CLIMB], -cp[C_MAX_CLIMB], cp[C_MAX_DESCENT])
            ez = vz_sp - vz
            az = cp[C_VEL_KP_Z] * ez + cst[i, S_VEL_I + 2]
            thrust = m * (g - az) / max(r22, 0.5)
            if 0.0 < thrust < cp[C_MAX_THRUST] and not on_ground:
                cst[i, S_VEL_I + 2] = _clip(cst[i, S_VEL_I + 2] + cp[C_VEL_KI_Z] * ez * dt,
                                            -cp[C_VEL_I_LIM], cp[C_VEL_I_LIM])
            thrust = _clip(thrust, 0.0, cp[C_MAX_THRUST])
    else:
        if md == M_ACCELERATION:
            ax, ay, az = tgt[i, T_ACC], tgt[i, T_ACC + 1], tgt[i, T_ACC + 2]
            ex = 0.0
            ey = 0.0
            ez = 0.0
            cst[i, S_VREF_OK] = 0.0
        else:
            if md == M_POSITION:
                if tgt[i, T_BRAKE] != 0.0:
                    vxs, vys, vzs = 0.0, 0.0, 0.0
                    if vx * vx + vy * vy + vz * vz < BRAKE_STOP_SPEED_M_S**2:
                        tgt[i, T_POS] = pos[i, 0]
                        tgt[i, T_POS + 1] = pos[i, 1]
                        tgt[i, T_POS + 2] = pos[i, 2]
                        tgt[i, T_BRAKE] = 0.0
                else:
                    # P near the target, sqrt law farther out: the vehicle can always stop in time
                    ex_ = tgt[i, T_POS] - pos[i, 0]
                    ey_ = tgt[i, T_POS + 1] - pos[i, 1]
                    ez_ = tgt[i, T_POS + 2] - pos[i, 2]
                    eh = math.sqrt(ex_ * ex_ + ey_ * ey_)
                    gain_h = 0.0
                    if eh > 0.0:
                        gain_h = _sqrt_ctrl(eh, cp[C_POS_KP_XY], STOP_ACCEL_FRACTION * cp[C_MAX_ACC_XY]) / eh
                    vxs = gain_h * ex_ + tgt[i, T_VEL]
                    vys = gain_h * ey_ + tgt[i, T_VEL + 1]
                    vzs = _sqrt_ctrl(ez_, cp[C_POS_KP_Z], STOP_ACCEL_FRACTION * cp[C_MAX_ACC_Z]) + tgt[i, T_VEL + 2]
            else:
                vxs, vys, vzs = tgt[i, T_VEL], tgt[i, T_VEL + 1], tgt[i, T_VEL + 2]
            vh = math.sqrt(vxs * vxs + vys * vys)
            if vh > cp[C_MAX_VH]:
                vxs *= cp[C_MAX_VH] / vh
                vys *= cp[C_MAX_VH] / vh
            vzs = _clip(vzs, -cp[C_MAX_CLIMB], cp[C_MAX_DESCENT])
            # reference shaping: the reference velocity moves towards the setpoint with bounded
            # acceleration, and that acceleration is fed forward (a step becomes a ramp)
            if cst[i, S_VREF_OK] == 0.0:
                cst[i, S_VREF] = vx
                cst[i, S_VREF + 1] = vy
                cst[i, S_VREF + 2] = vz
                cst[i, S_VREF_OK] = 1.0
            if on_ground:
                cst[i, S_VREF] = 0.0
                cst[i, S_VREF + 1] = 0.0
                cst[i, S_VREF + 2] = min(cst[i, S_VREF + 2], 0.0)
            dvx = vxs - cst[i, S_VREF]
            dvy = vys - cst[i, S_VREF + 1]
            dvz = vzs - cst[i, S_VREF + 2]
            dvh = math.sqrt(dvx * dvx + dvy * dvy)
            step_h = cp[C_MAX_ACC_XY] * dt
            if dvh > step_h:
                dvx *= step_h / dvh
                dvy *= step_h / dvh
            dvz = _clip(dvz, -cp[C_MAX_ACC_Z] * dt, cp[C_MAX_ACC_Z] * dt)
            vxs = cst[i, S_VREF] + dvx
            vys = cst[i, S_VREF + 1] + dvy
            vzs = cst[i, S_VREF + 2] + dvz
            cst[i, S_VREF] = vxs
            cst[i, S_VREF + 1] = vys
            cst[i, S_VREF + 2] = vzs
            ex, ey, ez = vxs - vx, vys - vy, vzs - vz
            # feed-forward: reference acceleration + drag |v_ref| v_ref C / m (still air assumed;
            # the integrator takes the wind)
            dff = math.sqrt(vxs * vxs + vys * vys + vzs * vzs) / m
            ax = cp[C_VEL_KP_XY] * ex + cst[i, S_VEL_I] + cp[C_CD_XY] * dff * vxs + dvx / dt
            ay = cp[C_VEL_KP_XY] * ey + cst[i, S_VEL_I + 1] + cp[C_CD_XY] * dff * vys + dvy / dt
            az = cp[C_VEL_KP_Z] * ez + cst[i, S_VEL_I + 2] + cp[C_CD_Z] * dff * vzs + dvz / dt
        # thrust direction (per unit mass): g e_z - a_sp; body z points along it
        fx, fy, fz = -ax, -ay, g - az
        sat_z = False
        if fz < 0.1 * g:  # never ask for more than 0.9 g downward: keep the thrust vector up
            fz = 0.1 * g
            sat_z = True
        fh = math.sqrt(fx * fx + fy * fy)
        fh_max = fz * math.tan(cp[C_MAX_TILT])
        sat_xy = fh > fh_max
        if sat_xy:
            fx *= fh_max / fh
            fy *= fh_max / fh
        # thrust: projection of the demanded force on the current body z axis
        thrust = m * (fx * r02 + fy * r12 + fz * r22)
        if thrust > cp[C_MAX_THRUST] or thrust < 0.0:
            sat_z = True
            thrust = _clip(thrust, 0.0, cp[C_MAX_THRUST])
        if md != M_ACCELERATION and not on_ground:
            lim = cp[C_VEL_I_LIM]
            if not sat_xy:
                cst[i, S_VEL_I] = _clip(cst[i, S_VEL_I] + cp[C_VEL_KI_XY] * ex * dt, -lim, lim)
                cst[i, S_VEL_I + 1] = _clip(cst[i, S_VEL_I + 1] + cp[C_VEL_KI_XY] * ey * dt, -lim, lim)
            if not sat_z:
                cst[i, S_VEL_I + 2] = _clip(cst[i, S_VEL_I + 2] + cp[C_VEL_KI_Z] * ez * dt, -lim, lim)
        # desired attitude: body z along f, heading yaw_sp
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        zx, zy, zz = fx / fn, fy / fn, fz / fn
        cx, cy = math.cos(yaw_sp), math.sin(yaw_sp)
        # y_b = z_b x c (c = heading direction in the horizontal plane), x_b = y_b x z_b
        yx, yy, yz = -zz * cy, zz * cx, zx * cy - zy * cx
        yn = math.sqrt(yx * yx + yy * yy + yz * yz)
        yx, yy, yz = yx / yn, yy / yn, yz / yn
        xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
        dw, dx, dy, dz = quat_from_rot(xx, yx, zx, xy, yy, zy, xz, yz, zz)
    cst[i, S_THRUST] = thrust

    # attitude error q_e = q^-1 * q_d (body frame), shortest way round
    ew = qw * dw + qx * dx + qy * dy + qz * dz
    exq = qw * dx - qx * dw - qy * dz + qz * dy
    eyq = qw * dy + qx * dz - qy * dw - qz * dx
    ezq = qw * dz - qx * dy + qy * dx - qz * dw
    if ew < 0.0:
        exq, eyq, ezq = -exq, -eyq, -ezq
    rmax = cp[C_MAX_RP_RATE]
    ymax = cp[C_MAX_YAW_RATE]
    # yaw-rate feed-forward: world z rate expressed in body axes (third row of R)
    p_sp = _clip(2.0 * cp[C_ATT_KP_RP] * exq + r20 * yaw_rate_ff, -rmax, rmax)
    q_sp = _clip(2.0 * cp[C_ATT_KP_RP] * eyq + r21 * yaw_rate_ff, -rmax, rmax)
    r_sp = _clip(2.0 * cp[C_ATT_KP_YAW] * ezq + r22 * yaw_rate_ff, -ymax, ymax)

    # rate PID, derivative on the measurement (low-passed)
    p_, q_, r_ = rates[i, 0], rates[i, 1], rates[i, 2]
    kf = dt / (dt + RATE_D_FILTER_S)
    for k in range(3):
        w_now = rates[i, k]
        cst[i, S_RATE_D + k] += ((w_now - cst[i, S_RATE_PREV + k]) / dt - cst[i, S_RATE_D + k]) * kf
        cst[i, S_RATE_PREV + k] = w_now
    e_p, e_q, e_r = p_sp - p_, q_sp - q_, r_sp - r_
    al_p = cp[C_RATE_KP_RP] * e_p + cst[i, S_RATE_I] - cp[C_RATE_KD_RP] * cst[i, S_RATE_D]
    al_q = cp[C_RATE_KP_RP] * e_q + cst[i, S_RATE_I + 1] - cp[C_RATE_KD_RP] * cst[i, S_RATE_D + 1]
    al_r = cp[C_RATE_KP_YAW] * e_r + cst[i, S_RATE_I + 2]
    jx, jy, jz = cp[C_JX], cp[C_JY], cp[C_JZ]
    # torque = J alpha + w x J w + drag moment at the rate setpoint (feed-forward, eq. 2 M_d)
    wsp = math.sqrt(p_sp * p_sp + q_sp * q_sp + r_sp * r_sp)
    tx = jx * al_p + (jz - jy) * q_ * r_ + cp[C_CM_XY] * wsp * p_sp
    ty = jy * al_q + (jx - jz) * r_ * p_ + cp[C_CM_XY] * wsp * q_sp
    tz = jz * al_r + (jy - jx) * p_ * q_ + cp[C_CM_Z] * wsp * r_sp
    txy = cp[C_MAX_TXY]
    sat_p = abs(tx) > txy
    sat_q = abs(ty) > txy
    sat_r = abs(tz) > cp[C_MAX_TZ]
    tx = _clip(tx, -txy, txy)
    ty = _clip(ty, -txy, txy)
    tz = _clip(tz, -cp[C_MAX_TZ], cp[C_MAX_TZ])
    # mixer inverse; reduce yaw torque first when a rotor leaves its range
    lo = cp[C_W_MIN] * cp[C_W_MIN]
    hi = cp[C_W_MAX] * cp[C_W_MAX]
    scale = 1.0
    for k in range(4):
        base = mix[k, 0] * thrust + mix[k, 1] * tx + mix[k, 2] * ty
        yaw_part = mix[k, 3] * tz
        tot = base + yaw_part
        if tot > hi and yaw_part > 0.0:
            scale = min(scale, max(hi - base, 0.0) / yaw_part)
        elif tot < lo and yaw_part < 0.0:
            scale = min(scale, max(base - lo, 0.0) / -yaw_part)
    clipped = False
    for k in range(4):
        w2 = mix[k, 0] * thrust + mix[k, 1] * tx + mix[k, 2] * ty + mix[k, 3] * tz * scale
        if w2 < lo or w2 > hi:
            clipped = True
        motor_cmd[i, k] = math.sqrt(_clip(w2, lo, hi))
    # rate integrators freeze while their torque saturates, in the limiter or in the rotors
    if not on_ground:
        ilim = cp[C_RATE_I_LIM]
        if not (sat_p or clipped):
            cst[i, S_RATE_I] = _clip(cst[i, S_RATE_I] + cp[C_RATE_KI_RP] * e_p * dt, -ilim, ilim)
        if not (sat_q or clipped):
            cst[i, S_RATE_I + 1] = _clip(cst[i, S_RATE_I + 1] + cp[C_RATE_KI_RP] * e_q * dt, -ilim, ilim)
        if not (sat_r or clipped or scale < 1.0):
            cst[i, S_RATE_I + 2] = _clip(cst[i, S_RATE_I + 2] + cp[C_RATE_KI_YAW] * e_r * dt, -ilim, ilim)
