"""Plots of a run directory in the style of the paper's figures 5-19, and an offline HTML report.

A run directory (from ``formation simulate``, ``formation gcs --out`` or the demo) holds
``trajectory.csv``, ``edges.csv``, ``commands.csv``, ``summary.json`` and ``scenario.yaml``.
Only ``trajectory.csv`` is required: every other file that is missing removes the plots (or the
decorations: obstacles, waypoints) that need it, and the report says so.

Matplotlib is used through its object API (``Figure`` + the Agg canvas), never ``pyplot``, so
drawing does not touch global state or need a display, and it is imported only when drawing.

    formation report runs/2026-01-01T00-00 --html
"""

from __future__ import annotations

import argparse
import html
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenario import ConfigError, Scenario, load_scenario

TRAJECTORY_COLUMNS = ("t_s", "id", "x_m", "y_m", "z_m")
EDGE_COLUMNS = ("t_s", "i", "j", "distance_m", "error_m", "rho_low_m", "rho_up_m")
COMMAND_COLUMNS = ("t_s", "id", "vx_m_s", "vy_m_s", "vz_m_s",
                   "human_x_m_s", "human_y_m_s", "human_z_m_s", "human_weight")

# file name -> caption, in the order the report shows them (paper figure numbers in brackets)
PLOTS: dict[str, str] = {
    "paths_3d.png": "3D paths of every vehicle; red spheres are the obstacles, green spheres the "
                    "waypoints (tolerance radius) (fig. 6/13)",
    "snapshots.png": "The formation at 12 instants, top view and side view; the gray circle is the "
                     "enclosing sphere r_c around the centroid (fig. 5/12)",
    "leader_vs_centroid.png": "Leader path vs the formation centroid (fig. 7/15)",
    "edge_errors.png": "Distance errors e_ij(t) inside their prescribed bounds (fig. 8/16)",
    "commands_x.png": "Velocity commands along the x axis, mission ENU frame (fig. 9/17)",
    "commands_y.png": "Velocity commands along the y axis, mission ENU frame (fig. 10/18)",
    "commands_z.png": "Velocity commands along the z axis, mission ENU frame (fig. 11/19)",
    "human.png": "Human velocity commands u(t) and the blending weight r(p) of eq. 12 (fig. 14)",
}

_MAX_LINE_POINTS = 3000  # per drawn time series; more only costs time, not visible detail
_DPI = 110


class RunDataError(ValueError):
    """A run-directory file that is missing, empty or malformed; names the file (and line)."""

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


# ---------------------------------------------------------------------------------------------
# Reading


