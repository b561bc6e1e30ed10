"""evsumo: an electric ride-hailing fleet simulator (Zhang & Varma) with SUMO co-simulation.

The Python API (:mod:`evsumo.api`) is loaded on first use, so ``import evsumo`` stays cheap:
``evsumo.run``, ``evsumo.load_scenario``, ``evsumo.open_run``, ``evsumo.compare`` and
``evsumo.batch`` (the last two are also the packages of those commands, made callable).
"""

from evsumo.version import __version__

__all__ = ["__version__"]

_API = ("run", "load_scenario", "open_run")
_CALLABLE_PACKAGES = ("compare", "batch")


def __getattr__(name: str):
    if name in _API:
        from evsumo import api

        return getattr(api, name)
    if name in _CALLABLE_PACKAGES:
        import importlib

        return importlib.import_module(f"evsumo.{name}")
    raise AttributeError(f"module 'evsumo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API, *_CALLABLE_PACKAGES})
