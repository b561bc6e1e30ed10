"""Running a batch: resume from finished run folders, one scheduler loop over a pool of workers.

The runs already finished (:func:`evsumo.batch.worker.finished`) are reported at once; the others
go to a pool (:mod:`evsumo.batch.pools`: local processes or Ray tasks), at most ``jobs`` at a
time, and each outcome is reported as it arrives.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from evsumo.batch.inputs import HashCache
from evsumo.batch.plan import RunSpec, check_run_name
from evsumo.batch.pools import Pool, ProcessPool, RayPool, ray_session
from evsumo.batch.worker import RunOutcome, Task, finished
from evsumo.errors import EvsumoError
from evsumo.output.run_folder import make_dir

EXECUTORS = ("local", "ray")

Report = Callable[[RunOutcome], None]


def schedule(tasks: list[Task], pool: Pool, jobs: int | None, report: Report) -> None:
    """Run ``tasks`` in plan order on ``pool``, at most ``jobs`` at a time (None: no limit, as
    many as the pool takes), reporting each outcome; runs still running on an error are ended."""
    queue = list(reversed(tasks))
    try:
        while queue or len(pool):
            while queue and (jobs is None or len(pool) < jobs):
                pool.submit(queue.pop())
            for outcome in pool.wait_any():
                report(outcome)
    finally:
        pool.stop()


def run_batch(runs: list[RunSpec], out_dir: Path, jobs: int | None = 1, executor: str = "local",
              ray_address: str | None = None,
              progress: Callable[[str], None] | None = None) -> list[RunOutcome]:
    """Run every unfinished run of ``runs`` under ``out_dir/<name>``; outcomes in plan order.

    ``jobs``: runs at a time (None: one per CPU locally, as many as the cluster takes with Ray).
    ``progress`` gets one line per run as it finishes (finished earlier ones first).
    """
    if executor not in EXECUTORS:
        raise EvsumoError(f"unknown executor {executor!r} (one of {', '.join(EXECUTORS)})")
    if jobs is not None and jobs < 1:
        raise EvsumoError(f"--jobs must be >= 1 (got {jobs})")
    make_dir(out_dir)
    outcomes: dict[str, RunOutcome] = {}
    width = len(str(len(runs)))

    def report(outcome: RunOutcome) -> None:
        outcomes[outcome.name] = outcome
        if progress is not None:
            how = ("done earlier" if outcome.reused else outcome.status)
            line = (f"[{len(outcomes):>{width}}/{len(runs)}] {outcome.name}  {how}  "
                    f"{outcome.wall_s:.1f} s")
            progress(line + (f": {outcome.error}" if outcome.error else ""))

    todo: list[Task] = []
    hashes: HashCache = {}
    for spec in runs:
        run_dir = out_dir / check_run_name(spec.name, out_dir)
        earlier = finished(spec, run_dir, hashes)
        if earlier is not None:
            report(earlier)
        else:
            todo.append((spec, run_dir))
    if todo and executor == "ray":
        with ray_session(ray_address) as ray:
            schedule(todo, RayPool(ray), jobs, report)
    elif todo:
        schedule(todo, ProcessPool(), min(jobs or os.cpu_count() or 1, len(todo)), report)
    return [outcomes[spec.name] for spec in runs]
