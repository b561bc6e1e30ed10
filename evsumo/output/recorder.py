"""Append-only records of a run: event log, driven legs, charge sessions, trip outcomes."""

from __future__ import annotations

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
    """Collects rows as tuples during the run (cheap) and turns them into tables at the end."""

    def __init__(self, n_trips: int):
        self.events: list[tuple] = []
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
        self.events.append((time_s, kind, state, car, trip, charger, soc, lat, lon))

    def event_table(self) -> pd.DataFrame:
        df = pd.DataFrame.from_records(self.events, columns=EVENT_COLUMNS)
        for col in ("kind", "state"):
            df[col] = df[col].astype("category")
        for col in ("car", "trip", "charger"):
            df[col] = df[col].astype(np.int32)
        return df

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
