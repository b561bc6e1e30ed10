"""Name → policy registries: the extension point for user policies.

The registries are the one deliberately shared, import-time-filled table in evsumo: a
policy is registered once (by the module defining it) and instantiated per simulation, so
no run state ever lives here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from evsumo.errors import EvsumoError
from evsumo.policies.protocols import (
    AvailableSetFactory,
    ChargerChoiceFactory,
    SelectorFactory,
    ThresholdFactory,
)

Factory = TypeVar("Factory", bound=Callable)


class Registry(Generic[Factory]):
    """A named table of policy factories (each ``factory(cfg, rng)``, see policies/protocols.py)."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, Factory] = {}

    def register(self, name: str) -> Callable[[Factory], Factory]:
        """Decorator: register ``obj`` under ``name`` (re-registering a name is an error)."""
        def decorate(obj: Factory) -> Factory:
            if name in self._items and self._items[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self._items[name] = obj
            return obj
        return decorate

    def get(self, name: str) -> Factory:
        """The factory registered as ``name``, or a clear error listing the known names."""
        try:
            return self._items[name]
        except KeyError:
            raise EvsumoError(f"unknown {self.kind} {name!r} (known: "
                              f"{', '.join(sorted(self._items))})") from None

    def names(self) -> list[str]:
        """Registered names, sorted."""
        return sorted(self._items)


AVAILABLE_SETS: Registry[AvailableSetFactory] = Registry("available-set filter")
SELECTORS: Registry[SelectorFactory] = Registry("matching policy")
THRESHOLDS: Registry[ThresholdFactory] = Registry("charging threshold")
CHARGER_CHOICES: Registry[ChargerChoiceFactory] = Registry("charger choice")
