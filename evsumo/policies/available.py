"""First matching decision (paper §5.1.1): which cars count as available for dispatch.

Each filter is an :class:`~evsumo.policies.protocols.AvailableSet`: ``mask(fleet, now_s)`` is a
bool mask over the fleet.
"""

from __future__ import annotations

import numpy as np

from evsumo.domain.fleet import Fleet
from evsumo.domain.states import CarState
from evsumo.policies.config import MatchingConfig
from evsumo.policies.protocols import AvailableSet
from evsumo.policies.registry import AVAILABLE_SETS

IDLE, TO_CHARGER, WAITING, CHARGING = (int(CarState[n]) for n in (
    "IDLE", "DRIVING_TO_CHARGER", "WAITING_FOR_CHARGER", "CHARGING"))


class _StateFilter(AvailableSet):
    """A filter on the car state alone: the cars whose state is one of ``states``."""

    states: frozenset[int] = frozenset()

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        self._admits = np.array([s in self.states for s in range(len(CarState))])

    def mask(self, fleet: Fleet, now_s: float) -> np.ndarray:
        return self._admits[fleet.state]


@AVAILABLE_SETS.register("idle")
class OnlyIdle(_StateFilter):
    """Only idle cars."""

    states = frozenset({IDLE})


@AVAILABLE_SETS.register("idle_charging_waiting")
class IdleChargingWaiting(_StateFilter):
    """Idle, charging and waiting-at-the-charger cars."""

    states = frozenset({IDLE, WAITING, CHARGING})


@AVAILABLE_SETS.register("idle_charging_waiting_driving")
class IdleChargingWaitingDriving(_StateFilter):
    """Idle cars and every car in a charging activity, driving to a charger included."""

    states = frozenset({IDLE, TO_CHARGER, WAITING, CHARGING})


@AVAILABLE_SETS.register("charging_min_time")
class ChargingMinTime(AvailableSet):
    """Idle cars and cars that have been charging for at least ``min_charging_min``."""

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        self.min_s = cfg.min_charging_min * 60.0

    def mask(self, fleet: Fleet, now_s: float) -> np.ndarray:
        long_enough = (fleet.state == CHARGING) & (now_s - fleet.charge_start_s >= self.min_s)
        return (fleet.state == IDLE) | long_enough
