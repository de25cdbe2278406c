"""Rigid-body quadrotor physics (paper eq. 1-2), one vehicle per call, compiled with numba.

Frames: world NED (x north, y east, z down), body FRD. Quaternion ``q = (w, x, y, z)`` rotates
body vectors into the world: ``v_world = R(q) v_body``. Rates ``(p, q, r)`` are body FRD.

Model, per vehicle:
- rotor speed: first-order lag ``w' = (w_cmd - w) / tau``, integrated exactly over a step, clipped
  to ``[0, motor_max_rad_s]``; thrust ``T_k = h_k C_T w_k^2`` along body -z, reaction torque
  ``h_k s_k C_Q w_k^2`` about body z (``h_k`` rotor health factor, ``s_k`` spin sign);
- force (body): thrust + quadratic drag ``-diag(C_xy, C_xy, C_z) |v_air| v_air`` on the air-relative
  velocity (eq. 2, ``F_d``); gravity added in the world frame;
- moment (body): rotor moments + drag moment ``-diag(C_mxy, C_mxy, C_mz) |w| w`` (eq. 2 prints
  ``w_dot`` there; hector_quadrotor and physics use the body rate ``w``) - gyroscopic ``w x J w``.

Integration: semi-implicit (symplectic) Euler at the fixed physics rate: velocity and rates are
updated from the forces at the start of the step, then position from the new velocity and the
attitude by the exact exponential map of the new body rate, ``q <- q * exp(w dt / 2)``, followed by
renormalization.

Ground contact (plane ``z = ground_z``, NED so the vehicle's z may never exceed it): a vehicle
that reaches the plane is held on it; it becomes *landed* when the net force presses it into the
ground, and then rests there level (roll = pitch = 0, yaw kept), with zero velocity and rates.
A landed vehicle lifts off only in a step where the vertical thrust exceeds its weight.
Not modelled: ground effect, blade flapping and rotor induced drag (beyond the quadratic body drag),
battery sag, landing-gear dynamics (the centre of mass rests on the ground plane), friction when
sliding on the floor while not landed.
``acc`` is the kinematic acceleration ``dv/dt`` in world NED (zero at hover and when landed, +g
in free fall); the specific force an IMU measures is ``R^T (acc - g e_z)``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sim.params import VehicleParams

# indices into the physics parameter vector (see physics_vector)
P_MASS = 0
P_JX = 1
P_JY = 2
P_JZ = 3
P_G = 4
P_CT = 5
P_CQ = 6
P_TAU_M = 7
P_W_MAX = 8
P_CD_XY = 9
P_CD_Z = 10
P_CM_XY = 11
P_CM_Z = 12
N_PHYSICS = 13


def physics_vector(p: VehicleParams) -> np.ndarray:
    """Pack the physical parameters for the compiled kernel (indices P_*)."""
    v = np.zeros(N_PHYSICS)
    v[P_MASS] = p.mass_kg
    v[P_JX], v[P_JY], v[P_JZ] = p.inertia_kg_m2
    v[P_G] = p.gravity_m_s2
    v[P_CT] = p.thrust_coeff
    v[P_CQ] = p.torque_coeff
    v[P_TAU_M] = p.motor_time_constant_s
    v[P_W_MAX] = p.motor_max_rad_s
    v[P_CD_XY] = p.drag_coeff_xy
    v[P_CD_Z] = p.drag_coeff_z
    v[P_CM_XY] = p.drag_moment_coeff_xy
    v[P_CM_Z] = p.drag_moment_coeff_z
    return v


@numba.njit(inline="always", error_model="numpy")
def rot(qw: float, qx: float, qy: float, qz: float) -> tuple:
    """Rotation matrix body -> world of a unit quaternion, row-major 9-tuple."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


