"""Paper mode (``preset = "paper"``): the preset's defaults and each rule it switches on."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from placed import LAT0, LON0, placed_sim

from evsumo.domain.states import CarState, TripState
from evsumo.engine.setup import uniform_near_pickups
from evsumo.errors import EvsumoError
from evsumo.geo import manhattan_mi
from evsumo.scenario.load import scenario_from_dict
from evsumo.scenario.presets import PAPER
from evsumo.travel.base import TravelModel
from evsumo.travel.teleport import TeleportTravel

FAR_STATION = (LAT0 + 0.05, LON0)


def value(scenario, key: str):
    section, name = key.split(".")
    return getattr(getattr(scenario, section), name)


def test_the_paper_preset_sets_every_rule_and_the_user_still_wins():
    plain = scenario_from_dict({})
    paper = scenario_from_dict({"preset": "paper"})
    for rule in PAPER:
        assert value(paper, rule.key) == rule.value, rule.key
        assert value(plain, rule.key) != rule.value, f"{rule.key}: not a change of default"
    assert paper.fleet.initial_soc_min == 0.7
    mine = scenario_from_dict({"preset": "paper", "charging": {"alpha": 1.0}},
                              ["matching.max_pickup_min=30"])
    assert mine.charging.alpha == 1.0 and mine.matching.max_pickup_min == 30
    assert mine.matching.reserve_factor == 1.5


def test_paper_preset_in_sumo_mode_models_the_trip_leg_and_recorded_is_refused():
    sumo = scenario_from_dict({"preset": "paper", "travel": {"model": "sumo"}})
    assert sumo.travel.trip_legs == "model"
    with pytest.raises(EvsumoError, match="trip_legs"):
        scenario_from_dict({"travel": {"model": "sumo", "trip_legs": "recorded"}})


def test_a_pickup_over_the_cap_is_not_made_and_the_request_reneges_with_a_reason():
    # the only car is 0.1 degree of latitude (about 6.9 miles, 37 min at 11.21 mph) away
    trip = (0.0, LAT0 + 0.1, LON0, LAT0 + 0.11, LON0)
    capped = placed_sim([(LAT0, LON0, 0.9)], [FAR_STATION], [trip],
                        ["matching.max_pickup_min=30"])
    capped.match(0)
    assert capped.rec.trip_state[0] == TripState.RENEGED
    assert capped.rec.trip_reason[0] == "pickup_over_max"
    uncapped = placed_sim([(LAT0, LON0, 0.9)], [FAR_STATION], [trip],
                          ["matching.max_pickup_min=40"])
    uncapped.match(0)
    assert uncapped.rec.trip_state[0] == TripState.MATCHED


def test_the_reserve_factor_scales_the_energy_kept_for_the_nearest_charger():
    trip = (0.0, LAT0, LON0, LAT0 + 0.01, LON0)
    plain = placed_sim([(LAT0, LON0, 0.9)], [FAR_STATION], [trip])
    paper = placed_sim([(LAT0, LON0, 0.9)], [FAR_STATION], [trip], ["matching.reserve_factor=1.5"])
    assert paper.demand.reserve_mi[0] == pytest.approx(1.5 * plain.demand.reserve_mi[0])


def test_a_recorded_trip_leg_takes_the_recorded_minutes_and_miles():
    trip = (0.0, LAT0, LON0, LAT0 + 0.01, LON0)
    # SoC 0.99: above C(t) = 0.95, so the car is idle, not sent to charge
    sim = placed_sim([(LAT0, LON0, 0.99)], [FAR_STATION], [trip],
                     ["travel.trip_legs='recorded'"], records=[(2.5, 779.0)])
    sim.run(3600.0, 60.0)
    assert sim.rec.trip_state[0] == TripState.COMPLETED
    assert sim.rec.trip_drive_s[0] == 720.0            # 12 min 59 s truncated to 12 min
    assert sim.rec.trip_drive_mi[0] == 2.5
    assert sim.demand.trip_mi[0] == 2.5                # feasibility and workload use it too
    modelled = placed_sim([(LAT0, LON0, 0.99)], [FAR_STATION], [trip], records=[(2.5, 779.0)])
    modelled.run(3600.0, 60.0)
    assert modelled.rec.trip_drive_mi[0] == pytest.approx(modelled.demand.trip_mi[0])
    assert modelled.rec.trip_drive_mi[0] != 2.5


@pytest.mark.parametrize("check, sent", [("per_car", 1), ("per_arrival", 3)])
def test_alpha_checked_once_per_arrival_lets_one_arrival_fill_a_station(check, sent):
    # one station, one post, alpha 1: once a car drives there, 1 free > 1 × 1 fails; checked
    # per car that stops the second car, checked once per arrival every car is sent
    cars = [(LAT0, LON0, 0.5), (LAT0 + 0.001, LON0, 0.6), (LAT0 + 0.002, LON0, 0.7)]
    sim = placed_sim(cars, [FAR_STATION], overrides=["charging.alpha=1.0",
                                                     f"charging.alpha_check='{check}'"])
    sim.send_cars_to_chargers()
    assert int((sim.fleet.state == CarState.DRIVING_TO_CHARGER).sum()) == sent


def test_with_the_snapshot_a_car_sent_to_charge_is_still_matched_at_the_same_arrival():
    trip = (0.0, LAT0 + 0.001, LON0, LAT0 + 0.01, LON0)
    over = ["matching.available='idle'"]
    without = placed_sim([(LAT0, LON0, 0.5)], [FAR_STATION], [trip], over)
    with_snapshot = placed_sim([(LAT0, LON0, 0.5)], [FAR_STATION], [trip],
                               [*over, "charging.snapshot=true"])
    for sim in (without, with_snapshot):
        sim.env.process(sim.arrivals())
        sim.env.run(until=1.0)
    assert without.rec.trip_state[0] == TripState.RENEGED
    assert with_snapshot.rec.trip_state[0] == TripState.MATCHED
    legs = with_snapshot.rec.leg_table()
    drive = legs[legs["leg"] == "to_charger"].iloc[0]
    assert drive["outcome"] == "interrupted" and drive["distance_mi"] == 0.0


def test_uniform_near_pickups_keeps_only_sites_within_the_drive_of_a_pickup():
    rng = np.random.default_rng(3)
    pickups = pd.DataFrame({"pickup_lat": [40.70, 40.80, 40.80],
                            "pickup_lon": [-74.00, -73.90, -74.00]})
    lat, lon = uniform_near_pickups(50, pickups, 0.37, rng, TeleportTravel())
    assert len(lat) == 50
    nearest = manhattan_mi(lat[:, None], lon[:, None], pickups.pickup_lat.to_numpy(),
                           pickups.pickup_lon.to_numpy()).min(axis=1)
    assert (nearest <= 0.37 * 1.01).all()
    assert lat.min() < 40.71 and lat.max() > 40.79        # around every pickup, not one


def test_teleport_where_many_is_where_for_each_car():
    import simpy

    env = simpy.Environment()
    travel = TeleportTravel("haversine", 1.4, 11.21)
    travel.start(env)
    legs = [travel.drive(c, "to_charger", (LAT0 + 0.01 * c, LON0), (LAT0, LON0 + 0.02))
            for c in range(4)]
    legs.append(travel.drive(4, "to_charger", (LAT0, LON0), (LAT0, LON0)))   # zero length
    cars = np.array([4, 0, 2])
    for until in (0.0, 100.0, 1e5):      # at the start (zero length: 0 / 0), mid-leg, arrived
        if until:
            env.run(until=until)
        fast = travel.where_many(cars, legs)
        slow = TravelModel.where_many(travel, cars, legs)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)


def test_a_paper_scenario_written_to_the_run_folder_loads_back_equal(tmp_path):
    from evsumo.scenario.load import load_scenario, write_scenario

    scenario = scenario_from_dict({"preset": "paper", "charging": {"alpha": 1.0}})
    write_scenario(scenario, tmp_path / "s.toml")
    again = load_scenario(tmp_path / "s.toml")
    assert again.matching == scenario.matching and again.charging == scenario.charging
    assert again.travel == scenario.travel and again.preset == "paper"
