"""TLC-calibrated synthetic demand: learn from a TLC sample, generate any volume and span.

A :class:`DemandModel` holds what a sample of real trips tells about a day of demand:

* zone-to-zone weights of each clock hour: the hour's OD counts plus additive (Dirichlet)
  pseudo-counts spread in proportion to the product of the sample's smoothed origin and
  destination shares, so that every pair of zones stays possible while the observed pattern
  dominates (``smoothing`` is the prior's share of the mass); per hour because the mix of trip
  lengths changes through the day, which sets the peak of concurrent trips;
* arrival shares by hour of day for weekdays and for weekends, and the weekend/weekday ratio of
  daily volume (per calendar day of each type in the sample's span);
* trip lengths: the slope ``k`` of recorded on straight-line (Haversine) distance, and for
  bands of straight distance the sample's trips as donors: a generated trip takes a donor of its
  band, its recorded distance is ``k * straight + (donor's recorded - k * donor's straight)``
  (the donor's detour) and its duration follows from the donor's speed (with the hour-of-day
  speed factor taken out and the generated trip's hour put back), so that distance and duration
  stay consistent with each other and with the points. Trips slower than
  ``MIN_DONOR_SPEED_MPH`` are no donors (a broken distance record).

:meth:`DemandModel.generate` draws a non-homogeneous Poisson process with a piecewise-constant
hourly rate scaled to a target mean daily volume, picks each trip's zones from its hour's OD
weights, a uniform point inside each zone, and a recorded distance and duration from a donor.
:func:`resample_days` redraws the sample's own trips onto days, the reference a generated day's
peak of concurrent trips is checked against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.demand.calibrate import straight_distance
from evsumo.demand.schema import validate_trips
from evsumo.demand.tlc import load_tlc
from evsumo.demand.zones import TaxiZones
from evsumo.errors import EvsumoError
from evsumo.geo import haversine_mi

#: pseudo-count added to every hour of the profile and to every zone's origin/destination share
PSEUDO_COUNT = 0.5
#: trips of an hour at which its median speed counts half against the overall median
SPEED_SHRINK_TRIPS = 50
#: sample trips slower than this are no donors: their recorded distance is broken (the 2025
#: sample holds 29 trips of 0.01-0.37 mi over 3-51 min), and their speed would stretch a
#: generated trip of a few miles to days
MIN_DONOR_SPEED_MPH = 1.0
#: hours of the day that share one zone-to-zone table (the mix of trip lengths changes
#: through the day: the evening peak's trips are short ones)
OD_PERIOD_H = 1


@dataclass(frozen=True, eq=False)
class DemandModel:
    """Demand learned from a TLC sample; see the module docstring."""

    zones: TaxiZones
    od_weights: np.ndarray  # (24 / OD_PERIOD_H, Z * Z): per period, origin-major over zones.ids
    hourly_share: np.ndarray  # (2, 24): weekday, weekend; rows sum to 1
    weekend_ratio: float  # weekend daily volume / weekday daily volume
    band_edges: np.ndarray  # (B + 1,) Haversine-distance bands (miles)
    band_first: np.ndarray  # (B + 1,) first donor of each band, plus the donor count
    slope: float  # recorded distance per straight-line mile (through the origin)
    donor_detour_mi: np.ndarray  # recorded - slope * Haversine distance, donors sorted by band
    donor_speed_mph: np.ndarray  # recorded speed / hour factor of the donor's hour
    hour_speed_factor: np.ndarray  # (24,) speed at each hour relative to the whole day
    n_sample: int

    def generate(self, trips_per_day: float, days: int, start: datetime,
                 rng: np.random.Generator) -> pd.DataFrame:
        """A trip table of ``days`` days from ``start`` with ``trips_per_day`` trips a day
        on average (weekend days weighted by the learned ratio; the total is Poisson with
        mean ``trips_per_day * days``)."""
        if trips_per_day <= 0 or days <= 0:
            raise EvsumoError(f"need trips per day > 0 and days > 0 (got {trips_per_day}, {days})")
        hour_start, expected = self._hourly_rates(trips_per_day, days, start)
        counts = rng.poisson(expected)
        n = int(counts.sum())
        if n == 0:
            raise EvsumoError("synthetic demand: no trips drawn (volume too small)")
        offset = np.repeat(hour_start, counts) + rng.random(n) * 3600.0
        request = np.sort(offset[(offset >= 0) & (offset < days * 86400.0)])
        n = len(request)
        z = len(self.zones.ids)
        clock_hour = ((start.hour * 3600 + start.minute * 60 + start.second + request)
                      // 3600 % 24).astype(np.int64)
        pair = self._draw_pairs(clock_hour // OD_PERIOD_H, rng)
        pickup_zone, dropoff_zone = self.zones.ids[pair // z], self.zones.ids[pair % z]
        pickup_lat, pickup_lon = self.zones.sample_points(pickup_zone, rng)
        dropoff_lat, dropoff_lon = self.zones.sample_points(dropoff_zone, rng)
        straight = np.asarray(haversine_mi(pickup_lat, pickup_lon, dropoff_lat, dropoff_lon))
        band = (np.searchsorted(self.band_edges, straight, side="right") - 1).clip(
            0, len(self.band_first) - 2)
        first, size = self.band_first[band], np.diff(self.band_first)[band]
        donor = first + (rng.random(n) * size).astype(np.int64)
        distance = np.maximum(self.slope * straight + self.donor_detour_mi[donor], 0.01)
        speed = self.donor_speed_mph[donor] * self.hour_speed_factor[clock_hour]
        trips = pd.DataFrame({
            "request_time_s": request,
            "pickup_lat": pickup_lat, "pickup_lon": pickup_lon,
            "dropoff_lat": dropoff_lat, "dropoff_lon": dropoff_lon,
            "trip_distance_mi": distance,
            "trip_duration_s": np.maximum(np.round(distance / speed * 3600.0), 1.0),
            "pickup_zone": pickup_zone, "dropoff_zone": dropoff_zone,
        })
        return validate_trips(trips, source="synthetic TLC demand")

    def _draw_pairs(self, period: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """An OD pair index (origin-major) for each trip, from its period's table."""
        periods, pairs = self.od_weights.shape
        cum = np.cumsum(self.od_weights, axis=1)
        # one sorted table: period p's cumulative shares run from p to p + 1
        table = (cum / cum[:, -1:] + np.arange(periods)[:, None]).ravel()
        index = np.searchsorted(table, period + rng.random(len(period)), side="right")
        return (index - period * pairs).clip(0, pairs - 1)

    def _hourly_rates(self, trips_per_day: float, days: int,
                      start: datetime) -> tuple[np.ndarray, np.ndarray]:
        """Start (s from ``start``) and expected trip count of every clock hour overlapping
        the run; daily volumes average ``trips_per_day`` over the run's days."""
        first_hour = start.replace(minute=0, second=0, microsecond=0)
        n_hours = days * 24 + (first_hour != start)
        hours = [first_hour + timedelta(hours=h) for h in range(n_hours)]
        hour_start = np.array([(h - start).total_seconds() for h in hours])
        weekend = np.array([h.weekday() >= 5 for h in hours])
        clock = np.array([h.hour for h in hours])
        day_weight = np.where(weekend, self.weekend_ratio, 1.0)
        run_days = [(start + timedelta(days=d)).weekday() >= 5 for d in range(days)]
        mean_weight = np.mean(np.where(run_days, self.weekend_ratio, 1.0))
        expected = trips_per_day * day_weight / mean_weight * self.hourly_share[
            weekend.astype(int), clock]
        # the partial first and last hours when start is not on the hour
        covered = np.clip(np.minimum(hour_start + 3600, days * 86400.0)
                          - np.maximum(hour_start, 0), 0, 3600) / 3600
        return hour_start, expected * covered


