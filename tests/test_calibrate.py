"""Correction factor and speed: exact on constructed trips, plausible on the real 2015 sample."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from evsumo.demand.calibrate import (
    Calibration,
    fit_correction,
    load_calibration,
    plot_calibration,
    save_calibration,
    straight_distance,
)
from evsumo.demand.tlc import load_tlc
from evsumo.errors import EvsumoError


def constructed_trips(n: int, factor: float, noise_mi: float, seed: int = 0) -> pd.DataFrame:
    """Random Manhattan-area trips whose recorded distance is ``factor`` x Haversine + noise."""
    rng = np.random.default_rng(seed)
    trips = pd.DataFrame({
        "request_time_s": np.sort(rng.uniform(0, 86400, n)),
        "pickup_lat": rng.uniform(40.70, 40.80, n), "pickup_lon": rng.uniform(-74.02, -73.93, n),
        "dropoff_lat": rng.uniform(40.70, 40.80, n), "dropoff_lon": rng.uniform(-74.02, -73.93, n),
    })
    straight = straight_distance(trips)
    trips["trip_distance_mi"] = factor * straight + rng.normal(0, noise_mi, n)
    trips["trip_duration_s"] = rng.uniform(300, 1800, n)
    return trips


def test_exact_line_gives_its_slope():
    cal = fit_correction(constructed_trips(500, 1.4, 0.0))
    assert cal.correction_factor == pytest.approx(1.4, rel=1e-12)
    assert cal.r2 == pytest.approx(1.0) and cal.test_mse == pytest.approx(0.0, abs=1e-20)
    assert (cal.n_train, cal.n_test) == (400, 100)


def test_noisy_line_recovers_slope_and_noise():
    cal = fit_correction(constructed_trips(20_000, 1.3, 0.5), test_share=0.25)
    assert cal.correction_factor == pytest.approx(1.3, abs=0.01)
    assert cal.test_mse == pytest.approx(0.25, rel=0.1)  # the noise variance
    assert 0 < cal.r2 < 1 and cal.n_test == 5000


def test_speed_is_mean_distance_over_mean_duration():
    trips = constructed_trips(2, 1.0, 0.0)
    trips["trip_distance_mi"] = [1.0, 3.0]
    trips["trip_duration_s"] = [300.0, 900.0]  # mean 2 mi in mean 10 min
    trips = pd.concat([trips] * 5, ignore_index=True)
    assert fit_correction(trips).speed_mph == pytest.approx(12.0)


def test_split_is_seeded():
    trips = constructed_trips(300, 1.3, 0.8)
    assert fit_correction(trips, seed=3) == fit_correction(trips, seed=3)
    assert fit_correction(trips, seed=3) != fit_correction(trips, seed=4)


def test_manhattan_distance_gives_a_smaller_factor():
    trips = constructed_trips(1000, 1.4, 0.1)
    assert fit_correction(trips, "manhattan").correction_factor < 1.4
    with pytest.raises(EvsumoError, match="unknown distance"):
        fit_correction(trips, "euclid")


def test_needs_recorded_columns_and_trips():
    trips = constructed_trips(100, 1.4, 0.1)
    with pytest.raises(EvsumoError, match="trip_duration_s"):
        fit_correction(trips.drop(columns="trip_duration_s"))
    with pytest.raises(EvsumoError, match="more trips"):
        fit_correction(trips.head(3))


def test_save_and_load_round_trip(tmp_path):
    cal = fit_correction(constructed_trips(200, 1.35, 0.3))
    save_calibration(cal, tmp_path / "cal.toml")
    assert "correction_factor = " in (tmp_path / "cal.toml").read_text()
    assert load_calibration(tmp_path / "cal.toml") == cal


@pytest.mark.parametrize("text, message", [
    ("correction_factor = [", "not a calibration TOML"),
    ("correction_factor = 1.3\n", "missing key"),
    ("correction_factor = -1.0\nspeed_mph = 11.0\nr2 = 0.9\ntest_mse = 1.0\nn_train = 8\n"
     "n_test = 2\n", "correction_factor must be a positive"),
])
def test_load_rejects_bad_files(tmp_path, text, message):
    (tmp_path / "cal.toml").write_text(text)
    with pytest.raises(EvsumoError, match=message):
        load_calibration(tmp_path / "cal.toml")
    with pytest.raises(EvsumoError, match="not found"):
        load_calibration(tmp_path / "absent.toml")


def test_real_2015_sample(data_dir, tmp_path):
    path = data_dir / "tlc" / "samples" / "yellow_tripdata_2015-01_sample1k.csv"
    trips, _ = load_tlc(path, start=None, rng=np.random.default_rng(0))
    cal = fit_correction(trips)
    print(f"2015 sample: {cal}")
    # Manhattan street grids put real trips 1.2-1.6x the great-circle distance
    assert 1.2 < cal.correction_factor < 1.6
    assert cal.r2 > 0.8
    assert 8 < cal.speed_mph < 16
    plot_calibration(trips, cal, tmp_path / "fit.png")
    assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"
    assert isinstance(cal, Calibration)