def read_csv(path: str | Path, required: Sequence[str], allow_no_rows: bool = False) -> dict[str, np.ndarray]:
    """Numeric columns of a CSV with a header line, by name (float arrays, one per column).

    The parse is vectorized (``np.loadtxt``); only when it fails are rows scanned one by one to
    name the first bad line. Raises RunDataError for a missing or empty file, a missing column,
    a row with the wrong number of fields, a value that is not a finite number, or no data rows
    (unless ``allow_no_rows``: then empty columns).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDataError(p, "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDataError(p, f"cannot read file: {exc}") from exc
    lines = text.splitlines()
    # keep the line number of every non-blank line so errors can point at the file's own lines
    numbered = [(k + 1, ln) for k, ln in enumerate(lines) if ln.strip()]
    if not numbered:
        raise RunDataError(p, "empty file (no header line)")
    header_no, header_line = numbered[0]
    header = [h.strip() for h in header_line.split(",")]
    missing = [c for c in required if c not in header]
    if missing:
        raise RunDataError(p, f"header has no column {missing[0]!r} (expected columns: "
                              f"{', '.join(required)}; got: {', '.join(header)})", header_no)
    rows = numbered[1:]
    if not rows:
        if allow_no_rows:
            return {name: np.empty(0) for name in required}
        raise RunDataError(p, "no data rows (only a header)", header_no + 1)
    try:
        data = np.loadtxt([ln for _, ln in rows], delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        _raise_first_bad_row(p, header, rows)
        raise  # not reached: the scan always finds the row loadtxt choked on
    if data.shape[1] != len(header):
        raise RunDataError(p, f"rows have {data.shape[1]} fields but the header has {len(header)}",
                           rows[0][0])
    cols = [header.index(c) for c in required]
    bad = ~np.isfinite(data[:, cols])
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise RunDataError(p, f"column {required[c]!r} is not a finite number: "
                              f"{rows[r][1].split(',')[cols[c]].strip()!r}", rows[r][0])
    return {name: data[:, k] for name, k in zip(required, cols, strict=True)}


def _raise_first_bad_row(p: Path, header: list[str], rows: list[tuple[int, str]]) -> None:
    for line_no, ln in rows:
        fields = ln.split(",")
        if len(fields) != len(header):
            raise RunDataError(p, f"has {len(fields)} fields, the header has {len(header)}", line_no)
        for name, value in zip(header, fields, strict=True):
            try:
                float(value)
            except ValueError:
                raise RunDataError(p, f"column {name!r} is not a number: {value.strip()!r}", line_no) from None
    raise RunDataError(p, "cannot be parsed as numbers")


def _ids(p: Path, values: np.ndarray, name: str) -> np.ndarray:
    ints = np.rint(values)
    if np.any(np.abs(values - ints) > 1e-9) or np.any(ints < 0):
        raise RunDataError(p, f"column {name!r} must hold non-negative integer vehicle ids")
    return ints.astype(int)


@dataclass
class RunData:
    """A run directory, loaded and pivoted to arrays. ``None`` where the file is missing."""

    run_dir: Path
    times: np.ndarray  # (T,) s
    ids: np.ndarray  # (n,) vehicle ids, sorted; ids[leader] is the leader
    positions: np.ndarray  # (T, n, 3) mission ENU m; NaN where a vehicle was not logged
    leader: int  # index into ids
    edge_times: np.ndarray | None = None  # (Te,)
    edge_pairs: np.ndarray | None = None  # (E, 2) vehicle ids
    edge_error: np.ndarray | None = None  # (Te, E) m
    edge_distance: np.ndarray | None = None
    rho_low: np.ndarray | None = None  # (Te, E) m, magnitude: the lower bound is -rho_low
    rho_up: np.ndarray | None = None
    command_times: np.ndarray | None = None  # (Tc,)
    commands: np.ndarray | None = None  # (Tc, n, 3) m/s, columns ordered like ids
    human: np.ndarray | None = None  # (Tc, 3) m/s, raw human input u(t)
    human_weight: np.ndarray | None = None  # (Tc,) r(p)
    summary: dict[str, Any] | None = None
    scenario: Scenario | None = None
    notes: list[str] = field(default_factory=list)  # what is missing and what that removes

    @property
    def centroid(self) -> np.ndarray:
        """(T, 3) mean position of every vehicle (the leader included)."""
        return np.nanmean(self.positions, axis=1)

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0])


def _pivot(p: Path, t: np.ndarray, keys: np.ndarray, values: np.ndarray,
           key_order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Long rows (t, key, values...) to (times, keys, array[T, K, ...]); NaN where a row is absent."""
    times, ti = np.unique(t, return_inverse=True)
    if key_order is None:
        # keys in order of first appearance (edges as the logger lists them, i.e. as the config)
        uniq, first, ki = np.unique(keys, return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        key_order, ki = uniq[order], rank[ki]
    else:
        ki = np.searchsorted(key_order, keys)
        ki = np.clip(ki, 0, len(key_order) - 1)
        unknown = key_order[ki] != keys
        if unknown.any():
            raise RunDataError(p, f"vehicle id {int(keys[unknown][0])} does not appear in trajectory.csv")
    out = np.full((len(times), len(key_order)) + values.shape[1:], np.nan)
    out[ti, ki] = values
    return times, key_order, out


def load_run(run_dir: str | Path) -> RunData:
    """Read every file of a run directory that exists. Raises RunDataError / ConfigError on bad files."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunDataError(d, "is not a directory")
    tp = d / "trajectory.csv"
    if not tp.exists():
        raise RunDataError(tp, "file not found: this is not a run directory (formation simulate, "
                               "formation gcs --out and formation demo write one)")
    c = read_csv(tp, TRAJECTORY_COLUMNS)
    vid = _ids(tp, c["id"], "id")
    xyz = np.stack([c["x_m"], c["y_m"], c["z_m"]], axis=1)
    times, ids, pos = _pivot(tp, c["t_s"], vid, xyz)
    if len(times) < 2:
        raise RunDataError(tp, f"needs at least 2 logged times, has {len(times)}")
    notes: list[str] = []
    if 0 in ids:
        leader = int(np.flatnonzero(ids == 0)[0])
    else:
        leader = 0
        notes.append(f"trajectory.csv has no id 0; vehicle {int(ids[0])} is drawn as the leader")
    run = RunData(d, times, ids, pos, leader, notes=notes)

    # a header-only optional file is what a run that stopped before engagement leaves: say so and
    # draw the rest rather than refuse the whole report
    ep = d / "edges.csv"
    c = read_csv(ep, EDGE_COLUMNS, allow_no_rows=True) if ep.exists() else None
    if c is not None and len(c["t_s"]) == 0:
        notes.append("edges.csv has no data rows: no edge-error plot")
    elif c is not None:
        i = _ids(ep, c["i"], "i")
        j = _ids(ep, c["j"], "j")
        pair_key = i * 100_000 + j  # one scalar per (i, j) so the pivot stays vectorized
        vals = np.stack([c["error_m"], c["distance_m"], c["rho_low_m"], c["rho_up_m"]], axis=1)
        et, keys, arr = _pivot(ep, c["t_s"], pair_key, vals)
        run.edge_times = et
        run.edge_pairs = np.stack([keys // 100_000, keys % 100_000], axis=1)
        run.edge_error, run.edge_distance = arr[..., 0], arr[..., 1]
        # the file may store the lower bound as a magnitude (paper: -rho_low < e) or signed
        run.rho_low, run.rho_up = np.abs(arr[..., 2]), arr[..., 3]
    else:
        notes.append("edges.csv is missing: no edge-error plot, snapshot edges from scenario.yaml")

    cp = d / "commands.csv"
    c = read_csv(cp, COMMAND_COLUMNS, allow_no_rows=True) if cp.exists() else None
    if c is not None and len(c["t_s"]) == 0:
        notes.append("commands.csv has no data rows: no velocity-command or human-command plots")
    elif c is not None:
        vid = _ids(cp, c["id"], "id")
        v = np.stack([c["vx_m_s"], c["vy_m_s"], c["vz_m_s"]], axis=1)
        ct, _, arr = _pivot(cp, c["t_s"], vid, v, key_order=ids)
        run.command_times, run.commands = ct, arr
        # the human columns repeat on every row of a time: take the first row of each time
        _, first = np.unique(c["t_s"], return_index=True)
        run.human = np.stack([c["human_x_m_s"], c["human_y_m_s"], c["human_z_m_s"]], axis=1)[first]
        run.human_weight = c["human_weight"][first]
    else:
        notes.append("commands.csv is missing: no velocity-command or human-command plots")

    sp = d / "summary.json"
    if sp.exists():
        try:
            run.summary = json.loads(sp.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise RunDataError(sp, f"not valid JSON: {exc.msg}", exc.lineno) from exc
        if not isinstance(run.summary, dict):
            raise RunDataError(sp, "must hold a JSON object")
    else:
        notes.append("summary.json is missing: no table of figures")

    yp = d / "scenario.yaml"
    if yp.exists():
        run.scenario = load_scenario(yp)
    else:
        notes.append("scenario.yaml is missing: no obstacles or waypoints drawn")
    return run


# ---------------------------------------------------------------------------------------------
# Drawing helpers


def envelope_indices(n: int, max_points: int = _MAX_LINE_POINTS, y: np.ndarray | None = None) -> np.ndarray:
    """Indices that keep at most ~max_points samples of a series of length n.

    With ``y`` (shape (n,) or (n, k)) the minimum and maximum of every bucket are kept, so that a
    spike (a bound nearly touched) survives the thinning; without, a plain stride.
    """
    if n <= max_points:
        return np.arange(n)
    if y is None:
        idx = np.linspace(0, n - 1, max_points).round().astype(int)
        return np.unique(idx)
    y2 = np.asarray(y, dtype=float).reshape(n, -1)
    bucket = int(math.ceil(2 * n / max_points))
    nb = n // bucket
    head = y2[: nb * bucket].reshape(nb, bucket, -1)
    base = (np.arange(nb) * bucket)[:, None]
    # NaN-safe arg-extrema: treat NaN as neutral
    lo = np.nanargmin(np.where(np.isnan(head), np.inf, head), axis=1) + base
    hi = np.nanargmax(np.where(np.isnan(head), -np.inf, head), axis=1) + base
    idx = np.concatenate([lo.ravel(), hi.ravel(), np.arange(nb * bucket, n), [0, n - 1]])
    return np.unique(idx)


def snapshot_indices(times: np.ndarray, count: int = 12) -> np.ndarray:
    """Indices of ``count`` logged times spread evenly in time from the first to the last."""
    targets = np.linspace(times[0], times[-1], count)
    idx = np.clip(np.searchsorted(times, targets), 0, len(times) - 1)
    prev = np.clip(idx - 1, 0, len(times) - 1)
    closer = np.abs(times[prev] - targets) < np.abs(times[idx] - targets)
    return np.unique(np.where(closer, prev, idx))


def _vehicle_label(run: RunData, k: int) -> str:
    vid = int(run.ids[k])
    return f"Q{vid} (leader)" if k == run.leader else f"Q{vid}"


def _vehicle_colors(run: RunData) -> list[str]:
    # leader black; followers avoid red and green, which mean obstacles and waypoints
    palette = ["tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "tab:olive",
               "tab:gray"]
    colors: list[str] = []
    for k in range(len(run.ids)):
        colors.append("black" if k == run.leader else palette[(k - (k > run.leader)) % len(palette)])
    return colors


def _new_figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI)
    return path


def _sphere(ax: Any, center: Sequence[float], radius: float, color: str, alpha: float) -> None:
    u = np.linspace(0, 2 * np.pi, 24)
    v = np.linspace(0, np.pi, 13)
    x = center[0] + radius * np.outer(np.cos(u), np.sin(v))
    y = center[1] + radius * np.outer(np.sin(u), np.sin(v))
    z = center[2] + radius * np.outer(np.ones_like(u), np.cos(v))
    ax.plot_surface(x, y, z, color=color, alpha=alpha, linewidth=0, antialiased=False, shade=True)


def _world_points(run: RunData) -> np.ndarray:
    """Every point that the 3D axes must hold: paths, obstacle and waypoint spheres, the floor."""
    pts = [run.positions.reshape(-1, 3)]
    sc = run.scenario
    if sc is not None:
        for ob in sc.workspace.obstacles:
            c = np.asarray(ob.center_m)
            pts.append(np.stack([c - ob.radius_m, c + ob.radius_m]))
        tol = sc.navigation.waypoint_tolerance_m
        for w in sc.navigation.waypoints_m:
            c = np.asarray(w)
            pts.append(np.stack([c - tol, c + tol]))
        floor = np.array([[np.nan, np.nan, sc.workspace.floor_z_m]])
        pts.append(floor)
    return np.concatenate(pts)


def _bounds(points: np.ndarray, pad_frac: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    lo = np.nanmin(points, axis=0)
    hi = np.nanmax(points, axis=0)
    span = np.maximum(hi - lo, 1.0)
    return lo - pad_frac * span, hi + pad_frac * span


def _equal_3d(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    """Same metres per unit on all three axes: limits from the data, box proportional to them."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")


