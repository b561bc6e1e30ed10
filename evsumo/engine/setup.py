"""Everything a run needs before time starts: seeds, demand, sites, fleet, policies."""

from __future__ import annotations

from dataclasses import fields
from typing import NamedTuple

import numpy as np
import pandas as pd

from evsumo.demand.schema import REQUIRED
from evsumo.domain.fleet import Chargers, Fleet
from evsumo.engine.simulation import Demand, Policies
from evsumo.errors import EvsumoError
from evsumo.geo import to_local_xy_mi
from evsumo.policies import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS
from evsumo.policies.config import ChargingConfig, MatchingConfig
from evsumo.policies.protocols import AvailableSet, ChargerChoice, Selector, Threshold
from evsumo.region import check_coordinates, check_in_region
from evsumo.scenario.model import MAX_POSTS, Scenario
from evsumo.travel.base import TravelModel

RNG_STREAMS = ("demand", "fleet", "chargers", "matching", "travel")


class Stations(NamedTuple):
    """Charging-station sites (degrees) and their posts."""

    lat: np.ndarray
    lon: np.ndarray
    posts: np.ndarray


class Cars(NamedTuple):
    """Car positions (degrees) and initial SoC (None: drawn from ``fleet``'s range)."""

    lat: np.ndarray
    lon: np.ndarray
    soc: np.ndarray | None = None


def rng_streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per concern, spawned from the scenario seed."""
    children = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(RNG_STREAMS, children, strict=True)}


def _points_file(path, what: str) -> pd.DataFrame:
    """A site table (lat, lon and optional columns), with valid finite coordinates."""
    try:
        table = pd.read_parquet(path) if str(path).endswith(".parquet") else pd.read_csv(path)
    except FileNotFoundError:
        raise EvsumoError(f"{what} {path}: file not found") from None
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad user file
        raise EvsumoError(f"{what} {path}: cannot read ({exc})") from None
    if not {"lat", "lon"} <= set(table.columns) or table.empty:
        raise EvsumoError(f"{what} {path}: needs non-empty lat and lon columns")
    try:
        lat, lon = (pd.to_numeric(table[c], errors="raise").to_numpy(float) for c in ("lat", "lon"))
    except (TypeError, ValueError) as exc:
        raise EvsumoError(f"{what} {path}: lat/lon are not numeric ({exc})") from None
    check_coordinates({"": (lat, lon)}, f"{what} {path}")
    return table.assign(lat=lat, lon=lon)


def _posts(table: pd.DataFrame, path) -> np.ndarray:
    """The ``posts`` column of a charger file: whole numbers in [1, MAX_POSTS]."""
    values = pd.to_numeric(table["posts"], errors="coerce").to_numpy(float)
    bad = ~((values >= 1) & (values <= MAX_POSTS) & (np.mod(values, 1) == 0))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise EvsumoError(f"chargers.file {path}: posts must be whole numbers in [1, {MAX_POSTS}] "
                          f"({int(bad.sum())} row(s) not; first: row {row}, "
                          f"{table['posts'].iloc[row]!r})")
    return values.astype(int)


def _bounds(scenario: Scenario, trips: pd.DataFrame):
    if scenario.demand.source == "synthetic":
        return scenario.demand.bounds
    return (trips.pickup_lat.min(), trips.pickup_lat.max(),
            trips.pickup_lon.min(), trips.pickup_lon.max())


def uniform_near_pickups(count: int, trips: pd.DataFrame, max_mi: float,
                         rng: np.random.Generator, travel: TravelModel
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` of the travel model's random points over the pickups' bounding box, each kept
    only if some pickup is within ``max_mi`` straight-line Manhattan miles (points drawn in
    batches until enough)."""
    from scipy.spatial import cKDTree

    plat, plon = trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy()
    bounds = (plat.min(), plat.max(), plon.min(), plon.max())
    lat_ref = float(np.mean(plat))
    tree = cKDTree(to_local_xy_mi(plat, plon, lat_ref))
    lat, lon = np.empty(0), np.empty(0)
    for _ in range(1000):
        la, lo = travel.random_points(max(count, 256), bounds, rng)
        dist, _ = tree.query(to_local_xy_mi(la, lo, lat_ref), k=1, p=1,
                             distance_upper_bound=max_mi * (1 + 1e-9))
        keep = np.isfinite(dist)
        lat, lon = np.concatenate([lat, la[keep]]), np.concatenate([lon, lo[keep]])
        if len(lat) >= count:
            return lat[:count], lon[:count]
    raise EvsumoError("chargers: uniform_near_pickups found too few sites near the pickups "
                      "(raise chargers.near_pickup_min)")


