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

from dataclasses import dataclass, replace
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


def _segment_spec(spec: FigureSpec, seg: dict[str, Any]) -> FigureSpec:
    """``spec`` with a segment's graph and bounds (segments.json): its edges, d* and the bounds it restarted."""
    if seg["upper_bound"] != "corrected":
        # edge_series draws eq. 17 corrected only; the as-printed bound is negative at t = 0 (refused by check)
        raise ValueError(f"segment {seg['index']}: upper_bound {seg['upper_bound']!r} cannot be judged, only "
                         f"'corrected' (eq. 17, ERRATA)")
    e = np.asarray(seg["edges"], dtype=np.intp).reshape(-1, 2)
    return replace(spec, edge_i=e[:, 0], edge_j=e[:, 1], d_star_m=np.asarray(seg["d_star_m"], dtype=float),
                   d_low_m=float(seg["d_low_m"]), d_up_m=float(seg["d_up_m"]), rho_inf_m=float(seg["rho_inf_m"]),
                   lambda_per_s=float(seg["lambda_per_s"]))


def flying_mask(t_s: np.ndarray, segments_doc: dict[str, Any]) -> np.ndarray:
    """(T, n) bool: which vehicles fly the formation at mission time ``t_s`` (T,): those of the latest
    segment with t0_s <= t, less any whose loss (``losses`` t_s) came at or before t. Before the first
    segment's t0_s nobody is counted (all False)."""
    n = int(segments_doc["n"])
    segs = segments_doc["segments"]
    t0 = np.array([s["t0_s"] for s in segs], dtype=float)
    k = np.searchsorted(t0, t_s, side="right") - 1  # (T,) the segment of each time, -1 before the first
    member = np.zeros((len(segs) + 1, n), dtype=bool)  # row len(segs) (= index -1): nobody
    for s in segs:
        member[s["index"], s["vehicles"]] = True
    mask = member[k]
    for loss in segments_doc["losses"]:
        mask[t_s >= float(loss["t_s"]), int(loss["id"])] = False
    return mask