def _scene_3d(ax: Any, run: RunData) -> None:
    sc = run.scenario
    if sc is None:
        return
    for ob in sc.workspace.obstacles:
        _sphere(ax, ob.center_m, ob.radius_m, "red", 0.45)
    tol = sc.navigation.waypoint_tolerance_m
    for k, w in enumerate(sc.navigation.waypoints_m):
        _sphere(ax, w, tol, "green", 0.35)
        ax.text(w[0], w[1], w[2] + tol * 1.3, f"w{k + 1}", color="darkgreen", fontsize=9)


def _legend_proxies(run: RunData) -> list[Any]:
    from matplotlib.lines import Line2D

    if run.scenario is None:
        return []
    return [Line2D([], [], marker="o", linestyle="", color="red", alpha=0.6, markersize=10, label="obstacle"),
            Line2D([], [], marker="o", linestyle="", color="green", alpha=0.5, markersize=10,
                   label="waypoint (tolerance)")]


def _title_prefix(run: RunData) -> str:
    return f"{run.scenario.name}: " if run.scenario is not None else ""


# ---------------------------------------------------------------------------------------------
# The figures


def plot_paths_3d(run: RunData, path: Path) -> Path:
    fig = _new_figure(10, 8)
    ax = fig.add_subplot(projection="3d")
    colors = _vehicle_colors(run)
    idx = envelope_indices(len(run.times))
    for k in range(len(run.ids)):
        p = run.positions[idx, k]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colors[k], lw=2.0 if k == run.leader else 1.2,
                label=_vehicle_label(run, k))
        first = np.flatnonzero(np.isfinite(p[:, 0]))
        if first.size:
            ax.scatter(*p[first[0]], color=colors[k], marker="o", s=18)
            ax.scatter(*p[first[-1]], color=colors[k], marker="s", s=18)
    _scene_3d(ax, run)
    _equal_3d(ax, *_bounds(_world_points(run)))
    ax.view_init(elev=28, azim=-60)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _legend_proxies(run), loc="upper left", fontsize=9)
    fig.suptitle(f"{_title_prefix(run)}motion of the system in 3D (o start, \u25a1 end)", fontsize=13)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.94)
    return _save(fig, path)


