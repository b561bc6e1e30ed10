"""Scenario overrides from command-line flags, shared by ``run`` and ``compare``."""

from __future__ import annotations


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
