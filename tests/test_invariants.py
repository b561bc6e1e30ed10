"""Invariants of whole runs in both travel models, checked from the run folder's files.

Each configuration is run once per module through the public run path (``run_scenario`` into a
temporary folder): scenarios/quick.toml in teleport mode, and a smaller version of it in SUMO
mode on the session's grid network. Every check but the last reads the written tables, so these
also test what a user gets on disk; the last checks the simulation's own final state (built by
``build_run``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evsumo.domain.states import LEGAL_CAR_TRANSITIONS, CarState
from evsumo.engine.run import build_run, run_scenario
from evsumo.scenario import load_scenario

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"

TELEPORT = {
    "power_of_d-always-interrupt": [],   # quick.toml as shipped: power-of-3, C = 0.95, alpha .5
    "closest_available-night-no_interrupt": [
        "matching.policy='closest_available'", "charging.threshold='night'",
        "charging.interruption=false", "start=2024-05-01T21:00:00"],
    "adaptive-driving_available-alpha0": [
        "matching.available='idle_charging_waiting_driving'", "matching.policy='adaptive_d'",
        "matching.adaptive_window=50", "charging.alpha=0", "chargers.count=6",
        "chargers.posts=2"],
    "closest-schedule-scarce_chargers-manhattan": [
        "matching.policy='closest'", "charging.charger_choice='power_of_d'",
        "charging.threshold='schedule'", "charging.schedule=[[0, 0.95], [8, 0.5]]",
        "travel.distance='manhattan'", "chargers.count=4", "chargers.posts=1",
        "fleet.initial_soc_min=0.1", "fleet.initial_soc_max=0.4", "matching.d=1.5"],
    "nearly_empty_batteries": [
        "fleet.initial_soc_min=0.0", "fleet.initial_soc_max=0.03", "matching.reserve='none'",
        "chargers.count=3", "chargers.placement='uniform'", "charging.alpha=1"],
}
# quick.toml made small enough for SUMO on the grid (the "grid" fixture, bounds inside it)
SUMO_BASE = ["travel.model='sumo'", "sumo.snap_max_m=100.0", "start=2024-05-01T08:00:00",
             "duration_h=1.0", "seed=3", "fleet.size=30", "chargers.count=4", "chargers.posts=2",
             "demand.rate_per_min=2.0", "demand.bounds=[40.7505, 40.7620, -73.9885, -73.9740]"]
SUMO = {
    "sumo-power_of_d-driving_available": [
        "matching.available='idle_charging_waiting_driving'"],
    "sumo-closest_available-night-no_interrupt": [
        "matching.policy='closest_available'", "charging.threshold='night'",
        "charging.interruption=false", "fleet.initial_soc_min=0.3",
        "fleet.initial_soc_max=0.5", "charging.target_soc=0.6"],   # charges end within the hour
}
CONFIGS = {**{name: ("teleport", o) for name, o in TELEPORT.items()},
           **{name: ("sumo", [*SUMO_BASE, *o]) for name, o in SUMO.items()}}


class Run:
    """A finished run folder, its tables loaded."""

    def __init__(self, name: str, run_dir: Path):
        self.name, self.dir = name, run_dir
        self.scenario = load_scenario(run_dir / "scenario.toml")
        self.kpis = json.loads((run_dir / "kpis.json").read_text())
        self.events = pd.read_parquet(run_dir / "events.parquet")
        self.trips = pd.read_parquet(run_dir / "trips.parquet")
        self.legs = pd.read_parquet(run_dir / "legs.parquet")
        self.sessions = pd.read_parquet(run_dir / "charging_sessions.parquet")
        self.samples = pd.read_parquet(run_dir / "timeseries.parquet")
        self.chargers = pd.read_csv(run_dir / "chargers.csv")

    def car_rows(self) -> pd.DataFrame:
        return self.events[self.events["kind"].isin(["car", "interrupt"])]


@pytest.fixture(scope="module", params=[
    pytest.param(name, marks=[pytest.mark.sumo] if model == "sumo" else [])
    for name, (model, _) in CONFIGS.items()])
def run(request, tmp_path_factory) -> Run:
    name = request.param
    model, overrides = CONFIGS[name]
    if model == "sumo":
        overrides = [*overrides, f"sumo.net='{request.getfixturevalue('grid')}'"]
    scenario = load_scenario(QUICK, [*overrides, "output.plots=false"])
    out = tmp_path_factory.mktemp(name)
    run_scenario(scenario, out=out, progress=False)
    return Run(name, out)


def test_the_configurations_exercise_what_they_are_meant_to(run):
    k, name = run.kpis, run.name
    assert k["travel_model"] == CONFIGS[name][0] and k["completed"] > 0
    assert k["requests"] > (100 if name.startswith("sumo") else 500)
    if name.startswith("sumo"):
        assert k["sumo_legs"] > 0
    if name.startswith("sumo-power_of_d"):
        assert k["drives_to_charger_interrupted"] > 0
    if name.startswith("power_of_d"):
        assert k["charges_interrupted"] > 0 and k["left_queue"] > 0
    if "closest_available-night" in name:
        assert k["charges_interrupted"] == k["left_queue"] == 0
        assert k["drives_to_charger_interrupted"] == 0
        assert (run.events["kind"] == "interrupt").sum() == 0
    if name.startswith("adaptive"):
        assert k["drives_to_charger_interrupted"] > 0
        assert (run.dir / "d_trajectory.csv").exists()
    if name.startswith("nearly_empty"):
        assert k["stranded_cars"] > 0


# -- trips ------------------------------------------------------------------------------------

def test_every_trip_ends_exactly_once(run):
    """Completed or reneged (or failed, when SUMO could not route a leg): trips are conserved."""
    trips, k = run.trips, run.kpis
    ends = {"COMPLETED", "RENEGED"} | ({"FAILED"} if k["travel_model"] == "sumo" else set())
    assert set(trips["outcome"].astype(str)) <= ends
    assert k["completed"] + k["reneged"] + k["failed"] == k["requests"] == len(trips)
    rows = run.events[run.events["kind"] == "trip"]
    assert sorted(rows["trip"].unique()) == list(range(len(trips)))
    terminal = rows[rows["state"].isin(["COMPLETED", "RENEGED", "FAILED"])]
    assert terminal["trip"].value_counts().max() == 1
    assert len(terminal) == len(trips)
    last = rows.groupby("trip", observed=True)["state"].last().astype(str)
    first = rows.groupby("trip", observed=True)["state"].first().astype(str)
    assert (last.sort_index().to_numpy() == trips["outcome"].astype(str).to_numpy()).all()
    assert (first == "WAITING").all()


def test_completed_trips_have_a_car_and_both_legs(run):
    done = run.trips[run.trips["outcome"] == "COMPLETED"]
    assert (done["car"] >= 0).all() and np.isfinite(done["pickup_s"]).all()
    legs = run.legs[run.legs["trip"] >= 0]
    per_trip = legs.groupby(["trip", "leg"], observed=True).size().unstack(fill_value=0)
    assert (per_trip.loc[done.index, ["pickup", "trip"]] == 1).all().all()
    reneged = run.trips[run.trips["outcome"] == "RENEGED"]
    assert (reneged["car"] == -1).all()
    assert not set(reneged.index) & set(legs["trip"])


def test_requests_arrive_in_the_horizon_and_trips_finish_after_it(run):
    trips = run.events[run.events["kind"] == "trip"]
    waiting = trips[trips["state"] == "WAITING"]
    assert waiting["time_s"].max() < run.scenario.duration_s
    assert run.kpis["sim_time_s"] >= trips["time_s"].max()
    assert run.events["time_s"].is_monotonic_increasing


# -- cars -------------------------------------------------------------------------------------

def test_legs_of_a_car_never_overlap(run):
    legs = run.legs.sort_values(["car", "start_s", "end_s"], kind="stable")
    assert (legs["end_s"] >= legs["start_s"]).all()
    same_car = legs["car"].to_numpy()[1:] == legs["car"].to_numpy()[:-1]
    gap = legs["start_s"].to_numpy()[1:] - legs["end_s"].to_numpy()[:-1]
    assert (gap[same_car] >= 0).all(), legs[1:][same_car & (gap < 0)].head()


def test_soc_stays_in_zero_one(run):
    soc = run.events["soc"].dropna()
    assert len(soc) > 0
    assert ((soc >= 0) & (soc <= 1)).all()
    assert ((run.samples["avg_soc"] >= 0) & (run.samples["avg_soc"] <= 1)).all()


def test_only_legal_car_state_transitions(run):
    legal = {a.name: {b.name for b in bs} for a, bs in LEGAL_CAR_TRANSITIONS.items()}
    bad = []
    for car, rows in run.car_rows().groupby("car", observed=True):
        state = "IDLE"                     # every car starts idle
        pending_interrupt = None
        for kind, new in zip(rows["kind"].astype(str), rows["state"].astype(str), strict=True):
            if kind == "interrupt":        # a marker: names the state being interrupted
                if new != state or new not in ("DRIVING_TO_CHARGER", "WAITING_FOR_CHARGER",
                                               "CHARGING"):
                    bad.append((car, "interrupt of", new, "while", state))
                pending_interrupt = new
                continue
            if new not in legal[state]:
                bad.append((car, state, new))
            if pending_interrupt is not None and new != "IDLE":
                bad.append((car, "after interrupt", new))
            pending_interrupt = None
            state = new
    assert not bad, bad[:10]


def test_interruptions_lead_straight_to_a_pickup(run):
    rows = run.car_rows()
    for car, r in rows.groupby("car", observed=True):
        states = list(zip(r["kind"].astype(str), r["state"].astype(str), strict=True))
        for i, (kind, _) in enumerate(states):
            if kind == "interrupt":
                assert states[i + 1: i + 3] == [("car", "IDLE"),
                                                ("car", "DRIVING_WITHOUT_PASSENGER")], car


def test_time_series_counts_every_car_once(run):
    cols = [s.name.lower() for s in CarState]
    assert (run.samples[cols].sum(axis=1) == run.scenario.fleet.size).all()


# -- chargers ---------------------------------------------------------------------------------

def occupancy_from_events(run) -> tuple[dict, dict]:
    """Replay plug-ins (car enters CHARGING) and plug-outs (car leaves CHARGING) in log order."""
    occ, peak = defaultdict(int), defaultdict(int)
    charging_at: dict[int, int] = {}
    cars = run.events[run.events["kind"] == "car"]
    for car, state, charger in zip(cars["car"], cars["state"].astype(str), cars["charger"],
                                   strict=True):
        if car in charging_at:
            occ[charging_at.pop(car)] -= 1
        if state == "CHARGING":
            assert charger >= 0
            charging_at[car] = charger
            occ[charger] += 1
            peak[charger] = max(peak[charger], occ[charger])
    return occ, peak


def test_charger_occupancy_never_exceeds_posts_in_the_event_log(run):
    posts = run.chargers["posts"].to_numpy()
    occ, peak = occupancy_from_events(run)
    assert peak, "nobody charged"
    assert all(peak[c] <= posts[c] for c in peak), {c: (peak[c], posts[c]) for c in peak}
    assert all(v >= 0 for v in occ.values())
    # the cars still plugged in at the end are the plug-ins without a session row
    plugged = run.sessions[np.isfinite(run.sessions["plug_s"])]
    plug_ins = ((run.events["kind"] == "car") & (run.events["state"] == "CHARGING")).sum()
    assert sum(occ.values()) == plug_ins - len(plugged)


def test_charger_occupancy_never_exceeds_posts_in_the_sessions(run):
    posts = run.chargers["posts"].to_numpy()
    plugged = run.sessions[np.isfinite(run.sessions["plug_s"])]
    assert (plugged["plug_s"] >= plugged["arrive_s"]).all()
    assert (plugged["end_s"] >= plugged["plug_s"]).all()
    for charger, s in plugged.groupby("charger"):
        # sweep: at equal times a car leaving frees its post before the next one plugs in
        moves = sorted([(t, -1) for t in s["end_s"]] + [(t, +1) for t in s["plug_s"]])
        level = np.cumsum([m for _, m in moves])
        assert level.max() <= posts[charger], charger
        assert level.min() >= 0


def test_sessions_energy_matches_charge_power(run):
    plugged = run.sessions[np.isfinite(run.sessions["plug_s"])]
    hours = (plugged["end_s"] - plugged["plug_s"]) / 3600.0
    assert (plugged["kwh"] <= run.scenario.fleet.charge_rate_kw * hours + 1e-9).all()
    full = plugged[plugged["outcome"] == "full"]
    assert np.allclose(full["kwh"], run.scenario.fleet.charge_rate_kw * hours[full.index])


# -- energy -----------------------------------------------------------------------------------

def test_fleet_energy_balance(run):
    k = run.kpis
    balance = k["energy_initial_kwh"] + k["energy_charged_kwh"] - k["energy_consumed_kwh"]
    assert balance == pytest.approx(k["energy_final_kwh"], abs=1e-6)
    assert k["energy_charged_kwh"] == pytest.approx(run.sessions["kwh"].sum(), abs=1e-6)


def test_energy_balance_per_car_from_the_files(run):
    """First logged SoC + charged (sessions) − driven miles × consumption = last logged SoC."""
    if run.kpis["battery_depleted"]:
        pytest.skip("a battery ran empty: consumption was capped, miles overstate it")
    f = run.scenario.fleet
    kwh_per_mi = f.consumption_wh_per_mi / 1000.0
    rows = run.car_rows()
    first = rows.groupby("car")["soc"].first() * f.battery_kwh
    last = rows.groupby("car")["soc"].last() * f.battery_kwh
    charged = run.sessions.groupby("car")["kwh"].sum().reindex(first.index, fill_value=0.0)
    driven = run.legs.groupby("car")["distance_mi"].sum().reindex(first.index, fill_value=0.0)
    error = first + charged - driven * kwh_per_mi - last
    assert np.abs(error).max() < 1e-6


@pytest.mark.parametrize("name", ["power_of_d-always-interrupt",
                                  "adaptive-driving_available-alpha0", "nearly_empty_batteries"])
def test_energy_balance_per_car_on_the_simulation(name):
    with build_run(load_scenario(QUICK, CONFIGS[name][1])) as run:
        run.simulate()
    sim = run.sim
    f = sim.fleet
    final = f.soc * f.battery_kwh
    assert np.abs(f.initial_kwh + f.charged_kwh - f.consumed_kwh - final).max() < 1e-6
    assert (f.soc >= 0).all() and (f.soc <= 1).all()
    assert (sim.chargers.occupancy <= sim.chargers.posts).all()
    assert (sim.chargers.occupancy == np.bincount(
        f.charger[f.state == CarState.CHARGING], minlength=sim.chargers.size)).all()
    assert (sim.chargers.driving_to == np.bincount(
        f.charger[f.state == CarState.DRIVING_TO_CHARGER], minlength=sim.chargers.size)).all()
    queued = sorted(c for q in sim.chargers.queue for c in q)
    assert queued == np.flatnonzero(f.state == CarState.WAITING_FOR_CHARGER).tolist()
    assert sim.trips_in_progress == 0
