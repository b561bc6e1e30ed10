"""Interrupt charging (paper Algorithm 4): each branch leaves SoC, position and stations right."""

from __future__ import annotations

import numpy as np
import pytest
from placed import LAT0, LON0, placed_sim, rows

from evsumo.domain.states import CarState, TripState
from evsumo.geo import haversine_mi_scalar

S = CarState
STATION = (LAT0 + 0.02, LON0 + 0.01)
# the request every test dispatches the car to; far enough that the trip outlasts the checks
TRIP = (0.0, LAT0 - 0.01, LON0, LAT0 - 0.03, LON0)


def events(sim, kind: str, car: int) -> list:
    table = sim.rec.event_table()
    return rows(table[(table["kind"] == kind) & (table["car"] == car)])


def car_states(sim, car: int) -> list[str]:
    return [e.state for e in events(sim, "car", car)]


def sessions(sim) -> list:
    return rows(sim.rec.session_table())


def legs(sim) -> list:
    return rows(sim.rec.leg_table())


def seconds_per_mile(sim) -> float:
    return 3600.0 / sim.scenario.travel.speed_mph


# -- driving to the charger -------------------------------------------------------------------

@pytest.mark.parametrize("share", [0.0, 0.25, 0.6, 1.0])
def test_interrupting_a_drive_to_the_charger(share):
    origin = (LAT0, LON0)
    sim = placed_sim([(*origin, 0.5)], [STATION], [TRIP])
    f = sim.fleet
    miles = haversine_mi_scalar(*origin, *STATION)
    drive_s = miles * seconds_per_mile(sim)
    sim.drive_to_charger(0, 0)
    assert sim.chargers.driving_to[0] == 1
    if share > 0:
        sim.env.run(until=share * drive_s)
    sim.start_trip(0, 0)

    # position: on the straight line, at the share of the way driven; SoC less that distance
    expect_lat = origin[0] + share * (STATION[0] - origin[0])
    expect_lon = origin[1] + share * (STATION[1] - origin[1])
    expect_soc = 0.5 - share * miles * f.kwh_per_mi / f.battery_kwh
    (marker,) = events(sim, "interrupt", 0)
    assert marker.state == "DRIVING_TO_CHARGER"
    assert marker.soc == pytest.approx(expect_soc, abs=1e-12)
    assert (marker.lat, marker.lon) == pytest.approx((expect_lat, expect_lon), abs=1e-12)
    assert f.soc[0] == pytest.approx(expect_soc, abs=1e-12)
    assert f.consumed_kwh[0] == pytest.approx(share * miles * f.kwh_per_mi, abs=1e-12)
    assert sim.chargers.driving_to[0] == 0
    leg = [leg for leg in legs(sim) if leg.leg == "to_charger"]
    assert len(leg) == 1 and leg[0].outcome == "interrupted"
    assert leg[0].distance_mi == pytest.approx(share * miles, abs=1e-12)
    assert f.state[0] == S.DRIVING_WITHOUT_PASSENGER
    assert f.leg[0].origin == pytest.approx((expect_lat, expect_lon), abs=1e-12)

    # the abandoned drive never completes: the car never queues or charges there
    sim.env.run(until=10 * 3600)
    assert car_states(sim, 0) == ["DRIVING_TO_CHARGER", "IDLE", "DRIVING_WITHOUT_PASSENGER",
                                  "DRIVING_WITH_PASSENGER", "IDLE"]
    assert sim.rec.trip_state[0] == TripState.COMPLETED
    assert not sim.chargers.queue[0] and sim.chargers.occupancy[0] == 0
    assert sim.chargers.driving_to[0] == 0
    assert sessions(sim) == []


