"""The demand of a scenario, from whichever source it names."""

from __future__ import annotations

import math
from datetime import timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.demand.schema import read_trips
from evsumo.demand.synthetic import poisson_trips
from evsumo.errors import EvsumoError
from evsumo.scenario.model import Scenario


def _tlc_files(scenario: Scenario) -> list[Path]:
    d = scenario.demand
    names = list(d.files) + ([d.file] if d.file else [])
    files = [scenario.resolve(n) for n in names]
    if d.tlc_month:
        from evsumo.demand.tlc_download import month_file

        files.append(month_file(d.tlc_month, progress=scenario.output.progress))
    return files


def _zones(scenario: Scenario):
    from evsumo.demand.zones import TaxiZones

    if scenario.demand.zones:
        return TaxiZones.load(scenario.resolve(scenario.demand.zones))
    if scenario.data_dir is None:
        raise EvsumoError("demand: TLC sources need taxi zones: set demand.zones or EVSUMO_DATA")
    return TaxiZones.load(scenario.data_dir / "tlc" / "taxi_zones")


def demand_label(scenario: Scenario) -> str:
    """How messages name the scenario's demand: its file(s), or the synthetic box."""
    d = scenario.demand
    if d.source == "synthetic":
        return "demand.bounds (synthetic demand)"
    if d.source == "file":
        return f"demand.file {scenario.resolve(d.file)}"
    return f"demand.file {', '.join(map(str, _tlc_files(scenario)))} ({d.source})"


def load_demand(scenario: Scenario, rng: np.random.Generator) -> tuple[pd.DataFrame, dict]:
    """The scenario's trip table in ``[0, duration_s)``, and notes on how it was made."""
    d = scenario.demand
    notes: dict = {"demand_source": d.source}
    if d.source == "synthetic":
        trips = poisson_trips(d.rate_per_min, scenario.duration_s, d.bounds, rng)
    elif d.source == "file":
        trips = read_trips(scenario.resolve(d.file))
    elif d.source == "tlc":
        from evsumo.demand.tlc import load_tlc

        trips, report = load_tlc(
            _tlc_files(scenario), start=scenario.start,
            end=scenario.start + timedelta(hours=scenario.duration_h), zones=_zones(scenario),
            rng=rng, lat_percentiles=d.lat_percentiles, lon_percentiles=d.lon_percentiles,
            manhattan_only=d.manhattan_only)
        notes.update({f"demand_dropped_{k}": int(v) for k, v in report.drops.items()})
    else:  # tlc_synth
        from evsumo.demand.tlc_synth import learn_demand

        model = learn_demand(_tlc_files(scenario), _zones(scenario),
                             manhattan_only=d.manhattan_only, rng=rng)
        days = max(1, math.ceil(scenario.duration_h / 24))
        trips = model.generate(d.trips_per_day, days, scenario.start, rng)
        notes["demand_sample_trips"] = int(model.n_sample)
    trips = trips[trips["request_time_s"] < scenario.duration_s].reset_index(drop=True)
    if trips.empty:
        raise EvsumoError(f"{demand_label(scenario)}: no trips in the first "
                          f"{scenario.duration_h:g} h (duration_h)")
    return trips, notes
