"""Running a batch: one process per run, resume from finished run folders, failures recorded.

Every run gets a fresh worker process (forked from a forkserver that has the engine imported, so a
run starts in milliseconds). A process per run keeps runs independent — libsumo holds one
simulation per process, and a crash inside SUMO (a segfault) ends only that run's process, which
is then recorded as a failed run while the others go on.

A run folder is *finished* when it holds ``kpis.json`` with ``partial: false`` and a ``done``
marker whose fingerprint matches the run: the scenario file and overrides, and the content of
every file the run reads (:mod:`evsumo.batch.inputs`). Anything else — no folder, a killed run's
partial folder, an ``error.txt``, an input edited since — is run again.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import wait
from pathlib import Path

from evsumo.batch.inputs import HashCache, input_hashes, with_created
from evsumo.batch.plan import RunSpec, check_run_name
from evsumo.errors import EvsumoError
from evsumo.interrupt import exit_code, sigterm_raises
from evsumo.output.atomic import write_text
from evsumo.output.run_folder import make_dir

DONE = "done"
ERROR = "error.txt"
EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class RunOutcome:
    """How one run ended: ``status`` is ``ok`` or ``failed``; ``reused`` if finished earlier."""

    name: str
    status: str
    wall_s: float
    kpis: dict = field(default_factory=dict)
    error: str = ""
    seed: int | None = None
    reused: bool = False


Task = tuple[RunSpec, Path]
Report = Callable[[RunOutcome], None]


def current_inputs(spec: RunSpec, cache: HashCache | None = None) -> dict | None:
    """The content hashes of the files ``spec``'s run reads now; None if its scenario is bad."""
    from evsumo.scenario import load_scenario

    try:
        return input_hashes(load_scenario(spec.scenario, spec.overrides), cache)
    except EvsumoError:
        return None


def finished(spec: RunSpec, run_dir: Path, cache: HashCache | None = None) -> RunOutcome | None:
    """The outcome of an earlier, complete run of ``spec`` in ``run_dir``, else None.

    ``cache`` keeps file hashes across the calls of one batch (inputs shared by many runs).
    """
    try:
        marker = json.loads((run_dir / DONE).read_text())
        kpis = json.loads((run_dir / "kpis.json").read_text())
    except (OSError, ValueError):
        return None
    if kpis.get("partial", True) or marker.get("spec") != spec.fingerprint():
        return None
    inputs = current_inputs(spec, cache)
    if inputs is None or marker.get("inputs") != inputs:
        return None
    return RunOutcome(spec.name, "ok", float(marker.get("wall_s", kpis.get("wall_s", 0.0))),
                      kpis, seed=marker.get("seed"), reused=True)


def _failure(exc: BaseException) -> str:
    """One line for the summary; the traceback goes to ``error.txt``."""
    text = str(exc) if isinstance(exc, EvsumoError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())


def execute(spec: RunSpec, run_dir: Path) -> RunOutcome:
    """Run ``spec`` into ``run_dir`` in this process; a failure is returned, never raised."""
    from evsumo.engine.run import run_scenario
    from evsumo.scenario import load_scenario

    started = time.perf_counter()
    make_dir(run_dir)
    for stale in (DONE, ERROR):
        (run_dir / stale).unlink(missing_ok=True)
    seed = None
    try:
        scenario = load_scenario(spec.scenario, spec.overrides)
        seed = scenario.seed
        inputs = input_hashes(scenario)  # before the run: an edit while it runs reruns it
        result = run_scenario(scenario, out=run_dir, progress=False, overwrite=True)
        inputs = with_created(inputs)  # files the run itself wrote (a network built, a download)
    except Exception as exc:
        (run_dir / ERROR).write_text(traceback.format_exc())
        return RunOutcome(spec.name, "failed", time.perf_counter() - started, error=_failure(exc),
                          seed=seed)
    wall = time.perf_counter() - started
    write_text(run_dir / DONE, json.dumps({"spec": spec.fingerprint(), "inputs": inputs,
                                           "seed": seed, "wall_s": wall}, indent=2) + "\n")
    return RunOutcome(spec.name, "ok", wall, result.kpis, seed=seed)


def died(spec: RunSpec, run_dir: Path, wall_s: float, why: str) -> RunOutcome:
    """The outcome of a run whose worker ended without reporting (a crash, a kill)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ERROR).write_text(why + "\n")
    return RunOutcome(spec.name, "failed", wall_s, error=why)


def _child(spec: RunSpec, run_dir: Path, conn, environ: dict[str, str]) -> None:
    """A worker: one run; on SIGTERM or Ctrl-C it keeps its partial results and exits quietly."""
    # the forkserver's environment is that of the first batch; a run sees the caller's of now
    os.environ.clear()
    os.environ.update(environ)
    try:
        with sigterm_raises():
            conn.send(execute(spec, run_dir))
    except KeyboardInterrupt as exc:
        sys.exit(exit_code(exc))
    conn.close()


def worker_context():
    """forkserver with the engine preloaded where there is one (Linux, macOS), else spawn.

    The preload takes effect only if this process's forkserver is not running yet.
    """
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["evsumo.engine.run", "evsumo.scenario"])
        return ctx
    return multiprocessing.get_context("spawn")


def run_local(tasks: list[Task], jobs: int, report: Report) -> None:
    """Run ``tasks`` in up to ``jobs`` worker processes at a time, one process per run."""
    ctx = worker_context()
    queue = list(reversed(tasks))
    running: dict = {}  # result pipe -> (process, spec, run dir, start time)
    try:
        while queue or running:
            while queue and len(running) < jobs:
                spec, run_dir = queue.pop()
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(spec, run_dir, send, dict(os.environ)),
                                   name=f"evsumo-batch {spec.name}")
                proc.start()
                send.close()
                running[recv] = (proc, spec, run_dir, time.perf_counter())
            for conn in wait(list(running)):
                proc, spec, run_dir, started = running.pop(conn)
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
                report(outcome)
    finally:
        for proc, *_ in running.values():
            proc.terminate()
            proc.join()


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
        from evsumo.batch.ray_executor import run_ray

        run_ray(todo, jobs, report, ray_address)
    elif todo:
        run_local(todo, min(jobs or os.cpu_count() or 1, len(todo)), report)
    return [outcomes[spec.name] for spec in runs]
