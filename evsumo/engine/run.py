"""Run one scenario end to end: prepare, simulate, write the run folder."""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import simpy

from evsumo.demand.sources import load_demand
from evsumo.domain.fleet import Chargers
from evsumo.engine import setup
from evsumo.engine.simulation import Simulation
from evsumo.errors import EvsumoError
from evsumo.output.recorder import Recorder
from evsumo.output.results import write_results
from evsumo.scenario.load import write_scenario
from evsumo.scenario.model import Scenario
from evsumo.travel.factory import make_travel


@dataclass(frozen=True)
class RunResult:
    """Where a run's files are, its KPIs, and how long it took."""

    run_dir: Path
    kpis: dict
    wall_s: float


#: what a run writes into its folder (SUMO's files all start with ``sumo_``).
RUN_FILES = ("scenario.toml", "kpis.json", "events.parquet", "legs.parquet",
             "charging_sessions.parquet", "trips.parquet", "timeseries.parquet", "timeseries.csv",
             "chargers.csv", "d_trajectory.csv", "fleet_states.png", "pickup_times.png",
             "chargers.png", "sumo_*")


def new_run_dir(scenario: Scenario, out: str | Path | None, prefix: str = "",
                overwrite: bool = False) -> Path:
    """``out`` if given, else ``<output.dir>/<prefix><name>-<timestamp>`` (never overwritten).

    A given ``out`` that already holds run files (:data:`RUN_FILES`) is an error, so an earlier
    run or a user's file of the same name is never replaced silently; with ``overwrite`` those
    files are removed first (others in the folder are kept), so the folder holds one run.
    """
    if out is not None:
        path = Path(out)
        found = [f for pattern in RUN_FILES for f in sorted(path.glob(pattern)) if f.is_file()]
        if found and not overwrite:
            names = ", ".join(f.name for f in found[:3]) + (", ..." if len(found) > 3 else "")
            raise EvsumoError(f"--out {path} already holds run files ({names}); choose a new "
                              "folder or pass --overwrite to replace that run")
        for f in found:
            f.unlink()
    else:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        safe = prefix + re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario.name)
        path = Path(scenario.output.dir) / f"{safe}-{stamp}"
        n = 1
        while path.exists():
            n += 1
            path = Path(scenario.output.dir) / f"{safe}-{stamp}-{n}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _progress(scenario: Scenario, enabled: bool):
    """A tqdm bar over simulated minutes, or None."""
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=round(scenario.duration_s / 60), unit="sim-min", file=sys.stderr,
               desc=scenario.name, dynamic_ncols=True, mininterval=0.5)

    def update(now_s: float) -> None:
        target = min(round(now_s / 60), bar.total)
        if target > bar.n:
            bar.update(target - bar.n)

    return bar, update


def prepare_simulation(scenario: Scenario, env: simpy.Environment, travel, trips,
                       policies, rng: dict) -> tuple[Simulation, object]:
    """Snap the demand, place stations and cars, and build the :class:`Simulation` (not run).

    Returns the simulation and the trip table it runs (trips off the network dropped).
    """
    trips, off_network = setup.snap_trips(trips, travel)
    if trips.empty:
        raise EvsumoError("demand: every trip has an end off the road network")
    size = setup.fleet_size(scenario, trips, travel)
    lat, lon, posts = setup.charger_sites(scenario, trips, rng["chargers"])
    lat, lon = setup.snap_sites(lat, lon, travel, "chargers")
    p = 1 if scenario.travel.distance == "manhattan" else 2
    chargers = Chargers(lat, lon, posts, lat_ref=float(np.mean(trips.pickup_lat)),
                        minkowski_p=p)
    car_lat, car_lon = setup.car_positions(scenario, size, trips, rng["fleet"])
    car_lat, car_lon = setup.snap_sites(car_lat, car_lon, travel, "fleet placement")
    fleet = setup.build_fleet(scenario, car_lat, car_lon, rng["fleet"])
    for car in range(fleet.size):
        travel.place(car, float(car_lat[car]), float(car_lon[car]))
    m = scenario.matching
    demand = setup.demand_arrays(trips, travel, chargers, m.reserve, m.reserve_factor,
                                 scenario.travel.trip_legs)
    sim = Simulation(scenario, env, fleet, chargers, demand, travel, policies,
                     Recorder(demand.size))
    sim.counters["trips_dropped_off_network"] = off_network
    sim.counters["trip_legs_recorded"] = (0 if demand.recorded_s is None
                                          else int(np.isfinite(demand.recorded_s).sum()))
    return sim, trips


def run_scenario(scenario: Scenario, out: str | Path | None = None,
                 progress: bool | None = None, overwrite: bool = False) -> RunResult:
    """Simulate ``scenario`` and write its run folder; partial results are kept on failure.

    ``out`` and ``overwrite``: see :func:`new_run_dir`.
    """
    started = time.perf_counter()
    run_dir = new_run_dir(scenario, out, overwrite=overwrite)
    rng = setup.rng_streams(scenario.seed)
    policies = setup.build_policies(scenario, rng["matching"])
    trips, demand_notes = load_demand(scenario, rng["demand"])
    write_scenario(scenario, run_dir / "scenario.toml")
    env = simpy.Environment()
    travel = make_travel(scenario, seed=int(rng["travel"].integers(2**31 - 1)))
    travel.start(env, run_dir)
    sim = None
    bar = None
    try:
        sim, trips = prepare_simulation(scenario, env, travel, trips, policies, rng)
        sim.counters.update(demand_notes)
        show = scenario.output.progress if progress is None else progress
        bar, update = _progress(scenario, show)
        sim.run(scenario.duration_s, scenario.output.timeseries_step_s, update)
    except Exception as exc:
        try:
            if sim is not None:
                write_results(run_dir, sim, scenario, trips, time.perf_counter() - started,
                              partial=True)
        finally:
            travel.close()
        if isinstance(exc, EvsumoError):
            raise EvsumoError(f"{exc} (results so far in {run_dir})") from exc
        raise
    finally:
        if bar is not None:
            bar.close()
    travel.close()
    kpis = write_results(run_dir, sim, scenario, trips, time.perf_counter() - started)
    return RunResult(run_dir, kpis, time.perf_counter() - started)
