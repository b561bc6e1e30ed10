"""The paper's synthetic demand (§4.1.1): Poisson arrivals, points uniform on the sphere."""

from __future__ import annotations

import numpy as np
import pandas as pd

from evsumo.demand.schema import validate_trips
from evsumo.geo import uniform_on_sphere


def poisson_trips(rate_per_min: float, duration_s: float, bounds,
                  rng: np.random.Generator) -> pd.DataFrame:
    """A Poisson process at ``rate_per_min`` over ``duration_s``, as the trip table."""
    rate_per_s = rate_per_min / 60.0
    n_guess = int(rate_per_s * duration_s + 6 * np.sqrt(rate_per_s * duration_s) + 10)
    times = np.cumsum(rng.exponential(1.0 / rate_per_s, n_guess))
    while times[-1] < duration_s:
        more = times[-1] + np.cumsum(rng.exponential(1.0 / rate_per_s, n_guess))
        times = np.concatenate([times, more])
    times = times[times < duration_s]
    plat, plon = uniform_on_sphere(len(times), bounds, rng)
    dlat, dlon = uniform_on_sphere(len(times), bounds, rng)
    trips = pd.DataFrame({"request_time_s": times, "pickup_lat": plat, "pickup_lon": plon,
                          "dropoff_lat": dlat, "dropoff_lon": dlon})
    return validate_trips(trips, "synthetic demand")