def _edge_pairs_for_drawing(run: RunData) -> list[tuple[int, int]]:
    """Index pairs (into run.ids) of the formation graph: from edges.csv, else the scenario."""
    if run.edge_pairs is not None:
        pairs = [(int(i), int(j)) for i, j in run.edge_pairs]
    elif run.scenario is not None:
        pairs = [(e.i, e.j) for e in run.scenario.formation.edges]
    else:
        return []
    where = {int(v): k for k, v in enumerate(run.ids)}
    return [(where[i], where[j]) for i, j in pairs if i in where and j in where]


def plot_snapshots(run: RunData, path: Path, count: int = 12) -> Path:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    snaps = snapshot_indices(run.times, count)
    ncols = 4
    nrows = int(math.ceil(len(snaps) / ncols))
    lo, hi = _bounds(_world_points(run), 0.04)
    top_h = (hi[1] - lo[1]) / (hi[0] - lo[0])
    side_h = (hi[2] - lo[2]) / (hi[0] - lo[0])
    fig_w = 16.0
    cell_w = fig_w / ncols
    fig_h = nrows * cell_w * (top_h + side_h) * 1.0 + 1.6
    fig = _new_figure(fig_w, fig_h)
    # one cell per instant, each a top view over a side view kept close together
    outer = fig.add_gridspec(nrows, ncols, hspace=0.16, wspace=0.10, left=0.045, right=0.99,
                             bottom=0.5 / fig_h, top=1 - 1.05 / fig_h)
    colors = _vehicle_colors(run)
    pairs = _edge_pairs_for_drawing(run)
    cen = run.centroid
    sc = run.scenario
    r_c = sc.formation.enclosing_radius_m if sc is not None else None
    leader_path = run.positions[:, run.leader]
    thin = envelope_indices(len(run.times), 1500)
    for n, ti in enumerate(snaps):
        r, c = divmod(n, ncols)
        p = run.positions[ti]
        cells = outer[r, c].subgridspec(2, 1, height_ratios=[top_h, side_h], hspace=0.04)
        for view, (a, b) in enumerate(((0, 1), (0, 2))):
            ax = fig.add_subplot(cells[view])
            if sc is not None:
                for ob in sc.workspace.obstacles:
                    ax.add_patch(Circle((ob.center_m[a], ob.center_m[b]), ob.radius_m, color="red", alpha=0.45,
                                        lw=0))
                tol = sc.navigation.waypoint_tolerance_m
                for w in sc.navigation.waypoints_m:
                    ax.add_patch(Circle((w[a], w[b]), tol, color="green", alpha=0.4, lw=0))
                if view == 1:  # the ground under the side view
                    fz = sc.workspace.floor_z_m
                    ax.add_patch(Rectangle((lo[0], lo[2]), hi[0] - lo[0], fz - lo[2], color="0.8", lw=0))
            past = thin[thin <= ti]
            ax.plot(leader_path[past, a], leader_path[past, b], color="0.55", lw=0.8)
            radius = r_c if r_c is not None else float(np.nanmax(np.linalg.norm(p - cen[ti], axis=1)))
            ax.add_patch(Circle((cen[ti, a], cen[ti, b]), radius, fill=False, ec="0.45", lw=1.0))
            if pairs:
                segs = np.array([[p[i, [a, b]], p[j, [a, b]]] for i, j in pairs])
                ax.add_collection(LineCollection(segs, colors="0.25", linewidths=0.7))
            ax.scatter(p[:, a], p[:, b], c=colors, s=9, zorder=3)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[b], hi[b])
            ax.set_aspect("equal", adjustable="box")
            ax.tick_params(labelsize=7)
            if view == 0:
                ax.set_title(f"t = {run.times[ti] - run.times[0]:.1f} s", fontsize=10)
                ax.set_ylabel("y (m)" if c == 0 else "", fontsize=8)
                ax.set_xticklabels([])
            else:
                ax.set_ylabel("z (m)" if c == 0 else "", fontsize=8)
                ax.set_xlabel("x (m)", fontsize=8)
            if c != 0:
                ax.set_yticklabels([])
    fig.suptitle(f"{_title_prefix(run)}progress of the mission at {len(snaps)} instants "
                 "(top: top view x-y, below: side view x-z)", fontsize=13)
    return _save(fig, path)


