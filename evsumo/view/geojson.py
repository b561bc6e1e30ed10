"""Car trajectories as GeoJSON for kepler.gl: one LineString per driven span (or SUMO leg).

Each coordinate is ``[lon, lat, 0, unix_time]`` (kepler.gl's Trip layer reads the 4th value as
the time stamp); the scenario's clock is New York local time. Properties: ``car``, ``state``
(the driving state), ``start``/``end`` (local ISO time) and ``start_s``/``end_s`` (seconds from
the scenario start). The spans come from the event log (:mod:`evsumo.view.positions`), the
same for teleport and SUMO runs: straight lines between the recorded positions. A SUMO run that
kept SUMO's fcd output has its legs exported along the roads instead, one point per SUMO step
(:func:`fcd_trajectories`).
"""

from __future__ import annotations

import json
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd

from evsumo.output.atomic import write_text
from evsumo.view.positions import STATE_NAMES, CarTracks

LOCAL_TIME = ZoneInfo("America/New_York")


def unix_time(local: pd.Timestamp) -> float:
    """Unix time of a New York clock time (the hour skipped in spring counts as the next)."""
    return local.tz_localize(LOCAL_TIME, ambiguous=True, nonexistent="shift_forward").timestamp()


def trajectories(tracks: CarTracks, start, cars: np.ndarray | None = None) -> dict:
    """The FeatureCollection of the driven spans of ``cars`` (default: every car)."""
    legs = tracks.driving_legs()
    legs = legs[legs["car"].isin(tracks.cars if cars is None else cars)
                & np.isfinite(legs[["lat0", "lon0", "lat1", "lon1"]].to_numpy()).all(axis=1)]
    t0 = pd.Timestamp(start)
    epoch = unix_time(t0)
    features = []
    for row in legs.itertuples(index=False):
        coords = [[round(row.lon0, 6), round(row.lat0, 6), 0, round(epoch + row.start_s, 1)],
                  [round(row.lon1, 6), round(row.lat1, 6), 0, round(epoch + row.end_s, 1)]]
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {
                "car": int(row.car), "state": row.state,
                "start": (t0 + pd.Timedelta(seconds=row.start_s)).isoformat(),
                "end": (t0 + pd.Timedelta(seconds=row.end_s)).isoformat(),
                "start_s": round(float(row.start_s), 1), "end_s": round(float(row.end_s), 1)},
        })
    return {"type": "FeatureCollection", "features": features}


def fcd_trajectories(points: pd.DataFrame, tracks: CarTracks, start) -> dict:
    """The FeatureCollection of SUMO's fleet legs (:func:`evsumo.view.fcd.fleet_fcd_lonlat`):
    one LineString per SUMO vehicle (a leg) through every recorded step, along the roads."""
    t0 = pd.Timestamp(start)
    epoch = unix_time(t0)
    spans = tracks.spans()
    features = []
    for vehicle, leg in points.sort_values(["vehicle", "time_s"], kind="stable").groupby(
            "vehicle", sort=False):
        car = int(leg["car"].iloc[0])
        first, last = float(leg["time_s"].iloc[0]), float(leg["time_s"].iloc[-1])
        c = int(np.searchsorted(tracks.cars, car))
        a, b = spans[c], spans[c + 1]
        at = max(a, a + int(np.searchsorted(tracks.time_s[a:b], first, "right")) - 1)
        coords = [[round(lo, 6), round(la, 6), 0, round(epoch + t, 1)] for lo, la, t in
                  zip(leg["lon"].tolist(), leg["lat"].tolist(), leg["time_s"].tolist(),
                      strict=True)]
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {
                "car": car, "vehicle": vehicle, "state": STATE_NAMES[tracks.state[at]],
                "start": (t0 + pd.Timedelta(seconds=first)).isoformat(),
                "end": (t0 + pd.Timedelta(seconds=last)).isoformat(),
                "start_s": round(first, 1), "end_s": round(last, 1)},
        })
    return {"type": "FeatureCollection", "features": features}


def write_geojson(collection: dict, path: Path) -> Path:
    """Write a FeatureCollection as compact JSON."""
    write_text(Path(path), json.dumps(collection, separators=(",", ":")) + "\n")
    return Path(path)
