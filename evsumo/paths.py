"""Where a relative input path points: one rule for every command and every scenario key.

A path given on the command line (an argument, an option, a ``--set KEY=PATH`` value) is relative
to the current folder; a path written in a scenario file is relative to that file's folder. A
relative path not found there is then looked up in the data folder, ``$EVSUMO_DATA``. When it is
found nowhere, the error names every place looked. Output paths (``--out``, ``output.dir``) are
relative to the current folder and are not looked up anywhere else.
"""

from __future__ import annotations

import os
from pathlib import Path

from evsumo.errors import EvsumoError

DATA_ENV = "EVSUMO_DATA"
CACHE_ENV = "EVSUMO_CACHE"


def data_dir() -> Path | None:
    """The data folder, ``$EVSUMO_DATA``, or None when it is not set."""
    root = os.environ.get(DATA_ENV)
    return Path(root).expanduser() if root else None


def cache_dir(kind: str) -> Path:
    """Where evsumo keeps what it builds or downloads of one ``kind`` (``"tlc"``, ``"roads"``,
    ``"zones"``): ``$EVSUMO_CACHE/KIND``, or ``~/.cache/evsumo/KIND``."""
    root = os.environ.get(CACHE_ENV)
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "evsumo") / kind


def places(path: str | Path, base: Path, data: Path | None) -> list[Path]:
    """Where ``path`` is looked for, in order: itself if absolute, else ``base``, then ``data``."""
    p = Path(path).expanduser()
    if p.is_absolute():
        return [p]
    return [base / p] + ([data / p] if data is not None else [])


def locate(path: str | Path, base: Path, data: Path | None) -> Path | None:
    """The first of :func:`places` that exists, or None."""
    return next((p for p in places(path, base, data) if p.exists()), None)


def find_input(path: str | Path, base: Path, data: Path | None, what: str) -> Path:
    """``path`` located by the rule; an :class:`EvsumoError` naming every place looked if absent.

    ``what`` names the path in the message (``"--trips"``, ``"scenario key demand.file"``).
    """
    found = locate(path, base, data)
    if found is not None:
        return found
    looked = places(path, base, data)
    hint = "" if data is not None or Path(path).expanduser().is_absolute() else \
        f"; {DATA_ENV} is not set, so the data folder was not searched"
    raise EvsumoError(f"{what}: {str(path)!r} not found (looked in: "
                      f"{', '.join(str(p) for p in looked)}){hint}")


def command_line_input(path: str | Path, what: str) -> Path:
    """A path given on the command line: the current folder, then ``$EVSUMO_DATA``."""
    return find_input(path, Path.cwd(), data_dir(), what)
