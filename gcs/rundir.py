"""The run directory of ``formation gcs --out DIR`` and the live terminal status.

Files (mission ENU frame; ``t_s`` is mission time in the vehicles' clock, 0 = engagement; the CSV
files cover the engaged window up to the start of landing, take-off and landing are in the tlog):

- ``telemetry.tlog``   every MAVLink message in and out (pymavlink tlog format);
- ``trajectory.csv``   ``t_s,id,x_m,y_m,z_m`` (ground-station estimates, every control tick);
  ``summary.json`` adds ``t_engage_vehicle_s`` (the leader's clock at engagement, the time base of
  a simulator's truth log) and ``t_land_s`` (mission time when landing began);
- ``edges.csv``        ``t_s,i,j,distance_m,error_m,rho_low_m,rho_up_m`` (engaged ticks);
- ``commands.csv``     ``t_s,id,vx_m_s,vy_m_s,vz_m_s,human_x_m_s,human_y_m_s,human_z_m_s,human_weight``
  (world-frame velocity commands; human = raw u(t) and r(p));
- ``events.log``       every phase transition and safety action with its reason;
- ``summary.json``     figures of :func:`formation.metrics.summarize` with ``source: "estimate"``;
- ``scenario.yaml``    a copy of the scenario file flown.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from gcs.tlog import TlogWriter


class RunDir:
    def __init__(self, path: str | Path, scenario_path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(scenario_path, self.path / "scenario.yaml")
        self.tlog = TlogWriter(self.path / "telemetry.tlog")
        self._traj = self._open("trajectory.csv", "t_s,id,x_m,y_m,z_m")
        self._edges = self._open("edges.csv", "t_s,i,j,distance_m,error_m,rho_low_m,rho_up_m")
        self._cmds = self._open("commands.csv", "t_s,id,vx_m_s,vy_m_s,vz_m_s,human_x_m_s,human_y_m_s,"
                                                "human_z_m_s,human_weight")
        self._events = (self.path / "events.log").open("w", buffering=1)

    def _open(self, name: str, header: str) -> TextIO:
        f = (self.path / name).open("w")
        f.write(header + "\n")
        return f

    def event(self, line: str) -> None:
        self._events.write(line + "\n")

    def trajectory(self, t_s: float, positions: np.ndarray) -> None:
        self._traj.write("".join(f"{t_s:.4f},{k},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f}\n"
                                 for k, p in enumerate(positions)))

    def edges(self, t_s: float, out: Any) -> None:
        self._edges.write("".join(
            f"{t_s:.4f},{i},{j},{d:.4f},{e:.4f},{rl:.4f},{ru:.4f}\n"
            for i, j, d, e, rl, ru in zip(out.edge_i, out.edge_j, out.distance_m, out.error_m,
                                          out.rho_low_m, out.rho_up_m, strict=True)))

    def commands(self, t_s: float, v_enu: np.ndarray, human_u: np.ndarray, weight: float) -> None:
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


class StatusLine:
    """Live status on stderr: rewritten in place on a terminal, one line every few seconds otherwise."""

    def __init__(self, stream: TextIO | None = None, period_s: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.period_s = period_s if period_s is not None else (0.25 if self.tty else 5.0)
        self._last = 0.0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