def plot_leader_vs_centroid(run: RunData, path: Path) -> Path:
    fig = _new_figure(10, 9)
    gs = fig.add_gridspec(2, 1, height_ratios=[3.2, 1], hspace=0.02, left=0.09, right=0.97, bottom=0.07,
                          top=0.93)
    ax = fig.add_subplot(gs[0], projection="3d")
    idx = envelope_indices(len(run.times))
    lead = run.positions[:, run.leader]
    cen = run.centroid
    ax.plot(lead[idx, 0], lead[idx, 1], lead[idx, 2], color="black", lw=2.0,
            label=f"leader Q{int(run.ids[run.leader])}")
    ax.plot(cen[idx, 0], cen[idx, 1], cen[idx, 2], color="tab:blue", lw=1.6, ls="--", label="centroid")
    _scene_3d(ax, run)
    _equal_3d(ax, *_bounds(_world_points(run)))
    ax.view_init(elev=28, azim=-60)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _legend_proxies(run), loc="upper left", fontsize=9)
    ax2 = fig.add_subplot(gs[1])
    dist = np.linalg.norm(lead - cen, axis=1)
    t = run.times - run.times[0]
    k = envelope_indices(len(t), y=dist)
    ax2.plot(t[k], dist[k], color="tab:purple")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("|leader - centroid| (m)")
    ax2.set_xlim(t[0], t[-1])
    ax2.set_ylim(bottom=0)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"{_title_prefix(run)}3D trajectories of the leader and the formation centroid "
                 f"(max gap {np.nanmax(dist):.2f} m)", fontsize=13)
    return _save(fig, path)


def _edge_name(i: int, j: int) -> str:
    return f"e_{{{i}{j}}}" if i < 10 and j < 10 else f"e_{{{i},{j}}}"


