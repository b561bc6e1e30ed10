"""Scenario overrides from command-line flags, shared by ``run``, ``compare`` and ``batch``."""

from __future__ import annotations

import json

from evsumo.paths import command_line_input
from evsumo.plugins import is_plugin_file


def add_plugin_option(parser) -> None:
    """``--plugin FILE_OR_MODULE`` (repeatable)."""
    parser.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                        help="a Python file (.py) or module that registers user policies "
                        "(repeatable), in addition to the scenario's `plugins`")


def plugin_paths(args) -> list[str]:
    """The ``--plugin`` values, files made absolute (found from the current folder, then
    ``$EVSUMO_DATA``), so worker processes started elsewhere load the same files."""
    return [str(command_line_input(p, f"plugin {p}").absolute()) if is_plugin_file(p) else p
            for p in getattr(args, "plugin", None) or []]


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
    if flag("no_progress") or flag("quiet"):
        out.append("output.progress=false")
    plugins = plugin_paths(args)
    if plugins:
        out.append(f"plugins={json.dumps(plugins)}")
    if flag("no_plots"):
        out.append("output.plots=false")
    return out + list(flag("set") or [])
