"""Background (non-fleet) traffic for SUMO co-simulation, so that congestion can exist.

Two sources, usable together: a SUMO route/trip file handed to SUMO as it is, and random
trips at a rate (Poisson per step) between drivable edges chosen in proportion to their length.
Off by default.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evsumo.errors import EvsumoError

BACKGROUND_TYPE = "evsumo_background"


class BackgroundTraffic:
    """Inserts non-fleet cars; the co-simulation calls :meth:`step` before every SUMO step."""

    def __init__(self, route_file: Path | None = None, rate_per_h: float = 0.0, seed: int = 0):
        if route_file is not None and not route_file.is_file():
            raise EvsumoError(f"background traffic file not found: {route_file}")
        if rate_per_h < 0:
            raise EvsumoError(f"background traffic rate must be >= 0, got {rate_per_h}")
        self.route_file = route_file
        self.rate_per_h = float(rate_per_h)
        self._rng = np.random.default_rng(seed)
        self._edges: np.ndarray | None = None
        self._weights: np.ndarray | None = None
        self.inserted = 0
        self.unroutable = 0

    @property
    def active(self) -> bool:
        """True when any background traffic is configured."""
        return self.route_file is not None or self.rate_per_h > 0

    def sumo_args(self) -> list[str]:
        """Command-line arguments for SUMO (the route file, if any)."""
        return ["--route-files", str(self.route_file)] if self.route_file else []

    def bind(self, edges: np.ndarray, lengths: np.ndarray) -> None:
        """The edges random trips start and end on, weighted by length."""
        self._edges = edges
        self._weights = lengths / lengths.sum()

    def step(self, sumo, step_s: float, errors: tuple) -> None:
        """Insert this step's random trips through the ``sumo`` (libsumo/traci) module."""
        if self.rate_per_h <= 0 or self._edges is None:
            return
        count = self._rng.poisson(self.rate_per_h * step_s / 3600.0)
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