def plot_edge_errors(run: RunData, path: Path) -> Path:
    assert run.edge_times is not None and run.edge_pairs is not None
    assert run.edge_error is not None and run.rho_low is not None and run.rho_up is not None
    t = run.edge_times - run.times[0]
    n_edges = len(run.edge_pairs)
    # bound ratio as in summary.json: e/rho_up above zero, -e/rho_low below
    err = run.edge_error
    with np.errstate(divide="ignore", invalid="ignore"):
        # same as e >= 0 ? e/rho_up : -e/rho_low for positive bounds, without a "-0.00" for e = -0
        ratio = np.maximum(err / run.rho_up, -err / run.rho_low)
    worst = float(np.nanmax(ratio)) if np.isfinite(ratio).any() else float("nan")
    if n_edges <= 16:
        ncols = 2 if n_edges > 1 else 1
        nrows = int(math.ceil(n_edges / ncols))
        fig = _new_figure(12, 1.9 * nrows + 1.3)
        axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
        for e in range(n_edges):
            ax = axes[e // ncols][e % ncols]
            k = envelope_indices(len(t), y=np.stack([err[:, e], run.rho_low[:, e], run.rho_up[:, e]], 1))
            ax.fill_between(t[k], -run.rho_low[k, e], run.rho_up[k, e], color="tab:green", alpha=0.12, lw=0)
            ax.plot(t[k], run.rho_up[k, e], color="tab:red", lw=1.0, ls="--", label=r"$\bar\rho_{ij}(t)$")
            ax.plot(t[k], -run.rho_low[k, e], color="tab:orange", lw=1.0, ls="--",
                    label=r"$-\underline{\rho}_{ij}(t)$")
            ax.plot(t[k], err[k, e], color="tab:blue", lw=1.2, label=r"$e_{ij}(t)$")
            ax.axhline(0, color="0.6", lw=0.6)
            i, j = (int(v) for v in run.edge_pairs[e])
            ax.set_title(f"${_edge_name(i, j)}$  (max ratio {np.nanmax(ratio[:, e]):.2f})", fontsize=10)
            ax.set_ylabel("error (m)", fontsize=9)
            ax.grid(alpha=0.3)
            ax.set_xlim(t[0], t[-1])
        for e in range(n_edges, nrows * ncols):
            axes[e // ncols][e % ncols].set_visible(False)
        for c in range(ncols):
            axes[-1][c].set_xlabel("time (s)")
            if nrows * ncols > n_edges and c == ncols - 1 and nrows > 1:
                axes[-2][c].set_xlabel("time (s)")
                axes[-2][c].xaxis.set_tick_params(labelbottom=True)
        axes[0][0].legend(loc="upper right", fontsize=8, ncol=3)
    else:
        # too many edges for one panel each: all errors over the widest bounds
        fig = _new_figure(12, 6)
        ax = fig.add_subplot()
        k = envelope_indices(len(t), y=err)
        ax.plot(t[k], err[k], lw=0.8)
        ax.plot(t[k], np.nanmin(run.rho_up[k], axis=1), color="tab:red", ls="--", label="min upper bound")
        ax.plot(t[k], -np.nanmin(run.rho_low[k], axis=1), color="tab:orange", ls="--",
                label="max lower bound")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("error (m)")
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"{_title_prefix(run)}distance formation errors and their prescribed bounds "
                 f"(max bound ratio {worst:.3f})", fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def plot_commands(run: RunData, axis: int, path: Path) -> Path:
    assert run.command_times is not None and run.commands is not None
    name = "xyz"[axis]
    t = run.command_times - run.times[0]
    v = run.commands[:, :, axis]
    colors = _vehicle_colors(run)
    n = v.shape[1]
    k = envelope_indices(len(t), y=v)
    if n <= 8:
        fig = _new_figure(11, 1.5 * n + 1.2)
        axes = fig.subplots(n, 1, sharex=True, sharey=True, squeeze=False)[:, 0]
        for q in range(n):
            axes[q].plot(t[k], v[k, q], color=colors[q], lw=1.1)
            axes[q].axhline(0, color="0.6", lw=0.6)
            axes[q].set_ylabel(f"{_vehicle_label(run, q)}\n$v_{name}$ (m/s)", fontsize=9)
            axes[q].grid(alpha=0.3)
        axes[-1].set_xlabel("time (s)")
        axes[-1].set_xlim(t[0], t[-1])
    else:
        fig = _new_figure(11, 5)
        ax = fig.add_subplot()
        for q in range(n):
            ax.plot(t[k], v[k, q], color=colors[q], lw=0.9, label=_vehicle_label(run, q))
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"$v_{name}$ (m/s)")
        ax.legend(fontsize=8, ncol=4)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{_title_prefix(run)}linear velocity commands along the {name} axis "
                 "(mission ENU frame)", fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def plot_human(run: RunData, path: Path) -> Path:
    assert run.command_times is not None and run.human is not None and run.human_weight is not None
    t = run.command_times - run.times[0]
    u = run.human
    active = np.linalg.norm(u, axis=1) > 1e-9
    fig = _new_figure(11, 8)
    axes = fig.subplots(4, 1, sharex=True)
    k = envelope_indices(len(t), y=np.column_stack([u, run.human_weight]))
    labels = ("$u_x$ (m/s)", "$u_y$ (m/s)", "$u_z$ (m/s)")
    lim = max(float(np.nanmax(np.abs(u))) * 1.15, 0.1)
    for a in range(3):
        ax = axes[a]
        ax.fill_between(t, -lim, lim, where=active, color="tab:orange", alpha=0.12, lw=0, step="mid")
        color = ("tab:blue", "tab:green", "tab:purple")[a]
        ax.plot(t[k], u[k, a], color=color, lw=1.3, label="u(t), raw input")
        # what reaches the leader after eq. 11-12: the input faded by r(p) near obstacles
        ax.plot(t[k], run.human_weight[k] * u[k, a], color="black", lw=0.9, ls=":", label="r(p) u(t)")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(labels[a])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[3].plot(t[k], run.human_weight[k], color="black", lw=1.2)
    axes[3].set_ylim(-0.05, 1.05)
    axes[3].set_ylabel("weight r(p)")
    axes[3].set_xlabel("time (s)")
    axes[3].grid(alpha=0.3)
    axes[3].set_xlim(t[0], t[-1])
    dt = np.diff(t, append=t[-1])
    active_s = float(np.sum(dt[active]))
    note = f"human input active for {active_s:.1f} s (shaded)" if active.any() else "no human input in this run"
    fig.suptitle(f"{_title_prefix(run)}human velocity commands u(t) and weight r(p); {note}", fontsize=13)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def write_plots(run_dir: Path, out_dir: Path | None = None, *, notes: list[str] | None = None) -> list[Path]:
    """Draw every plot the run directory has data for; returns the PNG paths written.

    ``notes`` (optional) receives one line per missing input and what it removes. Raises
    RunDataError (no trajectory.csv, a malformed file) or ConfigError (a bad scenario.yaml).
    """
    run = load_run(run_dir)
    out = Path(run_dir) if out_dir is None else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [plot_paths_3d(run, out / "paths_3d.png"),
               plot_snapshots(run, out / "snapshots.png"),
               plot_leader_vs_centroid(run, out / "leader_vs_centroid.png")]
    if run.edge_times is not None:
        written.append(plot_edge_errors(run, out / "edge_errors.png"))
    if run.commands is not None:
        written += [plot_commands(run, a, out / f"commands_{'xyz'[a]}.png") for a in range(3)]
        written.append(plot_human(run, out / "human.png"))
    if notes is not None:
        notes.extend(run.notes)
    return written


# ---------------------------------------------------------------------------------------------
# HTML


def _fmt_number(v: Any, digits: int = 3) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}f}" if math.isfinite(v) else str(v)
    if v is None:
        return "n/a"
    return str(v)


