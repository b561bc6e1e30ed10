"""TLC trip records for calibrating and checking travel times, and their train/held-out split.

Manhattan-to-Manhattan trips of a TLC sample with a recorded duration over 1 min and distance
over 0.1 mi (the filters of the hourly calibration), each with its local pick-up time
(``pickup``), ``hour`` and ``depart_s`` (seconds after local midnight, when a replay drives it).
Zone-id samples get random points in the recorded zones (``seed``), as `evsumo run` does.

The split is by pick-up date, so it is reproducible from the file alone: the fit takes the
rows picked up before ``holdout_from``, the check the rows from it on; a different file (another
year) is held out whole.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError

MIN_DURATION_S = 60.0
MIN_DISTANCE_MI = 0.1


def load_records(trips_file: Path, zones_dir: Path | None = None, seed: int = 0) -> pd.DataFrame:
    """The usable Manhattan trips of ``trips_file`` (see module doc), in file order."""
    from evsumo.demand.tlc import load_tlc
    from evsumo.demand.zones import TaxiZones

    zones = TaxiZones.load(zones_dir) if zones_dir is not None else None
    trips, report = load_tlc(trips_file, start=None, zones=zones,
                             rng=np.random.default_rng(seed), manhattan_only=True)
    if "trip_duration_s" not in trips or "trip_distance_mi" not in trips:
        raise EvsumoError(f"{trips_file}: no recorded distance/duration to calibrate against")
    ok = ((trips["trip_duration_s"] > MIN_DURATION_S)
          & (trips["trip_distance_mi"] > MIN_DISTANCE_MI))
    trips = trips[ok].reset_index(drop=True)
    if trips.empty:
        raise EvsumoError(f"{trips_file}: no usable Manhattan trips")
    trips["pickup"] = pd.Timestamp(report.start) + pd.to_timedelta(trips["request_time_s"], "s")
    midnight = trips["pickup"].dt.normalize()
    trips["depart_s"] = (trips["pickup"] - midnight).dt.total_seconds()
    trips["hour"] = trips["pickup"].dt.hour.astype(int)
    return trips


def split_by_date(trips: pd.DataFrame,
                  holdout_from: datetime) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(train, held_out)``: pick-ups before ``holdout_from``, and from it on."""
    held = (trips["pickup"] >= pd.Timestamp(holdout_from)).to_numpy()
    train, held_out = trips[~held], trips[held]
    if train.empty or held_out.empty:
        raise EvsumoError(f"split at {holdout_from:%Y-%m-%d %H:%M}: {len(train)} training and "
                          f"{len(held_out)} held-out trips; both must be non-empty")
    return train, held_out


def last_week(trips: pd.DataFrame) -> datetime:
    """Midnight seven days before the day after the last pick-up (the default hold-out)."""
    last = trips["pickup"].max().normalize() + pd.Timedelta(days=1)
    return (last - pd.Timedelta(days=7)).to_pydatetime()
