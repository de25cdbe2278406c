"""Can this scenario be flown? Every assumption of the paper's method checked, with numbers.

``check_all(spec)`` returns one :class:`Finding` per check. ``spec`` is a :class:`CheckSpec`: the
scenario as plain numbers and arrays, built by :func:`scenario.adapt.check_spec` (``control`` imports
nothing of ours and knows no file format; the finding texts name the scenario keys to change).

What is checked and why (paper sections 2.3-3.2, ERRATA.md):

- the desired framework is infinitesimally rigid (eq. 6) and minimally rigid (Lemma 1);
- the desired distances can be realized at all (best least-squares realization, residuals);
- no flip: another realization with the same edge lengths must not move the leader or put a
  vehicle outside the enclosing sphere r_c (the leader flips in closed loop otherwise);
- the initial configuration is inside the performance bounds of eq. 15 at t = 0;
- eq. 16 decreases (d* - d_low > rho_inf) and eq. 17 (corrected) decreases and is positive;
- the leader's r_c sphere holds the formation; eq. 7 spacing; inflated obstacles clear the shrunk
  wall and the floor; start and waypoints in the free space;
- the raw eq. 10 leader speed is not a stall (when the speed is not normalized);
- physical consistency (:func:`physical_findings`): contact distance, position uncertainty,
  telemetry-loss detection before the vehicles' own setpoint timeout, and how far two vehicles
  can drift apart flying blind (ground station lost, or one vehicle lost).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from control import navigation as nav
from control.ppc import distance_uncertainty
from control.rigidity import (
    REALIZABLE_TOL_M,
    best_realization,
    edge_lengths,
    flip_ambiguities,
    rigid_rank,
    rigidity_rank,
    triangle_violations,
)

SEVERITIES = ("pass", "warn", "fail")
#: raw eq. 10 speed below this fraction of max_speed_m_s counts as a stall (ERRATA)
STALL_FRACTION = 0.01
#: slack for the physical inequalities (a bound met exactly, up to float rounding, passes)
PHYS_TOL = 1e-9


@dataclass(frozen=True)
class Finding:
    """One check: ``severity`` is "pass", "warn" or "fail"; ``detail`` carries the numbers."""

    name: str
    severity: str
    detail: str
    values: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {self.severity!r}")

    @property
    def ok(self) -> bool:
        """True unless the check failed (a warning is ok)."""
        return self.severity != "fail"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: numpy scalars and arrays become floats and lists."""
        return _plain(asdict(self))


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def _m(x: float) -> str:
    return f"{x:.3f} m"


def _xyz(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(x):g}" for x in p) + "]"


def _edge(i: int, j: int) -> str:
    return f"({i},{j})"


def _need(n: int) -> str:
    """The required rank, named as the paper does (3n-6) where that formula applies."""
    return f"3n-6 = {rigid_rank(n)}" if n >= 3 else f"n(n-1)/2 = {rigid_rank(n)}"


def _obs(m: int) -> str:
    return f"obstacle {m + 1}"  # 1-based as in the paper (workspace.obstacles[m])


@dataclass(frozen=True)
class CheckSpec:
    """What the checks read: a scenario as numbers and arrays (mission ENU metres, seconds).

    Field names follow the paper; the comment names the scenario key each comes from.
    """

    n: int  # vehicles.count
    edges: np.ndarray  # (l, 2) formation.edges i, j
    d_star: np.ndarray  # (l,) desired distances d*_ij
    d_low: float  # formation.d_low_m (eq. 15-16)
    d_up: float  # formation.d_up_m (eq. 15-17)
    rho_inf: float  # formation.rho_inf_m
    r_c: float  # formation.enclosing_radius_m
    upper_bound: str  # formation.upper_bound: "corrected" or "as_printed"
    offsets: np.ndarray | None  # (n, 3) formation.offsets_m, relative to the leader
    wall_center: np.ndarray  # workspace.center_m
    wall_radius: float  # workspace.radius_m
    floor_z: float  # workspace.floor_z_m
    obs_centers: np.ndarray  # (M, 3)
    obs_radii: np.ndarray  # (M,)
    start: np.ndarray  # navigation.start_m
    waypoints: np.ndarray  # (W, 3) navigation.waypoints_m
    k: float  # navigation.k (eq. 8)
    k_nf: float  # navigation.k_nf (eq. 10)
    normalize: bool  # navigation.normalize
    max_speed: float  # navigation.max_speed_m_s
    waypoint_tolerance: float  # navigation.waypoint_tolerance_m
    horizon_s: float  # simulation.max_duration_s
    radius: float  # vehicles.radius_m
    sigma: float  # vehicles.position_sigma_m
    brake_accel: float  # vehicles.brake_accel_m_s2
    vehicle_max_speed: float  # navigation.vehicle_max_speed_m_s
    contact_margin: float  # safety.contact_margin_m
    setpoint_timeout_s: float  # safety.setpoint_timeout_s
    stale_telemetry_s: float  # safety.stale_telemetry_s
    max_relative_speed: float  # safety.max_relative_speed_m_s
    rate_hz: float  # gcs.rate_hz
    land_clearance: float  # safety.land_clearance_m


# ---------------------------------------------------------------------------------------------
# Formation (section 2.3, eq. 3-6)


