"""A fleet of simulated quadrotors: physics + low-level control for all vehicles in one compiled loop.

Frames: world NED metres around a common simulator origin (x north, y east, z down); body FRD;
yaw = heading, 0 north, clockwise positive (MAVLink); quaternions (w, x, y, z), body -> world.

The state lives in numpy arrays of shape (n, ...). ``set_mode`` / ``set_target`` only write rows of
those arrays; ``step`` runs the numba kernel ``_run`` that, for every physics step and vehicle,
updates the wind, runs the controller (:mod:`sim.lowlevel`) and then the rigid body
(:mod:`sim.physics`, semi-implicit Euler). Targets persist until changed; ``set_mode`` never
changes a target except that entering POSITION may zero a stale ``vel_ned`` feed-forward (see
``Fleet.set_mode``). Wind at vehicle i = mean + gust (shared or per vehicle) + a per-vehicle offset
(``set_wind_offset``, used for scripted local gusts).
"""

from __future__ import annotations

import enum
import hashlib
import math
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from sim import lowlevel as ll
from sim.lowlevel import control_vehicle
from sim.params import VehicleParams
from sim.physics import physics_vector, step_vehicle
from sim.wind import WindModel, gust_step, seed_states

LANDED_MAX_SPEED_M_S = 0.3  # `landed` is also reported for a vehicle touching the floor this slowly


class Mode(enum.IntEnum):
    """Low-level control mode of one vehicle."""

    OFF = 0  # disarmed: motors commanded 0 (spin down with lag)
    IDLE = 1  # armed: motors at idle speed (motor_min_rad_s), no lift
    POSITION = 2  # hold pos_ned (+ vel_ned feed-forward), yaw_rad or yaw_rate
    VELOCITY = 3  # track vel_ned (world NED), hold yaw_rad or follow yaw_rate_rad_s
    ACCELERATION = 4  # acc_ned feed-forward (tilt / thrust from it), yaw as above
    ATTITUDE = 5  # roll_rad, pitch_rad, yaw (rate), climb_rate_m_s or thrust_frac


@numba.njit(cache=True, error_model="numpy")
def _run(n_steps: int, dt: float, pp: np.ndarray, cp: np.ndarray, mix: np.ndarray,
         rotor_x: np.ndarray, rotor_y: np.ndarray, spin: np.ndarray, ground_z: float,
         pos: np.ndarray, vel: np.ndarray, quat: np.ndarray, rates: np.ndarray, motor: np.ndarray,
         acc: np.ndarray, landed: np.ndarray, touchdown: np.ndarray, motor_cmd: np.ndarray,
         health: np.ndarray, mode: np.ndarray, tgt: np.ndarray, cst: np.ndarray,
         wind_mean: np.ndarray, gust: np.ndarray, rng: np.ndarray, gust_a: float, gust_b_xy: float,
         gust_b_z: float, gusts_shared: bool, wind_off: np.ndarray, wind_now: np.ndarray) -> None:
    n = pos.shape[0]
    gusty = gust_b_xy > 0.0 or gust_b_z > 0.0
    for _ in range(n_steps):
        if gusty:
            if gusts_shared:
                gust_step(gust, rng, 0, gust_a, gust_b_xy, gust_b_z)
            else:
                for i in range(n):
                    gust_step(gust, rng, i, gust_a, gust_b_xy, gust_b_z)
        for i in range(n):
            j = 0 if gusts_shared else i
            wx = wind_mean[0] + gust[j, 0] + wind_off[i, 0]
            wy = wind_mean[1] + gust[j, 1] + wind_off[i, 1]
            wz = wind_mean[2] + gust[j, 2] + wind_off[i, 2]
            control_vehicle(i, dt, cp, mix, mode, tgt, cst, pos, vel, quat, rates, landed, motor_cmd)
            step_vehicle(i, dt, pp, rotor_x, rotor_y, spin, ground_z, pos, vel, quat, rates, motor, acc,
                         landed, touchdown, motor_cmd, health, wx, wy, wz)
    for i in range(n):
        j = 0 if gusts_shared else i
        wind_now[i, 0] = wind_mean[0] + gust[j, 0] + wind_off[i, 0]
        wind_now[i, 1] = wind_mean[1] + gust[j, 1] + wind_off[i, 1]
        wind_now[i, 2] = wind_mean[2] + gust[j, 2] + wind_off[i, 2]


