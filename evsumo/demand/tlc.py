"""Load and clean NYC TLC yellow-taxi trip records into the trip table (paper §6.1).

Reads official TLC Parquet/CSV files of both schemas: 2017 and later carry taxi-zone ids
(``PULocationID``/``DOLocationID``, or the BigQuery names ``pickup_location_id``...), and each
end becomes a seeded random point inside its zone; 2009–2016 files carry pickup/dropoff
coordinates. Timestamps are New York local time; an offset written after them (BigQuery's
``+00:00``) is dropped, not converted. Every filter counts the rows it drops, in this order:

1. missing or unparsable values in a needed column
2. pickup outside the time window ``[start, end)``
3. unknown zone (264/265 or any id without a polygon) — zone files; coordinates outside the
   NYC area (e.g. 0/0) — coordinate files
4. dropoff before pickup, zero duration, duration above ``max_duration_h`` (a meter left
   running: TLC files hold trips of ~24 h and more), non-positive distance, speed above
   ``max_speed_mph``
5. latitude / longitude outside the given percentile bounds (both ends, pooled)
6. an end outside Manhattan (optional)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import shapely

from evsumo.demand.schema import validate_trips
from evsumo.demand.zones import TaxiZones
from evsumo.errors import EvsumoError
from evsumo.region import NYC_BOUNDS

#: canonical column -> accepted TLC names (matched case-insensitively)
ALIASES: dict[str, tuple[str, ...]] = {
    "pickup_time": ("tpep_pickup_datetime", "pickup_datetime", "Trip_Pickup_DateTime",
                    "lpep_pickup_datetime"),
    "dropoff_time": ("tpep_dropoff_datetime", "dropoff_datetime", "Trip_Dropoff_DateTime",
                     "lpep_dropoff_datetime"),
    "distance": ("trip_distance",),
    "pickup_zone": ("PULocationID", "pickup_location_id"),
    "dropoff_zone": ("DOLocationID", "dropoff_location_id"),
    "pickup_lat": ("pickup_latitude", "Start_Lat"),
    "pickup_lon": ("pickup_longitude", "Start_Lon"),
    "dropoff_lat": ("dropoff_latitude", "End_Lat"),
    "dropoff_lon": ("dropoff_longitude", "End_Lon"),
}
COMMON = ("pickup_time", "dropoff_time", "distance")
ZONE_COLUMNS = ("pickup_zone", "dropoff_zone")
COORD_COLUMNS = ("pickup_lat", "pickup_lon", "dropoff_lat", "dropoff_lon")
#: a generous box around the five boroughs; coordinates outside it (0/0...) are invalid
NYC_AREA = {"lat": NYC_BOUNDS[:2], "lon": NYC_BOUNDS[2:]}


@dataclass
class TlcReport:
    """What :func:`load_tlc` read and dropped; ``drops`` maps filter name -> rows dropped."""

    files: list[str]
    schema: str
    rows_read: int
    start: datetime
    end: datetime | None
    drops: dict[str, int] = field(default_factory=dict)
    rows_kept: int = 0

    def to_dict(self) -> dict:
        """Plain-data form (for JSON/TOML or tests)."""
        return {"files": self.files, "schema": self.schema, "rows_read": self.rows_read,
                "start": self.start.isoformat(),
                "end": None if self.end is None else self.end.isoformat(),
                "drops": dict(self.drops), "rows_kept": self.rows_kept}

    def to_text(self) -> str:
        """A short human-readable report, one line per filter."""
        window = f"{self.start:%Y-%m-%d %H:%M} to " + (
            "end of data" if self.end is None else f"{self.end:%Y-%m-%d %H:%M}")
        lines = [f"read {self.rows_read:,} rows ({self.schema} schema) from "
                 f"{len(self.files)} file(s); window {window}"]
        width = max((len(name) for name in self.drops), default=0)
        lines += [f"  dropped {name:<{width}}  {n:>10,}" for name, n in self.drops.items()]
        lines.append(f"kept {self.rows_kept:,} trips")
        return "\n".join(lines)


def load_tlc(
    paths: str | Path | Sequence[str | Path],
    *,
    start: datetime | None,
    end: datetime | None = None,
    zones: TaxiZones | None = None,
    rng: np.random.Generator,
    lat_percentiles: tuple[float, float] | None = None,
    lon_percentiles: tuple[float, float] | None = None,
    manhattan_only: bool = False,
    max_speed_mph: float = 80.0,
    max_duration_h: float = 3.0,
) -> tuple[pd.DataFrame, TlcReport]:
    """Read TLC trip file(s), clean them and return ``(trip table, report)``.

    ``start`` is the scenario start (local time): ``request_time_s`` counts from it and pickups
    before it are dropped; ``None`` means midnight of the earliest kept pickup (the report
    records the value used). ``end`` (exclusive) defaults to no bound. ``zones`` is needed for
    zone-id files and for ``manhattan_only``; it is loaded from ``$EVSUMO_DATA`` if omitted.
    For coordinate files the zones, when available, label each end. Percentile bounds are
    ``(low, high)`` in percent, e.g. ``(0.5, 99.5)``. Recorded distance (miles) and duration
    (seconds) are kept.
    """
    files = [Path(paths)] if isinstance(paths, str | Path) else [Path(p) for p in paths]
    if not files:
        raise EvsumoError("no TLC file given")
    frames = [_read_file(path) for path in files]
    schemas = {schema for _, schema in frames}
    if len(schemas) > 1:
        raise EvsumoError(f"{', '.join(map(str, files))}: mix of zone-id and coordinate files")
    schema = schemas.pop()
    raw = pd.concat([frame for frame, _ in frames], ignore_index=True) if len(frames) > 1 \
        else frames[0][0]
    if zones is None and (schema == "zone" or manhattan_only):
        zones = TaxiZones.load()
    report = TlcReport(files=[str(p) for p in files], schema=schema, rows_read=len(raw),
                       start=start or datetime.min, end=end)
    trips = _clean(raw, report, start, end, zones, rng, lat_percentiles, lon_percentiles,
                   manhattan_only, max_speed_mph, max_duration_h)
    report.rows_kept = len(trips)
    if len(trips) == 0:
        raise EvsumoError(f"{', '.join(report.files)}: no trips left after filtering\n"
                          + report.to_text())
    return validate_trips(trips, source=", ".join(report.files)), report


def _clean(raw, report, start, end, zones, rng, lat_pct, lon_pct, manhattan_only, max_speed,
           max_duration_h):
    """Apply the filters in order, recording drop counts; return the trip table."""
    keep = np.ones(len(raw), dtype=bool)

    def drop(name: str, bad: np.ndarray) -> None:
        report.drops[name] = int((keep & bad).sum())
        keep[bad] = False

    pickup = raw["pickup_time"].to_numpy("datetime64[ns]")
    dropoff = raw["dropoff_time"].to_numpy("datetime64[ns]")
    distance = raw["distance"].to_numpy(float)
    is_zone = report.schema == "zone"
    ends = ZONE_COLUMNS if is_zone else COORD_COLUMNS
    missing = np.isnat(pickup) | np.isnat(dropoff) | np.isnan(distance)
    for col in ends:
        missing |= np.isnan(raw[col].to_numpy(float))
    drop("missing or unparsable values", missing)

    if start is not None:
        drop("pickup before start", pickup < np.datetime64(start, "ns"))
    if end is not None:
        drop("pickup at or after end", pickup >= np.datetime64(end, "ns"))

    if is_zone:
        pu = np.nan_to_num(raw["pickup_zone"].to_numpy(float), nan=-1).astype(np.int64)
        do = np.nan_to_num(raw["dropoff_zone"].to_numpy(float), nan=-1).astype(np.int64)
        drop("unknown zone (264/265 or no polygon)", ~(zones.known(pu) & zones.known(do)))
    else:
        lat = [raw[c].to_numpy(float) for c in ("pickup_lat", "dropoff_lat")]
        lon = [raw[c].to_numpy(float) for c in ("pickup_lon", "dropoff_lon")]
        (lat_lo, lat_hi), (lon_lo, lon_hi) = NYC_AREA["lat"], NYC_AREA["lon"]
        outside = np.zeros(len(raw), dtype=bool)
        for la, lo in zip(lat, lon, strict=True):
            outside |= ~((la >= lat_lo) & (la <= lat_hi) & (lo >= lon_lo) & (lo <= lon_hi))
        drop("coordinates outside the NYC area (e.g. 0/0)", outside)

    duration_s = (dropoff - pickup) / np.timedelta64(1, "s")
    drop("dropoff before pickup", duration_s < 0)
    drop("zero duration", duration_s == 0)
    drop(f"duration above {max_duration_h:g} h", duration_s > max_duration_h * 3600)
    drop("non-positive distance", ~(distance > 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = distance / (duration_s / 3600.0)
    drop(f"speed above {max_speed:g} mph", speed > max_speed)

    idx = np.flatnonzero(keep)
    out = {"trip_distance_mi": distance[idx], "trip_duration_s": duration_s[idx]}
    if is_zone:
        out["pickup_zone"], out["dropoff_zone"] = pu[idx], do[idx]
        out["pickup_lat"], out["pickup_lon"] = zones.sample_points(pu[idx], rng)
        out["dropoff_lat"], out["dropoff_lon"] = zones.sample_points(do[idx], rng)
    else:
        out["pickup_lat"], out["dropoff_lat"] = lat[0][idx], lat[1][idx]
        out["pickup_lon"], out["dropoff_lon"] = lon[0][idx], lon[1][idx]
        if zones is not None:
            out["pickup_zone"] = zones.label(out["pickup_lat"], out["pickup_lon"])
            out["dropoff_zone"] = zones.label(out["dropoff_lat"], out["dropoff_lon"])
    pickup = pickup[idx]

    sub = np.ones(len(idx), dtype=bool)

    def drop_sub(name: str, bad: np.ndarray) -> None:
        report.drops[name] = int((sub & bad).sum())
        sub[bad] = False

    for axis, pct in (("lat", lat_pct), ("lon", lon_pct)):
        if pct is None:
            continue
        values = np.concatenate([out[f"pickup_{axis}"], out[f"dropoff_{axis}"]])
        if len(values) == 0:
            continue
        lo, hi = np.percentile(values, pct)
        inside = ((out[f"pickup_{axis}"] >= lo) & (out[f"pickup_{axis}"] <= hi)
                  & (out[f"dropoff_{axis}"] >= lo) & (out[f"dropoff_{axis}"] <= hi))
        name = "latitude" if axis == "lat" else "longitude"
        drop_sub(f"{name} outside percentiles {pct[0]:g}-{pct[1]:g}", ~inside)
    if manhattan_only:
        if is_zone:
            manhattan = zones.borough_ids("Manhattan")
            both = np.isin(out["pickup_zone"], manhattan) & np.isin(out["dropoff_zone"], manhattan)
        else:
            outline = zones.subset(zones.borough_ids("Manhattan")).union()
            both = (shapely.contains_xy(outline, out["pickup_lon"], out["pickup_lat"])
                    & shapely.contains_xy(outline, out["dropoff_lon"], out["dropoff_lat"]))
        drop_sub("an end outside Manhattan", ~both)

    pickup = pickup[sub]
    if start is None:
        first = pickup.min() if len(pickup) else np.datetime64("1970-01-01", "ns")
        start = pd.Timestamp(first).normalize().to_pydatetime()
    report.start = start
    out = {col: values[sub] for col, values in out.items()}
    out["request_time_s"] = (pickup - np.datetime64(start, "ns")) / np.timedelta64(1, "s")
    return pd.DataFrame(out)


def _read_file(path: Path) -> tuple[pd.DataFrame, str]:
    """One TLC file as a frame of canonical columns, and its schema (``zone``/``coordinate``)."""
    if not path.is_file():
        raise EvsumoError(f"TLC file not found: {path}")
    is_parquet = path.suffix.lower() in {".parquet", ".pq"}
    try:
        if is_parquet:
            names = pq.read_schema(path).names
        else:
            names = list(pd.read_csv(path, nrows=0).columns)
    except pd.errors.EmptyDataError:
        raise EvsumoError(f"{path}: empty file") from None
    except (OSError, ValueError, pa.ArrowException, UnicodeDecodeError) as exc:
        raise EvsumoError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    columns, schema = _resolve_columns(path, names)
    try:
        if is_parquet:
            frame = pq.read_table(path, columns=list(columns.values())).to_pandas()
        else:
            frame = pd.read_csv(path, usecols=list(columns.values()), low_memory=False)
    except (OSError, ValueError, pa.ArrowException, UnicodeDecodeError) as exc:
        raise EvsumoError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    out = {}
    for canonical, actual in columns.items():
        convert = _to_datetime if canonical.endswith("_time") else _to_number
        out[canonical] = convert(frame[actual], f"{path}: column {actual}")
    return pd.DataFrame(out), schema


def _resolve_columns(path: Path, names: Iterable[str]) -> tuple[dict[str, str], str]:
    """Map canonical names to the file's columns; decide the schema or explain what is missing."""
    by_lower = {name.lower(): name for name in names}

    def find(canonical: str) -> str | None:
        return next((by_lower[a.lower()] for a in ALIASES[canonical] if a.lower() in by_lower),
                    None)

    found = {c: find(c) for c in ALIASES}
    wanted: tuple[str, ...]
    if all(found[c] for c in ZONE_COLUMNS):
        schema, wanted = "zone", COMMON + ZONE_COLUMNS
    elif all(found[c] for c in COORD_COLUMNS):
        schema, wanted = "coordinate", COMMON + COORD_COLUMNS
    else:
        schema, wanted = "zone", COMMON + ZONE_COLUMNS
        if sum(bool(found[c]) for c in COORD_COLUMNS) > sum(bool(found[c]) for c in ZONE_COLUMNS):
            schema, wanted = "coordinate", COMMON + COORD_COLUMNS
    missing = [c for c in wanted if not found[c]]
    if missing:
        expected = "; ".join(f"{' or '.join(ALIASES[c])} ({c})" for c in missing)
        raise EvsumoError(f"{path}: not a TLC trip file ({schema} schema), missing column(s) "
                          f"{expected}")
    return {c: found[c] for c in wanted}, schema  # type: ignore[misc]  # none missing here


