"""What the policies are given of the scenario: small typed configs, built by the engine's set-up.

The policies never see the scenario itself: ``engine/setup.py`` copies the fields below from the
scenario's ``[matching]`` and ``[charging]`` sections (same names, same meaning; see
docs/scenario.md), so the policy layer sits below the scenario layer.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime


@dataclass(frozen=True)
class MatchingConfig:
    """The ``[matching]`` keys that available-set filters and selectors read."""

    d: float
    min_charging_min: float
    adaptive_start_d: int
    adaptive_window: int
    adaptive_threshold: float
    adaptive_high_soc: float
    adaptive_max_d: int


@dataclass(frozen=True)
class ChargingConfig:
    """The ``[charging]`` keys that thresholds and charger choices read, and the run's start
    (C(t) follows the local hour of day)."""

    always_value: float
    day_value: float
    night_value: float
    night_start_h: float
    night_end_h: float
    schedule: tuple[tuple[float, float], ...]
    charger_d: int
    start: datetime
