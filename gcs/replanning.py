"""Flying on after a vehicle is lost (``safety.on_vehicle_loss: continue``, issue 15): the ground
station's side of the numbers. The re-planner itself is pure math in :mod:`control.replan`; the
sequence (hold, isolate, re-plan, restart, resume) is :meth:`gcs.mission.Mission._fly_on`.

A lost vehicle that is not confirmed landed is an obstacle: no vehicle may come closer to it than
:func:`keep_out_radius`. The leader's navigation function (eq. 8-10) keeps the formation clear of it
through obstacles of the leader's configuration space (:func:`lost_vehicle_spheres`): the formation
flies its shape by translation (its offsets from the leader hold within the bounds), so follower k at
p_L + q_k stays clear of a lost vehicle at s while the leader stays out of the sphere about s - q_k of
radius keep-out + slack (the slack: how far a follower may be off its offset). That is the exact
obstacle of a translating shape, much smaller than the r_c-inflated sphere the paper's method gives a
static obstacle (which would put a waypoint next to a lost vehicle out of reach). Before the formation
resumes, the leader must be outside every such sphere: :func:`isolation_offset` finds the shortest
translation of the holding formation that gets it there, no vehicle's straight path passing closer
than the keep-out radius to a lost one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from control.navigation import SphereWorld, clearance
from control.ppc import distance_uncertainty
from scenario.model import Scenario

if TYPE_CHECKING:
    from control.law import ControlSpec
    from control.replan import Replan

#: Horizontal directions tried for the isolation move (every 15 degrees), plus straight up and down.
DIRECTIONS = 24
#: The isolation move leaves the leader this far beyond the inflated sphere of a lost vehicle (metres).
ISOLATION_MARGIN_M = 0.5


def keep_out_radius(scenario: Scenario) -> float:
    """How close (centre to centre) another vehicle may come to a lost one: the contact distance
    2 x vehicles.radius_m, plus the pair-distance uncertainty u, plus safety.contact_margin_m."""
    v, sf = scenario.vehicles, scenario.safety
    return 2.0 * v.radius_m + distance_uncertainty(v.position_sigma_m) + sf.contact_margin_m


def _closest_approach(p: np.ndarray, delta: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """(m,) smallest distance of each straight path p -> p + delta to the point ``obstacle``."""
    d2 = float(delta @ delta)
    s = np.clip(((obstacle - p) @ delta) / d2, 0.0, 1.0) if d2 > 0 else np.zeros(len(p))
    return np.linalg.norm(p + s[:, None] * delta - obstacle, axis=1)


def lost_vehicle_spheres(lost_points: np.ndarray, offsets: list[np.ndarray], keep_out_m: float, slack_m: float,
                         nav_is_vehicle: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Obstacles of the navigation point's configuration space for lost vehicles at ``lost_points`` (k, 3):
    per lost vehicle s and every vehicle row q of every offset set in ``offsets`` ((m, 3), relative to the
    navigation point), the sphere about s - q of radius keep_out_m + slack_m; when the navigation point is
    a vehicle (the leader, ``nav_is_vehicle``: row 0, q = 0), its own sphere about s has radius keep_out_m
    (it flies the navigation command itself, no slack). Several offset sets: the shape now and the one it
    converges to (a re-shaped formation). Returns (centres (K, 3), radii (K,))."""
    pts = np.asarray(lost_points, dtype=float).reshape(-1, 3)
    centres, radii = [], []
    for s_ in pts:
        if nav_is_vehicle:
            centres.append(s_)
            radii.append(keep_out_m)
        for q in offsets:
            q = np.asarray(q, dtype=float).reshape(-1, 3)
            rows = q[1:] if nav_is_vehicle else q
            centres.extend(s_ - rows)
            radii.extend([keep_out_m + slack_m] * len(rows))
    return np.array(centres, dtype=float).reshape(-1, 3), np.array(radii, dtype=float)