def learn_demand(
    source: pd.DataFrame | str | Path | Sequence[str | Path],
    zones: TaxiZones,
    *,
    start: datetime | None = None,
    smoothing: float = 0.1,
    manhattan_only: bool = False,
    bands: int = 20,
    rng: np.random.Generator | None = None,
) -> DemandModel:
    """Learn a :class:`DemandModel` from TLC file(s) or a trip table.

    A trip table needs ``start`` (the datetime its ``request_time_s`` counts from) and recorded
    ``trip_distance_mi``/``trip_duration_s``; zones are labelled from coordinates if absent.
    Files are read with :func:`~evsumo.demand.tlc.load_tlc` (all dates; ``rng`` seeds the
    in-zone points). ``manhattan_only`` keeps Manhattan trips and zones only.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    if not 0 <= smoothing < 1:
        raise EvsumoError(f"smoothing must be in [0, 1), not {smoothing}")
    if isinstance(source, pd.DataFrame):
        if start is None:
            raise EvsumoError("learning from a trip table needs its start datetime")
        trips = validate_trips(source, source="demand sample")
    else:
        trips, report = load_tlc(source, start=None, zones=zones, rng=rng,
                                 manhattan_only=manhattan_only)
        start = report.start
    missing = [c for c in ("trip_distance_mi", "trip_duration_s") if c not in trips.columns]
    if missing:
        raise EvsumoError(f"demand sample: needs recorded {' and '.join(missing)}")
    if manhattan_only:
        zones = zones.subset(zones.borough_ids("Manhattan"))
    pu = _zone_column(trips, "pickup", zones)
    do = _zone_column(trips, "dropoff", zones)
    known = zones.known(pu) & zones.known(do)
    if known.sum() < 2:
        raise EvsumoError(f"demand sample: only {known.sum()} trip(s) inside the taxi zones")
    trips, pu, do = trips[known].reset_index(drop=True), pu[known], do[known]
    when = np.datetime64(start, "s") + trips["request_time_s"].to_numpy().astype("timedelta64[s]")
    clock_hour = ((when - when.astype("datetime64[D]")) // np.timedelta64(1, "h")).astype(int)
    day = when.astype("datetime64[D]")
    weekend = (day.astype(np.int64) + 3) % 7 >= 5  # 1970-01-01 was a Thursday

    straight = straight_distance(trips, "haversine")
    distance = trips["trip_distance_mi"].to_numpy(float)
    speed = distance / (trips["trip_duration_s"].to_numpy(float) / 3600.0)
    hour_factor = _hour_speed_factor(speed, clock_hour)
    slope = float(straight @ distance / (straight @ straight))
    donors = np.flatnonzero((straight > 0) & (speed >= MIN_DONOR_SPEED_MPH))
    edges = np.unique(np.quantile(straight[donors], np.linspace(0, 1, bands + 1)))
    edges[0], edges[-1] = 0.0, np.inf
    band = np.searchsorted(edges, straight[donors], side="right") - 1
    order = np.argsort(band, kind="stable")
    donors, band = donors[order], band[order]
    return DemandModel(
        zones=zones,
        od_weights=_od_weights(pu, do, clock_hour // OD_PERIOD_H, zones, smoothing),
        hourly_share=_hourly_share(clock_hour, weekend),
        weekend_ratio=_weekend_ratio(day, weekend),
        band_edges=edges,
        band_first=np.searchsorted(band, np.arange(len(edges))),
        slope=slope,
        donor_detour_mi=distance[donors] - slope * straight[donors],
        donor_speed_mph=speed[donors] / hour_factor[clock_hour[donors]],
        hour_speed_factor=hour_factor,
        n_sample=len(trips),
    )


def peak_concurrent_trips(trips: pd.DataFrame) -> int:
    """The largest number of trips in progress at once (``[request, request + duration)``);
    the paper sizes its fleet to this peak (2101)."""
    if "trip_duration_s" not in trips.columns:
        raise EvsumoError("peak concurrent trips needs trip_duration_s in the trip table")
    starts = trips["request_time_s"].to_numpy(float)
    ends = starts + trips["trip_duration_s"].to_numpy(float)
    times = np.concatenate([starts, ends])
    step = np.concatenate([np.ones(len(starts), np.int64), -np.ones(len(ends), np.int64)])
    order = np.lexsort((step, times))  # at equal times, a trip ends before the next starts
    return int(np.cumsum(step[order]).max(initial=0))


def resample_days(sample: pd.DataFrame, sample_start: datetime, trips_per_day: float, days: int,
                  start: datetime, rng: np.random.Generator) -> pd.DataFrame:
    """Real trips of ``sample`` (``request_time_s`` from ``sample_start``) redrawn onto ``days``
    days from ``start``: ``trips_per_day`` a day (Poisson), each a random sample trip of the same
    day type (weekday / weekend) that keeps its clock hour (a uniform time within it) and its
    recorded ``trip_duration_s``. Its peak of concurrent trips per daily trip is what the
    sample says a real day of that volume has (a :class:`DemandModel` should give the same)."""
    if trips_per_day <= 0 or days <= 0:
        raise EvsumoError(f"need trips per day > 0 and days > 0 (got {trips_per_day}, {days})")
    if "trip_duration_s" not in sample.columns:
        raise EvsumoError("resampling real trips needs trip_duration_s in the sample")
    when = np.datetime64(sample_start, "s") + sample["request_time_s"].to_numpy().astype(
        "timedelta64[s]")
    hour = ((when - when.astype("datetime64[D]")) // np.timedelta64(1, "h")).astype(np.int64)
    weekend = (when.astype("datetime64[D]").astype(np.int64) + 3) % 7 >= 5
    duration = sample["trip_duration_s"].to_numpy(float)
    first = datetime(start.year, start.month, start.day)
    offset = (first - start).total_seconds()
    request, seconds = [], []
    for day in range(days):
        kind = (first + timedelta(days=day)).weekday() >= 5
        pool = np.flatnonzero(weekend == kind)
        pool = pool if len(pool) else np.arange(len(sample))
        pick = pool[rng.integers(0, len(pool), rng.poisson(trips_per_day))]
        request.append(offset + day * 86400.0 + (hour[pick] + rng.random(len(pick))) * 3600.0)
        seconds.append(duration[pick])
    trips = pd.DataFrame({"request_time_s": np.concatenate(request),
                          "trip_duration_s": np.concatenate(seconds)})
    trips = trips[trips["request_time_s"].between(0, days * 86400.0, inclusive="left")]
    return trips.sort_values("request_time_s", ignore_index=True)


def _zone_column(trips: pd.DataFrame, end: str, zones: TaxiZones) -> np.ndarray:
    column = f"{end}_zone"
    if column in trips.columns:
        return trips[column].to_numpy(np.int64)
    return zones.label(trips[f"{end}_lat"], trips[f"{end}_lon"])


def _od_weights(pu, do, period, zones: TaxiZones, smoothing: float) -> np.ndarray:
    """Origin-major OD probabilities of each period of the day: the period's counts plus an
    independence prior (of the whole sample) of mass ``smoothing``; a period without trips
    takes the whole sample's counts."""
    z = len(zones.ids)
    pair = np.searchsorted(zones.ids, pu) * z + np.searchsorted(zones.ids, do)
    origin = np.bincount(np.searchsorted(zones.ids, pu), minlength=z) + PSEUDO_COUNT
    destination = np.bincount(np.searchsorted(zones.ids, do), minlength=z) + PSEUDO_COUNT
    prior = np.outer(origin / origin.sum(), destination / destination.sum()).ravel()
    overall = np.bincount(pair, minlength=z * z).astype(float)
    weights = np.empty((24 // OD_PERIOD_H, z * z))
    for p in range(len(weights)):
        counts = np.bincount(pair[period == p], minlength=z * z).astype(float)
        counts = counts if counts.sum() else overall
        weights[p] = (1 - smoothing) * counts / counts.sum() + smoothing * prior
    return weights / weights.sum(axis=1, keepdims=True)


def _hourly_share(clock_hour: np.ndarray, weekend: np.ndarray) -> np.ndarray:
    """Per day type, the share of trips in each hour (a day type absent from the sample
    borrows the other's profile)."""
    counts: np.ndarray = np.stack([np.bincount(clock_hour[weekend == k], minlength=24)
                                   for k in (0, 1)])
    counts = counts.astype(float)
    for k in (0, 1):
        if counts[k].sum() == 0:
            counts[k] = counts[1 - k]
    counts += PSEUDO_COUNT
    return counts / counts.sum(axis=1, keepdims=True)


def _weekend_ratio(day: np.ndarray, weekend: np.ndarray) -> float:
    """Trips per weekend day over trips per weekday, counting calendar days in the span."""
    span = np.arange(day.min(), day.max() + np.timedelta64(1, "D"))
    span_weekend = (span.astype(np.int64) + 3) % 7 >= 5
    n_days = np.array([(~span_weekend).sum(), span_weekend.sum()])
    n_trips = np.array([(~weekend).sum(), weekend.sum()])
    if (n_days == 0).any() or (n_trips == 0).any():
        return 1.0
    per_day = n_trips / n_days
    return float(per_day[1] / per_day[0])


def _hour_speed_factor(speed: np.ndarray, clock_hour: np.ndarray) -> np.ndarray:
    """Median speed of each hour over the overall median, shrunk towards 1 for sparse hours."""
    overall = np.median(speed)
    factor = np.ones(24)
    for hour in range(24):
        at = speed[clock_hour == hour]
        if len(at):
            weight = len(at) / (len(at) + SPEED_SHRINK_TRIPS)
            factor[hour] = 1 + weight * (np.median(at) / overall - 1)
    return factor
