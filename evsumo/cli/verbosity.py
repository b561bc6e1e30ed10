"""What reaches the terminal: ``-q/--quiet`` and ``-v/--verbose`` on every command.

Results (tables, the paths written) go to stdout. Notes and progress go to stderr: the library
logs through :mod:`logging` (a logger per module under ``evsumo``) and the command line decides
the level shown: info by default, warnings and errors only with ``-q`` (which also turns
progress bars off), debug with ``-v``.
"""

from __future__ import annotations

import argparse
import logging
import sys

HANDLER_NAME = "evsumo-cli"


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


def configure_logging(args: argparse.Namespace) -> None:
    """Send the ``evsumo`` loggers to the current stderr at the level ``-q``/``-v`` ask for."""
    level = (logging.WARNING if quiet(args) else
             logging.DEBUG if getattr(args, "verbose", False) else logging.INFO)
    root = logging.getLogger("evsumo")
    for old in [h for h in root.handlers if h.get_name() == HANDLER_NAME]:
        root.removeHandler(old)
    handler = logging.StreamHandler(sys.stderr)
    handler.set_name(HANDLER_NAME)
    handler.setFormatter(logging.Formatter(
        "%(name)s: %(message)s" if level == logging.DEBUG else "%(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
