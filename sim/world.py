"""The simulated world: geodetic origin, where each vehicle stands, true obstacles; frame conversions.

Frames (all metres, right-handed):

* **mission ENU**: x east, y north, z up, around the scenario ``origin`` (the frame of the
  config files, ``trajectory.csv`` and the ground station's control law).
* **world NED**: x north, y east, z down, around the same origin; the frame of
  :class:`sim.fleet.Fleet`. ``ned = ENU_TO_NED @ enu`` (the matrix is its own inverse).
* **vehicle local NED**: world NED minus the vehicle's home (where it stood at boot); what the
  vehicle reports in LOCAL_POSITION_NED, like a real EKF whose origin is its first GPS fix.
* **geodetic**: WGS-84 latitude/longitude in degrees, altitude AMSL in metres, what the vehicle
  reports in GLOBAL_POSITION_INT / GPS_RAW_INT.

Geodetic projection (:func:`enu_to_geodetic` / :func:`geodetic_to_enu`): a local tangent plane at
the origin, equirectangular with the WGS-84 radii of curvature at the origin latitude phi0::

    e2 = f (2 - f),  f = 1 / 298.257223563,  a = 6378137 m
    M  = a (1 - e2) / (1 - e2 sin^2 phi0)^1.5        (meridional radius)
    N  = a / (1 - e2 sin^2 phi0)^0.5                 (prime-vertical radius)
    north = (lat - lat0) [rad] * M
    east  = (lon - lon0) [rad] * N cos(phi0)
    up    = alt - alt0

The two functions are exact inverses of each other (linear maps); a ground station that uses the
same formulas recovers mission ENU to the quantization of GLOBAL_POSITION_INT (1e-7 deg, about
1.1 cm north-south, so < 0.6 cm with rounding; 1 mm vertical). Against a true ellipsoidal
projection the error grows with the square of the distance (about 1 mm at 1 km at mid latitudes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scenario import Scenario

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

# ENU <-> NED: swap x/y and flip z. Symmetric and its own inverse.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_TO_ENU = ENU_TO_NED

DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m AMSL (PX4 SITL's Zurich field)
DEFAULT_SPACING_M = 2.0


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from ENU to NED (positions, velocities, accelerations alike)."""
    v = np.asarray(v, dtype=float)
    return v[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from NED to ENU."""
    return enu_to_ned(v)


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the mission frame (WGS-84 degrees, metres AMSL)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float

    def radii_m(self) -> tuple[float, float]:
        """(M, N cos(phi0)): metres per radian of latitude and of longitude at the origin."""
        phi0 = math.radians(self.latitude_deg)
        s2 = math.sin(phi0) ** 2
        m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
        return m, n * math.cos(phi0)


def enu_to_geodetic(enu_m: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """Mission ENU (..., 3) -> (..., 3) of [latitude_deg, longitude_deg, altitude_m AMSL]."""
    enu = np.asarray(enu_m, dtype=float)
    m, n_cos = origin.radii_m()
    lat = origin.latitude_deg + np.degrees(enu[..., 1] / m)
    lon = origin.longitude_deg + np.degrees(enu[..., 0] / n_cos)
    alt = origin.altitude_m + enu[..., 2]
    return np.stack([lat, lon, alt], axis=-1)


def geodetic_to_enu(geo: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """Inverse of :func:`enu_to_geodetic`: (..., 3) [lat_deg, lon_deg, alt_m AMSL] -> mission ENU."""
    g = np.asarray(geo, dtype=float)
    m, n_cos = origin.radii_m()
    east = np.radians(g[..., 1] - origin.longitude_deg) * n_cos
    north = np.radians(g[..., 0] - origin.latitude_deg) * m
    up = g[..., 2] - origin.altitude_m
    return np.stack([east, north, up], axis=-1)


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
    faults: tuple = ()  # scripted faults (scenario.model.Fault), applied by sim.server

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


def world_from_scenario(scenario: Scenario) -> World:
    """The world of a scenario config (:class:`scenario.Scenario`), with its
    scripted fault timeline (``scenario.faults``) for :class:`sim.server.SimServer` to apply."""
    o = scenario.origin
    ws = scenario.workspace
    ground = np.asarray(scenario.ground_positions(), dtype=float)
    obstacles = np.array([ob.center_m for ob in ws.obstacles], dtype=float).reshape(-1, 3)
    radii = np.array([ob.radius_m for ob in ws.obstacles], dtype=float)
    return World(float(o.latitude_deg), float(o.longitude_deg), float(o.altitude_m), ground, obstacles,
                 radii, float(ws.floor_z_m), tuple(getattr(scenario, "faults", ()) or ()))
