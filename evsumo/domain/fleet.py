"""Fleet and charger state held in numpy arrays, updated in place by the engine."""

from __future__ import annotations

import math
from collections import deque

import numba
import numpy as np
from scipy.spatial import cKDTree

from evsumo.domain.states import CarState
from evsumo.geo import EARTH_RADIUS_MI, to_local_xy_mi


class Fleet:
    """Per-car arrays: state, SoC, position, and what the car is doing now.

    Policies read these arrays; only the engine writes them.
    """

    def __init__(self, lat: np.ndarray, lon: np.ndarray, soc: np.ndarray, battery_kwh: float,
                 kwh_per_mi: float, charge_kw: float):
        n = len(lat)
        self.size = n
        self.lat = np.asarray(lat, float).copy()
        self.lon = np.asarray(lon, float).copy()
        self.soc = np.asarray(soc, float).copy()
        self.state = np.full(n, int(CarState.IDLE), np.int8)
        self.charger = np.full(n, -1, np.int32)       # station of the current charging activity
        self.charge_start_s = np.full(n, np.nan)      # when the current charge began
        self.queued_s = np.full(n, np.nan)            # when the car joined a charger queue
        self.battery_kwh = float(battery_kwh)
        self.kwh_per_mi = float(kwh_per_mi)
        self.charge_kw = float(charge_kw)
        self.initial_kwh = self.soc * self.battery_kwh
        self.charged_kwh = np.zeros(n)
        self.consumed_kwh = np.zeros(n)
        self.process: list = [None] * n               # the charge's SimPy timeout, if any
        self.leg: list = [None] * n                   # the drive in progress, if any


class Chargers:
    """Charging stations: sites, posts, occupancy, FIFO queues and a spatial index."""

    def __init__(self, lat: np.ndarray, lon: np.ndarray, posts: np.ndarray, lat_ref: float,
                 minkowski_p: int):
        self.size = len(lat)
        self.lat = np.asarray(lat, float).copy()
        self.lon = np.asarray(lon, float).copy()
        self.posts = np.asarray(posts, np.int32).copy()
        self.occupancy = np.zeros(self.size, np.int32)
        self.driving_to = np.zeros(self.size, np.int32)
        self.queue: list[deque[int]] = [deque() for _ in range(self.size)]
        self.lat_ref = lat_ref
        self.p = minkowski_p
        self.xy = to_local_xy_mi(self.lat, self.lon, lat_ref)
        k = math.pi / 180 * EARTH_RADIUS_MI       # to_local_xy_mi's scales, for nearest_available
        self._scale = (k * math.cos(math.radians(lat_ref)), k)
        self.tree = cKDTree(self.xy)

    def busy(self, charger: int) -> bool:
        """BUSY when every post is occupied (paper §3)."""
        return bool(self.occupancy[charger] >= self.posts[charger])

    def plane_miles(self, lat, lon) -> np.ndarray:
        """Miles by the ranking geometry from each point to every station, shape
        ``(points, stations)``."""
        xy = to_local_xy_mi(np.atleast_1d(lat), np.atleast_1d(lon), self.lat_ref)
        dx, dy = xy[:, :1] - self.xy[:, 0], xy[:, 1:] - self.xy[:, 1]
        return np.abs(dx) + np.abs(dy) if self.p == 1 else np.hypot(dx, dy)

    def nearest_available(self, lat: np.ndarray, lon: np.ndarray,
                          available: np.ndarray) -> np.ndarray:
        """Index of the nearest available station (by the ranking geometry, ties to the lower
        index) of each point, or -1 if none is available: :meth:`plane_miles`' arithmetic in
        one compiled pass, without the matrix."""
        out = np.full(len(lat), -1, np.intp)
        _nearest_available(np.asarray(lat, np.float64), np.asarray(lon, np.float64),
                           *self._scale, self.xy, available, self.p == 1, out)
        return out

    def nearest(self, lat, lon, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the ``k`` nearest stations (by the ranking geometry) of each point."""
        xy = to_local_xy_mi(np.atleast_1d(lat), np.atleast_1d(lon), self.lat_ref)
        k = min(k, self.size)
        dist, idx = self.tree.query(xy, k=k, p=self.p)
        return idx.reshape(len(xy), k), dist.reshape(len(xy), k)


@numba.njit(cache=True)
def _nearest_available(lat, lon, kx, ky, xy, available, manhattan, out):  # pragma: no cover
    for i in range(lat.size):
        x, y = lon[i] * kx, lat[i] * ky
        best, best_sq = np.inf, np.inf
        for j in range(xy.shape[0]):
            if available[j]:
                dx, dy = x - xy[j, 0], y - xy[j, 1]
                if manhattan:
                    d = abs(dx) + abs(dy)
                else:
                    # hypot only where the square says the station may be nearer: a margin
                    # far above rounding error, so the choice is hypot's, ties included
                    sq = dx * dx + dy * dy
                    if sq > best_sq * (1.0 + 1e-9):
                        continue
                    d = math.hypot(dx, dy)
                if d < best:
                    best, out[i] = d, j
                    if not manhattan:
                        best_sq = sq
