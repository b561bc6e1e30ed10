"""Where a batch's runs execute: fresh local processes, or Ray tasks (``evsumo[ray]``).

Both pools take :data:`~evsumo.batch.worker.Task` s and give back
:class:`~evsumo.batch.worker.RunOutcome` s; :func:`evsumo.batch.runner.schedule` is the one loop
that feeds them.

Local: every run gets a fresh worker process (forked from a forkserver that has the engine
imported, so a run starts in milliseconds). A process per run keeps runs independent — libsumo
holds one simulation per process, and a crash inside SUMO (a segfault) ends only that run's
process, which is then recorded as a failed run while the others go on.

Ray: each run is one task with ``num_cpus=1`` in a fresh worker process (``max_calls=1``). The
worker writes the run folder itself, so on a cluster the batch folder must be on storage every
node sees (a shared filesystem); the outcome (status, KPIs) comes back to the driver, which
writes the summary. Ray's usage statistics (sent to the Ray project over the internet) are off
unless ``RAY_USAGE_STATS_ENABLED`` says otherwise.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection, wait
from multiprocessing.context import ForkServerContext, SpawnContext
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any, Protocol

from evsumo.batch.plan import RunSpec
from evsumo.batch.worker import RunOutcome, Task, died, execute, process_main
from evsumo.errors import EvsumoError


class Pool(Protocol):
    """Runs started and not yet reported."""

    def __len__(self) -> int:
        """How many runs are running."""
        ...

    def submit(self, task: Task) -> None:
        """Start one run."""
        ...

    def wait_any(self) -> list[RunOutcome]:
        """Block until at least one run ended; the outcomes of those that did."""
        ...

    def stop(self) -> None:
        """End the runs still running (their outcomes are not reported)."""
        ...


def worker_context() -> ForkServerContext | SpawnContext:
    """forkserver with the engine preloaded where there is one (Linux, macOS), else spawn.

    The preload takes effect only if this process's forkserver is not running yet.
    """
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["evsumo.engine.run", "evsumo.scenario"])
        return ctx
    return multiprocessing.get_context("spawn")


class ProcessPool:
    """One fresh local worker process per run; a worker that dies is a failed run."""

    def __init__(self) -> None:
        self.ctx = worker_context()
        self.running: dict[Connection, tuple[BaseProcess, RunSpec, Path, float]] = {}

    def __len__(self) -> int:
        return len(self.running)

    def submit(self, task: Task) -> None:
        spec, run_dir = task
        recv, send = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=process_main, args=(spec, run_dir, send, dict(os.environ)),
                                name=f"evsumo-batch {spec.name}")
        proc.start()
        send.close()
        self.running[recv] = (proc, spec, run_dir, time.perf_counter())

    def wait_any(self) -> list[RunOutcome]:
        ready = set(wait(list(self.running)))
        outcomes = []
        for conn in [c for c in self.running if c in ready]:
            proc, spec, run_dir, started = self.running.pop(conn)
            try:
                outcome = conn.recv()
            except EOFError:
                outcome = None
            conn.close()
            proc.join()
            if outcome is None:
                outcome = died(spec, run_dir, time.perf_counter() - started,
                               f"worker process died with exit code {proc.exitcode} "
                               "before reporting (a crash, e.g. inside SUMO, or a kill)")
            outcomes.append(outcome)
        return outcomes

    def stop(self) -> None:
        for proc, *_ in self.running.values():
            proc.terminate()
            proc.join()
        self.running.clear()


@contextmanager
def ray_session(address: str | None = None) -> Iterator[Any]:
    """The ``ray`` module, connected; a connection made here is shut down on leaving.

    ``address``: None starts a local Ray instance; ``auto`` joins the one running on this node;
    ``HOST:PORT`` joins the cluster whose head listens there (``ray start --head --port``), from a
    machine of that cluster; ``ray://HOST:10001`` connects to a cluster's head through Ray Client.
    An instance this process already joined is used as it is.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise EvsumoError("--executor ray needs Ray, which is not installed: "
                          "pip install 'evsumo[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EvsumoError(f"cannot connect to Ray at {address or 'a new local instance'}: "
                              f"{exc}") from None
    try:
        yield ray
    finally:
        if started_here:
            ray.shutdown()


class RayPool:
    """One Ray task per run, in a fresh Ray worker process; a failed task is a failed run."""

    def __init__(self, ray: Any):
        self.ray = ray
        self.remote = ray.remote(num_cpus=1, max_calls=1)(execute)
        self.running: dict[Any, tuple[RunSpec, Path, float]] = {}  # object ref -> the run

    def __len__(self) -> int:
        return len(self.running)

    def submit(self, task: Task) -> None:
        spec, run_dir = task
        self.running[self.remote.remote(spec, run_dir)] = (spec, run_dir, time.perf_counter())

    def wait_any(self) -> list[RunOutcome]:
        ready, _ = self.ray.wait(list(self.running), num_returns=1)
        outcomes = []
        for ref in ready:
            spec, run_dir, started = self.running.pop(ref)
            try:
                outcome = self.ray.get(ref)
            except self.ray.exceptions.RayError as exc:
                outcome = died(spec, run_dir, time.perf_counter() - started,
                               f"Ray task failed: {' '.join(str(exc).split())[:500]}")
            outcomes.append(outcome)
        return outcomes

    def stop(self) -> None:
        for ref in self.running:
            self.ray.cancel(ref, force=True)
        self.running.clear()
