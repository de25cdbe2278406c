"""The headline figures of a flight (summary.json), computed from a trajectory alone.

The same function serves the in-process simulator, the ground station's estimates and the
simulator's truth log, so the figures of the three are comparable. Everything is measured over
the engaged window [t_engage_s, t_end_s]: the formation law, its bounds and the mission clock
start at engagement (t = 0 of rho(t)); take-off and the flight to the hover positions come before.

What the figures need of the scenario comes as plain arrays and values (:class:`FigureSpec`); the
callers build it from their scenario.

May import: the standard library, numpy, :mod:`rundir`. Never imports anything else of ours.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rundir.readers import Trajectory

FINAL_WINDOW_S = 10.0


@dataclass(frozen=True)
class FigureSpec:
    """The scenario's side of the figures: the formation graph, its bounds, obstacles and waypoints.

    Mission ENU frame, metres. ``feedforward`` is copied to the summary as it is.
    """

    edge_i: np.ndarray  # (m,) int, vehicle indices
    edge_j: np.ndarray  # (m,) int
    d_star_m: np.ndarray  # (m,) desired distances
    d_low_m: float  # the bounds of eqs. 16-17: d_low < distance < d_up, converging to +-rho_inf
    d_up_m: float
    rho_inf_m: float
    lambda_per_s: float
    obstacle_centers_m: np.ndarray  # (k, 3); k = 0: no obstacles, no clearance figure
    obstacle_radii_m: np.ndarray  # (k,)
    waypoints_m: np.ndarray  # (w, 3)
    waypoint_tolerance_m: float
    feedforward: Any


def edge_series(t_s: np.ndarray, positions_m: np.ndarray,
                spec: FigureSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per time and edge (T, m): distance, error e = distance - d*, and the prescribed bounds rho_low
    and rho_up (eqs. 16-17, magnitudes, -rho_low < e < rho_up) at mission time ``t_s`` (T,)."""
    i, j, d_star = spec.edge_i, spec.edge_j, spec.d_star_m
    dist = np.linalg.norm(positions_m[:, i] - positions_m[:, j], axis=-1)  # (T, m)
    decay = np.exp(-spec.lambda_per_s * t_s)[:, None]
    rl = (d_star - spec.d_low_m - spec.rho_inf_m) * decay + spec.rho_inf_m  # eq. 16
    ru = (spec.d_up_m - d_star - spec.rho_inf_m) * decay + spec.rho_inf_m  # eq. 17 corrected
    return dist, dist - d_star, rl, ru


def waypoint_times(t: np.ndarray, centroid: np.ndarray, waypoints: np.ndarray, tol: float) -> list[float | None]:
    """The paper's rule in order: waypoint k counts once ||p_c - w_k|| <= tol after waypoint k-1 did."""
    out: list[float | None] = []
    start = 0
    for w in waypoints:
        hit = np.nonzero(np.linalg.norm(centroid[start:] - w, axis=-1) <= tol)[0]
        if len(hit) == 0:
            out.extend([None] * (len(waypoints) - len(out)))
            break
        start += int(hit[0])
        out.append(float(t[start]))
    return out


def summarize(traj: Trajectory, spec: FigureSpec, *, t_engage_s: float, t_end_s: float | None = None,
              source: str, human_input_s: float = 0.0) -> dict[str, Any]:
    """summary.json figures of issue 2, over the engaged window."""
    if source not in ("truth", "estimate"):
        raise ValueError(f"source must be 'truth' or 'estimate', got {source!r}")
    t_end = float(traj.t_s[-1]) if t_end_s is None else float(t_end_s)
    sel = (traj.t_s >= t_engage_s - 1e-9) & (traj.t_s <= t_end + 1e-9)
    if sel.sum() < 2:
        raise ValueError(f"the trajectory has fewer than 2 samples between t = {t_engage_s:.2f} s and {t_end:.2f} s")
    t = traj.t_s[sel] - t_engage_s
    p = traj.positions_m[sel]
    n = p.shape[1]

    _, e, rl, ru = edge_series(t, p, spec)
    ratio = np.where(e >= 0, e / ru, -e / rl)
    final = t >= t[-1] - FINAL_WINDOW_S

    a, b = np.triu_indices(n, 1)
    pair = np.linalg.norm(p[:, a] - p[:, b], axis=-1)
    leader_dist = np.linalg.norm(p[:, 1:] - p[:, :1], axis=-1) if n > 1 else np.zeros((len(t), 1))
    if len(spec.obstacle_radii_m):
        c, r = spec.obstacle_centers_m, spec.obstacle_radii_m
        clear: float | None = float((np.linalg.norm(p[:, :, None, :] - c, axis=-1) - r).min())
    else:
        clear = None  # no obstacles: no clearance to report
    dt = np.diff(t)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=-1) / np.maximum(dt, 1e-9)[:, None]
    wp = waypoint_times(t, p.mean(axis=1), spec.waypoints_m, spec.waypoint_tolerance_m)
    return {
        "mission_complete": all(x is not None for x in wp),
        "waypoints_reached_s": wp,
        "duration_s": float(t[-1]),
        "max_bound_ratio": float(ratio.max()),
        "final_edge_error_max_m": float(np.abs(e[final]).max()),
        "min_pair_distance_m": float(pair.min()),
        "max_leader_distance_m": float(leader_dist.max()),
        "min_obstacle_clearance_m": clear,
        "min_altitude_m": float(p[..., 2].min()),
        "max_speed_m_s": float(speed.max()) if len(speed) else 0.0,
        "human_input_s": float(human_input_s),
        "feedforward": spec.feedforward,
        "source": source,
        "t_engage_s": float(t_engage_s),
    }
