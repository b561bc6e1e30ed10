"""Matching and charging policies, registered by name (paper §5).

Importing this package registers the built-in policies; a user adds one with the
``register`` decorator of the matching registry, implementing the kind's protocol
(policies/protocols.py), e.g.::

    from evsumo.policies.protocols import Selector
    from evsumo.policies.registry import SELECTORS

    @SELECTORS.register("random_nearby")
    class RandomNearby(Selector):
        def __init__(self, cfg, rng): ...
        def select(self, cand): ...
"""

from evsumo.policies import available, charging, matching  # noqa: F401 - registers built-ins
from evsumo.policies.registry import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS

__all__ = ["AVAILABLE_SETS", "CHARGER_CHOICES", "SELECTORS", "THRESHOLDS"]
