"""The vehicle world the simulator flies in: geodetic origin, where each vehicle stands, true obstacles.

Built from a scenario by :func:`scenario.adapt.world_from_scenario`, or :func:`default_world` when the
simulator runs without one.

Frames (all metres, right-handed; conversions and the geodetic projection: :mod:`mavio.geo`):

* **mission ENU**: x east, y north, z up, around the scenario ``origin`` (the frame of the
  config files, ``trajectory.csv`` and the ground station's control law).
* **world NED**: x north, y east, z down, around the same origin; the frame of
  :class:`sim.fleet.Fleet`.
* **vehicle local NED**: world NED minus the vehicle's home (where it stood at boot); what the
  vehicle reports in LOCAL_POSITION_NED, like a real EKF whose origin is its first GPS fix.
* **geodetic**: WGS-84 latitude/longitude in degrees, altitude AMSL in metres, what the vehicle
  reports in GLOBAL_POSITION_INT / GPS_RAW_INT (:func:`mavio.geo.enu_to_geodetic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavio.geo import GeoOrigin, enu_to_ned
from scenario.model import Fault

DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m AMSL (PX4 SITL's Zurich field)
DEFAULT_SPACING_M = 2.0


@dataclass(frozen=True)
class World:
    """Everything the simulator needs to know about the place it flies in (mission ENU frame)."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float  # AMSL of mission z = 0
    ground_enu_m: np.ndarray  # (n, 3) where each vehicle stands before take-off = its home
    obstacles_enu_m: np.ndarray  # (M, 3) true obstacle centres
    obstacle_radii_m: np.ndarray  # (M,)
    floor_z_m: float  # ground height in the mission frame
    faults: tuple[Fault, ...] = ()  # scripted faults, applied by sim.server

    def __post_init__(self) -> None:
        g = np.asarray(self.ground_enu_m, dtype=float)
        if g.ndim != 2 or g.shape[1] != 3 or g.shape[0] < 1:
            raise ValueError(f"ground_enu_m must have shape (n, 3) with n >= 1, got {g.shape}")
        ob = np.asarray(self.obstacles_enu_m, dtype=float).reshape(-1, 3)
        r = np.asarray(self.obstacle_radii_m, dtype=float).reshape(-1)
        if ob.shape[0] != r.shape[0]:
            raise ValueError(f"{ob.shape[0]} obstacle centres but {r.shape[0]} radii")
        for name, a in (("ground_enu_m", g), ("obstacles_enu_m", ob), ("obstacle_radii_m", r)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite")
        if np.any(r <= 0):
            raise ValueError("obstacle radii must be > 0")
        if not (-90.0 <= self.origin_lat_deg <= 90.0 and -180.0 <= self.origin_lon_deg <= 180.0):
            raise ValueError(f"origin ({self.origin_lat_deg}, {self.origin_lon_deg}) is not a valid lat/lon")
        if not math.isfinite(self.floor_z_m) or not math.isfinite(self.origin_alt_m):
            raise ValueError("floor_z_m and origin_alt_m must be finite")
        if np.any(g[:, 2] < self.floor_z_m - 1e-9):
            raise ValueError("a vehicle starts below the floor")
        object.__setattr__(self, "faults", tuple(self.faults))
        for name, a in (("ground_enu_m", g), ("obstacles_enu_m", ob), ("obstacle_radii_m", r)):
            a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def count(self) -> int:
        return int(self.ground_enu_m.shape[0])

    @property
    def origin(self) -> GeoOrigin:
        return GeoOrigin(self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    def home_ned_m(self) -> np.ndarray:
        """(n, 3) each vehicle's home in world NED (the Fleet frame)."""
        return enu_to_ned(self.ground_enu_m)

    def obstacles_ned_m(self) -> np.ndarray:
        return enu_to_ned(self.obstacles_enu_m).reshape(-1, 3)

    @property
    def ground_down_m(self) -> float:
        """The floor as a NED down coordinate."""
        return -float(self.floor_z_m)


def default_world(count: int) -> World:
    """``count`` vehicles on a line 2 m apart along east at a fixed origin, no obstacles, floor z = 0."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    ground = np.zeros((count, 3))
    ground[:, 0] = DEFAULT_SPACING_M * np.arange(count)
    lat, lon, alt = DEFAULT_ORIGIN
    return World(lat, lon, alt, ground, np.zeros((0, 3)), np.zeros(0), 0.0)
