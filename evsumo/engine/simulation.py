"""The fleet controller: the paper's Algorithms 1–5 as SimPy processes over numpy state.

One :class:`Simulation` owns the SimPy environment, the fleet and charger arrays, the
policies and the recorder. It never knows which travel model moves the cars: every drive
goes through ``travel.drive`` and every interrupted drive through ``travel.interrupt``.

State changes that must be seen at once by the next request at the same instant (a car
being matched, a charge being interrupted) are made synchronously in the caller; SimPy
processes only wait for drives and charges to end.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass
from functools import partial

import numpy as np
import pandas as pd
import simpy

from evsumo.domain.fleet import Chargers, Fleet
from evsumo.domain.states import CarState, ChargerState, TripState
from evsumo.engine import kernels
from evsumo.engine.eta import charging_eta, matching_eta
from evsumo.policies.charging import available_chargers
from evsumo.policies.protocols import AvailableSet, Candidates, ChargerChoice, Selector, Threshold
from evsumo.travel.base import TravelModel

STATE_NAMES = {int(s): s.name for s in CarState}
#: the KPI counter of the matches that took a car in each state
MATCHED_FROM = {int(s): f"matched_from_{s.name.lower()}" for s in CarState}
TRIP_STATE_NAMES = {s: s.name for s in TripState}   # Enum.name is a slow descriptor
# Plain ints: numpy comparisons with IntEnum members are several times slower on the hot path.
IDLE, TO_PICKUP, WITH_PASSENGER, TO_CHARGER, WAITING, CHARGING = (int(s) for s in CarState)


@dataclass(frozen=True)
class Demand:
    """The trip table as arrays (times in s from start, positions in degrees)."""

    time_s: np.ndarray
    pickup_lat: np.ndarray
    pickup_lon: np.ndarray
    dropoff_lat: np.ndarray
    dropoff_lon: np.ndarray
    trip_mi: np.ndarray          # trip miles: the travel model's estimate, or the recorded miles
    reserve_mi: np.ndarray       # miles kept for after the drop-off (matching.reserve[_factor])
    recorded_mi: np.ndarray | None = None   # travel.trip_legs = "recorded": the leg's miles,
    recorded_s: np.ndarray | None = None    # and seconds (NaN: the travel model drives it)

    @property
    def size(self) -> int:
        return len(self.time_s)


@dataclass(frozen=True)
class Policies:
    """The policy objects of one run."""

    available: AvailableSet
    selector: Selector
    threshold: Threshold
    charger_choice: ChargerChoice


class Simulation:
    """A run of the fleet controller over one demand."""

    def __init__(self, scenario, env: simpy.Environment, fleet: Fleet, chargers: Chargers,
                 demand: Demand, travel: TravelModel, policies: Policies, recorder):
        self.scenario = scenario
        self.env = env
        self.fleet = fleet
        self.chargers = chargers
        self.demand = demand
        self.travel = travel
        self.policies = policies
        self.rec = recorder
        self.charge_cfg = scenario.charging
        self.trips_in_progress = 0
        self._drained: simpy.Event | None = None
        self.counters = {"low_soc_sent_to_nearest_charger": 0, "stranded_cars": 0,
                         "battery_depleted": 0, "failed_legs": 0}
        self._stranded = np.zeros(fleet.size, bool)   # idle, and cannot reach any station
        # The charging policy only needs rerunning after a car became idle or a station freed
        # room (or C(t) changed): otherwise it would make exactly the choices it made last time.
        # It looks only at the idle cars it has not placed yet (``_to_place``: those that became
        # idle since, and those it could not place last time); a new C(t) makes it look at
        # every idle car.
        self._charging_stale = True
        self._last_c_t = float("nan")
        self._to_place: set[int] = set()
        self._min_kwh = scenario.matching.min_soc * fleet.battery_kwh
        # The fleet's constants as 0-d arrays for the per-request arithmetic on a few cars: a
        # Python float operand costs numpy a conversion per call, more than the arithmetic.
        self._battery_kwh = np.array(fleet.battery_kwh)
        self._kwh_per_mi = np.array(fleet.kwh_per_mi)
        self._charge_kw = np.array(fleet.charge_kw)
        self._target_soc = np.array(scenario.charging.target_soc)
        self._s_per_h, self._zero = np.array(3600.0), np.array(0.0)
        cap = scenario.matching.max_pickup_min
        self._max_pickup_s = cap * 60.0 if cap > 0 else np.inf
        # charging.snapshot: cars this arrival's charging decision sent (matching sees them idle)
        self._sent_now: list[int] | None = [] if scenario.charging.snapshot else None
        # An available-set filter on the state alone: the mask is kept here, one store per
        # state change, instead of three numpy calls over the fleet per request.
        states = getattr(policies.available, "states", None)
        self._admits = None if states is None else [s in states for s in range(len(CarState))]
        self._admitted = (None if self._admits is None
                          else np.array([self._admits[s] for s in fleet.state.tolist()]))
        # matching.eta / charging.eta = "network": re-rankers over the travel model's ETAs
        self._match_eta = matching_eta(scenario, travel, self.counters)
        self._charge_eta = charging_eta(scenario, travel, self.counters)

    # -- bookkeeping -------------------------------------------------------------------
    def _set_state(self, car: int, state: int, trip: int = -1, charger: int = -1) -> None:
        f = self.fleet
        f.state[car] = state
        if self._admitted is not None:
            self._admitted[car] = self._admits[state]   # type: ignore[index]
        if state == IDLE:
            self._charging_stale = True
            self._to_place.add(car)
        else:
            self._to_place.discard(car)
        # positional, in the event columns' order: keywords cost 30% more on ~2M events
        self.rec.event(self.env.now, "car", STATE_NAMES[state], car, trip, charger, f.soc[car],
                       f.lat[car], f.lon[car])

    def _trip_state(self, trip: int, state: TripState, car: int = -1, reason: str = "") -> None:
        self.rec.trip_state[trip] = state
        if reason:
            self.rec.trip_reason[trip] = reason
        d = self.demand
        self.rec.event(self.env.now, "trip", TRIP_STATE_NAMES[state], car, trip, -1, np.nan,
                       d.pickup_lat[trip], d.pickup_lon[trip])    # positional, as above

    def _charger_event(self, charger: int) -> None:
        c = self.chargers
        state = (ChargerState.BUSY if c.busy(charger) else ChargerState.AVAILABLE).name
        self.rec.event(time_s=self.env.now, kind="charger", state=state, charger=charger,
                       lat=c.lat[charger], lon=c.lon[charger])

    def _consume(self, car: int, miles: float) -> None:
        f = self.fleet
        need = miles * f.kwh_per_mi
        have = f.soc[car] * f.battery_kwh
        if need > have:
            self.counters["battery_depleted"] += 1
            need = have
        f.consumed_kwh[car] += need
        f.soc[car] = (have - need) / f.battery_kwh

    def _arrive(self, car: int, leg, result, trip: int = -1, charger: int = -1,
                outcome: str = "arrived") -> None:
        """Account a finished (or interrupted) leg: energy, position, the leg record."""
        f = self.fleet
        self._consume(car, result.distance_mi)
        f.lat[car], f.lon[car] = result.lat, result.lon
        f.leg[car] = None
        outcome = result.failed or outcome
        if result.failed:
            self.counters["failed_legs"] += 1
            by_reason = f"failed_legs_{result.failed}"
            self.counters[by_reason] = self.counters.get(by_reason, 0) + 1
        self.rec.leg(car=car, trip=trip, charger=charger, kind=leg.kind, start_s=leg.start_s,
                     end_s=self.env.now, distance_mi=result.distance_mi,
                     estimate_mi=leg.estimate_mi, estimate_s=leg.estimate_s, outcome=outcome)

    # -- arrivals ---------------------------------------------------------------------
    def arrivals(self):
        """The arrival process: for each request, run the charging policy, then matching."""
        d = self.demand
        for trip in range(d.size):
            wait = d.time_s[trip] - self.env.now
            if wait > 0:
                yield self.env.timeout(wait)
            if self._sent_now is not None:
                self._sent_now.clear()
            self.send_cars_to_chargers()
            self.match(trip)

    def match(self, trip: int) -> None:
        """Paper §5.1: filter the available cars, let the selector choose, start the trip."""
        f, d = self.fleet, self.demand
        self._trip_state(trip, TripState.WAITING)
        mask = (self.policies.available.mask(f, self.env.now) if self._admitted is None
                else self._admitted.copy())
        if not self.charge_cfg.interruption:
            mask &= f.state == IDLE
        if self._sent_now:
            mask[self._sent_now] = True      # idle in the snapshot taken before charging
        cars = mask.nonzero()[0]
        chosen = -1
        if cars.size:
            lat, lon, soc = self._positions_now(cars)
            pickup_mi, pickup_s = self.travel.estimate(lat, lon, d.pickup_lat[trip],
                                                       d.pickup_lon[trip])
            cand = Candidates(cars, pickup_mi, pickup_s, soc,
                              self._feasible(trip, pickup_mi, pickup_s, soc))
            if self._match_eta is not None:
                cand = self._match_eta.candidates(cand, lat, lon, d.pickup_lat[trip],
                                                  d.pickup_lon[trip], partial(self._feasible, trip))
            i = self.policies.selector.select(cand)
            chosen = int(cand.car[i]) if i >= 0 else -1
        self.policies.selector.after_arrival(f, self.env.now, chosen >= 0)
        if chosen < 0:
            if cars.size == 0:
                self._trip_state(trip, TripState.UNAVAILABLE)
                reason = "no_car"
            elif cand.pickup_s.min() > self._max_pickup_s:
                reason = "pickup_over_max"       # every available car (candidate) is too far
            else:
                reason = "no_feasible_car"
            self._trip_state(trip, TripState.RENEGED, reason=reason)
            return
        self.start_trip(chosen, trip)
        if self._match_eta is not None:
            self._match_eta.label(f.leg[chosen], i)

    def _feasible(self, trip: int, pickup_mi: np.ndarray, pickup_s: np.ndarray,
                  soc: np.ndarray) -> np.ndarray:
        """Cars that can serve ``trip``: enough energy for pickup + trip + reserve, keeping
        min_soc, and a pickup within matching.max_pickup_min."""
        f, d = self.fleet, self.demand
        need_kwh = (d.trip_mi[trip] + d.reserve_mi[trip]) * f.kwh_per_mi + self._min_kwh
        out = np.empty(soc.size, bool)
        kernels.feasible(soc, pickup_mi, pickup_s, f.battery_kwh, f.kwh_per_mi, float(need_kwh),
                         self._max_pickup_s, out)
        return out

    def _positions_now(self, cars: np.ndarray):
        """Position and SoC of candidate cars now; cars driving to a charger are mid-leg, and
        charging cars hold what they charged so far (as interrupting them would credit)."""
        f = self.fleet
        now, moving = np.empty((3, cars.size)), np.empty(cars.size, np.intp)
        m = kernels.candidates_now(cars, f.state, f.lat, f.lon, f.soc, f.charge_start_s,
                                   float(self.env.now), CHARGING, TO_CHARGER, f.charge_kw,
                                   self.charge_cfg.target_soc, f.battery_kwh, now, moving)
        lat, lon, soc = now
        if m:
            moving = moving[:m]
            now_lat, now_lon, miles = self.travel.where_many(cars[moving], f.leg)
            kernels.place_moving(lat, lon, soc, moving, now_lat, now_lon, miles, f.kwh_per_mi,
                                 f.battery_kwh)
        return lat, lon, soc

    def _charged_kwh(self, cars):
        """Energy plugged-in cars have taken so far: rate × time plugged, up to the target."""
        f = self.fleet
        kwh = np.minimum(self._charge_kw * (self.env.now - f.charge_start_s[cars]) / self._s_per_h,
                         (self._target_soc - f.soc[cars]) * self._battery_kwh)
        return np.maximum(kwh, self._zero)

    # -- Algorithm 1: run trip ------------------------------------------------------------
    def start_trip(self, car: int, trip: int) -> None:
        """Interrupt any charging activity, mark the match, and start driving to the pickup."""
        f, d = self.fleet, self.demand
        matched_from = MATCHED_FROM[int(f.state[car])]
        self.counters[matched_from] = self.counters.get(matched_from, 0) + 1
        if f.state[car] >= TO_CHARGER:
            self.interrupt_charging(car)
        self.rec.trip_car[trip] = car
        self._trip_state(trip, TripState.MATCHED, car)
        self._set_state(car, TO_PICKUP, trip)
        leg = self.travel.drive(car, "pickup", (f.lat[car], f.lon[car]),
                                (d.pickup_lat[trip], d.pickup_lon[trip]))
        f.leg[car] = leg
        self.trips_in_progress += 1
        # Callbacks on the legs' ``done`` events, not a SimPy process: the same steps at the
        # same instants, without a process's start-up event and generator switches.
        leg.done.callbacks.append(lambda event: self._at_pickup(car, trip, leg, event.value))

    def _trip_ended(self) -> None:
        self.trips_in_progress -= 1
        if self.trips_in_progress == 0 and self._drained is not None:
            self._drained.succeed()

    def _at_pickup(self, car: int, trip: int, pickup, result) -> None:
        f, d, rec = self.fleet, self.demand, self.rec
        self._arrive(car, pickup, result, trip)
        rec.trip_pickup_s[trip] = self.env.now - pickup.start_s
        if result.failed:
            self._trip_state(trip, TripState.FAILED, car, reason=f"pickup_{result.failed}")
            self._set_state(car, IDLE, trip)
            self._trip_ended()
            return
        self._set_state(car, WITH_PASSENGER, trip)
        origin, dest = (f.lat[car], f.lon[car]), (d.dropoff_lat[trip], d.dropoff_lon[trip])
        if d.recorded_s is not None and d.recorded_s[trip] == d.recorded_s[trip]:   # not NaN
            leg = self.travel.drive_recorded(car, "trip", origin, dest,
                                             float(d.recorded_mi[trip]),  # type: ignore[index]
                                             float(d.recorded_s[trip]))
        else:
            leg = self.travel.drive(car, "trip", origin, dest)
        f.leg[car] = leg
        leg.done.callbacks.append(lambda event: self._at_dropoff(car, trip, leg, event.value))

    def _at_dropoff(self, car: int, trip: int, leg, result) -> None:
        rec = self.rec
        self._arrive(car, leg, result, trip)
        rec.trip_drive_s[trip] = self.env.now - leg.start_s
        rec.trip_drive_mi[trip] = result.distance_mi
        if result.failed:
            self._trip_state(trip, TripState.FAILED, car, reason=f"trip_{result.failed}")
        else:
            self._trip_state(trip, TripState.COMPLETED, car)
        self._set_state(car, IDLE, trip)
        self._trip_ended()

    # -- charging policy --------------------------------------------------------------
    def send_cars_to_chargers(self) -> None:
        """Paper §5.2: idle cars with SoC ≤ C(t) go to an available, reachable charger."""
        f, ch, cfg = self.fleet, self.chargers, self.charge_cfg
        c_t = self.policies.threshold.value(self.env.now)
        if c_t == self._last_c_t:
            if not self._to_place or not self._charging_stale:
                return          # no idle car to place, or nothing changed: the same outcome
            cars = np.fromiter(self._to_place, np.intp, len(self._to_place))
            cars.sort()
        else:
            cars = np.flatnonzero(f.state == IDLE)
        self._charging_stale, self._last_c_t = False, c_t
        cars = kernels.cars_to_charge(cars, f.soc, self._stranded, c_t, cfg.target_soc)
        self._to_place = set(cars.tolist())   # cars leave it as they are sent
        if cars.size == 0:
            return
        available = available_chargers(ch, cfg.alpha)
        per_car = cfg.alpha_check == "per_car"
        while cars.size and np.count_nonzero(available):   # count_nonzero: 3x cheaper than any
            # Choosing a station for more cars than there are free posts is mostly wasted work:
            # the rest are looked at again once these are placed.
            take = (min(cars.size, kernels.free_posts(ch.posts, ch.occupancy, available) + 1)
                    if per_car else cars.size)
            batch, cars = cars[:take], cars[take:]
            if self._charge_eta is None:
                choice = self.policies.charger_choice.choose(f.lat[batch], f.lon[batch], ch,
                                                             available)
                sent = choice >= 0
                batch, choice = batch[sent], choice[sent]
                miles, _ = self.travel.estimate(f.lat[batch], f.lon[batch], ch.lat[choice],
                                                ch.lon[choice])
            else:
                batch, choice, miles = self._charge_eta.choose(batch, f, ch, available,
                                                               self.policies.charger_choice)
            forced = miles * self._kwh_per_mi > f.soc[batch] * self._battery_kwh
            if np.count_nonzero(forced):
                choice[forced] = self._nearest_reachable(batch[forced])
                keep = choice >= 0
                batch, choice, forced = batch[keep], choice[keep], forced[keep]
            for k, (car, charger) in enumerate(zip(batch.tolist(), choice.tolist(), strict=True)):
                if not available[charger] and not forced[k]:  # filled by an earlier car
                    cars = np.concatenate([batch[k:], cars])
                    break
                self.drive_to_charger(car, charger)
                if self._sent_now is not None:
                    self._sent_now.append(car)
                if per_car:
                    free = ch.posts[charger] - ch.occupancy[charger]
                    available[charger] = free > cfg.alpha * ch.driving_to[charger]

    def _nearest_reachable(self, cars: np.ndarray) -> np.ndarray:
        """For cars that cannot reach any available station: the nearest station if they can
        reach it (they queue there, whatever the alpha rule says), else -1 (stranded)."""
        f, ch = self.fleet, self.chargers
        if self._charge_eta is not None:
            idx, miles = self._charge_eta.nearest(cars)
        else:
            idx = ch.nearest(f.lat[cars], f.lon[cars], k=1)[0][:, 0]
            miles, _ = self.travel.estimate(f.lat[cars], f.lon[cars], ch.lat[idx], ch.lon[idx])
        ok = miles * f.kwh_per_mi <= f.soc[cars] * f.battery_kwh
        self._stranded[cars[~ok]] = True
        self.counters["stranded_cars"] += int((~ok).sum())
        self.counters["low_soc_sent_to_nearest_charger"] += int(ok.sum())
        return np.where(ok, idx, -1)

    # -- Algorithm 2: drive to the charger -----------------------------------------------
    def drive_to_charger(self, car: int, charger: int) -> None:
        f, ch = self.fleet, self.chargers
        f.charger[car] = charger
        ch.driving_to[charger] += 1
        self._set_state(car, TO_CHARGER, charger=charger)
        leg = self.travel.drive(car, "to_charger", (f.lat[car], f.lon[car]),
                                (ch.lat[charger], ch.lon[charger]))
        f.leg[car] = leg
        # A callback, not a SimPy process: no process start-up and no Interrupt thrown when the
        # drive is interrupted (paper mode interrupts most drives); a stopped leg is ignored.
        leg.done.callbacks.append(
            lambda event: self._arrive_at_charger(car, charger, leg, event.value))

    def _arrive_at_charger(self, car: int, charger: int, leg, result) -> None:
        f, ch = self.fleet, self.chargers
        if f.leg[car] is not leg:
            return        # interrupted: Algorithm 4 ended this drive at the time
        self._arrive(car, leg, result, charger=charger)
        ch.driving_to[charger] -= 1
        self._charging_stale = True
        if result.failed:
            f.charger[car] = -1
            self._set_state(car, IDLE, charger=charger)
            return
        self._set_state(car, WAITING, charger=charger)
        ch.queue[charger].append(car)
        f.queued_s[car] = self.env.now
        self.serve_queue(charger)

    # -- Algorithm 5: queueing at the charger ---------------------------------------------
    def serve_queue(self, charger: int) -> None:
        """Move cars from the FIFO queue to free posts until the station is busy."""
        f, ch = self.fleet, self.chargers
        queue = ch.queue[charger]
        while queue and not ch.busy(charger):
            car = queue.popleft()
            ch.occupancy[charger] += 1
            f.charge_start_s[car] = self.env.now
            self._set_state(car, CHARGING, charger=charger)
            if ch.busy(charger):
                self._charger_event(charger)
            kwh = (self.charge_cfg.target_soc - f.soc[car]) * f.battery_kwh
            hours = max(kwh, 0.0) / f.charge_kw
            # A callback on the charge's timeout, not a SimPy process (a start-up event, the
            # timeout, the process's own end event and generator switches, for one wait).
            full = self.env.timeout(hours * 3600)
            f.process[car] = full
            full.callbacks.append(partial(self._charged_full, car, charger))

    # -- Algorithm 3: car charging --------------------------------------------------------
    def _charged_full(self, car: int, charger: int, full) -> None:
        f = self.fleet
        if f.process[car] is not full:
            return        # interrupted: Algorithm 4 closed this session at the time
        kwh = (self.charge_cfg.target_soc - f.soc[car]) * f.battery_kwh
        self._end_charge(car, charger, max(kwh, 0.0), "full")
        f.soc[car] = self.charge_cfg.target_soc
        self._set_state(car, IDLE, charger=charger)
        self.serve_queue(charger)

    def _end_charge(self, car: int, charger: int, kwh: float, outcome: str) -> None:
        f, ch = self.fleet, self.chargers
        was_busy = ch.busy(charger)
        f.charged_kwh[car] += kwh
        f.soc[car] = min(1.0, f.soc[car] + kwh / f.battery_kwh)
        ch.occupancy[charger] -= 1
        self._charging_stale = True
        self.rec.session(car=car, charger=charger, arrive_s=f.queued_s[car],
                         plug_s=f.charge_start_s[car], end_s=self.env.now, kwh=kwh,
                         outcome=outcome)
        f.charger[car] = -1
        f.charge_start_s[car] = np.nan
        f.process[car] = None
        if was_busy:
            self._charger_event(charger)

    # -- Algorithm 4: interrupt charging -------------------------------------------------
    def interrupt_charging(self, car: int) -> None:
        """Stop the car's charging activity now, with partial SoC and position (paper Alg. 4)."""
        f, ch = self.fleet, self.chargers
        charger = int(f.charger[car])
        state = f.state[car]
        if state == TO_CHARGER:
            leg = f.leg[car]
            result = self.travel.interrupt(leg)
            leg.done.callbacks.clear()   # its arrival callback would only see it is stale
            self._arrive(car, leg, result, charger=charger, outcome="interrupted")
            ch.driving_to[charger] -= 1
            self._charging_stale = True
            f.charger[car] = -1
        elif state == WAITING:
            ch.queue[charger].remove(car)
            self.rec.session(car=car, charger=charger, arrive_s=f.queued_s[car], plug_s=np.nan,
                             end_s=self.env.now, kwh=0.0, outcome="left_queue")
            f.charger[car] = -1
        elif state == CHARGING:
            # No simpy Interrupt (an extra event and a thrown exception, ~10 us): the charge's
            # callback sees at its timeout that the timeout is no longer the car's, and ends.
            kwh = min(f.charge_kw * (self.env.now - f.charge_start_s[car]) / 3600.0,
                      (self.charge_cfg.target_soc - f.soc[car]) * f.battery_kwh)
            self._end_charge(car, charger, max(float(kwh), 0.0), "interrupted")
        self.rec.event(time_s=self.env.now, kind="interrupt", state=STATE_NAMES[state], car=car,
                       charger=charger, soc=f.soc[car], lat=f.lat[car], lon=f.lon[car])
        self._set_state(car, IDLE, charger=charger)
        if state == CHARGING:
            self.serve_queue(charger)

    # -- time series and the run ----------------------------------------------------------
    def sampler(self, step_s: float, progress=None):
        """Sample cars per state, average SoC (charging cars as charged so far) and charger
        use every ``step_s``."""
        f, ch = self.fleet, self.chargers
        while True:
            counts = np.bincount(f.state, minlength=6)
            queued = sum(map(len, ch.queue))
            plugged = np.flatnonzero(f.state == CHARGING)
            soc_sum = f.soc.sum() + self._charged_kwh(plugged).sum() / f.battery_kwh
            self.rec.sample(time_s=self.env.now, cars_per_state=counts.tolist(),
                            avg_soc=float(soc_sum / f.size),
                            busy_chargers=int(np.count_nonzero(ch.occupancy >= ch.posts)),
                            queued_cars=queued)
            if progress is not None:
                progress(self.env.now)
            yield self.env.timeout(step_s)

    def run(self, horizon_s: float, step_s: float, progress=None) -> None:
        """Run arrivals until the horizon, then let matched trips finish."""
        self.env.process(self.arrivals())
        self.env.process(self.sampler(step_s, progress))
        # The cyclic garbage collector is off during the run: it only rescanned live objects
        # (~2% of a paper-mode run; ~8% with the default thresholds). The run's one kind of
        # cycle, a leg and the callback on its event, is broken when the event fires (SimPy
        # drops the callbacks) or the drive is interrupted (a travel model may never fire it).
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            self.env.run(until=horizon_s)
            if self.trips_in_progress:
                self._drained = self.env.event()
                self.env.run(until=self._drained)
        finally:
            if was_enabled:
                gc.enable()

    # -- what the run reports ---------------------------------------------------------------
    def tables(self, trips: pd.DataFrame) -> dict[str, pd.DataFrame]:
        """The run's records by table name: ``events``, ``legs``, ``charging_sessions``,
        ``trips`` (``trips``, the table it ran, with each request's outcome), ``timeseries``,
        ``chargers``, and ``d_trajectory`` when the selector keeps one (adaptive d)."""
        d, rec, ch = self.demand, self.rec, self.chargers
        _, requested_s = self.travel.estimate(d.pickup_lat, d.pickup_lon, d.dropoff_lat,
                                              d.dropoff_lon)
        if d.recorded_s is not None:
            requested_s = np.where(np.isfinite(d.recorded_s), d.recorded_s, requested_s)
        out = {"events": rec.event_table(), "legs": rec.leg_table(),
               "charging_sessions": rec.session_table(),
               "trips": rec.trip_table(trips, d.trip_mi, requested_s),
               "timeseries": rec.sample_table(),
               "chargers": pd.DataFrame({"lat": ch.lat, "lon": ch.lon, "posts": ch.posts})}
        trajectory = self.policies.selector.trajectory
        if trajectory is not None:
            out["d_trajectory"] = pd.DataFrame(trajectory, columns=["time_s", "d"])
        return out

    def figures(self) -> dict:
        """The simulation's own KPI entries: its counters, the simulated time, the fleet's
        energy account, and adaptive d's largest d."""
        f = self.fleet
        out = {**self.counters, "sim_time_s": float(self.env.now),
               "energy_initial_kwh": float(f.initial_kwh.sum()),
               "energy_charged_kwh": float(f.charged_kwh.sum()),
               "energy_consumed_kwh": float(f.consumed_kwh.sum()),
               "energy_final_kwh": float(f.soc.sum() * f.battery_kwh)}
        trajectory = self.policies.selector.trajectory
        if trajectory is not None:
            out["adaptive_d_max"] = int(max(d for _, d in trajectory))
        return out
