"""One run: build it (:func:`build_run`), simulate it, write its folder (:func:`run_scenario`).

Every entry point builds its run here: the command line and the Python API through
:func:`run_scenario`, ``compare`` and ``batch`` through it too, and the tests through
:func:`build_run` (optionally with hand-placed :class:`RunInputs`).
"""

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
import pandas as pd
import simpy

from evsumo.demand.sources import demand_label, load_demand
from evsumo.domain.fleet import Chargers
from evsumo.engine import setup
from evsumo.engine.simulation import Demand, Simulation
from evsumo.errors import EvsumoError
from evsumo.output.atomic import atomic_path
from evsumo.output.manifest import read_table
from evsumo.output.recorder import Recorder
from evsumo.output.results import RunReport, write_results
from evsumo.output.run_folder import StagedRun
from evsumo.scenario.load import load_scenario, write_scenario
from evsumo.scenario.model import Scenario
from evsumo.travel.base import TravelModel
from evsumo.travel.factory import make_travel

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunInputs:
    """What a run may be given instead of drawing it from the scenario (None: drawn).

    ``trips``: the trip table (instead of ``demand``); ``stations``: charger sites and posts
    (instead of ``chargers``); ``cars``: car positions and, optionally, initial SoC (instead of
    ``fleet`` placement and the SoC draw; the fleet size is then their number). After a build,
    :attr:`Run.inputs` holds all three as the run used them.
    """

    trips: pd.DataFrame | None = None
    stations: setup.Stations | None = None
    cars: setup.Cars | None = None


@dataclass(frozen=True)
class RunResult:
    """Where a run's files are, its KPIs, and how long it took; its tables on demand.

    ``result.trips``, ``.legs``, ``.events``, ``.charging_sessions``, ``.timeseries`` and
    ``.chargers`` read that table from the run folder (each time: keep the DataFrame);
    :meth:`table` reads any table of the manifest by name.
    """

    run_dir: Path
    kpis: dict
    wall_s: float
    #: the stations and cars it ran (:attr:`Run.inputs` without the trips: see trips.parquet);
    #: empty for a folder opened later
    inputs: RunInputs = RunInputs()

    @property
    def dir(self) -> Path:
        """The run folder."""
        return self.run_dir

    def table(self, name: str) -> pd.DataFrame:
        """The run's table ``name`` (see :func:`evsumo.output.manifest.tables`)."""
        return read_table(self.run_dir, name)

    @property
    def scenario(self) -> Scenario:
        """The resolved scenario the run ran (its ``scenario.toml``)."""
        return load_scenario(self.run_dir / "scenario.toml")

    trips = property(lambda self: self.table("trips"), doc="Every request and its outcome.")
    legs = property(lambda self: self.table("legs"), doc="Every driven leg.")
    events = property(lambda self: self.table("events"), doc="The event log.")
    charging_sessions = property(lambda self: self.table("charging_sessions"),
                                 doc="Every charging session.")
    timeseries = property(lambda self: self.table("timeseries"),
                          doc="Cars per state, average SoC and charger use over time.")
    chargers = property(lambda self: self.table("chargers"), doc="The charging stations.")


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


class Run:
    """One run, built and not yet simulated: the simulation with its travel model, demand and
    random streams. Use it as a context manager: the travel model is closed exactly once, when
    :meth:`close` is first called or the ``with`` block ends (a travel model may write its last
    files then).
    """

    def __init__(self, scenario: Scenario, sim: Simulation, travel: TravelModel,
                 rng: dict[str, np.random.Generator], inputs: RunInputs, counters: dict):
        self.scenario = scenario
        self.sim = sim
        self.travel = travel
        self.rng = rng
        #: the trips it runs (snapped, those off the network dropped), its stations (snapped),
        #: its cars as placed (before snapping) with their initial SoC
        self.inputs = inputs
        #: set-up counts for the KPIs: the demand's notes, trips dropped off the network,
        #: trips with recorded legs
        self.counters = counters
        self._closed = False

    @property
    def demand(self) -> Demand:
        """The trip table as the engine's arrays (trip miles, reserves, recorded legs)."""
        return self.sim.demand

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def simulate(self, progress=None) -> None:
        """Run the simulation over the scenario's horizon; ``progress(now_s)`` is called at
        every time-series sample."""
        s = self.scenario
        self.sim.run(s.duration_s, s.output.timeseries_step_s, progress)

    def close(self) -> None:
        """Close the travel model (once; later calls do nothing)."""
        if not self._closed:
            self._closed = True
            self.travel.close()

    def report(self) -> RunReport:
        """What the run produced, as its parts report it (call after :meth:`close`, so the
        travel model's statistics are complete)."""
        figures = {**self.counters, **self.sim.figures(), **self.travel.stats(),
                   "travel_model": self.travel.name}
        return RunReport(self.sim.tables(self.inputs.trips), figures, self.sim.fleet.size,
                         self.counters.get("trips_dropped_off_network", 0))


