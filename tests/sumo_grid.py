"""A started SumoTravel on a test grid, for the routing and ETA tests.

Not a test module: :class:`GridRun` is a SimPy environment with a real SumoTravel (libsumo) on
one of the netgenerate grids of tests/conftest.py; :func:`jam` puts slow vehicles on edges,
a congested corridor every vehicle behind them must crawl through (meso queues are FIFO).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import simpy

from evsumo.travel.sumo import SumoTravel
from evsumo.travel.teleport import TeleportTravel

METERS_PER_MILE = 1609.344
SLOW_TYPE = "test_slow"


class GridRun:
    """A SimPy environment with a started SumoTravel; :meth:`close` it at the end."""

    def __init__(self, net: Path, run_dir: Path, **kwargs):
        self.env = simpy.Environment()
        self.travel = SumoTravel(net, TeleportTravel(), **kwargs)
        self.travel.start(self.env, run_dir)

    def point(self, edge: str, pos: float) -> tuple[float, float]:
        """A snapped point ``pos`` m along ``edge``."""
        lat, lon = self.travel.roads.latlon_at(edge, pos)
        s = self.travel.snap([lat], [lon])
        assert s.ok[0]
        return float(s.lat[0]), float(s.lon[0])

    def random_points(self, n: int, seed: int = 0) -> list[tuple[float, float]]:
        """``n`` snapped points 60 m along random edges."""
        rng = np.random.default_rng(seed)
        ids = self.travel.roads.edge_ids
        return [self.point(ids[i], 60.0) for i in rng.integers(0, len(ids), n)]

    def park(self, car: int, edge: str, pos: float) -> tuple[float, float]:
        """Place ``car`` at ``pos`` m along ``edge``; returns its point."""
        here = self.point(edge, pos)
        self.travel.place(car, *here)
        return here

    def close(self) -> None:
        self.travel.close()


def jam(travel: SumoTravel, edges: Sequence[str], per_edge: int = 8,
        speed_mps: float = 1.0) -> None:
    """``per_edge`` vehicles of top speed ``speed_mps`` on each of ``edges``, now."""
    import libsumo

    if SLOW_TYPE not in libsumo.vehicletype.getIDList():
        libsumo.vehicletype.copy("DEFAULT_VEHTYPE", SLOW_TYPE)
        libsumo.vehicletype.setMaxSpeed(SLOW_TYPE, speed_mps)
    length = travel.roads.edge_length
    for edge in edges:
        room = float(length[travel.roads.edge_index(edge)])
        for k in range(per_edge):
            vid = f"jam.{edge}.{k}"
            libsumo.route.add(vid, [edge])
            libsumo.vehicle.add(vid, vid, typeID=SLOW_TYPE, depart="now",
                                departPos=f"{room * (k + 0.5) / (per_edge + 1):.1f}",
                                arrivalPos=f"{room - 1:.1f}")
