"""Write a file under a temporary name and rename it into place: no half-written file is ever
found under its final name (disk full, an interrupt, a crash leave only the temporary one,
which is removed when the write fails)."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from evsumo.errors import EvsumoError

#: marks the temporary names, which keep the final suffix (matplotlib picks the format by it)
PART_MARK = ".evsumo-part-"


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to, renamed to ``path`` when the block succeeds.

    An :class:`OSError` (disk full, permission) becomes an :class:`EvsumoError` naming ``path``;
    on any failure the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    part = path.with_name(f".{path.stem}{PART_MARK}{secrets.token_hex(4)}{path.suffix}")
    try:
        yield part
        os.replace(part, path)
    except OSError as exc:
        part.unlink(missing_ok=True)
        raise EvsumoError(f"cannot write {path}: {exc.strerror or exc}") from exc
    except BaseException:
        part.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """``path.write_text(text)``, atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as part:
        part.write_text(text)
