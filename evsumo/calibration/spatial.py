"""Spatial traffic calibration: a speed factor per road class × area × hour group, fitted with
SUMO in the loop to recorded TLC trip durations.

The model (:class:`CellModel`): edge *e* at local hour *h* drives at its network speed ×
``base[h]`` × ``factor[cell(e), group(h)]``, where a cell is a road-class group
(:data:`CLASS_GROUPS`: trunk, primary, secondary, minor) in an area (groups of Manhattan taxi
zones, :func:`zone_areas`), and the hour groups are :data:`HOUR_GROUPS`.
:class:`~evsumo.travel.sumo_speed.EdgeSpeedFactors` applies it through ``edge.setMaxSpeed``.

The fit (:func:`calibrate_spatial`), on the **training** rows only
(:mod:`evsumo.calibration.records`; the held-out rows are never loaded into it):

1. start from the hourly profile's factors (``traffic.toml``; 1 without one), cells at 1;
2. replay the training trips in SUMO (:mod:`evsumo.calibration.replay`); each trip's
   log(recorded / simulated duration), clipped to ±ln 4, is its error;
3. hours: ``base[h]`` moves by the hour's mean error, shrunk towards its hour group's mean
   (``hour_prior`` trips' weight) — this alone turns the speed calibration into a duration one;
4. cells (:func:`update`): the trip's error left after its hour's mean is attributed to the
   cells its route crossed by **time share** (edge length / current edge speed); a cell's log
   factor moves by the share-weighted mean of those residuals, and the new level is shrunk
   towards 0 (= the hour's factor) by ``W / (W + cell_prior)``, ``W`` = the cell's summed
   time share (trips' weight), so a sparse cell stays near its hour's factor however many
   rounds run; steps are divided by the duration-factor elasticity (:data:`ELASTICITY`:
   junction waits do not scale with speed);
5. repeat for ``iterations`` replays; the model with the lowest training MdAPE (or the last,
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
#: d ln(duration) / d ln(1 / speed factor) of meso trips (speed ~ factor^0.65, docs/sumo.md §6).
ELASTICITY = 0.65
#: errors beyond a factor of 4 either way count as that (10-second "trips" in the records).
MAX_LOG_ERROR = math.log(4.0)
#: no factor goes beyond these bounds.
FACTOR_RANGE = (0.2, 3.0)


@dataclass
class CellModel:
    """Speed factors: ``base`` per local hour (24), ``factor[cell, hour group]``."""

    base: np.ndarray
    factor: np.ndarray
    hour_group: np.ndarray = field(default_factory=lambda: np.array(HOUR_GROUPS))

    @classmethod
    def start(cls, base: Sequence[float], cells: int,
              hour_group: Sequence[int] = HOUR_GROUPS) -> CellModel:
        """The hourly ``base`` with every cell at 1."""
        groups = np.asarray(hour_group, int)
        return cls(np.asarray(base, float).copy(), np.ones((cells, groups.max() + 1)), groups)

    def edge_factor(self, cells: np.ndarray, hours: np.ndarray) -> np.ndarray:
        """Total factor of edges in ``cells`` (-1: none) at local ``hours`` (same shape)."""
        cell_f = np.where(cells >= 0, self.factor[np.maximum(cells, 0),
                                                  self.hour_group[hours]], 1.0)
        return self.base[hours] * cell_f


def class_group(edge_type: str) -> int:
    """Index in :data:`CLASS_NAMES` of an edge type."""
    return CLASS_NAMES.index(CLASS_GROUPS.get(edge_type, "minor"))


def time_shares(routes: Sequence[Sequence[int]], edge_cell: np.ndarray, edge_time: np.ndarray,
                rows: Sequence[int], cells: int) -> np.ndarray:
    """Trips × cells: the share of each trip's route time spent in each cell.

    ``routes`` are edge indices; trip *i*'s edges take ``edge_time[rows[i]]`` (one row of edge
    times per local hour, say); edges with cell -1 count for no cell.
    """
    out = np.zeros((len(routes), cells))
    for i, route in enumerate(routes):
        if not len(route):
            continue
        idx = np.asarray(route, int)
        t = edge_time[rows[i]][idx]
        total = t.sum()
        if total <= 0:
            continue
        c = edge_cell[idx]
        keep = c >= 0
        np.add.at(out[i], c[keep], t[keep] / total)
    return out


def trip_errors(recorded_s: np.ndarray, simulated_s: np.ndarray) -> np.ndarray:
    """log(recorded / simulated), clipped to ±:data:`MAX_LOG_ERROR`."""
    return np.clip(np.log(recorded_s / simulated_s), -MAX_LOG_ERROR, MAX_LOG_ERROR)


def update(model: CellModel, shares: np.ndarray, hours: np.ndarray, errors: np.ndarray, *,
           cell_prior: float = 10.0, hour_prior: float = 20.0,
           elasticity: float = ELASTICITY) -> CellModel:
    """One multiplicative step of the hourly and cell factors from the trips' ``errors``
    (log recorded / simulated), with shrinkage (see module doc). Returns a new model."""
    hours = np.asarray(hours, int)
    groups = model.hour_group[hours]
    n_groups = model.factor.shape[1]
    group_mean = np.zeros(n_groups)
    for g in range(n_groups):
        sel = groups == g
        group_mean[g] = errors[sel].mean() if sel.any() else 0.0
    hour_mean = np.zeros(24)
    for h in range(24):
        sel = hours == h
        g = model.hour_group[h]
        weight = sel.sum() + hour_prior
        hour_mean[h] = ((errors[sel].sum() + hour_prior * group_mean[g]) / weight
                        if weight > 0 else 0.0)
    residual = errors - hour_mean[hours]
    lo, hi = FACTOR_RANGE
    base = np.clip(model.base * np.exp(-hour_mean / elasticity), lo, hi)
    factor = model.factor.copy()
    for g in range(n_groups):
        sel = groups == g
        weight = shares[sel].sum(axis=0)
        total = (shares[sel] * residual[sel, None]).sum(axis=0)
        raw = np.divide(total, weight, out=np.zeros_like(total), where=weight > 0)
        level = np.log(factor[:, g]) - raw / elasticity
        keep = np.divide(weight, weight + cell_prior, out=np.zeros_like(weight),
                         where=weight + cell_prior > 0)
        factor[:, g] = np.exp(keep * level)  # the level, not the step, is shrunk
    return CellModel(base, np.clip(factor, lo, hi), model.hour_group.copy())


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
           area_zones: dict[int, list[int]], history: pd.DataFrame) -> None:
    from evsumo.network.build import file_sha256

    def arr(values, fmt: str = "{:.4f}") -> str:
        return "[" + ", ".join(fmt.format(v) for v in values) + "]"

    keep = cells.edge_cell >= 0
    lines = [
        "# Speed factors per local hour and per cell (road class x area) and hour group, fitted",
        "# by `evsumo net calibrate-spatial` to recorded TLC durations (training split only).",
        "# Edge speed at local hour h = network speed x base_factor[h] x factor[cell][group[h]].",
        f'network = "{name}"',
        f'net_file = "{net_file.name}"',
        f'net_sha256 = "{file_sha256(net_file)}"',
        f'trips = "{trips_file.name}"',
        f'train = "pick-ups before {holdout_from:%Y-%m-%d %H:%M} ({train} trips)"',
        f'created = "{datetime.now().isoformat(timespec="seconds")}"',
        f"hour_group = {arr(model.hour_group, '{:d}')}",
        f"hour_group_names = [{', '.join(repr(n) for n in HOUR_GROUP_NAMES)}]".replace("'", '"'),
        f"base_factor = {arr(model.base)}",
        "",
        "[fit]  # per replay of the training trips",
        *(f"{col} = {arr(history[col], '{:g}')}" for col in history.columns),
        "",
        "[areas]  # area index -> Manhattan taxi zone ids",
        *(f'"{a}" = {arr(z, "{:d}")}' for a, z in sorted(area_zones.items())),
        "",
        "[cells]  # factor: one row per cell, one value per hour group; weight: training "
        "trips' time share",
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


def edge_speed_factors(model: CellModel, cells: NetworkCells):
    """The :class:`~evsumo.travel.sumo_speed.EdgeSpeedFactors` of ``model`` on ``cells``."""
    from evsumo.travel.sumo_speed import EdgeSpeedFactors

    edge_cell = {e: int(c) for e, c in zip(cells.edge_ids.tolist(), cells.edge_cell.tolist(),
                                           strict=True) if c >= 0}
    return EdgeSpeedFactors(edge_cell, model.base.tolist(), model.factor.tolist(),
                            model.hour_group.tolist())


def calibrate_spatial(name: str, trips: str | Path, *, holdout_from: datetime | None = None,
                      iterations: int = 5, bands: int = 8, cell_prior: float = 10.0,
                      hour_prior: float = 20.0, keep: str = "best", root: Path | None = None,
                      seed: int = 1,
                      data_dir: Path | None = None, net_file: Path | None = None,
                      log: Callable[[str], None] | None = None) -> SpatialResult:
    """Fit ``networks/NAME/traffic_spatial.toml`` on the training split of ``trips`` (the
    pick-ups before ``holdout_from``, default: all but the sample's last week). ``keep``:
    ``best`` writes the round with the lowest training MdAPE (round 0, the start, when no
    update helps), ``last`` the last round's model."""
    from evsumo.calibration.records import last_week, load_records, split_by_date
    from evsumo.calibration.replay import replay_trips
    from evsumo.demand.zones import TaxiZones
    from evsumo.network.build import resolve_net
    from evsumo.network.traffic import load_profile, spatial_path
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
    hourly = load_profile(name, net, root) if net_file is None else None
    base = hourly.speed_factor if hourly is not None else [1.0] * 24
    say("start: " + (f"hourly factors of {hourly.path}" if hourly else "factor 1 every hour"))
    model = CellModel.start(base, len(cells.names))
    estimator = TeleportTravel("haversine", 1.38, 11.21)
    index = cells.index()
    hours = train["hour"].to_numpy(int)
    recorded = train["trip_duration_s"].to_numpy(float)
    rows, models, weight = [], [], np.zeros_like(model.factor)
    for it in range(iterations + 1):
        replay = replay_trips(net, train, estimator, seed=seed, log=say,
                              speed_factor=edge_speed_factors(model, cells))
        res = replay.trips
        ok = res["ok"].to_numpy() & (res["sim_s"].to_numpy() > 0)
        sim = res["sim_s"].to_numpy(float)
        err = trip_errors(recorded[ok], sim[ok])
        rows.append({"iteration": it, "trips": int(ok.sum()),
                     "mdape_pct": mdape(sim[ok], recorded[ok]),
                     "median_bias_pct": float(np.median(sim[ok] / recorded[ok] - 1) * 100),
                     "wall_s": replay.wall_s, "cpu_s": replay.cpu_s})
        models.append(model)
        say(f"  [{time.perf_counter() - started:5.0f} s] replay {it}/{iterations}: "
            f"MdAPE {rows[-1]['mdape_pct']:.1f}%, median bias "
            f"{rows[-1]['median_bias_pct']:+.1f}% ({replay.wall_s:.0f} s wall, "
            f"{replay.cpu_s:.0f} s CPU)")
        if it == iterations:
            break
        routes = [[index[e] for e in edges if e in index]
                  for edges in res["edges"].to_numpy()[ok]]
        edge_time = cells.length / (cells.free_speed * model.edge_factor(
            np.broadcast_to(cells.edge_cell, (24, cells.edge_cell.size)),
            np.arange(24)[:, None].repeat(cells.edge_cell.size, axis=1)))
        shares = time_shares(routes, cells.edge_cell, edge_time, hours[ok], len(cells.names))
        groups = model.hour_group[hours[ok]]
        weight = np.stack([shares[groups == g].sum(axis=0)
                           for g in range(model.factor.shape[1])], axis=1)
        model = update(model, shares, hours[ok], err, cell_prior=cell_prior,
                       hour_prior=hour_prior)
    history = pd.DataFrame(rows)
    best = int(history["mdape_pct"].idxmin()) if keep == "best" else iterations
    path = spatial_path(name, root)
    area_zones: dict[int, list[int]] = {}
    for z, a in sorted(area_of_zone.items()):
        area_zones.setdefault(a, []).append(z)
    _write(path, name, net, trips_file, holdout_from, len(train), models[best], cells, weight,
           area_zones, history)
    return SpatialResult(path, len(train), history, best, time.perf_counter() - started)
