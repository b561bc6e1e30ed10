"""Property: the engine's cached charging decision equals a naive one that looks at every idle car
at every arrival.

The simulation reruns its charging policy only when something it depends on changed (a car
became idle, a station freed room, C(t) moved) and then only for the idle cars it has not placed
yet (``Simulation.send_cars_to_chargers``). The reference below has no such memory: at every
request it takes every idle car with SoC ≤ C(t), emptiest first, and sends each to the station
the charger choice picks among those the alpha rule allows at that moment. On random small
fleets, both must produce the same event log, legs and charging sessions.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st
from placed import LAT0, LON0, placed_sim

from evsumo.domain.states import CarState
from evsumo.engine.simulation import Simulation
from evsumo.policies.charging import available_chargers

HORIZON_S = 2 * 3600.0
IDLE = int(CarState.IDLE)


def naive_send_cars_to_chargers(sim: Simulation) -> None:
    """The charging decision of one arrival, from scratch: every idle car is looked at."""
    f, ch, cfg = sim.fleet, sim.chargers, sim.charge_cfg
    c_t = sim.policies.threshold.value(sim.env.now)
    waiting = [car for car in np.flatnonzero(f.state == IDLE).tolist()
               if f.soc[car] <= c_t and f.soc[car] < cfg.target_soc and not sim._stranded[car]]
    waiting.sort(key=lambda car: f.soc[car])          # emptiest first; ties by car number
    available = available_chargers(ch, cfg.alpha)
    for car in waiting:
        if not available.any():
            return
        one = np.array([car])
        station = int(sim.policies.charger_choice.choose(f.lat[one], f.lon[one], ch,
                                                         available)[0])
        if station < 0:
            continue
        miles, _ = sim.travel.estimate(f.lat[one], f.lon[one], ch.lat[[station]],
                                       ch.lon[[station]])
        if miles[0] * f.kwh_per_mi > f.soc[car] * f.battery_kwh:   # cannot get there
            station = int(sim._nearest_reachable(one)[0])
            if station < 0:
                continue
        sim.drive_to_charger(car, station)
        if sim._sent_now is not None:
            sim._sent_now.append(car)
        if cfg.alpha_check == "per_car":
            free = ch.posts[station] - ch.occupancy[station]
            available[station] = free > cfg.alpha * ch.driving_to[station]


def point(draw, spread: float = 0.02) -> tuple[float, float]:
    return (LAT0 + draw(st.floats(-spread, spread)), LON0 + draw(st.floats(-spread, spread)))


@st.composite
def small_fleets(draw) -> dict:
    """Cars, stations, requests and policy settings of one small run: small batteries that
    charge in minutes, few posts, and C(t) changing inside the run, so that cars wait for a
    station, stations fill and free up, and C(t) moves while cars are idle."""
    cars = [(*point(draw), draw(st.floats(0.0, 1.0)))
            for _ in range(draw(st.integers(2, 12)))]
    stations = [point(draw) for _ in range(draw(st.integers(1, 4)))]
    count = draw(st.integers(5, 40))
    times = sorted(draw(st.lists(st.floats(0.0, HORIZON_S - 1.0), min_size=count,
                                 max_size=count)))
    trips = [(t, *point(draw), *point(draw)) for t in times]
    start_h = draw(st.integers(0, 21))
    change_h = sorted(draw(st.lists(st.floats(0.05, 1.95), min_size=2, max_size=2,
                                    unique=True)))
    first, second = (round(start_h + h, 3) for h in change_h)
    levels = [round(draw(st.floats(0.05, 1.0)), 3) for _ in range(3)]
    overrides = [
        f"charging.threshold='{draw(st.sampled_from(['always', 'night', 'schedule']))}'",
        f"charging.always_value={levels[0]}",
        f"charging.day_value={levels[1]}", f"charging.night_value={levels[2]}",
        f"charging.night_start_h={first}", f"charging.night_end_h={second}",
        f"charging.schedule=[[0, {levels[0]}], [{first}, {levels[1]}], [{second}, {levels[2]}]]",
        f"start=2024-05-01T{start_h:02d}:00:00",
        f"charging.alpha={draw(st.sampled_from([0.0, 0.5, 1.0]))}",
        f"charging.alpha_check='{draw(st.sampled_from(['per_car', 'per_arrival']))}'",
        f"charging.charger_choice='{draw(st.sampled_from(['closest_available', 'power_of_d']))}'",
        f"charging.charger_d={draw(st.integers(1, 3))}",
        f"charging.interruption={str(draw(st.booleans())).lower()}",
        f"charging.snapshot={str(draw(st.booleans())).lower()}",
        f"charging.target_soc={draw(st.sampled_from([0.8, 1.0]))}",
        f"matching.available='{draw(st.sampled_from(['idle', 'idle_charging_waiting']))}'",
        f"matching.policy='{draw(st.sampled_from(['closest', 'power_of_d']))}'",
        "matching.d=2",
        f"fleet.battery_kwh={draw(st.sampled_from([5.0, 20.0]))}",
        f"fleet.charge_rate_kw={draw(st.sampled_from([20.0, 60.0]))}",
        f"fleet.consumption_wh_per_mi={draw(st.sampled_from([230.0, 1000.0]))}",
    ]
    return {"cars": cars, "stations": stations, "trips": trips, "overrides": overrides,
            "posts": draw(st.integers(1, 3))}


def run(case: dict, naive: bool) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    sim = placed_sim(case["cars"], case["stations"], case["trips"], case["overrides"],
                     posts=case["posts"])
    if naive:
        sim.send_cars_to_chargers = lambda: naive_send_cars_to_chargers(sim)
    sim.run(HORIZON_S, 600.0)
    return sim.rec.event_table(), sim.rec.leg_table(), sim.rec.session_table()


@settings(max_examples=50, deadline=None, derandomize=True, database=None)
@given(small_fleets())
def test_cached_charging_makes_the_choices_of_the_naive_reference(case):
    events, legs, sessions = run(case, naive=False)
    ref_events, ref_legs, ref_sessions = run(case, naive=True)
    pd.testing.assert_frame_equal(events, ref_events)
    pd.testing.assert_frame_equal(legs, ref_legs)
    pd.testing.assert_frame_equal(sessions, ref_sessions)
