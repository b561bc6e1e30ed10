"""``evsumo run``: simulate one scenario and write its run folder."""

from __future__ import annotations

import argparse

from evsumo.cli.overrides import add_plugin_option, scenario_overrides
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


def register(sub) -> None:
    """Add ``run`` to the evsumo command line."""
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
    add_plugin_option(p)
    p.set_defaults(func=_cmd_run)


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