def _check_infinitesimal(sp: CheckSpec, desired: np.ndarray, where: str) -> Finding:
    need = rigid_rank(sp.n)
    rank, s_min = rigidity_rank(desired, sp.edges)
    values: dict[str, Any] = {"rank": rank, "required_rank": need, "sigma_min": s_min}
    detail = f"rank R = {rank} at the {where} (needs {_need(sp.n)}, sigma_min = {s_min:.3g})"
    ok = rank == need
    if sp.offsets is not None:
        rank0, s0 = rigidity_rank(sp.offsets, sp.edges)
        values.update(initial_rank=rank0, initial_sigma_min=s0)
        detail += f"; rank {rank0} at the initial configuration (sigma_min = {s0:.3g})"
        ok = ok and rank0 == need
    if not ok:
        detail += "; Lemma 1 fails (R R^T singular): first-order motions keep every distance"
    return Finding("infinitesimal_rigidity", "pass" if ok else "fail", detail, values)


def _check_minimal(sp: CheckSpec, desired: np.ndarray, n_flips: int) -> Finding:
    need = rigid_rank(sp.n)
    l = len(sp.edges)
    rank, _ = rigidity_rank(desired, sp.edges)
    values = {"edges": l, "required_edges": need, "rank": rank}
    if l < need:
        return Finding("minimal_rigidity", "fail",
                       f"|E| = {l} < {_need(sp.n)}: too few edges to be rigid", values)
    if rank < need:
        return Finding("minimal_rigidity", "fail",
                       f"|E| = {l} ({_need(sp.n)}) but rank R = {rank}: not rigid at the desired realization",
                       values)
    if l == need:
        return Finding("minimal_rigidity", "pass", f"|E| = {l} = {_need(sp.n)} and rank R = {rank}", values)
    flips = ("no flip found (by reflection or least squares), so likely globally rigid" if n_flips == 0
             else f"but {n_flips} flip(s) remain")
    return Finding("minimal_rigidity", "warn",
                   f"|E| = {l} > {_need(sp.n)}: {l - need} redundant edge(s); rank R = {rank}, so R R^T "
                   f"({l}x{l}) is only positive semi-definite and Lemma 1 does not cover it; redundancy "
                   f"kept on purpose, {flips}; the bounds of eq. 15 must be shown in closed loop", values)


def _check_realizable(sp: CheckSpec, p: np.ndarray, res: np.ndarray) -> Finding:
    worst = np.argsort(-np.abs(res))
    max_res = float(np.max(np.abs(res))) if len(res) else 0.0
    per_edge = [{"i": int(sp.edges[k, 0]), "j": int(sp.edges[k, 1]), "d_star_m": float(sp.d_star[k]),
                 "residual_m": float(res[k])} for k in range(len(res))]
    tri = triangle_violations(sp.edges, sp.d_star)
    values = {"max_residual_m": max_res, "tolerance_m": REALIZABLE_TOL_M, "edges": per_edge,
              "triangle_violations": [{"vertices": list(t), "deficit_m": dft} for t, dft in tri]}
    if max_res <= REALIZABLE_TOL_M:
        return Finding("realizability", "pass",
                       f"best realization fits every distance, max |residual| = {max_res:.2e} m "
                       f"(tolerance {REALIZABLE_TOL_M:g} m)", values)
    shown = [k for k in worst[:5] if abs(res[k]) > REALIZABLE_TOL_M]
    edges = ", ".join(f"{_edge(*sp.edges[k])} d*={sp.d_star[k]:.3f} residual {res[k]:+.3f} m" for k in shown)
    detail = f"desired distances cannot be realized: max |residual| = {max_res:.3f} m > {REALIZABLE_TOL_M:g} m; " \
             f"worst edges {edges}"
    if tri:
        detail += "; triangle inequality broken in " + ", ".join(
            f"{t} by {dft:.3f} m" for t, dft in tri)
    return Finding("realizability", "fail", detail, values)


def _check_flips(sp: CheckSpec, desired: np.ndarray, flips: list, realizable: bool) -> Finding:
    at = "" if realizable else " (at the best-fit realization: the distances are not realizable)"
    values: dict[str, Any] = {"enclosing_radius_m": sp.r_c, "ambiguities": [
        {"vertex": a.vertex, "moved_m": a.moved_m, "plane_distance_m": a.plane_distance_m,
         "neighbours": list(a.neighbours), "max_leader_distance_m": a.max_leader_distance_m,
         "leader_shift_m": a.leader_shift_m, "positions_m": a.positions} for a in flips]}
    if not flips:
        return Finding("flip_ambiguity", "pass",
                       f"no other realization with the same edge lengths{at}", values)
    bad = [a for a in flips if a.leader_shift_m > REALIZABLE_TOL_M or a.max_leader_distance_m > sp.r_c]
    parts = []
    for a in flips:
        how = (f"vertex {a.vertex} mirrored through the plane of {'-'.join(map(str, a.neighbours))}, "
               f"{a.plane_distance_m:.3f} m from it" if a.neighbours else f"vertex {a.vertex}")
        parts.append(f"{how}: moves {_m(a.moved_m)}, leader-to-vehicle distances change by up to "
                     f"{_m(a.leader_shift_m)}, farthest vehicle {_m(a.max_leader_distance_m)} from the leader "
                     f"(r_c = {sp.r_c:g} m)")
    detail = f"{len(flips)} non-congruent realization(s) with exact edge lengths{at}: " + "; ".join(parts)
    if bad:
        return Finding("flip_ambiguity", "fail", detail + "; add edges (e.g. the complete graph) to remove it",
                       values)
    return Finding("flip_ambiguity", "warn", detail + "; the leader's neighbourhood is unchanged", values)


