"""Charging (paper §5.2): C(t), the alpha rule, charger choice, and FIFO queues at a station."""

from __future__ import annotations

from dataclasses import replace
from datetime import datetime

import numpy as np
import pytest
from placed import LAT0, LON0, placed_sim, rows

from evsumo.domain.fleet import Chargers
from evsumo.domain.states import CarState
from evsumo.engine.setup import charging_config
from evsumo.policies import CHARGER_CHOICES, THRESHOLDS
from evsumo.policies.charging import available_chargers
from evsumo.scenario.load import scenario_from_dict

H = 3600.0
M = 60.0


def charging_cfg(*overrides: str, start: datetime | None = None):
    scenario = scenario_from_dict({}, overrides)
    return charging_config(scenario if start is None else replace(scenario, start=start))


def threshold(name: str, start: datetime, *overrides: str):
    cfg = charging_cfg(f"charging.threshold='{name}'", *overrides, start=start)
    return THRESHOLDS.get(name)(cfg, None)


# -- C(t) -------------------------------------------------------------------------------------

MIDNIGHT = datetime(2024, 5, 1, 0, 0)
TEN_PM = datetime(2024, 5, 1, 22, 0)
HALF_PAST_NINE = datetime(2024, 5, 1, 21, 30)


def offset_s(start: datetime, hour: int, minute: int) -> float:
    """Seconds from ``start`` to the next ``hour:minute`` (the same day or the day after)."""
    delta = (hour * H + minute * M) - (start.hour * H + start.minute * M)
    return delta % (24 * H)


@pytest.mark.parametrize("start", [MIDNIGHT, TEN_PM, HALF_PAST_NINE])
def test_night_threshold_switches_at_23_and_6(start):
    c = threshold("night", start, "charging.day_value=0.4", "charging.night_value=0.95")
    assert c.value(offset_s(start, 22, 59)) == 0.4
    assert c.value(offset_s(start, 23, 0)) == 0.95
    assert c.value(offset_s(start, 5, 59)) == 0.95
    assert c.value(offset_s(start, 6, 0)) == 0.4
    assert c.value(offset_s(start, 12, 0)) == 0.4
    assert c.value(offset_s(start, 2, 0)) == 0.95


def test_night_threshold_from_ten_pm_start_in_simulation_seconds():
    c = threshold("night", TEN_PM)
    assert c.value(59 * M) == c.cfg.day_value           # 22:59
    assert c.value(1 * H) == c.cfg.night_value          # 23:00
    assert c.value(7 * H + 59 * M) == c.cfg.night_value  # 05:59 next day
    assert c.value(8 * H) == c.cfg.day_value            # 06:00 next day
    assert c.value(8 * H + 24 * H) == c.cfg.day_value   # and the day after
    assert c.value(1 * H + 24 * H) == c.cfg.night_value


def test_night_window_that_does_not_wrap_midnight():
    c = threshold("night", MIDNIGHT, "charging.night_start_h=1", "charging.night_end_h=5",
                  "charging.day_value=0.2", "charging.night_value=0.8")
    assert [c.value(h * H) for h in (0, 0.99, 1, 4.99, 5, 23)] == [0.2, 0.2, 0.8, 0.8, 0.2, 0.2]


@pytest.mark.parametrize("start", [MIDNIGHT, TEN_PM])
def test_schedule_threshold_is_piecewise_constant(start):
    c = threshold("schedule", start, "charging.schedule=[[0, 0.9], [6, 0.3], [18, 0.6]]")
    expected = {(5, 59): 0.9, (6, 0): 0.3, (17, 59): 0.3, (18, 0): 0.6, (23, 59): 0.6,
                (0, 0): 0.9, (0, 1): 0.9}
    for (hour, minute), value in expected.items():
        assert c.value(offset_s(start, hour, minute)) == value, (hour, minute)


def test_always_threshold_is_constant():
    c = threshold("always", TEN_PM, "charging.always_value=0.77")
    assert {c.value(t) for t in np.arange(0, 3 * 24 * H, 997.0)} == {0.77}


