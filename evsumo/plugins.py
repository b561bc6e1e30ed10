"""User policies from outside evsumo: plugin files, plugin modules and installed packages.

A plugin is a Python file (a name ending in ``.py`` or holding a ``/``) or an importable module
name; importing it registers its policies with :mod:`evsumo.policies.registry`. Plugins come
from ``--plugin`` on the command line, the scenario key ``plugins = [...]``, and the
``evsumo.plugins`` entry-point group of installed packages (each entry point names a module,
e.g. ``[project.entry-points."evsumo.plugins"] mine = "mypackage.policies"``).

Loading a plugin twice is a no-op (a file is imported once per process under a name derived
from its resolved path), so every scenario load may ask for its plugins again.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import sys
from collections.abc import Iterable
from importlib.metadata import entry_points
from pathlib import Path

from evsumo.errors import EvsumoError

ENTRY_POINT_GROUP = "evsumo.plugins"
#: module names of plugin files start so (then the file's stem and a hash of its resolved path)
PLUGIN_FILE_PREFIX = "evsumo_plugin_"


def is_plugin_file(text: str) -> bool:
    """Whether a plugin is named by a file path rather than a module name."""
    return text.endswith(".py") or "/" in text or "\\" in text


def _failed(what: str, exc: BaseException) -> EvsumoError:
    detail = str(exc) if isinstance(exc, EvsumoError) else f"{type(exc).__name__}: {exc}"
    return EvsumoError(f"plugin {what}: {detail}")


def _load_file(path: Path, what: str) -> None:
    path = path.resolve()
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    name = f"{PLUGIN_FILE_PREFIX}{stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return
    if not path.is_file():
        raise EvsumoError(f"plugin {what}: file not found: {path}")
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise EvsumoError(f"plugin {what}: not a Python file: {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise _failed(what, exc) from None


def _load_module(name: str) -> None:
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (name == exc.name or name.startswith(exc.name + ".")):
            raise EvsumoError(f"plugin {name}: no module named {exc.name!r} (a plugin file needs "
                              "a name ending in .py)") from None
        raise _failed(name, exc) from None
    except Exception as exc:
        raise _failed(name, exc) from None


def load_plugin(plugin: str | Path, base: Path | None = None) -> None:
    """Import one plugin: a file (relative paths against ``base``, default the current
    folder) or a module name. A missing file, an import error or a policy name registered
    twice is an :class:`EvsumoError` naming the plugin."""
    text = str(plugin)
    if is_plugin_file(text):
        path = Path(text).expanduser()
        _load_file(path if path.is_absolute() else (base or Path.cwd()) / path, text)
    else:
        _load_module(text)


@functools.cache
def load_installed() -> None:
    """Import the modules of the ``evsumo.plugins`` entry points of installed packages.

    Once per process, like the imports themselves (scanning the installed packages takes
    ~15 ms, and every scenario load asks); a failure is not remembered and is raised again.
    """
    for point in entry_points(group=ENTRY_POINT_GROUP):
        owner = f" (package {point.dist.name})" if point.dist is not None else ""
        try:
            point.load()
        except Exception as exc:
            raise _failed(f"{point.name} = {point.value!r}{owner}", exc) from None


def load_plugins(plugins: Iterable[str | Path] = (), base: Path | None = None) -> None:
    """The installed plugins, then ``plugins`` in order (see :func:`load_plugin`)."""
    load_installed()
    for plugin in plugins:
        load_plugin(plugin, base)
