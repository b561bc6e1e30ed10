"""The comparison tables: SUMO/teleport leg-time ratios, KPIs, pickups, errors vs TLC records.

Every function takes run-folder tables (``legs.parquet``, ``trips.parquet``, ``kpis.json``) and
returns a small :class:`pandas.DataFrame` that is written as CSV and shown in the report.
A leg's two times come from the SUMO run alone: ``end_s - start_s`` is SUMO's, ``estimate_s``
is the teleport model's estimate of the same leg (same origin, same destination).
"""

from __future__ import annotations

from datetime import datetime

import numpy as np
import pandas as pd

from evsumo.domain.states import TripState
from evsumo.output.kpis import TABLE

#: Distance bands (teleport-estimated road miles) of the by-distance ratio table.
DISTANCE_BANDS = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, np.inf)
#: Percentiles of the pickup-time distribution table.
PICKUP_PERCENTILES = (10, 25, 50, 75, 90, 95)


def hour_of_day(start: datetime, seconds: np.ndarray) -> np.ndarray:
    """Local hour of day (0-23) of times given in seconds from the scenario start."""
    offset = start.hour * 3600 + start.minute * 60 + start.second
    return ((np.asarray(seconds, float) + offset) // 3600 % 24).astype(int)


def leg_pairs(legs: pd.DataFrame, start: datetime) -> pd.DataFrame:
    """Completed SUMO legs with both times: ``sumo_s``, ``teleport_s``, ``ratio``, ``hour``.

    Kept: legs that arrived (not interrupted or failed) with a positive SUMO time and a
    positive teleport estimate (same-edge hops under a metre complete in 0 s and are left out).
    """
    arrived = legs[legs["outcome"].astype(str) == "arrived"]
    sumo_s = (arrived["end_s"] - arrived["start_s"]).to_numpy(float)
    tele_s = arrived["estimate_s"].to_numpy(float)
    ok = (sumo_s > 0) & (tele_s > 0)
    out = pd.DataFrame({
        "leg": arrived["leg"].astype(str).to_numpy()[ok],
        "start_s": arrived["start_s"].to_numpy(float)[ok],
        "sumo_s": sumo_s[ok], "teleport_s": tele_s[ok],
        "sumo_mi": arrived["distance_mi"].to_numpy(float)[ok],
        "teleport_mi": arrived["estimate_mi"].to_numpy(float)[ok],
    })
    out["ratio"] = out["sumo_s"] / out["teleport_s"]
    out["hour"] = hour_of_day(start, out["start_s"].to_numpy())
    return out


def _ratio_stats(group: pd.DataFrame) -> dict:
    r = group["ratio"].to_numpy()
    return {
        "legs": int(len(group)),
        "sumo_mean_min": float(group["sumo_s"].mean() / 60.0),
        "teleport_mean_min": float(group["teleport_s"].mean() / 60.0),
        "ratio_of_means": float(group["sumo_s"].sum() / group["teleport_s"].sum()),
        "ratio_median": float(np.median(r)),
        "ratio_p10": float(np.percentile(r, 10)),
        "ratio_p90": float(np.percentile(r, 90)),
        "sumo_median_mph": float(np.median(group["sumo_mi"] / (group["sumo_s"] / 3600.0))),
    }


STATS_COLUMNS = ["legs", "sumo_mean_min", "teleport_mean_min", "ratio_of_means", "ratio_median",
                 "ratio_p10", "ratio_p90", "sumo_median_mph"]


def _grouped(pairs: pd.DataFrame, key: str) -> pd.DataFrame:
    rows = [{key: k, **_ratio_stats(g)} for k, g in pairs.groupby(key, observed=True) if len(g)]
    return pd.DataFrame(rows, columns=[key, *STATS_COLUMNS])


def ratio_overall(pairs: pd.DataFrame) -> pd.DataFrame:
    """SUMO/teleport ratio over all legs, then per leg kind (pickup, trip, to_charger)."""
    rows = [{"legs_of": "all", **_ratio_stats(pairs)}] if len(pairs) else []
    for kind, g in pairs.groupby("leg"):
        rows.append({"legs_of": str(kind), **_ratio_stats(g)})
    return pd.DataFrame(rows, columns=["legs_of", *STATS_COLUMNS])


def ratio_by_hour(pairs: pd.DataFrame) -> pd.DataFrame:
    """SUMO/teleport ratio by hour of day of the leg's start."""
    return _grouped(pairs, "hour")


def ratio_by_distance(pairs: pd.DataFrame, bands=DISTANCE_BANDS) -> pd.DataFrame:
    """SUMO/teleport ratio by band of the teleport-estimated leg distance (miles)."""
    labels = [f"{a:g}-{b:g} mi" if np.isfinite(b) else f">= {a:g} mi"
              for a, b in zip(bands[:-1], bands[1:], strict=True)]
    banded = pairs.assign(band=pd.cut(pairs["teleport_mi"], list(bands), right=False,
                                      labels=labels))
    out = _grouped(banded, "band")
    if not out.empty:
        out["band"] = out["band"].astype(str)
    return out


def kpis_side_by_side(teleport: dict, sumo: dict) -> pd.DataFrame:
    """The printed KPI table for both modes, with SUMO − teleport."""
    rows = []
    for key, label, unit in TABLE:
        a, b = teleport.get(key), sumo.get(key)
        if a is None and b is None:
            continue
        a = float("nan") if a is None else float(a)
        b = float("nan") if b is None else float(b)
        rows.append({"kpi": key, "label": label, "unit": unit, "teleport": a, "sumo": b,
                     "sumo_minus_teleport": b - a})
    return pd.DataFrame(rows)


def completed(trips: pd.DataFrame) -> np.ndarray:
    """Mask of the trips that were served."""
    return trips["state"].to_numpy() == TripState.COMPLETED


def pickup_distribution(teleport: pd.DataFrame, sumo: pd.DataFrame) -> pd.DataFrame:
    """Pickup-time mean and percentiles (minutes, served trips) of both modes."""
    rows = []
    for mode, trips in (("teleport", teleport), ("sumo", sumo)):
        minutes = trips["pickup_s"].to_numpy(float)[completed(trips)] / 60.0
        minutes = minutes[np.isfinite(minutes)]
        row = {"mode": mode, "served": int(minutes.size),
               "mean_min": float(minutes.mean()) if minutes.size else float("nan")}
        for q in PICKUP_PERCENTILES:
            row[f"p{q}_min"] = float(np.percentile(minutes, q)) if minutes.size else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def service_by_hour(teleport: pd.DataFrame, sumo: pd.DataFrame, start: datetime) -> pd.DataFrame:
    """Requests and service level (% served) by hour of day of the request, both modes."""
    frames = []
    for mode, trips in (("teleport", teleport), ("sumo", sumo)):
        hour = hour_of_day(start, trips["request_time_s"].to_numpy())
        g = pd.DataFrame({"hour": hour, "served": completed(trips)}).groupby("hour")["served"]
        frames.append(pd.DataFrame({f"{mode}_requests": g.size(),
                                    f"{mode}_service_pct": g.mean() * 100.0}))
    return pd.concat(frames, axis=1).reset_index()


def _errors(model: np.ndarray, recorded: np.ndarray) -> dict:
    rel = (model - recorded) / recorded
    return {"n": int(rel.size),
            "mdape_pct": float(np.median(np.abs(rel)) * 100.0) if rel.size else float("nan"),
            "median_bias_pct": float(np.median(rel) * 100.0) if rel.size else float("nan"),
            "mean_bias_pct": float(rel.mean() * 100.0) if rel.size else float("nan")}


def error_vs_recorded(sumo_trips: pd.DataFrame) -> pd.DataFrame:
    """Each model's trip time (and distance) error against the TLC-recorded values.

    Evaluated on the same trips for both models: those served in the SUMO run that carry a
    positive recorded duration (distance). Teleport = the teleport estimate of the trip
    (``requested_s``/``requested_mi``, which the teleport run also drives); SUMO = the
    driven trip leg (``drive_s``/``drive_mi``). Empty when the demand has no records.
    """
    rows = []
    served = completed(sumo_trips)
    for what, rec_col, tele_col, sumo_col in (
            ("duration", "trip_duration_s", "requested_s", "drive_s"),
            ("distance", "trip_distance_mi", "requested_mi", "drive_mi")):
        if rec_col not in sumo_trips.columns:
            continue
        rec = sumo_trips[rec_col].to_numpy(float)
        sumo = sumo_trips[sumo_col].to_numpy(float)
        tele = sumo_trips[tele_col].to_numpy(float)
        ok = served & np.isfinite(rec) & (rec > 0) & np.isfinite(sumo) & np.isfinite(tele)
        if not ok.any():
            continue
        for model, values in (("teleport", tele), ("sumo", sumo)):
            rows.append({"quantity": what, "model": model, **_errors(values[ok], rec[ok])})
    return pd.DataFrame(rows, columns=["quantity", "model", "n", "mdape_pct",
                                       "median_bias_pct", "mean_bias_pct"])