def test_threshold_drives_who_is_sent_to_charge():
    """Night policy from 22:30: an idle car at SoC 0.6 stays out by day, is sent at 23:00."""
    sim = placed_sim([(LAT0, LON0, 0.6), (LAT0, LON0 + 0.001, 0.4)],
                     [(LAT0 + 0.01, LON0)],
                     overrides=["start=2024-05-01T22:30:00", "charging.threshold='night'",
                                "charging.day_value=0.4", "charging.night_value=0.95"], posts=4)
    sim.send_cars_to_chargers()          # 22:30: C = 0.4; SoC <= C is sent (inclusive)
    assert sim.fleet.state.tolist() == [CarState.IDLE, CarState.DRIVING_TO_CHARGER]
    sim.env.run(until=29 * M)
    sim.send_cars_to_chargers()          # 22:59: still day
    assert sim.fleet.state[0] == CarState.IDLE
    sim.env.run(until=30 * M)
    sim.send_cars_to_chargers()          # 23:00: night
    assert sim.fleet.state[0] == CarState.DRIVING_TO_CHARGER


def test_a_car_left_waiting_is_sent_once_a_station_frees_room():
    """The policy keeps cars it could not place and looks at them again when a post frees."""
    sim = placed_sim([(LAT0, LON0, 0.3), (LAT0, LON0 + 0.001, 0.5)], [(LAT0 + 0.005, LON0)],
                     overrides=["charging.alpha=1.0"], posts=1)
    f, ch = sim.fleet, sim.chargers
    sim.send_cars_to_chargers()          # the emptier car takes the only post; none left
    assert f.state.tolist() == [CarState.DRIVING_TO_CHARGER, CarState.IDLE]
    sim.env.run(until=M)
    sim.send_cars_to_chargers()          # nothing changed: still waiting
    assert f.state[1] == CarState.IDLE
    sim.env.run(until=H)                 # car 0 is plugged in; the station is busy
    sim.send_cars_to_chargers()
    assert f.state.tolist() == [CarState.CHARGING, CarState.IDLE] and ch.busy(0)
    sim.env.run(until=3 * H)             # car 0 is full and leaves the post
    assert f.state[0] == CarState.IDLE and not ch.busy(0)
    sim.send_cars_to_chargers()
    assert f.state[1] == CarState.DRIVING_TO_CHARGER and f.charger[1] == 0


# -- the alpha rule ---------------------------------------------------------------------------

def stations(posts, occupancy, driving) -> Chargers:
    n = len(posts)
    ch = Chargers(LAT0 + 0.01 * np.arange(n), np.full(n, LON0), np.asarray(posts), LAT0, 2)
    ch.occupancy[:] = occupancy
    ch.driving_to[:] = driving
    return ch


# (posts, occupied, driving there, alpha, available): free posts > alpha x driving, strictly
ALPHA_CASES = [
    (4, 2, 0, 0.0, True), (4, 4, 0, 0.0, False), (4, 3, 50, 0.0, True),
    (4, 2, 1, 1.0, True), (4, 2, 2, 1.0, False), (4, 2, 3, 1.0, False), (4, 0, 3, 1.0, True),
    (4, 2, 3, 0.5, True), (4, 2, 4, 0.5, False), (4, 2, 5, 0.5, False), (1, 0, 1, 0.5, True),
    (1, 0, 2, 0.5, False), (1, 1, 0, 0.5, False),
]


@pytest.mark.parametrize("posts, occupied, driving, alpha, expected", ALPHA_CASES)
def test_alpha_rule(posts, occupied, driving, alpha, expected):
    ch = stations([posts], [occupied], [driving])
    assert available_chargers(ch, alpha).tolist() == [expected]


def test_alpha_rule_is_per_station():
    ch = stations([4, 4, 4], [2, 2, 4], [2, 1, 0])
    assert available_chargers(ch, 1.0).tolist() == [False, True, False]
    assert available_chargers(ch, 0.5).tolist() == [True, True, False]
    assert available_chargers(ch, 0.0).tolist() == [True, True, False]


@pytest.mark.parametrize("alpha, sent", [(1.0, 2), (0.5, 4), (0.0, 7)])
def test_send_cars_to_chargers_respects_alpha(alpha, sent):
    cars = [(LAT0 + 0.001 * i, LON0 + 0.002, 0.3) for i in range(7)]
    sim = placed_sim(cars, [(LAT0, LON0)], overrides=[f"charging.alpha={alpha}"], posts=2)
    sim.send_cars_to_chargers()
    assert int((sim.fleet.state == CarState.DRIVING_TO_CHARGER).sum()) == sent
    assert sim.chargers.driving_to[0] == sent


# -- charger choice ---------------------------------------------------------------------------

