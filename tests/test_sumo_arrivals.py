"""The arrival check's looks and route lengths, on a fake ``sumo`` module (no SUMO needed)."""

from __future__ import annotations

import collections
import functools
import operator
import random
from types import SimpleNamespace

import pytest

from evsumo.travel.sumo_arrivals import ArrivalCheck

STEP_S = 5.0
EDGES = [f"e{i}" for i in range(12)]
LENGTH = {e: 20.0 + 37.0 * i for i, e in enumerate(EDGES)}
SPEED = {e: 8.0 + i % 5 for i, e in enumerate(EDGES)}


class Unknown(Exception):
    """What the fake raises for a vehicle it does not know."""


class FakeSumo:
    """Answers ``vehicle.getRoadID``/``getLanePosition``/... from a table, counting the roads
    asked for."""

    def __init__(self):
        self.road: dict[str, str] = {}  # vid -> road ("" not inserted yet); absent: unknown
        self.asked: collections.Counter[str] = collections.Counter()
        self.vehicle = SimpleNamespace(getRoadID=self._road, getLanePosition=lambda vid: 1.0,
                                       getRouteIndex=lambda vid: 0, getSpeed=lambda vid: 0.0)

    def _road(self, vid: str) -> str:
        self.asked[vid] += 1
        if vid not in self.road:
            raise Unknown(vid)
        return self.road[vid]


@pytest.mark.parametrize("micro", [False, True])
def test_each_due_vehicle_is_looked_at_once_a_step_and_no_other(micro):
    # due: look time reached, still watched; forgotten, re-watched and lost vehicles are
    # neither looked at twice nor dropped, and the lost ones come back in watch order
    rng = random.Random(7)
    check = ArrivalCheck(micro, STEP_S, LENGTH.__getitem__, SPEED.__getitem__, 2.6)
    sumo = FakeSumo()
    routes: dict[str, list[str]] = {}
    now, n, looks = 1000.0, 0, 0
    for _ in range(300):
        for _ in range(rng.randrange(4)):  # new vehicles, now and then a re-used id
            vid = rng.choice(list(routes)) if routes and rng.random() < 0.1 else f"v{n}"
            n += 1
            check.forget(vid)
            routes[vid] = rng.sample(EDGES, rng.randrange(1, 6))
            before = check.watch(vid, routes[vid], 0.0, 5.0, now)
            assert before == tuple(functools.reduce(  # the bits of left-to-right sums
                operator.add, map(LENGTH.__getitem__, routes[vid][:i]), 0.0)
                for i in range(len(routes[vid]) + 1))
            sumo.road[vid] = ""
        for vid in list(routes):
            r = rng.random()
            if r < 0.03:
                check.forget(vid)
                del routes[vid]
                sumo.road.pop(vid, None)
            elif r < 0.05:
                sumo.road.pop(vid, None)  # SUMO lost it
            elif vid in sumo.road:
                sumo.road[vid] = rng.choice(["", *routes[vid]])
        now += STEP_S
        assert check._watched.keys() == routes.keys()
        due = [vid for vid, w in check._watched.items() if w.look_t <= now]  # in watch order
        sumo.asked.clear()
        unknown = check.observe(sumo, now, (Unknown,))
        assert sumo.asked == collections.Counter(due)
        assert unknown == [vid for vid in due if vid not in sumo.road]
        looks += sum(bool(sumo.road.get(vid)) for vid in due)
        for vid in unknown[::2]:  # forgotten, as SumoTravel does; the others stay due
            check.forget(vid)
            del routes[vid]
    assert check.looks == looks > 500
