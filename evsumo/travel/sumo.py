"""SUMO co-simulation: fleet cars drive in Eclipse SUMO (libsumo), the controller stays in SimPy.

A car exists in SUMO only while it drives (pickup, trip, drive to a charger): it is inserted at
its road position with a route from ``simulation.findRoute`` and leaves SUMO on arrival. Idle,
queued and charging cars are held by this model at their road positions (edge, pos), keyed by
car id. A SimPy process steps SUMO on the step grid while fleet (or background) vehicles drive
and pauses otherwise; an arrival found after a step fires the ``leg.done`` event the car
process waits on. Distances come from the driven route (meso's ``getDistance`` counts each edge
twice, see docs/sumo.md), durations from the SimPy/SUMO clock. A vehicle SUMO removes inside a step
is listed as arrived too: :mod:`~evsumo.travel.sumo_arrivals` tells the two apart. Removed,
colliding and vanished vehicles, unroutable legs and SUMO errors are counted and turned into
failed :class:`LegResult` s — never a hang, never a crash of the run. SUMO's warnings go to
``sumo_log.txt`` in the run folder, not to the terminal.
"""

from __future__ import annotations

import contextlib
import csv
import io
import logging
import math
import os
import shutil
import tempfile
import time
import warnings
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import simpy

from evsumo.errors import EvsumoError
from evsumo.network.build import resolve_net, sumo_binary
from evsumo.network.traffic import load_profile, load_spatial_profile
from evsumo.travel.base import Leg, LegResult, SnapResult, TravelModel
from evsumo.travel.sumo_arrivals import ArrivalCheck, Seen
from evsumo.travel.sumo_background import BACKGROUND_TYPE, BackgroundTraffic
from evsumo.travel.sumo_netdata import load_net_data
from evsumo.travel.sumo_options import (
    check_extra_args,
    drop_options,
    in_run_folder,
    option_names,
    option_value,
)
from evsumo.travel.sumo_routing import FleetRouter
from evsumo.travel.sumo_snap import SnapReport
from evsumo.travel.sumo_speed import EdgeSpeedFactors, HourlySpeedFactor
from evsumo.travel.teleport import TeleportTravel

logger = logging.getLogger(__name__)

FLEET_TYPE = "evsumo_fleet"
#: ``sumo.routing``: evsumo's router on current edge times, or SUMO's findRoute on free flow
ROUTINGS = ("current", "astar", "dijkstra")
METERS_PER_MILE = 1609.344
#: SUMO outputs a scenario may pass through: name -> (option, file in the run folder).
OUTPUTS = {
    "tripinfo": ("--tripinfo-output", "sumo_tripinfo.xml.gz"),
    "fcd": ("--fcd-output", "sumo_fcd.xml.gz"),
    "summary": ("--summary-output", "sumo_summary.xml.gz"),
    "vehroute": ("--vehroute-output", "sumo_vehroutes.xml.gz"),
    "statistics": ("--statistic-output", "sumo_statistics.xml.gz"),
}
_EDGEDATA_FILE = "sumo_edgedata.xml"
LOG_FILE = "sumo_log.txt"
SPEED_FILE = "sumo_speed_by_hour.csv"
#: every file a SUMO run may write into its run folder, with what it holds
RUN_FILES = {
    LOG_FILE: "SUMO's log (SUMO mode)",
    _EDGEDATA_FILE: "SUMO's hourly edge data (SUMO mode)",
    SPEED_FILE: "fleet speeds by hour (SUMO mode)",
    **{filename: "sumo.outputs" for _, filename in OUTPUTS.values()},
}
_MIN_LEG_M = 1.0  # same-edge legs shorter than this complete at once, without SUMO
#: random_points: batches of redraws of the points off the network before giving up
_REDRAWS = 100


@dataclass(eq=False, slots=True)
class SumoLeg(Leg):
    """A leg driven in SUMO, with the model's bookkeeping of it."""

    origin_road: tuple[str, float] = ("", 0.0)  # (edge, pos) the car starts from
    dest_road: tuple[str, float] = ("", 0.0)    # (edge, pos) of the target
    vid: str | None = None                      # SUMO vehicle id, once it was added
    edges: tuple[str, ...] = ()                 # its route
    before: tuple[float, ...] = ()              # before[i]: length of edges[:i], left to right
    result: LegResult | None = None             # how it ended, once it has


def _sumo_leg(leg: Leg) -> SumoLeg:
    """``leg`` as the :class:`SumoLeg` this model made it."""
    if not isinstance(leg, SumoLeg):
        raise TypeError(f"SumoTravel was given a leg it did not start: {leg!r}")
    return leg


def _import_libsumo():
    """libsumo without its pyarrow-version banner on stdout."""
    with contextlib.redirect_stdout(io.StringIO()):
        import libsumo
    return libsumo


