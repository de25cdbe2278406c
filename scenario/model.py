"""The scenario model: frozen, typed dataclasses, one per section of a scenario file.

Units are in the field names (``radius_m``, ``rate_hz``). The mission frame is ENU metres (x east,
y north, z up) around ``origin``. Built only by :mod:`scenario.load` (the YAML edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavio.geo import GeoOrigin
from scenario.yamlfile import KeyedFileError


class ConfigError(KeyedFileError):
    """A scenario file that cannot be read or does not match the schema."""


#: Geodetic origin of the mission ENU frame (WGS-84 degrees; altitude_m AMSL of mission z = 0): the same
#: type the simulator and the ground station project with.
Origin = GeoOrigin


@dataclass(frozen=True)
class Obstacle:
    center_m: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class Workspace:
    center_m: tuple[float, float, float]
    radius_m: float
    floor_z_m: float  # no vehicle may go below this height (mission frame z)
    obstacles: tuple[Obstacle, ...]


@dataclass(frozen=True)
class Edge:
    i: int
    j: int
    distance_m: float  # desired distance d*_ij


@dataclass(frozen=True)
class FormationSpec:
    edges: tuple[Edge, ...]
    enclosing_radius_m: float  # r_c: sphere around the centroid that holds every vehicle
    d_low_m: float  # collision distance, eq. 15-16
    d_up_m: float  # connectivity distance, eq. 15-17
    rho_inf_m: float  # steady-state bound, eq. 16-17
    lambda_per_s: float  # decay rate, eq. 16-17
    k_e: float  # gain of eq. 18
    feedforward: str  # "leader" (eq. 18 as printed) or "all"
    upper_bound: str  # "corrected" eq. 17 (ERRATA) or "as_printed" (negative at t = 0; refused by check)
    # initial positions relative to the leader's start; None means "best realization"
    offsets_m: tuple[tuple[float, float, float], ...] | None
    # who leads when the leader is lost (safety.on_vehicle_loss continue): vehicle indices in order, the
    # first remaining one leads; empty: the remaining follower closest to the lost leader's last position
    successors: tuple[int, ...] = ()


@dataclass(frozen=True)
class Navigation:
    k: float  # navigation-function exponent, eq. 8
    k_nf: float  # gain of eq. 10 (used only by the raw, un-normalized law)
    normalize: bool  # normalize and saturate the speed (ERRATA) instead of raw K_NF * grad
    max_speed_m_s: float  # limit of the leader's mixed-initiative command
    vehicle_max_speed_m_s: float  # limit of any vehicle's command (feed-forward + formation feedback)
    slow_radius_m: float  # speed ramps down linearly inside this distance of the goal
    max_accel_m_s2: float  # rate limit of the leader command (smooths waypoint switches)
    waypoint_tolerance_m: float  # ||p_c - w|| <= tolerance
    waypoints_m: tuple[tuple[float, float, float], ...]
    start_m: tuple[float, float, float]  # leader's initial hover position
    hold_after_last_s: float  # hover at the last waypoint before landing / ending


@dataclass(frozen=True)
class HumanSegment:
    """Constant human velocity from t_s for duration_s (mission time after engagement)."""

    t_s: float
    duration_s: float
    velocity_m_s: tuple[float, float, float]


@dataclass(frozen=True)
class Human:
    max_speed_m_s: float
    frame: str  # "world" (ENU) or "heading" (leader's heading frame)
    timeout_s: float  # stale input counts as zero after this
    deadband: float  # fraction of full stick
    clearance_band_m: tuple[float, float]  # r(p) = 0 at the first clearance, 1 at the second
    profile: tuple[HumanSegment, ...]  # scripted input (scenario 2); empty when none


@dataclass(frozen=True)
class Simulation:
    rate_hz: float  # control/integration rate of the in-process loop
    max_duration_s: float
    log_rate_hz: float


@dataclass(frozen=True)
class Vehicles:
    count: int
    system_ids: tuple[int, ...]
    links: tuple[str, ...]  # pymavlink URLs; empty: the simulator's default ports
    position_source: str  # "global" (project GLOBAL_POSITION_INT) or "local"
    local_offsets_m: tuple[tuple[float, float, float], ...] | None  # ENU offset of each local origin
    radius_m: float = 0.4  # collision sphere of one vehicle: two touch at 2 * radius_m (the contact distance)
    position_sigma_m: float = 0.0  # 1-sigma error of a reported position, per axis (estimator + GPS)
    brake_accel_m_s2: float = 2.5  # deceleration of a vehicle stopping on its own (setpoint timeout)


@dataclass(frozen=True)
class Safety:
    warn_bound_ratio: float
    hold_bound_ratio: float
    land_bound_ratio: float
    min_pair_distance_m: float
    stale_telemetry_s: float
    geofence_margin_m: float
    max_tilt_deg: float  # a vehicle tilted beyond this has lost control (motor failure?)
    tracking_error_xy_m_s: float  # horizontal velocity error that counts as "not following its command"
    tracking_error_z_m_s: float  # vertical velocity error that counts as "not following its command"
    max_yaw_rate_rad_s: float  # turning faster while commanded yaw rate 0 counts as "not following"
    tracking_time_s: float  # how long a vehicle may be off its command before it counts as lost
    max_link_loss: float  # fraction of a vehicle's recent packets missing before its link counts as degraded
    setpoint_timeout_s: float = 1.1  # GUID_TIMEOUT / COM_OF_LOSS_T the ground station sets on every vehicle
    contact_margin_m: float = 0.1  # kept on top of the contact distance and the position uncertainty
    max_relative_speed_m_s: float = 0.2  # any two vehicles' commanded velocities differ by at most this
    max_late_ticks: int = 3  # this many control ticks in a row that each skipped one: hold
    max_tick_late_s: float = 0.25  # a control tick later than this (vehicle seconds) means hold
    land_clearance_m: float = 3.0  # before landing, the others hold this far (horizontally) from a lost/faulty one
    # what a lost vehicle (silent, motor loss, mode switch, tilt, degraded link) does to the mission:
    # "land_all" holds and lands every vehicle; "continue" isolates it and re-plans over the rest (gcs.replanning)
    on_vehicle_loss: str = "continue"
    # continue: restarted PPC bounds must contain every current edge error by this much on top of the
    # position uncertainty u (metres), else the re-planned formation does not start (and all land)
    restart_margin_m: float = 0.1


@dataclass(frozen=True)
class GroundControl:
    rate_hz: float
    takeoff_altitude_m: float
    ready_timeout_s: float
    command_timeout_s: float
    command_retries: int
    hover_tolerance_m: float


FAULT_KINDS = ("silent", "motor", "mode", "gust")


@dataclass(frozen=True)
class Fault:
    """A scripted fault for the simulator, at simulated time ``t_s`` since the simulator started.

    kinds: ``silent`` (vehicle stops sending and receiving MAVLink for ``duration_s``, or for good when
    None), ``motor`` (rotor ``motor`` drops to ``thrust_factor``), ``mode`` (switched to ``mode``, a mode
    name of the simulated autopilot, as a pilot taking over would), ``gust`` (wind ``velocity_m_s``, mission
    ENU, for ``duration_s``, on ``vehicle`` or on every vehicle when None).

    Checked on construction (:class:`FaultError`), whoever builds it: the scenario loader or a program.
    The vehicle index is checked against the fleet by whoever knows its size.
    """

    t_s: float
    kind: str
    vehicle: int | None
    duration_s: float | None = None
    motor: int | None = None
    thrust_factor: float | None = None
    mode: str | None = None
    velocity_m_s: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        def bad(field: str, problem: str) -> FaultError:
            return FaultError(self.t_s, field, problem)

        if self.kind not in FAULT_KINDS:
            raise bad("kind", f"must be one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if not _finite(self.t_s) or self.t_s < 0:
            raise bad("t_s", f"must be a finite number >= 0, got {self.t_s!r}")
        if self.vehicle is None and self.kind != "gust":
            raise bad("vehicle", f"is required for a {self.kind} fault")
        if self.vehicle is not None and (isinstance(self.vehicle, bool) or not isinstance(self.vehicle, int)
                                         or self.vehicle < 0):
            raise bad("vehicle", f"must be a vehicle index, got {self.vehicle!r}")
        if self.duration_s is not None and (not _finite(self.duration_s) or self.duration_s <= 0):
            raise bad("duration_s", f"must be > 0, got {self.duration_s!r}")
        if self.kind == "motor":
            if isinstance(self.motor, bool) or not isinstance(self.motor, int) or not 0 <= self.motor <= 3:
                raise bad("motor", f"must be a rotor index 0..3, got {self.motor!r}")
            if self.thrust_factor is None:
                object.__setattr__(self, "thrust_factor", 0.0)
            elif not _finite(self.thrust_factor) or not 0.0 <= self.thrust_factor <= 1.0:
                raise bad("thrust_factor", f"must be within 0..1, got {self.thrust_factor!r}")
        elif self.kind == "mode":
            if not isinstance(self.mode, str) or not self.mode:
                raise bad("mode", "must be a mode name such as LOITER")
            object.__setattr__(self, "mode", self.mode.upper())
        elif self.kind == "gust":
            v = self.velocity_m_s
            if v is None or len(v) != 3 or not all(_finite(x) for x in v):
                raise bad("velocity_m_s", "is required for a gust: 3 finite numbers, mission ENU m/s")
            object.__setattr__(self, "velocity_m_s", tuple(float(x) for x in v))
            if self.duration_s is None:
                raise bad("duration_s", "is required for a gust")


class FaultError(ValueError):
    """A fault that cannot be applied: ``field`` names what is wrong."""

    def __init__(self, t_s: float, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"fault at t = {t_s} s: {field} {problem}")


def _finite(x: object) -> bool:
    return not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    origin: Origin
    workspace: Workspace
    formation: FormationSpec
    navigation: Navigation
    human: Human
    simulation: Simulation
    vehicles: Vehicles
    safety: Safety
    gcs: GroundControl
    description: str = ""
    faults: tuple[Fault, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_vehicles(self) -> int:
        return self.vehicles.count

    def start_positions(self) -> np.ndarray:
        """(n, 3) initial hover positions in the mission frame (leader first).

        Uses ``formation.offsets_m`` when given; otherwise the caller should place the best
        realization (see ``control.rigidity.best_realization``) and this raises.
        """
        if self.formation.offsets_m is None:
            raise ValueError(f"{self.path}: formation.offsets_m is not set")
        return np.asarray(self.navigation.start_m) + np.asarray(self.formation.offsets_m)

    def ground_positions(self) -> np.ndarray:
        """(n, 3) where each vehicle stands before take-off: under its hover position, on the floor."""
        p = self.start_positions().copy()
        p[:, 2] = self.workspace.floor_z_m
        return p
