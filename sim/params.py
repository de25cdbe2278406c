"""Vehicle parameters: a YAML vehicle file read once into a frozen dataclass.

Units are in the key names. The file has five sections (``airframe``, ``rotors``,
``aerodynamics``, ``limits``, ``controller``); every key is required, unknown keys are errors,
and every problem raises :class:`VehicleFileError` naming the file, the key and the problem.
The default file is ``sim/hector_quadrotor.yaml`` (the paper's hector_quadrotor numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from scenario.yamlfile import KeyedFileError, read_yaml

DEFAULT_VEHICLE_FILE = Path(__file__).with_name("hector_quadrotor.yaml")


class VehicleFileError(KeyedFileError):
    """A vehicle file that cannot be read or does not match the schema."""


@dataclass(frozen=True)
class VehicleParams:
    """One quadrotor model: rigid body, rotors, drag, limits and low-level controller gains.

    Frames: body FRD (x forward, y right, z down), world NED. Rotor numbering: for ``"+"``
    1 front, 2 right, 3 back, 4 left (paper eq. 2); for ``"x"`` ArduPilot/PX4 quad-X order
    1 front-right, 2 back-left, 3 front-left, 4 back-right.
    """

    # airframe
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]  # diagonal (ixx, iyy, izz), body FRD
    arm_length_m: float  # centre of mass to each rotor axis
    frame: str  # "+" or "x"
    radius_m: float  # collision sphere radius
    gravity_m_s2: float
    # rotors: thrust C_T w^2, reaction torque C_Q w^2 (paper eq. 2)
    thrust_coeff: float  # N / (rad/s)^2
    torque_coeff: float  # N m / (rad/s)^2
    motor_time_constant_s: float  # first-order lag of rotor speed
    motor_min_rad_s: float  # armed idle speed; flight commands never go below it
    motor_max_rad_s: float
    # aerodynamics: F_d = -C |v_air| v_air (body axes), M_d = -C_m |w| w (paper eq. 2)
    drag_coeff_xy: float  # N / (m/s)^2
    drag_coeff_z: float  # N / (m/s)^2
    drag_moment_coeff_xy: float  # N m / (rad/s)^2
    drag_moment_coeff_z: float  # N m / (rad/s)^2
    # limits
    max_thrust_n: float
    max_torque_xy_n_m: float
    max_torque_z_n_m: float
    max_tilt_rad: float
    max_horizontal_speed_m_s: float
    max_climb_m_s: float
    max_descent_m_s: float
    max_yaw_rate_rad_s: float
    max_roll_pitch_rate_rad_s: float
    max_horizontal_accel_m_s2: float  # the velocity reference moves at most this fast
    max_vertical_accel_m_s2: float
    # controller gains
    pos_kp_xy_per_s: float
    pos_kp_z_per_s: float
    vel_kp_xy_per_s: float
    vel_ki_xy_per_s2: float
    vel_kp_z_per_s: float
    vel_ki_z_per_s2: float
    vel_i_limit_m_s2: float
    att_kp_rp_per_s: float
    att_kp_yaw_per_s: float
    rate_kp_rp_per_s: float
    rate_ki_rp_per_s2: float
    rate_kd_rp: float
    rate_kp_yaw_per_s: float
    rate_ki_yaw_per_s2: float
    rate_i_limit_rad_s2: float
    source: str = "<built in>"  # file it was read from

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def hover_rad_s(self) -> float:
        """Rotor speed at which four healthy rotors carry the weight: sqrt(m g / (4 C_T))."""
        return math.sqrt(self.weight_n / (4.0 * self.thrust_coeff))

    @property
    def max_rotor_thrust_n(self) -> float:
        """Total thrust of four rotors at motor_max_rad_s."""
        return 4.0 * self.thrust_coeff * self.motor_max_rad_s**2

    def rotor_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotor positions (4, 2) in body x, y [m] and spin signs (4,).

        Sign +1: the rotor turns counter-clockwise seen from above, so its reaction torque on the
        body is +C_Q w^2 about body z (down), i.e. it yaws the body clockwise (positive yaw).
        """
        arm = self.arm_length_m
        if self.frame == "+":
            xy = np.array([[arm, 0.0], [0.0, arm], [-arm, 0.0], [0.0, -arm]])
            # paper eq. 2: yaw torque -M1 + M2 - M3 + M4
            spin = np.array([-1.0, 1.0, -1.0, 1.0])
        else:
            d = arm / math.sqrt(2.0)
            xy = np.array([[d, d], [-d, -d], [d, -d], [-d, d]])
            # ArduPilot/PX4 quad-X: motors 1, 2 counter-clockwise, 3, 4 clockwise
            spin = np.array([1.0, 1.0, -1.0, -1.0])
        return xy, spin

    def allocation_matrix(self) -> np.ndarray:
        """B (4, 4) with [T, tau_x, tau_y, tau_z] = B @ w^2 (thrust along -z at r = (x, y, 0))."""
        xy, spin = self.rotor_geometry()
        ct, cq = self.thrust_coeff, self.torque_coeff
        # r x F with F = (0, 0, -T): tau_x = -y T, tau_y = x T
        return np.vstack([np.full(4, ct), -xy[:, 1] * ct, xy[:, 0] * ct, spin * cq])


