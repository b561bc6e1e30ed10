"""Hand-placed runs for the engine tests, built by the engine's own builder.

Not a test module: :func:`placed_sim` puts a handful of cars and stations where a test wants
them (:class:`~evsumo.engine.run.RunInputs`) and returns the real
:class:`~evsumo.engine.simulation.Simulation` that :func:`~evsumo.engine.run.build_run` builds
(teleport travel, the scenario's registered policies), which the test then drives with
``env.run(until=...)`` and direct calls. The teleport model holds nothing to close.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd

from evsumo.engine.run import RunInputs, build_run
from evsumo.engine.setup import Cars, Stations
from evsumo.engine.simulation import Simulation
from evsumo.scenario.load import scenario_from_dict

# A point in midtown Manhattan; 0.001 degree of latitude is about 0.069 straight-line miles.
LAT0, LON0 = 40.75, -73.98


def trip_frame(rows: Sequence[tuple[float, float, float, float, float]]) -> pd.DataFrame:
    """The trip table from rows of the five required columns, in schema order."""
    return pd.DataFrame(rows, columns=["request_time_s", "pickup_lat", "pickup_lon",
                                       "dropoff_lat", "dropoff_lon"], dtype=float)


def placed_sim(cars: Sequence[tuple[float, float, float]],
               stations: Sequence[tuple[float, float]],
               trips: Sequence[tuple[float, float, float, float, float]] = (),
               overrides: Iterable[str] = (), posts: int = 1,
               records: Sequence[tuple[float, float]] = ()) -> Simulation:
    """The Simulation over ``cars`` ``(lat, lon, soc)``, ``stations`` ``(lat, lon)`` with
    ``posts`` each, and trips (with ``records``, one recorded ``(trip_distance_mi,
    trip_duration_s)`` per trip), not yet run.

    The scenario defaults apply, with correction factor 1 unless overridden, so leg miles are
    Haversine miles; ``overrides`` are ``section.key=value`` strings as on the command line.
    """
    scenario = scenario_from_dict({}, ["travel.correction_factor=1.0", *overrides])
    table = trip_frame(trips or [(0.0, LAT0, LON0, LAT0 + 0.01, LON0)])
    if records:
        table["trip_distance_mi"], table["trip_duration_s"] = zip(*records, strict=True)
    lat, lon, soc = (np.array(c, float) for c in zip(*cars, strict=True))
    s_lat, s_lon = (np.array(c, float) for c in zip(*stations, strict=True))
    inputs = RunInputs(table, Stations(s_lat, s_lon, np.full(len(s_lat), posts)),
                       Cars(lat, lon, soc))
    return build_run(scenario, inputs=inputs).sim


def rows(table: pd.DataFrame) -> list:
    """A record table's rows as named tuples whose fields are its column names."""
    return list(table.itertuples(index=False, name="Row"))