_KERNEL_SOURCES = ("fleet.py", "lowlevel.py", "physics.py", "wind.py")


def _bind_cache_to_sources(dispatcher: object) -> None:
    """Make the on-disk numba cache of ``dispatcher`` depend on every kernel source file.

    numba keys a cached function on its own file only, so an edit to ``physics.py`` would leave a
    stale compiled ``_run`` behind. We replace that key by a hash of all kernel sources.
    """
    digest = hashlib.sha256()
    here = Path(__file__).parent
    for name in _KERNEL_SOURCES:
        digest.update((here / name).read_bytes())
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_source_stamp"):
        raise RuntimeError("numba's cache layout changed: sim.fleet cannot key its kernel cache; "
                           "update _bind_cache_to_sources for this numba version")
    cache_file._source_stamp = ("sim-kernel", digest.hexdigest())


_bind_cache_to_sources(_run)


def _vec(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _scalar(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


class Fleet:
    """n quadrotors sharing one parameter set, one ground plane and one wind model.

    Vehicles start landed at ``start_ned`` with z set to the ground (``ground_down_m``, NED down),
    disarmed (``Mode.OFF``), heading ``yaw_rad`` (default 0, north).
    """

    def __init__(self, params: VehicleParams, start_ned: np.ndarray, *, yaw_rad: np.ndarray | None = None,
                 physics_hz: float = 1000.0, ground_down_m: float = 0.0, wind: WindModel | None = None,
                 seed: int = 0) -> None:
        start = np.array(start_ned, dtype=float)
        if start.ndim != 2 or start.shape[1] != 3 or start.shape[0] < 1:
            raise ValueError(f"start_ned must have shape (n, 3) with n >= 1, got {start.shape}")
        if not np.all(np.isfinite(start)):
            raise ValueError("start_ned must be finite")
        physics_hz = _scalar("physics_hz", physics_hz)
        if physics_hz < 500.0:
            raise ValueError(f"physics_hz must be >= 500 (stiff rotor and rate loops), got {physics_hz}")
        self.params = params
        self.n = int(start.shape[0])
        self.physics_hz = physics_hz
        self.dt_s = 1.0 / physics_hz
        self.ground_down_m = _scalar("ground_down_m", ground_down_m)
        self.wind = wind if wind is not None else WindModel()
        self.seed = int(seed)
        self._steps = 0
        self._remainder_s = 0.0
        n = self.n
        yaw = np.zeros(n) if yaw_rad is None else _vec("yaw_rad", np.broadcast_to(yaw_rad, (n,)), (n,))

        self._pp = physics_vector(params)
        self._cp = ll.controller_vector(params)
        self._mix = np.ascontiguousarray(ll.mixer_inverse(params))
        xy, spin = params.rotor_geometry()
        self._rotor_x = np.ascontiguousarray(xy[:, 0])
        self._rotor_y = np.ascontiguousarray(xy[:, 1])
        self._spin = np.ascontiguousarray(spin)

        self._pos = start.copy()
        self._pos[:, 2] = self.ground_down_m
        self._vel = np.zeros((n, 3))
        self._quat = np.zeros((n, 4))
        self._quat[:, 0] = np.cos(0.5 * yaw)
        self._quat[:, 3] = np.sin(0.5 * yaw)
        self._rates = np.zeros((n, 3))
        self._motor = np.zeros((n, 4))
        self._acc = np.zeros((n, 3))
        self._landed = np.ones(n, dtype=np.bool_)
        self._touchdown = np.zeros(n)
        self._motor_cmd = np.zeros((n, 4))
        self._health = np.ones((n, 4))
        self._mode = np.zeros(n, dtype=np.int64)
        self._tgt = np.zeros((n, ll.N_TARGET))
        self._tgt[:, ll.T_POS:ll.T_POS + 3] = self._pos
        self._tgt[:, ll.T_YAW] = yaw
        self._tgt[:, ll.T_THRUST] = np.nan
        self._cst = np.zeros((n, ll.N_STATE))
        self._vel_fresh = np.zeros(n, dtype=np.bool_)  # vel_ned set since the last step

        w = self.wind
        self._wind_mean = np.array(w.mean_ned_m_s, dtype=float)
        self._gust = np.zeros((n, 3))
        self._rng = seed_states(self.seed, n)
        a = math.exp(-self.dt_s / w.gust_time_constant_s)
        self._gust_a = a
        self._gust_b_xy = w.gust_std_m_s * math.sqrt(1.0 - a * a)
        self._gust_b_z = self._gust_b_xy * w.vertical_gust_scale
        self._wind_off = np.zeros((n, 3))  # per-vehicle extra wind (scripted gusts), world NED
        self._wind_now = np.tile(self._wind_mean, (n, 1))

    # ---------------------------------------------------------------- state (read-only copies)
    @property
    def t_s(self) -> float:
        """Simulated seconds since start (whole physics steps)."""
        return self._steps * self.dt_s

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def pos_ned(self) -> np.ndarray:
        return self._pos.copy()

    @property
    def vel_ned(self) -> np.ndarray:
        return self._vel.copy()

    @property
    def acc_ned(self) -> np.ndarray:
        """Kinematic acceleration dv/dt, world NED [m/s^2] (0 at hover, (0, 0, +g) in free fall)."""
        return self._acc.copy()

    @property
    def specific_force_frd(self) -> np.ndarray:
        """What an accelerometer reads, body FRD [m/s^2]: R^T (acc - g e_z); (0, 0, -g) at rest."""
        f = self._acc.copy()
        f[:, 2] -= self.params.gravity_m_s2
        return np.einsum("nji,nj->ni", self._rotations(), f)

    @property
    def quat_wxyz(self) -> np.ndarray:
        return self._quat.copy()

    @property
    def euler_rad(self) -> np.ndarray:
        """(n, 3) roll, pitch, yaw (ZYX), rad; yaw in (-pi, pi]."""
        w, x, y, z = self._quat.T
        roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return np.stack([roll, pitch, yaw], axis=1)

    @property
    def rates_frd(self) -> np.ndarray:
        return self._rates.copy()

    @property
    def motor_rad_s(self) -> np.ndarray:
        return self._motor.copy()

    @property
    def landed(self) -> np.ndarray:
        """(n,) bool: resting on the floor, or touching it slower than LANDED_MAX_SPEED_M_S."""
        touching = self._pos[:, 2] >= self.ground_down_m - 1e-9
        slow = np.linalg.norm(self._vel, axis=1) < LANDED_MAX_SPEED_M_S
        return self._landed | (touching & slow)

    @property
    def mode(self) -> np.ndarray:
        return self._mode.copy()

    @property
    def thrust_n(self) -> np.ndarray:
        """(n,) total rotor thrust now [N] (with rotor health)."""
        return self.params.thrust_coeff * np.sum(self._health * self._motor**2, axis=1)

    @property
    def thrust_cmd_n(self) -> np.ndarray:
        """(n,) total thrust the controller last asked for [N] (0 when OFF / IDLE)."""
        return self._cst[:, ll.S_THRUST].copy()

    @property
    def touchdown_speed_m_s(self) -> np.ndarray:
        """(n,) speed at the last contact with the floor from above [m/s] (0 before any)."""
        return self._touchdown.copy()

    @property
    def motor_health(self) -> np.ndarray:
        """(n, 4) thrust factor per rotor set by :meth:`set_motor_health` (1 = healthy)."""
        return self._health.copy()

    @property
    def wind_ned(self) -> np.ndarray:
        """(n, 3) wind velocity at each vehicle now [m/s]."""
        return self._wind_now.copy()

    @property
    def yaw_setpoint_rad(self) -> np.ndarray:
        return self._tgt[:, ll.T_YAW].copy()

    def _rotations(self) -> np.ndarray:
        w, x, y, z = self._quat.T
        r = np.empty((self.n, 3, 3))
        r[:, 0, 0] = 1 - 2 * (y * y + z * z)
        r[:, 0, 1] = 2 * (x * y - w * z)
        r[:, 0, 2] = 2 * (x * z + w * y)
        r[:, 1, 0] = 2 * (x * y + w * z)
        r[:, 1, 1] = 1 - 2 * (x * x + z * z)
        r[:, 1, 2] = 2 * (y * z - w * x)
        r[:, 2, 0] = 2 * (x * z - w * y)
        r[:, 2, 1] = 2 * (y * z + w * x)
        r[:, 2, 2] = 1 - 2 * (x * x + y * y)
        return r

    # ---------------------------------------------------------------- commands
    def _check_index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= int(i) < self.n:
            raise IndexError(f"vehicle index must be an int in 0..{self.n - 1}, got {i!r}")
        return int(i)

    def set_mode(self, i: int, mode: Mode) -> None:
        """Switch vehicle i's control mode; targets are kept, with one exception.

        Entering POSITION from another mode zeroes the ``vel_ned`` feed-forward unless ``vel_ned``
        was set since the last ``step``: a velocity target left over from VELOCITY mode would
        otherwise become a permanent position offset. So both ``set_target(pos, vel); set_mode``
        and ``set_mode; set_target(pos, vel)`` keep the new feed-forward.
        """
        i = self._check_index(i)
        try:
            m = Mode(mode)
        except ValueError as exc:
            raise ValueError(f"unknown mode {mode!r}; use sim.fleet.Mode") from exc
        if m == Mode.POSITION and self._mode[i] != int(Mode.POSITION) and not self._vel_fresh[i]:
            self._tgt[i, ll.T_VEL:ll.T_VEL + 3] = 0.0
        self._mode[i] = int(m)

    def set_target(self, i: int, *, pos_ned: Sequence[float] | np.ndarray | None = None,
                   vel_ned: Sequence[float] | np.ndarray | None = None,
                   acc_ned: Sequence[float] | np.ndarray | None = None, yaw_rad: float | None = None,
                   yaw_rate_rad_s: float | None = None, roll_rad: float | None = None,
                   pitch_rad: float | None = None, climb_rate_m_s: float | None = None,
                   thrust_frac: float | None = None) -> None:
        """Set targets of vehicle i; ``None`` leaves a target unchanged.

        ``yaw_rad`` (hold a heading) and ``yaw_rate_rad_s`` (turn, starting from the current heading)
        are exclusive, and so are ``climb_rate_m_s`` (up positive) and ``thrust_frac`` (0..1 of
        max_thrust_n) for ATTITUDE mode. Setting ``pos_ned`` ends a braking ``hold``.
        """
        i = self._check_index(i)
        if yaw_rad is not None and yaw_rate_rad_s is not None:
            raise ValueError("yaw_rad and yaw_rate_rad_s are exclusive: give one")
        if climb_rate_m_s is not None and thrust_frac is not None:
            raise ValueError("climb_rate_m_s and thrust_frac are exclusive: give one")
        row = self._tgt[i]
        new = row.copy()
        fresh = False
        if pos_ned is not None:
            new[ll.T_POS:ll.T_POS + 3] = _vec("pos_ned", pos_ned, (3,))
            new[ll.T_BRAKE] = 0.0
        if vel_ned is not None:
            new[ll.T_VEL:ll.T_VEL + 3] = _vec("vel_ned", vel_ned, (3,))
            fresh = True
        if acc_ned is not None:
            new[ll.T_ACC:ll.T_ACC + 3] = _vec("acc_ned", acc_ned, (3,))
        if yaw_rad is not None:
            y = _scalar("yaw_rad", yaw_rad)
            new[ll.T_YAW] = (y + math.pi) % (2.0 * math.pi) - math.pi
            new[ll.T_YAW_IS_RATE] = 0.0
        if yaw_rate_rad_s is not None:
            if row[ll.T_YAW_IS_RATE] == 0.0:
                new[ll.T_YAW] = float(self.euler_rad[i, 2])  # turn from where the nose points now
            new[ll.T_YAW_RATE] = _scalar("yaw_rate_rad_s", yaw_rate_rad_s)
            new[ll.T_YAW_IS_RATE] = 1.0
        if roll_rad is not None:
            new[ll.T_ROLL] = _scalar("roll_rad", roll_rad)
        if pitch_rad is not None:
            new[ll.T_PITCH] = _scalar("pitch_rad", pitch_rad)
        if climb_rate_m_s is not None:
            new[ll.T_CLIMB] = _scalar("climb_rate_m_s", climb_rate_m_s)
            new[ll.T_THRUST] = np.nan
        if thrust_frac is not None:
            f = _scalar("thrust_frac", thrust_frac)
            if not 0.0 <= f <= 1.0:
                raise ValueError(f"thrust_frac must be in [0, 1], got {f}")
            new[ll.T_THRUST] = f
        row[:] = new  # all or nothing: a bad argument above leaves the targets untouched
        if fresh:
            self._vel_fresh[i] = True

    def set_velocity_targets(self, vel_ned: np.ndarray, mask: np.ndarray | None = None) -> None:
        """``vel_ned`` (n, 3), world NED m/s, for every vehicle at once (or those where ``mask`` (n,) is
        true): the same as ``set_target(i, vel_ned=vel_ned[i])`` for each, with one validation instead of
        n (the in-process closed loop sets them 100 times a simulated second)."""
        v = _vec("vel_ned", vel_ned, (self.n, 3))
        if mask is None:
            self._tgt[:, ll.T_VEL:ll.T_VEL + 3] = v
            self._vel_fresh[:] = True
            return
        m = np.asarray(mask, dtype=bool)
        if m.shape != (self.n,):
            raise ValueError(f"mask must have shape ({self.n},), got {m.shape}")
        self._tgt[m, ll.T_VEL:ll.T_VEL + 3] = v[m]
        self._vel_fresh[m] = True

    def hold(self, i: int) -> None:
        """POSITION mode: brake to a stop (velocity 0), then hold where stopped, at the current heading."""
        i = self._check_index(i)
        row = self._tgt[i]
        row[ll.T_POS:ll.T_POS + 3] = self._pos[i]
        row[ll.T_VEL:ll.T_VEL + 3] = 0.0
        row[ll.T_YAW] = float(self.euler_rad[i, 2])
        row[ll.T_YAW_IS_RATE] = 0.0
        row[ll.T_BRAKE] = 1.0
        self._mode[i] = int(Mode.POSITION)

    def set_motor_health(self, i: int, factors: Sequence[float] | np.ndarray) -> None:
        """Thrust (and reaction torque) factor per rotor, 1 = healthy, 0 = rotor lost."""
        i = self._check_index(i)
        f = _vec("factors", factors, (4,))
        if np.any(f < 0.0) or np.any(f > 1.0):
            raise ValueError(f"motor health factors must be in [0, 1], got {f.tolist()}")
        self._health[i] = f

    def set_wind(self, mean_ned_m_s: Sequence[float] | np.ndarray) -> None:
        """Change the mean wind (world NED, m/s) from the next step on; gusts continue."""
        self._wind_mean[:] = _vec("mean_ned_m_s", mean_ned_m_s, (3,))

    def set_wind_offset(self, i: int, offset_ned_m_s: Sequence[float] | np.ndarray) -> None:
        """Extra wind on vehicle i only (world NED, m/s), added to the mean and the gusts from the next
        step on until changed (a scripted local gust; ``(0, 0, 0)`` ends it)."""
        i = self._check_index(i)
        self._wind_off[i] = _vec("offset_ned_m_s", offset_ned_m_s, (3,))

    @property
    def wind_offset_ned(self) -> np.ndarray:
        """(n, 3) the per-vehicle extra wind set by :meth:`set_wind_offset` [m/s]."""
        return self._wind_off.copy()

    def place(self, i: int, pos_ned: Sequence[float] | np.ndarray, *,
              vel_ned: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              motor_rad_s: float | None = None) -> None:
        """Put vehicle i at ``pos_ned`` with ``vel_ned``, level, heading ``yaw_rad`` (scenario set-up
        and tests). Above the ground it is airborne with rotors at ``motor_rad_s`` (default: hover
        speed); at or below the ground it is put landed on the ground. Controller state is reset and
        the position / yaw targets are set to the new pose (the mode is unchanged)."""
        i = self._check_index(i)
        p = _vec("pos_ned", pos_ned, (3,))
        v = _vec("vel_ned", vel_ned, (3,))
        yaw = _scalar("yaw_rad", yaw_rad)
        w = self.params.hover_rad_s if motor_rad_s is None else _scalar("motor_rad_s", motor_rad_s)
        if not 0.0 <= w <= self.params.motor_max_rad_s:
            raise ValueError(f"motor_rad_s must be in [0, {self.params.motor_max_rad_s}], got {w}")
        airborne = p[2] < self.ground_down_m
        if not airborne:
            p[2] = self.ground_down_m
            v[:] = 0.0
            w = 0.0 if motor_rad_s is None else w
        self._pos[i] = p
        self._vel[i] = v
        self._quat[i] = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
        self._rates[i] = 0.0
        self._acc[i] = 0.0
        self._motor[i] = w
        self._motor_cmd[i] = w
        self._landed[i] = not airborne
        self._cst[i] = 0.0
        self._tgt[i, ll.T_POS:ll.T_POS + 3] = p
        self._tgt[i, ll.T_VEL:ll.T_VEL + 3] = 0.0
        self._tgt[i, ll.T_YAW] = (yaw + math.pi) % (2.0 * math.pi) - math.pi
        self._tgt[i, ll.T_YAW_IS_RATE] = 0.0
        self._tgt[i, ll.T_BRAKE] = 0.0

    # ---------------------------------------------------------------- time
    def step(self, n_steps: int = 1) -> None:
        """Advance every vehicle by ``n_steps`` physics steps (n_steps / physics_hz seconds)."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 0:
            raise ValueError(f"n_steps must be an int >= 0, got {n_steps!r}")
        if n_steps == 0:
            return
        _run(int(n_steps), self.dt_s, self._pp, self._cp, self._mix, self._rotor_x, self._rotor_y,
             self._spin, self.ground_down_m, self._pos, self._vel, self._quat, self._rates, self._motor,
             self._acc, self._landed, self._touchdown, self._motor_cmd, self._health, self._mode,
             self._tgt, self._cst, self._wind_mean, self._gust, self._rng, self._gust_a,
             self._gust_b_xy, self._gust_b_z, self.wind.shared_gusts, self._wind_off, self._wind_now)
        self._steps += int(n_steps)
        self._vel_fresh[:] = False

    def advance(self, dt_s: float) -> int:
        """Advance by as many whole physics steps as fit in ``dt_s`` plus the carried remainder.

        Returns the number of steps run; the fraction left over is kept for the next call, so
        repeated calls track the caller's clock without drift.
        """
        dt = _scalar("dt_s", dt_s)
        if dt < 0.0:
            raise ValueError(f"dt_s must be >= 0, got {dt}")
        total = self._remainder_s + dt
        n = int(math.floor(total * self.physics_hz + 1e-9))
        self._remainder_s = max(total - n * self.dt_s, 0.0)
        self.step(n)
        return n

    # ---------------------------------------------------------------- contacts
    def contacts(self, obstacles_ned: np.ndarray, radii_m: np.ndarray) -> list[tuple[int, str]]:
        """Current overlaps: (i, "obstacle k") when vehicle i's sphere (params.radius_m) touches
        sphere obstacle k, and (i, "vehicle j") for i < j when two vehicle spheres overlap."""
        obs = np.asarray(obstacles_ned, dtype=float).reshape(-1, 3)
        rad = np.asarray(radii_m, dtype=float).reshape(-1)
        if rad.shape[0] != obs.shape[0]:
            raise ValueError(f"{obs.shape[0]} obstacles but {rad.shape[0]} radii")
        pairs = _overlaps(self._pos, obs, rad, float(self.params.radius_m))
        out = [(i, f"vehicle {k}" if k >= 0 else f"obstacle {-1 - k}") for i, k in pairs.tolist()]
        out.sort()
        return out


@numba.njit(cache=True)
def _overlaps(p: np.ndarray, obs: np.ndarray, rad: np.ndarray, r: float) -> np.ndarray:
    # the server checks contacts every chunk: at 200 vehicles the (n, n, 3) numpy version was 1.8 ms
    # of each 10 ms chunk. Rows (i, j) for vehicle pairs i < j, (i, -1 - k) for obstacle k.
    n, m = p.shape[0], obs.shape[0]
    out = []
    for i in range(n):
        for k in range(m):
            lim = rad[k] + r
            dx, dy, dz = p[i, 0] - obs[k, 0], p[i, 1] - obs[k, 1], p[i, 2] - obs[k, 2]
            if dx * dx + dy * dy + dz * dz < lim * lim:
                out.append((i, -1 - k))
        for j in range(i + 1, n):
            dx, dy, dz = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1], p[i, 2] - p[j, 2]
            if dx * dx + dy * dy + dz * dz < 4.0 * r * r:
                out.append((i, j))
    res = np.empty((len(out), 2), dtype=np.int64)
    for q in range(len(out)):
        res[q, 0], res[q, 1] = out[q]
    return res
