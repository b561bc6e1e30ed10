"""Scenario overrides given in Python: a mapping or ``section.key=VALUE`` strings."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import tomli_w

from evsumo.errors import EvsumoError

Overrides = Mapping[str, object] | Iterable[str] | None


def override_list(overrides: Overrides) -> list[str]:
    """``overrides`` as ``section.key=VALUE`` strings (a mapping's values written as TOML)."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        raise EvsumoError(f"overrides: give a mapping or a list of 'key=value' strings, not the "
                          f"string {overrides!r}")
    if isinstance(overrides, Mapping):
        return [f"{key}={_toml(value)}" for key, value in overrides.items()]
    return [str(item) for item in overrides]


def _toml(value: object) -> str:
    """``value`` as an inline TOML value."""
    if isinstance(value, Path):
        value = str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()
