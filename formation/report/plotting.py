"""The report's figures in the style of the paper's figures 5-19, drawn from a :class:`RunData`.

Matplotlib is used through its object API (``Figure`` + the Agg canvas), never ``pyplot``, so
drawing does not touch global state or need a display, and it is imported only when drawing.
May import: ``formation.report.reading``, ``rundir.schema`` (the PNG names), numpy, matplotlib (lazily),
the standard library.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation.report.reading import RunData, load_run
from rundir.schema import (
    COMMANDS_PNGS,
    EDGE_ERRORS_PNG,
    HUMAN_PNG,
    LEADER_VS_CENTROID_PNG,
    PATHS_3D_PNG,
    SNAPSHOTS_PNG,
)

_MAX_LINE_POINTS = 3000  # per drawn time series; more only costs time, not visible detail
_DPI = 110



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


def _losses(run: RunData) -> dict[int, float]:
    """Index into run.ids -> mission time of its loss (segments.json); empty without segments.json."""
    if run.segments is None:
        return {}
    where = {int(v): k for k, v in enumerate(run.ids)}
    return {where[int(x["id"])]: float(x["t_s"]) for x in run.segments["losses"] if int(x["id"]) in where}


def _replan_lines(ax: Any, run: RunData, t_origin: float, label: bool = False) -> None:
    """The re-plans (each later segment's t0) as solid grey vertical lines, the losses as dotted ones
    (segments.json mission time, shifted like the plot's axis by ``t_origin``); ``label``: name them once
    for the legend."""
    if run.segments is None:
        return
    for k, seg in enumerate(run.segments["segments"][1:]):
        ax.axvline(float(seg["t0_s"]) - t_origin, color="0.35", lw=1.0,
                   label="re-plan (new t = 0)" if label and k == 0 else None)
    for k, loss in enumerate(run.segments["losses"]):
        ax.axvline(float(loss["t_s"]) - t_origin, color="0.35", lw=0.9, ls=":",
                   label="vehicle lost" if label and k == 0 else None)


# ---------------------------------------------------------------------------------------------
# The figures


def plot_paths_3d(run: RunData, path: Path) -> Path:
    fig = _new_figure(10, 8)
    ax = fig.add_subplot(projection="3d")
    colors = _vehicle_colors(run)
    idx = envelope_indices(len(run.times))
    lost = _losses(run)
    for k in range(len(run.ids)):
        p = run.positions[idx, k]
        label = _vehicle_label(run, k)
        if k in lost:
            # after its loss a vehicle is no longer in the formation (isolated, landing): drawn dashed grey
            after = run.times[idx] >= lost[k]
            upto = np.flatnonzero(~after)
            cut = int(upto[-1]) + 1 if upto.size else 0
            q = p[max(cut - 1, 0):]
            ax.plot(q[:, 0], q[:, 1], q[:, 2], color="0.5", lw=1.0, ls="--")
            p = p[:cut]
            label += f", lost at t = {lost[k]:.1f} s (dashed grey after)"
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colors[k], lw=2.0 if k == run.leader else 1.2, label=label)
        p = run.positions[idx, k]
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


def _segment_pairs(run: RunData, t: float) -> list[tuple[int, int]]:
    """Index pairs (into run.ids) of the segment flown at mission time ``t`` (segments.json)."""
    assert run.segments is not None
    segs = run.segments["segments"]
    k = max([s["index"] for s in segs if float(s["t0_s"]) <= t] or [0])
    where = {int(v): q for q, v in enumerate(run.ids)}
    return [(where[i], where[j]) for i, j in segs[k]["edges"] if i in where and j in where]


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
            now = _segment_pairs(run, float(run.times[ti])) if run.segments is not None else pairs
            if now:
                segs = np.array([[p[i, [a, b]], p[j, [a, b]]] for i, j in now])
                ax.add_collection(LineCollection(list(segs), colors="0.25", linewidths=0.7))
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


def _segment_rows(run: RunData) -> list[np.ndarray]:
    """Row indices of the edge times, one array per run of equal edges.csv ``segment`` (one array, every
    row, for a run that never re-planned)."""
    n = len(run.edge_times) if run.edge_times is not None else 0
    seg = run.edge_segment if run.edge_segment is not None else np.zeros(n, dtype=int)
    cuts = np.flatnonzero(np.diff(seg)) + 1
    return [r for r in np.split(np.arange(n), cuts) if len(r)]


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
            # one piece per segment: an edge kept by a re-plan is drawn against each segment's own bounds,
            # restarted at its t0, with no line joining the pieces across the restart
            for piece, rows in enumerate(_segment_rows(run)):
                te, ee = t[rows], err[rows, e]
                lo_, up_ = run.rho_low[rows, e], run.rho_up[rows, e]
                k = envelope_indices(len(te), y=np.stack([ee, lo_, up_], 1))
                first = piece == 0
                ax.fill_between(te[k], -lo_[k], up_[k], color="tab:green", alpha=0.12, lw=0)
                ax.plot(te[k], up_[k], color="tab:red", lw=1.0, ls="--",
                        label=r"$\bar\rho_{ij}(t)$" if first else None)
                ax.plot(te[k], -lo_[k], color="tab:orange", lw=1.0, ls="--",
                        label=r"$-\underline{\rho}_{ij}(t)$" if first else None)
                ax.plot(te[k], ee[k], color="tab:blue", lw=1.2, label=r"$e_{ij}(t)$" if first else None)
            _replan_lines(ax, run, float(run.times[0]), label=e == 0)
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
        axes[0][0].legend(loc="upper right", fontsize=8, ncol=5 if run.segments is not None else 3)
    else:
        # too many edges for one panel each: all errors over the widest bounds
        fig = _new_figure(12, 6)
        ax = fig.add_subplot()
        k = envelope_indices(len(t), y=err)
        ax.plot(t[k], err[k], lw=0.8)
        ax.plot(t[k], np.nanmin(run.rho_up[k], axis=1), color="tab:red", ls="--", label="min upper bound")
        ax.plot(t[k], -np.nanmin(run.rho_low[k], axis=1), color="tab:orange", ls="--",
                label="max lower bound")
        _replan_lines(ax, run, float(run.times[0]), label=True)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("error (m)")
        ax.legend()
        ax.grid(alpha=0.3)
    replans = "" if run.segments is None else (
        f"; {len(run.segments['segments']) - 1} re-plan(s) (solid lines, bounds restarted), "
        f"{len(run.segments['losses'])} loss(es) (dotted)")
    fig.suptitle(f"{_title_prefix(run)}distance formation errors and their prescribed bounds "
                 f"(max bound ratio {worst:.3f}{replans})", fontsize=13)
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
    written = [plot_paths_3d(run, out / PATHS_3D_PNG),
               plot_snapshots(run, out / SNAPSHOTS_PNG),
               plot_leader_vs_centroid(run, out / LEADER_VS_CENTROID_PNG)]
    if run.edge_times is not None:
        written.append(plot_edge_errors(run, out / EDGE_ERRORS_PNG))
    if run.commands is not None:
        written += [plot_commands(run, a, out / COMMANDS_PNGS[a]) for a in range(3)]
        written.append(plot_human(run, out / HUMAN_PNG))
    if notes is not None:
        notes.extend(run.notes)
    return written

