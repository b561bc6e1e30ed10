"""The four policy kinds as protocols, and the one factory signature that builds each of them.

Every registered policy is a factory ``factory(cfg, rng) -> policy``: ``cfg`` is the config of
its kind (:class:`MatchingConfig` for available-set filters and selectors,
:class:`ChargingConfig` for thresholds and charger choices) and ``rng`` the run's seeded policy
stream (the built-in policies other than power-of-d never draw from it). A class whose
``__init__`` takes ``(cfg, rng)`` is such a factory. Optional hooks have a default in the
protocol: a policy class that subclasses its protocol inherits them. The engine's set-up refuses
a policy that does not implement its protocol.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numba
import numpy as np

from evsumo.domain.fleet import Chargers, Fleet


class Candidates(NamedTuple):
    """The available cars of one request, with their pickup estimates and SoC feasibility."""

    car: np.ndarray
    pickup_mi: np.ndarray
    pickup_s: np.ndarray
    soc: np.ndarray
    feasible: np.ndarray

    def nearest(self, k: int) -> np.ndarray:
        """Indices of the ``k`` cars with the shortest pickup estimate, closest first, and every
        car tied with the k-th (cars waiting or charging at one station share an estimate: which
        of them count must not depend on how cars are numbered); ties in car order."""
        if k >= len(self.car):
            return np.lexsort((self.car, self.pickup_s))
        out = np.empty(len(self.car), np.intp)
        return out[:_nearest(self.pickup_s, self.car, k, out)]


@numba.njit(cache=True)
def _before(t, c, u, e):  # pragma: no cover - compiled
    """``(t, c) < (u, e)`` in np.lexsort's order (NaN after every number)."""
    if t == u or (t != t and u != u):
        return c < e
    return t < u or (u != u)


@numba.njit(cache=True)
def _nearest(pickup_s, car, k, out):  # pragma: no cover - compiled
    """Into ``out``: the indices of the k (< n) smallest ``(pickup_s, car)`` pairs in order,
    then those of the cars tied with the k-th, in car order; returns how many. The k come from
    one pass that keeps the best k by insertion (k is a request's d; most cars fail the first
    test). (An array handed back from compiled code costs more than allocating it here.)"""
    m = 0
    for i in range(pickup_s.size):
        t, c = pickup_s[i], car[i]
        if m == k and not _before(t, c, pickup_s[out[k - 1]], car[out[k - 1]]):
            continue
        j = min(m, k - 1)
        while j > 0 and _before(t, c, pickup_s[out[j - 1]], car[out[j - 1]]):
            out[j] = out[j - 1]
            j -= 1
        out[j] = i
        m = min(m + 1, k)
    t, c = pickup_s[out[k - 1]], car[out[k - 1]]
    if t == t:                      # a NaN ties nothing
        for i in range(pickup_s.size):
            if pickup_s[i] == t and car[i] > c:     # not among the k: after the k-th
                j = m
                while j > k and car[out[j - 1]] > car[i]:
                    out[j] = out[j - 1]
                    j -= 1
                out[j] = i
                m += 1
    return m


@runtime_checkable
class AvailableSet(Protocol):
    """First matching decision (paper §5.1.1): which cars count as available for dispatch.

    Optional: a filter on the car state alone may say so with an attribute ``states``, the
    set of :class:`~evsumo.domain.states.CarState` values it admits; the engine then keeps the
    mask itself as cars change state instead of calling :meth:`mask` per request.
    """

    def mask(self, fleet: Fleet, now_s: float) -> np.ndarray:
        """A bool mask over the fleet: True for the cars a request may be matched with."""
        ...


@runtime_checkable
class Selector(Protocol):
    """Second matching decision (paper §5.1.2): which available car serves a request."""

    #: ``(time_s, d)`` each time the selector's d changed, written out as d_trajectory.csv;
    #: None for a selector without a varying d.
    trajectory: list[tuple[float, int]] | None = None

    def select(self, cand: Candidates) -> int:
        """An index into the ``cand`` arrays, or -1 to drop the request."""
        ...

    def after_arrival(self, fleet: Fleet, now_s: float, matched: bool) -> None:
        """Called after every request's matching decision (``matched``: a car was chosen).
        Optional: the default does nothing."""


@runtime_checkable
class Threshold(Protocol):
    """The charging threshold C(t) (paper §5.2.1): idle cars with SoC ≤ C(t) go to charge."""

    def value(self, now_s: float) -> float:
        """C(t) at simulation time ``now_s`` (s from the start)."""
        ...


@runtime_checkable
class ChargerChoice(Protocol):
    """Which station each car sent to charge drives to (paper §5.2.3)."""

    def choose(self, lat: np.ndarray, lon: np.ndarray, chargers: Chargers,
               available: np.ndarray) -> np.ndarray:
        """Station index per car (``available``: the stations the alpha rule allows), or -1
        when none is acceptable."""
        ...

