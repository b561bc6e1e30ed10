"""Network ETAs of SumoTravel (eta_to / eta_from) against real SUMO on the test grids."""

from __future__ import annotations

import numpy as np
import pytest
from sumo_grid import METERS_PER_MILE, jam

pytestmark = pytest.mark.sumo


def test_car_behind_a_jam_gets_the_longer_eta_and_arrives_later(grid, grid_run):
    g = grid_run(grid, seed=1, reroute_interval_s=10.0)
    pickup = g.point("E3F3", 50.0)
    stuck = g.park(0, "D3E3", 20.0)   # ~1 block before the pickup, slow vehicles ahead of it
    clear = g.park(1, "E5E4", 10.0)   # ~2 blocks by road, nothing in the way
    jam(g.travel, ["D3E3"], per_edge=6)
    g.env.run(until=20)
    est_mi, _ = g.travel.estimate(np.array([stuck[0], clear[0]]), np.array([stuck[1], clear[1]]),
                                  *pickup)
    assert est_mi[0] < est_mi[1]  # the estimate ranks the stuck car first
    cars = np.array([0, 1])
    mi, s = g.travel.eta_to(cars, np.array([stuck[0], clear[0]]),
                            np.array([stuck[1], clear[1]]), *pickup)
    assert s[1] < 60.0 < 120.0 < s[0]  # 2 blocks at 13.9 m/s; ~1 block at the jam's 1 m/s
    length = {e: g.travel.roads.edge_length[g.travel.roads.edge_index(e)]
              for e in ("D3E3", "E5E4", "E4E3")}
    by_road = [length["D3E3"] - 20.0 + 50.0, length["E5E4"] - 10.0 + length["E4E3"] + 50.0]
    assert mi * METERS_PER_MILE == pytest.approx(by_road, abs=0.5)
    legs = [g.travel.drive(c, "pickup", here, pickup) for c, here in ((0, stuck), (1, clear))]
    g.env.run(until=legs[0].done | legs[1].done)
    assert legs[1].done.triggered and not legs[0].done.triggered  # the network's pick is first
    g.env.run(until=legs[0].done)
    assert legs[0].done.value.duration_s > 100.0


def test_eta_from_matches_the_drive_it_predicts(grid, grid_run):
    g = grid_run(grid, seed=2)
    here = g.park(3, "B1C1", 40.0)
    targets = [g.point("F6F7", 30.0), g.point("B1C1", 150.0), g.point("B1C1", 10.0)]
    lat, lon = np.array([t[0] for t in targets]), np.array([t[1] for t in targets])
    mi, s = g.travel.eta_from(3, *here, lat, lon)
    assert mi[1] * METERS_PER_MILE == pytest.approx(110.0, abs=0.5)  # ahead on its own edge
    assert mi[2] * METERS_PER_MILE > 200.0  # behind it: round the block
    to_one, _ = g.travel.eta_to(np.array([3]), np.array([here[0]]), np.array([here[1]]),
                                *targets[0])
    assert to_one[0] == pytest.approx(mi[0])  # a backward search agrees with a forward one
    for car, k in ((3, 0), (4, 2)):  # car 4 stands where car 3 stood
        if car == 4:
            g.park(4, "B1C1", 40.0)
        leg = g.travel.drive(car, "trip", here, targets[k])
        g.env.run(until=leg.done)
        assert leg.done.value.failed is None
        assert leg.done.value.distance_mi == pytest.approx(mi[k], rel=1e-9)
        assert s[k] <= leg.done.value.duration_s <= 2.0 * s[k] + 10.0


def test_eta_of_a_driving_car_starts_where_sumo_has_it(grid, grid_run):
    g = grid_run(grid, seed=3)
    start, far = g.park(5, "A0A1", 10.0), g.point("A6A7", 100.0)
    leg = g.travel.drive(5, "trip", start, far)
    mi0, s0 = g.travel.eta_to(np.array([5]), np.array([start[0]]), np.array([start[1]]), *far)
    g.env.run(until=40)
    assert not leg.done.triggered
    now = g.travel.where(leg)
    mi1, s1 = g.travel.eta_to(np.array([5]), np.array([now.lat]), np.array([now.lon]), *far)
    assert mi1[0] == pytest.approx(mi0[0] - now.distance_mi, abs=0.5 / METERS_PER_MILE)
    assert s1[0] < s0[0]


def test_unreachable_point_has_an_infinite_eta_and_an_unroutable_drive(stub_grid, grid_run):
    g = grid_run(stub_grid, seed=1)
    here = g.park(0, "A1B1", 50.0)
    dead_end = next(e for e in g.travel.roads.edge_ids if e.startswith("left"))
    unreachable, ok = g.point(dead_end, 50.0), g.point("B2C2", 20.0)
    mi, s = g.travel.eta_from(0, *here, np.array([ok[0], unreachable[0]]),
                              np.array([ok[1], unreachable[1]]))
    assert np.isfinite(s[0]) and np.isfinite(mi[0])
    assert np.isinf(s[1]) and np.isinf(mi[1])
    mi, s = g.travel.eta_to(np.array([0]), np.array([here[0]]), np.array([here[1]]),
                            *unreachable)
    assert np.isinf(s[0]) and np.isinf(mi[0])
    leg = g.travel.drive(0, "pickup", here, unreachable)
    g.env.run(until=5)
    assert leg.done.value.failed == "unroutable" and (leg.done.value.lat,
                                                      leg.done.value.lon) == here
    assert g.travel.stats()["unroutable_legs"] == 1
