"""The Python API, for notebooks and scripts: run, compare and batch without the command line.

::

    import evsumo

    result = evsumo.run("scenario.toml", overrides={"duration_h": 1}, out="runs/x")
    result.kpis["service_level"], result.dir, result.trips.head()

Every function is a thin layer over what the commands use (:func:`evsumo.engine.run.run_scenario`),
so a run made here is the run ``evsumo run`` makes; ``evsumo.compare(...)`` and
``evsumo.batch(...)`` live beside their commands (:mod:`evsumo.compare.api`,
:mod:`evsumo.batch.api`). ``overrides`` are a mapping ``{"section.key": value}`` or the command
line's ``"section.key=VALUE"`` strings. Nothing here is imported by ``import evsumo`` until first
used (``evsumo/__init__.py`` loads it on demand).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from evsumo.errors import EvsumoError
from evsumo.scenario.overrides import Overrides, override_list

if TYPE_CHECKING:

    from evsumo.engine.run import RunResult
    from evsumo.scenario.model import Scenario

def load_scenario(scenario: str | Path | Scenario | None = None,
                  overrides: Overrides = None) -> Scenario:
    """The validated scenario of a TOML file (None: the defaults), with ``overrides`` applied.

    A :class:`~evsumo.scenario.model.Scenario` is returned as is (``overrides`` then refused).
    """
    from evsumo.scenario.load import load_scenario as load
    from evsumo.scenario.model import Scenario

    if isinstance(scenario, Scenario):
        if overrides:
            raise EvsumoError("overrides apply to a scenario file; this scenario is loaded "
                              "already (pass its path, or load it with the overrides)")
        return scenario
    return load(scenario, override_list(overrides))


def run(scenario: str | Path | Scenario | None = None, overrides: Overrides = None,
        out: str | Path | None = None, *, overwrite: bool = False,
        progress: bool = False) -> RunResult:
    """Simulate a scenario (a path, a loaded scenario, or None for the defaults) into the run
    folder ``out`` (default: a new one under ``output.dir``), as ``evsumo run`` does.

    Returns the :class:`~evsumo.engine.run.RunResult`: ``.kpis`` (dict), ``.dir`` (the run
    folder) and the tables as DataFrames on demand (``.trips``, ``.legs``, ``.events``,
    ``.charging_sessions``, ``.timeseries``, ``.chargers``, or ``.table(name)``).
    """
    from evsumo.engine.run import run_scenario

    return run_scenario(load_scenario(scenario, overrides), out=out, progress=progress,
                        overwrite=overwrite)


def open_run(run_dir: str | Path) -> RunResult:
    """A finished run folder (one with ``kpis.json``) as a :class:`RunResult`."""
    from evsumo.engine.run import RunResult

    folder = Path(run_dir)
    path = folder / "kpis.json"
    try:
        kpis = json.loads(path.read_text())
    except FileNotFoundError:
        raise EvsumoError(f"{folder}: no kpis.json (not a finished evsumo run)") from None
    except (OSError, ValueError) as exc:
        raise EvsumoError(f"{path}: not readable ({exc})") from None
    return RunResult(folder, kpis, float(kpis.get("wall_s") or 0.0))
