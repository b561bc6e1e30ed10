"""Name → policy registries: the extension point for user policies.

The registries are the one deliberately shared, import-time-filled table in evsumo: a
policy is registered once (by the module defining it) and instantiated per simulation, so
no run state ever lives here.
"""

from __future__ import annotations

from collections.abc import Callable

from evsumo.errors import EvsumoError


class Registry:
    """A named table of policy factories, each ``factory(cfg, rng)`` (policies/protocols.py)."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, Callable] = {}

    def register(self, name: str) -> Callable:
        """Decorator: register ``obj`` under ``name`` (re-registering a name is an error)."""
        def decorate(obj):
            if name in self._items and self._items[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self._items[name] = obj
            return obj
        return decorate

    def get(self, name: str) -> Callable:
        """The factory registered as ``name``, or a clear error listing the known names."""
        try:
            return self._items[name]
        except KeyError:
            raise EvsumoError(f"unknown {self.kind} {name!r} (known: "
                              f"{', '.join(sorted(self._items))})") from None

    def names(self) -> list[str]:
        """Registered names, sorted."""
        return sorted(self._items)


AVAILABLE_SETS = Registry("available-set filter")
SELECTORS = Registry("matching policy")
THRESHOLDS = Registry("charging threshold")
CHARGER_CHOICES = Registry("charger choice")
