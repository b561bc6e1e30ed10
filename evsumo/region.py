"""The area a scenario's points must lie in, and the checks of coordinates against it.

Teleport travel drives anywhere, so its region is the scenario's ``demand.region`` (by default a
generous box around New York City). SUMO travel's region is the network's area widened by
:data:`NETWORK_MARGIN_KM`: a point a little off the network is dropped and counted by snapping,
while a point far from it (another city, swapped latitude/longitude, 0/0) is a mistake.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from evsumo.errors import EvsumoError

#: [lat_min, lat_max, lon_min, lon_max] around the five boroughs, as the TLC loader's NYC area
NYC_BOUNDS = (40.3, 41.2, -74.6, -73.3)
#: how far outside a SUMO network's bounding box a point may lie
NETWORK_MARGIN_KM = 50.0
KM_PER_DEGREE = 111.195


@dataclass(frozen=True)
class Region:
    """A latitude/longitude box, with the words that tell the user where it comes from."""

    lat_min: float
    lat_max: float
    lon_min: float
    lon_max: float
    name: str

    def contains(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """Whether each point lies in the box (NaN points do not)."""
        return ((lat >= self.lat_min) & (lat <= self.lat_max)
                & (lon >= self.lon_min) & (lon <= self.lon_max))

    def widened(self, km: float, name: str) -> Region:
        """The box grown by ``km`` on every side (longitude degrees scaled at its latitude)."""
        dlat = km / KM_PER_DEGREE
        mid = math.radians((self.lat_min + self.lat_max) / 2)
        dlon = km / (KM_PER_DEGREE * max(math.cos(mid), 0.01))
        return Region(max(-90.0, self.lat_min - dlat), min(90.0, self.lat_max + dlat),
                      max(-180.0, self.lon_min - dlon), min(180.0, self.lon_max + dlon), name)

    def describe(self) -> str:
        """``name [lat_min, lat_max, lon_min, lon_max]`` rounded for messages."""
        box = ", ".join(f"{v:.3f}".rstrip("0").rstrip(".")
                        for v in (self.lat_min, self.lat_max, self.lon_min, self.lon_max))
        return f"{self.name} [{box}]"


def check_coordinates(points: Mapping[str, tuple[np.ndarray, np.ndarray]], what: str) -> None:
    """Every ``(lat, lon)`` pair is finite, with latitude in [-90, 90] and longitude in
    [-180, 180]; ``points`` maps a column prefix (``pickup`` for ``pickup_lat``..., or ``""``
    for ``lat``/``lon``) to its two arrays."""
    for label, (lat, lon) in points.items():
        for axis, values, limit in (("lat", lat, 90.0), ("lon", lon, 180.0)):
            values = np.asarray(values, float)
            bad = ~(np.abs(values) <= limit)
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                column = f"{label}_{axis}" if label else axis
                raise EvsumoError(f"{what}: {int(bad.sum())} {column} value(s) missing or "
                                  f"outside [-{limit:g}, {limit:g}] (first: row {row}, "
                                  f"{float(values[row])!r})")


def check_in_region(points: Mapping[str, tuple[np.ndarray, np.ndarray]], region: Region,
                    what: str) -> None:
    """Refuse points outside ``region``; say so when latitude and longitude look swapped."""
    outside = {label: ~region.contains(np.asarray(lat, float), np.asarray(lon, float))
               for label, (lat, lon) in points.items()}
    n_out = sum(int(o.sum()) for o in outside.values())
    if n_out == 0:
        return
    n_all = sum(len(o) for o in outside.values())
    label = next(k for k, o in outside.items() if o.any())
    row = int(np.flatnonzero(outside[label])[0])
    lat, lon = (float(np.asarray(a, float)[row]) for a in points[label])
    swapped_in = all(region.contains(np.asarray(lon_, float)[o], np.asarray(lat_, float)[o]).all()
                     for (lat_, lon_), o in zip(points.values(), outside.values(), strict=True))
    first = f"first: row {row}, {label + ' ' if label else ''}lat {lat:.5f}, lon {lon:.5f}"
    if swapped_in:
        raise EvsumoError(f"{what}: latitude and longitude look swapped ({first}; swapped, the "
                          f"point lies in {region.describe()}); latitude is the north-south "
                          f"degree (about 40.7 in New York), longitude east-west (about -74)")
    raise EvsumoError(f"{what}: {n_out} of {n_all} point(s) outside {region.describe()} "
                      f"({first})")
