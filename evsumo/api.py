"""The Python API, for notebooks and scripts: run, compare and batch without the command line.

::

    import evsumo

    result = evsumo.run("scenario.toml", overrides={"duration_h": 1}, out="runs/x")
    result.kpis["service_level"], result.dir, result.trips.head()

Every function is a thin layer over what the commands use (:func:`evsumo.engine.run.run_scenario`,
:func:`evsumo.compare.run_compare`, :func:`evsumo.batch.run_batch`), so a run made here is the
run ``evsumo run`` makes. ``overrides`` are a mapping ``{"section.key": value}`` or the command
line's ``"section.key=VALUE"`` strings. Nothing here is imported by ``import evsumo`` until first
used (``evsumo/__init__.py`` loads it on demand).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import tomli_w

from evsumo.errors import EvsumoError

if TYPE_CHECKING:
    import pandas as pd

    from evsumo.batch.runner import RunOutcome
    from evsumo.compare.run import CompareResult
    from evsumo.engine.run import RunResult
    from evsumo.scenario.model import Scenario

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


def compare(scenario: str | Path | None = None, overrides: Overrides = None,
            net: str | None = None, out: str | Path | None = None, *,
            progress: bool = False) -> CompareResult:
    """Run a scenario file in SUMO mode and in teleport mode on the same inputs, as
    ``evsumo compare`` does (``net``: ``sumo.net``).

    Returns the :class:`~evsumo.compare.run.CompareResult`: ``.dir``, ``.kpis`` (``{"sumo":
    ..., "teleport": ...}``), ``.sumo`` and ``.teleport`` (each a :class:`RunResult` with its
    tables) and the comparison tables (``.table(name)``, ``.tables``).
    """
    from evsumo.compare.run import run_compare

    return run_compare(scenario, override_list(overrides), net=net, out=out, progress=progress)


@dataclass(frozen=True)
class BatchResult:
    """A batch folder: every run's outcome, the summary tables, and each run by name."""

    dir: Path
    outcomes: list[RunOutcome]

    @property
    def runs(self) -> pd.DataFrame:
        """One row per run: its name, status, parameters and KPIs (``runs.parquet``)."""
        import pandas as pd

        return pd.read_parquet(self.dir / "runs.parquet")

    @property
    def summary(self) -> pd.DataFrame:
        """Mean and standard deviation over seeds per group of runs (``summary.parquet``)."""
        import pandas as pd

        return pd.read_parquet(self.dir / "summary.parquet")

    def run(self, name: str) -> RunResult:
        """The finished run ``name`` of the batch."""
        return open_run(self.dir / name)


def batch(paths: str | Path | Iterable[str | Path], out: str | Path,
          overrides: Overrides = None, *, jobs: int | None = 1, executor: str = "local",
          ray_address: str | None = None) -> BatchResult:
    """Run scenario files, folders or grid files (``evsumo batch``) into the batch folder
    ``out``, resumably: finished runs with unchanged inputs are not run again.

    ``jobs``: runs at a time (None: one per CPU, or the Ray cluster's). A failed run does not
    stop the others; its outcome says ``failed``. Returns the :class:`BatchResult`.
    """
    from evsumo.batch.plan import plan_batch
    from evsumo.batch.runner import run_batch
    from evsumo.batch.summary import write_summary

    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    runs = plan_batch(paths, tuple(override_list(overrides)))
    folder = Path(out)
    outcomes = run_batch(runs, folder, jobs=jobs, executor=executor, ray_address=ray_address)
    write_summary(folder, runs, outcomes)
    return BatchResult(folder, outcomes)
