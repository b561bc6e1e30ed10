"""`evsumo net ...`: build and inspect the SUMO road networks under ``networks/``."""

from __future__ import annotations

import argparse
from pathlib import Path

from evsumo.cli.verbosity import note_printer
from evsumo.network.build import (
    build_network,
    cached_build_info,
    net_path,
    networks_dir,
    region_recipe,
)
from evsumo.paths import command_line_input


def register(subparsers) -> None:
    """Add ``net build``, ``net info``, ``net calibrate-traffic`` and ``net calibrate-spatial``
    to the command line."""
    net = subparsers.add_parser("net", help="build and inspect SUMO road networks")
    sub = net.add_subparsers(dest="net_command", required=True,
                             metavar="{build,info,calibrate-traffic,calibrate-spatial}")

    build = sub.add_parser(
        "build", help="build a region's network from OSM (cached until source or recipe change)",
        description="Build networks/NAME/NAME.net.xml.gz with the recipe networks/NAME/network.toml"
                    " (defaults for a new region). Source: --osm FILE, else a download of --place,"
                    " else $EVSUMO_DATA/<recipe data_file>, else a download of the recipe's place"
                    " through osmnx.")
    build.add_argument("name", help="region name, e.g. manhattan")
    build.add_argument("--osm", type=Path, metavar="FILE", help="OSM XML file (.osm, .osm.gz) "
                       "or a SUMO network to rebuild with the recipe")
    build.add_argument("--place", default="", metavar="P",
                       help='download the drive network of this place with osmnx, e.g. '
                            '"Manhattan, New York, USA"')
    build.add_argument("--force", action="store_true", help="rebuild even if the cache is valid")
    build.add_argument("--networks", type=Path, metavar="DIR",
                       help=f"folder of regions (default: $EVSUMO_NETWORKS or {networks_dir()})")
    build.set_defaults(func=_build)

    info = sub.add_parser("info", help="show a region's recipe and last build")
    info.add_argument("name")
    info.add_argument("--networks", type=Path, metavar="DIR")
    info.set_defaults(func=_info)
    _add_calibrate_traffic(sub)
    _add_calibrate_spatial(sub)


def _build(args: argparse.Namespace) -> int:
    osm = command_line_input(args.osm, "--osm") if args.osm else None
    result = build_network(args.name, osm=osm, place=args.place, force=args.force,
                           root=args.networks)
    print(f"source: {result.source}")
    print(result.summary())
    return 0


def _info(args: argparse.Namespace) -> int:
    recipe = region_recipe(args.name, args.networks)
    print(f"network {recipe.name}: place={recipe.place!r} data_file={recipe.data_file!r} "
          f"speed_cap_mps={recipe.speed_cap_mps} largest_scc={recipe.largest_scc}")
    print("netconvert options: " + " ".join(f"{k}={v}" for k, v in recipe.options.items()))
    meta = cached_build_info(args.name, args.networks)
    path = net_path(args.name, args.networks)
    if meta is None or not path.exists():
        print(f"not built yet: evsumo net build {args.name}")
        return 0
    counts = meta["counts"]
    print(f"built: {path} from {meta['source']}")
    print(", ".join(f"{k}={v}" for k, v in counts.items()))
    return 0


def _add_calibrate_traffic(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate-traffic",
        help="fit a speed factor (and background traffic) per hour so SUMO taxi speeds match "
             "the TLC's",
        description="Per hour of day, search the vehicles' mean SUMO speed factor so that the "
        "median speed of probe taxi trips (the hour's TLC origin-destination pairs) in SUMO "
        "matches the TLC sample's median trip speed for that hour (within --tolerance), with "
        "random background traffic at --background-peak scaled by the hour's TLC pick-ups; "
        "write networks/NAME/traffic.toml, which `run` and `compare` then apply (both levers) "
        "when the scenario sets no background traffic.")
    p.add_argument("name", help="network name under networks/ (e.g. manhattan)")
    p.add_argument("--trips", required=True, metavar="SAMPLE",
                   help="TLC trip file (Parquet/CSV; a relative path is looked for in the "
                        "current folder, then in $EVSUMO_DATA), "
                        "e.g. tlc/samples/yellow_tripdata_2025-02_sample5k.parquet")
    p.add_argument("--hours", default="all", help="hours of day to verify with probe runs, "
                   "e.g. 0-23 or 7,8,17 (default all; others keep the curve's prediction)")
    p.add_argument("--tolerance", type=float, default=0.10, help="relative speed tolerance")
    p.add_argument("--probes", type=int, default=300, help="probe taxi trips per probe run")
    p.add_argument("--iterations", type=int, default=4, help="probe runs per hour at most")
    p.add_argument("--background-peak", type=float, default=0.0, metavar="VEH_PER_H",
                   help="random background trips per hour in the busiest TLC hour, scaled by "
                        "pick-ups in the others (default 0: none; each 1,000 veh/h adds ~10-20 s "
                        "per probe run on Manhattan)")
    p.add_argument("--time-budget-min", type=float, default=30.0,
                   help="stop verifying hours after this many minutes")
    p.add_argument("--networks", type=Path, metavar="DIR", help="folder of regions")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(func=_cmd_calibrate_traffic)