def test_a_car_driving_to_a_charger_is_ranked_where_it_is_now():
    """Car 0 drives from far away towards a station next to the request; car 1 waits idle
    half-way. At the start car 1 is nearer; once car 0 has covered most of its drive, car 0."""
    station = (LAT0 + 0.001, LON0)
    cars = [(LAT0 + 0.05, LON0, 0.9), (LAT0 + 0.02, LON0, 0.9)]
    trip = (0.0, LAT0, LON0, LAT0 - 0.02, LON0)
    for frac, expected in [(0.1, 1), (0.9, 0)]:
        sim = placed_sim(cars, [station], [trip],
                         ["matching.available='idle_charging_waiting_driving'",
                          "matching.policy='closest_available'"])
        drive_s = haversine_mi_scalar(*cars[0][:2], *station) * seconds_per_mile(sim)
        sim.drive_to_charger(0, 0)
        sim.env.run(until=frac * drive_s)
        sim.match(0)
        assert sim.rec.trip_car[0] == expected, frac


# -- waiting at the charger -------------------------------------------------------------------

def charging_and_waiting(posts: int = 1):
    """Car 0 charges at the station (arrived at t = 0), car 1 arrives later and waits."""
    cars = [(*STATION, 0.3), (STATION[0] + 0.004, STATION[1], 0.6)]
    sim = placed_sim(cars, [STATION], [TRIP], posts=posts)
    sim.drive_to_charger(0, 0)
    sim.drive_to_charger(1, 0)
    sim.env.run(until=120)
    assert sim.fleet.state.tolist() == [S.CHARGING, S.WAITING_FOR_CHARGER]
    assert list(sim.chargers.queue[0]) == [1]
    return sim


def test_interrupting_a_car_waiting_in_the_queue():
    sim = charging_and_waiting()
    f = sim.fleet
    soc, position = float(f.soc[1]), (float(f.lat[1]), float(f.lon[1]))
    charged_before = float(f.charged_kwh[1])
    sim.env.run(until=600)
    sim.start_trip(1, 0)
    assert f.soc[1] == soc                              # waiting does not change SoC
    marker = events(sim, "interrupt", 1)[0]
    assert (marker.lat, marker.lon) == position
    assert f.charged_kwh[1] == charged_before
    assert not sim.chargers.queue[0]                    # left the queue
    assert sim.chargers.occupancy[0] == 1               # car 0 goes on charging
    assert f.state[0] == S.CHARGING
    last = sessions(sim)[-1]
    assert last.car == 1 and last.outcome == "left_queue"
    assert np.isnan(last.plug_s)                        # never plugged in
    sim.env.run(until=10 * 3600)
    assert "CHARGING" not in car_states(sim, 1)         # it is not called back later
    assert [s.car for s in sessions(sim) if s.outcome == "full"] == [0]


# -- charging ---------------------------------------------------------------------------------

@pytest.mark.parametrize("queued", [False, True])
def test_interrupting_a_charging_car(queued):
    if queued:
        sim = charging_and_waiting()
    else:
        sim = placed_sim([(*STATION, 0.3)], [STATION], [TRIP])
        sim.drive_to_charger(0, 0)
        sim.env.run(until=120)
    f = sim.fleet
    plug_s = float(f.charge_start_s[0])
    elapsed = 1800.0
    sim.env.run(until=plug_s + elapsed)
    sim.start_trip(0, 0)

    kwh = f.charge_kw * elapsed / 3600.0
    assert f.charged_kwh[0] == pytest.approx(kwh)
    assert f.soc[0] == pytest.approx(0.3 + kwh / f.battery_kwh)
    assert events(sim, "interrupt", 0)[0].soc == pytest.approx(0.3 + kwh / f.battery_kwh)
    assert (f.lat[0], f.lon[0]) == STATION
    first = sessions(sim)[0]
    assert (first.car, first.outcome, first.plug_s, first.end_s) == (0, "interrupted", plug_s,
                                                                     plug_s + elapsed)
    assert first.kwh == pytest.approx(kwh)
    assert f.state[0] == S.DRIVING_WITHOUT_PASSENGER
    if queued:   # the post went straight to the next car in the queue
        assert sim.chargers.occupancy[0] == 1
        assert f.state[1] == S.CHARGING and f.charge_start_s[1] == sim.env.now
        assert not sim.chargers.queue[0]
    else:
        assert sim.chargers.occupancy[0] == 0

    # the interrupted charge never completes: SoC is not set to the target later
    sim.env.run(until=20 * 3600)
    assert [s.car for s in sessions(sim)].count(0) == 1
    assert car_states(sim, 0).count("CHARGING") == 1
    assert sim.chargers.occupancy[0] == 0
    if queued:
        full = [s for s in sessions(sim) if s.car == 1]
        assert len(full) == 1 and full[0].outcome == "full" and full[0].plug_s == plug_s + elapsed


