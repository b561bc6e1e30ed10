"""Spatial traffic calibration: a speed factor per local hour and per cell (road class × area)
and hour group, plus a curb time per trip, fitted with SUMO in the loop to recorded TLC trip
durations.

The model (:class:`CellModel`): edge *e* at local hour *h* drives at its network speed ×
``base[h]`` × ``factor[cell(e), group(h)]``, where a cell is a road-class group
(:data:`CLASS_GROUPS`: trunk, primary, secondary, minor) in an area (groups of Manhattan taxi
zones, :func:`zone_areas`), and the hour groups are :data:`HOUR_GROUPS`; every trip leg ends
with ``curb_s`` seconds at the drop-off (the TLC meter runs while the passenger boards and
pays: ~2-3 min of every recorded trip does not grow with its distance). SUMO runs meso
**without junction control** and with no spread of the vehicles' speed factors
(:data:`SUMO_ARGS`), so a trip's time is its route's edge lengths over their speeds: meso's
junction model adds a wait per junction that is noise against the records (held-out duration
MdAPE 31-34% with it, 23-27% without, after the same fit; docs/compare.md "Levers measured").
:class:`~evsumo.travel.sumo_speed.EdgeSpeedFactors` applies it through ``edge.setMaxSpeed``.

The fit (:func:`calibrate_spatial`), on the **training** rows only
(:mod:`evsumo.calibration.records`; the held-out rows are never loaded into it):

1. replay the training trips in SUMO (:mod:`evsumo.calibration.replay`) with all factors 1 and
   no curb time;
2. per trip, the free-flow seconds its route spends in each cell (:func:`route_times`), scaled
   so that at the replayed model's speeds they add up to the time SUMO took (meso adds ~18% on
   Manhattan: its step grid, partial first and last edges); with the model's speeds a trip
   then takes ``curb_s + sum over cells of seconds / (base × factor)``;
3. :func:`fit_routes`: least squares of log(modelled / recorded duration), robust (soft L1),
   over the log factors and the curb time, with the cells' log factors shrunk towards 0 by
   ``cell_prior`` trips' weight and each hour's towards its hour group's mean by
   ``hour_prior``;
4. replay with the fitted model (routes follow the new speeds), fit again on the new routes,
   for ``iterations`` replays; the model with the lowest training MdAPE (or the last,
   ``keep="last"``) is written to ``networks/NAME/traffic_spatial.toml`` with the network's
   SHA-256.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError

#: edge type (OSM highway class) -> class group; every other type is "minor".
CLASS_GROUPS = {"highway.trunk": "trunk", "highway.motorway": "trunk",
                "highway.primary": "primary", "highway.secondary": "secondary"}
CLASS_NAMES = ("trunk", "primary", "secondary", "minor")
#: hour group of each local hour: night 0-5, morning 6-9, midday 10-15, peak 16-19, evening 20-23.
HOUR_GROUPS = (0,) * 6 + (1,) * 4 + (2,) * 6 + (3,) * 4 + (4,) * 4
HOUR_GROUP_NAMES = ("00-05", "06-09", "10-15", "16-19", "20-23")
#: SUMO options of the fitted model: meso without junction waits, every vehicle at its type's
#: mean speed factor (a trip's time is then its route's length over the edges' speeds).
SUMO_ARGS = ("--meso-junction-control", "false", "--default.speeddev", "0")
#: no factor goes beyond these bounds.
FACTOR_RANGE = (0.2, 3.0)
#: the curb time stays within these seconds.
CURB_RANGE_S = (0.0, 900.0)
#: scale of the robust loss (log duration): errors beyond ~10% count about linearly.
LOSS_SCALE = 0.1


@dataclass
class CellModel:
    """Speed factors: ``base`` per local hour (24), ``factor[cell, hour group]``; ``curb_s``
    seconds added to every trip."""

    base: np.ndarray
    factor: np.ndarray
    hour_group: np.ndarray = field(default_factory=lambda: np.array(HOUR_GROUPS))
    curb_s: float = 0.0

    @classmethod
    def start(cls, base: Sequence[float], cells: int,
              hour_group: Sequence[int] = HOUR_GROUPS) -> CellModel:
        """The hourly ``base`` with every cell at 1 and no curb time."""
        groups = np.asarray(hour_group, int)
        return cls(np.asarray(base, float).copy(), np.ones((cells, groups.max() + 1)), groups)

    def durations(self, times: np.ndarray, hours: np.ndarray) -> np.ndarray:
        """Modelled trip durations (s) from :func:`route_times` ``times`` at local ``hours``."""
        hours = np.asarray(hours, int)
        speed = np.column_stack([self.factor[:, self.hour_group[hours]].T,
                                 np.ones(len(hours))]) * self.base[hours, None]
        return self.curb_s + (times / speed).sum(axis=1)


def class_group(edge_type: str) -> int:
    """Index in :data:`CLASS_NAMES` of an edge type."""
    return CLASS_NAMES.index(CLASS_GROUPS.get(edge_type, "minor"))


def route_times(routes: Sequence[Sequence[int]], edge_cell: np.ndarray, free_s: np.ndarray,
                cells: int) -> np.ndarray:
    """Trips × (cells + 1): the free-flow seconds (``free_s`` per edge) each trip's route
    (edge indices) spends in each cell; the last column holds the edges of no cell (-1)."""
    out = np.zeros((len(routes), cells + 1))
    column = np.where(edge_cell >= 0, edge_cell, cells)
    for i, route in enumerate(routes):
        if len(route):
            idx = np.asarray(route, int)
            np.add.at(out[i], column[idx], free_s[idx])
    return out


def fit_routes(times: np.ndarray, hours: np.ndarray, recorded_s: np.ndarray, *,
               hour_group: Sequence[int] | np.ndarray = HOUR_GROUPS, cell_prior: float = 10.0,
               hour_prior: float = 20.0, curb: bool = True) -> CellModel:
    """The factors and curb time that best explain ``recorded_s`` on the routes' ``times``
    (:func:`route_times`) at local ``hours``: robust least squares in log duration (see the
    module doc); ``curb=False`` keeps the curb time at 0."""
    from scipy.optimize import least_squares

    groups = np.asarray(hour_group, int)
    n_groups, n_cells = groups.max() + 1, times.shape[1] - 1
    hours = np.asarray(hours, int)
    g_of_trip = groups[hours]
    target = np.log(recorded_s)
    trips = np.arange(len(hours))
    in_group = groups[None, :] == np.arange(n_groups)[:, None]  # group x hour
    n_a, n_b = 24, n_cells * n_groups

    def split(p: np.ndarray):
        return p[:n_a], p[n_a:n_a + n_b].reshape(n_cells, n_groups), p[-1]

    def parts(p: np.ndarray):
        a, b, c = split(p)
        log_speed = a[hours, None] + np.column_stack([b[:, g_of_trip].T, np.zeros(len(hours))])
        drive = times * np.exp(-log_speed)  # seconds per cell at the model's speeds
        return a, b, c, drive, c + drive.sum(axis=1)

    def residuals(p: np.ndarray) -> np.ndarray:
        a, b, c, _, pred = parts(p)
        hour_dev = a - (in_group @ a / in_group.sum(axis=1))[groups]
        return np.concatenate([np.log(pred) - target, cell_prior * b.ravel(),
                               hour_prior * hour_dev])

    def jacobian(p: np.ndarray) -> np.ndarray:
        _, _, _, drive, pred = parts(p)
        jac = np.zeros((len(hours) + n_b + n_a, n_a + n_b + 1))
        jac[trips, hours] = -drive.sum(axis=1) / pred
        cols = n_a + np.arange(n_cells)[None, :] * n_groups + g_of_trip[:, None]
        jac[trips[:, None], cols] = -drive[:, :n_cells] / pred[:, None]
        jac[trips, -1] = 1.0 / pred
        jac[len(hours) + np.arange(n_b), n_a + np.arange(n_b)] = cell_prior
        mean = (in_group / in_group.sum(axis=1, keepdims=True))[groups]  # hour x hour
        jac[len(hours) + n_b:, :n_a] = hour_prior * (np.eye(n_a) - mean)
        return jac

    lo, hi = FACTOR_RANGE
    start = np.zeros(n_a + n_b + 1)
    lower = np.r_[np.full(n_a + n_b, math.log(lo)), CURB_RANGE_S[0]]
    upper = np.r_[np.full(n_a + n_b, math.log(hi)), CURB_RANGE_S[1] if curb else 1e-9]
    start[-1] = min(60.0, upper[-1])
    start[:n_a] = np.clip(np.median(np.log(times.sum(axis=1) / recorded_s)), lower[0], upper[0])
    fit = least_squares(residuals, start, jac=jacobian, bounds=(lower, upper), loss="soft_l1",
                        f_scale=LOSS_SCALE, x_scale="jac", tr_solver="lsmr")
    a, b, c = split(fit.x)
    return CellModel(np.exp(a), np.exp(b), groups.copy(), float(c) if curb else 0.0)


def mdape(model_s: np.ndarray, recorded_s: np.ndarray) -> float:
    """Median absolute percentage error (%)."""
    return float(np.median(np.abs(model_s / recorded_s - 1.0)) * 100.0)


# ---------------------------------------------------------------- areas and cells of a network

def zone_areas(zones, bands: int) -> dict[int, int]:
    """Manhattan taxi zones grouped into ``2 × bands`` areas: ``bands`` equal-count bands along
    the island's axis (principal axis of the zone centroids), each split into its west and
    east half. Returns zone id -> area index."""
    import shapely

    ids = zones.borough_ids("Manhattan")
    sub = zones.subset(ids)
    cent = shapely.centroid(sub.geometries)
    xy = np.column_stack([shapely.get_x(cent) * math.cos(math.radians(40.78)),
                          shapely.get_y(cent)])
    xy -= xy.mean(axis=0)
    axis = np.linalg.svd(xy, full_matrices=False)[2]
    along, across = xy @ axis[0], xy @ axis[1]
    if axis[0][1] < 0:  # bands count from the south
        along = -along
    band = np.minimum((np.argsort(np.argsort(along)) * bands) // len(along), bands - 1)
    out = {}
    for b in range(bands):
        sel = np.flatnonzero(band == b)
        east = across[sel] > np.median(across[sel])
        if axis[1][0] < 0:
            east = ~east
        for k, z in zip(sel.tolist(), east.tolist(), strict=True):
            out[int(sub.ids[k])] = 2 * b + int(z)
    return out


@dataclass
class NetworkCells:
    """The cells of a network's edges: edge ids, cell per edge (-1: none), cell names."""

    edge_ids: np.ndarray
    edge_cell: np.ndarray
    names: list[str]
    free_speed: np.ndarray
    length: np.ndarray

    def index(self) -> dict[str, int]:
        """Edge id -> position in :attr:`edge_ids`."""
        return {e: i for i, e in enumerate(self.edge_ids.tolist())}


