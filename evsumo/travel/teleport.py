"""The paper's travel model: distance × correction factor at one average speed."""

from __future__ import annotations

import numpy as np
import simpy

from evsumo.geo import DISTANCES, SCALAR_DISTANCES
from evsumo.region import Region
from evsumo.travel.base import Leg, LegResult, TravelModel


class TeleportTravel(TravelModel):
    """Cars move in a straight line at ``speed_mph`` over ``factor ×`` Haversine/Manhattan miles.

    A drive is a SimPy timeout; an interrupted drive puts the car at the linearly
    interpolated point and charges the distance covered so far.
    """

    name = "teleport"

    def __init__(self, distance: str = "haversine", correction_factor: float = 1.0,
                 speed_mph: float = 11.21, region: Region | None = None):
        self.region = region
        self._distance = DISTANCES[distance]
        self._distance_scalar = SCALAR_DISTANCES[distance]
        self.correction_factor = float(correction_factor)
        self.speed_mph = float(speed_mph)
        self._seconds_per_mi = 3600.0 / self.speed_mph
        self.env: simpy.Environment | None = None

    def start(self, env: simpy.Environment, run_dir=None) -> None:
        self.env = env

    def estimate(self, lat0, lon0, lat1, lon1) -> tuple[np.ndarray, np.ndarray]:
        miles = self._distance(lat0, lon0, lat1, lon1) * self.correction_factor
        return miles, miles * self._seconds_per_mi

    def drive(self, car: int, kind: str, origin: tuple[float, float],
              dest: tuple[float, float]) -> Leg:
        miles = self._distance_scalar(*origin, *dest) * self.correction_factor
        seconds = miles * self._seconds_per_mi
        result = LegResult(miles, seconds, dest[0], dest[1])
        done = self.env.timeout(seconds, value=result)
        return Leg(car, kind, self.env.now, origin, dest, miles, seconds, done)

    def where(self, leg: Leg) -> LegResult:
        elapsed = self.env.now - leg.start_s
        share = min(1.0, elapsed / leg.estimate_s) if leg.estimate_s > 0 else 1.0
        lat = leg.origin[0] + share * (leg.dest[0] - leg.origin[0])
        lon = leg.origin[1] + share * (leg.dest[1] - leg.origin[1])
        return LegResult(share * leg.estimate_mi, elapsed, lat, lon)

    def interrupt(self, leg: Leg) -> LegResult:
        # a timeout cannot be cancelled; the engine stops waiting for it, which is enough
        return self.where(leg)