def build_run(scenario: Scenario, run_dir: Path | None = None,
              inputs: RunInputs | None = None) -> Run:
    """Build the run of ``scenario``: random streams, policies, demand, the travel model
    (started), stations, fleet and the :class:`Simulation` (not run).

    With ``run_dir``, the resolved scenario is written there as ``scenario.toml`` once the
    demand has loaded, and the travel model writes its files there. ``inputs`` replace what
    the scenario would draw (:class:`RunInputs`). On failure the travel model is closed.
    """
    given = inputs or RunInputs()
    rng = setup.rng_streams(scenario.seed)
    policies = setup.build_policies(scenario, rng["matching"])
    if given.trips is None:
        trips, counters = load_demand(scenario, rng["demand"])
    else:
        trips, counters = given.trips, {}
    if run_dir is not None:
        with atomic_path(Path(run_dir) / "scenario.toml") as part:
            write_scenario(scenario, part)
    env = simpy.Environment()
    travel = make_travel(scenario, seed=int(rng["travel"].integers(2**31 - 1)))
    try:
        travel.start(env, run_dir)
        sim, used, off_network = _simulation(scenario, env, travel, trips, policies, rng, given)
    except BaseException:
        travel.close()
        raise
    d = sim.demand
    counters.update(trips_dropped_off_network=off_network,
                    trip_legs_recorded=(0 if d.recorded_s is None
                                        else int(np.isfinite(d.recorded_s).sum())))
    return Run(scenario, sim, travel, rng, used, counters)


def _simulation(scenario: Scenario, env: simpy.Environment, travel: TravelModel,
                trips: pd.DataFrame, policies, rng: dict, given: RunInputs
                ) -> tuple[Simulation, RunInputs, int]:
    """Snap the demand, place stations and cars, and build the :class:`Simulation`; with the
    inputs as used and the number of trips dropped off the network."""
    trips, off_network = setup.snap_trips(trips, travel, demand_label(scenario))
    if trips.empty:
        raise EvsumoError("demand: every trip has an end off the road network")
    if given.stations is None:
        lat, lon, posts = setup.charger_sites(scenario, trips, rng["chargers"], travel)
    else:
        lat, lon, posts = given.stations
    lat, lon = setup.snap_sites(lat, lon, travel, setup.site_label(scenario, "chargers"))
    chargers = Chargers(lat, lon, posts, lat_ref=float(np.mean(trips.pickup_lat)),
                        minkowski_p=travel.ranking_minkowski_p)
    if given.cars is None:
        size = setup.fleet_size(scenario, trips, travel)
        placed = setup.car_positions(scenario, size, trips, rng["fleet"], travel)
    else:
        placed = given.cars
    car_lat, car_lon = setup.snap_sites(placed.lat, placed.lon, travel,
                                        setup.site_label(scenario, "fleet"))
    fleet = setup.build_fleet(scenario, car_lat, car_lon, rng["fleet"], placed.soc)
    for car in range(fleet.size):
        travel.place(car, float(car_lat[car]), float(car_lon[car]))
    m = scenario.matching
    demand = setup.demand_arrays(trips, travel, chargers, m.reserve, m.reserve_factor,
                                 scenario.travel.trip_legs)
    sim = Simulation(scenario, env, fleet, chargers, demand, travel, policies,
                     Recorder(demand.size))
    used = RunInputs(trips, setup.Stations(lat, lon, posts),
                     setup.Cars(placed.lat, placed.lon, fleet.soc.copy()))
    return sim, used, off_network


def run_scenario(scenario: Scenario, out: str | Path | None = None,
                 progress: bool | None = None, overwrite: bool = False,
                 inputs: RunInputs | None = None) -> RunResult:
    """Simulate ``scenario`` and write its run folder; partial results are kept on failure.

    ``out``: the run folder (default: a new one under ``output.dir``). One that holds an earlier
    run is refused unless ``overwrite``; the earlier run is replaced only when this one ends
    (:class:`~evsumo.output.run_folder.StagedRun`). A failure or an interrupt (Ctrl-C, or SIGTERM
    under the CLI) after the simulation started writes what was computed, with ``kpis.json``
    ``"partial": true`` and ``sim_time_s``, and re-raises with the folder named. ``inputs``:
    see :func:`build_run`.
    """
    started = time.perf_counter()
    staged = StagedRun(run_folder(scenario, out), overwrite, fresh=out is None)
    try:
        run = build_run(scenario, staged.path, inputs)
    except BaseException as exc:
        if staged.abandon() is None:
            raise
        _reraise(exc, staged, "")
    with run:
        bar = None
        try:
            show = scenario.output.progress if progress is None else progress
            bar, update = _progress(scenario, show)
            run.simulate(update)
        except BaseException as exc:
            _stop(bar, run)
            try:
                write_results(staged.path, run.report(), scenario, time.perf_counter() - started,
                              partial=True)
            except BaseException as again:  # a second Ctrl-C, a full disk: keep what was written
                staged.commit()
                _reraise(again, staged, "results so far")
            staged.commit()
            _reraise(exc, staged, "results so far")
        try:
            _stop(bar, run)
            kpis = write_results(staged.path, run.report(), scenario,
                                 time.perf_counter() - started)
        except BaseException as exc:
            staged.commit()
            _reraise(exc, staged, "results so far")
    run_dir = staged.commit()
    for line in run.travel.notes(run_dir):
        logger.warning("%s", line)
    used = RunInputs(stations=run.inputs.stations, cars=run.inputs.cars)
    return RunResult(run_dir, kpis, time.perf_counter() - started, used)


def _stop(bar, run: Run) -> None:
    """Close the progress bar and the run's travel model (which writes its last files then)."""
    try:
        if bar is not None:
            bar.close()
    finally:
        run.close()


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
