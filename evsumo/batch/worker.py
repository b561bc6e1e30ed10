"""One run of a batch: the task, its execution in a worker process, its outcome.

A run folder is *finished* when it holds ``kpis.json`` with ``partial: false`` and a ``done``
marker whose fingerprint matches the run: the scenario file and overrides, and the content of
every file the run reads (:mod:`evsumo.batch.inputs`). Anything else — no folder, a killed run's
partial folder, an ``error.txt``, an input edited since — is run again.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

from evsumo.batch.inputs import HashCache, input_hashes, with_created
from evsumo.batch.plan import RunSpec
from evsumo.errors import EvsumoError
from evsumo.interrupt import exit_code, sigterm_raises
from evsumo.output.atomic import write_text
from evsumo.output.run_folder import make_dir

DONE = "done"
ERROR = "error.txt"

Task = tuple[RunSpec, Path]   # a run and the folder it writes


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

    started, cpu_started = time.perf_counter(), time.process_time()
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
    # CPU seconds of this process (SUMO runs in it through libsumo): the cost under load
    cpu = time.process_time() - cpu_started
    write_text(run_dir / DONE, json.dumps({"spec": spec.fingerprint(), "inputs": inputs,
                                           "seed": seed, "wall_s": wall, "cpu_s": cpu},
                                          indent=2) + "\n")
    return RunOutcome(spec.name, "ok", wall, result.kpis, seed=seed)


def died(spec: RunSpec, run_dir: Path, wall_s: float, why: str) -> RunOutcome:
    """The outcome of a run whose worker ended without reporting (a crash, a kill)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ERROR).write_text(why + "\n")
    return RunOutcome(spec.name, "failed", wall_s, error=why)


def process_main(spec: RunSpec, run_dir: Path, conn: Connection, environ: dict[str, str]) -> None:
    """A worker process: one run, its outcome sent on ``conn``; on SIGTERM or Ctrl-C it keeps
    its partial results and exits quietly."""
    # the forkserver's environment is that of the first batch; a run sees the caller's of now
    os.environ.clear()
    os.environ.update(environ)
    try:
        with sigterm_raises():
            conn.send(execute(spec, run_dir))
    except KeyboardInterrupt as exc:
        sys.exit(exit_code(exc))
    conn.close()
