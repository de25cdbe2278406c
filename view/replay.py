"""A run directory as frames at any time (``formation report RUN --view``): the positions of
``trajectory.csv``, the edge errors and bounds of ``edges.csv``, the human input of ``commands.csv``
and the waypoint times of ``summary.json``, each at the logged time nearest at or before the one asked."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from rundir import (
    COMMANDS,
    EDGES,
    SEGMENTS_JSON,
    SUMMARY_JSON,
    TRAJECTORY,
    RunDataError,
    load_trajectory,
    read_csv,
    read_edges,
    read_segments,
    read_summary,
)
from view.frame import Frame
from view.scene import Scene

MAX_PLOT_EDGES = 40  # view.server's (not imported from there: that module loads the page's machinery)


def _times(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct times (sorted as written) and each row's index into them."""
    uniq, inverse = np.unique(t, return_inverse=True)
    return uniq, inverse


class Replay:
    """Every table of a run directory, indexed by time; :meth:`frame_at` is one moment of it."""

    def __init__(self, run_dir: str | Path, scene: Scene, trail_s: float = 8.0) -> None:
        d = Path(run_dir)
        self.run_dir = d
        self.scene = scene
        self.trail_s = trail_s
        traj = load_trajectory(d / TRAJECTORY.name, scene.n_vehicles)
        if len(traj.t_s) < 2:
            raise RunDataError(d / TRAJECTORY.name, f"needs at least 2 logged times to replay, has {len(traj.t_s)}")
        self.t = np.asarray(traj.t_s, dtype=float)
        self.p = np.asarray(traj.positions_m, dtype=float)
        self.t0_s, self.t1_s = float(self.t[0]), float(self.t[-1])
        dt = float(np.median(np.diff(self.t)))
        self.step_s = max(round(dt, 3), 0.01)
        m = len(scene.edge_i)
        self.edge_t: np.ndarray | None = None
        ep = d / EDGES.name
        if ep.exists() and m:
            c = read_edges(ep, allow_no_rows=True)
            if len(c["t_s"]):
                self._edges_by_scene(ep, c, scene)
        self.cmd_t = None
        cp = d / COMMANDS.name
        if cp.exists():
            c = read_csv(cp, COMMANDS.columns, allow_no_rows=True)
            if len(c["t_s"]):
                ct, first = np.unique(c["t_s"], return_index=True)  # u and r are the same on every row of a time
                self.cmd_t = ct
                self.cmd_u = np.stack([c["human_x_m_s"], c["human_y_m_s"], c["human_z_m_s"]], axis=1)[first]
                self.cmd_r = c["human_weight"][first]
        # who leads when: segments.json (a run that re-planned after a lost leader), else vehicle 0
        self.seg_t0, self.seg_leader = np.zeros(1), np.zeros(1, dtype=np.int64)
        gp = d / SEGMENTS_JSON
        if gp.exists():
            segs = read_segments(gp)["segments"]
            self.seg_t0 = np.array([float(x["t0_s"]) for x in segs])
            self.seg_leader = np.array([int(x["leader"]) for x in segs], dtype=np.int64)
        self.waypoints_s: list[float | None] = [None] * len(scene.waypoints_m)
        sp = d / SUMMARY_JSON
        if sp.exists():
            reached = read_summary(sp).get("waypoints_reached_s") or []
            self.waypoints_s = [None if x is None else float(x) for x in reached][:len(scene.waypoints_m)]
            self.waypoints_s += [None] * (len(scene.waypoints_m) - len(self.waypoints_s))

    def _edges_by_scene(self, path: Path, c: dict[str, np.ndarray], scene: Scene) -> None:
        """edges.csv as (times, scene edges) arrays. A row goes to the scene edge with its vehicle pair;
        after a re-plan (the ``segment`` column above 0) a segment's edges may be new ones, not in the
        scene's graph: those rows are not drawn, and an edge a segment dropped is NaN at its times (as the
        live page: gcs.view_feed). Without a re-plan every row must be a scene edge, once per time."""
        n, m = scene.n_vehicles, len(scene.edge_i)
        et, inv = _times(c["t_s"])
        a, b = c["i"].astype(np.int64), c["j"].astype(np.int64)
        if np.any((a < 0) | (a >= n) | (b < 0) | (b >= n)):
            raise RunDataError(path, f"an edge names a vehicle outside 0..{n - 1}")
        lookup = np.full(n * n, -1, dtype=np.int64)
        si, sj = np.asarray(scene.edge_i, dtype=np.int64), np.asarray(scene.edge_j, dtype=np.int64)
        lookup[np.minimum(si, sj) * n + np.maximum(si, sj)] = np.arange(m)
        col = lookup[np.minimum(a, b) * n + np.maximum(a, b)]
        replanned = bool(np.any(c["segment"] > 0))
        if not replanned and np.any(col < 0):
            k = int(np.flatnonzero(col < 0)[0])
            raise RunDataError(path, f"edge ({a[k]}, {b[k]}) is not an edge of the scenario's graph")
        ok = col >= 0
        cell = inv[ok] * m + col[ok]
        if len(np.unique(cell)) != len(cell):
            raise RunDataError(path, "an edge has two rows at one time")
        if not replanned and len(cell) != len(et) * m:
            raise RunDataError(path, f"{len(c['t_s'])} rows for {len(et)} times of {m} edges: not one row per "
                                     "edge and time")
        self.edge_t = et

        def table(column: str) -> np.ndarray:
            arr = np.full(len(et) * m, np.nan)
            arr[cell] = c[column][ok]
            return arr.reshape(len(et), m)

        self.edge_e, self.edge_lo, self.edge_up = table("error_m"), table("rho_low_m"), table("rho_up_m")

    @staticmethod
    def _at(times: np.ndarray, t: float) -> int:
        return int(np.clip(np.searchsorted(times, t + 1e-9, side="right") - 1, 0, len(times) - 1))

    def frame_at(self, t_s: float) -> Frame:
        k = self._at(self.t, t_s)
        t = float(self.t[k])
        k0 = self._at(self.t, t - self.trail_s)
        trail = self.p[k0:k + 1]
        e = lo = up = None
        if self.edge_t is not None:
            ke = self._at(self.edge_t, t)
            e, lo, up = self.edge_e[ke], self.edge_lo[ke], self.edge_up[ke]
        u = r = None
        if self.cmd_t is not None:
            kc = self._at(self.cmd_t, t)
            u, r = self.cmd_u[kc], float(self.cmd_r[kc])
        leader = int(self.seg_leader[self._at(self.seg_t0, t)])
        return Frame(t_s=t, positions_m=self.p[k], clock="mission", source="replay", phase="replay",
                     level="-", leader=leader, edge_error_m=e, edge_rho_low_m=lo, edge_rho_up_m=up,
                     waypoints_reached=tuple(x is not None and x <= t + 1e-9 for x in self.waypoints_s),
                     human_velocity_m_s=u, human_weight=r, trail_m=trail)

    def plot_data(self, t_s: float, window_s: float) -> tuple[np.ndarray, ...]:
        """The edge plot's columns over ``[t_s - window_s, t_s]``: time, each edge's error, the bounds."""
        if self.edge_t is None:
            return ()
        a, b = self._at(self.edge_t, t_s - window_s), self._at(self.edge_t, t_s) + 1
        t = self.edge_t[a:b]
        up, lo = self.edge_up[a:b], self.edge_lo[a:b]
        e = self.edge_e[a:b]
        if e.shape[1] > MAX_PLOT_EDGES:  # as the live page: the envelope of many edges
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                e = np.stack([np.nanmax(e, axis=1), np.nanmin(e, axis=1)], axis=1)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a time whose every scene edge was dropped: NaN
            return (t, *e.T, np.nanmax(up, axis=1), -np.nanmax(lo, axis=1), np.nanmin(up, axis=1),
                    -np.nanmin(lo, axis=1))
