"""Running a batch's runs as Ray tasks, on a local Ray instance or a cluster (``evsumo[ray]``).

Each run is one task with ``num_cpus=1`` in a fresh worker process (``max_calls=1``: libsumo holds
one simulation per process). The worker writes the run folder itself, so on a cluster the batch
folder must be on storage every node sees (a shared filesystem); the outcome (status, KPIs) comes
back to the driver, which writes the summary. Ray's usage statistics (sent to the Ray project
over the internet) are off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise.
"""

from __future__ import annotations

import os
import time

from evsumo.batch.runner import Report, Task, died, execute
from evsumo.errors import EvsumoError


def _ray():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise EvsumoError("--executor ray needs Ray, which is not installed: "
                          "pip install 'evsumo[ray]'") from None
    return ray


def run_ray(tasks: list[Task], jobs: int | None, report: Report,
            address: str | None = None) -> None:
    """Run ``tasks`` as Ray tasks, at most ``jobs`` at a time (None: as the cluster allows).

    ``address``: None starts a local Ray instance; ``auto`` joins the one running on this node;
    ``HOST:PORT`` joins the cluster whose head listens there (``ray start --head --port``), from a
    machine of that cluster; ``ray://HOST:10001`` connects to a cluster's head through Ray Client.
    """
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EvsumoError(f"cannot connect to Ray at {address or 'a new local instance'}: "
                              f"{exc}") from None
    remote = ray.remote(num_cpus=1, max_calls=1)(execute)
    queue = list(reversed(tasks))
    running: dict = {}  # object ref -> (spec, run dir, start time)
    try:
        while queue or running:
            while queue and (jobs is None or len(running) < jobs):
                spec, run_dir = queue.pop()
                running[remote.remote(spec, run_dir)] = (spec, run_dir, time.perf_counter())
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                spec, run_dir, started = running.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    outcome = died(spec, run_dir, time.perf_counter() - started,
                                   f"Ray task failed: {' '.join(str(exc).split())[:500]}")
                report(outcome)
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
