"""Matching (paper §5.1): available sets, the three selectors on the paper's examples, d."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from placed import LAT0, LON0, placed_sim

from evsumo.domain.fleet import Fleet
from evsumo.domain.states import CarState, TripState
from evsumo.engine.setup import matching_config
from evsumo.policies import AVAILABLE_SETS, SELECTORS
from evsumo.policies.protocols import Candidates, Selector
from evsumo.scenario.load import scenario_from_dict

S = CarState


def matching_cfg(*overrides: str):
    return matching_config(scenario_from_dict({}, overrides))


def candidates(pickup_s, soc, feasible, car=None) -> Candidates:
    pickup_s = np.asarray(pickup_s, float)
    car = np.arange(len(pickup_s)) if car is None else np.asarray(car)
    return Candidates(car, pickup_s / 300.0, pickup_s, np.asarray(soc, float),
                      np.asarray(feasible, bool))


# -- first decision: available sets -----------------------------------------------------------

def fleet_in_every_state() -> Fleet:
    n = len(CarState)
    fleet = Fleet(np.full(n, LAT0), np.full(n, LON0), np.full(n, 0.5), 50.0, 0.23, 20.0)
    fleet.state[:] = [int(s) for s in CarState]
    return fleet


@pytest.mark.parametrize("name, expected", [
    ("idle", {S.IDLE}),
    ("idle_charging_waiting", {S.IDLE, S.CHARGING, S.WAITING_FOR_CHARGER}),
    ("idle_charging_waiting_driving",
     {S.IDLE, S.CHARGING, S.WAITING_FOR_CHARGER, S.DRIVING_TO_CHARGER}),
])
def test_available_sets_never_include_cars_serving_a_trip(name, expected):
    fleet = fleet_in_every_state()
    mask = AVAILABLE_SETS.get(name)(matching_cfg(), None).mask(fleet, 0.0)
    assert {CarState(int(s)) for s in fleet.state[mask]} == expected


def test_charging_min_time_counts_only_cars_charged_long_enough():
    fleet = fleet_in_every_state()
    charging = int(np.flatnonzero(fleet.state == int(S.CHARGING))[0])
    cfg = matching_cfg("matching.min_charging_min=10")
    fleet.charge_start_s[charging] = 1000.0
    f = AVAILABLE_SETS.get("charging_min_time")(cfg, None).mask
    assert not f(fleet, 1000.0 + 599.0)[charging]
    assert f(fleet, 1000.0 + 600.0)[charging]
    states = {CarState(int(s)) for s in fleet.state[f(fleet, 5000.0)]}
    assert states == {S.IDLE, S.CHARGING}


# -- the paper's three examples (§5.1, Fig. "Matching Algorithms Diagrams") --------------------

def paper_example_candidates() -> Candidates:
    # closest first: charging with too little SoC, waiting with enough, idle with the most,
    # then a fourth car with even more SoC that power-of-3 must not look at
    return candidates(pickup_s=[30, 60, 120, 600], soc=[0.05, 0.5, 0.9, 0.97],
                      feasible=[False, True, True, True], car=[7, 3, 5, 1])


def test_paper_examples_with_candidates():
    cand = paper_example_candidates()
    rng = np.random.default_rng(0)
    closest = SELECTORS.get("closest")(matching_cfg(), rng).select(cand)
    closest_av = SELECTORS.get("closest_available")(matching_cfg(), rng).select(cand)
    power3 = SELECTORS.get("power_of_d")(matching_cfg("matching.d=3"), rng).select(cand)
    assert closest == -1                      # Example 1: the nearest cannot serve: dropped
    assert cand.car[closest_av] == 3          # Example 2: the waiting car
    assert cand.car[power3] == 5              # Example 3: the idle car, highest SoC of 3
    assert len({closest, closest_av, power3}) == 3


def paper_example_sim(*overrides: str):
    """The paper's example as a running fleet.

    Car 0 charges at station 0 with too little SoC, car 1 waits behind it (one post; it is
    at the same spot and ties go to the lower car id, so car 0 ranks first), car 2 is idle
    with high SoC, car 3 drives a passenger and car 4 drives to a pickup (both nearer the
    request than anyone), car 5 is idle with the highest SoC but far away.
    """
    cars = [
        (LAT0 + 0.002, LON0, 0.01),
        (LAT0 + 0.003, LON0, 0.50),
        (LAT0 + 0.006, LON0, 0.90),
        (LAT0 + 0.0005, LON0, 0.99),
        (LAT0 - 0.0005, LON0, 0.99),
        (LAT0 + 0.030, LON0 + 0.01, 0.97),
    ]
    stations = [(LAT0 + 0.002, LON0), (LAT0 + 0.05, LON0 + 0.02)]
    trips = [
        (0.0, LAT0, LON0, LAT0 + 0.03, LON0),                        # the request under test
        (0.0, LAT0 + 0.0005, LON0, LAT0 + 0.10, LON0),               # car 3's passenger
        (0.0, LAT0 - 0.06, LON0, LAT0 - 0.07, LON0),                 # car 4's far pickup
    ]
    sim = placed_sim(cars, stations, trips, overrides)
    sim.drive_to_charger(0, 0)
    sim.drive_to_charger(1, 0)
    sim.start_trip(3, 1)
    sim.start_trip(4, 2)
    sim.env.run(until=60)
    states = [CarState(int(s)) for s in sim.fleet.state]
    assert states == [S.CHARGING, S.WAITING_FOR_CHARGER, S.IDLE, S.DRIVING_WITH_PASSENGER,
                      S.DRIVING_WITHOUT_PASSENGER, S.IDLE]
    return sim


@pytest.mark.parametrize("policy, expected", [
    (["matching.policy='closest'"], -1),
    (["matching.policy='closest_available'"], 1),
    (["matching.policy='power_of_d'", "matching.d=3"], 2),
])
def test_paper_examples_in_a_running_fleet(policy, expected):
    sim = paper_example_sim("matching.available='idle_charging_waiting'", *policy)
    before = sim.fleet.state.copy()
    sim.match(0)
    assert sim.rec.trip_car[0] == expected
    if expected < 0:
        assert sim.rec.trip_state[0] == TripState.RENEGED
        assert sim.rec.trip_reason[0] == "no_feasible_car"
        assert (sim.fleet.state == before).all()
        return
    assert sim.rec.trip_state[0] == TripState.MATCHED
    assert sim.fleet.state[expected] == S.DRIVING_WITHOUT_PASSENGER
    others = np.arange(sim.fleet.size) != expected
    assert (sim.fleet.state[others] == before[others]).all()
    if expected == 1:  # the waiting car left the queue; the charging car goes on charging
        assert len(sim.chargers.queue[0]) == 0
        assert sim.chargers.occupancy[0] == 1
        last = sim.rec.session_table().iloc[-1]
        assert last["car"] == 1 and last["outcome"] == "left_queue"


def test_paper_example_three_policies_three_outcomes():
    outcomes = []
    for policy in (["matching.policy='closest'"], ["matching.policy='closest_available'"],
                   ["matching.policy='power_of_d'", "matching.d=3"]):
        sim = paper_example_sim(*policy)
        sim.match(0)
        outcomes.append(int(sim.rec.trip_car[0]))
    assert len(set(outcomes)) == 3


def test_without_interruption_only_idle_cars_are_dispatched():
    sim = paper_example_sim("matching.policy='closest_available'", "charging.interruption=false")
    sim.match(0)
    assert sim.rec.trip_car[0] == 2
    assert sim.fleet.state[1] == S.WAITING_FOR_CHARGER


def test_no_available_car_drops_with_reason_no_car():
    sim = paper_example_sim("matching.available='idle'", "matching.policy='closest_available'")
    for car in (2, 5):          # nobody idle any more (through the engine, which keeps the mask)
        sim._set_state(car, int(S.DRIVING_WITH_PASSENGER))
    sim.match(0)
    assert sim.rec.trip_state[0] == TripState.RENEGED
    assert sim.rec.trip_reason[0] == "no_car"


# -- selector details -------------------------------------------------------------------------

def test_closest_available_breaks_pickup_ties_by_highest_soc():
    cand = candidates(pickup_s=[50, 50, 50, 10], soc=[0.6, 0.9, 0.7, 0.99],
                      feasible=[True, True, True, False])
    assert SELECTORS.get("closest_available")(matching_cfg(), None).select(cand) == 1


def test_power_of_d_looks_only_at_the_d_nearest():
    cand = candidates(pickup_s=[10, 20, 30, 40, 50], soc=[0.5, 0.6, 0.7, 0.8, 0.9],
                      feasible=[True] * 5)
    for d in (1, 2, 3, 4, 5, 8):
        sel = SELECTORS.get("power_of_d")(matching_cfg(f"matching.d={d}"), None)
        assert sel.select(cand) == min(d, 5) - 1


def test_power_of_d_drops_when_none_of_the_d_nearest_is_feasible():
    cand = candidates(pickup_s=[10, 20, 30], soc=[0.1, 0.1, 0.9], feasible=[False, False, True])
    assert SELECTORS.get("power_of_d")(matching_cfg("matching.d=2"), None).select(cand) == -1
    assert SELECTORS.get("power_of_d")(matching_cfg("matching.d=3"), None).select(cand) == 2


def test_selectors_drop_when_there_are_no_candidates():
    empty = candidates([], [], [])
    rng = np.random.default_rng(0)
    for name in ("closest", "closest_available", "power_of_d", "adaptive_d"):
        assert SELECTORS.get(name)(matching_cfg(), rng).select(empty) == -1


# -- fractional d -----------------------------------------------------------------------------

@pytest.mark.parametrize("d", [1.3, 2.75])
def test_fractional_d_is_floor_plus_bernoulli(d):
    sel = SELECTORS.get("power_of_d")(matching_cfg(f"matching.d={d}"), np.random.default_rng(7))
    n = 20_000
    draws = np.array([sel.draw_d() for _ in range(n)])
    base, frac = math.floor(d), d - math.floor(d)
    assert set(np.unique(draws)) == {base, base + 1}
    ups = int((draws == base + 1).sum())
    sd = math.sqrt(n * frac * (1 - frac))
    assert abs(ups - n * frac) < 4 * sd


def test_fractional_d_changes_the_selection_at_the_right_rate():
    # nearest car feasible with low SoC, second with high SoC: d=1.3 picks the second 30% of
    # the time
    sel = SELECTORS.get("power_of_d")(matching_cfg("matching.d=1.3"), np.random.default_rng(3))
    cand = candidates(pickup_s=[10, 20], soc=[0.3, 0.9], feasible=[True, True])
    n = 5000
    second = sum(sel.select(cand) == 1 for _ in range(n))
    assert abs(second - 0.3 * n) < 4 * math.sqrt(n * 0.3 * 0.7)


def test_integer_d_never_draws_a_random_number():
    rng = np.random.default_rng(11)
    before = rng.bit_generator.state
    sel = SELECTORS.get("power_of_d")(matching_cfg("matching.d=3"), rng)
    cand = candidates(pickup_s=[10, 20, 30, 40], soc=[0.3, 0.9, 0.5, 0.99], feasible=[True] * 4)
    assert {sel.draw_d() for _ in range(100)} == {3}
    assert {sel.select(cand) for _ in range(100)} == {1}
    assert rng.bit_generator.state == before


# -- adaptive d -------------------------------------------------------------------------------

def idle_fleet(n: int, soc: float) -> Fleet:
    return Fleet(np.full(n, LAT0), np.full(n, LON0), np.full(n, soc), 50.0, 0.23, 20.0)


def adaptive(*overrides: str):
    cfg = matching_cfg("matching.policy='adaptive_d'", "matching.adaptive_window=10",
                       "matching.adaptive_threshold=0.05", "matching.adaptive_high_soc=0.8",
                       *overrides)
    return SELECTORS.get("adaptive_d")(cfg, np.random.default_rng(0))


def feed(sel, fleet, windows: int, matched: bool, t0: float = 0.0) -> float:
    t = t0
    for _ in range(windows * sel.cfg.adaptive_window):
        t += 1.0
        sel.after_arrival(fleet, t, matched)
    return t


def test_adaptive_d_goes_up_while_idle_high_soc_cars_wait_and_trips_drop():
    sel = adaptive("matching.adaptive_start_d=3", "matching.adaptive_max_d=5")
    fleet = idle_fleet(20, 0.9)
    feed(sel, fleet, 1, matched=False)
    assert sel.d == 4
    assert sel.trajectory == [(0.0, 3), (10.0, 4)]
    feed(sel, fleet, 5, matched=False, t0=10.0)
    assert sel.d == 5                                   # capped at adaptive_max_d
    assert [d for _, d in sel.trajectory] == [3, 4, 5]


def test_adaptive_d_stays_when_nothing_is_dropped():
    sel = adaptive("matching.adaptive_start_d=3")
    feed(sel, idle_fleet(20, 0.9), 3, matched=True)
    assert sel.d == 3 and sel.trajectory == [(0.0, 3)]


def test_adaptive_d_goes_down_to_one_when_no_idle_high_soc_car():
    sel = adaptive("matching.adaptive_start_d=3")
    fleet = idle_fleet(20, 0.9)
    fleet.state[:] = int(S.DRIVING_WITH_PASSENGER)
    feed(sel, fleet, 5, matched=False)
    assert sel.d == 1                                   # never below 1
    assert [d for _, d in sel.trajectory] == [3, 2, 1]
    assert [t for t, _ in sel.trajectory] == [0.0, 10.0, 20.0]


def test_adaptive_d_low_soc_idle_cars_do_not_count():
    sel = adaptive("matching.adaptive_start_d=3")
    feed(sel, idle_fleet(20, 0.5), 1, matched=False)
    assert sel.d == 2


def test_adaptive_d_averages_over_the_whole_window():
    # one arrival in ten sees every car idle with high SoC: the window average is 0.1
    for threshold, expected in [(0.05, 4), (0.2, 3)]:
        sel = adaptive("matching.adaptive_start_d=3", f"matching.adaptive_threshold={threshold}")
        busy, free = idle_fleet(20, 0.9), idle_fleet(20, 0.9)
        busy.state[:] = int(S.CHARGING)
        for i in range(10):
            sel.after_arrival(free if i == 9 else busy, float(i), matched=False)
        assert sel.d == expected


def test_adaptive_d_selects_with_the_current_d():
    sel = adaptive("matching.adaptive_start_d=2")
    cand = candidates(pickup_s=[10, 20, 30, 40], soc=[0.5, 0.6, 0.7, 0.8], feasible=[True] * 4)
    assert sel.select(cand) == 1
    feed(sel, idle_fleet(20, 0.9), 1, matched=False)
    assert sel.d == 3 and sel.select(cand) == 2


# -- the SoC a candidate is ranked with -------------------------------------------------------

def charging_for_two_hours(*overrides: str):
    """Car 0 has charged from SoC 0.05 for two hours; car 1 idles farther away at SoC 0.6."""
    station = (LAT0 + 0.002, LON0)
    cars = [(*station, 0.05), (LAT0 + 0.01, LON0, 0.6)]
    # a long trip: more than SoC 0.05 holds, less than what car 0 holds after two hours
    trip = (0.0, LAT0, LON0, LAT0 + 0.15, LON0)
    sim = placed_sim(cars, [station], [trip], overrides)
    sim.drive_to_charger(0, 0)
    sim.env.run(until=2 * 3600)
    assert sim.fleet.state[0] == S.CHARGING
    return sim


def soc_now(sim, car: int) -> float:
    f = sim.fleet
    return float(f.soc[car] + f.charge_kw * (sim.env.now - f.charge_start_s[car]) / 3600.0
                 / f.battery_kwh)


def test_a_charging_car_is_matched_with_the_soc_it_has_now():
    sim = charging_for_two_hours("matching.policy='closest'")
    expected = soc_now(sim, 0)
    need = (sim.demand.trip_mi[0] + sim.demand.reserve_mi[0]) * sim.fleet.kwh_per_mi
    assert 0.05 * sim.fleet.battery_kwh < need < expected * sim.fleet.battery_kwh
    sim.match(0)
    assert sim.rec.trip_car[0] == 0
    assert sim.fleet.soc[0] == pytest.approx(expected)


def test_power_of_d_ranks_a_charging_car_by_its_soc_now():
    sim = charging_for_two_hours("matching.policy='power_of_d'", "matching.d=2")
    assert soc_now(sim, 0) > sim.fleet.soc[1]
    sim.match(0)
    assert sim.rec.trip_car[0] == 0


# -- user selectors: the protocol ---------------------------------------------------------------

BARE_SELECTOR = """\
from evsumo.policies.registry import SELECTORS


@SELECTORS.register("bare_nearest")
class BareNearest:  # select() only: not a Selector (no after_arrival, no trajectory)
    def __init__(self, cfg, rng):
        pass

    def select(self, cand):
        return int(cand.nearest(1)[0]) if cand.car.size else -1
"""


def test_a_selector_that_does_not_implement_the_protocol_is_refused(tmp_path):
    """Through the command line in its own process: the registries of this one stay as built."""
    plugin = tmp_path / "bare.py"
    plugin.write_text(BARE_SELECTOR)
    done = subprocess.run([sys.executable, "-m", "evsumo", "run", "--plugin", str(plugin),
                           "--set", "matching.policy=bare_nearest", "--hours", "0.1",
                           "--no-plots", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert "matching policy 'bare_nearest' does not implement the Selector protocol" in done.stderr
    assert "Traceback" not in done.stderr


def test_subclassing_the_protocol_gives_the_optional_hooks():
    class Nearest(Selector):
        def select(self, cand: Candidates) -> int:
            return -1

    selector = Nearest()
    assert isinstance(selector, Selector)
    assert selector.trajectory is None
    assert selector.after_arrival(idle_fleet(2, 0.5), 0.0, True) is None