def test_interrupt_at_the_instant_the_drive_ends():
    """Dispatched exactly when it reaches the station: it is there, but does not queue."""
    sim = placed_sim([(LAT0, LON0, 0.5)], [STATION], [TRIP])
    miles = haversine_mi_scalar(LAT0, LON0, *STATION)
    sim.drive_to_charger(0, 0)
    sim.env.run(until=miles * seconds_per_mile(sim))
    sim.start_trip(0, 0)
    marker = events(sim, "interrupt", 0)[0]
    assert marker.state == "DRIVING_TO_CHARGER"
    assert (marker.lat, marker.lon) == pytest.approx(STATION, abs=1e-12)
    sim.env.run(until=10 * 3600)
    assert not sim.chargers.queue[0] and sim.chargers.occupancy[0] == 0
    assert sim.fleet.consumed_kwh[0] == pytest.approx(
        (miles + sum(leg.distance_mi for leg in legs(sim) if leg.leg != "to_charger"))
        * sim.fleet.kwh_per_mi)


# -- through the arrival process --------------------------------------------------------------

def test_a_request_interrupts_a_charge_during_a_run():
    """Request 0 sends the car to charge and finds nobody; request 1 interrupts the charge."""
    car = (LAT0 + 0.004, LON0, 0.5)
    trips = [(0.0, LAT0 + 0.05, LON0, LAT0 + 0.06, LON0),
             (1800.0, LAT0 + 0.003, LON0, LAT0 - 0.01, LON0)]
    sim = placed_sim([car], [(LAT0, LON0)], trips, posts=1)
    sim.run(3600.0, 60.0)
    assert list(sim.rec.trip_state) == [TripState.RENEGED, TripState.COMPLETED]
    assert sim.rec.trip_reason[0] == "no_car"
    assert [s.outcome for s in sessions(sim)] == ["interrupted"]
    assert car_states(sim, 0)[:5] == ["DRIVING_TO_CHARGER", "WAITING_FOR_CHARGER", "CHARGING",
                                      "IDLE", "DRIVING_WITHOUT_PASSENGER"]
    f = sim.fleet
    assert f.initial_kwh[0] + f.charged_kwh[0] - f.consumed_kwh[0] == pytest.approx(
        f.soc[0] * f.battery_kwh, abs=1e-9)


def test_interrupt_at_the_instant_the_charge_ends():
    """Dispatched at the very instant its charge completes: full energy, credited once."""
    sim = placed_sim([(*STATION, 0.6)], [STATION], [TRIP])
    f = sim.fleet
    sim.drive_to_charger(0, 0)
    sim.env.run(until=1.0)
    kwh = (sim.scenario.charging.target_soc - 0.6) * f.battery_kwh
    sim.env.run(until=f.charge_start_s[0] + kwh / f.charge_kw * 3600)
    sim.start_trip(0, 0)
    sim.env.run(until=10 * 3600)
    assert len(sessions(sim)) == 1
    assert sessions(sim)[0].kwh == pytest.approx(kwh)
    assert f.charged_kwh[0] == pytest.approx(kwh)
    assert sim.chargers.occupancy[0] == 0
    assert car_states(sim, 0).count("IDLE") == 2   # after the charge, after the trip
    assert f.initial_kwh[0] + f.charged_kwh[0] - f.consumed_kwh[0] == pytest.approx(
        f.soc[0] * f.battery_kwh, abs=1e-9)
