"""Append-only records of a run: event log, driven legs, charge sessions, trip outcomes.

The simulation writes every record through a method whose arguments are the record's column
names (``rec.leg(car=..., kind=...)``) and reads nothing back; the tables come out at the end.
"""

from __future__ import annotations

from array import array

import numpy as np
import pandas as pd

from evsumo.domain.states import TripState

EVENT_COLUMNS = ["time_s", "kind", "state", "car", "trip", "charger", "soc", "lat", "lon"]
#: each table's columns and their types: a table without rows keeps them (and so does its file)
LEG_DTYPES = {"car": "int64", "trip": "int64", "charger": "int64", "leg": "category",
              "start_s": "float64", "end_s": "float64", "distance_mi": "float64",
              "estimate_mi": "float64", "estimate_s": "float64", "outcome": "category"}
SESSION_DTYPES = {"car": "int64", "charger": "int64", "arrive_s": "float64",
                  "plug_s": "float64", "end_s": "float64", "kwh": "float64",
                  "outcome": "category"}
SAMPLE_DTYPES = {"time_s": "float64", "idle": "int64", "driving_without_passenger": "int64",
                 "driving_with_passenger": "int64", "driving_to_charger": "int64",
                 "waiting_for_charger": "int64", "charging": "int64", "avg_soc": "float64",
                 "busy_chargers": "int64", "queued_cars": "int64"}
LEG_COLUMNS = list(LEG_DTYPES)
SESSION_COLUMNS = list(SESSION_DTYPES)
SAMPLE_COLUMNS = list(SAMPLE_DTYPES)


def _categories(names) -> pd.Index:
    # string-typed even when empty: Parquet keeps an empty category column as one only then
    return pd.Index(sorted(set(names)), dtype=str)


def _typed_table(rows: list[tuple], dtypes: dict[str, str]) -> pd.DataFrame:
    """``rows`` as a table whose columns have ``dtypes``, also when there are no rows."""
    # Column by column from the transposed rows, categories through a dict of codes: building
    # a frame of object columns from the row tuples first took three times as long.
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(dtypes)
    data = {}
    for values, (col, dtype) in zip(columns, dtypes.items(), strict=True):
        if dtype == "category":
            names = _categories(set(values))
            code = {name: i for i, name in enumerate(names)}
            codes = np.fromiter(map(code.__getitem__, values), np.int32, len(values))
            data[col] = pd.Categorical.from_codes(codes, names)
        else:
            data[col] = np.array(values, dtype)
    return pd.DataFrame(data, columns=list(dtypes))


