"""The paper's travel model: distance × correction factor at one average speed."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
import simpy

from evsumo.geo import DISTANCES, SCALAR_DISTANCES
from evsumo.region import Region
from evsumo.travel.base import Leg, LegResult, TravelModel

#: rows of the per-car table of the latest leg (for :meth:`TeleportTravel.where_many`): the
#: position now is ``[lat0, lon0] + share × [dlat, dlon]``, the miles driven ``share × miles``
_START, _LAT0, _LON0, _DLAT, _DLON, _MI, _S = range(7)
_ROWS = 7


class TeleportTravel(TravelModel):
    """Cars move in a straight line at ``speed_mph`` over ``factor ×`` Haversine/Manhattan miles.

    A drive is a SimPy timeout; an interrupted drive puts the car at the linearly
    interpolated point and charges the distance covered so far.
    """

    name = "teleport"

    def __init__(self, distance: str = "haversine", correction_factor: float = 1.0,
                 speed_mph: float = 11.21, region: Region | None = None):
        self.region = region
        self.distance = distance
        self._distance = DISTANCES[distance]
        self._distance_scalar = SCALAR_DISTANCES[distance]
        self.correction_factor = float(correction_factor)
        self.speed_mph = float(speed_mph)
        self._seconds_per_mi = 3600.0 / self.speed_mph
        # the same two factors as 0-d arrays for estimate(): a Python float operand costs
        # numpy a conversion per call, more than multiplying a request's few cars
        self._factor = np.array(self.correction_factor)
        self._seconds_per_mi_0d = np.array(self._seconds_per_mi)
        self.env: simpy.Environment | None = None
        self._latest = np.zeros((_ROWS, 0))    # per car (column): its latest leg, for where_many
        self._rows: list[np.ndarray] = []

    @property
    def ranking_minkowski_p(self) -> int:
        """1 (Manhattan) with Manhattan distances, else 2."""
        return 1 if self.distance == "manhattan" else 2

    def start(self, env: simpy.Environment, run_dir: Path | None = None) -> None:
        self.env = env

    def estimate(self, lat0, lon0, lat1, lon1) -> tuple[np.ndarray, np.ndarray]:
        miles = self._distance(lat0, lon0, lat1, lon1) * self._factor
        return miles, miles * self._seconds_per_mi_0d

    def drive(self, car: int, kind: str, origin: tuple[float, float],
              dest: tuple[float, float]) -> Leg:
        miles = self._distance_scalar(*origin, *dest) * self.correction_factor
        return self._leg(car, kind, origin, dest, miles, miles * self._seconds_per_mi)

    def drive_recorded(self, car: int, kind: str, origin: tuple[float, float],
                       dest: tuple[float, float], distance_mi: float, duration_s: float) -> Leg:
        return self._leg(car, kind, origin, dest, distance_mi, duration_s)

    def _leg(self, car: int, kind: str, origin, dest, miles: float, seconds: float) -> Leg:
        result = LegResult(miles, seconds, dest[0], dest[1])
        done = self.env.timeout(seconds, value=result)
        n = self._latest.shape[1]
        if car >= n:
            grown = np.zeros((_ROWS, max(2 * n, car + 1)))
            grown[:, :n] = self._latest
            self._latest = grown
            self._rows = list(grown)   # row views: a scalar store each, cheaper than a column
        # a leg of no duration has ended at once: a start of -inf makes its share inf / 0 = inf
        # (no division-by-zero flag), which where_many caps at 1 like any finished leg
        start, span = (self.env.now, seconds) if seconds > 0 else (-np.inf, 0.0)
        rows = self._rows
        rows[_START][car], rows[_LAT0][car], rows[_LON0][car] = start, origin[0], origin[1]
        rows[_DLAT][car], rows[_DLON][car] = dest[0] - origin[0], dest[1] - origin[1]
        rows[_MI][car], rows[_S][car] = miles, span
        return Leg(car, kind, self.env.now, origin, dest, miles, seconds, done)

    def where(self, leg: Leg) -> LegResult:
        elapsed = self.env.now - leg.start_s
        share = min(1.0, elapsed / leg.estimate_s) if leg.estimate_s > 0 else 1.0
        lat = leg.origin[0] + share * (leg.dest[0] - leg.origin[0])
        lon = leg.origin[1] + share * (leg.dest[1] - leg.origin[1])
        return LegResult(share * leg.estimate_mi, elapsed, lat, lon)

    def where_many(self, cars: np.ndarray, legs: Sequence[Leg | None]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = np.empty((3, cars.size))
        _where_many(self._latest, cars, float(self.env.now), out)
        lat, lon, miles = out
        return lat, lon, miles

    def interrupt(self, leg: Leg) -> LegResult:
        # a timeout cannot be cancelled; the engine stops waiting for it, which is enough
        return self.where(leg)


@numba.njit(cache=True, error_model="numpy")   # numpy's division: inf / 0 is inf, no raise
def _where_many(latest, cars, now_s, out):  # pragma: no cover - compiled
    """Into rows ``lat, lon, miles`` of ``out``: where ``cars`` are on their latest legs at
    ``now_s`` (a finished leg: at its end) and the miles they drove, the per-car table
    interpolated as numpy would (``start + share × delta``)."""
    for i in range(cars.size):
        car = cars[i]
        share = min((now_s - latest[_START, car]) / latest[_S, car], 1.0)
        out[0, i] = latest[_LAT0, car] + share * latest[_DLAT, car]
        out[1, i] = latest[_LON0, car] + share * latest[_DLON, car]
        out[2, i] = share * latest[_MI, car]
