"""The headline figures of a flight (summary.json), computed from a trajectory alone.

The same function serves the in-process simulator, the ground station's estimates and the
simulator's truth log, so the figures of the three are comparable. Everything is measured over
the engaged window [t_engage_s, t_end_s]: the formation law, its bounds and the mission clock
start at engagement (t = 0 of rho(t)); take-off and the flight to the hover positions come before.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scenario import Scenario
from scenario.adapt import edge_arrays

FINAL_WINDOW_S = 10.0


@dataclass(frozen=True)
class Trajectory:
    t_s: np.ndarray  # (T,)
    positions_m: np.ndarray  # (T, n, 3) mission ENU


def load_trajectory(path: str | Path, n: int | None = None) -> Trajectory:
    """Read ``t_s,id,x_m,y_m,z_m``; keeps only the times at which every vehicle has a row."""
    path = Path(path)
    try:
        with path.open() as fh:
            header = fh.readline().strip()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if header != "t_s,id,x_m,y_m,z_m":
        raise ValueError(f"{path}: line 1: expected header t_s,id,x_m,y_m,z_m, got {header!r}")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: malformed row: {exc}") from exc
    if data.size == 0:
        raise ValueError(f"{path}: no rows")
    ids = data[:, 1].astype(int)
    n = int(ids.max()) + 1 if n is None else n
    # group rows by time; a time that lacks a vehicle (e.g. the last, cut-off write) is dropped
    times, inverse, counts = np.unique(data[:, 0], return_inverse=True, return_counts=True)
    pos = np.full((len(times), n, 3), np.nan)
    ok = ids < n
    pos[inverse[ok], ids[ok]] = data[ok, 2:5]
    complete = (counts >= n) & np.all(np.isfinite(pos), axis=(1, 2))
    return Trajectory(times[complete], pos[complete])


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


def summarize(traj: Trajectory, scenario: Scenario, *, t_engage_s: float, t_end_s: float | None = None,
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
    f = scenario.formation
    i, j, d_star = edge_arrays(scenario)

    dist = np.linalg.norm(p[:, i] - p[:, j], axis=-1)  # (T, l)
    e = dist - d_star
    decay = np.exp(-f.lambda_per_s * t)[:, None]
    rl = (d_star - f.d_low_m - f.rho_inf_m) * decay + f.rho_inf_m  # eq. 16
    ru = (f.d_up_m - d_star - f.rho_inf_m) * decay + f.rho_inf_m  # eq. 17 corrected
    ratio = np.where(e >= 0, e / ru, -e / rl)
    final = t >= t[-1] - FINAL_WINDOW_S

    a, b = np.triu_indices(n, 1)
    pair = np.linalg.norm(p[:, a] - p[:, b], axis=-1)
    leader_dist = np.linalg.norm(p[:, 1:] - p[:, :1], axis=-1) if n > 1 else np.zeros((len(t), 1))
    obs = scenario.workspace.obstacles
    if obs:
        c = np.array([o.center_m for o in obs])
        r = np.array([o.radius_m for o in obs])
        clear: float | None = float((np.linalg.norm(p[:, :, None, :] - c, axis=-1) - r).min())
    else:
        clear = None  # no obstacles: no clearance to report
    dt = np.diff(t)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=-1) / np.maximum(dt, 1e-9)[:, None]
    wp = waypoint_times(t, p.mean(axis=1), np.array(scenario.navigation.waypoints_m),
                        scenario.navigation.waypoint_tolerance_m)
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
        "feedforward": f.feedforward,
        "source": source,
        "t_engage_s": float(t_engage_s),
    }


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    """Strict JSON (no NaN or Infinity): a figure that cannot be computed is null."""
    Path(path).write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
