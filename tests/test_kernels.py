"""The compiled hot-path kernels against the numpy formulas they replaced: the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from evsumo.domain.fleet import Chargers
from evsumo.domain.states import CarState
from evsumo.engine import kernels
from evsumo.policies.protocols import Candidates
from evsumo.travel.teleport import TeleportTravel

CHARGING, TO_CHARGER = int(CarState.CHARGING), int(CarState.DRIVING_TO_CHARGER)


@pytest.fixture
def fleet_arrays():
    rng = np.random.default_rng(7)
    n = 500
    state = rng.integers(0, 6, n).astype(np.int8)
    lat, lon = rng.uniform(40.7, 40.8, n), rng.uniform(-74.0, -73.9, n)
    soc = rng.uniform(0.0, 1.0, n)
    start = np.where(state == CHARGING, rng.uniform(0, 5000, n), np.nan)
    return state, lat, lon, soc, start


def test_candidates_now_matches_the_numpy_formula(fleet_arrays):
    state, lat, lon, soc, start = fleet_arrays
    cars = np.flatnonzero(state != 1)
    now, kw, target, battery = 6000.0, 19.2, 0.9, 51.75
    out, moving = np.empty((3, cars.size)), np.empty(cars.size, np.intp)
    m = kernels.candidates_now(cars, state, lat, lon, soc, start, now, CHARGING, TO_CHARGER,
                               kw, target, battery, out, moving)
    # the numpy code of Simulation._positions_now before the kernel
    ref_soc = soc[cars]
    plugged = np.flatnonzero(state[cars] == CHARGING)
    kwh = np.minimum(kw * (now - start[cars[plugged]]) / 3600.0,
                     (target - soc[cars[plugged]]) * battery)
    ref_soc[plugged] += np.maximum(kwh, 0.0) / battery
    assert out[0].tobytes() == lat[cars].tobytes() and out[1].tobytes() == lon[cars].tobytes()
    assert out[2].tobytes() == ref_soc.tobytes()
    assert moving[:m].tolist() == np.flatnonzero(state[cars] == TO_CHARGER).tolist()
    assert 0 < plugged.size and 0 < m < cars.size     # the data exercises every branch


def test_feasible_and_place_moving_match_numpy():
    rng = np.random.default_rng(3)
    soc, mi, sec = rng.uniform(0, 1, 300), rng.uniform(0, 10, 300), rng.uniform(0, 4000, 300)
    for cap in (np.inf, 2700.0):
        out = np.empty(300, bool)
        kernels.feasible(soc, mi, sec, 51.75, 0.3, 12.0, cap, out)
        assert out.tolist() == ((soc * 51.75 - mi * 0.3 >= 12.0) & (sec <= cap)).tolist()
    lat, lon, soc2 = (rng.uniform(0, 1, 300) for _ in range(3))
    ref = soc2.copy()
    moving = np.array([3, 17, 250])
    kernels.place_moving(lat, lon, soc2, moving, mi[:3], sec[:3], mi[3:6], 0.3, 51.75)
    ref[moving] -= mi[3:6] * 0.3 / 51.75
    assert soc2.tobytes() == ref.tobytes() and lat[moving].tolist() == mi[:3].tolist()


def test_cars_to_charge_keeps_the_emptiest_first_in_car_order():
    rng = np.random.default_rng(5)
    soc = np.round(rng.uniform(0, 1, 400), 2)        # rounded: many equal SoCs
    stranded = rng.random(400) < 0.1
    cars = np.sort(rng.choice(400, 250, replace=False))
    got = kernels.cars_to_charge(cars, soc, stranded, 0.8, 0.9)
    keep = (soc[cars] <= 0.8) & (soc[cars] < 0.9) & ~stranded[cars]
    ref = cars[keep][np.argsort(soc[cars][keep], kind="stable")]
    assert got.tolist() == ref.tolist() and got.size > 100


@pytest.mark.parametrize("k", [1, 2, 5, 10, 40])
def test_nearest_k_is_the_lexsort_order_with_the_kths_ties_and_nan(k):
    rng = np.random.default_rng(k)
    for _ in range(200):
        n = int(rng.integers(k + 1, 300))
        pickup = rng.integers(0, 15, n).astype(float) * 60.0     # many equal estimates
        pickup[rng.random(n) < 0.02] = np.nan
        car = rng.permutation(2101)[:n]
        cand = Candidates(car, pickup, pickup, pickup, np.ones(n, bool))
        order = np.lexsort((car, pickup))
        kth = pickup[order[k - 1]]
        expected = order[:k].tolist() + [i for i in order[k:].tolist() if pickup[i] == kth]
        assert cand.nearest(k).tolist() == expected     # the k nearest and every tie of the k-th


def test_teleport_where_many_matches_the_per_leg_where():
    import simpy
    env = simpy.Environment()
    travel = TeleportTravel(correction_factor=1.38, speed_mph=11.21)
    travel.start(env)
    rng = np.random.default_rng(2)
    legs = [travel.drive(c, "to_charger", tuple(rng.uniform([40.7, -74.0], [40.8, -73.9])),
                         tuple(rng.uniform([40.7, -74.0], [40.8, -73.9]))) for c in range(50)]
    legs.append(travel.drive(50, "to_charger", (40.75, -73.95), (40.75, -73.95)))   # no length
    env.run(until=300.0)
    cars = np.arange(51)
    lat, lon, miles = travel.where_many(cars, legs)
    for i, leg in enumerate(legs):
        one = travel.where(leg)
        assert (lat[i], lon[i]) == pytest.approx((one.lat, one.lon), abs=1e-12)
        assert miles[i] == pytest.approx(one.distance_mi, abs=1e-12)
    assert (lat[50], lon[50], miles[50]) == (40.75, -73.95, 0.0)


@pytest.mark.parametrize("p", [1, 2])
def test_nearest_available_station_is_the_plane_distance_argmin(p):
    rng = np.random.default_rng(p)
    ch = Chargers(rng.uniform(40.7, 40.8, 270), rng.uniform(-74.0, -73.9, 270),
                  np.full(270, 4), 40.75, p)
    lat, lon = rng.uniform(40.7, 40.8, 600), rng.uniform(-74.0, -73.9, 600)
    lat[:50], lon[:50] = ch.lat[0], ch.lon[0]        # at a station: distance zero
    available = rng.random(270) < 0.3
    ref = np.where(available, ch.plane_miles(lat, lon), np.inf).argmin(axis=1)
    assert ch.nearest_available(lat, lon, available).tolist() == ref.tolist()
    assert (ch.nearest_available(lat, lon, np.zeros(270, bool)) == -1).all()


def test_state_filters_masks_and_the_engines_kept_mask_agree():
    from evsumo.domain.fleet import Fleet
    from evsumo.engine.run import build_run
    from evsumo.policies.registry import AVAILABLE_SETS
    from evsumo.scenario import load_scenario
    rng = np.random.default_rng(4)
    fleet = Fleet(np.zeros(300), np.zeros(300), np.ones(300), 51.75, 0.3, 19.2)
    fleet.state[:] = rng.integers(0, 6, 300)
    for name in ("idle", "idle_charging_waiting", "idle_charging_waiting_driving"):
        f = AVAILABLE_SETS.get(name)(None, rng)
        assert f.mask(fleet, 0.0).tolist() == np.isin(fleet.state, sorted(f.states)).tolist()
    # after a run with interruptions, the mask the engine kept is the filter's own
    scenario = load_scenario(None, ["preset='paper'", "fleet.size=60", "chargers.count=6",
                                    "duration_h=3", "demand.source='synthetic'",
                                    "demand.rate_per_min=4.0", "output.progress=false"])
    with build_run(scenario) as run:
        run.simulate()
        sim = run.sim
        assert sim.counters.get("matched_from_driving_to_charger", 0) > 0
        expected = sim.policies.available.mask(sim.fleet, sim.env.now)
        assert sim._admitted.tolist() == expected.tolist()
