"""Background (non-fleet) traffic for SUMO co-simulation, so that congestion can exist.

Two sources, usable together: a SUMO route/trip file handed to SUMO as it is, and random
trips at a rate (Poisson per step) between drivable edges chosen in proportion to their length.
The rate is one constant, or a 24-value profile by local hour of day (a calibrated
``networks/NAME/traffic.toml``, :mod:`evsumo.network.traffic`). Off by default.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from evsumo.errors import EvsumoError

BACKGROUND_TYPE = "evsumo_background"


class BackgroundTraffic:
    """Inserts non-fleet cars; the co-simulation calls :meth:`step` before every SUMO step."""

    def __init__(self, route_file: Path | None = None, rate_per_h: float = 0.0, seed: int = 0,
                 hourly_rate_per_h: Sequence[float] | None = None, start_hour: float = 0.0):
        """``hourly_rate_per_h`` (24 values, local hours 0-23) replaces ``rate_per_h``;
        SUMO time 0 is local hour ``start_hour``."""
        if route_file is not None and not route_file.is_file():
            raise EvsumoError(f"background traffic file not found: {route_file}")
        if rate_per_h < 0:
            raise EvsumoError(f"background traffic rate must be >= 0, got {rate_per_h}")
        if hourly_rate_per_h is not None:
            hourly = tuple(float(r) for r in hourly_rate_per_h)
            if len(hourly) != 24 or min(hourly) < 0:
                raise EvsumoError("background traffic profile needs 24 rates >= 0 "
                                  f"(hours 0-23), got {len(hourly)}")
        else:
            hourly = None
        self.route_file = route_file
        self.rate_per_h = float(rate_per_h)
        self.hourly_rate_per_h = hourly
        self.start_s = float(start_hour) * 3600.0
        self._rng = np.random.default_rng(seed)
        self._edges: np.ndarray | None = None
        self._weights: np.ndarray | None = None
        self.inserted = 0
        self.unroutable = 0

    @property
    def active(self) -> bool:
        """True when any background traffic is configured."""
        return (self.route_file is not None or self.rate_per_h > 0
                or bool(self.hourly_rate_per_h and max(self.hourly_rate_per_h) > 0))

    def rate_at(self, sumo_time_s: float) -> float:
        """Random trips per hour at SUMO time ``sumo_time_s`` (the profile's hour, if any)."""
        if self.hourly_rate_per_h is None:
            return self.rate_per_h
        hour = int((self.start_s + sumo_time_s) // 3600) % 24
        return self.hourly_rate_per_h[hour]

    def sumo_args(self) -> list[str]:
        """Command-line arguments for SUMO (the route file, if any)."""
        return ["--route-files", str(self.route_file)] if self.route_file else []

    def bind(self, edges: np.ndarray, lengths: np.ndarray) -> None:
        """The edges random trips start and end on, weighted by length."""
        self._edges = edges
        self._weights = lengths / lengths.sum()

    def step(self, sumo, step_s: float, errors: tuple) -> None:
        """Insert this step's random trips through the ``sumo`` (libsumo/traci) module."""
        if self._edges is None:
            return
        rate = self.rate_at(sumo.simulation.getTime())
        if rate <= 0:
            return
        count = self._rng.poisson(rate * step_s / 3600.0)
        if not count:
            return
        pairs = self._rng.choice(len(self._edges), size=(count, 2), p=self._weights)
        for a, b in pairs:
            if a == b:
                continue
            try:
                route = sumo.simulation.findRoute(self._edges[a], self._edges[b], BACKGROUND_TYPE)
                if not route.edges:
                    self.unroutable += 1
                    continue
                vid = f"bg{self.inserted}"
                sumo.route.add(vid, route.edges)
                sumo.vehicle.add(vid, vid, typeID=BACKGROUND_TYPE, depart="now",
                                 departLane="best", departPos="random", departSpeed="0")
                self.inserted += 1
            except errors:
                self.unroutable += 1
