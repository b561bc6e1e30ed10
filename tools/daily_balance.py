"""Per-day figures of a run folder: service, reneges, energy driven and charged, SoC, states.

    python tools/daily_balance.py RUN_DIR [RUN_DIR ...] [--hourly]

Reads the tables a run writes (trips, legs, charging_sessions, events, timeseries, chargers.csv,
scenario.toml) and prints, per simulated day (24 h from the run's start), one Markdown table:

* requests of the day, the share completed, reneges by reason, mean pickup of completed trips;
* energy driven (legs ending that day, by kind) and charged (each charging session spread
  evenly over its plugged time, which is exact at a constant rate), beside the chargers'
  capacity (stations × posts × kW × 24 h) and the fleet's energy at 00:00;
* mean SoC at 00:00 and 06:00 and its lowest 1-min sample, mean cars per state, queued cars;
* charging sessions by outcome, matches by the car's state (an interrupt is a match);
* the night's drives to a charger (arrived 00:00–06:00): their mean miles and the share that
  went to a remote station (fewer than one pickup an hour within a 10-minute pickup);
* where the fleet stands: at 06:00 the share of cars in the densest pickup cells (0.01° cells
  holding 80% of the run's pickups; 06:00 is after the night's charging, before the peak), and
  the share of cars that are idle at a station site; at 18:00 (the evening peak) the idle
  cars and those idle for 6 h or more (parked where no request reaches them), with their sites.

``--hourly`` adds, per day, the service level and the mean SoC of each clock hour.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

DAY_S = 86400.0
CELL_DEG = 0.01
DENSE_SHARE = 0.8
PEAK_H = 18          # the evening peak, when the fleet is shortest
PARKED_H = 6         # idle this long at the peak: parked where no request comes
REMOTE_MIN = 10.0    # a station is remote with < 1 pickup an hour within this pickup time
EARTH_MI = 3958.8
STATES = ["idle", "driving_without_passenger", "driving_with_passenger", "driving_to_charger",
          "waiting_for_charger", "charging"]


def _cells(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    return np.floor(lat / CELL_DEG).astype(np.int64) * 100_000 + np.floor(lon / CELL_DEG).astype(
        np.int64)


def dense_pickup_cells(trips: pd.DataFrame) -> set[int]:
    """The fewest 0.01° cells that hold ``DENSE_SHARE`` of the run's pickups."""
    counts = pd.Series(_cells(trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy()))
    counts = counts.value_counts()
    keep = counts.cumsum() <= DENSE_SHARE * counts.sum()
    return set(counts.index[keep | keep.shift(1, fill_value=True)].tolist())


