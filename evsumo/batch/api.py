"""``evsumo.batch(...)``: the batch command from Python (the package is callable)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from evsumo.batch.plan import plan_batch
from evsumo.batch.runner import run_batch
from evsumo.batch.summary import write_summary
from evsumo.batch.worker import RunOutcome
from evsumo.scenario.overrides import Overrides, override_list

if TYPE_CHECKING:
    import pandas as pd

    from evsumo.engine.run import RunResult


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
        from evsumo.api import open_run

        return open_run(self.dir / name)


def batch(paths: str | Path | Iterable[str | Path], out: str | Path,
          overrides: Overrides = None, *, jobs: int | None = 1, executor: str = "local",
          ray_address: str | None = None) -> BatchResult:
    """Run scenario files, folders or grid files (``evsumo batch``) into the batch folder
    ``out``, resumably: finished runs with unchanged inputs are not run again.

    ``jobs``: runs at a time (None: one per CPU, or the Ray cluster's). A failed run does not
    stop the others; its outcome says ``failed``. Returns the :class:`BatchResult`.
    """
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    runs = plan_batch(paths, tuple(override_list(overrides)))
    folder = Path(out)
    outcomes = run_batch(runs, folder, jobs=jobs, executor=executor, ray_address=ray_address)
    write_summary(folder, runs, outcomes)
    return BatchResult(folder, outcomes)