class SumoTravel(TravelModel):
    """Travel model whose drives are simulated by SUMO; ``estimate`` (and so the ranking
    geometry) is the teleport model's."""

    name = "sumo"

    def __init__(self, net_file: Path, estimator: TeleportTravel, *, mode: str = "meso",
                 step_s: float = 5.0, routing: str = "current", reroute_interval_s: float = 60.0,
                 snap_max_m: float = 200.0,
                 gui: bool = False, outputs: tuple[str, ...] = (),
                 background: BackgroundTraffic | None = None,
                 speed_factor: HourlySpeedFactor | EdgeSpeedFactors | None = None,
                 extra_args: tuple[str, ...] = (), seed: int = 0, start_hour: float = 0.0,
                 traffic_profile: str = "", target_mph: tuple[float, ...] = ()):
        """``speed_factor``: mean speed factor of all vehicles per hour (default SUMO's);
        ``start_hour``: local hour of day at time 0; ``traffic_profile``: where background
        and speed factor come from, and ``target_mph`` its 24 hourly TLC targets, for the
        outputs; ``routing``: how drives are routed (:data:`ROUTINGS`); ``reroute_interval_s``:
        how often the edge times of routes and ETAs are re-read from SUMO."""
        if mode not in ("meso", "micro"):
            raise EvsumoError(f"sumo.mode must be 'meso' or 'micro', got {mode!r}")
        if routing not in ROUTINGS:
            raise EvsumoError(f"sumo.routing must be one of {', '.join(ROUTINGS)}, "
                              f"got {routing!r}")
        if unknown := [o for o in outputs if o not in OUTPUTS]:
            raise EvsumoError(f"unknown SUMO output(s) {unknown}; choose from {sorted(OUTPUTS)}")
        if gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise EvsumoError("sumo.gui needs a display, but DISPLAY is not set; "
                              "run headless (gui = false) or from a desktop session")
        profile_args = speed_factor.sumo_args if speed_factor is not None else ()
        # the profile's SUMO options, unless the scenario gives the same ones
        extra_args = (*drop_options(profile_args, option_names(extra_args)), *extra_args)
        check_extra_args(extra_args)
        self.net_file = Path(net_file)
        self.estimator = estimator
        self.mode, self.step_s, self.routing = mode, float(step_s), routing
        self.snap_max_m, self.gui, self.outputs = float(snap_max_m), gui, tuple(outputs)
        self.background = background or BackgroundTraffic()
        self.speed_factor = speed_factor or HourlySpeedFactor()
        self.start_hour, self.traffic_profile = float(start_hour), traffic_profile
        self.target_mph = tuple(target_mph)
        self.extra_args, self.seed = tuple(extra_args), int(seed)
        net = load_net_data(self.net_file, "sumo.net")
        self.roads, self.region = net.roads, net.region
        #: drivable edge -> its lane's length (m), as plain floats: looked up per route edge
        self._edge_m = dict(zip(self.roads.edge_ids.tolist(), self.roads.edge_length.tolist(),
                                strict=True))
        self._router = FleetRouter(net.graph, reroute_interval_s)
        self._car_leg: dict[int, SumoLeg] = {}  # car -> its latest leg
        self._successors, self._speed = net.successors, net.speed
        self._pos: dict[int, tuple[str, float]] = {}  # car -> (edge, pos) while not driving
        self._snapped: dict[tuple[float, float], tuple[str, float]] = {}
        self._driving: dict[str, SumoLeg] = {}  # SUMO vehicle id -> leg
        # vehicle id -> (edge, pos, metres driven, lat, lon) in SUMO's current step: a vehicle
        # moves only when SUMO steps, and the requests of one step ask for the same cars
        self._seen_now: dict[str, tuple[str, float, float, float, float]] = {}
        self._unestimated: list[SumoLeg] = []  # legs started since the last estimates
        self._snap_reports: list[SnapReport] = []
        self._hourly: dict[int, list[float]] = {}  # hour -> [legs, metres, seconds]
        self._trip_mph: dict[int, list[float]] = {}  # hour -> speeds of trip legs
        self._counters = {"sumo_legs": 0, "sumo_steps": 0, "sumo_teleports": 0,
                          "sumo_fleet_teleports": 0, "sumo_fleet_collisions": 0,
                          "removed_vehicles": 0, "unroutable_legs": 0,
                          "vanished_vehicles": 0, "sumo_errors": 0, "far_points": 0,
                          "eta_calls": 0}
        # wall and CPU (process) seconds in SUMO's steps, routing and ETAs
        self._wall = {"sumo_step_s_wall": 0.0, "routing_s_wall": 0.0, "sumo_step_s_cpu": 0.0,
                      "routing_s_cpu": 0.0, "eta_s_cpu": 0.0}
        self._legs = 0
        self._sumo = None
        self._errors: tuple = ()
        self._dead = ""
        self._closed = False
        self.env: simpy.Environment | None = None
        self._wake: simpy.Event | None = None
        self._run_dir: Path | None = None
        self._work_dir: Path | None = None
        self._cleanup: weakref.finalize | None = None  # removes _work_dir
        self._log: Path | None = None
        self._warnings: int | None = None  # counted once SUMO has closed its log
        self._check: ArrivalCheck | None = None
        self._begin = self._sumo_t = 0.0

    @classmethod
    def from_scenario(cls, scenario, estimator: TeleportTravel, seed: int) -> SumoTravel:
        """Build from ``scenario.sumo`` (network resolved, and built if needed)."""
        s = scenario.sumo
        is_file = s.net.endswith((".net.xml", ".net.xml.gz"))
        name = str(scenario.resolve(s.net)) if is_file else s.net
        net = resolve_net(name, scenario.data_dir)
        bg_file = scenario.resolve(s.background_file) if s.background_file else None
        profile = spatial = None
        if (s.traffic_profile and bg_file is None and s.background_rate_per_h == 0
                and not is_file):
            profile = load_profile(name, net)  # the calibrated traffic, if any
            spatial = load_spatial_profile(name, net)
        start_h = scenario.start.hour + scenario.start.minute / 60.0
        if profile is None:
            traffic = {"background": BackgroundTraffic(bg_file, s.background_rate_per_h, seed + 1)}
        else:
            source = f"{profile.path} ({profile.describe()})"
            logger.info("note: traffic from %s; sumo.traffic_profile = false or a background "
                     "rate turns it off", source)
            traffic = {"background": BackgroundTraffic(None, 0.0, seed + 1, profile.rate_per_h,
                                                       start_h),
                       "speed_factor": HourlySpeedFactor(profile.speed_factor, start_h),
                       "traffic_profile": source, "target_mph": profile.target_mph}
        if spatial is not None:  # spatial speed factors replace the hourly ones (issue 12 §2)
            logger.info("note: edge speeds from %s (%s)", spatial.path, spatial.describe())
            traffic["speed_factor"] = EdgeSpeedFactors.from_profile(spatial, start_h)
            traffic["traffic_profile"] = (f"{traffic.get('traffic_profile', '')}; "
                                          f"{spatial.path} ({spatial.describe()})").lstrip("; ")
        return cls(net, estimator, mode=s.mode, step_s=s.step_s, routing=s.routing,
                   reroute_interval_s=s.reroute_interval_s, snap_max_m=s.snap_max_m, gui=s.gui,
                   outputs=s.outputs, extra_args=s.extra_args, seed=seed, start_hour=start_h,
                   **traffic)

    # ------------------------------------------------------------------ lifecycle

    def sumo_args(self, out_dir: Path) -> list[str]:
        """The SUMO command line (options from ``extra_args`` win over ours)."""
        ours: dict[str, str | None] = {
            "--net-file": str(self.net_file),
            "--step-length": f"{self.step_s:g}",
            "--begin": f"{self._begin:g}",
            # SUMO's router: fleet drives with routing astar/dijkstra, background trips
            "--routing-algorithm": "dijkstra" if self.routing == "dijkstra" else "astar",
            "--seed": str(self.seed),
            "--no-step-log": "true",
            "--ignore-route-errors": "true",
            # warnings (and errors) to the log file only; errors still reach the terminal
            "--no-warnings": "true",
            "--message-log": str(out_dir / LOG_FILE),
            "--error-log": str(out_dir / LOG_FILE),
            "--additional-files": str(self._edgedata_additional(out_dir)),
        }
        if self.mode == "meso":
            ours["--mesosim"] = "true"
            ours["--meso-junction-control"] = "true"  # needed for NYC-like speeds (docs/sumo.md)
        for name in self.outputs:
            option, filename = OUTPUTS[name]
            ours[option] = str(out_dir / filename)
        if self.gui:
            ours["--start"] = ours["--quit-on-end"] = "true"
        given = option_names(self.extra_args)
        args = [sumo_binary("sumo-gui" if self.gui else "sumo")]
        for option, value in ours.items():
            if option not in given:
                args += [option, value]
        return args + self.background.sumo_args() + in_run_folder(self.extra_args, out_dir)

    def _edgedata_additional(self, out_dir: Path) -> Path:
        path = self._work_dir / "evsumo_edgedata.add.xml"
        path.write_text(f'<additional>\n    <edgeData id="evsumo_hourly" period="3600" '
                        f'file="{(out_dir / _EDGEDATA_FILE).resolve()}" excludeEmpty="true"/>\n'
                        f'</additional>\n')
        return path

    def start(self, env: simpy.Environment, run_dir: Path | None = None) -> None:
        """Start SUMO headless (or sumo-gui) and the SimPy process that steps it."""
        self.env = env
        self._run_dir = Path(run_dir) if run_dir is not None else None
        self._work_dir = Path(tempfile.mkdtemp(prefix="evsumo-sumo-"))
        # removed even when close() is never called (Ctrl-C): at the latest when Python exits
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._work_dir, ignore_errors=True)
        out_dir = self._run_dir or self._work_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        self._begin = self._sumo_t = math.floor(env.now / self.step_s) * self.step_s
        if self.gui:
            import traci as sumo

            self._errors = (sumo.TraCIException, sumo.FatalTraCIError)
        else:
            sumo = _import_libsumo()
            self._errors = (sumo.TraCIException, sumo.FatalTraCIError)
        args = self.sumo_args(out_dir)
        log = option_value(args, "--error-log")
        self._log = Path(log) if log else None
        logger.info("starting SUMO (%s, %s, step %g s) on %s", "sumo-gui" if self.gui else
                    "libsumo", self.mode, self.step_s, self.net_file)
        try:
            sumo.start(args)
        except Exception as exc:  # libsumo raises its own types, traci may raise OSError too
            self._cleanup()
            raise EvsumoError(f"SUMO did not start on {self.net_file}: {exc}; "
                              f"see {out_dir / LOG_FILE}") from exc
        self._sumo = sumo
        sumo.vehicletype.copy("DEFAULT_VEHTYPE", FLEET_TYPE)
        sumo.vehicletype.copy("DEFAULT_VEHTYPE", BACKGROUND_TYPE)
        self._check = ArrivalCheck(self.mode == "micro", self.step_s, self._edge_m.__getitem__,
                                   self._speed.__getitem__, sumo.vehicletype.getAccel(FLEET_TYPE))
        self.speed_factor.apply(sumo, self._sumo_t, (FLEET_TYPE, BACKGROUND_TYPE))
        self.background.bind(self.roads.edge_ids, self.roads.edge_length)
        env.process(self._stepper())

    def close(self) -> None:
        """Close SUMO and write ``sumo_speed_by_hour.csv`` (and the SUMO outputs) to the run."""
        if self._closed:
            return
        self._closed = True
        if self._sumo is not None:
            with contextlib.suppress(*self._errors):
                self._sumo.close()
            self._warnings = self._count_warnings()
        if self._run_dir is not None and self._sumo is not None:
            self._write_speed_by_hour(self._run_dir)
        if self._cleanup is not None:
            self._cleanup()

    # ------------------------------------------------------------------ interface

    @property
    def ranking_minkowski_p(self) -> int:
        """The estimator's (teleport) ranking geometry."""
        return self.estimator.ranking_minkowski_p

    def estimate(self, lat0, lon0, lat1, lon1) -> tuple[np.ndarray, np.ndarray]:
        return self.estimator.estimate(lat0, lon0, lat1, lon1)

    def snap(self, lat, lon) -> SnapResult:
        """Points onto the nearest drivable lane; remembers each point's edge and position."""
        snapped = self.roads.snap(lat, lon, self.snap_max_m)
        self._snap_reports.append(snapped.report)
        res = snapped.result
        ok = res.ok.ravel()
        edges = self.roads.edge_ids[np.where(ok, snapped.edge.ravel(), 0)]
        for la, lo, e, p in zip(res.lat.ravel()[ok].tolist(), res.lon.ravel()[ok].tolist(),
                                edges[ok].tolist(), snapped.pos.ravel()[ok].tolist(),
                                strict=True):
            self._snapped[(la, lo)] = (e, p)
        return res

    def random_points(self, count: int, bounds: tuple[float, float, float, float],
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Points uniform over ``bounds`` within ``snap_max_m`` of a drivable lane: points
        farther away are drawn again (the first ``count`` draws are those of the teleport
        model). An error when the box holds no road."""
        lat, lon = super().random_points(count, bounds, rng)
        for _ in range(_REDRAWS):
            off = np.flatnonzero(~self.roads.snap(lat, lon, self.snap_max_m).result.ok)
            if off.size == 0:
                return lat, lon
            lat[off], lon[off] = super().random_points(off.size, bounds, rng)
        raise EvsumoError(f"uniform placement: points in [{', '.join(f'{b:g}' for b in bounds)}]"
                          f" keep falling more than sumo.snap_max_m = {self.snap_max_m:g} m from "
                          f"the roads of {self.net_file.name}; place cars and stations on pickups")

    def place(self, car: int, lat: float, lon: float) -> None:
        self._pos[car] = self._road_of(lat, lon)

    def road_position(self, car: int) -> tuple[str, float]:
        """The (edge, pos) where a car that is not driving stands."""
        return self._pos[car]

    def eta_to(self, cars: np.ndarray, lat: np.ndarray, lon: np.ndarray, dest_lat: float,
               dest_lon: float) -> tuple[np.ndarray, np.ndarray]:
        """``(distance_mi, time_s)`` of the fastest routes now from each car's road position
        (where it stands, or where SUMO has it when it drives) to the snapped point, on the
        current edge times: one backward search (``inf``: no route)."""
        if self._dead or self.env is None:
            return super().eta_to(cars, lat, lon, dest_lat, dest_lon)
        self._advance_to(self.env.now)
        c0 = time.process_time()
        self._refresh_weights()
        lat, lon = np.broadcast_to(lat, np.shape(cars)), np.broadcast_to(lon, np.shape(cars))
        roads = [self._car_road(int(c), la, lo)
                 for c, la, lo in zip(np.ravel(cars).tolist(), np.ravel(lat).tolist(),
                                      np.ravel(lon).tolist(), strict=True)]
        edges = np.array([self._router.graph.index[e] for e, _ in roads], np.intp)
        pos = np.array([p for _, p in roads], float)
        metres, seconds = self._router.times_to(edges, pos, *self._road_of(dest_lat, dest_lon))
        self._counters["eta_calls"] += 1
        self._wall["eta_s_cpu"] += time.process_time() - c0
        return metres / METERS_PER_MILE, seconds

    def eta_from(self, car: int, lat: float, lon: float, dest_lat: np.ndarray,
                 dest_lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(distance_mi, time_s)`` of the fastest routes now from the car's road position
        to each snapped point, on the current edge times: one forward search (``inf``: no
        route)."""
        if self._dead or self.env is None:
            return super().eta_from(car, lat, lon, dest_lat, dest_lon)
        self._advance_to(self.env.now)
        c0 = time.process_time()
        self._refresh_weights()
        o_edge, o_pos = self._car_road(int(car), float(lat), float(lon))
        roads = [self._road_of(la, lo) for la, lo in
                 zip(np.ravel(dest_lat).tolist(), np.ravel(dest_lon).tolist(), strict=True)]
        edges = np.array([self._router.graph.index[e] for e, _ in roads], np.intp)
        pos = np.array([p for _, p in roads], float)
        metres, seconds = self._router.times_from(o_edge, o_pos, edges, pos)
        self._counters["eta_calls"] += 1
        self._wall["eta_s_cpu"] += time.process_time() - c0
        shape = np.shape(dest_lat)
        return (metres / METERS_PER_MILE).reshape(shape), seconds.reshape(shape)

    def drive(self, car: int, kind: str, origin: tuple[float, float],
              dest: tuple[float, float]) -> SumoLeg:
        """Insert the car into SUMO on a route to ``dest``; ``leg.done`` fires on arrival."""
        env = self.env
        self._advance_to(env.now)
        o_edge, o_pos = self._pos.get(car) or self._road_of(*origin)
        d_edge, d_pos = self._road_of(*dest)
        leg = SumoLeg(car, kind, env.now, origin, dest, math.nan, math.nan, env.event(),
                      origin_road=(o_edge, o_pos), dest_road=(d_edge, d_pos))
        self._unestimated.append(leg)
        if self._dead:
            return self._fail_now(leg, "sumo_error")
        if o_edge == d_edge and 0.0 <= d_pos - o_pos < _MIN_LEG_M:
            self._pos[car] = (d_edge, d_pos)
            self._end_trip(leg, LegResult((d_pos - o_pos) / METERS_PER_MILE, 0.0, *dest))
            return leg
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            edges = self._route(o_edge, o_pos, d_edge, d_pos)
        except self._errors:
            edges = ()
        self._wall["routing_s_wall"] += time.perf_counter() - t0
        self._wall["routing_s_cpu"] += time.process_time() - c0
        if not edges:
            self._counters["unroutable_legs"] += 1
            return self._fail_now(leg, "unroutable")
        self._legs += 1
        vid = f"f{car}.{self._legs}"
        try:
            self._sumo.route.add(vid, edges)
            self._sumo.vehicle.add(vid, vid, typeID=FLEET_TYPE, depart="now", departLane="best",
                                   departPos=f"{o_pos:.2f}", departSpeed="0",
                                   arrivalPos=f"{d_pos:.2f}")
        except self._errors as exc:
            self._counters["sumo_errors"] += 1
            warnings.warn(f"SUMO refused car {car}'s {kind} leg: {exc}", stacklevel=2)
            return self._fail_now(leg, "sumo_error")
        self._counters["sumo_legs"] += 1
        leg.vid, leg.edges = vid, edges
        self._driving[vid] = leg
        self._car_leg[car] = leg
        leg.before = self._check.watch(vid, edges, o_pos, d_pos, self._sumo_t)
        if self._wake is not None and not self._wake.triggered:
            self._wake.succeed()
        return leg

    def where(self, leg: Leg) -> LegResult:
        """Where the car of a running leg is in SUMO now; the vehicle drives on."""
        leg = _sumo_leg(leg)
        if leg.result is not None and (leg.vid is None or leg.vid not in self._driving):
            return leg.result   # ended, its event not processed yet: its whole result
        lat, lon, miles = self.where_many(np.array([leg.car]), {leg.car: leg})
        return LegResult(float(miles[0]), self.env.now - leg.start_s, float(lat[0]),
                         float(lon[0]))

    def where_many(self, cars: np.ndarray, legs: Sequence[Leg | None] | Mapping[int, Leg]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`where` of several cars, each on its running leg ``legs[car]``: positions
        read from SUMO once per step and vehicle, and placed on the map in one call."""
        cars_list = cars.tolist()
        lat, lon, miles = (np.empty(len(cars_list)) for _ in range(3))
        todo: list[tuple[int, str | None, str, float, float]] = []  # (i, vid, edge, pos, m)
        seen = self._seen_now
        for i, car in enumerate(cars_list):
            leg = _sumo_leg(legs[car])
            vid = leg.vid
            if vid is None or vid not in self._driving:
                if leg.result is not None:
                    lat[i], lon[i], miles[i] = leg.result.lat, leg.result.lon, \
                        leg.result.distance_mi
                    continue
                edge, pos = self._pos[leg.car]
                todo.append((i, None, edge, pos, 0.0))
            elif vid in seen:
                _, _, metres, lat[i], lon[i] = seen[vid]
                miles[i] = metres / METERS_PER_MILE
            else:
                edge, pos, metres = self._where_or_start(vid, leg)
                todo.append((i, vid, edge, pos, max(metres, 0.0)))
        if todo:
            at_lat, at_lon = self.roads.latlon_many([t[2] for t in todo], [t[3] for t in todo])
            for (i, vid, edge, pos, metres), a, b in zip(todo, at_lat.tolist(),
                                                          at_lon.tolist(), strict=True):
                lat[i], lon[i], miles[i] = a, b, metres / METERS_PER_MILE
                if vid is not None:
                    seen[vid] = (edge, pos, metres, a, b)
        return lat, lon, miles

    def interrupt(self, leg: Leg) -> LegResult:
        """Take the car out of SUMO where it is now; it will be routed from that edge."""
        now = self.env.now
        leg = _sumo_leg(leg)
        self._estimate_legs()  # the caller records the leg with its estimate
        vid = leg.vid
        if vid is None or self._driving.pop(vid, None) is None:
            if leg.result is not None:  # it ended this instant; its event is not processed yet
                return leg.result
            edge, pos = self._pos[leg.car]
            return LegResult(0.0, now - leg.start_s, *self.roads.latlon_at(edge, pos))
        self._check.forget(vid)
        o_edge, o_pos = leg.origin_road
        try:
            edge, pos, metres = self._where(vid, leg)
            self._sumo.vehicle.remove(vid)
        except self._errors:
            self._counters["vanished_vehicles"] += 1
            edge, pos, metres = o_edge, o_pos, 0.0
        self._pos[leg.car] = (edge, pos)
        lat, lon = self.roads.latlon_at(edge, pos)
        return LegResult(max(metres, 0.0) / METERS_PER_MILE, now - leg.start_s, lat, lon)

    @classmethod
    def run_files(cls) -> Mapping[str, str]:
        return RUN_FILES

    def vehicles_in_sumo(self) -> int:
        """How many vehicles SUMO simulates now (fleet and background; 0 once closed)."""
        if self._sumo is None or self._closed:
            return 0
        return int(self._sumo.vehicle.getIDCount())

    def notes(self, run_dir: Path) -> list[str]:
        warned = self._warnings if self._warnings is not None else self._count_warnings()
        if not warned:
            return []
        return [f"note: SUMO gave {warned:,} warnings (teleports, ...); they are in "
                f"{Path(run_dir) / LOG_FILE}"]

    def stats(self) -> dict:
        dropped = sum(r.dropped for r in self._snap_reports)
        warned = self._warnings if self._warnings is not None else self._count_warnings()
        return {**self._counters, **self._router.counters,
                "sumo_warnings": warned,
                "arrival_looks": self._check.looks if self._check is not None else 0,
                **{k: round(v, 3) for k, v in self._wall.items()},
                "snap_points": sum(r.points for r in self._snap_reports),
                "snap_dropped": dropped,
                "background_inserted": self.background.inserted,
                "traffic_profile": self.traffic_profile,
                "sumo_dead": self._dead}

    # ------------------------------------------------------------------ internals

    def _road_of(self, lat: float, lon: float) -> tuple[str, float]:
        """(edge, pos) of a snapped point, snapping it now if it was not."""
        road = self._snapped.get((float(lat), float(lon)))
        if road is not None:
            return road
        snapped = self.roads.snap([lat], [lon], math.inf)
        if snapped.result.offset_m[0] > self.snap_max_m:
            self._counters["far_points"] += 1
        return str(self.roads.edge_ids[snapped.edge[0]]), float(snapped.pos[0])

    def _car_road(self, car: int, lat: float, lon: float) -> tuple[str, float]:
        """(edge, pos) of a car now: where SUMO has it while it drives, else where it stands
        (a car the model has not placed: its snapped ``(lat, lon)``)."""
        leg = self._car_leg.get(car)
        if leg is not None and leg.vid in self._driving:
            seen = self._seen_now.get(leg.vid)
            if seen is not None:   # where_many read it in this step
                return seen[0], seen[1]
            edge, pos, _ = self._where_or_start(leg.vid, leg)
            return edge, pos
        return self._pos.get(car) or self._road_of(lat, lon)

    def _refresh_weights(self) -> None:
        """Re-read the edge times from SUMO when ``reroute_interval_s`` has passed."""
        if not self._router.due(self._sumo_t):
            return
        edge, ids = self._sumo.edge, self._router.graph.ids
        self._router.refresh(
            self._sumo_t,
            lambda: np.fromiter(map(edge.getLastStepMeanSpeed, ids.tolist()), float, len(ids)),
            self.speed_factor.edge_factors(ids, self._sumo_t))  # per edge with a spatial profile

    def _route(self, o_edge: str, o_pos: float, d_edge: str, d_pos: float) -> tuple[str, ...]:
        """Edges from (o_edge, o_pos) to (d_edge, d_pos); empty when unroutable."""
        if self.routing == "current":
            self._refresh_weights()
            return self._router.route_edges(o_edge, o_pos, d_edge, d_pos)
        find = self._sumo.simulation.findRoute
        if o_edge != d_edge:
            return tuple(find(o_edge, d_edge, FLEET_TYPE).edges)
        if d_pos >= o_pos:
            return (o_edge,)
        best: tuple[float, tuple[str, ...]] = (math.inf, ())
        for nxt in self._successors.get(o_edge, ()):  # target behind: go round the block
            r = find(nxt, d_edge, FLEET_TYPE)
            if r.edges and r.travelTime < best[0]:
                best = (r.travelTime, (o_edge, *r.edges))
        return best[1]

    def _fail_now(self, leg: SumoLeg, reason: str) -> SumoLeg:
        self._finish(leg, LegResult(0.0, 0.0, leg.origin[0], leg.origin[1], reason))
        return leg

    def _finish(self, leg: SumoLeg, result: LegResult) -> None:
        self._estimate_legs()  # the leg is recorded with its estimate
        leg.result = result
        leg.done.succeed(result)

    def _estimate_legs(self) -> None:
        """Give the legs started since the last call their teleport estimates (the legs
        table's ``estimate_mi``/``estimate_s``), in one vectorised call: a leg's estimate is
        only read when it ends or is interrupted, and legs end after a step. A leg whose
        estimate the engine set already (a network ETA's) keeps it."""
        legs = [leg for leg in self._unestimated if leg.estimate_mi != leg.estimate_mi]  # NaN
        self._unestimated.clear()
        if not legs:
            return
        ends = np.array([(*leg.origin, *leg.dest) for leg in legs], float).T
        miles, seconds = self.estimator.estimate(ends[0], ends[1], ends[2], ends[3])
        for leg, mi, sec in zip(legs, miles.tolist(), seconds.tolist(), strict=True):
            leg.estimate_mi, leg.estimate_s = mi, sec

    def _where(self, vid: str, leg: SumoLeg) -> tuple[str, float, float]:
        """Edge, position and metres driven of a fleet vehicle in SUMO now."""
        v = self._sumo.vehicle
        road = v.getRoadID(vid)
        if road == "":  # added but not inserted yet
            o_edge, o_pos = leg.origin_road
            return o_edge, o_pos, 0.0
        micro_m = v.getDistance(vid) if self.mode == "micro" else None
        return self._on_route(leg, road, v.getLanePosition(vid), v.getRouteIndex(vid), micro_m)

    def _where_or_start(self, vid: str, leg: SumoLeg) -> tuple[str, float, float]:
        """:meth:`_where`, or the leg's start (0 m driven) when SUMO cannot say."""
        try:
            return self._where(vid, leg)
        except self._errors:
            o_edge, o_pos = leg.origin_road
            return o_edge, o_pos, 0.0

    def _on_route(self, leg: SumoLeg, road: str, lane_pos: float, index: int,
                  micro_m: float | None = None) -> tuple[str, float, float]:
        """Edge, position and metres driven of a leg's vehicle seen at ``road``/``lane_pos``
        with route index ``index``; ``micro_m``: micro's ``getDistance``, else from the route
        (meso's ``getDistance`` counts completed edges twice)."""
        edges = leg.edges
        if road.startswith(":"):  # micro, crossing a junction: stand at the next edge's start
            index = min(index + 1, len(edges) - 1)
            edge, pos = edges[index], 0.0
        else:
            edge, pos = road, lane_pos
        if micro_m is not None:
            metres = micro_m
        else:
            metres = leg.before[index] + pos - leg.origin_road[1]
        length = self._edge_m[edge]
        return edge, float(min(max(pos, 0.1), max(length - 0.1, 0.1))), float(metres)

    def _stepper(self):
        """SimPy process: step SUMO while vehicles drive, pause when none do."""
        env = self.env
        while not self._dead:
            if not self._driving and not self.background.active:
                self._wake = env.event()
                yield self._wake
                self._wake = None
            next_t = self._sumo_t + self.step_s
            if next_t > env.now:
                yield env.timeout(next_t - env.now)
            self._advance_to(env.now)

    def _advance_to(self, now: float) -> None:
        """Step SUMO to the last step boundary at or before ``now``, handling arrivals."""
        target = self._begin + math.floor((now - self._begin) / self.step_s + 1e-9) * self.step_s
        if self._dead or target <= self._sumo_t:
            return
        try:
            if not self._driving and not self.background.active:
                self._step(target)  # nothing of ours drives: jump in one call
                return
            while self._sumo_t < target:
                self.background.step(self._sumo, self.step_s, self._errors)
                self._step(self._sumo_t + self.step_s)
                self._collect()
        except self._errors as exc:
            self._die(f"SUMO failed at t={self._sumo_t:g} s: {exc}")

    def _step(self, target: float) -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            self._sumo.simulationStep(target)
        finally:
            self._wall["sumo_step_s_wall"] += time.perf_counter() - t0
            self._wall["sumo_step_s_cpu"] += time.process_time() - c0
        self._sumo_t = self._sumo.simulation.getTime()
        self._seen_now.clear()
        self._counters["sumo_steps"] += 1
        self.speed_factor.apply(self._sumo, self._sumo_t, (FLEET_TYPE, BACKGROUND_TYPE))

    def _collect(self) -> None:
        """After one step: fire arrivals; fail the legs of vehicles SUMO removed or collided;
        count teleports; then note where the fleet vehicles still driving are, failing the
        legs of those SUMO lost (see :mod:`~evsumo.travel.sumo_arrivals`)."""
        sim = self._sumo.simulation
        for vid in sim.getStartingTeleportIDList():
            self._counters["sumo_teleports"] += 1
            if vid in self._driving:
                self._counters["sumo_fleet_teleports"] += 1
                self._check.teleport(vid, starting=True)
        for vid in sim.getEndingTeleportIDList():
            self._check.teleport(vid, starting=False)
        colliding = {v for v in sim.getCollidingVehiclesIDList() if v in self._driving}
        self._counters["sumo_fleet_collisions"] += len(colliding)
        for vid in sim.getArrivedIDList():
            leg = self._driving.pop(vid, None)
            if leg is None:
                continue
            if vid in colliding:
                self._gone(vid, leg, "collision", "removed_vehicles")
            elif self._check.reached(vid, self._sumo_t):
                self._arrived(leg)
                self._check.forget(vid)
            else:
                self._gone(vid, leg, "removed", "removed_vehicles")
        for vid in self._check.observe(self._sumo, self._sumo_t, self._errors):
            self._gone(vid, self._driving.pop(vid), "vanished", "vanished_vehicles")

    def _gone(self, vid: str, leg: SumoLeg, reason: str, counter: str) -> None:
        """Fail a leg whose vehicle left SUMO without arriving; the car stands where it was
        last seen, having driven the route up to there."""
        self._counters[counter] += 1
        o_edge, o_pos = leg.origin_road
        seen = self._check.forget(vid) or Seen(o_edge, o_pos, 0, 0.0)
        edge, pos, metres = self._on_route(leg, seen.road, seen.pos, seen.index)
        self._pos[leg.car] = (edge, pos)
        lat, lon = self.roads.latlon_at(edge, pos)
        self._finish(leg, LegResult(max(metres, 0.0) / METERS_PER_MILE,
                                    self.env.now - leg.start_s, lat, lon, reason))

    def _arrived(self, leg: SumoLeg) -> None:
        """Finish a leg whose vehicle reached its target."""
        o_pos = leg.origin_road[1]
        d_edge, d_pos = leg.dest_road
        metres = leg.before[-1] - o_pos - self._edge_m[leg.edges[-1]] + d_pos
        duration = self.env.now - leg.start_s
        self._pos[leg.car] = (d_edge, d_pos)
        started = int(leg.start_s // 3600)
        hour = self._hourly.setdefault(started, [0, 0.0, 0.0])
        hour[0] += 1
        hour[1] += metres
        hour[2] += duration
        if leg.kind == "trip" and duration > 0:
            self._trip_mph.setdefault(started, []).append(
                metres / METERS_PER_MILE / (duration / 3600.0))
        self._end_trip(leg, LegResult(metres / METERS_PER_MILE, duration, *leg.dest))

    def _end_trip(self, leg: SumoLeg, result: LegResult) -> None:
        """Finish an arrived leg; a trip leg after the profile's curb time, in which the car
        waits at the drop-off out of SUMO (the TLC meter runs while the passenger pays)."""
        curb = self.speed_factor.curb_s if leg.kind == "trip" else 0.0
        if curb <= 0:
            self._finish(leg, result)
            return
        result = result._replace(duration_s=result.duration_s + curb)
        self.env.timeout(curb).callbacks.append(lambda _event: self._finish(leg, result))

    def _count_warnings(self) -> int:
        """SUMO warnings in its log so far (all of them once SUMO has closed it)."""
        if self._log is None or not self._log.is_file():
            return 0
        with open(self._log, errors="replace") as fh:
            return sum(line.startswith("Warning:") for line in fh)

    def _die(self, reason: str) -> None:
        """SUMO is unusable: stop the run with a clear error; the engine writes what it has."""
        self._dead = reason
        self._counters["sumo_errors"] += 1
        self._driving.clear()
        raise EvsumoError(reason)

    def _write_speed_by_hour(self, run_dir: Path) -> None:
        """Network mean speed per hour (SUMO edgeData, all vehicles) beside the fleet's legs.

        ``hour`` counts from the run's start (edgeData intervals); fleet legs count in the
        hour they started; ``trip_median_mph`` (trip legs) is what the traffic calibration
        matches to ``target_mph`` (the profile's TLC median for that local hour).
        """
        network: dict[int, list[float]] = {}
        edgedata = run_dir / _EDGEDATA_FILE
        if edgedata.exists():
            with contextlib.suppress(ET.ParseError):
                for interval in ET.parse(edgedata).getroot().iter("interval"):
                    hour = int(float(interval.get("begin")) // 3600)
                    acc = network.setdefault(hour, [0.0, 0.0])
                    for e in interval.iter("edge"):
                        sampled = float(e.get("sampledSeconds", 0.0))
                        acc[0] += float(e.get("speed", 0.0)) * sampled
                        acc[1] += sampled
        mps_to_mph = 3600.0 / METERS_PER_MILE
        with open(run_dir / SPEED_FILE, "w", newline="") as fh:
            out = csv.writer(fh)
            out.writerow(["hour", "local_hour", "network_mean_speed_mph", "fleet_legs",
                          "fleet_leg_speed_mph", "trip_legs", "trip_median_mph",
                          "speed_factor", "target_mph"])
            for hour in sorted(set(network) | set(self._hourly)):
                speed, sampled = network.get(hour, (0.0, 0.0))
                legs, metres, seconds = self._hourly.get(hour, (0, 0.0, 0.0))
                trips = self._trip_mph.get(hour, [])
                local = int(self.start_hour + hour) % 24
                target = self.target_mph[local] if len(self.target_mph) == 24 else None
                out.writerow([hour, local,
                              f"{speed / sampled * mps_to_mph:.2f}" if sampled else "",
                              legs, f"{metres / seconds * mps_to_mph:.2f}" if seconds else "",
                              len(trips), f"{np.median(trips):.2f}" if trips else "",
                              f"{self.speed_factor.factor_at(hour * 3600.0):.3f}",
                              f"{target:.2f}" if target is not None else ""])