def remote_stations(stations: pd.DataFrame, trips: pd.DataFrame, travel: dict,
                    days: int) -> np.ndarray:
    """Stations with fewer than one pickup an hour within a ``REMOTE_MIN``-minute pickup
    (straight line × the correction factor at the travel speed)."""
    lat_ref = float(np.radians(trips.pickup_lat.mean()))

    def xy(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        return np.c_[np.radians(lon) * EARTH_MI * np.cos(lat_ref), np.radians(lat) * EARTH_MI]

    radius = REMOTE_MIN / 60.0 * travel["speed_mph"] / travel["correction_factor"]
    tree = cKDTree(xy(trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy()))
    near = tree.query_ball_point(xy(stations.lat.to_numpy(), stations.lon.to_numpy()), radius,
                                 return_length=True)
    return np.asarray(near) / (24.0 * days) < 1.0


def positions_at(events: pd.DataFrame, time_s: float) -> pd.DataFrame:
    """Each car's last recorded state and position at ``time_s`` (a car driving is shown at
    the start of its leg)."""
    past = events[events.time_s <= time_s]
    return past.groupby("car").tail(1).set_index("car")


def _split_sessions(sessions: pd.DataFrame, days: int) -> np.ndarray:
    """kWh charged per day, each session spread evenly over [plug_s, end_s]."""
    out = np.zeros(days)
    s = sessions[sessions.kwh > 0]
    plug, end, kwh = s.plug_s.to_numpy(), s.end_s.to_numpy(), s.kwh.to_numpy()
    length = np.maximum(end - plug, 1e-9)
    for d in range(days):
        lo, hi = d * DAY_S, (d + 1) * DAY_S
        overlap = np.clip(np.minimum(end, hi) - np.maximum(plug, lo), 0, None)
        out[d] = float((kwh * overlap / length).sum())
    return out


def _where_the_fleet_stands(car_events: pd.DataFrame, day: int, horizon_s: float,
                            dense: set[int], station_xy: set) -> list[tuple[str, object]]:
    """At 06:00: cars in the dense pickup cells, cars idle at a station; at the evening peak:
    idle cars, those idle for ``PARKED_H`` hours or more and their sites (– past the horizon)."""
    morning, peak = day * DAY_S + 6 * 3600, day * DAY_S + PEAK_H * 3600
    rows: list[tuple[str, object]] = []
    if morning <= horizon_s:
        pos = positions_at(car_events, morning)
        cells = _cells(pos.lat.to_numpy(), pos.lon.to_numpy())
        idle = pos[pos.state.astype(str) == "IDLE"]
        at_station = sum((round(a, 6), round(b, 6)) in station_xy
                         for a, b in zip(idle.lat, idle.lon, strict=True))
        rows += [("06:00 cars in dense pickup cells %",
                  100.0 * np.isin(cells, list(dense)).mean()),
                 ("06:00 cars idle at a station %", 100.0 * at_station / len(pos))]
    else:
        rows += [("06:00 cars in dense pickup cells %", np.nan),
                 ("06:00 cars idle at a station %", np.nan)]
    names = [f"{PEAK_H}:00 cars idle", f"{PEAK_H}:00 cars idle ≥ {PARKED_H} h",
             f"{PEAK_H}:00 cars idle ≥ {PARKED_H} h, sites"]
    if peak > horizon_s:
        return rows + [(n, np.nan) for n in names]
    pos = positions_at(car_events, peak)
    idle = pos[pos.state.astype(str) == "IDLE"]
    parked = idle[peak - idle.time_s >= PARKED_H * 3600]
    sites = parked.groupby([parked.lat.round(5), parked.lon.round(5)]).ngroups
    return rows + list(zip(names, [len(idle), len(parked), int(sites)], strict=True))


def daily_table(run: Path) -> tuple[pd.DataFrame, dict]:
    """Rows: figures; columns: day 1, day 2, ... of one run folder."""
    scen = tomllib.loads((run / "scenario.toml").read_text())
    fleet_cfg = scen["fleet"]
    kwh_per_mi = fleet_cfg["consumption_wh_per_mi"] / 1000.0
    battery, rate = fleet_cfg["battery_kwh"], fleet_cfg["charge_rate_kw"]
    trips = pd.read_parquet(run / "trips.parquet")
    legs = pd.read_parquet(run / "legs.parquet")
    sessions = pd.read_parquet(run / "charging_sessions.parquet")
    ts = pd.read_parquet(run / "timeseries.parquet")
    stations = pd.read_csv(run / "chargers.csv")
    events = pd.read_parquet(run / "events.parquet",
                             columns=["time_s", "kind", "state", "car", "lat", "lon"])
    interrupts = events[events.kind == "interrupt"]
    car_events = events[(events.kind == "car") & (events.car >= 0)]
    fleet = int(ts[STATES].iloc[0].sum())
    horizon_s = scen["duration_h"] * 3600.0
    days = int(np.ceil(horizon_s / DAY_S))
    capacity = float(stations.posts.sum()) * rate * 24.0
    dense = dense_pickup_cells(trips)
    station_xy = {(round(a, 6), round(b, 6)) for a, b in zip(stations.lat, stations.lon,
                                                             strict=True)}

    remote = remote_stations(stations, trips, scen["travel"], days)
    arrived = legs[(legs.leg == "to_charger") & (legs.outcome == "arrived")].copy()
    arrived["day"] = (arrived.end_s // DAY_S).astype(int)
    arrived["hour"] = (arrived.end_s % DAY_S) // 3600
    arrived["remote"] = remote[arrived.charger.to_numpy()]

    t_day = (trips.request_time_s // DAY_S).astype(int)
    leg_day = (legs.end_s // DAY_S).clip(upper=days - 1).astype(int)
    ses_day = (sessions.end_s // DAY_S).clip(upper=days - 1).astype(int)
    int_day = (interrupts.time_s // DAY_S).clip(upper=days - 1).astype(int)
    ts_day = (ts.time_s // DAY_S).astype(int)
    charged = _split_sessions(sessions, days)
    rows: dict[str, list] = {}

    def put(name: str, value) -> None:
        rows.setdefault(name, []).append(value)

    for d in range(days):
        day_trips = trips[t_day == d]
        done = day_trips.outcome == "COMPLETED"
        put("requests", len(day_trips))
        put("service %", 100.0 * done.mean() if len(day_trips) else np.nan)
        for reason in ("pickup_over_max", "no_feasible_car", "no_car"):
            put(f"reneged: {reason}", int((day_trips.reason == reason).sum()))
        put("mean pickup min (completed)", day_trips.pickup_s[done].mean() / 60.0)
        day_legs = legs[leg_day == d]
        driven = {k: float(day_legs.distance_mi[day_legs.leg == k].sum()) * kwh_per_mi
                  for k in ("pickup", "trip", "to_charger")}
        for k, v in driven.items():
            put(f"kWh driven: {k}", v)
        put("kWh driven: total", sum(driven.values()))
        put("kWh charged", charged[d])
        put("kWh charged − driven", charged[d] - sum(driven.values()))
        day_share = min(DAY_S, horizon_s - d * DAY_S) / DAY_S     # the last day may be short
        put("charged / charger capacity %", 100.0 * charged[d] / (capacity * day_share))
        at = ts[ts_day == d]
        put("fleet kWh at 00:00", float(at.avg_soc.iloc[0]) * battery * fleet)
        put("mean SoC at 00:00", float(at.avg_soc.iloc[0]))
        six = at[at.time_s >= d * DAY_S + 6 * 3600]
        put("mean SoC at 06:00", float(six.avg_soc.iloc[0]) if len(six) else np.nan)
        put("lowest mean SoC (hour)", f"{at.avg_soc.min():.3f} "
            f"({(at.time_s[at.avg_soc.idxmin()] % DAY_S) / 3600:.1f} h)")
        for s in STATES:
            put(f"mean cars {s.replace('_', ' ')}", float(at[s].mean()))
        put("mean / max queued cars", f"{at.queued_cars.mean():.1f} / {at.queued_cars.max()}")
        day_ses = sessions[ses_day == d]
        for outcome in ("full", "interrupted", "left_queue"):
            put(f"sessions {outcome}", int((day_ses.outcome == outcome).sum()))
        day_int = interrupts[int_day == d].state.astype(str)
        matched = int(done.sum()) + int(((day_trips.outcome == "FAILED")).sum())
        from_charging = {k: int((day_int == k.upper()).sum())
                         for k in ("driving_to_charger", "charging", "waiting_for_charger")}
        put("matched from idle", matched - sum(from_charging.values()))
        for k, v in from_charging.items():
            put(f"matched from {k.replace('_', ' ')}", v)
        night = arrived[(arrived.day == d) & (arrived.hour < 6)]
        put("drives to a charger arrived 00–06 h", len(night))
        put("  mean mi", float(night.distance_mi.mean()) if len(night) else np.nan)
        put("  to a remote station %", 100.0 * float(night.remote.mean()) if len(night)
            else np.nan)
        for name, value in _where_the_fleet_stands(car_events, d, horizon_s, dense, station_xy):
            put(name, value)
    info = {"fleet": fleet, "stations": len(stations), "posts": int(stations.posts.sum()),
            "charger capacity kWh/day": capacity,
            "stations in dense pickup cells": int(np.isin(
                _cells(stations.lat.to_numpy(), stations.lon.to_numpy()), list(dense)).sum()),
            "dense pickup cells": len(dense), "remote stations": int(remote.sum())}
    table = pd.DataFrame(rows, index=[f"day {d + 1}" for d in range(days)]).T
    return table, info


def hourly_table(run: Path) -> pd.DataFrame:
    """Service % and mean SoC per clock hour (rows) and day (columns)."""
    trips = pd.read_parquet(run / "trips.parquet", columns=["request_time_s", "outcome"])
    ts = pd.read_parquet(run / "timeseries.parquet", columns=["time_s", "avg_soc"])
    day = (trips.request_time_s // DAY_S).astype(int) + 1
    hour = ((trips.request_time_s % DAY_S) // 3600).astype(int)
    service = (100.0 * (trips.outcome == "COMPLETED")).groupby([hour, day]).mean().unstack()
    tday = (ts.time_s // DAY_S).astype(int) + 1
    thour = ((ts.time_s % DAY_S) // 3600).astype(int)
    soc = ts.avg_soc.groupby([thour, tday]).mean().unstack()
    service.columns = [f"service % day {c}" for c in service.columns]
    soc.columns = [f"SoC day {c}" for c in soc.columns]
    out = pd.concat([service, soc], axis=1)
    out.index.name = "hour"
    return out


def _fmt(value, percent: bool = False) -> str:
    if isinstance(value, str):
        return value
    if percent and np.isfinite(value):
        return f"{value:.1f}"
    if not np.isfinite(value):
        return "–"
    if isinstance(value, (int, np.integer)) or float(value).is_integer():
        return f"{int(value):,}"
    if abs(value) >= 100:
        return f"{value:,.0f}"
    return f"{value:.3f}" if abs(value) < 1 else f"{value:.1f}"


def markdown(df: pd.DataFrame) -> str:
    """A small Markdown table (no tabulate dependency)."""
    head = [df.index.name or ""] + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" + "---:|" * len(df.columns)]
    for name, row in df.iterrows():
        cells = [_fmt(v, "%" in str(name)) for v in row]
        lines.append("| " + " | ".join([str(name), *cells]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders")
    parser.add_argument("--hourly", action="store_true", help="service and SoC per hour too")
    args = parser.parse_args(argv)
    for run in args.runs:
        if not (run / "kpis.json").is_file():
            print(f"error: {run} is not a finished run folder (no kpis.json)", file=sys.stderr)
            return 2
        table, info = daily_table(run)
        print(f"## {run}\n")
        print(", ".join(f"{k}: {_fmt(v)}" for k, v in info.items()) + "\n")
        print(markdown(table) + "\n")
        if args.hourly:
            print(markdown(hourly_table(run)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
