"""The simulator's side of ``formation sim --view``: the truth (true positions in the mission ENU frame,
each vehicle's mode and armed state) handed to the view at most ``rate_hz`` times a wall second, after a
physics chunk. It knows no edges or bounds (those are the ground station's), so edges are drawn grey."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mavio.geo import ned_to_enu
from view.frame import Frame, VehicleRow

if TYPE_CHECKING:
    from sim.server import SimServer

DEFAULT_RATE_HZ = 10.0
log = logging.getLogger(__name__)


class TruthFeed:
    def __init__(self, sink: Callable[[Frame], None], rate_hz: float = DEFAULT_RATE_HZ,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.sink, self.period_s, self.clock = sink, 1.0 / rate_hz, clock
        self._next = -math.inf

    def offer(self, server: SimServer, t_s: float, pos_ned: np.ndarray) -> None:
        now = self.clock()
        if now < self._next:
            return
        self._next = now + self.period_s
        try:
            self.sink(self._frame(server, t_s, pos_ned))
        except Exception:  # a fault of the view must not stop the simulator
            log.exception("view: building or handing a frame failed; the view stops updating")
            self._next = math.inf

    @staticmethod
    def _frame(server: SimServer, t_s: float, pos_ned: np.ndarray) -> Frame:
        rows = tuple(VehicleRow(ap.sysid, ap.mode_name(ap.mode), bool(ap.armed), math.nan, math.nan)
                     for ap in server.autopilots)
        return Frame(t_s=float(t_s), positions_m=ned_to_enu(np.array(pos_ned, dtype=float)), clock="vehicle",
                     source="truth", phase="simulator truth", level="-", vehicles=rows)
