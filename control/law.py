"""The whole control law of one step, for the ground station and the in-process simulator alike.

newest positions -> waypoint sequencing on the centroid -> navigation velocity of the leader
(eq. 8-10, normalized) -> human blend (eq. 11-13) -> rate limit -> PPC feedback (eq. 14-20) +
feed-forward (eq. 18) -> per-vehicle speed limit -> relative-speed limit (any two commands differ by at
most ``max_relative_speed``: what bounds how far vehicles drift apart flying blind on their last
setpoints, :func:`control.checks.physical_findings`). The heading-frame rotation of eq. 21 is applied
by the caller (``control.frames.world_to_heading_frd``) with each vehicle's own yaw.

Pure math: time is passed in, nothing is read from a clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from control.blend import human_weight
from control.navigation import SphereWorld, clearance, leader_velocity, raw_leader_velocity
from control.ppc import Bounds, ppc_velocity

FEEDFORWARD_MODES = ("leader", "all")


@dataclass(frozen=True)
class ControlSpec:
    n: int
    edge_i: np.ndarray  # (l,) int
    edge_j: np.ndarray  # (l,) int
    bounds: Bounds
    k_e: float
    feedforward: str  # "leader": eq. 18 as printed (I_L selects the leader); "all": every vehicle
    world: SphereWorld  # inflated by r_c
    k: float
    k_nf: float
    normalize: bool
    max_speed: float  # leader's mixed-initiative command limit (m/s)
    vehicle_max_speed: float  # any vehicle's command limit (m/s)
    slow_radius: float
    max_accel: float  # rate limit of the leader command (m/s^2)
    waypoints: np.ndarray  # (W, 3)
    waypoint_tolerance: float
    human_band: tuple[float, float]
    leader: int = 0
    # any two vehicles' commands differ by at most this (m/s); None or inf: no limit
    max_relative_speed: float | None = None
    # the leader navigates to waypoint - goal_offset: the centroid's offset from the leader, so that the
    # centroid (section 4.2's waypoint rule) reaches the waypoint when the leader is not at the centroid
    # (a formation re-planned after a loss, issue 15); None: to the waypoint itself
    goal_offset: np.ndarray | None = None
    # where the navigation function (eq. 8-10) and the human weight (eq. 12) are evaluated: at the leader
    # (the paper), or at the centroid of all vehicles, a virtual leader, for a formation that lost its
    # leader and keeps its shape about the hole it left (issue 15; every vehicle gets the feed-forward)
    nav_point: str = "leader"

    def __post_init__(self) -> None:
        if self.feedforward not in FEEDFORWARD_MODES:
            raise ValueError(f"feedforward must be one of {FEEDFORWARD_MODES}, got {self.feedforward!r}")
        if len(self.edge_i) != len(self.edge_j) or len(self.edge_i) != len(self.bounds.d_star):
            raise ValueError("edge_i, edge_j and d_star must have the same length")
        if len(self.edge_i) and (max(self.edge_i.max(), self.edge_j.max()) >= self.n
                                 or min(self.edge_i.min(), self.edge_j.min()) < 0):
            raise ValueError(f"edge indices must lie in 0..{self.n - 1}")
        if len(self.waypoints) == 0:
            raise ValueError("at least one waypoint is needed")
        if self.nav_point not in ("leader", "centroid"):
            raise ValueError(f"nav_point must be 'leader' or 'centroid', got {self.nav_point!r}")
        if self.nav_point == "centroid" and self.feedforward != "all":
            raise ValueError("nav_point 'centroid' needs feedforward 'all': no vehicle is at the navigation point")
        if self.max_relative_speed is not None and not self.max_relative_speed > 0:
            raise ValueError(f"max_relative_speed must be > 0 or None, got {self.max_relative_speed!r}")


@dataclass
class ControlOutput:
    velocity_enu: np.ndarray  # (n, 3) world-frame command per vehicle
    leader_nav_enu: np.ndarray  # (3,) eq. 10 (normalized) before the blend
    human_weight: float  # r(p_L), eq. 12
    human_enu: np.ndarray  # (3,) r * u actually added
    leader_command_enu: np.ndarray  # (3,) v_L_mi after rate and speed limit
    waypoint_index: int  # current goal (len(waypoints) when all are reached; goal stays the last)
    waypoints_reached_s: list[float | None]
    mission_complete: bool
    edge_i: np.ndarray
    edge_j: np.ndarray
    distance_m: np.ndarray
    error_m: np.ndarray
    rho_low_m: np.ndarray
    rho_up_m: np.ndarray
    bound_ratio: np.ndarray
    violations: int  # edges outside their bounds at this step
    leader_clearance_m: float  # to the inflated free-space boundary
    saturated: bool  # a vehicle command was cut by vehicle_max_speed
    relative_limited: bool = False  # a vehicle command was pulled towards the fleet mean by max_relative_speed

    @property
    def max_bound_ratio(self) -> float:
        return float(self.bound_ratio.max()) if len(self.bound_ratio) else 0.0


@dataclass
class FormationController:
    """Stateful only in what the law needs between steps: the goal index and the rate-limited command."""

    spec: ControlSpec
    _t0: float | None = None
    _goal: int = 0
    _command: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _reached: list[float | None] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._reached = [None] * len(self.spec.waypoints)

    def engage(self, t_s: float = 0.0) -> None:
        """Start the prescribed-performance clock: rho(t) counts from here (t = 0 of eq. 16-17)."""
        self._t0 = float(t_s)
        self._goal = 0
        self._command = np.zeros(3)
        self._reached = [None] * len(self.spec.waypoints)

    def resume(self, t_s: float, goal: int, reached: list[float | None]) -> None:
        """Engage at ``t_s`` (a new t = 0 of eq. 16-17) keeping the mission's waypoint progress: after a
        re-plan (issue 15) the formation goes on from waypoint ``goal`` with ``reached`` carried over."""
        if not 0 <= goal <= len(self.spec.waypoints) or len(reached) != len(self.spec.waypoints):
            raise ValueError(f"goal {goal} / {len(reached)} reached times do not fit "
                             f"{len(self.spec.waypoints)} waypoints")
        self.engage(t_s)
        self._goal = int(goal)
        self._reached = list(reached)

    @property
    def engaged(self) -> bool:
        return self._t0 is not None

    def check_initial(self, positions_enu: np.ndarray) -> list[str]:
        """Edges outside their t = 0 bounds (-rho_low(0) < e(0) < rho_up(0)); empty when PPC may start."""
        s = self.spec
        p = np.asarray(positions_enu, dtype=float)
        dist = np.linalg.norm(p[s.edge_i] - p[s.edge_j], axis=-1)
        e = dist - s.bounds.d_star
        rl, ru = s.bounds.rho_low(0.0), s.bounds.rho_up(0.0)
        bad = np.nonzero((e <= -rl) | (e >= ru))[0]
        return [f"edge ({s.edge_i[k]}, {s.edge_j[k]}): distance {dist[k]:.3f} m, error {e[k]:+.3f} m "
                f"outside (-{rl[k]:.3f}, {ru[k]:.3f})" for k in bad]

    def step(self, t_s: float, positions_enu: np.ndarray, human_u_enu: np.ndarray | None, dt_s: float
             ) -> ControlOutput:
        if self._t0 is None:
            raise RuntimeError("engage() the controller before stepping it")
        s = self.spec
        t = float(t_s) - self._t0
        p = np.asarray(positions_enu, dtype=float)
        if p.shape != (s.n, 3):
            raise ValueError(f"positions must have shape ({s.n}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions contain NaN or infinity")
        u = np.zeros(3) if human_u_enu is None else np.asarray(human_u_enu, dtype=float)

        # waypoint rule of section 4.2 on the centroid (ERRATA: mean over all N + 1 vehicles)
        centroid = p.mean(axis=0)
        n_wp = len(s.waypoints)
        while self._goal < n_wp and np.linalg.norm(centroid - s.waypoints[self._goal]) <= s.waypoint_tolerance:
            self._reached[self._goal] = t
            self._goal += 1
        goal = s.waypoints[min(self._goal, n_wp - 1)]
        if s.goal_offset is not None:
            goal = goal - s.goal_offset

        p_l = centroid if s.nav_point == "centroid" else p[s.leader]
        if s.normalize:
            v_nav = leader_velocity(p_l, goal, s.world, s.k, s.max_speed, s.slow_radius)
        else:
            v_nav = np.nan_to_num(raw_leader_velocity(p_l, goal, s.world, s.k, s.k_nf))
        r = float(human_weight(p_l, s.world, s.human_band))  # eq. 12
        v_mi = v_nav + r * u  # eq. 11
        v_mi = _limit_norm(v_mi, s.max_speed)
        # rate limit: smooths waypoint switches and human steps (ERRATA: jumps up to 0.9 m/s)
        self._command = self._command + _limit_norm(v_mi - self._command, s.max_accel * max(dt_s, 0.0))

        ppc = ppc_velocity(p, t, s.edge_i, s.edge_j, s.bounds, s.k_e)
        v = ppc.velocity.copy()
        if s.feedforward == "all":
            v += self._command
        else:  # eq. 18 as printed: I_L v_L_mi, leader only
            v[s.leader] += self._command
        speeds = np.linalg.norm(v, axis=-1)
        saturated = bool(np.any(speeds > s.vehicle_max_speed))
        if saturated:
            v *= np.minimum(1.0, s.vehicle_max_speed / np.maximum(speeds, 1e-12))[:, None]
        v, relative_limited = limit_relative_speed(v, s.max_relative_speed)

        return ControlOutput(
            velocity_enu=v, leader_nav_enu=v_nav, human_weight=r, human_enu=r * u,
            leader_command_enu=self._command.copy(), waypoint_index=self._goal,
            waypoints_reached_s=list(self._reached), mission_complete=self._goal >= n_wp,
            edge_i=s.edge_i, edge_j=s.edge_j, distance_m=ppc.distance, error_m=ppc.error,
            rho_low_m=ppc.rho_low, rho_up_m=ppc.rho_up, bound_ratio=ppc.ratio,
            violations=int(ppc.outside.sum()), leader_clearance_m=float(clearance(p_l, s.world)),
            saturated=saturated, relative_limited=relative_limited)


def limit_relative_speed(v: np.ndarray, max_relative: float | None) -> tuple[np.ndarray, bool]:
    """Commands (n, 3) with each one's deviation from their mean cut to max_relative / 2.

    Then any two differ by at most max_relative (triangle inequality through the mean). Each new
    command lies between the old one and the mean, so a speed limit met before is still met.
    None or inf: unchanged. Returns (commands, whether any was cut).
    """
    if max_relative is None or not np.isfinite(max_relative) or len(v) < 2:
        return v, False
    dev = v - v.mean(axis=0)
    norm = np.linalg.norm(dev, axis=-1)
    half = 0.5 * float(max_relative)
    if not np.any(norm > half):
        return v, False
    return v - dev * (1.0 - np.minimum(1.0, half / np.maximum(norm, 1e-12)))[:, None], True


def _limit_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)
