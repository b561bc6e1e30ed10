"""The whole engine in SUMO mode, on a real netgenerate grid through libsumo (no mocks)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest

from evsumo.engine.run import run_scenario
from evsumo.errors import EvsumoError
from evsumo.output.kpis import format_table
from evsumo.output.manifest import MANIFEST, RUN_FILES
from evsumo.scenario import scenario_from_dict
from evsumo.travel.sumo import OUTPUTS, SumoTravel

pytestmark = pytest.mark.sumo

BOUNDS = [40.7505, 40.7620, -73.9885, -73.9740]  # inside the 1.4 km grid below


def _scenario(grid, **over):
    data: dict = {
        "name": "sumo_small", "start": "2024-05-01T08:00:00", "duration_h": 1.0, "seed": 3,
        "fleet": {"size": 30}, "chargers": {"count": 4, "posts": 2},
        "matching": {"policy": "power_of_d", "d": 3.0,
                     "available": "idle_charging_waiting_driving"},
        "charging": {"threshold": "always", "alpha": 0.5},
        "travel": {"model": "sumo"},
        "sumo": {"net": str(grid), "snap_max_m": 100.0},
        "demand": {"source": "synthetic", "rate_per_min": 2.0, "bounds": BOUNDS},
        "output": {"plots": False, "progress": False},
    }
    for key, value in over.items():
        section, _, field = key.partition(".")
        if field:
            data[section][field] = value
        else:
            data[section] = value
    return scenario_from_dict(data)


@pytest.fixture(scope="module")
def run(grid, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return run_scenario(_scenario(grid), out=out)


def _hash(run_dir) -> str:
    events = pd.read_parquet(run_dir / "events.parquet")
    return hashlib.sha256(events.to_csv(index=False).encode()).hexdigest()


def test_every_file_of_a_sumo_run_is_in_its_manifest_and_a_known_run_file(run):
    """The manifest (what --overwrite removes) lists every file, SUMO's included; each is on
    RUN_FILES (the list of the help text and of folders from before manifests)."""
    names = sorted(f.name for f in run.run_dir.iterdir() if f.name != MANIFEST)
    assert any(n.startswith("sumo_") for n in names)
    assert json.loads((run.run_dir / MANIFEST).read_text())["files"] == names
    assert set(names) <= set(RUN_FILES)
    assert {filename for _, filename in OUTPUTS.values()} <= set(RUN_FILES)


def test_sumo_legs_carry_sumo_time_beside_teleport_estimate(run):
    legs = pd.read_parquet(run.run_dir / "legs.parquet")
    arrived = legs[legs.outcome == "arrived"]
    sumo_s = arrived.end_s - arrived.start_s
    assert (arrived.estimate_s > 0).any()
    assert not np.allclose(sumo_s, arrived.estimate_s)   # SUMO times, not the estimate
    assert (run.run_dir / "sumo_speed_by_hour.csv").exists()
    assert "sumo_teleports" in json.loads((run.run_dir / "kpis.json").read_text())


def test_interrupted_drive_to_charger_continues_from_its_road_position(run, grid):
    """A car dispatched while driving to a charger starts its pickup where SUMO had it."""
    events = pd.read_parquet(run.run_dir / "events.parquet")
    assert run.kpis["drives_to_charger_interrupted"] > 0
    travel = SumoTravel(grid, None)  # only its road index is used, SUMO is not started
    checked = 0
    car_rows = events[events.kind == "car"]
    for i in np.flatnonzero((events.kind == "interrupt")
                            & (events.state == "DRIVING_TO_CHARGER")):
        stop = events.iloc[i]
        later = car_rows[(car_rows.index > events.index[i]) & (car_rows.car == stop.car)]
        idle, nxt = later.iloc[0], later.iloc[1]
        assert idle.state == "IDLE" and nxt.state == "DRIVING_WITHOUT_PASSENGER"
        assert (nxt.lat, nxt.lon) == (stop.lat, stop.lon)
        assert travel.snap([stop.lat], [stop.lon]).offset_m[0] < 1.0   # on a road
        checked += 1
    assert checked > 0


def test_same_seed_same_event_log_other_seed_differs(grid, tmp_path, run):
    again = run_scenario(_scenario(grid), out=tmp_path / "again")
    other = run_scenario(_scenario(grid, **{"seed": 4}), out=tmp_path / "other")
    assert _hash(again.run_dir) == _hash(run.run_dir)
    assert _hash(other.run_dir) != _hash(run.run_dir)


def test_pickups_off_the_network_are_counted_and_dropped(grid, tmp_path):
    rng = np.random.default_rng(0)
    n = 40
    trips = pd.DataFrame({
        "request_time_s": np.sort(rng.uniform(0, 1800, n)),
        "pickup_lat": rng.uniform(*BOUNDS[:2], n), "pickup_lon": rng.uniform(*BOUNDS[2:], n),
        "dropoff_lat": rng.uniform(*BOUNDS[:2], n), "dropoff_lon": rng.uniform(*BOUNDS[2:], n)})
    trips.loc[[3, 17, 25], "pickup_lat"] = 40.80          # ~5 km north of the grid
    path = tmp_path / "trips.csv"
    trips.to_csv(path, index=False)
    result = run_scenario(_scenario(grid, **{"demand.source": "file", "demand.file": str(path)}),
                          out=tmp_path / "run")
    k = result.kpis
    assert k["trips_dropped_off_network"] == 3
    assert k["requests"] == n - 3 and k["requests_in_demand"] == n
    assert k["service_level"] == pytest.approx(100.0 * k["completed"] / n)
    assert k["service_level_on_network"] == pytest.approx(100.0 * k["completed"] / (n - 3))
    table = format_table(k)
    assert "Requests in the demand" in table and "Requests dropped off the network" in table
    assert "Service level on the network" in table


def test_sumo_failure_mid_run_is_a_clean_error_with_results_kept(grid, tmp_path, monkeypatch):
    """SUMO shut down under the controller (as if it crashed) stops the run with EvsumoError."""
    start = SumoTravel.start

    def start_then_break(self, env, run_dir=None):
        start(self, env, run_dir)

        def sabotage():
            yield env.timeout(1200)
            self._sumo.close()   # the next simulationStep raises FatalTraCIError
            if self._wake is not None and not self._wake.triggered:
                self._wake.succeed()

        env.process(sabotage())

    monkeypatch.setattr(SumoTravel, "start", start_then_break)
    out = tmp_path / "run"
    with pytest.raises(EvsumoError, match="SUMO failed"):
        run_scenario(_scenario(grid), out=out)
    kpis = json.loads((out / "kpis.json").read_text())
    assert kpis["partial"] is True and kpis["completed"] > 0
    assert (out / "events.parquet").exists()


def test_cars_sumo_removes_inside_a_step_fail_their_legs_quietly(grid, tmp_path, capfd,
                                                                 caplog):
    """micro with --time-to-teleport.remove: SUMO removes every car that waits 2 s (at a red
    light, behind a turning car) inside simulationStep and lists it as arrived."""
    args = ["--time-to-teleport", "2", "--time-to-teleport.remove", "true"]
    scn = _scenario(grid, **{"duration_h": 0.5, "sumo.mode": "micro", "sumo.step_s": 1.0,
                             "sumo.extra_args": args,
                             "sumo.routing": "astar"})  # free-flow routes meet at yields
    result = run_scenario(scn, out=tmp_path / "run")
    k = result.kpis
    legs = pd.read_parquet(result.run_dir / "legs.parquet")
    trips = pd.read_parquet(result.run_dir / "trips.parquet")
    assert k["removed_vehicles"] > 0
    assert k["failed_legs_removed"] == k["removed_vehicles"] == (legs.outcome == "removed").sum()
    lost = trips.reason.isin(["pickup_removed", "trip_removed"])
    assert lost.sum() > 0 and (trips.outcome[lost] == "FAILED").all()
    assert k["failed"] == lost.sum() and k["completed"] == (trips.outcome == "COMPLETED").sum()
    # SUMO's warnings (one per removal) are in the run's log, not on the terminal
    log = (result.run_dir / "sumo_log.txt").read_text().splitlines()
    warned = [line for line in log if line.startswith("Warning:")]
    assert k["sumo_warnings"] == len(warned) >= k["removed_vehicles"]
    err = capfd.readouterr().err.splitlines()
    assert not [line for line in err if "Warning" in line]
    # one logged note instead (the command line shows it on stderr)
    assert [r.getMessage() for r in caplog.records if "SUMO gave" in r.getMessage()] == [
        f"note: SUMO gave {len(warned):,} warnings (teleports, ...); they are in "
        f"{result.run_dir / 'sumo_log.txt'}"]


def _pickup_error_s(run_dir) -> np.ndarray:
    """Driven − expected seconds of the pickups that arrived."""
    legs = pd.read_parquet(run_dir / "legs.parquet")
    p = legs[(legs.leg == "pickup") & (legs.outcome == "arrived")]
    return ((p.end_s - p.start_s) - p.estimate_s).to_numpy()


def _spread(errors: np.ndarray) -> float:
    p10, p90 = np.percentile(errors, [10, 90])
    return float(p90 - p10)


def test_network_eta_dispatch_runs_whole_and_expects_pickups_better(grid, tmp_path, run):
    """matching.eta and charging.eta = "network" through the whole engine in SUMO: every request
    is timed over the network and the pickup legs carry the network ETA, whose error against
    what SUMO then drives spreads less than the estimate's in the same scenario's estimate run
    (both have a bias of their own: the ETA leaves out the step grid and junction delays, see
    docs/sumo.md); same seed, same log."""
    scenario = _scenario(grid, **{"matching.eta": "network", "charging.eta": "network"})
    net = run_scenario(scenario, out=tmp_path / "a")
    k = net.kpis
    assert k["eta_match_requests"] > 0 and k["eta_charge_cars"] > 0
    assert k["eta_match_cars"] >= k["eta_match_requests"]
    assert _spread(_pickup_error_s(net.run_dir)) < 0.6 * _spread(_pickup_error_s(run.run_dir))
    again = run_scenario(scenario, out=tmp_path / "b")
    assert _hash(again.run_dir) == _hash(net.run_dir)
