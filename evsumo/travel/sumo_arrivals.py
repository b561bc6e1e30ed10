"""Telling a fleet vehicle's arrival from its removal, which SUMO reports the same way.

``simulation.getArrivedIDList`` lists every vehicle that left the simulation in the step: one
that reached its destination, and one SUMO removed inside the step (``--time-to-teleport.remove``,
``--collision.action remove``, a ``vehicle.remove`` by a step listener, ...). libsumo 1.28 has
no list of removals and gives no reason, and removed vehicles are not in the teleport lists. So
after every step this keeps where each driving fleet vehicle is (plain getters: a subscribed
vehicle that something else removes makes libsumo's next step raise), and a vehicle that leaves
SUMO farther from its destination than it could have driven in that step did not arrive: it was
removed. The bound is physical: micro, the last speed plus one step of the vehicle type's
acceleration; meso (whose positions are segment starts and whose speeds can be invalid), twice
the fastest lane speed left on the route, from the end of the current edge. A removal within
that reach of the destination counts as an arrival (misreporting at most one step's drive).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

_MARGIN_M = 5.0  # lane lengths differ from the edge's by a few metres on curves
_SPEED_FACTOR_MAX = 2.0  # SUMO clips every vehicle's drawn speed factor at 2


@dataclass(slots=True)
class Seen:
    """A fleet vehicle as it was after the last step."""

    road: str  # edge or internal ":junction" lane id
    pos: float  # position on it (meso: the start of the vehicle's segment)
    index: int  # route index (micro, on a junction: the edge before it)
    speed: float


@dataclass(slots=True)
class _Watched:
    edges: tuple[str, ...]
    d_pos: float
    seen: Seen
    teleporting: bool = False


class ArrivalCheck:
    """Watches the driving fleet vehicles; says whether one that left SUMO reached its target."""

    def __init__(self, micro: bool, step_s: float, length: Callable[[str], float],
                 speed: Callable[[str], float], accel_mps2: float):
        """``length``/``speed``: an edge's length (m) and lane speed (m/s); ``accel_mps2``:
        the fleet vehicle type's maximum acceleration."""
        self.micro, self.step_s = micro, float(step_s)
        self._length, self._speed, self._accel = length, speed, float(accel_mps2)
        self._watched: dict[str, _Watched] = {}

    def watch(self, vid: str, edges: Sequence[str], o_pos: float, d_pos: float) -> None:
        """Start watching a vehicle just added to SUMO at ``o_pos`` on ``edges[0]``."""
        self._watched[vid] = _Watched(tuple(edges), float(d_pos), Seen(edges[0], o_pos, 0, 0.0))

    def forget(self, vid: str) -> Seen | None:
        """Stop watching ``vid``; returns where it was last seen."""
        w = self._watched.pop(vid, None)
        return None if w is None else w.seen

    def teleport(self, vid: str, starting: bool) -> None:
        """A watched vehicle starts (or ends) a SUMO teleport."""
        if vid in self._watched:
            self._watched[vid].teleporting = starting

    def observe(self, sumo) -> None:
        """After a step: remember where every watched vehicle (all in SUMO) is now."""
        v = sumo.vehicle
        for vid, w in self._watched.items():
            road = v.getRoadID(vid)
            if road:  # "" while not inserted yet, or teleporting
                speed = v.getSpeed(vid) if self.micro else 0.0  # meso's can be invalid
                w.seen = Seen(road, v.getLanePosition(vid), v.getRouteIndex(vid), speed)

    def seen(self, vid: str) -> Seen:
        """Where a watched vehicle was after the last step."""
        return self._watched[vid].seen

    def reached(self, vid: str) -> bool:
        """Whether ``vid``, gone from SUMO in the last step, can have reached its target."""
        w = self._watched[vid]
        if w.teleporting:  # SUMO moved it along its route to the end: SUMO's own arrival
            return True
        return self._remaining_m(w) <= self._reach_m(w) + _MARGIN_M

    def _remaining_m(self, w: _Watched) -> float:
        """A lower bound of the route length from where it was seen to its target."""
        s, edges = w.seen, w.edges
        last = len(edges) - 1
        index = min(max(s.index, 0), last)
        on_junction = s.road.startswith(":")
        if index == last and not on_junction:
            return max(w.d_pos - s.pos, 0.0) if self.micro else 0.0
        rest = 0.0 if on_junction or not self.micro else self._length(edges[index]) - s.pos
        return max(rest, 0.0) + sum(self._length(e) for e in edges[index + 1:last]) + w.d_pos

    def _reach_m(self, w: _Watched) -> float:
        """How far the vehicle can have driven in one step from how it was seen."""
        dt = self.step_s
        if self.micro:
            return (max(w.seen.speed, 0.0) + self._accel * dt) * dt
        index = min(max(w.seen.index, 0), len(w.edges) - 1)
        fastest = max(self._speed(e) for e in w.edges[index:])
        return _SPEED_FACTOR_MAX * fastest * dt
