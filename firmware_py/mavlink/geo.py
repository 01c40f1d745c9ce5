"""Conversions between fcsim's world frame, MAVLink's local NED frame and global WGS84 coordinates.

World frame W: x north, y west, z up, metres, origin at the home position; z is the height above home.
Local NED: n = x, e = -y, d = -z (the same origin); the same map holds for velocities.

Horizontal positions: east and north in the plane tangent to the WGS84 ellipsoid under home (exact ECEF -> ENU
rotation of points on the ellipsoid surface; the surface's drop below the plane is not a height). Within 1 km the
distance from home agrees with the ellipsoidal geodesic (Vincenty) to 0.02 mm, as lat/lon maps and clients measure
(on the surface, not at flight altitude). PX4's map_projection (azimuthal equidistant on a 6371 km sphere) differs
by up to 0.3 % in scale. Heights are altitude differences, z = altitude AMSL - home altitude AMSL, the geoid is not
modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

WGS84_A_M = 6378137.0  # semi-major axis, m
WGS84_F = 1.0 / 298.257223563  # flattening
_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
_NED_FROM_WORLD = np.array([1.0, -1.0, -1.0])  # diagonal of the (self-inverse) map W <-> NED


@dataclass(frozen=True)
class Home:
    """The world origin on the globe: latitude and longitude in degrees (WGS84), altitude in metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m_amsl: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.lat_deg, self.lon_deg, self.alt_m_amsl)):
            raise ValueError(f"home must be finite: {self}")
        if not (-90.0 < self.lat_deg < 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"home latitude/longitude out of range: {self}")


GLOBAL_FRAMES = {  # the global MAV_FRAMEs -> whether their altitude is relative to home (else AMSL)
    mavlink.MAV_FRAME_GLOBAL: False,
    mavlink.MAV_FRAME_GLOBAL_INT: False,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: True,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
}

DEFAULT_HOME = Home(47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich Irchel park), which clients and tutorials expect."""


def ned_from_world(xyz: np.ndarray) -> np.ndarray:
    """World (x north, y west, z up) -> NED (north, east, down); positions or velocities, shape (..., 3)."""
    return np.asarray(xyz, dtype=float) * _NED_FROM_WORLD


def world_from_ned(ned: np.ndarray) -> np.ndarray:
    """NED (north, east, down) -> world (x north, y west, z up); positions or velocities, shape (..., 3)."""
    return np.asarray(ned, dtype=float) * _NED_FROM_WORLD


def world_from_global(home: Home, lat_deg: float, lon_deg: float, alt_m: float, relative: bool) -> np.ndarray:
    """Global position -> world xyz (m, x north, y west, z up above home), shape (3,).

    `alt_m` is the altitude above home if `relative` (MAVLink *_RELATIVE_ALT frames), else metres AMSL.
    """
    east, north = _east_north(home, math.radians(lat_deg), math.radians(lon_deg))
    z = alt_m if relative else alt_m - home.alt_m_amsl
    return np.array([north, -east, z])


def global_from_world(home: Home, xyz: np.ndarray) -> tuple[float, float, float]:
    """World xyz (m, x north, y west, z up above home) -> (latitude deg, longitude deg, altitude m AMSL)."""
    north, west, z = (float(v) for v in xyz)
    origin, rot = _tangent_frame(home)
    east = -west
    up = -(east * east + north * north) / (2.0 * WGS84_A_M)  # first guess: the ellipsoid drops below the plane
    for _ in range(3):  # move along the home vertical until the point is on the ellipsoid surface
        lat, lon, h = _geodetic_from_ecef(origin + rot.T @ np.array([east, north, up]))
        up -= h
    lon_deg = (math.degrees(lon) + 180.0) % 360.0 - 180.0
    return math.degrees(lat), lon_deg, home.alt_m_amsl + z


def _east_north(home: Home, lat: float, lon: float) -> tuple[float, float]:
    """East and north (m) in the tangent plane under home of the surface point at (lat, lon) (rad)."""
    origin, rot = _tangent_frame(home)
    east, north, _ = rot @ (_ecef_surface(lat, lon) - origin)
    return float(east), float(north)


@lru_cache(maxsize=8)
def _tangent_frame(home: Home) -> tuple[np.ndarray, np.ndarray]:
    """Home's footprint on the ellipsoid in ECEF (m) and the rotation ECEF -> ENU there (rows: east, north, up)."""
    lat, lon = math.radians(home.lat_deg), math.radians(home.lon_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    rot = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])
    return _ecef_surface(lat, lon), rot


def _ecef_surface(lat: float, lon: float) -> np.ndarray:
    """Point on the ellipsoid surface at geodetic (lat, lon) (rad) -> ECEF (m)."""
    n, cl = _n(lat), math.cos(lat)
    return np.array([n * cl * math.cos(lon), n * cl * math.sin(lon), n * (1.0 - _E2) * math.sin(lat)])


def _geodetic_from_ecef(p: np.ndarray) -> tuple[float, float, float]:
    """ECEF (m) -> geodetic (rad, rad, m above the ellipsoid); fixed-point iteration, exact near the surface."""
    x, y, z = (float(v) for v in p)
    r = math.hypot(x, y)
    lat = math.atan2(z, r * (1.0 - _E2))
    for _ in range(5):
        lat = math.atan2(z, r - _E2 * _n(lat) * math.cos(lat))
    return lat, math.atan2(y, x), r / math.cos(lat) - _n(lat)


def _n(lat: float) -> float:
    """Prime-vertical radius of curvature (m) at geodetic latitude `lat` (rad)."""
    return WGS84_A_M / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
