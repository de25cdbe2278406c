"""The writers of a run directory (file names and columns: :mod:`rundir.schema`).

- :class:`RunDirWriter`: ``formation gcs --run-dir``, streaming, row by row while flying;
- :class:`TruthLogWriter`: ``formation sim --run-dir``, whole-line ``os.write`` calls so that a killed
  simulator leaves only complete rows;
- :func:`write_trajectory_csv`, :func:`write_edges_csv`, :func:`write_commands_csv`: whole tables at
  once from arrays (``formation simulate``, the demo's truth run); :func:`write_edge_rows_csv`: edges.csv
  from long rows (the demo's truth run after a re-plan);
- :func:`write_summary`: ``summary.json`` (every writer); :func:`write_segments`: ``segments.json``
  (the ground station).

The float formats are part of the files and differ by writer (the ground station writes ``t_s`` with
4 decimals, the simulator and the table writers with 3); they are kept as they always were.

May import: the standard library, numpy, :mod:`rundir`. Never imports anything else of ours.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from rundir.readers import validate_segments
from rundir.schema import COMMANDS, EDGES, EVENTS_JSONL, EVENTS_LOG, SCENARIO_YAML, TELEMETRY_TLOG, TRAJECTORY
from rundir.tlog import TlogWriter


class RunDirWriter:
    """The ground station's run directory: scenario copy, tlog, the three CSV files and events.log.

    Rows are appended per control tick; ``t_s`` is mission time (0 = engagement). The caller writes
    ``summary.json`` itself (:func:`write_summary`) after :meth:`close_tables`.
    """

    def __init__(self, path: str | Path, scenario_path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(scenario_path, self.path / SCENARIO_YAML)
        self.tlog = TlogWriter(self.path / TELEMETRY_TLOG)
        self._traj = self._open(TRAJECTORY.name, TRAJECTORY.header)
        self._edges = self._open(EDGES.name, EDGES.header)
        self._cmds = self._open(COMMANDS.name, COMMANDS.header)
        self._events = (self.path / EVENTS_LOG).open("w", buffering=1)

    def _open(self, name: str, header: str) -> TextIO:
        f = (self.path / name).open("w")
        f.write(header + "\n")
        return f

    def event(self, line: str) -> None:
        """One line of events.log (line-buffered: on disk at once)."""
        self._events.write(line + "\n")

    def trajectory(self, t_s: float, positions: np.ndarray) -> None:
        """trajectory.csv rows at mission time ``t_s``: ``positions`` (n, 3) mission ENU m."""
        self._traj.write("".join(f"{t_s:.4f},{k},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f}\n"
                                 for k, p in enumerate(positions)))

    def edges(self, t_s: float, edge_i: np.ndarray, edge_j: np.ndarray, distance_m: np.ndarray,
              error_m: np.ndarray, rho_low_m: np.ndarray, rho_up_m: np.ndarray, *, segment: int = 0) -> None:
        """edges.csv rows at mission time ``t_s``: one per edge, all arrays (m,); ``segment`` the index
        into segments.json of the formation flown (0 until a re-plan)."""
        seg = _segment_index(segment)
        self._edges.write("".join(
            f"{t_s:.4f},{i},{j},{d:.4f},{e:.4f},{rl:.4f},{ru:.4f},{seg}\n"
            for i, j, d, e, rl, ru in zip(edge_i, edge_j, distance_m, error_m, rho_low_m, rho_up_m, strict=True)))

    def commands(self, t_s: float, v_enu: np.ndarray, human_u: np.ndarray, weight: float) -> None:
        """commands.csv rows at mission time ``t_s``: ``v_enu`` (n, 3) m/s, ``human_u`` (3,) m/s, r(p)."""
        h = human_u
        self._cmds.write("".join(
            f"{t_s:.4f},{k},{v[0]:.4f},{v[1]:.4f},{v[2]:.4f},{h[0]:.4f},{h[1]:.4f},{h[2]:.4f},{weight:.4f}\n"
            for k, v in enumerate(v_enu)))

    def close_tables(self) -> None:
        """Finish the CSV files (before summary.json reads them); events.log stays open."""
        for f in (self._traj, self._edges, self._cmds):
            if not f.closed:
                f.close()

    def close(self) -> None:
        for f in (self._traj, self._edges, self._cmds, self._events):
            if not f.closed:
                f.close()
        self.tlog.close()


def _segment_index(segment: int) -> int:
    # bool is an int in Python: refuse it with the rest, an index must be a plain non-negative integer
    if isinstance(segment, bool) or not isinstance(segment, (int, np.integer)) or segment < 0:
        raise ValueError(f"segment must be a non-negative integer, got {segment!r}")
    return int(segment)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class TruthLogWriter:
    """The simulator's truth log in ``log_dir``: trajectory.csv (simulated time, true state) and
    events.jsonl. Rows collect in memory until :meth:`flush` (the caller decides how often); events
    go out at once. Every ``os.write`` holds whole lines. Raises OSError when the files cannot be made.
    """

    def __init__(self, log_dir: str | Path) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND
        self._traj_fd: int | None = os.open(self.log_dir / TRAJECTORY.name, flags, 0o644)
        try:
            self._events_fd: int | None = os.open(self.log_dir / EVENTS_JSONL, flags, 0o644)
        except OSError:
            os.close(self._traj_fd)
            raise
        self._lines: list[str] = []
        _write_all(self._traj_fd, (TRAJECTORY.header + "\n").encode())

    def positions(self, t_s: float, enu: list[list[float]]) -> None:
        """Queue the rows of simulated time ``t_s``: ``enu`` per vehicle [x, y, z] mission ENU m."""
        ts = f"{t_s:.3f}"
        self._lines.extend(f"{ts},{i},{e[0]:.4f},{e[1]:.4f},{e[2]:.4f}\n" for i, e in enumerate(enu))

    def event(self, ev: dict[str, Any]) -> None:
        """One events.jsonl line, written now (values JSON cannot hold are written as str)."""
        if self._events_fd is not None:
            _write_all(self._events_fd, (json.dumps(ev, default=str) + "\n").encode())

    def flush(self) -> None:
        """Write the queued trajectory rows."""
        if self._traj_fd is not None and self._lines:
            _write_all(self._traj_fd, "".join(self._lines).encode())
            self._lines = []

    def close(self) -> None:
        self.flush()
        for fd in (self._traj_fd, self._events_fd):
            if fd is not None:
                os.close(fd)
        self._traj_fd = self._events_fd = None


def _savetxt(path: Path, header: str, rows: np.ndarray, fmt: list[str]) -> None:
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=fmt)


def write_trajectory_csv(path: str | Path, t_s: np.ndarray, positions_m: np.ndarray) -> None:
    """trajectory.csv from ``t_s`` (T,) and ``positions_m`` (T, n, 3) mission ENU."""
    t = np.asarray(t_s)
    pos = np.asarray(positions_m)
    n = pos.shape[1]
    rows = np.column_stack([np.repeat(t, n), np.tile(np.arange(n), len(t)), pos.reshape(-1, 3)])
    _savetxt(Path(path), TRAJECTORY.header, rows, ["%.3f", "%d", "%.4f", "%.4f", "%.4f"])


def write_edges_csv(path: str | Path, t_s: np.ndarray, edge_i: np.ndarray, edge_j: np.ndarray,
                    distance_m: np.ndarray, error_m: np.ndarray, rho_low_m: np.ndarray,
                    rho_up_m: np.ndarray, segment: np.ndarray | None = None) -> None:
    """edges.csv from ``t_s`` (T,), the edges ``edge_i``, ``edge_j`` (m,) and per time and edge (T, m)
    the distance, the error and the bounds; ``segment`` (T,) the segments.json index per time
    (None: 0 throughout, a run without re-plans)."""
    t = np.asarray(t_s)
    m = len(edge_i)
    if segment is None:
        seg = np.zeros(len(t), dtype=int)
    else:
        seg = np.asarray(segment)
        if seg.shape != t.shape or not np.issubdtype(seg.dtype, np.integer) or (seg < 0).any():
            raise ValueError(f"segment must be non-negative integers of shape {t.shape}, got {seg.dtype} {seg.shape}")
    rows = np.column_stack([np.repeat(t, m), np.tile(edge_i, len(t)), np.tile(edge_j, len(t)),
                            np.asarray(distance_m).ravel(), np.asarray(error_m).ravel(),
                            np.asarray(rho_low_m).ravel(), np.asarray(rho_up_m).ravel(), np.repeat(seg, m)])
    _savetxt(Path(path), EDGES.header, rows, ["%.3f", "%d", "%d", "%.5f", "%.5f", "%.5f", "%.5f", "%d"])


def write_edge_rows_csv(path: str | Path, rows: np.ndarray) -> None:
    """edges.csv from long rows (R, 8) in the column order of :data:`rundir.schema.EDGES`, as
    :func:`rundir.figures.segment_edge_rows` makes them (a run that re-planned: the edges change)."""
    r = np.asarray(rows, dtype=float).reshape(-1, len(EDGES.columns))
    _savetxt(Path(path), EDGES.header, r, ["%.3f", "%d", "%d", "%.5f", "%.5f", "%.5f", "%.5f", "%d"])


def write_commands_csv(path: str | Path, t_s: np.ndarray, velocity_m_s: np.ndarray, human_m_s: np.ndarray,
                       human_weight: np.ndarray) -> None:
    """commands.csv from ``t_s`` (T,), the commands ``velocity_m_s`` (T, n, 3), the human input
    ``human_m_s`` (T, 3) and its weight ``human_weight`` (T,)."""
    t = np.asarray(t_s)
    v = np.asarray(velocity_m_s)
    n = v.shape[1]
    rows = np.column_stack([np.repeat(t, n), np.tile(np.arange(n), len(t)), v.reshape(-1, 3),
                            np.repeat(np.asarray(human_m_s), n, axis=0), np.repeat(np.asarray(human_weight), n)])
    _savetxt(Path(path), COMMANDS.header, rows, ["%.3f", "%d"] + ["%.4f"] * 6 + ["%.4f"])


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    """Strict JSON (no NaN or Infinity): a figure that cannot be computed is null."""
    Path(path).write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")


def write_segments(path: str | Path, doc: dict[str, Any]) -> None:
    """segments.json (:data:`rundir.schema.SEGMENTS_JSON`), strict JSON. The document is validated
    first (:func:`rundir.readers.validate_segments`: RunDataError naming the key), so a writer cannot
    leave a file its readers refuse; nothing is written then."""
    validate_segments(doc, str(path))
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
