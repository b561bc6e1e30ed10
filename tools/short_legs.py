"""How much of a short SUMO leg's detour is the far side of a two-way street.

    PYTHONPATH=. python tools/short_legs.py [--pairs 4000] [--net manhattan] [--seed 1]

Needs EVSUMO_DATA for a region's network that is not built yet (``--net`` may be a .net.xml).

A point snaps to its nearest drivable lane, so a pickup on a two-way street lands on one of its
two directions, and a car coming the other way drives round the block to reach it, where a
taxi would stop across the street or turn. This draws ``--pairs`` random legs on the network
(an origin uniform over the drivable edges' length, a target 0.05-1 mi of Haversine × 1.38
away, snapped as a run snaps it), routes each at free flow with evsumo's router, and routes it
again to the target's other side (the reverse edge of its two-way street, at the mirrored
position). Prints, by band of the Haversine × 1.38 estimate, the median route distance over
the estimate as snapped and with the better side, the share of targets on a one-way street,
and the share of legs the other side shortens by more than a fifth.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FACTOR = 1.38  # the paper's Haversine correction factor
BANDS = (0.05, 0.25, 0.5, 1.0)  # estimated miles
METERS_PER_MILE = 1609.344


def main(argv: list[str] | None = None) -> int:
    from evsumo.errors import EvsumoError
    from evsumo.geo import haversine_mi
    from evsumo.network.build import resolve_net
    from evsumo.network.load import read_net
    from evsumo.travel.sumo_netdata import load_net_data
    from evsumo.travel.sumo_routing import FleetRouter

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=4000)
    parser.add_argument("--net", default="manhattan", help="network region or .net.xml file")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    data = os.environ.get("EVSUMO_DATA")
    try:  # a region is built from EVSUMO_DATA's OSM extract if it is not yet
        net_file = resolve_net(args.net, Path(data) if data else None)
    except EvsumoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    net = load_net_data(net_file, "sumo.net")
    roads, graph = net.roads, net.graph
    router = FleetRouter(graph, 60.0)  # free-flow weights: never refreshed here
    sumo_net = read_net(net_file)
    by_ends = {}
    for e in graph.id_list:
        edge = sumo_net.getEdge(e)
        by_ends[(edge.getFromNode().getID(), edge.getToNode().getID())] = e
    reverse = {}
    for (a, b), e in by_ends.items():
        if (b, a) in by_ends:
            reverse[e] = by_ends[(b, a)]

    rng = np.random.default_rng(args.seed)
    length = graph.length
    rows = []  # (estimate mi, snapped route mi, best side route mi, one-way target)
    while len(rows) < args.pairs:
        i = int(rng.choice(len(length), p=length / length.sum()))
        o_edge, o_pos = graph.id_list[i], float(rng.uniform(0.0, length[i]))
        lat0, lon0 = roads.latlon_at(o_edge, o_pos)
        mi = rng.uniform(BANDS[0], BANDS[-1]) / FACTOR
        bearing = rng.uniform(0.0, 2 * np.pi)
        lat1 = lat0 + mi * np.cos(bearing) / 69.05
        lon1 = lon0 + mi * np.sin(bearing) / (69.17 * np.cos(np.radians(lat0)))
        snapped = roads.snap([lat1], [lon1], 200.0)
        if not snapped.result.ok[0]:
            continue
        d_edge, d_pos = str(roads.edge_ids[snapped.edge[0]]), float(snapped.pos[0])
        dlat, dlon = roads.latlon_at(d_edge, d_pos)
        estimate = float(haversine_mi(lat0, lon0, dlat, dlon)) * FACTOR
        route = router.route(o_edge, o_pos, d_edge, d_pos)
        if route is None or not BANDS[0] <= estimate < BANDS[-1]:
            continue
        best = route.metres
        other = reverse.get(d_edge)
        if other is not None:
            mirrored = float(np.clip(length[graph.index[other]] - d_pos, 0.0,
                                     length[graph.index[other]]))
            alt = router.route(o_edge, o_pos, other, mirrored)
            if alt is not None:
                best = min(best, alt.metres)
        rows.append((estimate, route.metres / METERS_PER_MILE, best / METERS_PER_MILE,
                     other is None))
    est, snapped_mi, best_mi, one_way = (np.array(c) for c in zip(*rows, strict=True))
    print(f"{len(rows)} random legs on {net_file.name}, free flow; route miles / estimate "
          f"(Haversine x {FACTOR})")
    print(f"{'estimate mi':>12} {'legs':>6} {'snapped':>8} {'best side':>10} "
          f"{'one-way target':>15} {'other side -20%':>16}")
    for lo, hi in zip(BANDS[:-1], BANDS[1:], strict=True):
        m = (est >= lo) & (est < hi)
        shorter = best_mi[m] < 0.8 * snapped_mi[m]
        print(f"{lo:>5.2f}-{hi:<6.2f} {m.sum():>6} {np.median(snapped_mi[m] / est[m]):>8.2f} "
              f"{np.median(best_mi[m] / est[m]):>10.2f} {one_way[m].mean():>15.0%} "
              f"{shorter.mean():>16.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
