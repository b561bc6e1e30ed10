"""The Haversine correction factor and the average speed, fitted on recorded trips (paper §6.1).

The factor is the slope of a least-squares line through the origin of recorded trip distance on
the straight (Haversine or Manhattan) distance between the trip's ends, fitted on a seeded 80 %
of the trips; R² (``1 - SS_res / SS_tot`` about the mean, as scikit-learn's ``r2_score``) and
the mean squared error are measured on the other 20 %. The speed is mean recorded distance over
mean recorded duration, on all trips. The result is saved as TOML for a scenario's
``[travel] calibration = "file.toml"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError
from evsumo.geo import DISTANCES
from evsumo.scenario.calibration import (  # noqa: F401 - the file format, re-exported
    Calibration,
    check_travel_values,
    load_calibration,
    save_calibration,
)


def straight_distance(trips: pd.DataFrame, distance: str = "haversine") -> np.ndarray:
    """Haversine or Manhattan distance (miles) between each trip's pickup and dropoff."""
    if distance not in DISTANCES:
        raise EvsumoError(f"unknown distance {distance!r} (choose {', '.join(DISTANCES)})")
    return DISTANCES[distance](trips["pickup_lat"].to_numpy(), trips["pickup_lon"].to_numpy(),
                               trips["dropoff_lat"].to_numpy(), trips["dropoff_lon"].to_numpy())


def fit_correction(trips: pd.DataFrame, distance: str = "haversine", seed: int = 0,
                   test_share: float = 0.2) -> Calibration:
    """Fit the correction factor on a trip table with ``trip_distance_mi`` and
    ``trip_duration_s`` (e.g. from :func:`evsumo.demand.tlc.load_tlc`)."""
    missing = [c for c in ("trip_distance_mi", "trip_duration_s") if c not in trips.columns]
    if missing:
        raise EvsumoError(f"calibration needs recorded {' and '.join(missing)} in the trips")
    if not 0 < test_share < 1:
        raise EvsumoError(f"test share must be between 0 and 1, not {test_share}")
    x = straight_distance(trips, distance)
    y = trips["trip_distance_mi"].to_numpy(float)
    hours = trips["trip_duration_s"].to_numpy(float) / 3600
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(hours)
    x, y, hours = x[ok], y[ok], hours[ok]
    n_test = int(round(len(x) * test_share))
    if n_test < 2 or len(x) - n_test < 2:
        raise EvsumoError(f"calibration needs more trips (have {len(x)})")
    order = np.random.default_rng(seed).permutation(len(x))
    test, train = order[:n_test], order[n_test:]
    denominator = float(x[train] @ x[train])
    if denominator == 0:
        raise EvsumoError("calibration: every training trip starts where it ends")
    slope = float(x[train] @ y[train]) / denominator
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = float(y.mean() / hours.mean())
    check_travel_values(slope, speed, "calibration")
    residual = y[test] - slope * x[test]
    total = float(((y[test] - y[test].mean()) ** 2).sum())
    return Calibration(
        correction_factor=slope,
        r2=1 - float(residual @ residual) / total if total > 0 else float("nan"),
        test_mse=float(residual @ residual) / len(test),
        speed_mph=speed,
        n_train=len(train),
        n_test=len(test),
        distance=distance,
    )


def plot_calibration(trips: pd.DataFrame, cal: Calibration, path: str | Path) -> None:
    """The paper's "Linear Regression" figure: recorded vs straight distance with the fit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = straight_distance(trips, cal.distance)
    y = trips["trip_distance_mi"].to_numpy(float)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(x, y, s=4, alpha=0.4, label="trips")
    line = np.array([0.0, np.nanmax(x)])
    ax.plot(line, cal.correction_factor * line, color="C3",
            label=f"y = {cal.correction_factor:.3f} x  (R² {cal.r2:.3f}, MSE {cal.test_mse:.2f})")
    ax.set_xlabel(f"{cal.distance.capitalize()} distance (mi)")
    ax.set_ylabel("recorded trip distance (mi)")
    ax.set_title("Linear Regression")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
