"""The ``evsumo`` command line: run, policies, scenario, data, net, batch and compare."""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys

from evsumo.errors import EvsumoError
from evsumo.interrupt import Terminated, exit_code, sigterm_raises
from evsumo.output.manifest import MANIFEST, help_text

RUN_EPILOG = """\
Every scenario key can be overridden with --set KEY=VALUE (TOML value), e.g.
  --set fleet.size=500 --set matching.policy=closest_available --set charging.alpha=0.5
`evsumo scenario fields` lists every key with its default and meaning.

{files}

An interrupted run (Ctrl-C: exit 130, SIGTERM: exit 143) or a failed one keeps what it computed,
with "partial": true and sim_time_s in kpis.json. Output cut short by a closed pipe (| head)
ends quietly with exit 141.
"""


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="simulate one scenario and write a run folder",
                       description="Simulate one scenario: progress over simulated time, then the "
                       "KPI table.", epilog=RUN_EPILOG.format(files=help_text()),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--travel", choices=["teleport", "sumo"],
                   help="travel model (default: the scenario's travel.model)")
    p.add_argument("--net", help="SUMO network name or .net.xml path; implies --travel sumo")
    p.add_argument("--sumo-mode", choices=["meso", "micro"], help="SUMO model (default meso)")
    p.add_argument("--gui", action="store_true", help="run sumo-gui (needs a display)")
    p.add_argument("--sumo-output", help="SUMO outputs to keep, comma-separated (tripinfo,fcd,...)")
    p.add_argument("--seed", type=int, help="random seed")
    p.add_argument("--fleet-size", type=int, help="number of EVs")
    p.add_argument("--chargers", type=int, help="number of charging stations")
    p.add_argument("--hours", type=float, help="simulated hours")
    p.add_argument("--matching", help="matching policy (see `evsumo policies`)")
    p.add_argument("--d", type=float, help="power-of-d: d")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key (repeatable)")
    p.add_argument("--out", help="run folder to write (default: a new one under output.dir); "
                   "refused if it already holds run files, unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out once this one has run (only the files "
                   f"its {MANIFEST} lists are removed; other files are kept)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_cmd_run)


def scenario_overrides(args) -> list[str]:
    """The scenario overrides of the flags a command has, before its ``--set`` ones.

    Shared by ``run`` and ``compare`` so a flag means the same in both; flags a command does
    not define are skipped.
    """
    out = []

    def flag(name):
        return getattr(args, name, None)

    def put(key, value):
        if value is not None:
            out.append(f"{key}={value!r}" if isinstance(value, str) else f"{key}={value}")

    if hasattr(args, "travel"):   # run: --net implies SUMO travel (compare runs both modes)
        put("travel.model", "sumo" if args.net else args.travel)
        put("sumo.net", args.net)
    put("sumo.mode", flag("sumo_mode"))
    if flag("sumo_mode") == "micro":
        put("sumo.step_s", 1.0)
    if flag("gui"):
        out.append("sumo.gui=true")
    if flag("sumo_output"):
        items = [s.strip() for s in args.sumo_output.split(",") if s.strip()]
        out.append("sumo.outputs=[" + ", ".join(f'"{s}"' for s in items) + "]")
    put("seed", flag("seed"))
    put("fleet.size", flag("fleet_size"))
    if flag("fleet_size") is not None:
        out.append("fleet.size_from_demand=false")   # an explicit size wins
    put("chargers.count", flag("chargers"))
    put("duration_h", flag("hours"))
    put("matching.policy", flag("matching"))
    put("matching.d", flag("d"))
    if flag("no_progress"):
        out.append("output.progress=false")
    if flag("no_plots"):
        out.append("output.plots=false")
    return out + list(flag("set") or [])


def _cmd_run(args) -> int:
    from evsumo.engine.run import run_scenario
    from evsumo.output.kpis import format_table
    from evsumo.scenario import load_scenario

    scenario = load_scenario(args.scenario, scenario_overrides(args))
    result = run_scenario(scenario, out=args.out, overwrite=args.overwrite)
    print(f"{scenario.name}: {scenario.travel.model} travel, {result.kpis['requests']:,} "
          f"requests, {result.wall_s:.1f} s wall")
    print(format_table(result.kpis))
    print(f"results: {result.run_dir}")
    return 0


def _cmd_policies(args) -> int:
    from evsumo.policies import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS

    for reg, key in [(AVAILABLE_SETS, "matching.available"), (SELECTORS, "matching.policy"),
                     (THRESHOLDS, "charging.threshold"),
                     (CHARGER_CHOICES, "charging.charger_choice")]:
        print(f"{key}: {', '.join(reg.names())}")
    return 0


def _cmd_fields(args) -> int:
    from evsumo.scenario.load import fields_table

    for key, default, doc in fields_table():
        print(f"{key:36} {default:24} {doc}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (sub-commands registered by their modules)."""
    from evsumo import __version__, cli_batch, cli_compare, cli_data, cli_net

    parser = argparse.ArgumentParser(
        prog="evsumo", description="Electric ride-hailing fleet simulator for New York City "
        "(Zhang & Varma's framework; teleport or SUMO travel).")
    parser.add_argument("--version", action="version", version=f"evsumo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_run(sub)
    p = sub.add_parser("policies", help="list the registered policies")
    p.set_defaults(func=_cmd_policies)
    p = sub.add_parser("scenario", help="scenario helpers")
    ssub = p.add_subparsers(dest="scenario_command", metavar="SUBCOMMAND", required=True)
    f = ssub.add_parser("fields", help="every scenario key with its default and meaning")
    f.set_defaults(func=_cmd_fields)
    cli_data.register(sub)
    cli_net.register(sub)
    cli_batch.register(sub)
    cli_compare.register(sub)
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
        with sigterm_raises():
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
