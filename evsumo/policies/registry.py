"""Name → policy registries: the extension point for user policies.

The registries are the one deliberately shared, import-time-filled table in evsumo: a
policy is registered once (by the module defining it) and instantiated per simulation, so
no run state ever lives here.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from collections.abc import Callable, Iterable
from typing import NamedTuple

from evsumo.errors import EvsumoError


class PolicyInfo(NamedTuple):
    """What ``evsumo policies`` shows of a registered policy."""

    name: str
    description: str   # the first line of its docstring
    reads: tuple[str, ...]  # config attributes it reads (declared, or found in its source)
    module: str   # the module that defines it


class Registry:
    """A named table of policy factories."""

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, Callable] = {}
        self._params: dict[str, tuple[str, ...]] = {}

    def register(self, name: str, params: Iterable[str] | None = None) -> Callable:
        """Decorator: register ``obj`` under ``name`` (re-registering a name is an error).

        ``params``: the config attributes the policy reads, for ``evsumo policies``; by default
        they are found in its source (attributes read on anything but ``self``).
        """
        def decorate(obj):
            if name in self._items and self._items[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} is already registered (by "
                                 f"{self._items[name].__module__})")
            self._items[name] = obj
            if params is not None:
                self._params[name] = tuple(params)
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

    def describe(self, name: str) -> PolicyInfo:
        """The description and the config attributes read of the policy ``name``."""
        obj = self.get(name)
        doc = inspect.getdoc(obj) or ""
        reads = self._params.get(name)
        return PolicyInfo(name, doc.strip().splitlines()[0] if doc.strip() else "",
                          reads if reads is not None else attributes_read(obj),
                          getattr(obj, "__module__", ""))


def attributes_read(obj: Callable) -> tuple[str, ...]:
    """Attribute names that the source of ``obj`` reads on anything but ``self``, sorted.

    For a policy these include the config fields it uses (``cfg.d``, ``self.cfg.alpha``);
    callers keep the names that are fields of the policy's scenario section. Empty when the
    source is not available.
    """
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(obj)))
    except (OSError, TypeError, SyntaxError):
        return ()
    return tuple(sorted({
        node.attr for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load)
        and not (isinstance(node.value, ast.Name) and node.value.id == "self")}))


AVAILABLE_SETS = Registry("available-set filter")
SELECTORS = Registry("matching policy")
THRESHOLDS = Registry("charging threshold")
CHARGER_CHOICES = Registry("charger choice")