def charger_sites(scenario: Scenario, trips: pd.DataFrame, rng: np.random.Generator,
                  travel: TravelModel) -> Stations:
    """Station sites and posts: random pickups in a percentile window, uniform (the travel
    model's random points in the bounds or near a pickup), or a file."""
    c = scenario.chargers
    if c.placement == "file":
        path = scenario.resolve(c.file)
        table = _points_file(path, "chargers.file")
        posts = _posts(table, path) if "posts" in table else np.full(len(table), c.posts)
        return Stations(table["lat"].to_numpy(float), table["lon"].to_numpy(float), posts)
    if c.placement == "uniform":
        lat, lon = travel.random_points(c.count, _bounds(scenario, trips), rng)
        return Stations(lat, lon, np.full(c.count, c.posts))
    if c.placement == "uniform_near_pickups":
        max_mi = c.near_pickup_min / 60.0 * scenario.travel.speed_mph
        lat, lon = uniform_near_pickups(c.count, trips, max_mi, rng, travel)
        return Stations(lat, lon, np.full(c.count, c.posts))
    lo, hi = c.percentile_bounds
    lat, lon = trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy()
    la, lb = np.percentile(lat, [lo, hi])
    oa, ob = np.percentile(lon, [lo, hi])
    pool = np.flatnonzero((lat >= la) & (lat <= lb) & (lon >= oa) & (lon <= ob))
    if pool.size == 0:
        raise EvsumoError("chargers: no pickup point inside chargers.percentile_bounds")
    pick = rng.choice(pool, size=c.count, replace=c.count > pool.size)
    return Stations(lat[pick], lon[pick], np.full(c.count, c.posts))


def car_positions(scenario: Scenario, size: int, trips: pd.DataFrame, rng: np.random.Generator,
                  travel: TravelModel) -> Cars:
    """Initial car positions: random pickup points, the travel model's random points in the
    bounds, or from a file; and the initial SoC when the file has a ``soc`` column (else None:
    :func:`build_fleet` draws it)."""
    f = scenario.fleet
    if f.placement == "file":
        table = _points_file(scenario.resolve(f.placement_file), "fleet.placement_file")
        if len(table) < size:
            raise EvsumoError(f"fleet.placement_file {f.placement_file}: {len(table)} rows for "
                              f"{size} cars")
        soc = None
        if "soc" in table:
            soc = table["soc"].to_numpy(float)[:size]
            if not ((soc >= 0) & (soc <= 1)).all():
                raise EvsumoError(f"fleet placement file {f.placement_file}: soc outside [0, 1]")
        return Cars(table["lat"].to_numpy(float)[:size], table["lon"].to_numpy(float)[:size], soc)
    if f.placement == "uniform":
        return Cars(*travel.random_points(size, _bounds(scenario, trips), rng))
    pick = rng.integers(0, len(trips), size)
    return Cars(trips.pickup_lat.to_numpy()[pick], trips.pickup_lon.to_numpy()[pick])


