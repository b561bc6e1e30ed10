"""Batch runs: scenario files and parameter grids run headless in parallel, resumable."""

from evsumo.batch.plan import RunSpec, plan_batch
from evsumo.batch.runner import run_batch
from evsumo.batch.summary import write_summary
from evsumo.batch.worker import RunOutcome

__all__ = ["RunOutcome", "RunSpec", "plan_batch", "run_batch", "write_summary"]