class Recorder:
    """Collects rows during the run (cheap) and turns them into tables at the end.

    The event log and the legs, the longest tables (millions and hundreds of thousands of
    rows), are kept in typed columns (``array``) with their names (``(kind, state)``, a leg's
    kind and outcome) as small codes: building the table is then a copy, where converting the
    row tuples took seconds.
    """

    def __init__(self, n_trips: int):
        self._event_floats = array("d")     # time_s, soc, lat, lon
        self._event_ints = array("q")       # (kind, state) code, car, trip, charger
        self._event_codes: dict[tuple[str, str], int] = {}
        self._leg_floats = array("d")       # start_s, end_s, distance_mi, estimate_mi, estimate_s
        self._leg_ints = array("q")         # car, trip, charger, kind code, outcome code
        self._leg_codes: tuple[dict[str, int], dict[str, int]] = ({}, {})   # kinds, outcomes
        self._sessions: list[tuple] = []
        self._samples: list[tuple] = []
        self.trip_state = np.full(n_trips, -1, np.int8)
        self.trip_car = np.full(n_trips, -1, np.int32)
        self.trip_reason = np.full(n_trips, "", object)
        self.trip_pickup_s = np.full(n_trips, np.nan)
        self.trip_drive_s = np.full(n_trips, np.nan)
        self.trip_drive_mi = np.full(n_trips, np.nan)

    def event(self, time_s: float, kind: str, state: str, car: int = -1, trip: int = -1,
              charger: int = -1, soc: float = np.nan, lat: float = np.nan,
              lon: float = np.nan) -> None:
        """One state change of a car, trip or charger."""
        code = self._event_codes.get((kind, state))
        if code is None:
            code = self._event_codes[(kind, state)] = len(self._event_codes)
        self._event_floats.extend((time_s, soc, lat, lon))
        self._event_ints.extend((code, car, trip, charger))

    def leg(self, car: int, trip: int, charger: int, kind: str, start_s: float, end_s: float,
            distance_mi: float, estimate_mi: float, estimate_s: float, outcome: str) -> None:
        """One driven leg (``kind``: pickup, trip or to_charger) and how it ended."""
        kinds, outcomes = self._leg_codes
        k = kinds.get(kind)
        if k is None:
            k = kinds[kind] = len(kinds)
        o = outcomes.get(outcome)
        if o is None:
            o = outcomes[outcome] = len(outcomes)
        self._leg_floats.extend((start_s, end_s, distance_mi, estimate_mi, estimate_s))
        self._leg_ints.extend((car, trip, charger, k, o))

    def session(self, car: int, charger: int, arrive_s: float, plug_s: float, end_s: float,
                kwh: float, outcome: str) -> None:
        """One visit to a station: arrival, plug-in (NaN if never plugged), end, energy."""
        self._sessions.append((car, charger, arrive_s, plug_s, end_s, kwh, outcome))

    def sample(self, time_s: float, cars_per_state: list[int], avg_soc: float,
               busy_chargers: int, queued_cars: int) -> None:
        """One row of the time series: cars per state (in state order), average SoC, stations
        with every post taken, cars queued."""
        self._samples.append((time_s, *cars_per_state, avg_soc, busy_chargers, queued_cars))

    def event_table(self) -> pd.DataFrame:
        """The event log, one row per state change (:data:`EVENT_COLUMNS`)."""
        # Ctrl-C between event()'s two extends leaves one half-written row: drop it.
        rows = min(len(self._event_floats), len(self._event_ints)) // 4
        floats = np.frombuffer(self._event_floats, np.float64)[:4 * rows].reshape(-1, 4)
        ints = np.frombuffer(self._event_ints, np.int64)[:4 * rows].reshape(-1, 4)
        pairs = sorted(self._event_codes, key=self._event_codes.get)  # type: ignore[arg-type]
        codes = ints[:, 0]
        columns = {"time_s": floats[:, 0].copy()}
        for i, col in enumerate(("kind", "state")):
            names = _categories(pair[i] for pair in pairs)
            lookup = np.array([names.get_loc(pair[i]) for pair in pairs], np.int8)
            columns[col] = pd.Categorical.from_codes(lookup[codes], names)
        for i, col in enumerate(("car", "trip", "charger"), start=1):
            columns[col] = ints[:, i].astype(np.int32)
        for i, col in enumerate(("soc", "lat", "lon"), start=1):
            columns[col] = floats[:, i].copy()
        return pd.DataFrame(columns, columns=EVENT_COLUMNS)

    def leg_table(self) -> pd.DataFrame:
        """Every driven leg (:data:`LEG_COLUMNS`; ``leg`` is the kind)."""
        rows = min(len(self._leg_floats) // 5, len(self._leg_ints) // 5)   # as event_table
        floats = np.frombuffer(self._leg_floats, np.float64)[:5 * rows].reshape(-1, 5)
        ints = np.frombuffer(self._leg_ints, np.int64)[:5 * rows].reshape(-1, 5)
        columns: dict = {col: ints[:, i].copy() for i, col in enumerate(("car", "trip", "charger"))}
        for i, (col, codes) in enumerate(zip(("leg", "outcome"), self._leg_codes, strict=True)):
            names = _categories(codes)
            lookup = np.array([names.get_loc(name) for name in codes], np.int32)
            columns[col] = pd.Categorical.from_codes(lookup[ints[:, 3 + i]], names)
        for i, col in enumerate(("start_s", "end_s", "distance_mi", "estimate_mi", "estimate_s")):
            columns[col] = floats[:, i].copy()
        return pd.DataFrame(columns, columns=LEG_COLUMNS)

    def session_table(self) -> pd.DataFrame:
        """Every charging session (:data:`SESSION_COLUMNS`)."""
        return _typed_table(self._sessions, SESSION_DTYPES)

    def sample_table(self) -> pd.DataFrame:
        """The time series (:data:`SAMPLE_COLUMNS`)."""
        return _typed_table(self._samples, SAMPLE_DTYPES)

    def trip_table(self, trips: pd.DataFrame, requested_mi: np.ndarray,
                   requested_s: np.ndarray) -> pd.DataFrame:
        """``trips`` (the table the run simulated) with each request's outcome, car, and the
        times and miles it was served with and asked for."""
        names = ["NONE"] + [s.name for s in sorted(TripState)]   # by code + 1: -1 is NONE
        assert [int(s) for s in sorted(TripState)] == list(range(len(TripState)))
        out = trips.copy()
        out["state"] = self.trip_state
        labels = np.array(names, dtype=object)[self.trip_state.astype(np.intp) + 1]
        out["outcome"] = pd.Categorical(labels)
        out["reason"] = self.trip_reason
        out["car"] = self.trip_car
        out["pickup_s"] = self.trip_pickup_s
        out["drive_s"] = self.trip_drive_s
        out["drive_mi"] = self.trip_drive_mi
        out["requested_mi"] = requested_mi
        out["requested_s"] = requested_s
        return out