# section -> keys; value kind: "pos" (> 0), "nonneg" (>= 0), "vec3pos", "frame"
_SCHEMA: dict[str, dict[str, str]] = {
    "airframe": {"mass_kg": "pos", "inertia_kg_m2": "vec3pos", "arm_length_m": "pos", "frame": "frame",
                 "radius_m": "pos", "gravity_m_s2": "pos"},
    "rotors": {"thrust_coeff": "pos", "torque_coeff": "pos", "motor_time_constant_s": "pos",
               "motor_min_rad_s": "nonneg", "motor_max_rad_s": "pos"},
    "aerodynamics": {"drag_coeff_xy": "nonneg", "drag_coeff_z": "nonneg", "drag_moment_coeff_xy": "nonneg",
                     "drag_moment_coeff_z": "nonneg"},
    "limits": {"max_thrust_n": "pos", "max_torque_xy_n_m": "pos", "max_torque_z_n_m": "pos",
               "max_tilt_rad": "pos", "max_horizontal_speed_m_s": "pos", "max_climb_m_s": "pos",
               "max_descent_m_s": "pos", "max_yaw_rate_rad_s": "pos", "max_roll_pitch_rate_rad_s": "pos",
               "max_horizontal_accel_m_s2": "pos", "max_vertical_accel_m_s2": "pos"},
    "controller": {"pos_kp_xy_per_s": "pos", "pos_kp_z_per_s": "pos", "vel_kp_xy_per_s": "pos",
                   "vel_ki_xy_per_s2": "nonneg", "vel_kp_z_per_s": "pos", "vel_ki_z_per_s2": "nonneg",
                   "vel_i_limit_m_s2": "nonneg", "att_kp_rp_per_s": "pos", "att_kp_yaw_per_s": "pos",
                   "rate_kp_rp_per_s": "pos", "rate_ki_rp_per_s2": "nonneg", "rate_kd_rp": "nonneg",
                   "rate_kp_yaw_per_s": "pos", "rate_ki_yaw_per_s2": "nonneg",
                   "rate_i_limit_rad_s2": "nonneg"},
}


def _number(path: Path, key: str, value: Any, kind: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise VehicleFileError(path, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise VehicleFileError(path, key, f"must be finite, got {v}")
    if kind == "pos" and v <= 0.0:
        raise VehicleFileError(path, key, f"must be > 0, got {v}")
    if kind == "nonneg" and v < 0.0:
        raise VehicleFileError(path, key, f"must be >= 0, got {v}")
    return v


def _value(path: Path, key: str, value: Any, kind: str) -> Any:
    if kind == "frame":
        if value not in ("+", "x"):
            raise VehicleFileError(path, key, f"must be '+' or 'x', got {value!r}")
        return value
    if kind == "vec3pos":
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise VehicleFileError(path, key, f"must be a list of 3 numbers, got {value!r}")
        return tuple(_number(path, key, x, "pos") for x in value)
    return _number(path, key, value, kind)


def params_from_dict(data: Any, path: str | Path = "<dict>") -> VehicleParams:
    """Validate a parsed vehicle file (sections as in ``_SCHEMA``) and build the parameters."""
    path = Path(path)
    if not isinstance(data, dict):
        raise VehicleFileError(path, "", f"must be a mapping of sections, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_SCHEMA))
    if unknown:
        raise VehicleFileError(path, unknown[0], f"unknown section (allowed: {', '.join(_SCHEMA)})")
    values: dict[str, Any] = {}
    for section, keys in _SCHEMA.items():
        if section not in data:
            raise VehicleFileError(path, section, "required section is missing")
        body = data[section]
        if not isinstance(body, dict):
            raise VehicleFileError(path, section, f"must be a mapping, got {type(body).__name__}")
        extra = sorted(set(body) - set(keys))
        if extra:
            raise VehicleFileError(path, f"{section}.{extra[0]}", "unknown key")
        for key, kind in keys.items():
            if key not in body:
                raise VehicleFileError(path, f"{section}.{key}", "required key is missing")
            values[key] = _value(path, f"{section}.{key}", body[key], kind)
    params = VehicleParams(**values, source=str(path))
    _check_consistency(params, path)
    return params


def _check_consistency(p: VehicleParams, path: Path) -> None:
    """Cross-field checks: a model the controller cannot fly is refused, not flown badly."""
    if p.motor_min_rad_s >= p.motor_max_rad_s:
        raise VehicleFileError(path, "rotors.motor_min_rad_s",
                               f"must be below motor_max_rad_s ({p.motor_max_rad_s}), got {p.motor_min_rad_s}")
    if p.max_rotor_thrust_n <= p.weight_n:
        raise VehicleFileError(path, "rotors.motor_max_rad_s",
                               f"four rotors give {p.max_rotor_thrust_n:.2f} N at full speed, not more than "
                               f"the weight {p.weight_n:.2f} N: the vehicle cannot fly")
    if p.max_thrust_n <= p.weight_n:
        raise VehicleFileError(path, "limits.max_thrust_n",
                               f"{p.max_thrust_n} N does not exceed the weight {p.weight_n:.2f} N")
    idle_thrust = 4.0 * p.thrust_coeff * p.motor_min_rad_s**2
    if idle_thrust >= p.weight_n:
        raise VehicleFileError(path, "rotors.motor_min_rad_s",
                               f"idle thrust {idle_thrust:.2f} N lifts the vehicle (weight {p.weight_n:.2f} N)")
    if p.max_tilt_rad >= math.pi / 2:
        raise VehicleFileError(path, "limits.max_tilt_rad", f"must be below pi/2, got {p.max_tilt_rad}")


def load_vehicle_params(path: str | Path | None = None) -> VehicleParams:
    """Read a vehicle file; ``None`` reads the default ``sim/hector_quadrotor.yaml``.

    Raises :class:`VehicleFileError` (a ``ValueError``) naming the file, the key and the problem.
    """
    p = DEFAULT_VEHICLE_FILE if path is None else Path(path)
    return params_from_dict(read_yaml(p, VehicleFileError), p)


def param_names() -> list[str]:
    """Every parameter field name (for tools that list or override parameters)."""
    return [f.name for f in fields(VehicleParams) if f.name != "source"]
