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
"""

from __future__ import annotations

from collections.abc import Sequence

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

    @property
    def active(self) -> bool:
        """True when a profile is set."""
        return self.hourly is not None

    def factor_at(self, sumo_time_s: float) -> float:
        """The mean speed factor at SUMO time ``sumo_time_s``."""
        if self.hourly is None:
            return 1.0
        return self.hourly[int((self.start_s + sumo_time_s) // 3600) % 24]

    def apply(self, sumo, sumo_time_s: float, types: Sequence[str]) -> None:
        """Set ``types``' speed factor through ``sumo`` (libsumo/traci) if the hour's differs."""
        if self.hourly is None:
            return
        factor = self.factor_at(sumo_time_s)
        if factor != self._applied:
            for type_id in types:
                sumo.vehicletype.setSpeedFactor(type_id, factor)
            self._applied = factor
