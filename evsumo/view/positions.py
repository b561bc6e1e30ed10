"""Where each car is over time, from what a run folder records (both travel models).

The event log (``events.parquet``) has one row per state change of a car with the time and the
car's position then. Between two changes a car in a driving state moves from the first position
to the second (interpolated linearly in time: straight-line, not along the roads); in any other
state it stands still. Before its first change a car is idle where that change happens.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.domain.states import CarState
from evsumo.errors import EvsumoError

DRIVING = (CarState.DRIVING_WITHOUT_PASSENGER, CarState.DRIVING_WITH_PASSENGER,
           CarState.DRIVING_TO_CHARGER)
STATE_NAMES = [s.name for s in CarState]  # index = CarState code


@dataclass(frozen=True)
class CarTracks:
    """Every car's recorded state changes, sorted by car then time (parallel arrays)."""

    car: np.ndarray      # car id of each change
    time_s: np.ndarray   # seconds from the scenario start
    state: np.ndarray    # CarState code the car enters
    lat: np.ndarray
    lon: np.ndarray

    @property
    def cars(self) -> np.ndarray:
        """The car ids, ascending."""
        return np.unique(self.car)

    def spans(self) -> np.ndarray:
        """Index of the first change of each car in :attr:`cars`, then the end."""
        return np.searchsorted(self.car, np.append(self.cars, self.cars[-1] + 1))

    def driving_legs(self) -> pd.DataFrame:
        """One row per driving span: car, state, start/end time and position."""
        same_car = self.car[:-1] == self.car[1:]
        driving = np.isin(self.state[:-1], DRIVING) & same_car
        i = np.flatnonzero(driving)
        return pd.DataFrame({
            "car": self.car[i], "state": np.asarray(STATE_NAMES, object)[self.state[i]],
            "start_s": self.time_s[i], "end_s": self.time_s[i + 1],
            "lat0": self.lat[i], "lon0": self.lon[i], "lat1": self.lat[i + 1],
            "lon1": self.lon[i + 1]})


@dataclass(frozen=True)
class Frames:
    """Positions and states of ``cars`` at ``times_s`` (arrays of shape frames × cars)."""

    times_s: np.ndarray
    cars: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    state: np.ndarray


def read_tracks(run_dir: Path) -> CarTracks:
    """The car state changes of the run in ``run_dir`` (its ``events.parquet``)."""
    path = Path(run_dir) / "events.parquet"
    if not path.is_file():
        raise EvsumoError(f"{run_dir} is not an evsumo run folder: no events.parquet")
    events = pd.read_parquet(path, columns=["time_s", "kind", "state", "car", "lat", "lon"])
    cars = events[(events["kind"] == "car") & (events["car"] >= 0)]
    if cars.empty:
        raise EvsumoError(f"{path}: no car moved in this run (no car events)")
    codes = {name: int(CarState[name]) for name in STATE_NAMES}
    state = cars["state"].astype(str).map(codes)
    if state.isna().any():
        raise EvsumoError(f"{path}: unknown car state {cars['state'][state.isna()].iloc[0]!r}")
    order = np.lexsort((np.arange(len(cars)), cars["car"].to_numpy()))  # stable: by car, time
    return CarTracks(cars["car"].to_numpy(np.int64)[order],
                     cars["time_s"].to_numpy(float)[order],
                     state.to_numpy(np.int8)[order],
                     cars["lat"].to_numpy(float)[order], cars["lon"].to_numpy(float)[order])


def chosen_cars(cars: np.ndarray, max_cars: int | None) -> np.ndarray:
    """At most ``max_cars`` of ``cars``, evenly spread over the ids (all when None)."""
    if max_cars is None or len(cars) <= max_cars:
        return cars
    if max_cars < 1:
        raise EvsumoError(f"--max-cars must be at least 1 (got {max_cars})")
    return cars[np.linspace(0, len(cars) - 1, max_cars).round().astype(int)]


def frames(tracks: CarTracks, times_s: np.ndarray, max_cars: int | None = None) -> Frames:
    """Each chosen car's position and state at each of ``times_s``."""
    times_s = np.asarray(times_s, float)
    cars = chosen_cars(tracks.cars, max_cars)
    spans = tracks.spans()
    index = np.searchsorted(tracks.cars, cars)
    shape = (len(times_s), len(cars))
    lat, lon = np.empty(shape), np.empty(shape)
    state = np.empty(shape, np.int8)
    for k, c in enumerate(index):
        a, b = spans[c], spans[c + 1]
        t = tracks.time_s[a:b]
        i = np.searchsorted(t, times_s, "right") - 1
        before = i < 0
        i = np.maximum(i, 0)
        j = np.minimum(i + 1, b - a - 1)
        s = tracks.state[a:b][i]
        moving = np.isin(s, DRIVING) & (j > i) & ~before
        frac = np.where(moving, (times_s - t[i]) / np.maximum(t[j] - t[i], 1e-9), 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        la, lo = tracks.lat[a:b], tracks.lon[a:b]
        lat[:, k] = la[i] + frac * (la[j] - la[i])
        lon[:, k] = lo[i] + frac * (lo[j] - lo[i])
        state[:, k] = np.where(before, CarState.IDLE, s)
    return Frames(times_s, cars, lat, lon, state)


def frame_times(end_s: float, step_s: float) -> np.ndarray:
    """Frame times every ``step_s`` from 0 to ``end_s`` (inclusive)."""
    if not step_s > 0:
        raise EvsumoError(f"frame step must be positive (got {step_s:g} s)")
    return np.arange(0.0, end_s + 1e-9, step_s)


def with_fcd(shown: Frames, points: pd.DataFrame) -> Frames:
    """``shown`` with SUMO's own positions (fcd rows ``car, time_s, lat, lon``) wherever SUMO
    recorded a car at a frame's time, so a driving car is drawn on its road."""
    if points.empty:
        return shown
    frame = np.searchsorted(shown.times_s, points["time_s"].to_numpy())
    column = np.searchsorted(shown.cars, points["car"].to_numpy())
    ok = ((frame < len(shown.times_s)) & (column < len(shown.cars)))
    ok[ok] &= ((shown.times_s[frame[ok]] == points["time_s"].to_numpy()[ok])
               & (shown.cars[column[ok]] == points["car"].to_numpy()[ok]))
    lat, lon = shown.lat.copy(), shown.lon.copy()
    lat[frame[ok], column[ok]] = points["lat"].to_numpy()[ok]
    lon[frame[ok], column[ok]] = points["lon"].to_numpy()[ok]
    return Frames(shown.times_s, shown.cars, lat, lon, shown.state)
