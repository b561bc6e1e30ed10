"""Teleport against SUMO on the same demand, fleet, chargers, policies and seed.

The package is callable: ``evsumo.compare(...)`` is :func:`evsumo.compare.api.compare`.
"""

import sys
from types import ModuleType

from evsumo.compare.run import CompareResult, run_compare

__all__ = ["CompareResult", "run_compare"]


class _CallablePackage(ModuleType):
    """This package, callable as :func:`evsumo.compare.api.compare`."""

    def __call__(self, *args, **kwargs):
        from evsumo.compare.api import compare

        return compare(*args, **kwargs)


sys.modules[__name__].__class__ = _CallablePackage