def resume_goal(reached: list[float | None], t_loss_s: float, window_s: float) -> int:
    """The waypoint a re-planned formation resumes from: the first one not reached, or an earlier one
    reached within ``window_s`` before the loss was held (``t_loss_s``; mission times): the centroid that
    reached it then held a vehicle that was already failing (a weak motor breaks a bound before it counts as
    lost), so the remaining vehicles fly to it again (seen in process: a waypoint the law's 5-vehicle centroid
    reached 0.02 s before the hold, the truth centroid of the 4 that flew on never within its tolerance)."""
    goal = next((k for k, x in enumerate(reached) if x is None), len(reached))
    while goal > 0:
        last = reached[goal - 1]
        if last is None or last < t_loss_s - window_s:
            break
        goal -= 1
    return goal


def sphere_blocks(lost_ids: list[int], offsets: list[np.ndarray], nav_is_vehicle: bool, first_row: int
                  ) -> dict[int, slice]:
    """The rows of each lost vehicle's spheres (:func:`lost_vehicle_spheres`, called with the points of
    ``lost_ids`` in that order) in a world whose first ``first_row`` obstacles are the scenario's."""
    per = (1 if nav_is_vehicle else 0) + sum(len(np.asarray(q).reshape(-1, 3)) - (1 if nav_is_vehicle else 0)
                                             for q in offsets)
    return {k: slice(first_row + i * per, first_row + (i + 1) * per) for i, k in enumerate(lost_ids)}


def follow_lost_vehicles(centres: np.ndarray, base: np.ndarray, blocks: dict[int, slice],
                         at_plan: dict[int, np.ndarray], now: dict[int, np.ndarray]) -> None:
    """Move, in place, the spheres of each lost vehicle of ``now`` (its newest known position) by how far it
    moved since the re-plan (``at_plan``): the spheres about s - q_k of a translating shape move with s.
    ``base`` holds the rows as planned; vehicles not in ``now`` (confirmed down, or not heard: their
    predicted stop stands) keep their rows."""
    for k, rows in blocks.items():
        p = now.get(k)
        if p is not None and np.all(np.isfinite(p)):
            centres[rows] = base[rows] + (np.asarray(p, dtype=float) - at_plan[k])


@dataclass(frozen=True)
class Isolation:
    """The translation of the remaining formation that clears the lost vehicles (all vehicles move by it)."""

    delta_m: np.ndarray  # (3,) ENU translation
    detail: str


