"""A speed factor per local hour of day for every SUMO vehicle: the friction meso leaves out.

SUMO's mesoscopic model with junction control gives Manhattan taxis ~10.7 mph whatever the
background traffic (8,000 random trips per hour slow them by ~1%; docs/sumo.md §6): it has no
double parking, pick-ups at the curb, pedestrians in crosswalks, buses pulling out or
blocked intersections, which is what makes a daytime Manhattan taxi drive 8 mph, and at night
it keeps to the 25 mph cap that taxis exceed on empty avenues. The calibrated stand-in is
the mean of the vehicle types' ``speedFactor`` (SUMO draws each vehicle's factor from it at
insertion, with the default 10% spread): below 1 by day, above 1 at night. The factor of the
current local hour is set on the fleet and background types as SUMO time enters the hour;
a vehicle keeps the factor it was inserted with.

:class:`EdgeSpeedFactors` is the spatial version (``networks/NAME/traffic_spatial.toml``,
:mod:`evsumo.calibration.spatial`): a factor per local hour times a factor per cell (road class
× area) and hour group, applied to each edge's maximum speed (``edge.setMaxSpeed``, which meso
honours for the vehicles already on the edge too) as SUMO time enters the hour, with the
vehicles' own mean speed factor left at 1. Unlike a vehicle's factor it varies by place, and a
change of hour reaches vehicles already driving. A spatial profile also carries the rest of the
travel-time model it was fitted with: SUMO options (``sumo_args``, e.g. meso junction control
off) and a curb time added to every trip leg (``curb_s``: the meter runs while the passenger
boards and pays). Both classes expose ``sumo_args`` and ``curb_s`` (none and 0 for the hourly
factor), which ``SumoTravel`` applies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from evsumo.errors import EvsumoError

#: factors the calibration may choose; SUMO's default spread clips vehicle factors at 0.2-2.
SPEED_FACTOR_RANGE = (0.3, 1.8)


class HourlySpeedFactor:
    """Sets the vehicle types' mean speed factor to the current local hour's value."""

    def __init__(self, hourly: Sequence[float] | None = None, start_hour: float = 0.0):
        """``hourly``: 24 factors for local hours 0-23 (None: SUMO's own, 1); SUMO time 0 is
        local hour ``start_hour``."""
        if hourly is not None:
            hourly = tuple(float(f) for f in hourly)
            if len(hourly) != 24 or min(hourly) <= 0:
                raise EvsumoError("speed factor profile needs 24 factors > 0 (hours 0-23), "
                                  f"got {len(hourly)}")
        self.hourly = hourly
        self.start_s = float(start_hour) * 3600.0
        self._applied: float | None = None
        #: SUMO options and curb time of trip legs this profile assumes: none.
        self.sumo_args: tuple[str, ...] = ()
        self.curb_s = 0.0

    @property
    def active(self) -> bool:
        """True when a profile is set."""
        return self.hourly is not None

    def factor_at(self, sumo_time_s: float) -> float:
        """The mean speed factor at SUMO time ``sumo_time_s``."""
        if self.hourly is None:
            return 1.0
        return self.hourly[int((self.start_s + sumo_time_s) // 3600) % 24]

    def edge_factors(self, edge_ids: Sequence[str], sumo_time_s: float) -> float:
        """The factor of every edge at ``sumo_time_s``: the same for all, the hour's."""
        return self.factor_at(sumo_time_s)

    def apply(self, sumo, sumo_time_s: float, types: Sequence[str]) -> None:
        """Set ``types``' speed factor through ``sumo`` (libsumo/traci) if the hour's differs."""
        if self.hourly is None:
            return
        factor = self.factor_at(sumo_time_s)
        if factor != self._applied:
            for type_id in types:
                sumo.vehicletype.setSpeedFactor(type_id, factor)
            self._applied = factor


class EdgeSpeedFactors:
    """Sets every edge's maximum speed to its network speed × the hour's × its cell's factor.

    Same interface as :class:`HourlySpeedFactor` (``active``, ``factor_at``, ``apply``), so
    ``SumoTravel`` applies either; the vehicle types' mean speed factor is set to 1. The network
    speeds are read from SUMO at the first ``apply`` (lane 0 of every non-internal edge).
    """

    def __init__(self, edge_cell: Mapping[str, int], base: Sequence[float],
                 cell_factor: Sequence[Sequence[float]], hour_group: Sequence[int],
                 start_hour: float = 0.0, *, sumo_args: Sequence[str] = (),
                 curb_s: float = 0.0):
        """``edge_cell``: edge id -> row of ``cell_factor`` (other edges: cell factor 1);
        ``base``: 24 factors, local hours 0-23; ``cell_factor[c][g]``: factor of cell ``c`` in
        hour group ``g``; ``hour_group``: the group of each local hour (24 values); SUMO time
        0 is local hour ``start_hour``; ``sumo_args``: SUMO options the factors were fitted
        with; ``curb_s``: seconds added to every trip leg."""
        base = tuple(float(f) for f in base)
        groups = tuple(int(g) for g in hour_group)
        if len(base) != 24 or min(base) <= 0 or len(groups) != 24 or min(groups) < 0:
            raise EvsumoError("edge speed factors need 24 hourly factors > 0 and 24 hour groups")
        table = [tuple(float(f) for f in row) for row in cell_factor]
        n_groups = max(groups) + 1
        if any(len(row) != n_groups or min(row) <= 0 for row in table):
            raise EvsumoError(f"edge speed factors: every cell needs {n_groups} factors > 0 "
                              "(one per hour group)")
        if any(not 0 <= c < len(table) for c in edge_cell.values()):
            raise EvsumoError(f"edge speed factors: an edge's cell is outside 0-{len(table) - 1}")
        if not 0.0 <= curb_s < 3600.0:
            raise EvsumoError(f"edge speed factors: curb time must be 0-3600 s, got {curb_s}")
        self.sumo_args = tuple(str(a) for a in sumo_args)
        self.curb_s = float(curb_s)
        self.edge_cell = dict(edge_cell)
        self.base, self.hour_group, self.table = base, groups, table
        self.start_s = float(start_hour) * 3600.0
        self._edges: list[str] = []
        self._free: list[float] = []
        self._cells: list[int] = []
        self._applied: list[float] = []
        self._hour: int | None = None
        self._ids: Sequence[str] | None = None  # edge_factors' last edges, their cells,
        self._id_cells: list[int] = []               # and their factors in one hour
        self._factors_hour: int | None = None
        self._factors = np.ones(0)

    @classmethod
    def from_profile(cls, profile, start_hour: float = 0.0) -> EdgeSpeedFactors:
        """From a :class:`~evsumo.network.traffic.SpatialProfile`."""
        return cls(profile.edge_cell, profile.base, profile.cell_factor, profile.hour_group,
                   start_hour, sumo_args=profile.sumo_args, curb_s=profile.curb_s)

    @property
    def active(self) -> bool:
        """Always: a spatial profile is set."""
        return True

    def _local_hour(self, sumo_time_s: float) -> int:
        return int((self.start_s + sumo_time_s) // 3600) % 24

    def factor_at(self, sumo_time_s: float) -> float:
        """The hour's factor (before the cells' factors) at SUMO time ``sumo_time_s``."""
        return self.base[self._local_hour(sumo_time_s)]

    def edge_factors(self, edge_ids: Sequence[str], sumo_time_s: float) -> np.ndarray:
        """The total factor of each of ``edge_ids`` at ``sumo_time_s`` (for routing weights);
        kept for the next call with the same ``edge_ids`` object in the same hour."""
        hour = self._local_hour(sumo_time_s)
        if self._ids is not edge_ids:
            self._ids, self._id_cells = edge_ids, [self.edge_cell.get(e, -1) for e in edge_ids]
            self._factors_hour = None
        if self._factors_hour != hour:
            base, group = self.base[hour], self.hour_group[hour]
            self._factors = np.array([base * (self.table[c][group] if c >= 0 else 1.0)
                                      for c in self._id_cells])
            self._factors_hour = hour
        return self._factors

    def apply(self, sumo, sumo_time_s: float, types: Sequence[str]) -> None:
        """Set the edges' maximum speeds through ``sumo`` when the local hour changes (only the
        edges whose speed changes); the first call also sets ``types``' speed factor to 1."""
        hour = self._local_hour(sumo_time_s)
        if hour == self._hour:
            return
        if self._hour is None:
            for type_id in types:
                sumo.vehicletype.setSpeedFactor(type_id, 1.0)
            self._edges = [e for e in sumo.edge.getIDList() if not e.startswith(":")]
            self._free = [sumo.lane.getMaxSpeed(f"{e}_0") for e in self._edges]
            self._cells = [self.edge_cell.get(e, -1) for e in self._edges]
            self._applied = [math.nan] * len(self._edges)
        base, group = self.base[hour], self.hour_group[hour]
        speeds = [v * base * (self.table[c][group] if c >= 0 else 1.0)
                  for v, c in zip(self._free, self._cells, strict=True)]
        for edge, old, new in zip(self._edges, self._applied, speeds, strict=True):
            if new != old:
                sumo.edge.setMaxSpeed(edge, new)
        self._applied, self._hour = speeds, hour