def test_closest_available_charger_skips_unavailable_stations():
    ch = stations([2, 2, 2], [0, 0, 0], [0, 0, 0])  # at LAT0, LAT0+0.01, LAT0+0.02
    choose = CHARGER_CHOICES.get("closest_available")(charging_cfg(), None).choose
    lat, lon = np.array([LAT0 + 0.001, LAT0 + 0.019]), np.array([LON0, LON0])
    assert choose(lat, lon, ch, np.array([True, True, True])).tolist() == [0, 2]
    assert choose(lat, lon, ch, np.array([False, True, False])).tolist() == [1, 1]
    assert choose(lat, lon, ch, np.array([False, False, False])).tolist() == [-1, -1]


def test_power_of_d_charger_prefers_free_posts_among_the_d_nearest():
    ch = stations([4, 4, 4, 4], [3, 1, 1, 0], [0, 0, 0, 0])
    choose = CHARGER_CHOICES.get("power_of_d")(charging_cfg("charging.charger_d=3"), None).choose
    lat, lon = np.array([LAT0]), np.array([LON0])
    everything = np.ones(4, bool)
    assert choose(lat, lon, ch, everything).tolist() == [1]         # 3 free; tie 1-2 → nearer
    assert choose(lat, lon, ch, np.array([True, False, True, True])).tolist() == [2]
    # the emptiest station (3) is not among the 3 nearest; none of those available → not sent
    assert choose(lat, lon, ch, np.array([False, False, False, True])).tolist() == [-1]


# -- FIFO queue at a station (paper Algorithm 5) ----------------------------------------------

def occupancy_monitor(sim, log: list, step_s: float = 1.0):
    while True:
        log.append((sim.env.now, sim.chargers.occupancy.copy(), len(sim.chargers.queue[0])))
        yield sim.env.timeout(step_s)


@pytest.mark.parametrize("posts", [1, 2])
def test_cars_charge_in_arrival_order(posts):
    # distances to the station make the arrival order 2, 0, 3, 1, 4 (not the id order)
    offsets = [0.002, 0.003, 0.001, 0.0025, 0.004]
    cars = [(LAT0 + o, LON0, 0.85) for o in offsets]
    sim = placed_sim(cars, [(LAT0, LON0)], posts=posts)
    log: list = []
    sim.env.process(occupancy_monitor(sim, log))
    for car in range(len(cars)):
        sim.drive_to_charger(car, 0)
    sim.env.run(until=10 * H)
    arrival_order = list(np.argsort(offsets))
    sessions = rows(sim.rec.session_table())
    assert [s.car for s in sessions if s.outcome == "full"] == arrival_order
    plug = {s.car: s.plug_s for s in sessions}
    arrive = {s.car: s.arrive_s for s in sessions}
    assert [arrive[c] for c in arrival_order] == sorted(arrive.values())
    assert [plug[c] for c in arrival_order] == sorted(plug.values())
    end = {s.car: s.end_s for s in sessions}
    for earlier, later in zip(arrival_order, arrival_order[posts:], strict=False):
        # a queued car plugs in exactly when a post frees up, never earlier
        assert plug[later] >= end[earlier] - 1e-9
    assert max(int(occ[0]) for _, occ, _ in log) == posts
    assert all(int(occ[0]) <= posts for _, occ, _ in log)
    assert max(q for *_, q in log) == len(cars) - posts
    assert sim.chargers.occupancy[0] == 0 and not sim.chargers.queue[0]
    assert np.allclose(sim.fleet.soc, 1.0)
    assert (sim.fleet.state == CarState.IDLE).all()


def test_a_full_charge_takes_energy_over_power():
    sim = placed_sim([(LAT0, LON0, 0.5)], [(LAT0, LON0)],
                     overrides=["fleet.battery_kwh=40", "fleet.charge_rate_kw=10"])
    sim.drive_to_charger(0, 0)
    sim.env.run(until=5 * H)
    (session,) = rows(sim.rec.session_table())
    assert session.outcome == "full" and session.kwh == pytest.approx(20.0)
    assert session.end_s - session.plug_s == pytest.approx(20.0 / 10.0 * H)
    assert sim.fleet.charged_kwh[0] == pytest.approx(20.0)
    assert sim.fleet.soc[0] == pytest.approx(1.0)


def test_charging_stops_at_target_soc():
    sim = placed_sim([(LAT0, LON0, 0.5)], [(LAT0, LON0)], overrides=["charging.target_soc=0.8"])
    sim.drive_to_charger(0, 0)
    sim.env.run(until=5 * H)
    assert sim.fleet.soc[0] == pytest.approx(0.8)
    assert sim.fleet.charged_kwh[0] == pytest.approx(0.3 * sim.fleet.battery_kwh)
