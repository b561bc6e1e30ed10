"""Network ETAs for dispatch (``matching.eta`` / ``charging.eta = "network"``).

The cheap estimate picks a bounded set of candidates; the travel model's network times
(:meth:`~evsumo.travel.base.TravelModel.eta_to`, :meth:`~evsumo.travel.base.TravelModel.eta_from`)
re-rank them; the unchanged policies then choose among them:

* matching: the candidates of a request are the ``k`` cars nearest the pickup by the estimate and
  the ``k`` nearest of those feasible by the estimate; the selector gets their
  :class:`~evsumo.policies.protocols.Candidates` with network pickup miles and seconds (so its
  "closest" is "arrives first"), and feasibility and the pickup cap are computed on those;
* charging: the stations of a car sent to charge are the ``k`` nearest by the ranking geometry
  and the ``k`` nearest available ones; the charger choice gets them as a
  :class:`~evsumo.domain.fleet.Chargers` whose ranking geometry is their network time from the
  car, and the reach checks use their network miles.

A travel model that keeps the seam's default ETAs (the estimate) is not queried at all; where
a model's network times of a request's candidates are their estimates, the policies get the
estimated candidates: either way nothing changes but the cost and the counters. docs/model.md,
"Network ETAs", has the rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from evsumo.domain.fleet import Chargers, Fleet
from evsumo.engine import kernels
from evsumo.geo import to_local_xy_mi
from evsumo.policies.protocols import Candidates, ChargerChoice
from evsumo.scenario.model import Scenario
from evsumo.travel.base import Leg, TravelModel

#: ``feasible(pickup_mi, pickup_s, soc)``: the matching rule (energy and pickup cap) of a request
Feasibility = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _count(counters: dict, key: str, n: int = 1) -> None:
    counters[key] = counters.get(key, 0) + n


def _floats(values, shape: tuple[int, ...]) -> np.ndarray:
    """``values`` (an array or a number) as a float array of ``shape``."""
    a = np.asarray(values, float)
    return a if a.shape == shape else np.broadcast_to(a, shape)


def has_own(travel: TravelModel, method: str) -> bool:
    """Whether ``travel`` answers ``method`` (``"eta_to"``, ``"eta_from"``) itself: the seam's
    default is the estimate, which re-ranking would only repeat."""
    return getattr(type(travel), method) is not getattr(TravelModel, method)


def matching_eta(scenario: Scenario, travel: TravelModel, counters: dict) -> MatchingEta | None:
    """The re-ranker of ``matching.eta = "network"`` (None for ``"estimate"``, or for a travel
    model whose ``eta_to`` is the seam's default); power-of-d re-ranks at least twice its
    ``ceil(d)``: its d earliest arrivals are then looked for among more cars than d."""
    m = scenario.matching
    if m.eta != "network" or not has_own(travel, "eta_to"):
        return None
    k = max(m.eta_candidates, 2 * math.ceil(m.d)) if m.policy == "power_of_d" else m.eta_candidates
    return MatchingEta(travel, k, counters)


def charging_eta(scenario: Scenario, travel: TravelModel, counters: dict) -> ChargingEta | None:
    """The re-ranker of ``charging.eta = "network"`` (None for ``"estimate"``, or for a travel
    model whose ``eta_from`` is the seam's default); the power-of-d charger choice re-ranks at
    least twice its ``charger_d`` nearest stations."""
    c = scenario.charging
    if c.eta != "network" or not has_own(travel, "eta_from"):
        return None
    k = (max(c.eta_candidates, 2 * c.charger_d) if c.charger_choice == "power_of_d"
         else c.eta_candidates)
    return ChargingEta(travel, k, counters)


class MatchingEta:
    """Re-ranks the candidates of each request by their network pickup time."""

    def __init__(self, travel: TravelModel, k: int, counters: dict):
        self.travel = travel
        self.k = k
        self.counters = counters
        self._last: Candidates | None = None
        self._differs = np.zeros(0, bool)   # per candidate of the last request: network ≠ estimate

    def candidates(self, cand: Candidates, lat: np.ndarray, lon: np.ndarray, dest_lat: float,
                   dest_lon: float, feasible: Feasibility) -> Candidates:
        """The network :class:`Candidates` of a request from its estimated ones (``lat``,
        ``lon``: where each of ``cand.car`` is now); cars left out are farther by the estimate
        than ``k`` cars and than ``k`` cars feasible by the estimate. ``cand`` itself when the
        network times of the cars timed are their estimates."""
        pick = self._picked(cand)
        cars = cand.car[pick]
        miles, seconds = self.travel.eta_to(cars, lat[pick], lon[pick], dest_lat, dest_lon)
        miles, seconds = _floats(miles, cars.shape), _floats(seconds, cars.shape)
        _count(self.counters, "eta_match_requests")
        _count(self.counters, "eta_match_cars", len(cars))
        self._differs = (miles != cand.pickup_mi[pick]) | (seconds != cand.pickup_s[pick])
        if not self._differs.any():
            self._last = None
            return cand       # the network's times are the estimate's: nothing to re-rank
        soc = cand.soc[pick]
        net = Candidates(cars, miles, seconds, soc, feasible(miles, seconds, soc))
        self._last = net
        if net.car[net.nearest(1)[0]] != cand.car[cand.nearest(1)[0]]:
            _count(self.counters, "eta_match_first_changed")
        return net

    def _picked(self, cand: Candidates) -> np.ndarray:
        """Indices into ``cand`` of the cars to time over the network, in ``cand``'s order."""
        n = len(cand.car)
        if n <= self.k:
            return np.arange(n)
        picked = np.zeros(n, bool)
        picked[_smallest(cand.pickup_s, self.k)] = True
        ok = np.flatnonzero(cand.feasible)
        picked[ok if ok.size <= self.k else ok[_smallest(cand.pickup_s[ok], self.k)]] = True
        return np.flatnonzero(picked)

    def label(self, leg: Leg, index: int) -> None:
        """Give the pickup ``leg`` of candidate ``index`` of the last request its network ETA as
        its estimate (the legs table's ``estimate_mi``/``estimate_s``), where it differs from
        the travel model's estimate."""
        if self._last is not None and self._differs[index]:
            leg.estimate_mi = float(self._last.pickup_mi[index])
            leg.estimate_s = float(self._last.pickup_s[index])


class StationPick(NamedTuple):
    """Where the cars of one charging decision go: the cars sent, their stations, the network
    miles to them."""

    cars: np.ndarray
    choice: np.ndarray
    miles: np.ndarray


class _View(NamedTuple):
    """The stations one car's choice is made among, with their network and plane figures."""

    idx: np.ndarray        # station indices, ascending
    miles: np.ndarray      # network miles from the car
    seconds: np.ndarray    # network seconds from the car
    plane_mi: np.ndarray   # the ranking geometry's miles from the car
    estimate_s: np.ndarray  # the travel model's estimated seconds from the car


class _Timed(NamedTuple):
    """The stations of the cars of one charging decision, timed over the network: those of the
    decision's ``i``-th car are entries ``offsets[i]:offsets[i + 1]`` of the other arrays."""

    offsets: np.ndarray
    idx: np.ndarray
    miles: np.ndarray
    seconds: np.ndarray
    plane_mi: np.ndarray
    estimate_s: np.ndarray
    as_estimated: np.ndarray   # per car: its network times are the travel model's estimate

    def view(self, i: int) -> _View:
        """The stations of the ``i``-th car."""
        at = slice(self.offsets[i], self.offsets[i + 1])
        return _View(self.idx[at], self.miles[at], self.seconds[at], self.plane_mi[at],
                     self.estimate_s[at])


class ChargingEta:
    """Re-ranks the stations of each car sent to charge by their network time from it."""

    def __init__(self, travel: TravelModel, k: int, counters: dict):
        self.travel = travel
        self.k = k
        self.counters = counters
        self._timed: _Timed | None = None   # the stations of the last decision's cars
        self._row: dict[int, int] = {}      # car -> its row in them

    def choose(self, cars: np.ndarray, fleet: Fleet, chargers: Chargers, available: np.ndarray,
               policy: ChargerChoice) -> StationPick:
        """The charger choice of ``policy`` for each of ``cars`` among its stations ranked by
        network time; those it sends nowhere are left out."""
        lat, lon = fleet.lat[cars], fleet.lon[cars]
        timed = self._timed = self._time(cars, lat, lon, chargers, available)
        self._row = dict(zip(cars.tolist(), range(len(cars)), strict=True))
        plain = timed.as_estimated
        choice = np.full(len(cars), -1)
        if plain.any():   # nothing new: the policy ranks these cars on its own geometry
            choice[plain] = policy.choose(lat[plain], lon[plain], chargers, available)
        for i in np.flatnonzero(~plain).tolist():
            view, one = timed.view(i), slice(i, i + 1)
            if view.idx.size:
                ranked = _ranked_stations(chargers, view, lat[one], lon[one])
                j = int(policy.choose(lat[one], lon[one], ranked, available[view.idx])[0])
                choice[i] = view.idx[j] if j >= 0 else -1
        miles = np.full(len(cars), np.inf)
        for i in np.flatnonzero(choice >= 0).tolist():
            view, station = timed.view(i), int(choice[i])
            at = int(np.searchsorted(view.idx, station))
            if at < view.idx.size and view.idx[at] == station:
                miles[i] = view.miles[at]
            else:    # a user policy chose a station outside the view
                far, _ = self.travel.eta_from(int(cars[i]), float(lat[i]), float(lon[i]),
                                              chargers.lat[[station]], chargers.lon[[station]])
                miles[i] = float(np.asarray(far, float).reshape(-1)[0])
        sent = choice >= 0
        return StationPick(cars[sent], choice[sent], miles[sent])

    def nearest(self, cars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For cars of the last decision: the station each reaches first (by the ranking
        geometry when its network times are the estimate) and the network miles to it; -1 and
        inf for a car that reaches none."""
        timed = self._timed
        assert timed is not None, "nearest() follows choose()"
        idx = np.full(len(cars), -1)
        miles = np.full(len(cars), np.inf)
        for i, car in enumerate(cars.tolist()):
            row = self._row[car]
            view = timed.view(row)
            if view.idx.size:
                j = int(np.argmin(view.plane_mi if timed.as_estimated[row] else view.seconds))
                idx[i], miles[i] = view.idx[j], view.miles[j]
        return idx, miles

    def _time(self, cars: np.ndarray, lat: np.ndarray, lon: np.ndarray, chargers: Chargers,
              available: np.ndarray) -> _Timed:
        """Per car, its ``k`` nearest stations and ``k`` nearest available ones by the ranking
        geometry, timed over the network; a station the network cannot reach is left out."""
        n = len(cars)
        plane = chargers.plane_miles(lat, lon)
        picked = np.zeros(plane.shape, bool)
        rows = np.arange(n)[:, None]
        picked[rows, _smallest_per_row(plane, self.k)] = True
        free_plane = np.where(available, plane, np.inf)
        free = _smallest_per_row(free_plane, self.k)
        picked[rows, free] |= np.isfinite(free_plane[rows, free])
        row, idx = picked.nonzero()      # by car, then by station
        offsets = _offsets(row, n)
        est_mi, est_s = (_floats(v, idx.shape) for v in self.travel.estimate(
            lat[row], lon[row], chargers.lat[idx], chargers.lon[idx]))
        miles, seconds = np.empty(idx.shape), np.empty(idx.shape)
        for i, car in enumerate(cars.tolist()):
            at = slice(offsets[i], offsets[i + 1])
            mi, sec = self.travel.eta_from(car, float(lat[i]), float(lon[i]),
                                           chargers.lat[idx[at]], chargers.lon[idx[at]])
            miles[at], seconds[at] = mi, sec
        new = (miles != est_mi) | (seconds != est_s)
        as_estimated = np.bincount(row[new], minlength=n) == 0
        _count(self.counters, "eta_charge_cars", n)
        _count(self.counters, "eta_charge_stations", len(idx))
        reach = np.isfinite(miles) & np.isfinite(seconds)
        if not reach.all():
            row, idx = row[reach], idx[reach]
            miles, seconds, est_s = miles[reach], seconds[reach], est_s[reach]
            offsets = _offsets(row, n)
        timed = _Timed(offsets, idx, miles, seconds, plane[row, idx], est_s, as_estimated)
        for i in np.flatnonzero(~as_estimated).tolist():
            view = timed.view(i)
            if view.idx.size and np.argmin(view.seconds) != np.argmin(view.plane_mi):
                _count(self.counters, "eta_charge_first_changed")
        return timed


def _offsets(row: np.ndarray, n: int) -> np.ndarray:
    """Where each of rows ``0..n-1`` starts in the sorted ``row`` array, and its end."""
    out = np.zeros(n + 1, np.intp)
    np.cumsum(np.bincount(row, minlength=n), out=out[1:])
    return out


def _smallest(values: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest of ``values`` (``k`` < its size, no NaN), ascending; of
    equal values at the cut, the lowest indices."""
    return _smallest_per_row(values.reshape(1, -1), k)[0]


def _smallest_per_row(plane: np.ndarray, k: int) -> np.ndarray:
    """Per row of ``plane`` (no NaN), the columns of its ``k`` smallest values, ascending (all
    when fewer); of equal values at the cut, the lowest columns (not ``np.argpartition``'s
    choice, which follows the CPU: :func:`~evsumo.engine.kernels.k_smallest_rows`)."""
    if plane.shape[1] <= k:
        return np.broadcast_to(np.arange(plane.shape[1]), plane.shape)
    out = np.empty((plane.shape[0], k), np.intp)
    kernels.k_smallest_rows(np.ascontiguousarray(plane, np.float64), k, out)
    return out


def _ranked_stations(chargers: Chargers, view: _View, lat: np.ndarray, lon: np.ndarray
                     ) -> Chargers:
    """The stations of ``view`` as a :class:`Chargers` (their sites, posts and occupancy) whose
    ranking geometry puts each at its network time from the car at ``(lat, lon)``, in miles at
    the estimate's speed: on a line east of the car, so every Minkowski p ranks them alike."""
    idx = view.idx
    estimated_s = view.estimate_s.sum()
    mi_per_s = view.plane_mi.sum() / estimated_s if estimated_s > 0 else 1.0
    ranked = Chargers(chargers.lat[idx], chargers.lon[idx], chargers.posts[idx],
                      chargers.lat_ref, chargers.p)
    ranked.occupancy[:] = chargers.occupancy[idx]
    ranked.driving_to[:] = chargers.driving_to[idx]
    ranked.queue = [chargers.queue[j] for j in idx.tolist()]
    xy = to_local_xy_mi(lat, lon, chargers.lat_ref)[0]
    ranked.xy = xy + np.c_[view.seconds * mi_per_s, np.zeros(idx.size)]
    ranked.tree = type(chargers.tree)(ranked.xy)
    return ranked
