"""The per-hour speed factor of SUMO's vehicles, checked on a netgenerate grid with real SUMO."""

from __future__ import annotations

from pathlib import Path

import pytest
import simpy

from evsumo.errors import EvsumoError
from evsumo.network.build import grid_network
from evsumo.travel.sumo import SumoTravel
from evsumo.travel.sumo_speed import HourlySpeedFactor
from evsumo.travel.teleport import TeleportTravel

pytestmark = pytest.mark.sumo


def test_factor_of_the_local_hour():
    sf = HourlySpeedFactor([1.0 + h / 100 for h in range(24)], start_hour=23.5)
    assert sf.factor_at(0.0) == 1.23 and sf.factor_at(1800.0) == 1.0
    assert not HourlySpeedFactor().active and HourlySpeedFactor().factor_at(5.0) == 1.0
    with pytest.raises(EvsumoError):
        HourlySpeedFactor([1.0] * 23 + [0.0])


def test_speed_factor_follows_the_hour(tmp_path: Path):
    import libsumo

    grid = grid_network(tmp_path / "grid.net.xml", 4, 200.0)
    hourly = [1.0] * 24
    hourly[8] = 0.5
    env = simpy.Environment()
    travel = SumoTravel(grid, TeleportTravel(), seed=1,
                        speed_factor=HourlySpeedFactor(hourly, start_hour=7.9))  # 07:54
    travel.start(env, tmp_path / "run")
    try:
        ids = travel.roads.edge_ids
        a = travel.roads.latlon_at(ids[0], 10.0)
        b = travel.roads.latlon_at(ids[-1], 10.0)
        travel.snap([a[0], b[0]], [a[1], b[1]])
        factors = {}

        def car(c, depart):
            yield env.timeout(depart)
            travel.place(c, *a)
            leg = travel.drive(c, "trip", a, b)
            yield env.timeout(travel.step_s * 2)
            factors[c] = libsumo.vehicle.getSpeedFactor(leg.vid)
            yield leg.done

        for c in range(6):
            env.process(car(c, 0.0 if c < 3 else 400.0))  # 07:54 and 08:00:40
        env.run(until=1200)
    finally:
        travel.close()
    before = [factors[c] for c in range(3)]
    after = [factors[c] for c in range(3, 6)]
    assert all(0.7 < f < 1.3 for f in before), before  # SUMO's 10% spread around the mean
    assert all(0.3 < f < 0.7 for f in after), after
