"""Write a run folder: tables (Parquet/CSV), KPIs (JSON), plots (PNG)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.domain.states import TripState
from evsumo.output import plots
from evsumo.output.atomic import atomic_path
from evsumo.output.kpis import compute_kpis
from evsumo.output.manifest import RUN_FILES
from evsumo.view.backdrop import backdrop_for, bounds_of


def trip_table(sim, trips: pd.DataFrame) -> pd.DataFrame:
    """One row per request: its outcome, car, and the times and miles it was served with."""
    d, rec = sim.demand, sim.rec
    names = {int(s): s.name for s in TripState}
    _, requested_s = sim.travel.estimate(d.pickup_lat, d.pickup_lon, d.dropoff_lat, d.dropoff_lon)
    if d.recorded_s is not None:
        requested_s = np.where(np.isfinite(d.recorded_s), d.recorded_s, requested_s)
    out = trips.copy()
    out["state"] = rec.trip_state
    out["outcome"] = pd.Categorical([names.get(int(s), "NONE") for s in rec.trip_state])
    out["reason"] = rec.trip_reason
    out["car"] = rec.trip_car
    out["pickup_s"] = rec.trip_pickup_s
    out["drive_s"] = rec.trip_drive_s
    out["drive_mi"] = rec.trip_drive_mi
    out["requested_mi"] = d.trip_mi
    out["requested_s"] = requested_s
    return out


def write_results(run_dir: Path, sim, scenario, trips: pd.DataFrame, wall_s: float,
                  partial: bool = False) -> dict:
    """Write every table, the plots and then the KPIs; return the KPIs.

    Each file is written under a temporary name and renamed (:mod:`evsumo.output.atomic`), and
    ``kpis.json`` comes last: a folder with ``kpis.json`` holds every file of the run.
    """
    run_dir = Path(run_dir)

    def target(name: str):
        if name not in RUN_FILES:  # the manifest module lists every file a run writes
            raise ValueError(f"{name} is not in evsumo.output.manifest.RUN_FILES")
        return atomic_path(run_dir / name)

    def table_to(df: pd.DataFrame, name: str) -> None:
        with target(name) as part:
            if name.endswith(".csv"):
                df.to_csv(part, index=False)
            else:
                df.to_parquet(part, index=False)

    events = sim.rec.event_table()
    legs = sim.rec.leg_table()
    sessions = sim.rec.session_table()
    samples = sim.rec.sample_table()
    table = trip_table(sim, trips)
    table_to(events, "events.parquet")
    table_to(legs, "legs.parquet")
    table_to(sessions, "charging_sessions.parquet")
    table_to(table, "trips.parquet")
    table_to(samples, "timeseries.parquet")
    table_to(samples, "timeseries.csv")
    table_to(pd.DataFrame({"lat": sim.chargers.lat, "lon": sim.chargers.lon,
                           "posts": sim.chargers.posts}), "chargers.csv")
    trajectory = getattr(sim.policies.selector, "trajectory", None)
    if trajectory is not None:
        table_to(pd.DataFrame(trajectory, columns=["time_s", "d"]), "d_trajectory.csv")
    kpis = compute_kpis(table, legs, sessions, samples, sim.fleet.size, sim.chargers.size,
                        scenario.duration_h, sim.counters.get("trips_dropped_off_network", 0))
    kpis.update(sim.counters)
    kpis.update(sim.travel.stats())
    kpis.update({
        "travel_model": sim.travel.name,
        "partial": partial,
        "sim_time_s": float(sim.env.now),
        "wall_s": float(wall_s),
        "events": int(len(events)),
        "energy_initial_kwh": float(sim.fleet.initial_kwh.sum()),
        "energy_charged_kwh": float(sim.fleet.charged_kwh.sum()),
        "energy_consumed_kwh": float(sim.fleet.consumed_kwh.sum()),
        "energy_final_kwh": float(sim.fleet.soc.sum() * sim.fleet.battery_kwh),
    })
    if trajectory is not None:
        kpis["adaptive_d_max"] = int(max(d for _, d in trajectory))
    if scenario.output.plots and len(samples) > 1:
        with target("fleet_states.png") as part:
            plots.stack_plot(samples, table, part, scenario)
        done = table["state"].to_numpy() == TripState.COMPLETED
        with target("pickup_times.png") as part:
            plots.pickup_histogram(table["pickup_s"].to_numpy()[done] / 60.0, part, scenario)
        lat = np.concatenate([table["pickup_lat"].to_numpy(float), sim.chargers.lat])
        lon = np.concatenate([table["pickup_lon"].to_numpy(float), sim.chargers.lon])
        backdrop = backdrop_for(scenario, bounds_of(lat, lon))
        with target("chargers.png") as part:
            plots.charger_scatter(table, sim.chargers.lat, sim.chargers.lon, part, scenario,
                                  backdrop)
    with target("kpis.json") as part:
        part.write_text(json.dumps(_plain(kpis), indent=2) + "\n")
    return kpis


def _plain(kpis: dict) -> dict:
    """JSON-safe values (NaN becomes null)."""
    out = {}
    for k, v in kpis.items():
        if isinstance(v, (np.integer,)):
            v = int(v)
        elif isinstance(v, (float, np.floating)):
            v = None if not np.isfinite(v) else float(v)
        out[k] = v
    return out
