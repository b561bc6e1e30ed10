"""Write a run folder: tables (Parquet/CSV), KPIs (JSON), plots (PNG).

The writer sees only a :class:`RunReport`, what the run reports about itself; which file each
table goes to is the manifest's (:mod:`evsumo.output.manifest`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.domain.states import TripState
from evsumo.output import plots
from evsumo.output.atomic import atomic_path
from evsumo.output.kpis import compute_kpis
from evsumo.output.manifest import KPIS, RUN_FILES, table_files
from evsumo.view.backdrop import backdrop_for, bounds_of


@dataclass(frozen=True)
class RunReport:
    """What a finished (or stopped) run hands the writer.

    ``tables`` by manifest table name (``events``, ``legs``, ``trips``, ``charging_sessions``,
    ``timeseries``, ``chargers``, optional ``d_trajectory``); ``figures``: the KPI entries the
    run's parts report about themselves (set-up counts, the simulation's counters and energy,
    the travel model's statistics), added after the KPIs computed from the tables.
    """

    tables: dict[str, pd.DataFrame]
    figures: dict
    fleet_size: int
    off_network: int = 0


def write_results(run_dir: Path, report: RunReport, scenario, wall_s: float,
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

    tables = report.tables
    for table, df in tables.items():
        names = table_files(table)
        if not names:
            raise ValueError(f"table {table!r} has no file in evsumo.output.manifest.FILES")
        for name in names:
            with target(name) as part:
                if name.endswith(".csv"):
                    df.to_csv(part, index=False)
                else:
                    df.to_parquet(part, index=False)
    trips, samples, chargers = tables["trips"], tables["timeseries"], tables["chargers"]
    kpis = compute_kpis(trips, tables["legs"], tables["charging_sessions"], samples,
                        report.fleet_size, len(chargers), scenario.duration_h,
                        report.off_network)
    kpis.update(report.figures)
    kpis.update({"partial": partial, "wall_s": float(wall_s),
                 "events": int(len(tables["events"]))})
    if scenario.output.plots and len(samples) > 1:
        with target("fleet_states.png") as part:
            plots.stack_plot(samples, trips, part, scenario)
        done = trips["state"].to_numpy() == TripState.COMPLETED
        with target("pickup_times.png") as part:
            plots.pickup_histogram(trips["pickup_s"].to_numpy()[done] / 60.0, part, scenario)
        c_lat, c_lon = chargers["lat"].to_numpy(float), chargers["lon"].to_numpy(float)
        lat = np.concatenate([trips["pickup_lat"].to_numpy(float), c_lat])
        lon = np.concatenate([trips["pickup_lon"].to_numpy(float), c_lon])
        backdrop = backdrop_for(scenario, bounds_of(lat, lon))
        with target("chargers.png") as part:
            plots.charger_scatter(trips, c_lat, c_lon, part, scenario, backdrop)
    with target(KPIS) as part:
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
