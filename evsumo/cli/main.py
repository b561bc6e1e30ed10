"""The ``evsumo`` command line: run, policies, scenario, data, net, batch and compare."""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys

from evsumo.cli.overrides import add_plugin_option, plugin_paths
from evsumo.cli.verbosity import EvsumoParser, terminal_logging
from evsumo.errors import EvsumoError
from evsumo.interrupt import Terminated, exit_code, sigterm_raises
from evsumo.plugins import PLUGIN_FILE_PREFIX


def _cmd_policies(args) -> int:
    """Every registered policy name, its one-line description and the scenario keys it reads."""
    import dataclasses

    from evsumo.plugins import load_plugins
    from evsumo.policies import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS
    from evsumo.scenario.model import SECTIONS

    load_plugins(plugin_paths(args))
    # (scenario key, registry, the scenario section its policies are configured by)
    for key, registry, section in [("matching.available", AVAILABLE_SETS, "matching"),
                                   ("matching.policy", SELECTORS, "matching"),
                                   ("charging.threshold", THRESHOLDS, "charging"),
                                   ("charging.charger_choice", CHARGER_CHOICES, "charging")]:
        fields = {f.name for f in dataclasses.fields(SECTIONS[section])}
        print(f"{key} ({registry.kind}):")
        infos = [registry.describe(name) for name in registry.names()]
        width = max(len(info.name) for info in infos)
        for info in infos:
            origin = "" if info.module.startswith("evsumo.") else f" [{_origin(info.module)}]"
            print(f"  {info.name:{width}}  {info.description or '(no description)'}{origin}")
            reads = [f"{section}.{name}" for name in info.reads if name in fields]
            print(f"  {'':{width}}  parameters: {', '.join(reads) or 'none'}")
    return 0


def _origin(module: str) -> str:
    """Where a plugin's policy comes from: the file of a plugin file, else its module name."""
    if not module.startswith(PLUGIN_FILE_PREFIX):
        return module
    return getattr(sys.modules.get(module), "__file__", None) or module


def _cmd_fields(args) -> int:
    from evsumo.scenario.load import fields_table

    for key, default, doc in fields_table():
        print(f"{key:36} {default:24} {doc}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (sub-commands registered by their modules)."""
    from evsumo import __version__
    from evsumo.cli import batch, compare, data, net, run, view

    parser = EvsumoParser(
        prog="evsumo", description="Electric ride-hailing fleet simulator for New York City "
        "(Zhang & Varma's framework; teleport or SUMO travel).")
    parser.add_argument("--version", action="version", version=f"evsumo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run.register(sub)
    p = sub.add_parser("policies", help="list the registered policies, plugins included",
                       description="Every registered policy name with its one-line "
                       "description and the scenario keys it reads: the built-ins, those of "
                       "installed packages (entry points evsumo.plugins) and --plugin ones.")
    add_plugin_option(p)
    p.set_defaults(func=_cmd_policies)
    p = sub.add_parser("scenario", help="scenario helpers")
    ssub = p.add_subparsers(dest="scenario_command", metavar="SUBCOMMAND", required=True)
    f = ssub.add_parser("fields", help="every scenario key with its default and meaning")
    f.set_defaults(func=_cmd_fields)
    data.register(sub)
    net.register(sub)
    batch.register(sub)
    compare.register(sub)
    view.register(sub)
    return parser


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (``evsumo ... | head``)."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no real stdout
        return False


def main(argv: list[str] | None = None) -> int:
    """Entry point: run a sub-command; bad input is one line on stderr and exit code 2.

    Ctrl-C and SIGTERM end with 130 and 143 (a run keeps its partial results, and the line
    says where); a closed stdout ends quietly with 141 (128 + SIGPIPE), as a shell reports
    a program that SIGPIPE ended.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with sigterm_raises(), terminal_logging(args):
            code = int(args.func(args) or 0)
            sys.stdout.flush()
            return code
    except EvsumoError as exc:
        print(f"evsumo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"evsumo: interrupted ({'SIGTERM' if isinstance(exc, Terminated) else 'Ctrl-C'})"
              + (f"; {exc}" if str(exc) else ""), file=sys.stderr)
        return exit_code(exc)
    except BrokenPipeError:
        if not _stdout_closed():
            raise
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
