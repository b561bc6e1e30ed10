"""Append-only records of a run: event log, driven legs, charge sessions, trip outcomes."""

from __future__ import annotations

from array import array

import numpy as np
import pandas as pd

EVENT_COLUMNS = ["time_s", "kind", "state", "car", "trip", "charger", "soc", "lat", "lon"]
LEG_COLUMNS = ["car", "trip", "charger", "leg", "start_s", "end_s", "distance_mi",
               "estimate_mi", "estimate_s", "outcome"]
SESSION_COLUMNS = ["car", "charger", "arrive_s", "plug_s", "end_s", "kwh", "outcome"]
SAMPLE_COLUMNS = ["time_s", "idle", "driving_without_passenger", "driving_with_passenger",
                  "driving_to_charger", "waiting_for_charger", "charging", "avg_soc",
                  "busy_chargers", "queued_cars"]


class Recorder:
    """Collects rows during the run (cheap) and turns them into tables at the end.

    The event log, by far the longest table (millions of rows), is kept in typed columns
    (``array``) with ``(kind, state)`` as a small code: building the table is then a copy,
    where converting millions of row tuples took seconds.
    """

    def __init__(self, n_trips: int):
        self._event_floats = array("d")     # time_s, soc, lat, lon
        self._event_ints = array("q")       # (kind, state) code, car, trip, charger
        self._event_codes: dict[tuple[str, str], int] = {}
        self.legs: list[tuple] = []
        self.sessions: list[tuple] = []
        self.samples: list[tuple] = []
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

    def event_table(self) -> pd.DataFrame:
        floats = np.frombuffer(self._event_floats, np.float64).reshape(-1, 4)
        ints = np.frombuffer(self._event_ints, np.int64).reshape(-1, 4)
        pairs = sorted(self._event_codes, key=self._event_codes.get)  # type: ignore[arg-type]
        codes = ints[:, 0]
        columns = {"time_s": floats[:, 0].copy()}
        for i, col in enumerate(("kind", "state")):
            names = sorted({pair[i] for pair in pairs})
            lookup = np.array([names.index(pair[i]) for pair in pairs], np.int8)
            columns[col] = pd.Categorical.from_codes(lookup[codes], names)
        for i, col in enumerate(("car", "trip", "charger"), start=1):
            columns[col] = ints[:, i].astype(np.int32)
        for i, col in enumerate(("soc", "lat", "lon"), start=1):
            columns[col] = floats[:, i].copy()
        return pd.DataFrame(columns, columns=EVENT_COLUMNS)

    def leg_table(self) -> pd.DataFrame:
        df = pd.DataFrame.from_records(self.legs, columns=LEG_COLUMNS)
        df["leg"] = df["leg"].astype("category")
        df["outcome"] = df["outcome"].astype("category")
        return df

    def session_table(self) -> pd.DataFrame:
        df = pd.DataFrame.from_records(self.sessions, columns=SESSION_COLUMNS)
        df["outcome"] = df["outcome"].astype("category")
        return df

    def sample_table(self) -> pd.DataFrame:
        return pd.DataFrame.from_records(self.samples, columns=SAMPLE_COLUMNS)
