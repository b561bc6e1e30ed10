"""A third travel model fits the seam: a precomputed origin-destination travel-time matrix runs a
whole scenario through ``run_scenario`` with no change to engine/, output/ or cli/."""

from __future__ import annotations

import numpy as np
import pandas as pd

import evsumo.engine.run as engine_run
from evsumo.geo import haversine_mi
from evsumo.region import Region
from evsumo.scenario import scenario_from_dict
from evsumo.travel.base import Leg, LegResult, SnapResult, TravelModel

BOUNDS = (40.733, 40.765, -74.0, -73.972)


class ODMatrixTravel(TravelModel):
    """Zone centres and a travel-time (and distance) matrix between them: a point belongs to
    its nearest zone, and a drive takes the matrix time from its zone to the target's."""

    name = "od_matrix"

    def __init__(self, lat, lon, seconds: np.ndarray, miles: np.ndarray):
        self.lat, self.lon = np.asarray(lat, float), np.asarray(lon, float)
        self.seconds, self.miles = seconds, miles

    def start(self, env, run_dir=None) -> None:
        self.env = env

    def zone(self, lat, lon) -> np.ndarray:
        d2 = np.subtract.outer(lat, self.lat) ** 2 + np.subtract.outer(lon, self.lon) ** 2
        return d2.argmin(axis=-1)

    def estimate(self, lat0, lon0, lat1, lon1):
        i, j = self.zone(lat0, lon0), self.zone(lat1, lon1)
        return self.miles[i, j], self.seconds[i, j]

    def snap(self, lat, lon) -> SnapResult:  # a point more than 0.2 mi from its zone is off
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        z = self.zone(lat, lon)
        off_mi = haversine_mi(lat, lon, self.lat[z], self.lon[z])
        return SnapResult(self.lat[z], self.lon[z], off_mi < 0.2, off_mi * 1609.344)

    def random_points(self, count, bounds, rng):
        z = rng.choice(np.flatnonzero(Region(*bounds, "").contains(self.lat, self.lon)), count)
        return self.lat[z], self.lon[z]

    def drive(self, car, kind, origin, dest) -> Leg:
        miles, seconds = (float(v) for v in self.estimate(*origin, *dest))
        done = self.env.timeout(seconds, LegResult(miles, seconds, *dest))
        return Leg(car, kind, self.env.now, origin, dest, miles, seconds, done)

    def where(self, leg: Leg) -> LegResult:
        share = min(1.0, (self.env.now - leg.start_s) / leg.estimate_s) if leg.estimate_s else 1.0
        lat, lon = (a + share * (b - a) for a, b in zip(leg.origin, leg.dest, strict=True))
        return LegResult(share * leg.estimate_mi, self.env.now - leg.start_s, lat, lon)

    def interrupt(self, leg: Leg) -> LegResult:
        return self.where(leg)


def _matrix_model() -> ODMatrixTravel:
    """5 × 5 zones over the bounds; asymmetric times far from any straight-line speed."""
    lat, lon = (a.ravel() for a in np.meshgrid(np.linspace(*BOUNDS[:2], 5),
                                               np.linspace(*BOUNDS[2:], 5)))
    miles = 1.3 * haversine_mi(lat[:, None], lon[:, None], lat[None, :], lon[None, :])
    slowness = np.random.default_rng(7).uniform(1.5, 4.0, miles.shape)  # seconds per mile / 300
    return ODMatrixTravel(lat, lon, 60.0 + miles * slowness * 300.0, miles)


def test_an_od_matrix_model_runs_a_whole_scenario_on_its_own_times(tmp_path, monkeypatch):
    model = _matrix_model()
    monkeypatch.setattr(engine_run, "make_travel", lambda scenario, seed: model)
    scenario = scenario_from_dict({
        "name": "od", "duration_h": 2.0, "seed": 4, "fleet": {"size": 25, "placement": "uniform"},
        "chargers": {"count": 4, "posts": 2, "placement": "uniform"},
        "charging": {"threshold": "always", "alpha": 0.5},
        "demand": {"source": "synthetic", "rate_per_min": 3.0, "bounds": list(BOUNDS)},
        "output": {"plots": False, "progress": False}})
    run = engine_run.run_scenario(scenario, out=tmp_path / "run")

    assert run.kpis["travel_model"] == "od_matrix" and not run.kpis["partial"]
    trips = pd.read_parquet(run.run_dir / "trips.parquet")
    legs = pd.read_parquet(run.run_dir / "legs.parquet")
    driven = legs[(legs["leg"] == "trip") & (legs["outcome"] == "arrived")].merge(
        trips, left_on="trip", right_index=True)
    assert len(driven) > 50
    i = model.zone(driven["pickup_lat"].to_numpy(), driven["pickup_lon"].to_numpy())
    j = model.zone(driven["dropoff_lat"].to_numpy(), driven["dropoff_lon"].to_numpy())
    np.testing.assert_allclose(driven["end_s"] - driven["start_s"], model.seconds[i, j])
    np.testing.assert_allclose(driven["distance_mi"], model.miles[i, j])
    assert run.kpis["trips_dropped_off_network"] > 0  # trip ends are off, uniform sites never
    chargers = pd.read_csv(run.run_dir / "chargers.csv")
    z = model.zone(chargers["lat"].to_numpy(), chargers["lon"].to_numpy())
    np.testing.assert_array_equal(chargers[["lat", "lon"]], np.c_[model.lat[z], model.lon[z]])