# ---------------------------------------------------------------------------------------------
# Prescribed performance (eq. 14-17)


def rho_up0(d_star: np.ndarray, d_low: float, d_up: float, rho_inf: float, upper_bound: str) -> np.ndarray:
    """rho_up(0) of eq. 17: as printed d_low - d* (< 0); corrected (ERRATA) d_up - d*."""
    if upper_bound == "as_printed":
        return (d_low - d_star - rho_inf) + rho_inf
    return (d_up - d_star - rho_inf) + rho_inf


def _check_initial(sp: CheckSpec, p0: np.ndarray, source: str) -> Finding:
    e0 = edge_lengths(p0, sp.edges) - sp.d_star  # eq. 14 at t = 0
    lo = sp.d_star - sp.d_low  # rho_low(0), eq. 16
    up = rho_up0(sp.d_star, sp.d_low, sp.d_up, sp.rho_inf, sp.upper_bound)
    margin_lo = e0 + lo  # > 0 needed
    margin_up = up - e0  # > 0 needed
    bad = np.flatnonzero((margin_lo <= 0) | (margin_up <= 0))
    values = {"source": source, "upper_bound": sp.upper_bound, "edges": [
        {"i": int(sp.edges[k, 0]), "j": int(sp.edges[k, 1]), "e0_m": float(e0[k]), "rho_low0_m": float(lo[k]),
         "rho_up0_m": float(up[k])} for k in range(len(e0))],
        "min_margin_low_m": float(margin_lo.min()), "min_margin_up_m": float(margin_up.min())}
    head = f"initial configuration ({source}), eq. 15 at t=0 with eq. 17 {sp.upper_bound}"
    if len(bad) == 0:
        return Finding("initial_bounds", "pass",
                       f"{head}: every edge inside -rho_low(0) < e(0) < rho_up(0); max |e(0)| = "
                       f"{_m(float(np.max(np.abs(e0))))}, margins >= {_m(float(margin_lo.min()))} (low), "
                       f"{_m(float(margin_up.min()))} (up)", values)
    listed = ", ".join(f"{_edge(*sp.edges[k])} e(0)={e0[k]:+.3f} not in ({-lo[k]:.3f}, {up[k]:.3f})"
                       for k in bad[:6])
    more = f" and {len(bad) - 6} more" if len(bad) > 6 else ""
    return Finding("initial_bounds", "fail", f"{head}: {len(bad)} edge(s) outside the bounds: {listed}{more}",
                   values)


def _check_eq16(sp: CheckSpec) -> Finding:
    slack = sp.d_star - sp.d_low - sp.rho_inf  # eq. 16 decreases iff > 0
    bad = np.flatnonzero(slack <= 0)
    values = {"rho_inf_m": sp.rho_inf, "d_low_m": sp.d_low, "min_slack_m": float(slack.min()),
              "edges": [{"i": int(sp.edges[k, 0]), "j": int(sp.edges[k, 1]), "slack_m": float(slack[k])}
                        for k in range(len(slack))]}
    if len(bad) == 0:
        return Finding("eq16_lower_bound", "pass",
                       f"d* - d_low > rho_inf = {sp.rho_inf:g} m on every edge (min d* - d_low - rho_inf = "
                       f"{_m(float(slack.min()))}): rho_low decreases, steady state outside d_low", values)
    listed = ", ".join(f"{_edge(*sp.edges[k])} d*-d_low = {sp.d_star[k] - sp.d_low:.3f} m" for k in bad)
    return Finding("eq16_lower_bound", "fail",
                   f"rho_low of eq. 16 does not decrease and its steady state reaches the collision zone "
                   f"where d* - d_low <= rho_inf = {sp.rho_inf:g} m: {listed}", values)


def _check_limits(sp: CheckSpec) -> Finding:
    bad = np.flatnonzero((sp.d_star <= sp.d_low) | (sp.d_star >= sp.d_up))
    values = {"d_low_m": sp.d_low, "d_up_m": sp.d_up, "d_star_min_m": float(sp.d_star.min()),
              "d_star_max_m": float(sp.d_star.max())}
    if len(bad) == 0:
        return Finding("distance_limits", "pass",
                       f"d_low = {sp.d_low:g} < d* in [{sp.d_star.min():.3f}, {sp.d_star.max():.3f}] < "
                       f"d_up = {sp.d_up:g} m on every edge", values)
    listed = ", ".join(f"{_edge(*sp.edges[k])} d*={sp.d_star[k]:.3f}" for k in bad)
    return Finding("distance_limits", "fail",
                   f"d* outside (d_low, d_up) = ({sp.d_low:g}, {sp.d_up:g}) m: {listed}", values)