def site_label(scenario: Scenario, kind: str) -> str:
    """How messages name stations (``kind="chargers"``) or car positions (``"fleet"``)."""
    if kind == "chargers":
        c = scenario.chargers
        return f"chargers.file {scenario.resolve(c.file)}" if c.placement == "file" else \
            f"chargers (placement {c.placement!r})"
    f = scenario.fleet
    return f"fleet.placement_file {scenario.resolve(f.placement_file)}" \
        if f.placement == "file" else f"fleet placement ({f.placement!r})"


def snap_trips(trips: pd.DataFrame, travel: TravelModel,
               source: str = "trip table") -> tuple[pd.DataFrame, int]:
    """Move trip ends onto the travel model's space; drop (and count) those off the network.

    Trip ends outside the model's region are an error naming ``source``, not dropped.
    """
    if travel.region is not None:
        check_in_region({"pickup": (trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy()),
                         "dropoff": (trips.dropoff_lat.to_numpy(), trips.dropoff_lon.to_numpy())},
                        travel.region, source)
    pick = travel.snap(trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy())
    drop = travel.snap(trips.dropoff_lat.to_numpy(), trips.dropoff_lon.to_numpy())
    ok = pick.ok & drop.ok
    out = trips.copy()
    out["pickup_lat"], out["pickup_lon"] = pick.lat, pick.lon
    out["dropoff_lat"], out["dropoff_lon"] = drop.lat, drop.lon
    return out[ok].reset_index(drop=True), int((~ok).sum())


