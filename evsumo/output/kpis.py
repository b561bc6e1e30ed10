"""The paper's Data Table and the extra KPIs, computed from a run's tables.

Exact definitions are in ``docs/kpis.md``; each function here is one of them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from evsumo.domain.states import TripState

#: (key, label, unit) of the KPIs printed in the table, in the paper's order first.
TABLE = [
    ("avg_trip_time_min", "Average trip time", "min"),
    ("avg_trip_distance_mi", "Average trip distance", "mi"),
    ("avg_pickup_time_min", "Average pickup time", "min"),
    ("avg_time_to_charger_min", "Average time to chargers (arrived)", "min"),
    ("trips_to_charger_per_car_per_hour", "Trips to charger per car per hour (arrived)", ""),
    ("avg_soc", "Average SoC over time over cars", ""),
    ("service_level", "Service level", "%"),
    ("service_level_on_network", "Service level on the network", "%"),
    ("workload_served", "Workload served", "%"),
    ("avg_time_to_charger_all_drives_min", "Time to chargers, every drive", "min"),
    ("drives_to_charger_started_per_car_per_hour", "Drives to charger started per car-hour",
     ""),
    ("final_avg_soc", "Average SoC at the end", ""),
    ("p50_pickup_time_min", "Pickup time p50", "min"),
    ("p90_pickup_time_min", "Pickup time p90", "min"),
    ("avg_queue_wait_min", "Charger queue wait, mean", "min"),
    ("p90_queue_wait_min", "Charger queue wait p90", "min"),
    ("requests_in_demand", "Requests in the demand", ""),
    ("trips_dropped_off_network", "Requests dropped off the network", ""),
    ("requests", "Requests simulated", ""),
    ("completed", "Trips completed", ""),
    ("reneged", "Requests reneged (no car)", ""),
    ("failed", "Trips failed (travel model)", ""),
    ("fleet_size", "Fleet size", ""),
    ("chargers", "Chargers (stations)", ""),
]


def _mean(x) -> float:
    x = np.asarray(x, float)
    return float(np.nanmean(x)) if x.size and np.isfinite(x).any() else float("nan")


def _pct(x, q) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else float("nan")


def compute_kpis(trips: pd.DataFrame, legs: pd.DataFrame, sessions: pd.DataFrame,
                 samples: pd.DataFrame, fleet_size: int, n_chargers: int,
                 duration_h: float, off_network: int = 0) -> dict:
    """Every KPI of the run as a flat dict of numbers; ``off_network``: requests of the
    demand dropped before the run (an end off the road network), not in ``trips``."""
    state = trips["state"].to_numpy()
    done = state == TripState.COMPLETED
    pickup_min = trips["pickup_s"].to_numpy()[done] / 60.0
    pickups = legs[legs["leg"] == "pickup"]
    pickups = pickups[np.isin(pickups["trip"].to_numpy(), np.flatnonzero(done))]
    to_charger = legs[legs["leg"] == "to_charger"]
    arrived = to_charger[to_charger["outcome"] == "arrived"]
    car_hours = fleet_size * duration_h
    plugged = sessions[np.isfinite(sessions["plug_s"].to_numpy(float))]
    wait_min = (plugged["plug_s"] - plugged["arrive_s"]).to_numpy(float) / 60.0
    requested_mi = trips["requested_mi"].to_numpy()
    return {
        "avg_trip_time_min": _mean(trips["drive_s"].to_numpy()[done] / 60.0),
        "avg_trip_distance_mi": _mean(trips["drive_mi"].to_numpy()[done]),
        "avg_requested_trip_time_min": _mean(trips["requested_s"].to_numpy() / 60.0),
        "avg_requested_trip_distance_mi": _mean(requested_mi),
        "avg_pickup_time_min": _mean(pickup_min),
        "avg_pickup_estimate_min": _mean(pickups["estimate_s"].to_numpy(float) / 60.0),
        "avg_time_to_charger_min": _mean((arrived["end_s"] - arrived["start_s"]) / 60.0),
        "avg_time_to_charger_all_drives_min": _mean(
            (to_charger["end_s"] - to_charger["start_s"]) / 60.0),
        "trips_to_charger_per_car_per_hour": len(arrived) / car_hours,
        "drives_to_charger_started_per_car_per_hour": len(to_charger) / car_hours,
        "avg_soc": _mean(samples["avg_soc"]),
        "final_avg_soc": float(samples["avg_soc"].iloc[-1]) if len(samples) else float("nan"),
        "service_level": float(done.sum() / (len(trips) + off_network)) * 100.0,
        "service_level_on_network": float(done.mean()) * 100.0,
        "workload_served": float(requested_mi[done].sum() / requested_mi.sum()) * 100.0,
        "p50_pickup_time_min": _pct(pickup_min, 50),
        "p90_pickup_time_min": _pct(pickup_min, 90),
        "avg_queue_wait_min": _mean(wait_min),
        "p90_queue_wait_min": _pct(wait_min, 90),
        "requests_in_demand": int(len(trips) + off_network),
        "requests": int(len(trips)),
        "completed": int(done.sum()),
        "reneged": int((state == TripState.RENEGED).sum()),
        "failed": int((state == TripState.FAILED).sum()),
        "fleet_size": int(fleet_size),
        "chargers": int(n_chargers),
        "charges_full": int((sessions["outcome"] == "full").sum()),
        "charges_interrupted": int((sessions["outcome"] == "interrupted").sum()),
        "left_queue": int((sessions["outcome"] == "left_queue").sum()),
        "drives_to_charger_interrupted": int((to_charger["outcome"] == "interrupted").sum()),
    }


def format_table(kpis: dict) -> str:
    """The KPIs as an aligned two-column text table."""
    rows = []
    for key, label, unit in TABLE:
        value = kpis.get(key)
        if value is None:
            continue
        if isinstance(value, int):
            text = f"{value:,}"
        elif unit == "%":
            text = f"{value:.2f}%"
        else:
            text = f"{value:.2f}" + (f" {unit}" if unit else "")
        rows.append((label, text))
    width = max(len(label) for label, _ in rows)
    line = "-" * (width + 16)
    body = "\n".join(f"{label:<{width}}  {text:>12}" for label, text in rows)
    return f"{line}\n{body}\n{line}"