def _check_eq17(sp: CheckSpec) -> Finding:
    printed = rho_up0(sp.d_star, sp.d_low, sp.d_up, sp.rho_inf, "as_printed")
    corrected = rho_up0(sp.d_star, sp.d_low, sp.d_up, sp.rho_inf, "corrected")
    slack = sp.d_up - sp.d_star - sp.rho_inf  # corrected eq. 17 decreases iff > 0
    values = {"upper_bound": sp.upper_bound, "edges": [
        {"i": int(sp.edges[k, 0]), "j": int(sp.edges[k, 1]), "rho_up0_as_printed_m": float(printed[k]),
         "rho_up0_corrected_m": float(corrected[k]), "corrected_slack_m": float(slack[k])}
        for k in range(len(slack))]}
    problems = []
    if sp.upper_bound == "as_printed":
        neg = np.flatnonzero(printed <= 0)
        problems.append(
            "eq. 17 as printed gives rho_up(0) = d_low - d* <= 0 (negative: no error satisfies e < rho_up) on "
            + ", ".join(f"{_edge(*sp.edges[k])} {printed[k]:+.3f} m" for k in neg)
            + "; use upper_bound: corrected, rho_up(0) = d_up - d*")
    bad = np.flatnonzero(slack <= 0)
    if len(bad):
        problems.append("corrected eq. 17 does not decrease where d_up - d* - rho_inf <= 0: "
                        + ", ".join(f"{_edge(*sp.edges[k])} {slack[k]:+.3f} m" for k in bad))
    if problems:
        return Finding("eq17_upper_bound", "fail", "; ".join(problems), values)
    return Finding("eq17_upper_bound", "pass",
                   f"corrected rho_up(0) = d_up - d* in [{corrected.min():.3f}, {corrected.max():.3f}] m "
                   f"(as printed it would be d_low - d* in [{printed.min():.3f}, {printed.max():.3f}] m, "
                   f"negative); decreases: d_up - d* - rho_inf >= {_m(float(slack.min()))}", values)


def _check_enclosure(sp: CheckSpec, desired: np.ndarray, where: str) -> Finding:
    dist = np.linalg.norm(desired - desired[0], axis=-1)
    centroid = float(np.linalg.norm(desired.mean(axis=0) - desired[0]))
    values: dict[str, Any] = {"enclosing_radius_m": sp.r_c, "max_leader_distance_m": float(dist.max()),
                              "centroid_offset_m": centroid}
    detail = (f"farthest follower {int(np.argmax(dist))} is {_m(float(dist.max()))} from the leader at the "
              f"{where} (r_c = {sp.r_c:g} m); centroid {_m(centroid)} from the leader")
    ok = dist.max() < sp.r_c
    if sp.offsets is not None:
        d0 = np.linalg.norm(sp.offsets - sp.offsets[0], axis=-1)
        values["initial_max_leader_distance_m"] = float(d0.max())
        detail += f"; {_m(float(d0.max()))} at the initial configuration"
        ok = ok and d0.max() < sp.r_c
    return Finding("leader_enclosure", "pass" if ok else "fail", detail, values)


# ---------------------------------------------------------------------------------------------
# Workspace (section 2.4, eq. 7-9)


def _check_eq7(sp: CheckSpec) -> Finding:
    m = len(sp.obs_radii)
    pairs = []
    for a in range(m):
        for b in range(a + 1, m):
            dist = float(np.linalg.norm(sp.obs_centers[a] - sp.obs_centers[b]))
            need = 2 * sp.r_c + sp.obs_radii[a] + sp.obs_radii[b]
            pairs.append((a, b, dist, float(need)))
    values = {"pairs": [{"a": a + 1, "b": b + 1, "distance_m": d, "required_m": r} for a, b, d, r in pairs]}
    if not pairs:
        return Finding("eq7_obstacle_spacing", "pass", f"{m} obstacle(s): no pair to check", values)
    bad = [t for t in pairs if t[2] <= t[3]]
    worst = min(pairs, key=lambda t: t[2] - t[3])
    if bad:
        listed = ", ".join(f"{_obs(a)}-{b + 1}: {d:.3f} <= {r:.3f} m" for a, b, d, r in bad)
        return Finding("eq7_obstacle_spacing", "fail",
                       f"the formation cannot pass between obstacles (eq. 7, ||p_m - p_m'|| > 2 r_c + r_m + "
                       f"r_m'): {listed}", values)
    a, b, d, r = worst
    return Finding("eq7_obstacle_spacing", "pass",
                   f"every pair apart by more than 2 r_c + r_m + r_m' (eq. 7); tightest {_obs(a)}-{b + 1}: "
                   f"{d:.3f} > {r:.3f} m", values)


def _check_obstacle_wall(sp: CheckSpec) -> Finding:
    reach = np.linalg.norm(sp.obs_centers - sp.wall_center, axis=-1) + sp.obs_radii + sp.r_c
    limit = sp.wall_radius - sp.r_c
    margin = limit - reach
    values = {"shrunk_wall_radius_m": limit,
              "obstacles": [{"obstacle": k + 1, "reach_m": float(reach[k]), "margin_m": float(margin[k])}
                            for k in range(len(reach))]}
    if not len(reach):
        return Finding("obstacle_wall", "pass", "no obstacles", values)
    bad = np.flatnonzero(margin <= 0)
    if len(bad):
        listed = ", ".join(f"{_obs(k)} at {_xyz(sp.obs_centers[k])} reaches {reach[k]:.3f} m >= {limit:.3f} m "
                           f"(by {-margin[k]:.3f} m)" for k in bad.tolist())
        return Finding("obstacle_wall", "fail",
                       f"inflated obstacle crosses the shrunk wall (||p_m - p_w|| + r_m + r_c < r_w - r_c "
                       f"= {limit:.3f} m needed; the sphere world is not valid): {listed}", values)
    k = int(np.argmin(margin))
    return Finding("obstacle_wall", "pass",
                   f"every inflated obstacle inside the shrunk wall r_w - r_c = {limit:.3f} m; tightest "
                   f"{_obs(k)} reaches {reach[k]:.3f} m (margin {_m(float(margin[k]))})", values)


