"""Second matching decision (paper §5.1.2): which available car serves a request.

Each selector is a :class:`~evsumo.policies.protocols.Selector`, built per simulation as
``factory(cfg, rng)``; adaptive d uses the protocol's optional ``after_arrival`` hook and
``trajectory``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from evsumo.domain.fleet import Fleet
from evsumo.domain.states import CarState
from evsumo.policies.config import MatchingConfig
from evsumo.policies.protocols import Candidates, Selector
from evsumo.policies.registry import SELECTORS


def _highest_soc_feasible(cand: Candidates, idx: np.ndarray) -> int:
    """Among ``idx`` (closest first), the feasible car with the highest SoC; ties → closest."""
    return int(_highest_soc_among(idx, cand.feasible, cand.soc))


@numba.njit(cache=True)
def _highest_soc_among(idx, feasible, soc):  # pragma: no cover - compiled
    best = -1
    for i in idx:
        if feasible[i] and (best < 0 or soc[i] > soc[best]):
            best = i
    return best


@SELECTORS.register("closest")
class ClosestDispatch(Selector):
    """The closest available car; the request is dropped if it cannot make the trip."""

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        pass

    def select(self, cand: Candidates) -> int:
        if cand.car.size == 0:
            return -1
        i = int(cand.nearest(1)[0])
        return i if cand.feasible[i] else -1


@SELECTORS.register("closest_available")
class ClosestAvailableDispatch(Selector):
    """The closest car with enough SoC for the trip; ties → highest SoC (paper Alg. 7)."""

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        pass

    def select(self, cand: Candidates) -> int:
        ok = np.flatnonzero(cand.feasible)
        if ok.size == 0:
            return -1
        return int(ok[np.lexsort((-cand.soc[ok], cand.pickup_s[ok]))[0]])


@SELECTORS.register("power_of_d")
class PowerOfD(Selector):
    """Highest SoC among the d closest (paper Alg. 6); fractional d = floor(d) + Bernoulli."""

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        self.d = float(cfg.d)
        self.rng = rng

    def draw_d(self) -> int:
        """This request's integer d: floor(d), plus one with probability d - floor(d)."""
        base = math.floor(self.d)
        frac = self.d - base
        return base + int(self.rng.random() < frac) if frac > 0 else base

    def select(self, cand: Candidates) -> int:
        if cand.car.size == 0:
            return -1
        return _highest_soc_feasible(cand, cand.nearest(self.draw_d()))


@SELECTORS.register("adaptive_d")
class AdaptivePowerOfD(Selector):
    """Power-of-d whose d moves with the share of idle high-SoC cars (paper §7.2.1).

    Over each window of ``adaptive_window`` arrivals the share of the fleet that is idle with
    SoC ≥ ``adaptive_high_soc`` is averaged over every arrival of the window. At the end of
    the window d grows by one if that average exceeds ``adaptive_threshold`` while requests
    were dropped, and shrinks by one (not below 1) if the average is zero.
    """

    def __init__(self, cfg: MatchingConfig, rng: np.random.Generator):
        self.d = int(cfg.adaptive_start_d)
        self.cfg = cfg
        self.trajectory: list[tuple[float, int]] = [(0.0, self.d)]
        self._share_sum = 0.0
        self._arrivals = 0
        self._dropped = 0

    def select(self, cand: Candidates) -> int:
        if cand.car.size == 0:
            return -1
        return _highest_soc_feasible(cand, cand.nearest(self.d))

    def after_arrival(self, fleet: Fleet, now_s: float, matched: bool) -> None:
        idle_high = np.count_nonzero((fleet.state == int(CarState.IDLE))
                                     & (fleet.soc >= self.cfg.adaptive_high_soc))
        self._share_sum += idle_high / fleet.size
        self._arrivals += 1
        self._dropped += not matched
        if self._arrivals < self.cfg.adaptive_window:
            return
        average = self._share_sum / self._arrivals
        old = self.d
        if average > self.cfg.adaptive_threshold and self._dropped > 0:
            self.d = min(self.d + 1, self.cfg.adaptive_max_d)
        elif average == 0 and self.d > 1:
            self.d -= 1
        if self.d != old:
            self.trajectory.append((now_s, self.d))
        self._share_sum, self._arrivals, self._dropped = 0.0, 0, 0
