"""Angles and frames: wrapping, and local NED <-> WGS-84 geodetic.

Local frame: NED at the base station. The conversion goes through ECEF so it is
exact at any range (a flat-earth approximation drifts by metres at 10 km).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)
TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return np.asarray((a + math.pi) % TWO_PI - math.pi, dtype=np.float64)


def wrap_2pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [0, 2 pi)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    w = np.asarray(a % TWO_PI, dtype=np.float64)
    # x % 2pi can round up to exactly 2pi for tiny negative x.
    return np.where(w >= TWO_PI, 0.0, w)


def wrap_pi_scalar(angle_rad: float) -> float:
    """Scalar :func:`wrap_pi` without array overhead."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def _geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> NDArray[np.float64]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * math.sin(lat) ** 2)
    return np.array(
        [
            (n + alt_m) * math.cos(lat) * math.cos(lon),
            (n + alt_m) * math.cos(lat) * math.sin(lon),
            (n * (1.0 - _WGS84_E2) + alt_m) * math.sin(lat),
        ]
    )


def _ecef_to_geodetic(
    p: NDArray[np.float64] | tuple[float, float, float],
) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in p)
    lon = math.atan2(y, x)
    rho = math.hypot(x, y)
    lat = math.atan2(z, rho * (1.0 - _WGS84_E2))
    alt = 0.0
    # Fixed-point iteration on latitude: at aircraft altitudes it contracts by ~e^2 per
    # step, so it settles to the last bit in 3-4 steps; stop there (a fleet converts
    # every GLOBAL_POSITION_INT), never after more than 8.
    for _ in range(8):
        n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * math.sin(lat) ** 2)
        alt = rho / math.cos(lat) - n
        new_lat = math.atan2(z, rho * (1.0 - _WGS84_E2 * n / (n + alt)))
        if new_lat == lat:
            break
        lat = new_lat
    return math.degrees(lat), math.degrees(lon), alt


def _ned_rotation(lat_deg: float, lon_deg: float) -> NDArray[np.float64]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    # Rows: north, east, down expressed in ECEF.
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


def geodetic_to_ned(
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    origin: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Geodetic (deg, deg, m above ellipsoid) to local NED metres about ``origin``."""
    o = _geodetic_to_ecef(*origin)
    d = _geodetic_to_ecef(lat_deg, lon_deg, alt_m) - o
    n, e, dn = _ned_rotation(origin[0], origin[1]) @ d
    return float(n), float(e), float(dn)


@functools.lru_cache(maxsize=64)
def _origin_frame(
    origin: tuple[float, float, float],
) -> tuple[tuple[float, float, float], tuple[tuple[float, float, float], ...]]:
    # The origin's ECEF position and NED->ECEF rotation (as plain floats), computed once
    # per origin: a fleet converts every GLOBAL_POSITION_INT about the same base, and
    # scalar arithmetic on three numbers is several times cheaper than numpy's. Results
    # differ from the former numpy product by at most ~1e-14 deg (summation order).
    o = _geodetic_to_ecef(*origin)
    rt = _ned_rotation(origin[0], origin[1]).T
    return (float(o[0]), float(o[1]), float(o[2])), tuple(
        (float(r[0]), float(r[1]), float(r[2])) for r in rt
    )


def ned_to_geodetic(
    north_m: float,
    east_m: float,
    down_m: float,
    origin: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Local NED metres about ``origin`` to geodetic (deg, deg, m)."""
    (ox, oy, oz), (r0, r1, r2) = _origin_frame(
        (float(origin[0]), float(origin[1]), float(origin[2]))
    )
    x = ox + (r0[0] * north_m + r0[1] * east_m + r0[2] * down_m)
    y = oy + (r1[0] * north_m + r1[1] * east_m + r1[2] * down_m)
    z = oz + (r2[0] * north_m + r2[1] * east_m + r2[2] * down_m)
    return _ecef_to_geodetic((x, y, z))