def _check_obstacle_floor(sp: CheckSpec) -> Finding:
    bottom = sp.obs_centers[:, 2] - (sp.obs_radii + sp.r_c)
    limit = sp.floor_z + sp.r_c
    margin = bottom - limit
    values = {"raised_floor_z_m": limit,
              "obstacles": [{"obstacle": k + 1, "bottom_z_m": float(bottom[k]), "margin_m": float(margin[k])}
                            for k in range(len(bottom))]}
    if not len(bottom):
        return Finding("obstacle_floor", "pass", "no obstacles", values)
    bad = np.flatnonzero(margin <= 0)
    if len(bad):
        listed = ", ".join(f"{_obs(k)} bottom z = {bottom[k]:.3f} m (by {-margin[k]:.3f} m)" for k in bad.tolist())
        return Finding("obstacle_floor", "fail",
                       f"inflated obstacle touches the raised floor (p_m.z - r_m - r_c > floor_z + r_c = "
                       f"{limit:.3f} m needed): {listed}", values)
    k = int(np.argmin(margin))
    return Finding("obstacle_floor", "pass",
                   f"every inflated obstacle above floor_z + r_c = {limit:.3f} m; lowest {_obs(k)} at "
                   f"z = {bottom[k]:.3f} m (margin {_m(float(margin[k]))})", values)


def _clearances(sp: CheckSpec, p: np.ndarray) -> dict[str, float]:
    """Clearance of a leader position to each boundary of the inflated free space (m, > 0 inside)."""
    out = {"wall": float(sp.wall_radius - sp.r_c - np.linalg.norm(p - sp.wall_center)),
           "floor": float(p[2] - sp.floor_z - sp.r_c)}
    for k in range(len(sp.obs_radii)):
        out[_obs(k)] = float(np.linalg.norm(p - sp.obs_centers[k]) - sp.obs_radii[k] - sp.r_c)
    return out


def _check_free_space(sp: CheckSpec) -> Finding:
    points = [("start", sp.start)] + [(f"waypoint {k + 1}", w) for k, w in enumerate(sp.waypoints)]
    rows = []
    for label, p in points:
        c = _clearances(sp, p)
        worst = min(c, key=lambda name: c[name])
        rows.append((label, p, c, worst))
    values = {"points": [{"point": label, "position_m": list(p), "clearance_m": c} for label, p, c, _ in rows]}
    bad = [r for r in rows if r[2][r[3]] <= 0]
    text = ", ".join(f"{label} {c[w]:.3f} m ({w})" for label, _, c, w in rows)
    if bad:
        listed = "; ".join(f"{label} {_xyz(p)}: {w} clearance {c[w]:+.3f} m" for label, p, c, w in bad)
        return Finding("free_space", "fail", f"outside the free space (shrunk wall, inflated obstacles, "
                                             f"raised floor): {listed}", values)
    return Finding("free_space", "pass", f"start and waypoints in the free space, min clearances: {text}",
                   values)


# ---------------------------------------------------------------------------------------------
# Navigation (eq. 8-10)


