"""The demand of a scenario, from whichever source it names."""

from __future__ import annotations

import numpy as np
import pandas as pd

from evsumo.demand.schema import read_trips
from evsumo.demand.synthetic import poisson_trips
from evsumo.errors import EvsumoError
from evsumo.scenario.model import Scenario


def load_demand(scenario: Scenario, rng: np.random.Generator) -> pd.DataFrame:
    """The scenario's trip table, limited to its time window ``[0, duration_s)``."""
    d = scenario.demand
    if d.source == "synthetic":
        trips = poisson_trips(d.rate_per_min, scenario.duration_s, d.bounds, rng)
    elif d.source == "file":
        trips = read_trips(scenario.resolve(d.file))
    else:
        raise EvsumoError(f"demand.source {d.source!r} is not available in this build")
    trips = trips[trips["request_time_s"] < scenario.duration_s].reset_index(drop=True)
    if trips.empty:
        raise EvsumoError(f"demand: no trips in the first {scenario.duration_h:g} h")
    return trips
