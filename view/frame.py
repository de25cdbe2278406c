"""One moment of a flight as the view draws it: plain arrays, copied, so the flight's objects never
leave the thread that owns them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class VehicleRow(NamedTuple):
    """One line of the page's vehicle table (a tuple: 200 of them pickle into the view's pipe in ~30 us,
    as frozen dataclasses in ~0.5 ms, on a thread of the flight's process)."""

    sysid: int
    mode: str
    armed: bool
    link_age_s: float  # wall seconds since anything arrived from it (inf: never)
    packet_loss: float  # fraction of its recent packets missing (0..1)


@dataclass(frozen=True)
class Frame:
    """What the page shows at one time.

    ``t_s`` is mission time (seconds since the formation engaged, the run directory's time base) or,
    before engagement and for the simulator's truth, the source's own clock with ``clock`` saying which.
    Edge arrays follow :attr:`view.scene.Scene.edge_i` order; ``None`` where the source does not know
    them (before engagement, the simulator)."""

    t_s: float
    positions_m: np.ndarray  # (n, 3) ENU, the scenario's vehicle order (its leader first)
    clock: str = "mission"  # "mission" (t = 0 at engagement) or "vehicle" (the vehicles' own clock)
    source: str = "gcs"  # "gcs" (the ground station's estimates), "truth" (the simulator), "replay"
    phase: str = ""
    level: str = "OK"  # the supervisor's: OK, WARN, HOLD, LAND
    reasons: tuple[str, ...] = ()
    vehicles: tuple[VehicleRow, ...] = ()
    edge_error_m: np.ndarray | None = None  # (m,) e = distance - d*
    edge_rho_low_m: np.ndarray | None = None  # (m,) magnitude of the lower bound: -rho_low < e
    edge_rho_up_m: np.ndarray | None = None  # (m,) e < rho_up
    waypoints_reached: tuple[bool, ...] = ()
    human_velocity_m_s: np.ndarray | None = None  # (3,) ENU, the human's u(t)
    human_weight: float | None = None  # r(p) of eq. 11-13
    trail_m: np.ndarray | None = None  # (k, n, 3) the last positions, oldest first (replay); live: the server's
    leader: int = 0  # row of positions_m that leads now (another after a lost leader: on_vehicle_loss continue)

    @property
    def edge_ratio(self) -> np.ndarray | None:
        """|e| over the bound on its side (0 at d*, 1 on the bound)."""
        e, lo, up = self.edge_error_m, self.edge_rho_low_m, self.edge_rho_up_m
        if e is None or lo is None or up is None:
            return None
        return np.where(e >= 0, e / np.maximum(up, 1e-9), -e / np.maximum(lo, 1e-9))

    @property
    def current_waypoint(self) -> int | None:
        """Index of the first waypoint not reached (None: all reached, or none)."""
        for k, r in enumerate(self.waypoints_reached):
            if not r:
                return k
        return None