def check_columns(path: Path, names: Iterable[str]) -> str:
    """The schema (``zone``/``coordinate``) of a TLC file with columns ``names``; EvsumoError
    naming the missing columns when it is not a TLC trip file."""
    return _resolve_columns(path, names)[1]


def _to_number(values: pd.Series, what: str) -> pd.Series:
    """Numeric column as float; unparsable cells become NaN, a wholly unparsable one is an
    error."""
    if pd.api.types.is_bool_dtype(values) or pd.api.types.is_datetime64_any_dtype(values):
        raise EvsumoError(f"{what} is not numeric (dtype {values.dtype})")
    if pd.api.types.is_numeric_dtype(values):
        return values.astype(float)
    numbers = pd.to_numeric(values, errors="coerce").astype(float)
    if values.notna().any() and numbers.isna().all():
        raise EvsumoError(f"{what} is not numeric (e.g. {values.dropna().iloc[0]!r})")
    return numbers


def _to_datetime(values: pd.Series, what: str) -> pd.Series:
    """Local date-times as naive ``datetime64[ns]``; a written UTC offset is dropped."""
    if pd.api.types.is_datetime64_any_dtype(values):
        times = values
    elif pd.api.types.is_numeric_dtype(values):
        raise EvsumoError(f"{what} is not a date/time (dtype {values.dtype})")
    else:
        text = values.astype("string").str.replace(r"(?:[+-]\d\d:?\d\d|Z)$", "", regex=True)
        times = pd.to_datetime(text, errors="coerce", format="ISO8601")
        if times.isna().all():  # e.g. "05/08/2013 04:00:00 AM" in Open Data exports
            times = pd.to_datetime(text, errors="coerce")
        if values.notna().any() and times.isna().all():
            raise EvsumoError(f"{what} is not a date/time (e.g. {values.dropna().iloc[0]!r})")
    if getattr(times.dt, "tz", None) is not None:
        times = times.dt.tz_localize(None)
    return times.astype("datetime64[ns]")