def _fmt_waypoints(v: Any) -> str:
    if not isinstance(v, list):
        return _fmt_number(v, 1)
    return ", ".join("not reached" if x is None else f"w{k + 1}: {_fmt_number(x, 1)}" for k, x in enumerate(v))


def _summary_rows(summary: dict[str, Any], sc: Scenario | None) -> list[tuple[str, str, str, str, str]]:
    """(quantity, value, unit, requirement, verdict) for the known keys, then any other key."""
    floor = sc.workspace.floor_z_m if sc is not None else None
    d_low = sc.formation.d_low_m if sc is not None else None
    r_c = sc.formation.enclosing_radius_m if sc is not None else None

    def check(v: Any, ok: Any) -> str:
        if not isinstance(v, (int, float)) or isinstance(v, bool) or ok is None:
            return ""
        return "pass" if ok(float(v)) else "FAIL"

    spec: list[tuple[str, str, str, int, str, Any]] = [
        ("mission_complete", "Mission complete", "", 0, "true", lambda v: bool(v)),
        ("waypoints_reached_s", "Waypoints reached at", "s", 1, "", None),
        ("duration_s", "Duration", "s", 1, "", None),
        ("t_engage_s", "Formation engaged at (t = 0 of \u03c1(t))", "s", 1, "", None),
        ("max_bound_ratio", "Max bound ratio e/\u03c1 (after engagement)", "", 3, "< 1", lambda v: v < 1),
        ("final_edge_error_max_m", "Max |edge error| over the last 10 s", "m", 3, "", None),
        ("min_pair_distance_m", "Min distance between two vehicles", "m", 3,
         f"> d_low = {d_low:g} m" if d_low is not None else "",
         (lambda v: v > d_low) if d_low is not None else None),
        ("max_leader_distance_m", "Max distance of a vehicle from the leader", "m", 3,
         f"\u2264 r_c = {r_c:g} m" if r_c is not None else "",
         (lambda v: v <= r_c) if r_c is not None else None),
        ("min_obstacle_clearance_m", "Min clearance to an obstacle surface", "m", 3, "> 0 m", lambda v: v > 0),
        ("min_altitude_m", "Min altitude", "m", 3, f"\u2265 floor = {floor:g} m" if floor is not None else "",
         (lambda v: v >= floor) if floor is not None else None),
        ("max_speed_m_s", "Max speed of a vehicle", "m/s", 3, "", None),
        ("human_input_s", "Time with human input", "s", 1, "", None),
        ("bound_violations", "Control steps outside the bounds", "", 0, "= 0", lambda v: v == 0),
        ("feedforward", "Feed-forward mode", "", 0, "", None),
        ("model", "Vehicle model", "", 0, "", None),
        ("control_rate_hz", "Control rate", "Hz", 0, "", None),
        ("source", "Source of positions", "", 0, "", None),
    ]
    rows = []
    for key, label, unit, digits, req, ok in spec:
        if key not in summary:
            continue
        v = summary[key]
        if key == "waypoints_reached_s":
            value = _fmt_waypoints(v)
            verdict = "" if not isinstance(v, list) else ("pass" if all(x is not None for x in v) else "FAIL")
            req = "all reached"
        elif key == "mission_complete":
            value = _fmt_number(v)
            verdict = "pass" if v is True else "FAIL"
        else:
            value = _fmt_number(v, digits)
            verdict = check(v, ok)
        rows.append((label, value, unit, req, verdict))
    known = {s[0] for s in spec}
    for key in sorted(set(summary) - known):
        rows.append((key, _fmt_number(summary[key]) if not isinstance(summary[key], (list, dict))
                     else json.dumps(summary[key]), "", "", ""))
    return rows


