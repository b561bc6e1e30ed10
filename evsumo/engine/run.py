"""Run one scenario end to end: prepare, simulate, write the run folder."""

from __future__ import annotations

import logging
import re
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import NoReturn

import numpy as np
import simpy

from evsumo.demand.sources import demand_label, load_demand
from evsumo.domain.fleet import Chargers
from evsumo.engine import setup
from evsumo.engine.simulation import Simulation
from evsumo.errors import EvsumoError
from evsumo.output.atomic import atomic_path
from evsumo.output.recorder import Recorder
from evsumo.output.results import write_results
from evsumo.output.run_folder import StagedRun
from evsumo.scenario.load import write_scenario
from evsumo.scenario.model import Scenario
from evsumo.travel.factory import make_travel

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunResult:
    """Where a run's files are, its KPIs, and how long it took."""

    run_dir: Path
    kpis: dict
    wall_s: float


def run_folder(scenario: Scenario, out: str | Path | None, prefix: str = "") -> Path:
    """``out`` if given, else a new ``<output.dir>/<prefix><name>-<timestamp>`` (not made yet)."""
    if out is not None:
        return Path(out)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    safe = prefix + re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario.name)
    path = Path(scenario.output.dir) / f"{safe}-{stamp}"
    n = 1
    while path.exists():
        n += 1
        path = Path(scenario.output.dir) / f"{safe}-{stamp}-{n}"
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
    trips, off_network = setup.snap_trips(trips, travel, demand_label(scenario))
    if trips.empty:
        raise EvsumoError("demand: every trip has an end off the road network")
    size = setup.fleet_size(scenario, trips, travel)
    lat, lon, posts = setup.charger_sites(scenario, trips, rng["chargers"], travel)
    lat, lon = setup.snap_sites(lat, lon, travel, setup.site_label(scenario, "chargers"))
    chargers = Chargers(lat, lon, posts, lat_ref=float(np.mean(trips.pickup_lat)),
                        minkowski_p=travel.ranking_minkowski_p)
    car_lat, car_lon, car_soc = setup.car_positions(scenario, size, trips, rng["fleet"], travel)
    car_lat, car_lon = setup.snap_sites(car_lat, car_lon, travel, setup.site_label(scenario,
                                                                                  "fleet"))
    fleet = setup.build_fleet(scenario, car_lat, car_lon, rng["fleet"], car_soc)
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

    ``out``: the run folder (default: a new one under ``output.dir``). One that holds an earlier
    run is refused unless ``overwrite``; the earlier run is replaced only when this one ends
    (:class:`~evsumo.output.run_folder.StagedRun`). A failure or an interrupt (Ctrl-C, or SIGTERM
    under the CLI) after the simulation started writes what was computed, with ``kpis.json``
    ``"partial": true`` and ``sim_time_s``, and re-raises with the folder named.
    """
    started = time.perf_counter()
    staged = StagedRun(run_folder(scenario, out), overwrite, fresh=out is None)
    sim = travel = bar = None
    simulated = False
    try:
        rng = setup.rng_streams(scenario.seed)
        policies = setup.build_policies(scenario, rng["matching"])
        trips, demand_notes = load_demand(scenario, rng["demand"])
        with atomic_path(staged.path / "scenario.toml") as part:
            write_scenario(scenario, part)
        env = simpy.Environment()
        travel = make_travel(scenario, seed=int(rng["travel"].integers(2**31 - 1)))
        travel.start(env, staged.path)
        sim, trips = prepare_simulation(scenario, env, travel, trips, policies, rng)
        sim.counters.update(demand_notes)
        show = scenario.output.progress if progress is None else progress
        bar, update = _progress(scenario, show)
        sim.run(scenario.duration_s, scenario.output.timeseries_step_s, update)
        _stop(bar, travel)
        simulated = True
        kpis = write_results(staged.path, sim, scenario, trips, time.perf_counter() - started)
    except BaseException as exc:
        _stop(bar, travel)
        if sim is None:
            if staged.abandon() is None:
                raise
            _reraise(exc, staged, "")
        if not simulated:
            try:
                write_results(staged.path, sim, scenario, trips, time.perf_counter() - started,
                              partial=True)
            except BaseException as again:  # a second Ctrl-C, a full disk: keep what was written
                staged.commit()
                _reraise(again, staged, "results so far")
        staged.commit()
        _reraise(exc, staged, "results so far")
    run_dir = staged.commit()
    for line in travel.notes(run_dir):
        logger.warning("%s", line)
    return RunResult(run_dir, kpis, time.perf_counter() - started)


def _stop(bar, travel) -> None:
    """Close the progress bar and the travel model (which writes its last files then)."""
    try:
        if bar is not None:
            bar.close()
    finally:
        if travel is not None:
            travel.close()


def _reraise(exc: BaseException, staged: StagedRun, what: str) -> NoReturn:
    """Raise ``exc`` again, naming the run folder instead of the staging folder it was in.

    An :class:`EvsumoError` or an interrupt gets ``what`` (e.g. "results so far") and the run
    folder in its message; other exceptions are raised unchanged.
    """
    if isinstance(exc, EvsumoError):
        text = staged.located(str(exc))
        raise EvsumoError(f"{text} ({what} in {staged.target})" if what else text) from exc
    if isinstance(exc, KeyboardInterrupt):
        raise type(exc)(f"{what} in {staged.target}" if what else
                        f"stopped before the simulation started; see {staged.target}") from exc
    raise exc
