"""The trip table every demand source produces, and its validation.

Columns (one row per request, sorted by ``request_time_s``):

=====================  ========  =====================================================
column                 required  meaning
=====================  ========  =====================================================
``request_time_s``     yes       seconds from the scenario start
``pickup_lat``         yes       WGS84 degrees
``pickup_lon``         yes
``dropoff_lat``        yes
``dropoff_lon``        yes
``trip_distance_mi``   no        recorded distance (TLC), kept for validation
``trip_duration_s``    no        recorded duration (TLC), kept for validation
``pickup_zone``        no        TLC taxi-zone id
``dropoff_zone``       no
=====================  ========  =====================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError
from evsumo.region import check_coordinates

REQUIRED = ["request_time_s", "pickup_lat", "pickup_lon", "dropoff_lat", "dropoff_lon"]
COORDINATES = REQUIRED[1:]
OPTIONAL = ["trip_distance_mi", "trip_duration_s", "pickup_zone", "dropoff_zone"]


def validate_trips(trips: pd.DataFrame, source: str = "trip table") -> pd.DataFrame:
    """Check the schema and values of a trip table; return it sorted, with float columns.

    Raises :class:`EvsumoError` naming the source and the problem: a missing column, an empty
    table, a non-numeric, missing or non-finite value, a coordinate outside [-90, 90] /
    [-180, 180], a negative time, a negative recorded distance or duration. Rows out of time
    order are sorted (stable), not refused.
    """
    missing = [c for c in REQUIRED if c not in trips.columns]
    if missing:
        raise EvsumoError(f"{source}: missing column(s) {', '.join(missing)}")
    if len(trips) == 0:
        raise EvsumoError(f"{source}: no trips")
    out = trips[[c for c in REQUIRED + OPTIONAL if c in trips.columns]].copy()
    for col in REQUIRED + ["trip_distance_mi", "trip_duration_s"]:
        if col not in out.columns:
            continue
        if pd.api.types.is_bool_dtype(out[col]) or pd.api.types.is_datetime64_any_dtype(out[col]):
            raise EvsumoError(f"{source}: column {col} is not numeric (dtype {out[col].dtype})")
        try:
            out[col] = pd.to_numeric(out[col], errors="raise").astype(float)
        except (TypeError, ValueError) as exc:
            raise EvsumoError(f"{source}: column {col} is not numeric ({exc})") from None
        values = out[col].to_numpy()
        bad = ~np.isfinite(values) | (values < 0 if col not in COORDINATES else False)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            problem = "missing, non-finite or negative" if col not in COORDINATES else \
                "missing or non-finite"
            raise EvsumoError(f"{source}: {bad.sum()} row(s) with {problem} {col} "
                              f"(first: row {row}, {float(values[row])!r})")
    check_coordinates({"pickup": (out["pickup_lat"], out["pickup_lon"]),
                       "dropoff": (out["dropoff_lat"], out["dropoff_lon"])}, source)
    return out.sort_values("request_time_s", kind="stable").reset_index(drop=True)


def read_trips(path: str | Path) -> pd.DataFrame:
    """Read a user trip table (CSV or Parquet in the schema above) and validate it."""
    path = Path(path)
    if not path.exists():
        raise EvsumoError(f"trip file not found: {path}")
    try:
        if path.suffix.lower() in {".parquet", ".pq"}:
            trips = pd.read_parquet(path)
        else:
            trips = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise EvsumoError(f"{path}: empty file") from None
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file for the user
        raise EvsumoError(f"{path}: cannot read trip table ({type(exc).__name__}: {exc})") from None
    return validate_trips(trips, source=str(path))
