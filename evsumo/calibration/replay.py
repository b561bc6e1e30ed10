"""Replay recorded taxi trips in SUMO: each trip driven once, at its local time of day.

The harness of the spatial calibration (:mod:`evsumo.calibration.spatial`) and of
``tools/heldout_error.py``: one meso co-simulation through
:class:`~evsumo.travel.sumo.SumoTravel` (the options, routing and insertion of a scenario run)
over one local day, SUMO time 0 = local midnight; trip *i* departs at its recorded pick-up time
of day (trips of different dates share the day; without background traffic they hardly meet)
from its pick-up point to its drop-off point, both snapped onto the network. The result per
trip is SUMO's driven duration and distance and the route's edges, beside the teleport
estimate of the same snapped points.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import simpy

from evsumo.travel.sumo import SumoTravel
from evsumo.travel.sumo_background import BackgroundTraffic
from evsumo.travel.sumo_speed import EdgeSpeedFactors, HourlySpeedFactor
from evsumo.travel.teleport import TeleportTravel

DAY_S = 86400.0
#: trips still driving this long after the day's last departure count as unfinished.
DRAIN_S = 3 * 3600.0


@dataclass
class Replay:
    """One replay run: per-trip results (index = the trips' index) and what it cost."""

    trips: pd.DataFrame  # ok, sim_s, sim_mi, tele_s, tele_mi, edges
    wall_s: float
    cpu_s: float
    unfinished: int


def replay_trips(net_file: Path, trips: pd.DataFrame, estimator: TeleportTravel, *,
                 speed_factor: HourlySpeedFactor | EdgeSpeedFactors | None = None,
                 background: BackgroundTraffic | None = None, seed: int = 1,
                 step_s: float = 5.0, mode: str = "meso", routing: str | None = None,
                 extra_args: tuple[str, ...] = (),
                 log: Callable[[str], None] | None = None) -> Replay:
    """Drive every trip of ``trips`` (pickup/dropoff lat/lon, ``depart_s`` = seconds after
    local midnight) in one SUMO run; trips with an end off the network get ``ok`` False.
    ``routing``: ``sumo.routing`` (None: SumoTravel's default); ``extra_args``: SUMO options
    (``sumo.extra_args``)."""
    started, cpu0 = time.perf_counter(), time.process_time()
    say = log or (lambda _msg: None)
    chosen: dict[str, Any] = {"routing": routing} if routing else {}
    travel = SumoTravel(net_file, estimator, mode=mode, step_s=step_s, seed=seed,
                        background=background, speed_factor=speed_factor,
                        extra_args=tuple(extra_args), **chosen)
    env = simpy.Environment()
    travel.start(env, None)
    n = len(trips)
    sim_s, sim_mi = np.full(n, math.nan), np.full(n, math.nan)
    edges: list[tuple[str, ...]] = [()] * n
    try:
        o = travel.snap(trips["pickup_lat"].to_numpy(), trips["pickup_lon"].to_numpy())
        d = travel.snap(trips["dropoff_lat"].to_numpy(), trips["dropoff_lon"].to_numpy())
        ok = o.ok & d.ok
        tele_mi, tele_s = estimator.estimate(o.lat, o.lon, d.lat, d.lon)
        departs = trips["depart_s"].to_numpy(float)
        todo = np.flatnonzero(ok)
        done = {"n": 0}
        legs = {}

        def trip(i: int):
            yield env.timeout(departs[i])
            origin, dest = (float(o.lat[i]), float(o.lon[i])), (float(d.lat[i]), float(d.lon[i]))
            travel.place(i, *origin)
            leg = legs[i] = travel.drive(i, "trip", origin, dest)
            r = yield leg.done
            legs.pop(i)
            if not r.failed:
                sim_s[i], sim_mi[i] = r.duration_s, r.distance_mi
                edges[i] = getattr(leg, "edges", ())
            done["n"] += 1
            if done["n"] % 500 == 0:
                say(f"    replay: {done['n']:,}/{todo.size:,} trips driven "
                    f"({time.perf_counter() - started:.0f} s)")

        for i in todo.tolist():
            env.process(trip(i))
        end = (departs[todo].max() if todo.size else 0.0) + DRAIN_S
        env.run(until=end)
        unfinished = len(legs)
    finally:
        travel.close()
    out = pd.DataFrame({"ok": ok & np.isfinite(sim_s), "sim_s": sim_s, "sim_mi": sim_mi,
                        "tele_s": tele_s, "tele_mi": tele_mi}, index=trips.index)
    out["edges"] = edges
    return Replay(out, time.perf_counter() - started, time.process_time() - cpu0, unfinished)