def _cmd_calibrate_traffic(args: argparse.Namespace) -> int:
    from evsumo.calibration.traffic import calibrate_traffic, parse_hours

    trips = command_line_input(args.trips, "--trips")
    result = calibrate_traffic(args.name, trips, hours=parse_hours(args.hours),
                               tolerance=args.tolerance, probes=args.probes,
                               iterations=args.iterations, background_peak=args.background_peak,
                               budget_s=args.time_budget_min * 60.0, root=args.networks,
                               seed=args.seed, log=note_printer(args))
    print(result.summary())
    print(f"written: {result.path}")
    return 0


def _add_calibrate_spatial(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate-spatial",
        help="fit a speed factor per road class x area x hour group to recorded TLC durations",
        description="Replay the TLC sample's training trips (pick-ups before --holdout-from) in "
        "SUMO meso (no junction control) and fit to the recorded trip durations, by least "
        "squares on the replayed routes, a speed factor per local hour and per cell (road "
        "class x area of Manhattan taxi zones) and hour group and a curb time per trip; replay "
        "with the fit and fit again, --iterations times; write "
        "networks/NAME/traffic_spatial.toml, which `run` and `compare` then apply (edge "
        "maximum speeds instead of the hourly vehicle speed factor, the SUMO options and the "
        "curb time). The held-out rows are dropped before the fit starts; "
        "tools/heldout_error.py scores them.")
    p.add_argument("name", help="network name under networks/ (e.g. manhattan)")
    p.add_argument("--trips", required=True, metavar="SAMPLE",
                   help="TLC trip file (a relative path is looked for in the current folder, "
                        "then in $EVSUMO_DATA), e.g. "
                        "tlc/samples/yellow_tripdata_2025-02_sample5k.parquet")
    p.add_argument("--holdout-from", default="", metavar="YYYY-MM-DD",
                   help="pick-ups from this date on are held out (default: the sample's last "
                        "7 days)")
    p.add_argument("--iterations", type=int, default=3, help="fits (each one replay)")
    p.add_argument("--bands", type=int, default=8,
                   help="bands of taxi zones along the island (x 2 sides = areas)")
    p.add_argument("--cell-prior", type=float, default=10.0, metavar="TRIPS",
                   help="shrinkage of a cell towards its hour's factor, in trips' weight")
    p.add_argument("--hour-prior", type=float, default=20.0, metavar="TRIPS",
                   help="shrinkage of an hour towards its hour group, in trips")
    p.add_argument("--keep", choices=("best", "last"), default="best",
                   help="write the replayed model with the lowest training MdAPE (default) "
                        "or the last one")
    p.add_argument("--no-curb", action="store_true",
                   help="fit no curb time (trip legs end on arrival)")
    p.add_argument("--sumo-args", default=None, metavar="'OPTIONS'",
                   help="SUMO options of the replays and of the written profile, one string "
                        "(default '--meso-junction-control false --default.speeddev 0'; '' "
                        "keeps meso's junction control and the speed spread)")
    p.add_argument("--networks", type=Path, metavar="DIR", help="folder of regions")
    p.add_argument("--seed", type=int, default=1, help="random points in the zones, SUMO seed")
    p.set_defaults(func=_cmd_calibrate_spatial)


def _cmd_calibrate_spatial(args: argparse.Namespace) -> int:
    from datetime import datetime

    from evsumo.calibration.spatial import SUMO_ARGS, calibrate_spatial
    from evsumo.errors import EvsumoError

    holdout = None
    if args.holdout_from:
        try:
            holdout = datetime.fromisoformat(args.holdout_from)
        except ValueError:
            raise EvsumoError(f"--holdout-from {args.holdout_from!r}: expected YYYY-MM-DD") \
                from None
    trips = command_line_input(args.trips, "--trips")
    result = calibrate_spatial(args.name, trips, holdout_from=holdout,
                               iterations=args.iterations, bands=args.bands,
                               cell_prior=args.cell_prior, hour_prior=args.hour_prior,
                               keep=args.keep, root=args.networks, seed=args.seed,
                               curb=not args.no_curb, log=note_printer(args),
                               sumo_args=(SUMO_ARGS if args.sumo_args is None
                                          else tuple(args.sumo_args.split())))
    print(result.summary())
    print(f"written: {result.path}")
    return 0