def network_cells(net_file: Path, edge_area: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  area_names: Sequence[str]) -> NetworkCells:
    """Cells (class group × area) of every drivable edge; ``edge_area(lat, lon)`` gives the
    area index of edge midpoints (-1: in no area, then the edge is in no cell)."""
    from evsumo.network.load import read_net
    from evsumo.travel.sumo_snap import RoadIndex

    net = read_net(net_file, "sumo.net")
    roads = RoadIndex(net)
    ids = roads.edge_ids
    mids = [roads.latlon_at(e, float(length) / 2) for e, length in
            zip(ids.tolist(), roads.edge_length.tolist(), strict=True)]
    lat, lon = np.array([m[0] for m in mids]), np.array([m[1] for m in mids])
    area = np.asarray(edge_area(lat, lon), int)
    klass = np.array([class_group(net.getEdge(e).getType()) for e in ids.tolist()])
    n_areas = len(area_names)
    cell = np.where(area >= 0, klass * n_areas + area, -1)
    names = [f"{k}/{a}" for k in CLASS_NAMES for a in area_names]
    speed = np.array([net.getEdge(e).getSpeed() for e in ids.tolist()])
    return NetworkCells(ids, cell, names, speed, roads.edge_length.astype(float))


# ---------------------------------------------------------------- the fit with SUMO in the loop