@numba.njit(inline="always", error_model="numpy")
def yaw_of(qw: float, qx: float, qy: float, qz: float) -> float:
    """Heading (ZYX yaw) of a quaternion, rad in (-pi, pi], 0 north, clockwise positive."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@numba.njit(error_model="numpy")
def step_vehicle(i: int, dt: float, pp: np.ndarray, rotor_x: np.ndarray, rotor_y: np.ndarray,
                 spin: np.ndarray, ground_z: float,
                 pos: np.ndarray, vel: np.ndarray, quat: np.ndarray, rates: np.ndarray,
                 motor: np.ndarray, acc: np.ndarray, landed: np.ndarray, touchdown: np.ndarray,
                 motor_cmd: np.ndarray, health: np.ndarray, wx: float, wy: float, wz: float) -> None:
    """Advance vehicle ``i`` by ``dt`` (semi-implicit Euler, see module docstring), in place."""
    m = pp[P_MASS]
    g = pp[P_G]
    # rotors: exact first-order lag over the step
    k_lag = 1.0 - math.exp(-dt / pp[P_TAU_M])
    thrust = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for k in range(4):
        w = motor[i, k] + (motor_cmd[i, k] - motor[i, k]) * k_lag
        w = min(max(w, 0.0), pp[P_W_MAX])
        motor[i, k] = w
        w2h = w * w * health[i, k]
        t_k = pp[P_CT] * w2h
        thrust += t_k
        tx -= rotor_y[k] * t_k  # r x F with F = (0, 0, -T)
        ty += rotor_x[k] * t_k
        tz += spin[k] * pp[P_CQ] * w2h

    qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot(qw, qx, qy, qz)
    # drag on the air-relative velocity, body axes (eq. 2, F_d)
    ax_ = vel[i, 0] - wx
    ay_ = vel[i, 1] - wy
    az_ = vel[i, 2] - wz
    speed = math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
    bx = r00 * ax_ + r10 * ay_ + r20 * az_
    by = r01 * ax_ + r11 * ay_ + r21 * az_
    bz = r02 * ax_ + r12 * ay_ + r22 * az_
    fbx = -pp[P_CD_XY] * speed * bx
    fby = -pp[P_CD_XY] * speed * by
    fbz = -pp[P_CD_Z] * speed * bz - thrust
    # world acceleration (eq. 1): R F / m + g e_z
    awx = (r00 * fbx + r01 * fby + r02 * fbz) / m
    awy = (r10 * fbx + r11 * fby + r12 * fbz) / m
    awz = (r20 * fbx + r21 * fby + r22 * fbz) / m + g

    if landed[i]:
        # resting level on the floor: lift off only when thrust beats weight (awz < 0 is upward)
        if awz >= 0.0:
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            vel[i, 2] = 0.0
            rates[i, 0] = 0.0
            rates[i, 1] = 0.0
            rates[i, 2] = 0.0
            acc[i, 0] = 0.0
            acc[i, 1] = 0.0
            acc[i, 2] = 0.0
            pos[i, 2] = ground_z
            return
        landed[i] = False

    # rotational dynamics (eq. 1): J w' = M - w x J w, with drag moment
    p_, q_, r_ = rates[i, 0], rates[i, 1], rates[i, 2]
    jx, jy, jz = pp[P_JX], pp[P_JY], pp[P_JZ]
    wn = math.sqrt(p_ * p_ + q_ * q_ + r_ * r_)
    mx = tx - pp[P_CM_XY] * wn * p_ - (jz - jy) * q_ * r_
    my = ty - pp[P_CM_XY] * wn * q_ - (jx - jz) * r_ * p_
    mz = tz - pp[P_CM_Z] * wn * r_ - (jy - jx) * p_ * q_

    # semi-implicit Euler: velocities first, then positions / attitude from the new velocities
    vel[i, 0] += awx * dt
    vel[i, 1] += awy * dt
    vel[i, 2] += awz * dt
    acc[i, 0] = awx
    acc[i, 1] = awy
    acc[i, 2] = awz
    p_ += mx / jx * dt
    q_ += my / jy * dt
    r_ += mz / jz * dt
    rates[i, 0] = p_
    rates[i, 1] = q_
    rates[i, 2] = r_
    pos[i, 0] += vel[i, 0] * dt
    pos[i, 1] += vel[i, 1] * dt
    pos[i, 2] += vel[i, 2] * dt

    # q <- q * exp(w dt / 2)
    wn = math.sqrt(p_ * p_ + q_ * q_ + r_ * r_)
    half = 0.5 * wn * dt
    if wn > 1e-12:
        s = math.sin(half) / wn
        dw, dx, dy, dz = math.cos(half), p_ * s, q_ * s, r_ * s
        nw = qw * dw - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * dw + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * dw + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * dw
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        quat[i, 0] = nw * inv
        quat[i, 1] = nx * inv
        quat[i, 2] = ny * inv
        quat[i, 3] = nz * inv

    # ground contact: never below the floor
    if pos[i, 2] >= ground_z:
        pos[i, 2] = ground_z
        if vel[i, 2] > 0.0:
            touchdown[i] = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2)
            vel[i, 2] = 0.0
        if awz >= 0.0:
            # pressed into the floor: come to rest, level, heading kept
            landed[i] = True
            yaw = yaw_of(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
            quat[i, 0] = math.cos(0.5 * yaw)
            quat[i, 1] = 0.0
            quat[i, 2] = 0.0
            quat[i, 3] = math.sin(0.5 * yaw)
            vel[i, 0] = 0.0
            vel[i, 1] = 0.0
            rates[i, 0] = 0.0
            rates[i, 1] = 0.0
            rates[i, 2] = 0.0
            acc[i, 0] = 0.0
            acc[i, 1] = 0.0
            acc[i, 2] = 0.0
