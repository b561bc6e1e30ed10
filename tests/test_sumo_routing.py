"""Routing of fleet drives on SUMO's current edge times (evsumo/travel/sumo_routing.py)."""

from __future__ import annotations

import numpy as np
import pytest
from sumo_grid import GridRun, jam

from evsumo.errors import EvsumoError
from evsumo.scenario.load import load_scenario
from evsumo.travel.sumo import SumoTravel
from evsumo.travel.sumo_routing import EdgeGraph, FleetRouter
from evsumo.travel.teleport import TeleportTravel

pytestmark = pytest.mark.sumo

CORRIDOR = ("C3D3", "D3E3")  # jammed stretch on the straight line B3 -> F3


def _drive_across_the_jam(g: GridRun):
    start = g.park(0, "B3C3", 10.0)
    jam(g.travel, CORRIDOR)
    g.env.run(until=20)
    leg = g.travel.drive(0, "trip", start, g.point("E3F3", 100.0))
    g.env.run(until=leg.done)
    return leg


def test_drive_routed_on_current_times_avoids_the_jam(grid, grid_run):
    free = _drive_across_the_jam(grid_run(grid, seed=1, routing="astar"))
    current = _drive_across_the_jam(grid_run(grid, seed=1))
    assert set(CORRIDOR) <= set(free.edges)  # free-flow times: straight through the jam
    assert not set(CORRIDOR) & set(current.edges)
    assert current.done.value.failed is None
    assert current.done.value.distance_mi > free.done.value.distance_mi  # a detour ...
    assert current.done.value.duration_s < free.done.value.duration_s   # ... that is faster


def test_weights_and_cached_searches_change_only_at_the_update_interval(grid, grid_run):
    import libsumo

    g = grid_run(grid, seed=1, reroute_interval_s=60.0)
    here, far = g.park(2, "A0A1", 10.0), g.point("A3A4", 100.0)

    def eta() -> float:
        return float(g.travel.eta_to(np.array([2]), np.array([here[0]]), np.array([here[1]]),
                                     *far)[1][0])

    before = eta()
    g.env.run(until=10)
    libsumo.edge.setMaxSpeed("A1A2", 1.0)  # the straight route's second edge slows to a crawl
    g.env.run(until=30)
    assert eta() == before  # within the interval: the same weights, the cached search
    stats = g.travel.stats()
    assert stats["weight_updates"] == 1 and stats["route_searches"] == 1
    assert stats["route_tree_reuses"] == 1
    g.env.run(until=61)
    after = eta()
    stats = g.travel.stats()
    assert stats["weight_updates"] == 2 and stats["route_searches"] == 2  # cache emptied
    assert after > before + 20.0  # a detour round A1A2 (2 more blocks) or the crawl
    leg = g.travel.drive(2, "trip", here, far)
    assert "A1A2" not in leg.edges
    assert g.travel.stats()["route_searches"] == 2  # the drive reused the ETA's search


def test_routes_are_as_fast_as_sumos_own_on_free_flow(grid, grid_run):
    g = grid_run(grid, seed=1)
    router, sumo = g.travel._router, g.travel._sumo
    ids = g.travel.roads.edge_ids.tolist()
    rng = np.random.default_rng(7)
    g.travel.eta_to(np.array([]), np.array([]), np.array([]), *g.point(ids[0], 5.0))
    weights = dict(zip(ids, router.graph.weights.tolist(), strict=True))
    for o, d in rng.choice(len(ids), (40, 2)):
        if o == d:
            continue
        ours = router.route(ids[o], 0.0, ids[d], 1.0)
        theirs = sumo.simulation.findRoute(ids[o], ids[d], "evsumo_fleet").edges
        assert ours is not None and theirs
        assert ours.edges[0] == ids[o] and ours.edges[-1] == ids[d]
        assert router.route_edges(ids[o], 0.0, ids[d], 1.0) == ours.edges  # what drives use
        ours_s = sum(weights[e] for e in ours.edges)
        assert ours_s <= sum(weights[e] for e in theirs) + 1e-6


