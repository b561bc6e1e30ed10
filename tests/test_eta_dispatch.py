"""Network ETAs for dispatch (matching.eta / charging.eta = "network", issue 12 §1).

A small travel model whose network times differ from its estimate: teleport drives, but over
the network every drive takes ``PEAK`` times the estimate, and a car (or station) inside a jam
box takes ``SLOW`` times it, with ``detour`` times the miles. The selectors and charger choices
are the registered ones, unchanged.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from placed import LAT0, LON0, placed_sim

import evsumo.engine.run as engine_run
from evsumo.domain.states import CarState, TripState
from evsumo.errors import EvsumoError
from evsumo.scenario import load_scenario, scenario_from_dict
from evsumo.travel.teleport import TeleportTravel

PEAK, SLOW = 1.2, 10.0
#: the jam: a box just north of the pickup at (LAT0, LON0)
JAM = (LAT0 + 0.002, LAT0 + 0.004, LON0 - 0.001, LON0 + 0.001)
#: cars (lat, lon, soc) in estimate order from the pickup: A in the jam, then B, then C
A, B, C = (LAT0 + 0.003, LON0, 0.9), (LAT0 + 0.0045, LON0, 0.6), (LAT0 - 0.006, LON0, 0.8)
FAR_STATION = (LAT0 - 0.03, LON0)
TRIP = (0.0, LAT0, LON0, LAT0, LON0 + 0.01)


class JamTravel(TeleportTravel):
    """Teleport drives; network times ``PEAK`` × the estimate, ``SLOW`` × (and ``detour`` ×
    the miles) for a car standing in the jam (eta_to) or a station in it (eta_from)."""

    name = "jam"

    def __init__(self, detour: float = 1.0):
        super().__init__(correction_factor=1.0)
        self.detour = detour
        self.asked: list[int] = []     # how many cars each eta_to timed

    @staticmethod
    def jammed(lat, lon) -> np.ndarray:
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        return (JAM[0] <= lat) & (lat <= JAM[1]) & (JAM[2] <= lon) & (lon <= JAM[3])

    def _network(self, miles, seconds, jammed):
        return (np.where(jammed, miles * self.detour, miles),
                np.where(jammed, seconds * SLOW, seconds * PEAK))

    def eta_to(self, cars, lat, lon, dest_lat, dest_lon):
        self.asked.append(len(cars))
        return self._network(*self.estimate(lat, lon, dest_lat, dest_lon), self.jammed(lat, lon))

    def eta_from(self, car, lat, lon, dest_lat, dest_lon):
        return self._network(*self.estimate(lat, lon, dest_lat, dest_lon),
                             self.jammed(dest_lat, dest_lon))


@pytest.fixture
def jam(monkeypatch):
    """Runs built from now on travel on a :class:`JamTravel` (``jam.detour`` settable)."""
    model = JamTravel()
    monkeypatch.setattr(engine_run, "make_travel", lambda scenario, seed: model)
    return model


def matched_car(cars, eta: str, *overrides: str, stations=(FAR_STATION,)):
    """The car the first request is matched with (-1: none), and the simulation."""
    sim = placed_sim(cars, list(stations), [TRIP], [f"matching.eta='{eta}'", *overrides])
    sim.match(0)
    return int(sim.rec.trip_car[0]), sim


@pytest.mark.parametrize("policy", [["matching.policy='closest'"],
                                    ["matching.policy='closest_available'"]])
def test_the_car_that_arrives_first_beats_the_nearer_car_stuck_in_the_jam(jam, policy):
    assert matched_car([A, B, C], "estimate", *policy)[0] == 0
    car, sim = matched_car([A, B, C], "network", *policy)
    assert car == 1
    assert sim.counters["eta_match_requests"] == 1
    assert sim.counters["eta_match_first_changed"] == 1


def test_power_of_d_takes_the_d_earliest_arrivals(jam):
    d2 = ["matching.policy='power_of_d'", "matching.d=2"]
    # estimate: the 2 nearest are A and B, A has more SoC; network: B and C arrive first
    assert matched_car([A, B, C], "estimate", *d2)[0] == 0
    assert matched_car([A, B, C], "network", *d2)[0] == 2


def test_power_of_d_looks_for_its_earliest_arrivals_among_more_cars_than_d(jam):
    # d = 1 with K = 1 would time only A, the nearest by the estimate; the pool of 2 d finds B
    one = ["matching.policy='power_of_d'", "matching.d=1", "matching.eta_candidates=1"]
    assert matched_car([A, B, C], "estimate", *one)[0] == 0
    assert matched_car([A, B, C], "network", *one)[0] == 1


def test_the_pickup_leg_carries_the_network_eta_it_was_chosen_on(jam):
    _, sim = matched_car([A, B, C], "network", "matching.policy='closest'")
    sim.env.run(until=600)
    legs = sim.rec.leg_table()
    pickup = legs[legs["leg"] == "pickup"].iloc[0]
    driven_s = pickup["end_s"] - pickup["start_s"]      # teleport drives the estimate
    assert pickup["estimate_s"] == pytest.approx(PEAK * driven_s)
    assert pickup["estimate_mi"] == pytest.approx(pickup["distance_mi"])
    _, plain = matched_car([A, B, C], "estimate", "matching.policy='closest'")
    plain.env.run(until=600)
    legs = plain.rec.leg_table()
    pickup = legs[legs["leg"] == "pickup"].iloc[0]
    assert pickup["estimate_s"] == pytest.approx(pickup["end_s"] - pickup["start_s"])


def test_soc_feasibility_uses_network_miles(jam):
    # A's network route is a long detour its 10% battery cannot drive; its estimate it can
    jam.detour = 200.0
    low_a = (A[0], A[1], 0.1)
    rule = "matching.policy='closest_available'"
    assert matched_car([low_a, C], "estimate", rule)[0] == 0
    assert matched_car([low_a, C], "network", rule)[0] == 1


def test_the_pickup_cap_uses_network_times(jam):
    cap = ["matching.policy='closest_available'", "matching.max_pickup_min=5"]
    # A: 66 s by the estimate, 11 min over the network
    assert matched_car([A, C], "estimate", *cap)[0] == 0
    assert matched_car([A, C], "network", *cap)[0] == 1
    car, sim = matched_car([A], "network", *cap)
    assert car == -1
    assert sim.rec.trip_state[0] == TripState.RENEGED
    assert sim.rec.trip_reason[0] == "pickup_over_max"


def test_each_request_times_a_bounded_number_of_cars(jam):
    # 30 cars in a row south of the pickup: 3 nearest by the estimate (+ 3 nearest feasible,
    # the same cars here); power-of-d re-ranks at least 2 d
    cars = [(LAT0 - 0.001 * (i + 1), LON0, 0.9) for i in range(30)]
    matched_car(cars, "network", "matching.policy='closest'", "matching.eta_candidates=3")
    matched_car(cars, "network", "matching.policy='power_of_d'", "matching.d=5",
                "matching.eta_candidates=3")
    # with every car too empty to be feasible, only the 3 nearest are timed
    empty = [(lat, lon, 0.0) for lat, lon, _ in cars]
    matched_car(empty, "network", "matching.policy='closest_available'",
                "matching.eta_candidates=3")
    assert jam.asked == [3, 10, 3]


def test_cars_beyond_the_candidates_are_not_matched(jam):
    # the 2 nearest cars are too empty, the 2 nearest feasible ones are in the candidates
    cars = [(LAT0 - 0.001, LON0, 0.0), (LAT0 - 0.002, LON0, 0.0),
            (LAT0 - 0.003, LON0, 0.9), (LAT0 - 0.004, LON0, 0.9), (LAT0 - 0.005, LON0, 0.9)]
    car, _ = matched_car(cars, "network", "matching.policy='closest_available'",
                         "matching.eta_candidates=2")
    assert car == 2 and jam.asked == [4]


STATIONS = [(A[0], A[1]), (C[0], C[1])]     # the nearer one in the jam


def sent_to(eta: str, *overrides: str, soc: float = 0.5):
    """The station a lone car at the pickup point is sent to (-1: none), and the simulation."""
    sim = placed_sim([(LAT0, LON0, soc)], STATIONS,
                     overrides=[f"charging.eta='{eta}'", *overrides], posts=2)
    sim.send_cars_to_chargers()
    return int(sim.fleet.charger[0]), sim


@pytest.mark.parametrize("choice", [["charging.charger_choice='closest_available'"],
                                    ["charging.charger_choice='power_of_d'",
                                     "charging.charger_d=1"]])
def test_station_choice_follows_the_network_eta(jam, choice):
    assert sent_to("estimate", *choice)[0] == 0
    station, sim = sent_to("network", *choice)
    assert station == 1
    assert sim.counters["eta_charge_cars"] == 1
    assert sim.counters["eta_charge_first_changed"] == 1


def test_power_of_d_charger_still_skips_full_stations_among_its_d(jam):
    # charger_d = 1 over the network: the station reached first (1) is full, so none is sent
    sim = placed_sim([(LAT0, LON0, 0.5)], STATIONS, overrides=[
        "charging.eta='network'", "charging.charger_choice='power_of_d'",
        "charging.charger_d=1"], posts=1)
    sim.chargers.occupancy[1] = 1
    sim.send_cars_to_chargers()
    assert sim.fleet.charger[0] == -1 and sim.fleet.state[0] == CarState.IDLE


def test_reach_uses_network_miles(jam):
    # the only station is in the jam, a detour the car's 2% cannot drive: stranded on the network
    jam.detour = 200.0
    for eta, stranded in [("estimate", 0), ("network", 1)]:
        sim = placed_sim([(LAT0, LON0, 0.02)], STATIONS[:1],
                         overrides=[f"charging.eta='{eta}'"], posts=2)
        sim.send_cars_to_chargers()
        assert sim.counters["stranded_cars"] == stranded
        assert (sim.fleet.state[0] == CarState.DRIVING_TO_CHARGER) == (not stranded)


def test_a_whole_scenario_runs_on_network_etas(jam, tmp_path):
    scenario = scenario_from_dict({
        "name": "jam", "duration_h": 1.0, "seed": 3,
        "fleet": {"size": 40, "initial_soc_min": 0.2, "initial_soc_max": 0.6},
        "chargers": {"count": 4, "posts": 2},
        "matching": {"eta": "network", "policy": "power_of_d", "d": 3},
        "charging": {"eta": "network", "threshold": "always"},
        "demand": {"source": "synthetic", "rate_per_min": 4.0,
                   "bounds": [LAT0 - 0.01, LAT0 + 0.01, LON0 - 0.01, LON0 + 0.01]},
        "output": {"plots": False, "progress": False}})
    run = engine_run.run_scenario(scenario, out=tmp_path / "run")
    k = run.kpis
    assert k["eta_match_requests"] > 100 and k["eta_charge_cars"] > 10
    assert k["eta_match_cars"] <= 2 * 10 * k["eta_match_requests"]
    legs = pd.read_parquet(run.run_dir / "legs.parquet")
    pickup = legs[(legs["leg"] == "pickup") & (legs["end_s"] > legs["start_s"])]
    ratio = pickup["estimate_s"] / (pickup["end_s"] - pickup["start_s"])
    assert len(pickup) > 100
    assert (np.isclose(ratio, PEAK) | np.isclose(ratio, SLOW)).all()
    assert k["avg_pickup_estimate_min"] > PEAK * k["avg_pickup_time_min"] * 0.999


class EstimatedEtas(TeleportTravel):
    """A model with ETAs of its own that are its estimate (the re-rankers query it)."""

    def eta_to(self, cars, lat, lon, dest_lat, dest_lon):
        return self.estimate(lat, lon, dest_lat, dest_lon)

    def eta_from(self, car, lat, lon, dest_lat, dest_lon):
        return self.estimate(lat, lon, dest_lat, dest_lon)


def hashes(tmp_path, tag: str, *overrides: str) -> tuple[dict, dict]:
    scenario = load_scenario(engine_run.Path(__file__).resolve().parents[1] / "scenarios" /
                             "quick.toml", ["duration_h=1", "output.plots=false", "seed=5",
                                            *overrides])
    run = engine_run.run_scenario(scenario, out=tmp_path / tag, progress=False)
    tables = {t: hashlib.sha256(pd.read_parquet(run.run_dir / f"{t}.parquet")
                                .to_csv(index=False).encode()).hexdigest()
              for t in ("events", "legs", "trips", "charging_sessions", "timeseries")}
    return tables, json.loads((run.run_dir / "kpis.json").read_text())


NETWORK = ("matching.eta='network'", "charging.eta='network'")


def test_in_teleport_mode_network_is_the_estimate_and_asks_nothing(tmp_path):
    estimate, kpis = hashes(tmp_path, "estimate")
    network, network_kpis = hashes(tmp_path, "network", *NETWORK)
    assert network == estimate
    kpis.pop("wall_s"), network_kpis.pop("wall_s")
    assert network_kpis == kpis       # no query made, so no eta_* counter either


@pytest.mark.parametrize("policies", [[], ["matching.policy='closest_available'",
                                           "charging.charger_choice='power_of_d'"]])
def test_network_times_equal_to_the_estimate_change_nothing(tmp_path, monkeypatch, policies):
    estimate, kpis = hashes(tmp_path, "estimate", *policies)
    model = engine_run.make_travel
    monkeypatch.setattr(engine_run, "make_travel", lambda scenario, seed: EstimatedEtas(
        **{k: getattr(model(scenario, seed), k) for k in ("distance", "correction_factor",
                                                           "speed_mph", "region")}))
    network, network_kpis = hashes(tmp_path, "network", *NETWORK, *policies)
    assert network == estimate
    counters = {k for k in network_kpis if k.startswith("eta_")}
    assert counters == {"eta_match_requests", "eta_match_cars", "eta_charge_cars",
                        "eta_charge_stations"}    # asked, nothing re-ranked ("first_changed")
    assert not {k for k in kpis if k.startswith("eta_")}
    for key in kpis.keys() - {"wall_s"}:
        assert network_kpis[key] == kpis[key], key


@pytest.mark.parametrize("key, value, message", [
    ("matching.eta", "'fast'", "'fast' is not one of estimate, network"),
    ("charging.eta", "1", "expected a string"),
    ("matching.eta_candidates", "0", "must be in [1, 1,000]"),
    ("charging.eta_candidates", "2.5", "expected an integer"),
])
def test_bad_eta_keys_name_the_key(key, value, message):
    with pytest.raises(EvsumoError) as error:
        scenario_from_dict({}, [f"{key}={value}"])
    assert str(error.value).startswith(f"scenario key {key}: ")
    assert message in str(error.value)


def test_the_nearest_candidates_keep_the_lowest_indices_of_tied_values():
    # np.argpartition keeps other tied indices with AVX2 or AVX-512 kernels: the cut must not
    from evsumo.engine.eta import _smallest, _smallest_per_row

    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(2, 80))
        k = int(rng.integers(1, n))
        values = rng.integers(0, 5, n).astype(float)
        values[rng.random(n) < 0.2] = np.inf
        assert _smallest(values, k).tolist() == sorted(np.argsort(values, kind="stable")[:k])
    plane = rng.integers(0, 4, (40, 30)).astype(float)
    plane[rng.random(plane.shape) < 0.3] = np.inf
    want = np.sort(np.argsort(plane, axis=1, kind="stable")[:, :7], axis=1)
    assert (_smallest_per_row(plane, 7) == want).all()
    assert (_smallest_per_row(plane[:, :5], 7) == np.arange(5)).all()