def snap_sites(lat, lon, travel: TravelModel, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Snap stations or car positions; a site outside the model's region or off the network
    is an error, not a silent move."""
    if travel.region is not None:
        check_in_region({"": (np.asarray(lat, float), np.asarray(lon, float))}, travel.region,
                        what)
    snapped = travel.snap(lat, lon)
    if not snapped.ok.all():
        bad = int(np.flatnonzero(~snapped.ok)[0])
        raise EvsumoError(f"{what}: {int((~snapped.ok).sum())} site(s) off the road network "
                          f"(first at {lat[bad]:.5f}, {lon[bad]:.5f})")
    return snapped.lat, snapped.lon


def recorded_legs(trips: pd.DataFrame) -> tuple[np.ndarray, np.ndarray] | None:
    """``travel.trip_legs = "recorded"``: the trips' recorded miles and duration truncated to
    whole minutes (NaN where a trip lacks either), or None when the table has no records."""
    if not {"trip_distance_mi", "trip_duration_s"} <= set(trips.columns):
        return None
    miles = trips["trip_distance_mi"].to_numpy(float)
    seconds = np.floor(trips["trip_duration_s"].to_numpy(float) / 60.0) * 60.0
    missing = ~(np.isfinite(miles) & np.isfinite(seconds) & (miles >= 0) & (seconds >= 0))
    return np.where(missing, np.nan, miles), np.where(missing, np.nan, seconds)


def demand_arrays(trips: pd.DataFrame, travel: TravelModel, chargers: Chargers,
                  reserve: str = "nearest_charger", reserve_factor: float = 1.0,
                  trip_legs: str = "model") -> Demand:
    """The trip table as engine arrays, with the trip miles (the travel model's estimate, or
    the recorded miles with ``trip_legs = "recorded"``) and the energy reserve in miles
    (``reserve_factor`` × the miles to the station nearest the drop-off, or none)."""
    cols = {c: trips[c].to_numpy(float) for c in REQUIRED}
    trip_mi, _ = travel.estimate(cols["pickup_lat"], cols["pickup_lon"],
                                 cols["dropoff_lat"], cols["dropoff_lon"])
    trip_mi = np.asarray(trip_mi, float)
    if reserve == "none":
        reserve_mi = np.zeros(len(trips))
    else:
        idx = chargers.nearest(cols["dropoff_lat"], cols["dropoff_lon"], k=1)[0][:, 0]
        reserve_mi, _ = travel.estimate(cols["dropoff_lat"], cols["dropoff_lon"],
                                        chargers.lat[idx], chargers.lon[idx])
    reserve_mi = np.asarray(reserve_mi, float)
    if reserve_factor != 1.0:
        reserve_mi = reserve_mi * reserve_factor
    recorded = recorded_legs(trips) if trip_legs == "recorded" else None
    if recorded is not None:
        trip_mi = np.where(np.isfinite(recorded[0]), recorded[0], trip_mi)
    return Demand(cols["request_time_s"], cols["pickup_lat"], cols["pickup_lon"],
                  cols["dropoff_lat"], cols["dropoff_lon"], trip_mi, reserve_mi,
                  *(recorded or (None, None)))


def fleet_size(scenario: Scenario, trips: pd.DataFrame, travel: TravelModel) -> int:
    """``fleet.size``, or the peak number of concurrent trips (recorded durations when the
    demand has them, else the travel model's estimates) with ``fleet.size_from_demand``."""
    if not scenario.fleet.size_from_demand:
        return scenario.fleet.size
    from evsumo.demand.tlc_synth import peak_concurrent_trips

    if "trip_duration_s" not in trips.columns:
        _, seconds = travel.estimate(trips.pickup_lat.to_numpy(), trips.pickup_lon.to_numpy(),
                                     trips.dropoff_lat.to_numpy(), trips.dropoff_lon.to_numpy())
        trips = trips.assign(trip_duration_s=seconds)
    return max(1, peak_concurrent_trips(trips))


def build_fleet(scenario: Scenario, lat, lon, rng: np.random.Generator,
                soc: np.ndarray | None = None) -> Fleet:
    """Cars at their positions with the given SoC (the placement file's), else SoC drawn
    uniformly from the initial range."""
    f = scenario.fleet
    if soc is None:
        soc = rng.uniform(f.initial_soc_min, f.initial_soc_max, len(lat))
    return Fleet(lat, lon, soc, f.battery_kwh, f.consumption_wh_per_mi / 1000.0, f.charge_rate_kw)


def matching_config(scenario: Scenario) -> MatchingConfig:
    """What the matching policies are given: their keys of the ``[matching]`` section."""
    m = scenario.matching
    return MatchingConfig(**{f.name: getattr(m, f.name) for f in fields(MatchingConfig)})


def charging_config(scenario: Scenario) -> ChargingConfig:
    """What the charging policies are given: their ``[charging]`` keys and the run's start."""
    c = scenario.charging
    return ChargingConfig(**{f.name: getattr(c, f.name) for f in fields(ChargingConfig)
                             if f.name != "start"}, start=scenario.start)


def build_policies(scenario: Scenario, rng: np.random.Generator) -> Policies:
    """Instantiate the registered policies the scenario names, each as ``factory(cfg, rng)``;
    one that does not implement its kind's protocol is an error naming it."""
    m, c = scenario.matching, scenario.charging
    match_cfg, charge_cfg = matching_config(scenario), charging_config(scenario)
    policies = Policies(
        available=AVAILABLE_SETS.get(m.available)(match_cfg, rng),
        selector=SELECTORS.get(m.policy)(match_cfg, rng),
        threshold=THRESHOLDS.get(c.threshold)(charge_cfg, rng),
        charger_choice=CHARGER_CHOICES.get(c.charger_choice)(charge_cfg, rng),
    )
    for policy, protocol, registry, name in [
            (policies.available, AvailableSet, AVAILABLE_SETS, m.available),
            (policies.selector, Selector, SELECTORS, m.policy),
            (policies.threshold, Threshold, THRESHOLDS, c.threshold),
            (policies.charger_choice, ChargerChoice, CHARGER_CHOICES, c.charger_choice)]:
        if not isinstance(policy, protocol):
            raise EvsumoError(f"{registry.kind} {name!r} does not implement the "
                              f"{protocol.__name__} protocol (evsumo.policies.protocols; subclass "
                              f"it to inherit the optional hooks)")
    return policies
