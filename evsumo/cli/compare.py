"""``evsumo compare``: one scenario in teleport and SUMO mode, side by side."""

from __future__ import annotations

import argparse

from evsumo.cli.overrides import add_plugin_option, scenario_overrides
from evsumo.cli.verbosity import quiet

COMPARE_EPILOG = """\
The SUMO run goes first (it snaps trips and chargers onto the roads); the teleport run replays
its trips, chargers and fleet with the same seed. Folder: sumo/, teleport/, inputs/, the tables
as CSV (kpis_side_by_side, ratio_overall, ratio_by_hour, ratio_by_distance,
pickup_distribution, service_by_hour, error_vs_recorded), leg_pairs.parquet, compare.json, PNGs
and report.html (self-contained). A calibrated traffic profile (speed factor and background
rate per hour, networks/NAME/traffic.toml, `evsumo net calibrate-traffic`) is used when present.
"""


def register(subparsers) -> None:
    """Add ``compare`` to the evsumo command line."""
    p = subparsers.add_parser(
        "compare", help="one scenario in teleport and in SUMO mode, reported side by side",
        description="Run a scenario in SUMO mode and in teleport mode on identical trips, "
        "chargers, fleet, policies and seed; write the tables and an HTML report.",
        epilog=COMPARE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", help="scenario TOML file (default: built-in defaults)")
    p.add_argument("--net", help="SUMO network name or .net.xml path (default: sumo.net)")
    p.add_argument("--sumo-mode", choices=["meso", "micro"], help="SUMO model (default meso)")
    p.add_argument("--seed", type=int, help="random seed")
    p.add_argument("--hours", type=float, help="simulated hours")
    p.add_argument("--fleet-size", type=int, help="number of EVs")
    p.add_argument("--chargers", type=int, help="number of charging stations")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any scenario key (repeatable), as in `evsumo run`")
    p.add_argument("--out", help="folder to write (default: <output.dir>/compare-NAME-TIME)")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bars (shown by default on stderr, as with `run`)")
    add_plugin_option(p)
    p.set_defaults(func=_cmd_compare)


def _cmd_compare(args: argparse.Namespace) -> int:
    from evsumo.compare import run_compare

    result = run_compare(args.scenario, scenario_overrides(args), net=args.net, out=args.out,
                         progress=not (args.no_progress or quiet(args)))
    t = result.tables
    print(f"{result.notes['scenario']}: {result.notes['trips']:,} trips, "
          f"{result.notes['fleet_size']:,} cars, net {result.notes['net']}; traffic: "
          f"{result.notes.get('traffic') or 'no calibrated profile'}")
    kp = t["kpis_side_by_side"][["label", "teleport", "sumo", "sumo_minus_teleport"]]
    print(kp.to_string(index=False, float_format=lambda v: f"{v:,.2f}"))
    print("\nleg time SUMO / teleport:")
    cols = ["legs", "ratio_median", "ratio_of_means", "ratio_p10", "ratio_p90"]
    print(t["ratio_overall"][["legs_of", *cols]].to_string(
        index=False, float_format=lambda v: f"{v:.3f}"))
    if len(t["error_vs_recorded"]):
        source = result.notes.get("demand_source")
        print("\nerror against recorded TLC trips" + ("" if source == "tlc" else
              f" (caveat: demand.source={source}, not real recordings of these trips)") + ":")
        print(t["error_vs_recorded"].to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print(f"\nreport: {result.out_dir / 'report.html'}")
    return 0