def summarize_segments(traj: Trajectory, spec: FigureSpec, segments_doc: dict[str, Any], *, t_engage_s: float,
                       t_end_s: float | None, source: str, contact_distance_m: float) -> dict[str, Any]:
    """The figures of a run that may have re-planned after lost vehicles (issue 15), segment by segment.

    ``traj`` in its own clock, ``t_engage_s`` the time in it of mission time 0 (0 for the ground
    station's trajectory, summary.json ``t_engage_vehicle_s`` for the simulator's truth), ``t_end_s``
    the end of the judged window in the same clock (None: the trajectory's end); ``segments_doc`` a
    checked segments.json (:func:`rundir.readers.read_segments`, mission time); ``spec`` gives the
    obstacles, waypoints and tolerance (its graph and bounds are replaced by each segment's).

    - per segment: the bound ratio max |e| / rho of the segment's edges against the segment's bounds
      restarted at its t0_s (rho(t - t0_s), eqs. 16-17), over [t0_s, t_end_s] (t_end_s null, or past
      the window: the window's end); null when the window holds fewer than 2 samples of it or a
      position of one of its vehicles is missing (NaN) there;
    - ``bound_breaches``: segments whose max ratio >= 1;
    - ``min_pair_distance_m`` over every pair of vehicles of the trajectory, lost ones included while
      they are in it (NaN rows skipped), over the whole window; its margin over ``contact_distance_m``;
    - ``waypoints_reached_s`` (mission time) by the centroid of the vehicles flying at each time
      (:func:`flying_mask`), the waypoint order continuing across segments (the rule of
      :func:`waypoint_times`); ``mission_complete`` when every waypoint was reached.
    """
    if source not in ("truth", "estimate"):
        raise ValueError(f"source must be 'truth' or 'estimate', got {source!r}")
    n = int(segments_doc["n"])
    if traj.positions_m.shape[1] != n:
        raise ValueError(f"the trajectory has {traj.positions_m.shape[1]} vehicles, segments.json n = {n}")
    t_end = float(traj.t_s[-1]) if t_end_s is None else float(t_end_s)
    sel = (traj.t_s >= t_engage_s - 1e-9) & (traj.t_s <= t_end + 1e-9)
    if sel.sum() < 2:
        raise ValueError(f"the trajectory has fewer than 2 samples between t = {t_engage_s:.2f} s and {t_end:.2f} s")
    t = traj.t_s[sel] - t_engage_s  # mission time
    p = traj.positions_m[sel]
    t_last = float(t[-1])

    per: list[dict[str, Any]] = []
    for seg in segments_doc["segments"]:
        t0 = float(seg["t0_s"])
        end = t_last if seg["t_end_s"] is None else min(float(seg["t_end_s"]), t_last)
        w = (t >= t0 - 1e-9) & (t <= end + 1e-9)
        row: dict[str, Any] = {"index": seg["index"], "t0_s": t0, "t_end_s": end, "vehicles": list(seg["vehicles"]),
                               "leader": seg["leader"], "outcome": seg["outcome"], "edges": len(seg["edges"]),
                               "samples": int(w.sum()), "max_bound_ratio": None, "worst_edge": None}
        if w.sum() >= 2 and np.isfinite(p[w][:, seg["vehicles"]]).all():
            sspec = _segment_spec(spec, seg)
            _, e, rl, ru = edge_series(t[w] - t0, p[w], sspec)  # bounds restarted: a new t = 0 at t0
            ratio = np.where(e >= 0, e / ru, -e / rl)
            k = np.unravel_index(int(np.nanargmax(ratio)), ratio.shape)
            row["max_bound_ratio"] = float(ratio[k])
            row["worst_edge"] = [int(sspec.edge_i[k[1]]), int(sspec.edge_j[k[1]])]
            row["worst_t_s"] = float(t[w][k[0]])
        per.append(row)
    ratios = [r["max_bound_ratio"] for r in per if r["max_bound_ratio"] is not None]

    a, b = np.triu_indices(n, 1)
    pair = np.linalg.norm(p[:, a] - p[:, b], axis=-1)
    min_pair = float(np.nanmin(pair)) if np.isfinite(pair).any() else None
    flying = flying_mask(t, segments_doc)
    count = flying.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(flying[..., None], p, 0.0).sum(axis=1) / count[:, None]  # NaN when nobody flies
    wp = waypoint_times(t, centroid, spec.waypoints_m, spec.waypoint_tolerance_m)
    last = segments_doc["segments"][-1]
    lost_ids = sorted({int(x["id"]) for x in segments_doc["losses"]})
    return {
        "segments": per,
        "replans": len(segments_doc["segments"]) - 1,
        "bound_breaches": sum(r >= 1.0 for r in ratios),
        "max_bound_ratio": max(ratios) if ratios else None,
        "min_pair_distance_m": min_pair,
        "contact_distance_m": float(contact_distance_m),
        "contact_margin_m": None if min_pair is None else min_pair - float(contact_distance_m),
        "waypoints_reached_s": wp,
        "mission_complete": all(x is not None for x in wp),
        "lost": lost_ids,
        "vehicles_final": len([v for v in last["vehicles"] if v not in lost_ids]),
        "final": segments_doc["final"],
        "duration_s": t_last,
        "source": source,
        "t_engage_s": float(t_engage_s),
    }


def segment_edge_rows(t_s: np.ndarray, positions_m: np.ndarray, spec: FigureSpec,
                      segments_doc: dict[str, Any]) -> np.ndarray:
    """edges.csv rows (R, 8), columns of :data:`rundir.schema.EDGES`, time-major, for a run that may have
    re-planned: at each mission time ``t_s`` (T,) in a segment's [t0_s, t_end_s] (t_end_s null: on to the
    end) the distance, error and bounds of that segment's edges, its bounds restarted at its t0_s, and the
    segment's index. Times between a segment's end and the next one's t0 (the hold of a re-plan) have no
    rows. ``positions_m`` (T, n, 3); ``spec`` as in :func:`summarize_segments`."""
    t = np.asarray(t_s, dtype=float)
    pieces = []
    for seg in segments_doc["segments"]:
        t0 = float(seg["t0_s"])
        end = np.inf if seg["t_end_s"] is None else float(seg["t_end_s"])
        nxt = [float(s["t0_s"]) for s in segments_doc["segments"] if s["index"] == seg["index"] + 1]
        w = (t >= t0 - 1e-9) & (t <= end + 1e-9) & (t < (nxt[0] if nxt else np.inf) - 1e-9)
        if not w.any():
            continue
        sspec = _segment_spec(spec, seg)
        d, e, rl, ru = edge_series(t[w] - t0, positions_m[w], sspec)
        m = len(sspec.edge_i)
        k = int(w.sum())
        pieces.append(np.column_stack([np.repeat(t[w], m), np.tile(sspec.edge_i, k), np.tile(sspec.edge_j, k),
                                       d.ravel(), e.ravel(), rl.ravel(), ru.ravel(), np.full(k * m, seg["index"])]))
    return np.concatenate(pieces) if pieces else np.zeros((0, 8))
