"""Benchmark `evsumo batch`: the same teleport batch with --jobs 1, then --jobs 2 (and Ray).

    PYTHONPATH=. python tools/bench_batch.py [--runs 6] [--hours 6] [--repeat 1] [--ray]

Each run is the quick scenario at the paper's scale (2,101 EVs, 270 chargers, ~75k trips/day of
synthetic demand) for ``--hours`` simulated hours, one seed per run: ~5 s each here. Prints both
wall times and their ratio; the target on a 2-core machine is jobs 2 <= 0.6 x jobs 1. The
ratio only means something on an otherwise idle machine, so the script first times two pure-Python
CPU loops serially and in two processes: that ratio is the best any parallel batch can reach on the
machine at that moment (~0.5 idle, ~1.0 when other jobs take both cores). ``--repeat N`` alternates
jobs 1 and jobs 2 N times and keeps the best of each, which damps other load coming and going.
"""

from __future__ import annotations

import argparse
import multiprocessing
import multiprocessing.forkserver
import os
import sys
import tempfile
import time
from pathlib import Path

from evsumo.batch.plan import plan_batch
from evsumo.batch.pools import worker_context
from evsumo.batch.runner import run_batch

ROOT = Path(__file__).resolve().parents[1]
TARGET = 0.6

GRID = """\
[batch]
base = "{base}"
name = "bench"
seeds = {seeds}

[batch.set]
duration_h = {hours}
"fleet.size" = 2101
"chargers.count" = 270
"demand.rate_per_min" = 52.0
"matching.d" = 10
"output.plots" = false
"""


def _burn(n: int) -> int:
    total = 0
    for i in range(n):
        total += i
    return total


def headroom(n: int = 20_000_000) -> float:
    """Wall time of two CPU-bound loops in two processes over the same two loops in series."""
    started = time.perf_counter()
    _burn(n)
    _burn(n)
    serial = time.perf_counter() - started
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1, 1])  # the workers are up
        started = time.perf_counter()
        pool.map(_burn, [n, n])
        parallel = time.perf_counter() - started
    return parallel / serial


def _timed(grid: Path, out: Path, jobs: int, executor: str = "local") -> float:
    runs = plan_batch([grid])
    started = time.perf_counter()
    outcomes = run_batch(runs, out, jobs=jobs, executor=executor)
    wall = time.perf_counter() - started
    failed = [o for o in outcomes if o.status != "ok"]
    if failed:
        sys.exit(f"{failed[0].name} failed: {failed[0].error}")
    mean = sum(o.wall_s for o in outcomes) / len(outcomes)
    print(f"{executor} --jobs {jobs}: {len(runs)} runs in {wall:.1f} s "
          f"(mean {mean:.1f} s per run)", flush=True)
    return wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=6, help="runs in the batch (default 6)")
    parser.add_argument("--hours", type=float, default=6.0, help="simulated hours per run")
    parser.add_argument("--repeat", type=int, default=1,
                        help="alternate jobs 1 / jobs 2 this many times, keep the best of each")
    parser.add_argument("--ray", action="store_true", help="also time --executor ray --jobs 2")
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; two CPU loops in "
          f"parallel / in series = {headroom():.2f} (the best ratio possible right now)",
          flush=True)
    if worker_context().get_start_method() == "forkserver":
        multiprocessing.forkserver.ensure_running()  # its start-up is not part of jobs 1's time
    with tempfile.TemporaryDirectory(prefix="bench_batch-") as tmp:
        grid = Path(tmp) / "bench.toml"
        grid.write_text(GRID.format(base=ROOT / "scenarios" / "quick.toml", hours=args.hours,
                                    seeds=list(range(1, args.runs + 1))))
        one = two = float("inf")
        for i in range(args.repeat):
            one = min(one, _timed(grid, Path(tmp) / f"jobs1-{i}", 1))
            two = min(two, _timed(grid, Path(tmp) / f"jobs2-{i}", 2))
        ratio = two / one
        verdict = "met" if ratio <= TARGET else "NOT met"
        print(f"jobs 1: {one:.1f} s, jobs 2: {two:.1f} s, ratio jobs2/jobs1 = {ratio:.2f} "
              f"(target <= {TARGET}: {verdict}); load average now {os.getloadavg()[0]:.2f}")
        if args.ray:
            _timed(grid, Path(tmp) / "ray2", 2, executor="ray")
    return 0 if ratio <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
