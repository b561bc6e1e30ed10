"""Vectorised great-circle and Manhattan distances in miles, and uniform points on the sphere."""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_MI = 3958.7613


def _constant(value, dtype=np.float64) -> np.ndarray:
    """A read-only 0-d array: as an operand it skips the Python-scalar conversion numpy makes
    on every call (about half a microsecond, more than the arithmetic on a few cars)."""
    out = np.array(value, dtype)
    out.flags.writeable = False
    return out


_HALF = _constant(np.pi / 360)        # radians per degree, halved
_ONE32 = _constant(1.0, np.float32)   # float32, as the vectorised formula caps the sine
_TWO_R = _constant(2 * EARTH_RADIUS_MI)


def haversine_mi(lat0, lon0, lat1, lon1) -> np.ndarray:
    """Great-circle distance in miles; arguments broadcast like numpy arrays.

    Differences are taken in float64 and the trigonometry runs in float32, which numpy
    vectorises (about twice as fast over a fleet); the relative error stays below 1e-6
    (under 2 mm on a mile), far below what the correction factor models.
    """
    if type(lat0) is np.ndarray and type(lon0) is np.ndarray and lat0.ndim == lon0.ndim == 1:
        if isinstance(lat1, float) and isinstance(lon1, float):   # np.float64 is a float
            return _haversine_rows(lat0, lon0, lat1, lon1, True)
        if (type(lat1) is np.ndarray and type(lon1) is np.ndarray
                and lat1.shape == lon1.shape == lat0.shape == lon0.shape):
            return _haversine_rows(lat0, lon0, lat1, lon1, False)
    half = np.pi / 360
    f32 = np.float32   # dtype=f32: the ufunc casts its float64 input, as astype would, in one call
    s_lat = np.sin(np.subtract(lat1, lat0) * half, dtype=f32)
    s_lon = np.sin(np.subtract(lon1, lon0) * half, dtype=f32)
    cos_cos = np.cos(np.multiply(lat0, 2 * half), dtype=f32) * np.cos(np.multiply(lat1, 2 * half),
                                                                    dtype=f32)
    a = np.minimum(s_lat * s_lat + cos_cos * (s_lon * s_lon), f32(1.0))
    return np.arcsin(np.sqrt(a)).astype(np.float64) * (2 * EARTH_RADIUS_MI)


def _haversine_rows(lat0, lon0, lat1, lon1, point: bool) -> np.ndarray:
    """:func:`haversine_mi` of 1-D ``lat0, lon0`` to one point or to as many points: the same
    operations in the same order (so the same bits), the angles stacked to share numpy calls
    (a request's few candidate cars make call overhead, not arithmetic, the cost); ``point``:
    ``lat1, lon1`` are scalars."""
    rows = [lat1 - lat0, lon1 - lon0, lat0 * 2.0] if point else \
        [lat1 - lat0, lon1 - lon0, lat0 * 2.0, lat1 * 2.0]
    # (2 lat) x half is lat x (2 half) exactly: doubling is exact
    angles = (np.array(rows) * _HALF).astype(np.float32)
    sines = np.sin(angles[:2])
    sines = sines * sines
    cosines = np.cos(angles[2:])
    cos1 = np.cos(np.float32(lat1 * (np.pi / 180))) if point else cosines[1]
    a = np.minimum(sines[0] + (cosines[0] * cos1) * sines[1], _ONE32)
    return np.arcsin(np.sqrt(a)).astype(np.float64) * _TWO_R


def manhattan_mi(lat0, lon0, lat1, lon1) -> np.ndarray:
    """L1 distance in miles: the north-south plus the east-west great-circle legs."""
    lat0, lat1 = np.asarray(lat0, float), np.asarray(lat1, float)
    north_south = haversine_mi(lat0, lon0, lat1, lon0)
    east_west = haversine_mi(lat1, lon0, lat1, lon1)
    return north_south + east_west


def haversine_mi_scalar(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """:func:`haversine_mi` for one pair of floats (no numpy overhead)."""
    p0, p1 = math.radians(lat0), math.radians(lat1)
    a = (math.sin((p1 - p0) / 2) ** 2
         + math.cos(p0) * math.cos(p1) * math.sin(math.radians(lon1 - lon0) / 2) ** 2)
    return 2 * EARTH_RADIUS_MI * math.asin(math.sqrt(min(1.0, max(0.0, a))))


def manhattan_mi_scalar(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """:func:`manhattan_mi` for one pair of floats."""
    return haversine_mi_scalar(lat0, lon0, lat1, lon0) + haversine_mi_scalar(lat1, lon0, lat1, lon1)


DISTANCES = {"haversine": haversine_mi, "manhattan": manhattan_mi}
SCALAR_DISTANCES = {"haversine": haversine_mi_scalar, "manhattan": manhattan_mi_scalar}


def uniform_on_sphere(n: int, bounds, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniform on the sphere inside ``(lat_min, lat_max, lon_min, lon_max)``."""
    lat_min, lat_max, lon_min, lon_max = bounds
    z = rng.uniform(np.sin(np.radians(lat_min)), np.sin(np.radians(lat_max)), n)
    return np.degrees(np.arcsin(z)), rng.uniform(lon_min, lon_max, n)


def to_local_xy_mi(lat, lon, lat_ref: float) -> np.ndarray:
    """Equirectangular projection to miles around ``lat_ref``, for KD-trees over a city."""
    k = math.pi / 180 * EARTH_RADIUS_MI
    xy = np.empty((np.size(lat), 2))
    xy[:, 0] = np.multiply(lon, k * math.cos(math.radians(lat_ref)))
    xy[:, 1] = np.multiply(lat, k)
    return xy