_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; } td, th { padding: 0.3em 0.8em; border-bottom: 1px solid #e4e4e4;
  text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.pass { color: #17803d; font-weight: 600; } .FAIL { color: #c0262d; font-weight: 700; }
figure { margin: 1.5em 0; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.95em; } .note { color: #8a5a00; } code { background: #f3f3f3; }
"""


def _has_data_row(path: Path) -> bool:
    """True when a CSV has a non-blank line after its header (reads only until it finds one)."""
    with path.open(encoding="utf-8", errors="replace") as f:
        seen = 0
        for line in f:
            if line.strip():
                seen += 1
                if seen == 2:
                    return True
    return False


def write_report_html(run_dir: Path, title: str | None = None, plots_dir: Path | None = None) -> Path:
    """Write ``run_dir/report.html``: every PNG of the run (relative links) and the summary table.

    Self-contained apart from the PNG files beside it: no script, no network, no external style.
    Does not draw; call :func:`write_plots` first.
    """
    d = Path(run_dir)
    pdir = d if plots_dir is None else Path(plots_dir)
    summary: dict[str, Any] | None = None
    sp = d / "summary.json"
    if sp.exists():
        try:
            summary = json.loads(sp.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise RunDataError(sp, f"not valid JSON: {exc.msg}", exc.lineno) from exc
        if not isinstance(summary, dict):
            raise RunDataError(sp, "must hold a JSON object")
    sc: Scenario | None = None
    if (d / "scenario.yaml").exists():
        sc = load_scenario(d / "scenario.yaml")
    if title is None:
        title = f"Formation run {sc.name}" if sc is not None else f"Formation run {d.resolve().name}"

    e = html.escape
    parts = [f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>{e(title)}</h1>"]
    meta = [f"Run directory: <code>{e(str(d.resolve()))}</code>"]
    if sc is not None:
        meta.append(f"Scenario: <b>{e(sc.name)}</b>" + (f": {e(sc.description)}" if sc.description else ""))
    if summary is not None and "source" in summary:
        meta.append(f"Positions from: {e(str(summary['source']))}")
    meta.append(f"Report written {e(time.strftime('%Y-%m-%d %H:%M:%S %Z'))}")
    parts.append("<p>" + "<br>".join(meta) + "</p>")

    parts.append("<h2>Summary</h2>")
    if summary is None:
        parts.append('<p class="note">summary.json is missing: no figures to show.</p>')
    else:
        parts.append("<table><tr><th>Quantity</th><th>Value</th><th>Unit</th><th>Requirement</th>"
                     "<th>Check</th></tr>")
        for label, value, unit, req, verdict in _summary_rows(summary, sc):
            parts.append(f"<tr><td>{e(label)}</td><td class=\"num\">{e(value)}</td><td>{e(unit)}</td>"
                         f"<td>{e(req)}</td><td class=\"{e(verdict)}\">{e(verdict)}</td></tr>")
        parts.append("</table>")

    inputs = ("trajectory.csv", "edges.csv", "commands.csv", "summary.json", "scenario.yaml")
    missing_inputs = [f for f in inputs if not (d / f).exists()]
    no_rows = [f for f in inputs if f.endswith(".csv") and (d / f).exists() and not _has_data_row(d / f)]
    missing_plots = [f for f in PLOTS if not (pdir / f).exists()]
    if missing_inputs or missing_plots or no_rows:
        parts.append("<h2>Missing</h2><ul>")
        parts += [f'<li class="note">input file {e(f)} is not in the run directory</li>' for f in missing_inputs]
        parts += [f'<li class="note">input file {e(f)} has no data rows</li>' for f in no_rows]
        parts += [f'<li class="note">plot {e(f)} was not drawn</li>' for f in missing_plots]
        parts.append("</ul>")

    parts.append("<h2>Figures</h2>")
    pngs = [pdir / f for f in PLOTS if (pdir / f).exists()]
    pngs += sorted(p for p in pdir.glob("*.png") if p.name not in PLOTS)
    if not pngs:
        parts.append(f'<p class="note">No plots found; run <code>formation report {e(str(d))}</code>.</p>')
    for p in pngs:
        rel = Path(os.path.relpath(p, d)).as_posix()
        caption = PLOTS.get(p.name, p.stem.replace("_", " "))
        parts.append(f'<figure><a href="{e(rel)}"><img src="{e(rel)}" alt="{e(caption)}"></a>'
                     f"<figcaption>{e(caption)}</figcaption></figure>")
    parts.append("</body></html>\n")
    out = d / "report.html"
    out.write_text("\n".join(parts), encoding="utf-8")
    return out


# ---------------------------------------------------------------------------------------------
# CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="DIR", type=Path,
                        help="run directory with trajectory.csv (and edges.csv, commands.csv, ...)")
    parser.add_argument("--html", action="store_true", help="also write DIR/report.html showing every plot")
    parser.add_argument("--title", default=None, help="title of the HTML report")


def run(args: argparse.Namespace) -> int:
    d: Path = args.run_dir
    if not (d / "trajectory.csv").is_file():
        what = "does not exist" if not d.exists() else "has no trajectory.csv (not a run directory)"
        print(f"formation report: {d} {what}", file=sys.stderr)
        return 2
    start = time.monotonic()
    notes: list[str] = []
    try:
        written = write_plots(d, notes=notes)
        if args.html:
            written.append(write_report_html(d, args.title))
    except (RunDataError, ConfigError) as exc:
        print(f"formation report: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    for p in written:
        print(p)
    print(f"{len(written)} files in {time.monotonic() - start:.1f} s", file=sys.stderr)
    return 0