def isolation_offset(positions: np.ndarray, leader: int | None, lost_points: np.ndarray,
                     spheres: tuple[np.ndarray, np.ndarray], goal: np.ndarray, world: SphereWorld, keep_out_m: float,
                     geofence: tuple[np.ndarray, float, float]) -> Isolation | None:
    """The shortest translation of ``positions`` (m, 3) that puts the navigation point (row ``leader``, or
    the centroid when None) at least ISOLATION_MARGIN_M
    outside every sphere of ``spheres`` (centres, radii: :func:`lost_vehicle_spheres`), inside the
    navigation function's free space ``world`` (which holds those spheres) and every vehicle inside the
    geofence (centre, radius, floor), no vehicle's straight path closer than ``keep_out_m`` to a point of
    ``lost_points``. Among near-equally short ones, the one most towards ``goal``. None when no
    direction of :data:`DIRECTIONS` (horizontal every 15 degrees, up, down) works."""
    p = np.asarray(positions, dtype=float)
    x0 = p.mean(axis=0) if leader is None else p[leader]  # the navigation point: the leader, or the centroid
    obs = np.asarray(lost_points, dtype=float).reshape(-1, 3)
    centres, radii = spheres
    need = np.asarray(radii, dtype=float) + ISOLATION_MARGIN_M
    if not len(centres) or bool(np.all(np.linalg.norm(centres - x0, axis=1) >= need)):
        return Isolation(np.zeros(3), "the leader is already clear of every lost vehicle's spheres")
    angles = np.arange(DIRECTIONS) * (2.0 * np.pi / DIRECTIONS)
    dirs = np.vstack([np.stack([np.cos(angles), np.sin(angles), np.zeros(DIRECTIONS)], axis=1),
                      [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    to_goal = np.asarray(goal, dtype=float) - x0
    to_goal = to_goal / max(float(np.linalg.norm(to_goal)), 1e-9)
    centre, radius, floor = geofence
    best: tuple[float, np.ndarray, str] | None = None
    for d in dirs:
        # smallest t >= 0 with |x0 + t d - c| >= need for every sphere; a later sphere may push t past
        # an earlier one's far side only outward along d, so iterate to a fixed point
        t = 0.0
        for _ in range(len(centres) + 1):
            moved = False
            for c, r in zip(centres, need, strict=True):
                w = x0 + t * d - c
                if float(w @ w) < r * r - 1e-9:
                    b = float(w @ d)
                    t += -b + float(np.sqrt(b * b - (float(w @ w) - r * r)))
                    moved = True
            if not moved:
                break
        delta = t * d
        target = p + delta
        if float(clearance(x0 + delta, world)) <= 0.0:
            continue
        if np.any(np.linalg.norm(target - centre, axis=1) > radius) or np.any(target[:, 2] < floor):
            continue
        if any(float(_closest_approach(p, delta, o).min()) < keep_out_m for o in obs):
            continue
        score = t - 0.5 * float(d @ to_goal)  # shorter first; towards the goal breaks near-ties
        if best is None or score < best[0]:
            best = (score, delta, f"{t:.2f} m along {np.round(d, 2).tolist()}")
    if best is None:
        return None
    return Isolation(best[1], f"the formation moves {best[2]} so that its leader is clear of every lost "
                              f"vehicle's spheres by {ISOLATION_MARGIN_M:g} m")


def segment_record(index: int, t0_s: float, vehicles: list[int], edges: np.ndarray, d_star: np.ndarray,
                   scenario: Scenario, outcome: str, lost: list[int], reason: str, nav_point: str = "leader") -> dict:
    """One entry of segments.json (original vehicle indices; the scenario's own bounds, restarted at t0_s)."""
    f = scenario.formation
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    return {"index": index, "t0_s": float(t0_s), "t_end_s": None, "vehicles": [int(v) for v in vehicles],
            "leader": int(vehicles[0]), "edges": [[int(vehicles[i]), int(vehicles[j])] for i, j in e.tolist()],
            "d_star_m": [float(x) for x in np.asarray(d_star, dtype=float)], "d_low_m": f.d_low_m, "d_up_m": f.d_up_m,
            "rho_inf_m": f.rho_inf_m, "lambda_per_s": f.lambda_per_s, "upper_bound": f.upper_bound,
            "outcome": outcome, "lost": sorted(int(v) for v in lost), "reason": reason, "nav_point": nav_point}


@dataclass(frozen=True)
class Recovery:
    """What a re-planned formation flies on with, and what keeps it clear of the lost vehicles: the numbers
    both loops use after :func:`control.replan.replan` (``gcs.mission._fly_on_steps`` and the in-process
    ``formation.reactions.Continue``)."""

    spec: ControlSpec  # the controller's spec: the new graph, the world with the lost vehicles' spheres
    vertices: list[int]  # original indices of the new formation, its leader first
    shapes: list[np.ndarray]  # offsets from the navigation point: now, and the re-shaped one if any
    lost_ids: list[int]  # the lost vehicles not down, in sphere order
    lost_points: np.ndarray  # (k, 3) where they are (or are predicted to stop)
    spheres: tuple[np.ndarray, np.ndarray]  # (centres, radii) appended to the scenario's obstacles
    blocks: dict[int, slice]  # each lost vehicle's rows in spec.world (sphere_blocks)
    keep_out_m: float  # max(keep_out_radius, min_pair_distance_m)
    slack_m: float  # rho_inf - u
    restart_margin_m: float  # u + safety.restart_margin_m (control.replan.restart_check)
    centroid_nav: bool  # the navigation point is the centroid, not the leader
    planned_centres: np.ndarray  # spec.world.obstacle_centers as planned (follow moves the live ones)

    def follow(self, now: dict[int, np.ndarray]) -> None:
        """A lost vehicle still heard and not down is a moving obstacle: move its spheres in ``spec.world``
        by how far it moved since the re-plan (``now``: the newest position of each such vehicle)."""
        follow_lost_vehicles(self.spec.world.obstacle_centers, self.planned_centres, self.blocks,
                             dict(zip(self.lost_ids, self.lost_points, strict=True)), now)


def recovery(scenario: Scenario, plan: Replan, vertices: list[int], positions: np.ndarray,
             avoid: dict[int, np.ndarray]) -> Recovery:
    """The spheres and spec of a re-plan (``plan`` ok, ``vertices`` its vertices as original indices) with
    the vehicles at ``positions`` (n, 3, original order) and the lost ones not down at ``avoid``."""
    from scenario.adapt import replanned_control_spec

    assert plan.spec is not None
    sf = scenario.safety
    keep_out = max(keep_out_radius(scenario), sf.min_pair_distance_m)
    u = distance_uncertainty(scenario.vehicles.position_sigma_m)
    slack = max(scenario.formation.rho_inf_m - u, 0.0)  # how far the law lets a follower's distances err
    ids = sorted(avoid)
    pts = np.array([avoid[k] for k in ids], dtype=float).reshape(-1, 3)
    p = np.asarray(positions, dtype=float)
    centroid_nav = plan.nav_point == "centroid"
    nav_now = p[vertices].mean(axis=0) if centroid_nav else p[vertices[0]]
    now_offsets = p[vertices] - nav_now
    shapes = [now_offsets]
    if plan.reshape is not None:  # the shape it converges to: scaled about the new leader, or re-solved
        shapes.append(now_offsets * plan.reshape.scale if plan.reshape.scale is not None
                      else np.asarray(plan.reshape.offsets, dtype=float))
    spheres = lost_vehicle_spheres(pts, shapes, keep_out, slack, nav_is_vehicle=not centroid_nav)
    spec = replanned_control_spec(scenario, plan.spec, *spheres, nav_point=plan.nav_point,
                                  goal_offset=None if centroid_nav else shapes[-1].mean(axis=0))
    return Recovery(spec, list(vertices), shapes, ids, pts, spheres,
                    sphere_blocks(ids, shapes, not centroid_nav, len(scenario.workspace.obstacles)), keep_out,
                    slack, u + sf.restart_margin_m, centroid_nav, spec.world.obstacle_centers.copy())


def isolation(rec: Recovery, scenario: Scenario, positions: np.ndarray, goal_k: int) -> Isolation | None:
    """:func:`isolation_offset` of the formation ``rec`` flies, towards waypoint ``goal_k``, inside the
    geofence (the workspace less safety.geofence_margin_m)."""
    w, sf = scenario.workspace, scenario.safety
    p = np.asarray(positions, dtype=float)
    return isolation_offset(p[rec.vertices], None if rec.centroid_nav else 0, rec.lost_points, rec.spheres,
                            np.asarray(scenario.navigation.waypoints_m[goal_k], dtype=float), rec.spec.world,
                            rec.keep_out_m, (np.asarray(w.center_m), w.radius_m - sf.geofence_margin_m,
                                             w.floor_z_m + sf.geofence_margin_m))


def shape_goal(rec: Recovery, plan: Replan, positions: np.ndarray) -> np.ndarray:
    """(m, 3) where the formation's vehicles go when the bounds cannot restart where they hold: the
    re-shaped offsets, or the desired realization (the scenario's orientation), about the leader (which
    holds) or about the centroid."""
    assert plan.spec is not None
    start = np.asarray(positions, dtype=float)[rec.vertices]
    q = np.asarray(plan.spec.offsets if plan.spec.offsets is not None else rec.shapes[-1], dtype=float)
    if len(rec.shapes) > 1:
        q = rec.shapes[-1]
    elif rec.centroid_nav:
        q = q - q.mean(axis=0)
    return (start.mean(axis=0) if rec.centroid_nav else start[0]) + q


def straight_move_clearance(start: np.ndarray, goal: np.ndarray, lost_points: np.ndarray) -> tuple[float, float]:
    """The straight, simultaneous move start -> goal ((m, 3) each): the closest any two of the vehicles come,
    and the closest any comes to a point of ``lost_points`` (inf when there is none)."""
    s = np.linspace(0.0, 1.0, 41)[:, None, None]
    path = start + s * (goal - start)  # (S, m, 3)
    a, b = np.triu_indices(len(start), 1)
    pair = float(np.linalg.norm(path[:, a] - path[:, b], axis=-1).min()) if len(start) > 1 else math.inf
    pts = np.asarray(lost_points, dtype=float).reshape(-1, 3)
    near = float(np.linalg.norm(path[:, :, None, :] - pts[None, None], axis=-1).min()) if len(pts) else math.inf
    return pair, near
