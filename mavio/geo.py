"""MAVLink frame conventions: ENU <-> NED and the geodetic tangent plane around a mission origin.

Frames (all metres, right-handed):

* **ENU** (mission frame): x east, y north, z up, around the scenario origin (config files,
  ``trajectory.csv``, the control law).
* **NED** (MAVLink local frames, the simulator's world frame): x north, y east, z down.
  ``ned = ENU_TO_NED @ enu``; the matrix is its own inverse.
* **geodetic**: WGS-84 latitude/longitude in degrees, altitude AMSL in metres (GLOBAL_POSITION_INT,
  GPS_RAW_INT, SET_POSITION_TARGET_GLOBAL_INT).

Projection (:func:`enu_to_geodetic` / :func:`geodetic_to_enu`): a local tangent plane at the origin,
equirectangular with the WGS-84 radii of curvature at the origin latitude phi0::

    e2 = f (2 - f),  f = 1 / 298.257223563,  a = 6378137 m
    M  = a (1 - e2) / (1 - e2 sin^2 phi0)^1.5        (meridional radius)
    N  = a / (1 - e2 sin^2 phi0)^0.5                 (prime-vertical radius)
    north = (lat - lat0) [rad] * M
    east  = (lon - lon0) [rad] * N cos(phi0)
    up    = alt - alt0

The two functions are exact inverses of each other (linear maps); a ground station using the same
formulas recovers ENU to the quantization of GLOBAL_POSITION_INT (1e-7 deg, about 1.1 cm north-south,
so < 0.6 cm with rounding; 1 mm vertical). Against a true ellipsoidal projection the error grows with
the square of the distance (about 1 mm at 1 km at mid latitudes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

# ENU <-> NED: swap x/y and flip z. Symmetric and its own inverse.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_TO_ENU = ENU_TO_NED


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from ENU to NED (positions, velocities, accelerations alike)."""
    v = np.asarray(v, dtype=float)
    return v[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from NED to ENU (the same swap)."""
    return enu_to_ned(v)


def wgs84_radii_m(latitude_deg: float) -> tuple[float, float]:
    """(M, N): the WGS-84 meridional and prime-vertical radii of curvature at a latitude."""
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
    return m, n


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the mission frame (WGS-84 degrees, metres AMSL)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float

    def radii_m(self) -> tuple[float, float]:
        """(M, N cos(phi0)): metres per radian of latitude and of longitude at the origin."""
        m, n = wgs84_radii_m(self.latitude_deg)
        return m, n * math.cos(math.radians(self.latitude_deg))


def enu_to_geodetic(enu_m: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """ENU (..., 3) -> (..., 3) of [latitude_deg, longitude_deg, altitude_m AMSL]."""
    enu = np.asarray(enu_m, dtype=float)
    m, n_cos = origin.radii_m()
    lat = origin.latitude_deg + np.degrees(enu[..., 1] / m)
    lon = origin.longitude_deg + np.degrees(enu[..., 0] / n_cos)
    alt = origin.altitude_m + enu[..., 2]
    return np.stack([lat, lon, alt], axis=-1)


def geodetic_to_enu(geo: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """Inverse of :func:`enu_to_geodetic`: (..., 3) [lat_deg, lon_deg, alt_m AMSL] -> ENU."""
    g = np.asarray(geo, dtype=float)
    m, n_cos = origin.radii_m()
    east = np.radians(g[..., 1] - origin.longitude_deg) * n_cos
    north = np.radians(g[..., 0] - origin.latitude_deg) * m
    up = g[..., 2] - origin.altitude_m
    return np.stack([east, north, up], axis=-1)


@dataclass(frozen=True)
class TangentPlane:
    """The same projection as one object with a scalar interface (the ground station's per-vehicle
    view of the scenario origin): :meth:`to_enu` / :meth:`to_geodetic` are :func:`geodetic_to_enu` /
    :func:`enu_to_geodetic`."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    @cached_property
    def origin(self) -> GeoOrigin:
        return GeoOrigin(self.lat0_deg, self.lon0_deg, self.alt0_m)

    @cached_property
    def radii_m(self) -> tuple[float, float]:
        """(M, N) at the origin latitude (:func:`wgs84_radii_m`)."""
        return wgs84_radii_m(self.lat0_deg)

    @cached_property
    def metres_per_degree(self) -> tuple[float, float]:
        """(east per degree of longitude, north per degree of latitude), for a compiled projection that
        folds the degree -> radian factor into one product (``gcs.telemetry``; it differs from
        :meth:`to_enu` by rounding only, < 1e-12 m within 1 km)."""
        m, n_cos = self.origin.radii_m()
        return math.radians(1.0) * n_cos, math.radians(1.0) * m

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        return geodetic_to_enu(np.array((lat_deg, lon_deg, alt_m), dtype=float), self.origin)

    def to_geodetic(self, enu: np.ndarray) -> tuple[float, float, float]:
        lat, lon, alt = enu_to_geodetic(enu, self.origin).tolist()
        return lat, lon, alt
