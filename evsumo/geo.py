"""Vectorised great-circle and Manhattan distances in miles, and uniform points on the sphere."""

from __future__ import annotations

import math

import numba
import numpy as np

EARTH_RADIUS_MI = 3958.7613


def haversine_mi(lat0, lon0, lat1, lon1) -> np.ndarray:
    """Great-circle distance in miles; arguments broadcast like numpy arrays.

    Every path computes :func:`haversine_mi_scalar`'s float64 formula in the same order, so
    an estimate over many cars and a single drive give the same bits.
    """
    # 1-D arrays to a point or pairwise: straight to a kernel (numba compiles one per dtype
    # and memory layout); anything else is broadcast and flattened first
    if type(lat0) is np.ndarray and type(lon0) is np.ndarray and lat0.ndim == lon0.ndim == 1:
        if isinstance(lat1, float) and isinstance(lon1, float):   # np.float64 is a float
            out = np.empty(lat0.size)
            _haversine_to_point(lat0, lon0, lat1, lon1, out)
            return out
        if (type(lat1) is np.ndarray and type(lon1) is np.ndarray
                and lat1.shape == lon1.shape == lat0.shape == lon0.shape):
            out = np.empty(lat0.size)
            _haversine_pairs(lat0, lon0, lat1, lon1, out)
            return out
    arrays = np.broadcast_arrays(*(np.asarray(x, np.float64) for x in (lat0, lon0, lat1, lon1)))
    lat0, lon0, lat1, lon1 = (a.ravel() for a in arrays)
    out = np.empty(arrays[0].shape)
    _haversine_pairs(lat0, lon0, lat1, lon1, out.reshape(-1))
    return out


# The kernels: a request's few candidate cars make numpy's per-call overhead, not arithmetic,
# the cost (about 20 numpy calls for one Haversine); compiled, the whole formula is one call.
# They fill an array allocated here: an array handed back from compiled code costs more.
# ``math.radians`` is ``x * (pi / 180)`` in CPython and in numba alike, and squares are products
# (CPython's ``x ** 2`` calls libm's pow, which numba's compiler turns into a product): the
# kernels' bits equal haversine_mi_scalar's.
@numba.njit(cache=True, inline="always")
def _haversine(p0, p1, cos1, dlon_deg):  # pragma: no cover - compiled
    """haversine_mi_scalar's formula from the latitudes in radians, ``cos(p1)`` and the
    longitude difference in degrees."""
    s_lat, s_lon = math.sin((p1 - p0) / 2), math.sin(math.radians(dlon_deg) / 2)
    a = s_lat * s_lat + math.cos(p0) * cos1 * (s_lon * s_lon)
    return 2 * EARTH_RADIUS_MI * math.asin(math.sqrt(min(1.0, max(0.0, a))))


@numba.njit(cache=True)
def _haversine_to_point(lat0, lon0, lat1, lon1, out):  # pragma: no cover - compiled
    p1 = math.radians(lat1)
    cos1 = math.cos(p1)
    for i in range(lat0.size):
        out[i] = _haversine(math.radians(lat0[i]), p1, cos1, lon1 - lon0[i])


@numba.njit(cache=True)
def _haversine_pairs(lat0, lon0, lat1, lon1, out):  # pragma: no cover - compiled
    for i in range(lat0.size):
        p1 = math.radians(lat1[i])
        out[i] = _haversine(math.radians(lat0[i]), p1, math.cos(p1), lon1[i] - lon0[i])


def manhattan_mi(lat0, lon0, lat1, lon1) -> np.ndarray:
    """L1 distance in miles: the north-south plus the east-west great-circle legs."""
    lat0, lat1 = np.asarray(lat0, float), np.asarray(lat1, float)
    north_south = haversine_mi(lat0, lon0, lat1, lon0)
    east_west = haversine_mi(lat1, lon0, lat1, lon1)
    return north_south + east_west


def haversine_mi_scalar(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """:func:`haversine_mi` for one pair of floats (no numpy overhead)."""
    p0, p1 = math.radians(lat0), math.radians(lat1)
    s_lat, s_lon = math.sin((p1 - p0) / 2), math.sin(math.radians(lon1 - lon0) / 2)
    a = s_lat * s_lat + math.cos(p0) * math.cos(p1) * (s_lon * s_lon)
    return 2 * EARTH_RADIUS_MI * math.asin(math.sqrt(min(1.0, max(0.0, a))))


def manhattan_mi_scalar(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """:func:`manhattan_mi` for one pair of floats."""
    return haversine_mi_scalar(lat0, lon0, lat1, lon0) + haversine_mi_scalar(lat1, lon0, lat1, lon1)


DISTANCES = {"haversine": haversine_mi, "manhattan": manhattan_mi}
SCALAR_DISTANCES = {"haversine": haversine_mi_scalar, "manhattan": manhattan_mi_scalar}


def uniform_on_sphere(n: int, bounds, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniform on the sphere inside ``(lat_min, lat_max, lon_min, lon_max)``.

    The arcsine is the C library's (``math.asin``), not ``np.arcsin``: numpy's own kernel
    gives other last bits on a CPU with AVX-512, and so would every run's positions.
    """
    lat_min, lat_max, lon_min, lon_max = bounds
    z = rng.uniform(math.sin(math.radians(lat_min)), math.sin(math.radians(lat_max)), n)
    lat = np.degrees(np.fromiter(map(math.asin, z.tolist()), float, n))
    return lat, rng.uniform(lon_min, lon_max, n)


def to_local_xy_mi(lat, lon, lat_ref: float) -> np.ndarray:
    """Equirectangular projection to miles around ``lat_ref``, for KD-trees over a city."""
    k = math.pi / 180 * EARTH_RADIUS_MI
    xy = np.empty((np.size(lat), 2))
    xy[:, 0] = np.multiply(lon, k * math.cos(math.radians(lat_ref)))
    xy[:, 1] = np.multiply(lat, k)
    return xy
