"""The robots' world frame and its place on the Earth: the convention both ends of the MAVLink link use.

World frame (the firmware's and the plant's): **ENU**, x east, y north, z up; heading theta counter-clockwise
from east (x). MAVLink speaks NED (x north, y east, z down; yaw clockwise from north), so

    north_m = y_m,  east_m = x_m,  down_m = -z_m,  yaw_ned_rad = pi/2 - theta_rad.

The origin (latitude, longitude, altitude) is a configuration (parameters ORIG_LAT/LON/ALT); positions are
mapped to WGS84 on the local tangent plane at the origin (equirectangular: metres per degree from the
WGS84 radii of curvature at the origin's latitude), accurate to millimetres over the few hundred metres a
ground robot drives here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_A_M = 6378137.0  # WGS84 semi-major axis
_E2 = 6.69437999014e-3  # WGS84 first eccentricity squared


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float
    alt_m: float

    def _radii(self) -> tuple[float, float]:
        """(meridional, prime-vertical) radii of curvature [m] at the origin's latitude."""
        s = math.sin(math.radians(self.lat_deg))
        w = math.sqrt(1.0 - _E2 * s * s)
        return _A_M * (1.0 - _E2) / (w * w * w), _A_M / w

    def to_global(self, x_east_m: float, y_north_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a world point."""
        r_m, r_n = self._radii()
        lat = self.lat_deg + math.degrees(y_north_m / r_m)
        lon = self.lon_deg + math.degrees(x_east_m / (r_n * math.cos(math.radians(self.lat_deg))))
        return lat, lon

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(x_east_m, y_north_m) of a WGS84 point."""
        r_m, r_n = self._radii()
        y = math.radians(lat_deg - self.lat_deg) * r_m
        x = math.radians(lon_deg - self.lon_deg) * r_n * math.cos(math.radians(self.lat_deg))
        return x, y


def yaw_ned_rad(theta_rad: float) -> float:
    """MAVLink yaw (clockwise from north, wrapped to (-pi, pi]) of a world heading (CCW from east)."""
    yaw = math.pi / 2.0 - theta_rad
    return math.atan2(math.sin(yaw), math.cos(yaw))


def theta_of_yaw(yaw_ned_rad_: float) -> float:
    return math.pi / 2.0 - yaw_ned_rad_
