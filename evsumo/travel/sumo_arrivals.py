"""Telling a fleet vehicle's arrival from its removal, which SUMO reports the same way.

``simulation.getArrivedIDList`` lists every vehicle that left the simulation in the step: one
that reached its destination, and one SUMO removed inside the step (``--time-to-teleport.remove``,
``--collision.action remove``, a ``vehicle.remove`` by a step listener, ...). libsumo 1.28 has
no list of removals and gives no reason, and removed vehicles are not in the teleport lists. So
this keeps where each driving fleet vehicle was last seen (plain getters: a subscribed vehicle
that something else removes makes libsumo's next step raise), and a vehicle that leaves SUMO
farther from its destination than it could have driven since did not arrive: it was removed.
The bound is physical: micro, the speed seen plus the vehicle type's acceleration, step by
step; meso (whose positions are segment starts and whose speeds can be invalid), twice the
fastest lane speed of the route, from the end of the edge it was on. A vehicle is looked at
after every step once it could arrive within the next one, and at most every
:data:`LOOK_EVERY_S` before that; in meso, whose bound grows by a whole step's reach a step,
a vehicle seen within one step's reach of its target passes :meth:`ArrivalCheck.reached` at
any later step whatever it does, so it is then looked at only every :data:`LOOK_EVERY_S`. A
removal within one step's reach of the destination counts as an arrival (misreporting at most
one step's drive). A look also finds a vehicle that SUMO no longer knows although it never
left in a step (removed between steps by someone else): it vanished, found at most
:data:`LOOK_EVERY_S` late, without listing SUMO's vehicles every step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import accumulate

LOOK_EVERY_S = 30.0  # longest time between looks at a vehicle far from its target
_MARGIN_M = 5.0  # lane lengths differ from the edge's by a few metres on curves
_SPEED_FACTOR_MAX = 2.0  # SUMO clips every vehicle's drawn speed factor at 2


@dataclass(slots=True)
class Seen:
    """A fleet vehicle as it was when last looked at."""

    road: str  # edge or internal ":junction" lane id
    pos: float  # position on it (meso: the start of the vehicle's segment)
    index: int  # route index (on a junction: the edge before it)
    speed: float  # micro only (meso's can be invalid)


@dataclass(slots=True)
class _Watched:
    edges: tuple[str, ...]
    before: tuple[float, ...]  # before[i]: length of edges[:i], summed left to right
    d_pos: float
    top_mps: float  # fastest any vehicle can drive on the route
    step_m: float  # how far that is in one step
    seen: Seen
    seen_t: float
    look_t: float
    teleporting: bool = False


class ArrivalCheck:
    """Watches the driving fleet vehicles; says whether one that left SUMO reached its target."""

    def __init__(self, micro: bool, step_s: float, length: Callable[[str], float],
                 speed: Callable[[str], float], accel_mps2: float):
        """``length``/``speed``: an edge's length (m) and lane speed (m/s); ``accel_mps2``:
        the fleet vehicle type's maximum acceleration."""
        self.micro, self.step_s = micro, float(step_s)
        self._length, self._speed, self._accel = length, speed, float(accel_mps2)
        self._max_steps = LOOK_EVERY_S / self.step_s
        self._watched: dict[str, _Watched] = {}
        self.looks = 0  # vehicles looked at so far

    def watch(self, vid: str, edges: Sequence[str], o_pos: float, d_pos: float,
              now: float) -> tuple[float, ...]:
        """Start watching a vehicle added to SUMO at ``o_pos`` on ``edges[0]`` at ``now``;
        returns the route's prefix lengths (entry ``i``: ``edges[:i]`` summed left to right)."""
        edges = tuple(edges)
        before = tuple(accumulate(map(self._length, edges), initial=0.0))
        top = _SPEED_FACTOR_MAX * max(map(self._speed, edges))
        self._watched[vid] = _Watched(edges, before, float(d_pos), top, top * self.step_s,
                                      Seen(edges[0], o_pos, 0, 0.0), now, now)
        return before

    def forget(self, vid: str) -> Seen | None:
        """Stop watching ``vid``; returns where it was last seen."""
        w = self._watched.pop(vid, None)
        return None if w is None else w.seen

    def teleport(self, vid: str, starting: bool) -> None:
        """A watched vehicle starts (or ends) a SUMO teleport."""
        if vid in self._watched:
            self._watched[vid].teleporting = starting

    def observe(self, sumo, now: float, errors: tuple) -> list[str]:
        """After a step: look at the watched vehicles that are due; returns those SUMO does
        not know (``errors``: what the ``sumo`` module raises for an unknown vehicle)."""
        v = sumo.vehicle
        road_of, pos_of = v.getRoadID, v.getLanePosition
        micro, step_s, max_steps = self.micro, self.step_s, self._max_steps
        remaining = self._remaining_m
        unknown = []
        looked = 0
        for vid, w in self._watched.items():
            if now < w.look_t:
                continue
            try:
                road = road_of(vid)
            except errors:
                unknown.append(vid)
                continue
            if not road:  # not inserted yet, or teleporting
                w.look_t = now
                continue
            try:  # the route index from the road, saving a call (a junction is not on it)
                index = w.edges.index(road, w.seen.index)
            except ValueError:
                index = v.getRouteIndex(vid)
            w.seen = Seen(road, pos_of(vid), index, v.getSpeed(vid) if micro else 0.0)
            w.seen_t = now
            looked += 1
            steps: float = math.floor((remaining(w) - _MARGIN_M) / w.step_m)
            if steps < 1:  # in meso, any later removal counts as its arrival now
                steps = 1 if micro else max_steps
            w.look_t = now + step_s * (steps if steps < max_steps else max_steps)
        self.looks += looked
        return unknown

    def seen(self, vid: str) -> Seen:
        """Where a watched vehicle was when last looked at."""
        return self._watched[vid].seen

    def reached(self, vid: str, now: float) -> bool:
        """Whether ``vid``, gone from SUMO in the step to ``now``, can have reached its target."""
        w = self._watched[vid]
        if w.teleporting:  # SUMO moved it along its route to the end: SUMO's own arrival
            return True
        return self._remaining_m(w) <= self._reach_m(w, now - w.seen_t) + _MARGIN_M

    def _remaining_m(self, w: _Watched) -> float:
        """A lower bound of the route length from where it was seen to its target."""
        s, before = w.seen, w.before
        last = len(before) - 2
        index = 0 if s.index < 0 else last if s.index > last else s.index
        on_junction = s.road[:1] == ":"
        if not self.micro:
            if index == last:
                return w.d_pos if on_junction else 0.0
            return before[last] - before[index + 1] + w.d_pos
        if index == last and not on_junction:
            return max(w.d_pos - s.pos, 0.0)
        rest = 0.0 if on_junction else self._length(w.edges[index]) - s.pos
        return max(rest, 0.0) + (before[last] - before[min(index + 1, last)]) + w.d_pos

    def _reach_m(self, w: _Watched, elapsed_s: float) -> float:
        """How far the vehicle can have driven in ``elapsed_s`` since it was seen."""
        top = w.top_mps * elapsed_s
        if not self.micro:
            return top
        steps = round(elapsed_s / self.step_s)  # Euler: v grows by at most accel·dt a step
        dt = self.step_s
        return min(top, steps * max(w.seen.speed, 0.0) * dt
                   + self._accel * dt * dt * steps * (steps + 1) / 2)
