"""``evsumo.compare(...)``: the compare command from Python (the package is callable)."""

from __future__ import annotations

from pathlib import Path

from evsumo.compare.run import CompareResult, run_compare
from evsumo.scenario.overrides import Overrides, override_list


def compare(scenario: str | Path | None = None, overrides: Overrides = None,
            net: str | None = None, out: str | Path | None = None, *,
            progress: bool = False) -> CompareResult:
    """Run a scenario file in SUMO mode and in teleport mode on the same inputs, as
    ``evsumo compare`` does (``net``: ``sumo.net``).

    Returns the :class:`~evsumo.compare.run.CompareResult`: ``.dir``, ``.kpis`` (``{"sumo":
    ..., "teleport": ...}``), ``.sumo`` and ``.teleport`` (each a :class:`RunResult` with its
    tables) and the comparison tables (``.table(name)``, ``.tables``).
    """
    return run_compare(scenario, override_list(overrides), net=net, out=out, progress=progress)
