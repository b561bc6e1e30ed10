"""`evsumo net ...`: build and inspect the SUMO road networks under ``networks/``."""

from __future__ import annotations

import argparse
from pathlib import Path

from evsumo.network.build import (
    build_network,
    cached_build_info,
    net_path,
    networks_dir,
    region_recipe,
)


def register(subparsers) -> None:
    """Add ``net build`` and ``net info`` to the evsumo command line."""
    net = subparsers.add_parser("net", help="build and inspect SUMO road networks")
    sub = net.add_subparsers(dest="net_command", required=True, metavar="{build,info}")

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


def _build(args: argparse.Namespace) -> int:
    result = build_network(args.name, osm=args.osm, place=args.place, force=args.force,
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
