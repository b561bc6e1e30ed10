"""Batch runs: scenario files and parameter grids run headless in parallel, resumable.

The package is callable: ``evsumo.batch(...)`` is :func:`evsumo.batch.api.batch`.
"""

import sys
from types import ModuleType

from evsumo.batch.plan import RunSpec, plan_batch
from evsumo.batch.runner import run_batch
from evsumo.batch.summary import write_summary
from evsumo.batch.worker import RunOutcome

__all__ = ["RunOutcome", "RunSpec", "plan_batch", "run_batch", "write_summary"]


class _CallablePackage(ModuleType):
    """This package, callable as :func:`evsumo.batch.api.batch`."""

    def __call__(self, *args, **kwargs):
        from evsumo.batch.api import batch

        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallablePackage
