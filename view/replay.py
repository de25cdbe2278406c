"""A run directory as frames at any time (``formation report RUN --view``): the positions of
``trajectory.csv``, the edge errors and bounds of ``edges.csv``, the human input of ``commands.csv``
and the waypoint times of ``summary.json``, each at the logged time nearest at or before the one asked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rundir import COMMANDS, EDGES, SUMMARY_JSON, TRAJECTORY, RunDataError, load_trajectory, read_csv, read_summary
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
        self.edge_t = None
        ep = d / EDGES.name
        if ep.exists() and m:
            c = read_csv(ep, EDGES.columns, allow_no_rows=True)
            if len(c["t_s"]):
                et, inv = _times(c["t_s"])
                if len(c["t_s"]) != len(et) * m:
                    raise RunDataError(ep, f"{len(c['t_s'])} rows for {len(et)} times of {m} edges: not one row per "
                                           "edge and time")
                order = np.lexsort((np.arange(len(inv)), inv))  # time-major, in the order written within a time
                self.edge_t = et
                self.edge_e = c["error_m"][order].reshape(len(et), m)
                self.edge_lo = c["rho_low_m"][order].reshape(len(et), m)
                self.edge_up = c["rho_up_m"][order].reshape(len(et), m)
        self.cmd_t = None
        cp = d / COMMANDS.name
        if cp.exists():
            c = read_csv(cp, COMMANDS.columns, allow_no_rows=True)
            if len(c["t_s"]):
                ct, first = np.unique(c["t_s"], return_index=True)  # u and r are the same on every row of a time
                self.cmd_t = ct
                self.cmd_u = np.stack([c["human_x_m_s"], c["human_y_m_s"], c["human_z_m_s"]], axis=1)[first]
                self.cmd_r = c["human_weight"][first]
        self.waypoints_s: list[float | None] = [None] * len(scene.waypoints_m)
        sp = d / SUMMARY_JSON
        if sp.exists():
            reached = read_summary(sp).get("waypoints_reached_s") or []
            self.waypoints_s = [None if x is None else float(x) for x in reached][:len(scene.waypoints_m)]
            self.waypoints_s += [None] * (len(scene.waypoints_m) - len(self.waypoints_s))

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
        return Frame(t_s=t, positions_m=self.p[k], clock="mission", source="replay", phase="replay",
                     level="-", edge_error_m=e, edge_rho_low_m=lo, edge_rho_up_m=up,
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
            e = np.stack([e.max(axis=1), e.min(axis=1)], axis=1)
        return (t, *e.T, up.max(axis=1), -lo.max(axis=1), up.min(axis=1), -lo.min(axis=1))