@dataclass
class SpatialResult:
    """What the spatial calibration measured and wrote."""

    path: Path
    train_trips: int
    history: pd.DataFrame  # per replay: iteration, MdAPE, median bias, wall, cpu
    best: int
    wall_s: float
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The per-iteration table and what was kept."""
        lines = [f"{self.train_trips:,} training trips; per replay (training split):",
                 self.history.to_string(index=False, float_format=lambda v: f"{v:.1f}"),
                 f"kept iteration {self.best}; "
                 f"wall time {self.wall_s / 60:.1f} min", *self.notes]
        return "\n".join(lines)


def _write(path: Path, name: str, net_file: Path, trips_file: Path, holdout_from: datetime,
           train: int, model: CellModel, cells: NetworkCells, weight: np.ndarray,
           area_zones: dict[int, list[int]], history: pd.DataFrame,
           sumo_args: Sequence[str]) -> None:
    from evsumo.network.build import file_sha256

    def arr(values, fmt: str = "{:.4f}") -> str:
        return "[" + ", ".join(fmt.format(v) for v in values) + "]"

    keep = cells.edge_cell >= 0
    lines = [
        "# Speed factors per local hour and per cell (road class x area) and hour group, fitted",
        "# by `evsumo net calibrate-spatial` to recorded TLC durations (training split only).",
        "# Edge speed at local hour h = network speed x base_factor[h] x factor[cell][group[h]];",
        "# every trip leg ends with curb_s seconds at the drop-off; SUMO runs with sumo_args.",
        f'network = "{name}"',
        f'net_file = "{net_file.name}"',
        f'net_sha256 = "{file_sha256(net_file)}"',
        f'trips = "{trips_file.name}"',
        f'train = "pick-ups before {holdout_from:%Y-%m-%d %H:%M} ({train} trips)"',
        f'created = "{datetime.now().isoformat(timespec="seconds")}"',
        f"hour_group = {arr(model.hour_group, '{:d}')}",
        f"hour_group_names = [{', '.join(repr(n) for n in HOUR_GROUP_NAMES)}]".replace("'", '"'),
        f"base_factor = {arr(model.base)}",
        f"curb_s = {model.curb_s:.1f}",
        "sumo_args = [" + ", ".join(f'"{a}"' for a in sumo_args) + "]",
        "",
        "[fit]  # per replay of the training trips",
        *(f"{col} = {arr(history[col], '{:g}')}" for col in history.columns),
        "",
        "[areas]  # area index -> Manhattan taxi zone ids",
        *(f'"{a}" = {arr(z, "{:d}")}' for a, z in sorted(area_zones.items())),
        "",
        "[cells]  # factor: one row per cell, one value per hour group; weight: training "
        "trips whose route crosses the cell",
        f"name = [{', '.join(chr(34) + n + chr(34) for n in cells.names)}]",
        "factor = [" + ", ".join(arr(row) for row in model.factor) + "]",
        "weight = [" + ", ".join(arr(row, "{:.2f}") for row in weight) + "]",
        "",
        "[edges]",
        "id = [" + ", ".join(f'"{e}"' for e in cells.edge_ids[keep].tolist()) + "]",
        f"cell = {arr(cells.edge_cell[keep], '{:d}')}",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def edge_speed_factors(model: CellModel, cells: NetworkCells,
                       sumo_args: Sequence[str] = SUMO_ARGS):
    """The :class:`~evsumo.travel.sumo_speed.EdgeSpeedFactors` of ``model`` on ``cells``."""
    from evsumo.travel.sumo_speed import EdgeSpeedFactors

    edge_cell = {e: int(c) for e, c in zip(cells.edge_ids.tolist(), cells.edge_cell.tolist(),
                                           strict=True) if c >= 0}
    return EdgeSpeedFactors(edge_cell, model.base.tolist(), model.factor.tolist(),
                            model.hour_group.tolist(), sumo_args=sumo_args,
                            curb_s=model.curb_s)


def calibrate_spatial(name: str, trips: str | Path, *, holdout_from: datetime | None = None,
                      iterations: int = 3, bands: int = 8, cell_prior: float = 10.0,
                      hour_prior: float = 20.0, keep: str = "best", root: Path | None = None,
                      seed: int = 1, curb: bool = True, sumo_args: Sequence[str] = SUMO_ARGS,
                      data_dir: Path | None = None, net_file: Path | None = None,
                      log: Callable[[str], None] | None = None) -> SpatialResult:
    """Fit ``networks/NAME/traffic_spatial.toml`` on the training split of ``trips`` (the
    pick-ups before ``holdout_from``, default: all but the sample's last week). ``keep``:
    ``best`` writes the replayed model with the lowest training MdAPE, ``last`` the last
    one; ``curb=False`` fits no curb time; ``sumo_args``: SUMO options of the replays and the
    profile (the model assumes :data:`SUMO_ARGS`; others are for measuring levers)."""
    from evsumo.calibration.records import last_week, load_records, split_by_date
    from evsumo.calibration.replay import replay_trips
    from evsumo.demand.zones import TaxiZones
    from evsumo.network.build import resolve_net
    from evsumo.network.traffic import spatial_path
    from evsumo.travel.teleport import TeleportTravel

    started = time.perf_counter()
    say = log or (lambda _msg: None)
    if iterations < 1 or bands < 1 or cell_prior < 0 or hour_prior < 0:
        raise EvsumoError("need iterations >= 1, bands >= 1 and priors >= 0")
    if keep not in ("best", "last"):
        raise EvsumoError(f"keep must be 'best' or 'last', got {keep!r}")
    if data_dir is None and os.environ.get("EVSUMO_DATA"):
        data_dir = Path(os.environ["EVSUMO_DATA"])
    if data_dir is None:
        raise EvsumoError("the spatial calibration needs the TLC taxi zones: set EVSUMO_DATA")
    trips_file = Path(trips)
    if not trips_file.is_absolute() and not trips_file.exists():
        trips_file = data_dir / trips_file
    if not trips_file.is_file():
        raise EvsumoError(f"TLC trip sample not found: {trips}")
    net = Path(net_file) if net_file is not None else resolve_net(name, data_dir, root)
    zones_dir = data_dir / "tlc" / "taxi_zones"
    records = load_records(trips_file, zones_dir, seed=seed)
    holdout_from = holdout_from or last_week(records)
    train, _ = split_by_date(records, holdout_from)
    del records  # the held-out rows go no further
    say(f"{len(train):,} training trips (pick-ups before {holdout_from:%Y-%m-%d %H:%M})")
    zones = TaxiZones.load(zones_dir)
    area_of_zone = zone_areas(zones, bands)
    n_areas = max(area_of_zone.values()) + 1

    def edge_area(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        zone = zones.label(lat, lon)
        return np.array([area_of_zone.get(int(z), -1) for z in zone.tolist()])

    cells = network_cells(net, edge_area, [f"area{a:02d}" for a in range(n_areas)])
    say(f"{len(cells.names)} cells ({len(CLASS_NAMES)} road classes x {n_areas} areas) x "
        f"{len(HOUR_GROUP_NAMES)} hour groups over {(cells.edge_cell >= 0).sum():,} edges")
    model = CellModel.start([1.0] * 24, len(cells.names))
    estimator = TeleportTravel("haversine", 1.38, 11.21)
    index = cells.index()
    free_s = cells.length / cells.free_speed
    hours = train["hour"].to_numpy(int)
    recorded = train["trip_duration_s"].to_numpy(float)
    rows, models, weight = [], [], np.zeros_like(model.factor)
    for it in range(iterations + 1):
        replay = replay_trips(net, train, estimator, seed=seed, log=say,
                              speed_factor=edge_speed_factors(model, cells, sumo_args))
        res = replay.trips
        ok = res["ok"].to_numpy() & (res["sim_s"].to_numpy() > 0)
        sim = res["sim_s"].to_numpy(float)
        rows.append({"iteration": it, "trips": int(ok.sum()),
                     "mdape_pct": mdape(sim[ok], recorded[ok]),
                     "median_bias_pct": float(np.median(sim[ok] / recorded[ok] - 1) * 100),
                     "curb_s": model.curb_s, "wall_s": replay.wall_s, "cpu_s": replay.cpu_s})
        models.append(model)
        say(f"  [{time.perf_counter() - started:5.0f} s] replay {it}/{iterations}: "
            f"MdAPE {rows[-1]['mdape_pct']:.1f}%, median bias "
            f"{rows[-1]['median_bias_pct']:+.1f}% ({replay.wall_s:.0f} s wall, "
            f"{replay.cpu_s:.0f} s CPU)")
        if it == iterations:
            break
        routes = [[index[e] for e in edges if e in index]
                  for edges in res["edges"].to_numpy()[ok]]
        times = route_times(routes, cells.edge_cell, free_s, len(cells.names))
        # what SUMO adds to the edges' free-flow times on each route (meso's step grid, the
        # first and last edges' partial lengths) scales that route's times
        driven = sim[ok] - model.curb_s
        times *= (driven / (model.durations(times, hours[ok]) - model.curb_s))[:, None]
        model = fit_routes(times, hours[ok], recorded[ok], hour_group=model.hour_group,
                           cell_prior=cell_prior, hour_prior=hour_prior, curb=curb)
        fitted = model.durations(times, hours[ok])
        say(f"    fit on these routes: MdAPE {mdape(fitted, recorded[ok]):.1f}%, curb time "
            f"{model.curb_s:.0f} s, hourly factor {model.base.min():.2f}-"
            f"{model.base.max():.2f}, cell factor {model.factor.min():.2f}-"
            f"{model.factor.max():.2f}")
        groups = model.hour_group[hours[ok]]
        weight = np.stack([(times[groups == g, :-1] > 0).sum(axis=0)
                           for g in range(model.factor.shape[1])], axis=1).astype(float)
    history = pd.DataFrame(rows)
    best = int(history["mdape_pct"].idxmin()) if keep == "best" else iterations
    path = spatial_path(name, root)
    area_zones: dict[int, list[int]] = {}
    for z, a in sorted(area_of_zone.items()):
        area_zones.setdefault(a, []).append(z)
    _write(path, name, net, trips_file, holdout_from, len(train), models[best], cells, weight,
           area_zones, history, sumo_args)
    return SpatialResult(path, len(train), history, best, time.perf_counter() - started)
