"""Charging policies (paper §5.2): threshold C(t), the alpha rule, and the charger choice."""

from __future__ import annotations

import bisect

import numba
import numpy as np

from evsumo.domain.fleet import Chargers
from evsumo.policies.config import ChargingConfig
from evsumo.policies.protocols import ChargerChoice, Threshold
from evsumo.policies.registry import CHARGER_CHOICES, THRESHOLDS


class _HourOfDay(Threshold):
    """A threshold that follows the hour of day (local) of the simulation time."""

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        start = cfg.start
        self.offset_s = start.hour * 3600 + start.minute * 60 + start.second

    def hour(self, now_s: float) -> float:
        return ((self.offset_s + now_s) % 86400.0) / 3600.0


@THRESHOLDS.register("always")
class AlwaysThreshold(_HourOfDay):
    """Charge idle cars all the time: C(t) = ``always_value`` (0.95)."""

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        super().__init__(cfg, rng)
        self.c = cfg.always_value

    def value(self, now_s: float) -> float:
        return self.c


@THRESHOLDS.register("night")
class NightThreshold(_HourOfDay):
    """Charge primarily at night: ``night_value`` in [night_start_h, night_end_h), else day."""

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        super().__init__(cfg, rng)
        self.cfg = cfg

    def value(self, now_s: float) -> float:
        h, c = self.hour(now_s), self.cfg
        if c.night_start_h > c.night_end_h:
            night = h >= c.night_start_h or h < c.night_end_h
        else:
            night = c.night_start_h <= h < c.night_end_h
        return c.night_value if night else c.day_value


@THRESHOLDS.register("schedule")
class ScheduleThreshold(_HourOfDay):
    """A user schedule: C(t) piecewise constant from each listed hour to the next."""

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        super().__init__(cfg, rng)
        self.hours = [h for h, _ in cfg.schedule]
        self.values = [c for _, c in cfg.schedule]

    def value(self, now_s: float) -> float:
        return self.values[bisect.bisect_right(self.hours, self.hour(now_s)) - 1]


def available_chargers(chargers: Chargers, alpha: float) -> np.ndarray:
    """The alpha rule: a station is available if free posts > alpha × cars driving there."""
    out = np.empty(chargers.size, bool)
    _alpha_rule(chargers.posts, chargers.occupancy, chargers.driving_to, float(alpha), out)
    return out


@numba.njit(cache=True)
def _alpha_rule(posts, occupancy, driving_to, alpha, out):  # pragma: no cover - compiled
    for j in range(posts.size):     # one loop, where numpy made three calls over the stations
        out[j] = posts[j] - occupancy[j] > alpha * driving_to[j]


@CHARGER_CHOICES.register("closest_available")
class ClosestAvailableCharger(ChargerChoice):
    """Each car goes to the nearest available station."""

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        pass

    def choose(self, lat: np.ndarray, lon: np.ndarray, chargers: Chargers,
               available: np.ndarray) -> np.ndarray:
        """Station index per car, or -1 when none is acceptable."""
        return chargers.nearest_available(lat, lon, available)


@CHARGER_CHOICES.register("power_of_d")
class PowerOfDCharger(ChargerChoice):
    """Among the ``charger_d`` nearest stations, the available one with most free posts.

    Ties go to the nearer station; if none of the d is available the car is not sent.
    """

    def __init__(self, cfg: ChargingConfig, rng: np.random.Generator):
        self.d = cfg.charger_d

    def choose(self, lat: np.ndarray, lon: np.ndarray, chargers: Chargers,
               available: np.ndarray) -> np.ndarray:
        idx, _ = chargers.nearest(lat, lon, k=self.d)
        free = (chargers.posts - chargers.occupancy)[idx].astype(float)
        score = np.where(available[idx], free, -np.inf)
        best = np.argmax(score, axis=1)
        choice = idx[np.arange(len(idx)), best]
        return np.where(np.isfinite(score[np.arange(len(idx)), best]), choice, -1)
