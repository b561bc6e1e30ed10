"""`evsumo batch PATH...`: many scenarios or a parameter grid, headless, in parallel, resumable."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from evsumo.cli.overrides import add_plugin_option, plugin_paths
from evsumo.cli.verbosity import note_printer

BATCH_EPILOG = """\
PATH is a scenario file, a folder (every *.toml under it), or a grid file:
  [batch]
  base = "../quick.toml"                 # relative to the grid file
  seeds = [1, 2, 3]
  [batch.grid]
  "matching.d" = [1, 1.1, 3]             # runs = cartesian product of the lists x seeds
  [batch.set]
  duration_h = 1.0                       # fixed overrides for every run
Each run writes OUT/<run name>/. A run is not repeated once finished (kpis.json complete and a
`done` marker whose fingerprint matches: scenario, overrides and the content of every file the
run reads); killed or failed runs, and runs whose inputs changed, are run again by the next
call. A failed run is recorded (OUT/<run>/error.txt, status "failed") and the others go on; the
exit code is then 1.
Summary: OUT/runs.csv|parquet (one row per run), OUT/summary.csv|parquet|md (mean ± std over
seeds). See docs/batch.md.
"""


def register(subparsers) -> None:
    """Add ``batch`` to the evsumo command line."""
    p = subparsers.add_parser(
        "batch", help="run many scenarios or a parameter grid in parallel (resumable)",
        description="Run every scenario under PATH (or a grid file's expansion) headless in "
        "parallel processes, then write and print the summary table.", epilog=BATCH_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="+", metavar="PATH", help="scenario file, folder or grid file")
    p.add_argument("--jobs", "-j", type=int,
                   help="runs at a time (default: the CPU count locally, the cluster's with Ray)")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local processes (default) or Ray tasks (pip install 'evsumo[ray]')")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="Ray cluster: 'auto' (this node's), HOST:PORT (the head's `ray start "
                   "--head --port`), or ray://HOST:10001 (Ray Client); default: start a local "
                   "Ray instance")
    p.add_argument("--out", type=Path,
                   help="batch folder (default: runs/batch-<first PATH's name>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key in every run (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="skip each run's PNG plots")
    add_plugin_option(p)
    p.add_argument("--dry-run", action="store_true",
                   help="list the runs and whether they are finished; run nothing")
    p.set_defaults(func=cmd_batch)


def _default_out(first: str) -> Path:
    path = Path(first)
    return Path("runs") / f"batch-{path.stem if path.is_file() else path.resolve().name}"


def cmd_batch(args) -> int:
    """Plan, run the unfinished runs, write and print the summary; 1 if any run failed."""
    from evsumo.batch.plan import plan_batch
    from evsumo.batch.runner import finished, run_batch
    from evsumo.batch.summary import write_summary
    from evsumo.errors import EvsumoError
    from evsumo.output.run_folder import check_output_dir

    if args.ray_address and args.executor != "ray":
        raise EvsumoError("--ray-address needs --executor ray")
    plugins = plugin_paths(args)  # a worker loads them with the scenario's own `plugins`
    overrides = (tuple(args.set) + (("output.plots=false",) if args.no_plots else ())
                 + ((f"plugins={json.dumps(plugins)}",) if plugins else ()))
    runs = plan_batch(args.paths, overrides)
    out = args.out or _default_out(args.paths[0])
    if args.dry_run:
        hashes: dict = {}
        for spec in runs:
            state = "finished" if finished(spec, out / spec.name, hashes) else "to run"
            print(f"{spec.name}  {state}  {' '.join(spec.overrides)}")
        print(f"{len(runs)} runs, batch folder {out}")
        return 0
    check_output_dir(out)
    jobs = args.jobs if args.jobs is not None else (
        None if args.executor == "ray" else os.cpu_count() or 1)
    note = note_printer(args)
    if note is not None:
        note(f"batch: {len(runs)} run{'' if len(runs) == 1 else 's'} into {out} "
             f"({args.executor}, {jobs or 'cluster'} at a time)")
    outcomes = run_batch(runs, out, jobs=jobs, executor=args.executor,
                         ray_address=args.ray_address, progress=note)
    print(write_summary(out, runs, outcomes))
    failed = sum(o.status != "ok" for o in outcomes)
    print(f"summary: {out / 'summary.md'} ({len(runs) - failed} ok, {failed} failed)")
    return 1 if failed else 0
