"""First matching decision (paper §5.1.1): which cars count as available for dispatch.

Each filter is ``f(fleet, now_s, cfg) -> bool mask`` over the fleet.
"""

from __future__ import annotations

import numpy as np

from evsumo.domain.fleet import Fleet
from evsumo.domain.states import CarState
from evsumo.policies.registry import AVAILABLE_SETS
from evsumo.scenario.model import MatchingSection

IDLE, TO_CHARGER, WAITING, CHARGING = (int(CarState[n]) for n in (
    "IDLE", "DRIVING_TO_CHARGER", "WAITING_FOR_CHARGER", "CHARGING"))


@AVAILABLE_SETS.register("idle")
def only_idle(fleet: Fleet, now_s: float, cfg: MatchingSection) -> np.ndarray:
    """Only idle cars."""
    return fleet.state == IDLE


@AVAILABLE_SETS.register("idle_charging_waiting")
def idle_charging_waiting(fleet: Fleet, now_s: float, cfg: MatchingSection) -> np.ndarray:
    """Idle, charging and waiting-at-the-charger cars."""
    return (fleet.state == IDLE) | (fleet.state >= WAITING)


@AVAILABLE_SETS.register("idle_charging_waiting_driving")
def idle_charging_waiting_driving(fleet: Fleet, now_s: float,
                                  cfg: MatchingSection) -> np.ndarray:
    """Idle cars and every car in a charging activity, driving to a charger included."""
    return (fleet.state == IDLE) | (fleet.state >= TO_CHARGER)


@AVAILABLE_SETS.register("charging_min_time")
def charging_min_time(fleet: Fleet, now_s: float, cfg: MatchingSection) -> np.ndarray:
    """Idle cars and cars that have been charging for at least ``min_charging_min``."""
    long_enough = (fleet.state == CHARGING) & (
        now_s - fleet.charge_start_s >= cfg.min_charging_min * 60.0)
    return (fleet.state == IDLE) | long_enough
