"""What reaches the terminal: ``-q/--quiet`` and ``-v/--verbose`` on every command.

Results (tables, the paths written) go to stdout. Notes and progress go to stderr: the library
logs through :mod:`logging` (a logger per module under ``evsumo``) and the command line decides
the level shown: info by default, warnings and errors only with ``-q`` (which also turns
progress bars off), debug with ``-v``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Callable, Iterator


class EvsumoParser(argparse.ArgumentParser):
    """An argument parser whose every (sub-)command accepts ``-q`` and ``-v``.

    Sub-parsers made with ``add_subparsers`` are of this class too; their flags default to
    "not given" so that ``evsumo -q run`` and ``evsumo run -q`` mean the same.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        group = self.add_mutually_exclusive_group()
        group.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                           help="only warnings and errors on stderr; no progress bars")
        group.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                           help="also debug messages on stderr")


def quiet(args: argparse.Namespace) -> bool:
    """Whether ``-q`` was given."""
    return bool(getattr(args, "quiet", False))


def note_printer(args: argparse.Namespace) -> Callable[[str], None] | None:
    """Print a command's progress line on stderr, or None with ``-q``."""
    if quiet(args):
        return None
    return lambda line: print(line, file=sys.stderr, flush=True)


class _StderrHandler(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record comes."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass   # always the current sys.stderr


@contextlib.contextmanager
def terminal_logging(args: argparse.Namespace) -> Iterator[None]:
    """While a command runs: the ``evsumo`` loggers to stderr at the level ``-q``/``-v`` ask
    for (info by default); afterwards as before."""
    level = (logging.WARNING if quiet(args) else
             logging.DEBUG if getattr(args, "verbose", False) else logging.INFO)
    logger = logging.getLogger("evsumo")
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter(
        "%(name)s: %(message)s" if level == logging.DEBUG else "%(message)s"))
    previous = logger.level
    logger.addHandler(handler)
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous)