def _gradient_fn(sp: CheckSpec) -> tuple[Callable[[np.ndarray, np.ndarray], np.ndarray], str]:
    """grad phi(p; goal) of eq. 8 from :mod:`control.navigation`: the function the leader flies."""
    k = float(sp.k)
    world = nav.SphereWorld.inflated(sp.wall_center, sp.wall_radius, sp.obs_centers, sp.obs_radii, sp.floor_z,
                                     sp.r_c)

    def grad(p: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.asarray(nav.navigation_gradient(p, goal, world, k)[1], dtype=float)

    return grad, "control.navigation"


def navigation_speed_at(sp: CheckSpec, p: np.ndarray, goal: np.ndarray) -> tuple[float, str]:
    """Raw eq. 10 speed K_NF * |grad phi| at p towards goal, and which implementation computed it."""
    grad, source = _gradient_fn(sp)
    g = grad(np.asarray(p, dtype=float), np.asarray(goal, dtype=float))
    return float(sp.k_nf) * float(np.linalg.norm(g)), source


def raw_time_to_goal(sp: CheckSpec, horizon_s: float, step_m: float = 0.1, max_steps: int = 5000
                     ) -> tuple[float | None, float]:
    """Fly the raw law v = -K_NF grad phi (eq. 10) from the start to waypoint 1 (leader alone, Euler).

    Returns (time to within the waypoint tolerance or None if not within horizon_s, distance to
    the waypoint at the end). Steps of about ``step_m`` metres, at most 1 s long.
    """
    grad, _ = _gradient_fn(sp)
    goal = np.asarray(sp.waypoints[0], dtype=float)
    p = np.asarray(sp.start, dtype=float)
    t = 0.0
    for _ in range(max_steps):
        if np.linalg.norm(p - goal) <= sp.waypoint_tolerance:
            return t, float(np.linalg.norm(p - goal))
        v = -sp.k_nf * grad(p, goal)
        speed = float(np.linalg.norm(v))
        if not np.isfinite(speed) or speed == 0.0 or t >= horizon_s:
            break
        dt = min(1.0, step_m / speed, horizon_s - t)
        p, t = p + dt * v, t + dt
    return None, float(np.linalg.norm(p - goal))


def _check_navigation(sp: CheckSpec) -> Finding:
    clear = _clearances(sp, sp.start)
    if min(clear.values()) <= 0:
        return Finding("navigation_speed", "fail",
                       "start is outside the free space: the navigation function is not defined there",
                       {"normalize": sp.normalize})
    speed, source = navigation_speed_at(sp, sp.start, sp.waypoints[0])
    threshold = STALL_FRACTION * sp.max_speed
    values: dict[str, Any] = {"normalize": sp.normalize, "raw_speed_m_s": speed, "threshold_m_s": threshold,
                              "max_speed_m_s": sp.max_speed, "k": sp.k, "k_nf": sp.k_nf,
                              "implementation": source}
    raw = f"raw eq. 10 speed K_NF |grad phi| = {speed:.3g} m/s at the start (k = {sp.k:g}, K_NF = {sp.k_nf:g})"
    if sp.normalize:
        return Finding("navigation_speed", "pass",
                       f"speed normalized and saturated at {sp.max_speed:g} m/s; {raw}", values)
    horizon = float(sp.horizon_s)
    t_goal, left = raw_time_to_goal(sp, horizon)
    straight = float(np.linalg.norm(sp.waypoints[0] - sp.start))
    values.update(raw_time_to_waypoint1_s=t_goal, horizon_s=horizon, distance_left_m=left,
                  time_at_max_speed_s=straight / sp.max_speed)
    leg = (f"raw law reaches waypoint 1 in {t_goal:.0f} s" if t_goal is not None else
           f"raw law has not reached waypoint 1 after simulation.max_duration_s = {horizon:g} s "
           f"({left:.1f} m left of {straight:.1f} m; {straight / sp.max_speed:.0f} s at max speed)")
    problems = []
    if speed < threshold:
        problems.append(f"{raw} < {STALL_FRACTION:.0%} of max_speed {sp.max_speed:g} m/s")
    if t_goal is None:
        problems.append(leg)
    if problems:
        return Finding("navigation_speed", "fail",
                       "the leader stalls (ERRATA): " + "; ".join(problems)
                       + "; set navigation.normalize: true", values)
    if speed > sp.max_speed:
        return Finding("navigation_speed", "warn",
                       f"{raw} exceeds max_speed {sp.max_speed:g} m/s (the command will saturate); {leg}",
                       values)
    return Finding("navigation_speed", "pass", f"{raw} >= {threshold:.3g} m/s; {leg}", values)


# ---------------------------------------------------------------------------------------------
# Physical consistency (issue 12): vehicles have a size, positions an error, links a timeout


@dataclass(frozen=True)
class _Phys:
    """The physical numbers of a scenario (symbols as in :func:`physical_findings`)."""

    radius: float  # vehicles.radius_m
    d_c: float  # contact distance 2 * radius
    sigma: float  # vehicles.position_sigma_m
    u: float  # 3 sqrt(2) sigma
    m: float  # safety.contact_margin_m
    t_sp: float  # safety.setpoint_timeout_s (or the vehicle's own value)
    t_det: float  # safety.stale_telemetry_s
    f: float  # gcs.rate_hz
    v_max: float  # navigation.vehicle_max_speed_m_s
    a_b: float  # vehicles.brake_accel_m_s2
    v_rel: float  # safety.max_relative_speed_m_s
    clear: float  # safety.land_clearance_m
    clearance: np.ndarray  # (l,) d*_ij - rho_inf - d_c - u per edge
    s_min: float  # S, min of clearance
    s_edge: int  # the edge that sets S


def _phys(sp: CheckSpec, setpoint_timeout_s: float | None) -> _Phys:
    d_c = 2.0 * float(sp.radius)
    u = distance_uncertainty(sp.sigma)
    clearance = sp.d_star - sp.rho_inf - d_c - u
    k = int(np.argmin(clearance))
    return _Phys(radius=float(sp.radius), d_c=d_c, sigma=float(sp.sigma), u=u, m=float(sp.contact_margin),
                 t_sp=float(sp.setpoint_timeout_s if setpoint_timeout_s is None else setpoint_timeout_s),
                 t_det=float(sp.stale_telemetry_s), f=float(sp.rate_hz), v_max=float(sp.vehicle_max_speed),
                 a_b=float(sp.brake_accel), v_rel=float(sp.max_relative_speed), clear=float(sp.land_clearance),
                 clearance=clearance, s_min=float(clearance[k]), s_edge=k)


def _spacing(sp: CheckSpec, ph: _Phys) -> str:
    k = ph.s_edge
    return (f"S = {ph.s_min:.3f} m (min d* - rho_inf - d_c - u, on edge {_edge(*sp.edges[k])}: {sp.d_star[k]:.3f} - "
            f"{sp.rho_inf:g} - {ph.d_c:g} - {ph.u:.3f})")


def _check_contact(sp: CheckSpec, ph: _Phys) -> Finding:
    lhs, need = sp.d_low - ph.u, ph.d_c + ph.m
    ok = lhs >= need - PHYS_TOL
    clear_ok = ph.clear - ph.u >= need - PHYS_TOL
    values = {"d_low_m": sp.d_low, "contact_distance_m": ph.d_c, "radius_m": ph.radius,
              "position_uncertainty_m": ph.u, "position_sigma_m": ph.sigma, "contact_margin_m": ph.m,
              "margin_m": lhs - need, "land_clearance_m": ph.clear, "land_clearance_margin_m": ph.clear - ph.u - need}
    text = (f"d_low - u = {sp.d_low:g} - {ph.u:.3f} = {lhs:.3f} m {'>=' if ok else '<'} d_c + m = {ph.d_c:g} + "
            f"{ph.m:g} = {need:.3f} m (contact distance d_c = 2 x vehicles.radius_m {ph.radius:g} m, "
            f"u = 3 sqrt(2) x position_sigma {ph.sigma:g} m, m = safety.contact_margin_m)")
    clear = (f"safety.land_clearance_m - u = {ph.clear:g} - {ph.u:.3f} = {ph.clear - ph.u:.3f} m "
             f"{'>=' if clear_ok else '<'} {need:.3f} m (the others come down that far, horizontally, from a lost "
             "or faulty vehicle)")
    if ok and clear_ok:
        return Finding("contact_distance", "pass",
                       f"min pair distance > d_low means no contact even with position errors: {text}; {clear}",
                       values)
    if not ok:
        return Finding("contact_distance", "fail",
                       f"two vehicles at d_low may touch: {text}; raise formation.d_low_m to >= {need + ph.u:.3f} m",
                       values)
    return Finding("contact_distance", "fail",
                   f"a vehicle landing past a lost one may touch it: {clear}; raise safety.land_clearance_m to >= "
                   f"{need + ph.u:.3f} m", values)


def _check_uncertainty(sp: CheckSpec, ph: _Phys) -> Finding:
    # the controller flies the corrected eq. 17 whatever upper_bound says (that is eq17_upper_bound's finding)
    tight = replace(sp, d_low=sp.d_low + ph.u, d_up=sp.d_up - ph.u, rho_inf=sp.rho_inf - ph.u,
                    upper_bound="corrected")
    f16, f17 = _check_eq16(tight), _check_eq17(tight)
    slack16 = float(np.min(tight.d_star - tight.d_low - tight.rho_inf))
    slack17 = float(np.min(tight.d_up - tight.d_star - tight.rho_inf))
    values = {"position_sigma_m": ph.sigma, "position_uncertainty_m": ph.u, "d_low_flown_m": tight.d_low,
              "d_up_flown_m": tight.d_up, "rho_inf_flown_m": tight.rho_inf, "eq16_min_slack_m": slack16,
              "eq17_min_slack_m": slack17}
    head = (f"u = 3 sqrt(2) x sigma = 3 sqrt(2) x {ph.sigma:g} = {ph.u:.3f} m; the controller flies d_low + u = "
            f"{tight.d_low:.3f}, d_up - u = {tight.d_up:.3f}, rho_inf - u = {tight.rho_inf:.3f} m")
    problems = []
    if tight.rho_inf <= 0:
        problems.append(f"rho_inf - u = {sp.rho_inf:g} - {ph.u:.3f} <= 0: the position error alone exceeds the "
                        f"steady-state bound")
    if not f16.ok:
        problems.append(f"eq. 16 on the flown bounds: {f16.detail}")
    if not f17.ok:
        problems.append(f"eq. 17 on the flown bounds: {f17.detail}")
    if problems:
        return Finding("position_uncertainty", "fail", f"{head}; " + "; ".join(problems), values)
    return Finding("position_uncertainty", "pass",
                   f"{head}; eq. 16 slack d* - d_low - rho_inf >= {_m(slack16)}, eq. 17 slack "
                   f"d_up - d* - rho_inf >= {_m(slack17)}: true errors stay inside the scenario's bounds", values)


def _check_detection(ph: _Phys) -> Finding:
    lhs = ph.t_det + 1.0 / ph.f
    ok = lhs <= ph.t_sp + PHYS_TOL
    values = {"stale_telemetry_s": ph.t_det, "rate_hz": ph.f, "detection_s": lhs, "setpoint_timeout_s": ph.t_sp,
              "margin_s": ph.t_sp - lhs}
    text = (f"T_det + 1/f = {ph.t_det:g} + 1/{ph.f:g} = {lhs:.3f} s {'<=' if ok else '>'} T_sp = {ph.t_sp:g} s "
            f"(safety.stale_telemetry_s, gcs.rate_hz, safety.setpoint_timeout_s)")
    if ok:
        return Finding("detection_before_timeout", "pass",
                       f"the ground station notices a lost vehicle {ph.t_sp - lhs:.3f} s before its own setpoint "
                       f"timeout stops it: {text}", values)
    return Finding("detection_before_timeout", "fail",
                   f"a lost vehicle stops on its own setpoint timeout before the ground station notices, while "
                   f"the others still fly towards its extrapolated position: {text}; lower stale_telemetry_s or "
                   f"raise setpoint_timeout_s", values)


def _check_blind_gcs(sp: CheckSpec, ph: _Phys) -> Finding:
    brake = ph.v_max / ph.a_b
    drift = ph.v_rel * (ph.t_sp + brake)
    ok = drift <= ph.s_min + PHYS_TOL
    values = {"max_relative_speed_m_s": ph.v_rel, "setpoint_timeout_s": ph.t_sp, "vehicle_max_speed_m_s": ph.v_max,
              "brake_accel_m_s2": ph.a_b, "brake_time_s": brake, "drift_m": drift, "spacing_m": ph.s_min,
              "margin_m": ph.s_min - drift}
    text = (f"D = v_rel (T_sp + v_max/a_b) = {ph.v_rel:g} x ({ph.t_sp:g} + {ph.v_max:g}/{ph.a_b:g}) = {drift:.3f} m "
            f"{'<=' if ok else '>'} {_spacing(sp, ph)}")
    if ok:
        return Finding("blind_flight_gcs_lost", "pass",
                       f"ground station lost: every vehicle flies its last setpoint for T_sp, then brakes; last "
                       f"setpoints differ by <= v_rel, so no pair closes into contact: {text}", values)
    return Finding("blind_flight_gcs_lost", "fail",
                   f"ground station lost: vehicles flying their last setpoints for T_sp, then braking, can drift "
                   f"into contact: {text}; lower setpoint_timeout_s or max_relative_speed_m_s, or widen the "
                   f"spacing", values)


def _check_blind_vehicle(sp: CheckSpec, ph: _Phys) -> Finding:
    detect = ph.t_det + 1.0 / ph.f
    drift = ph.v_rel * detect + ph.v_max / (2.0 * ph.f)
    ok = drift <= ph.s_min + PHYS_TOL
    values = {"max_relative_speed_m_s": ph.v_rel, "detection_s": detect, "rate_hz": ph.f,
              "vehicle_max_speed_m_s": ph.v_max, "drift_m": drift, "spacing_m": ph.s_min,
              "margin_m": ph.s_min - drift}
    text = (f"D = v_rel (T_det + 1/f) + v_max/(2f) = {ph.v_rel:g} x {detect:.3f} + {ph.v_max:g}/{2 * ph.f:g} = "
            f"{drift:.3f} m {'<=' if ok else '>'} {_spacing(sp, ph)}")
    if ok:
        return Finding("blind_flight_vehicle_lost", "pass",
                       f"one vehicle lost: the others fly the law with it extrapolated until detection, then its "
                       f"predicted path (stop time known to +-1/(2f)); no pair closes into contact: {text}", values)
    return Finding("blind_flight_vehicle_lost", "fail",
                   f"one vehicle lost: until detection and within its stop-time uncertainty a pair can drift into "
                   f"contact: {text}; lower stale_telemetry_s or max_relative_speed_m_s, or widen the spacing",
                   values)


def physical_findings(sp: CheckSpec, setpoint_timeout_s: float | None = None) -> list[Finding]:
    """The five physical checks, in this order (None: the scenario's safety.setpoint_timeout_s).

    With d_c = 2 radius, u = 3 sqrt(2) sigma, S = min_ij d*_ij - rho_inf - d_c - u:

    - ``contact_distance``: d_low - u >= d_c + m;
    - ``position_uncertainty``: rho_inf - u > 0, and eq. 16 / eq. 17 hold for d_low + u, d_up - u,
      rho_inf - u (the bounds the controller flies);
    - ``detection_before_timeout``: T_det + 1/f <= T_sp;
    - ``blind_flight_gcs_lost``: v_rel (T_sp + v_max / a_b) <= S;
    - ``blind_flight_vehicle_lost``: v_rel (T_det + 1/f) + v_max / (2 f) <= S.
    """
    ph = _phys(sp, setpoint_timeout_s)
    return [_check_contact(sp, ph), _check_uncertainty(sp, ph), _check_detection(ph), _check_blind_gcs(sp, ph),
            _check_blind_vehicle(sp, ph)]


# ---------------------------------------------------------------------------------------------


def desired_realization(sp: CheckSpec, seed: int = 0) -> tuple[np.ndarray, np.ndarray, str]:
    """(positions (n, 3) relative to the leader, residuals (l,), what they are).

    ``formation.offsets_m`` when it realizes the distances (it fixes which mirror image is meant),
    otherwise the best least-squares realization.
    """
    if sp.offsets is not None:
        res = edge_lengths(sp.offsets, sp.edges) - sp.d_star
        if np.max(np.abs(res)) <= REALIZABLE_TOL_M:
            return sp.offsets - sp.offsets[0], res, "configured offsets"
    p, res = best_realization(sp.n, sp.edges, sp.d_star, seed=seed)
    return p, res, "best realization"


def check_all(sp: CheckSpec) -> list[Finding]:
    """Every check of the module docstring, in a fixed order; numbers in each ``detail``."""
    best, res = best_realization(sp.n, sp.edges, sp.d_star, seed=0)
    realizable = float(np.max(np.abs(res))) <= REALIZABLE_TOL_M
    desired, _, where = desired_realization(sp)
    if where == "best realization":
        desired = best
    flips = flip_ambiguities(desired, sp.edges)
    p0 = sp.offsets if sp.offsets is not None else best
    source = "formation.offsets_m" if sp.offsets is not None else "best realization"
    return [
        _check_infinitesimal(sp, desired, f"desired realization ({where})"),
        _check_minimal(sp, desired, len(flips)),
        _check_realizable(sp, best, res),
        _check_flips(sp, desired, flips, realizable),
        _check_initial(sp, p0, source),
        _check_eq16(sp),
        _check_limits(sp),
        _check_eq17(sp),
        _check_enclosure(sp, desired, f"desired realization ({where})"),
        _check_eq7(sp),
        _check_obstacle_wall(sp),
        _check_obstacle_floor(sp),
        _check_free_space(sp),
        _check_navigation(sp),
        *physical_findings(sp),
    ]