def test_routing_settings_are_checked(grid):
    with pytest.raises(EvsumoError, match="sumo.routing"):
        SumoTravel(grid, TeleportTravel(), routing="CH")
    with pytest.raises(EvsumoError, match="sumo.routing"):
        load_scenario(None, ["sumo.routing=CH"])
    with pytest.raises(EvsumoError, match="sumo.reroute_interval_s"):
        load_scenario(None, ["sumo.reroute_interval_s=0"])


def _street_grid(side: int, rng: np.random.Generator) -> EdgeGraph:
    """Two-way streets between the junctions of a ``side`` x ``side`` grid, no U-turns."""
    junction = {}
    edges = []  # (from junction, to junction)
    for r in range(side):
        for c in range(side):
            junction[r, c] = len(junction)
    for (r, c), a in junction.items():
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            if (r + dr, c + dc) in junction:
                edges.append((a, junction[r + dr, c + dc]))
    rows, cols = [], []
    for i, (a, b) in enumerate(edges):
        for j, (c, d) in enumerate(edges):
            if c == b and d != a:
                rows.append(i)
                cols.append(j)
    length = rng.choice([80.0, 100.0, 120.0], len(edges))  # equal lengths: tied routes
    return EdgeGraph.from_arrays([f"e{i}" for i in range(len(edges))], length, {
        "speed": rng.choice([8.0, 12.0], len(edges)), "rows": np.array(rows, np.intp),
        "cols": np.array(cols, np.intp)})


def _dijkstra_route(graph: EdgeGraph, o: int, d: int) -> tuple[str, ...]:
    return tuple(graph.id_list[n] for n in graph.search(o, True, np.array([d])).path(d))


def test_astar_routes_are_dijkstras_in_free_flow_congestion_and_a_new_hour():
    rng = np.random.default_rng(21)
    graph = _street_grid(9, rng)
    router = FleetRouter(graph, 60.0)
    n = len(graph)
    slow = np.where(rng.random(n) < 0.3, 1.0, 50.0)  # 30% of the streets jammed at 1 m/s
    for now, speeds, factor in ((0.0, np.full(n, 50.0), 1.0), (60.0, slow, 1.0),
                                (120.0, slow, 1.4)):
        router.refresh(now, lambda s=speeds: s, factor)
        for o, d in rng.integers(0, n, (120, 2)).tolist():
            if o != d:
                assert router.route_edges(f"e{o}", 1.0, f"e{d}", 1.0) == \
                    _dijkstra_route(graph, o, d)
    # landmarks on free flow: at the start and when the speed factor changed, not for the jam
    assert router.counters["landmark_updates"] == 2
    assert router.counters["weight_updates"] == 3


def test_a_cached_astar_tree_does_not_answer_the_way_round_the_block():
    graph = _street_grid(6, np.random.default_rng(22))
    checked = 0
    for o in range(len(graph)):
        router = FleetRouter(graph, 60.0)
        router.refresh(0.0, lambda: np.full(len(graph), 50.0), 1.0)
        complete = graph.search(o, True, np.array([], np.intp))
        preds = graph.predecessors[o]  # the streets into o's start
        best, worst = (int(preds[i]) for i in np.argsort(complete.time[preds])[[0, -1]])
        router.route_edges(f"e{o}", 1.0, f"e{worst}", 1.0)  # an A* tree from o to worst
        tree = router.tree(o, True, np.array([worst]))
        if not np.isinf(tree.time[best]):
            continue  # it settled the nearest way round too
        checked += 1  # the cached tree settled a way round, not the nearest
        behind = router.route_edges(f"e{o}", 50.0, f"e{o}", 10.0)
        assert behind == (*(graph.id_list[n] for n in complete.path(best)), f"e{o}")
    assert checked >= 5


def test_landmarks_on_weights_with_a_closed_street_fall_back_to_dijkstra():
    rng = np.random.default_rng(23)
    graph = _street_grid(6, rng)
    closed = graph.length / 10.0
    closed[:5] = np.inf  # the landmarks' times would call what lies behind these unreachable
    graph.set_landmarks(closed)
    graph.set_weights(graph.length / 10.0)
    for o, d in rng.integers(0, len(graph), (60, 2)).tolist():
        tree = graph.search_to(o, d)
        assert tree.ball  # a Dijkstra search: the bounds are not valid for these weights
        assert tree.path(d) == graph.search(o, True, np.array([d])).path(d)
