"""Builders for small, hand-placed simulations used by the engine tests.

Not a test module: ``tiny_sim`` puts a handful of cars and stations where a test wants them and
returns a real :class:`~evsumo.engine.simulation.Simulation` (teleport travel, the scenario's
registered policies), which the test then drives with ``env.run(until=...)`` and direct calls.
``prepared_sim`` builds the same objects ``run_scenario`` builds from a scenario, so a test can
run a whole scenario and still inspect the Simulation afterwards.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
import simpy

from evsumo.demand.sources import load_demand
from evsumo.domain.fleet import Chargers, Fleet
from evsumo.engine import setup
from evsumo.engine.run import prepare_simulation
from evsumo.engine.simulation import Simulation
from evsumo.output.recorder import Recorder
from evsumo.scenario import load_scenario
from evsumo.scenario.load import scenario_from_dict
from evsumo.travel.factory import make_travel
from evsumo.travel.teleport import TeleportTravel

# A point in midtown Manhattan; 0.001 degree of latitude is about 0.069 straight-line miles.
LAT0, LON0 = 40.75, -73.98


def trip_frame(rows: Sequence[tuple[float, float, float, float, float]]) -> pd.DataFrame:
    """The trip table from rows of the five required columns, in schema order."""
    return pd.DataFrame(rows, columns=["request_time_s", "pickup_lat", "pickup_lon",
                                       "dropoff_lat", "dropoff_lon"], dtype=float)


def tiny_sim(cars: Sequence[tuple[float, float, float]], stations: Sequence[tuple[float, float]],
             trips: Sequence[tuple[float, float, float, float, float]] = (),
             overrides: Iterable[str] = (), posts: int = 1,
             records: Sequence[tuple[float, float]] = ()) -> Simulation:
    """A Simulation over ``cars`` ``(lat, lon, soc)``, ``stations`` ``(lat, lon)`` and trips
    (with ``records``, one recorded ``(trip_distance_mi, trip_duration_s)`` per trip).

    The scenario defaults apply, with correction factor 1 unless overridden, so leg miles are
    Haversine miles; ``overrides`` are ``section.key=value`` strings as on the command line.
    """
    scenario = scenario_from_dict({}, ["travel.correction_factor=1.0", *overrides])
    env = simpy.Environment()
    t = scenario.travel
    travel = TeleportTravel(t.distance, t.correction_factor, t.speed_mph)
    travel.start(env)
    lat, lon, soc = (np.array(c, float) for c in zip(*cars, strict=True))
    f = scenario.fleet
    fleet = Fleet(lat, lon, soc, f.battery_kwh, f.consumption_wh_per_mi / 1000.0,
                  f.charge_rate_kw)
    s_lat, s_lon = (np.array(c, float) for c in zip(*stations, strict=True))
    p = 1 if t.distance == "manhattan" else 2
    chargers = Chargers(s_lat, s_lon, np.full(len(s_lat), posts), lat_ref=LAT0, minkowski_p=p)
    table = trip_frame(trips or [(0.0, LAT0, LON0, LAT0 + 0.01, LON0)])
    if records:
        table["trip_distance_mi"], table["trip_duration_s"] = zip(*records, strict=True)
    m = scenario.matching
    demand = setup.demand_arrays(table, travel, chargers, m.reserve, m.reserve_factor,
                                 scenario.travel.trip_legs)
    rng = setup.rng_streams(scenario.seed)
    policies = setup.build_policies(scenario, rng["matching"])
    return Simulation(scenario, env, fleet, chargers, demand, travel, policies,
                      Recorder(demand.size))


def prepared_sim(path, overrides: Iterable[str] = ()) -> Simulation:
    """The Simulation ``run_scenario`` would run for a teleport scenario, not yet run."""
    scenario = load_scenario(path, overrides)
    rng = setup.rng_streams(scenario.seed)
    policies = setup.build_policies(scenario, rng["matching"])
    trips, _ = load_demand(scenario, rng["demand"])
    env = simpy.Environment()
    travel = make_travel(scenario, seed=int(rng["travel"].integers(2**31 - 1)))
    travel.start(env)
    return prepare_simulation(scenario, env, travel, trips, policies, rng)[0]
