"""Benchmark network ETAs of SUMO mode against the estimate, at paper scale on Manhattan.

    PYTHONPATH=. python tools/bench_eta.py [--calls 2000] [--candidates 10] [--net FILE]

Starts SumoTravel (meso) on the network, parks ``--cars`` cars (2101) on random edges, and
times, in CPU seconds of this process (libsumo runs inside it): for ``--calls`` random
pickup points, the teleport estimate from the ``--candidates`` nearest cars (by the estimate),
then ``eta_to`` from the same cars, each call with the search cache emptied so that every one
pays a new search (the worst case; in a run a drive reuses the search of the ETA that chose
it), and ``eta_from`` from a car to its ``--candidates`` nearest of ``--stations`` (270) random
stations; also one weight update (one a
``sumo.reroute_interval_s``).
Prints CPU ms per call of each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    import simpy

    from evsumo.network.build import resolve_net
    from evsumo.travel.sumo import SumoTravel
    from evsumo.travel.teleport import TeleportTravel

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--net", default="manhattan", help="network region or .net.xml file")
    parser.add_argument("--cars", type=int, default=2101)
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--candidates", type=int, default=10)
    parser.add_argument("--stations", type=int, default=270)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    net = Path(args.net) if args.net.endswith((".xml", ".gz")) else resolve_net(args.net)
    travel = SumoTravel(net, TeleportTravel(), seed=args.seed)
    env = simpy.Environment()
    travel.start(env, None)
    try:
        rng = np.random.default_rng(args.seed)
        lat, lon = _points_on_roads(travel, args.cars, rng)
        for car in range(args.cars):
            travel.place(car, float(lat[car]), float(lon[car]))
        plat, plon = _points_on_roads(travel, args.calls, rng)
        cars = np.arange(args.cars)
        k = args.candidates
        nearest = []
        t0 = time.process_time()
        for i in range(args.calls):
            miles, _ = travel.estimate(lat, lon, plat[i], plon[i])
            pick = np.argpartition(miles, k)[:k]
            travel.estimate(lat[pick], lon[pick], plat[i], plon[i])
            nearest.append(pick)
        estimate_ms = (time.process_time() - t0) / args.calls * 1e3
        t0 = time.process_time()
        for i in range(args.calls):
            travel._router._trees.clear()  # no cached search
            pick = nearest[i]
            travel.eta_to(cars[pick], lat[pick], lon[pick], plat[i], plon[i])
        to_ms = (time.process_time() - t0) / args.calls * 1e3
        slat, slon = _points_on_roads(travel, args.stations, rng)
        nearest_stations = []
        for i in range(args.calls):
            car = i % args.cars
            miles, _ = travel.estimate(lat[car], lon[car], slat, slon)
            nearest_stations.append(np.argpartition(miles, k)[:k])
        t0 = time.process_time()
        for i in range(args.calls):
            travel._router._trees.clear()
            car, pick = i % args.cars, nearest_stations[i]
            travel.eta_from(car, float(lat[car]), float(lon[car]), slat[pick], slon[pick])
        from_ms = (time.process_time() - t0) / args.calls * 1e3
        stats = travel.stats()
        weights_ms = _update_ms(travel)
    finally:
        travel.close()
    print(f"network {net.name}: {len(travel.roads.edge_ids):,} edges, {args.cars:,} cars, "
          f"{args.calls:,} calls, {k} candidates")
    print(f"estimate (choosing the {k} nearest, then theirs): {estimate_ms:.3f} ms per call")
    print(f"eta_to   ({k} cars to a point, new search): {to_ms:.3f} ms per call")
    print(f"eta_from (a car to its {k} nearest of {args.stations} stations, new search): "
          f"{from_ms:.3f} ms per call")
    print(f"weight update alone: {weights_ms:.3f} ms; searches {stats['route_searches']:,}, "
          f"updates {stats['weight_updates']:,}; ETA CPU inside the model "
          f"{stats['eta_s_cpu'] / max(stats['eta_calls'], 1) * 1e3:.3f} ms per call")
    return 0


def _points_on_roads(travel, count: int, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` snapped points at uniform positions of uniformly drawn edges."""
    roads = travel.roads
    edges = rng.integers(0, len(roads.edge_ids), count)
    points = [roads.latlon_at(str(roads.edge_ids[e]), float(rng.uniform(0, roads.edge_length[e])))
              for e in edges.tolist()]
    snapped = travel.snap([p[0] for p in points], [p[1] for p in points])
    return snapped.lat, snapped.lon


def _update_ms(travel, repeats: int = 20) -> float:
    router = travel._router
    t0 = time.process_time()
    for _ in range(repeats):
        router._updated_s = -np.inf
        travel._refresh_weights()
    return (time.process_time() - t0) / repeats * 1e3


if __name__ == "__main__":
    sys.exit(main())
