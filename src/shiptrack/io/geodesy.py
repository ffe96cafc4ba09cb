"""Local north-east plane to latitude and longitude on the WGS 84 ellipsoid, and back.

shiptrack's earth frame is a local tangent plane, NED: ``x`` north, ``y`` east
(m), ``z`` down, tangent to the WGS 84 ellipsoid at an origin ``(lat0, lon0)``
at height 0.  A log for the outside world (a ROS ``sensor_msgs/NavSatFix``, an
NMEA GGA sentence) carries geodetic latitude, longitude and ellipsoidal height;
these functions convert exactly (to rounding) through earth-centred,
earth-fixed (ECEF) coordinates (Hofmann-Wellenhof, Lichtenegger and Wasle,
*GNSS*, 2008, eqs 5.2 and 5.8; Fossen 2021, *Handbook of Marine Craft
Hydrodynamics and Motion Control*, 2nd ed., sec. 2.1.1-2.1.2).  A point on the
tangent plane (``z = 0``) lies slightly above the ellipsoid away from the origin
(about ``d^2 / (2 R)``: 8 cm at 1 km), which is the height the conversion returns.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["WGS84_A", "WGS84_F", "DEFAULT_ORIGIN", "ned_to_geodetic", "geodetic_to_ned",
           "parse_origin"]

#: WGS 84 semi-major axis, m, and flattening (NIMA TR8350.2, 2000, table 3.1).
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
_E2 = WGS84_F * (2.0 - WGS84_F)

#: The default origin of the local frame: (latitude, longitude), degrees, WGS 84: the
#: Marine Cybernetics Laboratory basin of NTNU, Trondheim (CyberShip II's home).
DEFAULT_ORIGIN = (63.4389, 10.3995)


def _ecef(lat: NDArray, lon: NDArray, h: NDArray) -> NDArray:
    """Geodetic (rad, rad, m) to ECEF (m), eq 5.2 of Hofmann-Wellenhof et al."""
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.stack(((n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - _E2) + h) * np.sin(lat)), axis=-1)


def _ned_rotation(lat0: float, lon0: float) -> NDArray:
    """Rows: the north, east and down unit vectors at the origin, in ECEF (Fossen eq 2.85)."""
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    return np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])


def _check_origin(origin: tuple[float, float]) -> tuple[float, float]:
    lat0, lon0 = (float(v) for v in origin)
    if not (math.isfinite(lat0) and -90.0 < lat0 < 90.0):
        raise ValueError(f"origin latitude must be in (-90, 90) degrees, got {lat0!r}")
    if not (math.isfinite(lon0) and -180.0 <= lon0 <= 180.0):
        raise ValueError(f"origin longitude must be in [-180, 180] degrees, got {lon0!r}")
    return math.radians(lat0), math.radians(lon0)


def ned_to_geodetic(north: ArrayLike, east: ArrayLike, down: ArrayLike = 0.0, *,
                    origin: tuple[float, float] = DEFAULT_ORIGIN
                    ) -> tuple[NDArray, NDArray, NDArray]:
    """Local NED position (m) to geodetic ``(lat, lon, h)``: degrees, degrees, m (WGS 84).

    The inverse ECEF -> geodetic step iterates Bowring's latitude update to
    convergence (< 1e-14 rad; Hofmann-Wellenhof et al., eq 5.8).
    """
    lat0, lon0 = _check_origin(origin)
    ned = np.stack(np.broadcast_arrays(np.asarray(north, float), np.asarray(east, float),
                                       np.asarray(down, float)), axis=-1)
    p = _ecef(np.array(lat0), np.array(lon0), np.array(0.0)) + ned @ _ned_rotation(lat0, lon0)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lon = np.arctan2(y, x)
    rho = np.hypot(x, y)
    lat = np.arctan2(z, rho * (1.0 - _E2))
    for _ in range(10):
        n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        h = rho / np.cos(lat) - n
        new = np.arctan2(z, rho * (1.0 - _E2 * n / (n + h)))
        done = np.all(np.abs(new - lat) < 1e-14)
        lat = new
        if done:
            break
    n = WGS84_A / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    h = rho / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), h


def geodetic_to_ned(lat: ArrayLike, lon: ArrayLike, h: ArrayLike = 0.0, *,
                    origin: tuple[float, float] = DEFAULT_ORIGIN
                    ) -> tuple[NDArray, NDArray, NDArray]:
    """Geodetic ``(lat, lon, h)`` (degrees, degrees, m, WGS 84) to local NED (m)."""
    lat0, lon0 = _check_origin(origin)
    lat, lon, h = np.broadcast_arrays(np.radians(np.asarray(lat, float)),
                                      np.radians(np.asarray(lon, float)), np.asarray(h, float))
    d = _ecef(lat, lon, h) - _ecef(np.array(lat0), np.array(lon0), np.array(0.0))
    ned = d @ _ned_rotation(lat0, lon0).T
    return ned[..., 0], ned[..., 1], ned[..., 2]


def parse_origin(text: str) -> tuple[float, float]:
    """``"LAT,LON"`` (degrees) to a checked ``(lat, lon)``; ValueError naming what is wrong."""
    parts = str(text).split(",")
    if len(parts) != 2:
        raise ValueError(f"expected LAT,LON in degrees (e.g. 63.4389,10.3995), got {text!r}")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"expected two numbers LAT,LON in degrees, got {text!r}") from None
    _check_origin((lat, lon))
    return lat, lon
