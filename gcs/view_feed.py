"""The ground station's side of ``--view``: at most ``rate_hz`` times a second, a control tick copies what
the page shows into a :class:`view.Frame` and hands it to a callable it was given (the view's ``offer``,
which only stores a reference). Between those ticks it costs one clock read and a comparison.

The frame's positions are the tick's own (predicted) positions, the ones ``trajectory.csv`` records at
the same mission time, so the page and the run directory agree at matching times.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from view.frame import Frame, VehicleRow

if TYPE_CHECKING:
    from control.law import ControlOutput
    from gcs.mission import Mission

FrameSink = Callable[[Frame], None]
log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 10.0
ROWS_PER_FRAME = 20  # vehicle-table rows rebuilt per frame (the rest are the previous frames')


class ViewFeed:
    """``mission.view_feed = ViewFeed(server.offer)``; the mission's tick calls :meth:`offer`."""

    def __init__(self, sink: FrameSink, rate_hz: float = DEFAULT_RATE_HZ,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.sink = sink
        self.period_s = 1.0 / rate_hz
        self.clock = clock
        self._next = -math.inf
        self.frames = 0
        self._table: list[VehicleRow] = []
        self._cursor = 0

    def offer(self, mission: Mission, t: float, p: np.ndarray, out: ControlOutput | None) -> None:
        now = self.clock()
        if now < self._next:
            return
        self._next = now + self.period_s
        try:
            self.sink(self.frame(mission, t, p, out))
        except Exception:  # a fault of the view must not become a fault of the tick (which would hold)
            log.exception("view: building or handing a frame failed; the view stops updating")
            self.period_s = math.inf
            self._next = math.inf
            return
        self.frames += 1

    def _rows(self, mission: Mission) -> tuple[VehicleRow, ...]:
        """The vehicle table, ROWS_PER_FRAME vehicles refreshed per frame in turn (all of them up to that
        many): its cost in the tick stays bounded whatever the fleet (a row is ~2 us; 200 of them every
        frame added 0.5 ms to one tick in five); at 200 vehicles and 10 Hz each row is at most 1 s old."""
        vs, ads = mission.vehicles, mission.adapters
        n = min(len(vs), len(ads))
        if len(self._table) != n:
            self._table = [VehicleRow(v.sysid, "?", False, math.inf, 0.0) for v in vs[:n]]
            self._cursor = 0
        for _ in range(min(n, ROWS_PER_FRAME)):
            k = self._cursor
            v, a = vs[k], ads[k]
            self._table[k] = VehicleRow(v.sysid, a.mode_name(v), bool(v.armed), float(v.link_age_s()),
                                        float(v.recent_loss))
            self._cursor = (k + 1) % n
        return tuple(self._table)

    @staticmethod
    def _scene_edges(mission: Mission, out: ControlOutput) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(error, rho_low, rho_up) in the scene's edge order (the scenario's graph). After a re-plan
        (on_vehicle_loss continue) the law flies another graph in its own numbering: its edges are mapped
        back through ``mission.active``; a scenario edge no longer flown is NaN (drawn unmeasured), and an
        edge of the new graph that the scenario does not have is not drawn."""
        if len(mission.active) == len(mission.vehicles) or not mission.active:
            return (np.array(out.error_m, dtype=float), np.array(out.rho_low_m, dtype=float),
                    np.array(out.rho_up_m, dtype=float))
        act = mission.active
        flown = {frozenset((act[int(i)], act[int(j)])): k for k, (i, j) in enumerate(zip(out.edge_i, out.edge_j,
                                                                                         strict=True))}
        scene = [frozenset((e.i, e.j)) for e in mission.scenario.formation.edges]
        idx = np.array([flown.get(e, -1) for e in scene])
        have = idx >= 0
        res = []
        for arr in (out.error_m, out.rho_low_m, out.rho_up_m):
            x = np.full(len(scene), np.nan)
            x[have] = np.asarray(arr, dtype=float)[idx[have]]
            res.append(x)
        return res[0], res[1], res[2]

    def frame(self, mission: Mission, t: float, p: np.ndarray, out: ControlOutput | None) -> Frame:
        """A copy of this tick for the page (in mission time once engaged, vehicle time before)."""
        engaged = mission.t_engage is not None
        abort = mission.abort
        last = mission.supervisor.last
        reasons: tuple[str, ...]
        if abort is not None:
            level, reasons = abort.level.name, (abort.reason,)
        else:
            level, reasons = last.level.name, tuple(last.reasons)
        rows = self._rows(mission)
        active = getattr(mission, "active", None)
        leader = int(active[0]) if active else 0  # after a lost leader: the elected one
        u = r = None
        if out is not None:
            r = float(out.human_weight)
            if mission.human is not None and mission.vehicles:
                u = np.array(mission.human.velocity_enu(mission.vehicles[leader].yaw_ned_rad), dtype=float)
        edges = None if out is None else self._scene_edges(mission, out)
        return Frame(
            t_s=float(t - mission.t_engage) if engaged and mission.t_engage is not None else float(t),
            clock="mission" if engaged else "vehicle", source="gcs", positions_m=np.array(p, dtype=float),
            phase=mission.phase.value, level=level, reasons=reasons, vehicles=rows,
            edge_error_m=None if edges is None else edges[0],
            edge_rho_low_m=None if edges is None else edges[1],
            edge_rho_up_m=None if edges is None else edges[2],
            waypoints_reached=tuple(x is not None for x in mission.waypoints_reached),
            human_velocity_m_s=u, human_weight=r, leader=leader)
