"""TLC-calibrated synthetic demand: profile, OD, lengths, volume, seeding; peak concurrency."""

from __future__ import annotations

from datetime import datetime

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from evsumo.demand.calibrate import fit_correction
from evsumo.demand.tlc import load_tlc
from evsumo.demand.tlc_synth import learn_demand, peak_concurrent_trips, resample_days
from evsumo.demand.zones import TaxiZones
from evsumo.errors import EvsumoError

SAMPLE_2022 = "yellow_tripdata_2022_sample10k.csv"
SAMPLE_2025 = "yellow_tripdata_2025-02_sample5k.parquet"
#: the paper's volume: 225,418 trips in three days
PAPER_TRIPS_PER_DAY = 225_418 / 3
WEDNESDAY = datetime(2024, 5, 1)


@pytest.fixture(scope="module")
def zones(data_dir) -> TaxiZones:
    return TaxiZones.load(data_dir / "tlc" / "taxi_zones")


@pytest.fixture(scope="module")
def model(data_dir, zones):
    return learn_demand(data_dir / "tlc" / "samples" / SAMPLE_2022, zones,
                        rng=np.random.default_rng(0))


def hourly_counts(trips: pd.DataFrame) -> np.ndarray:
    return np.bincount((trips["request_time_s"] // 3600 % 24).astype(int), minlength=24)


def test_learned_profile_has_the_real_rush_hours(model):
    # the data README: the 2022 sample's minimum is at 04-05 h and its peak at 17-18 h
    weekday = model.hourly_share[0]
    assert int(np.argmin(weekday)) in (3, 4, 5)
    assert int(np.argmax(weekday)) in (16, 17, 18, 19)
    assert np.allclose(model.hourly_share.sum(axis=1), 1.0)


def test_synthetic_weekday_matches_the_learned_profile(model):
    trips = model.generate(75_000, 1, WEDNESDAY, np.random.default_rng(7))
    observed = hourly_counts(trips)
    expected = observed.sum() * model.hourly_share[0]
    assert stats.chisquare(observed, expected).pvalue > 0.001
    # the test has power: the weekend profile is rejected for the same day
    weekend = observed.sum() * model.hourly_share[1]
    assert stats.chisquare(observed, weekend).pvalue < 1e-6


def test_volume_and_weekend_weighting(model):
    trips = model.generate(75_000, 3, WEDNESDAY, np.random.default_rng(8))
    assert abs(len(trips) - 225_000) < 5 * np.sqrt(225_000)
    assert trips["request_time_s"].is_monotonic_increasing
    assert trips["request_time_s"].between(0, 3 * 86400).all()
    # Friday..Sunday: the mean daily volume is the target, weekend days weighted by the ratio
    friday = model.generate(30_000, 3, datetime(2024, 5, 3), np.random.default_rng(9))
    per_day = np.bincount((friday["request_time_s"] // 86400).astype(int), minlength=3)
    assert abs(per_day.sum() - 90_000) < 5 * np.sqrt(90_000)
    ratio = per_day[1:].mean() / per_day[0]
    assert ratio == pytest.approx(model.weekend_ratio, rel=0.05)


def test_od_pattern_follows_the_sample_and_unseen_pairs_stay_possible(data_dir, model, zones):
    assert (model.od_weights > 0).all()
    sample, _ = load_tlc(data_dir / "tlc" / "samples" / SAMPLE_2022, start=None, zones=zones,
                         rng=np.random.default_rng(0))
    trips = model.generate(75_000, 1, WEDNESDAY, np.random.default_rng(10))
    share = trips["pickup_zone"].value_counts(normalize=True)
    real = sample["pickup_zone"].value_counts(normalize=True)
    both = real.index[:30]
    assert np.corrcoef(share.reindex(both, fill_value=0), real[both])[0, 1] > 0.95
    pairs = set(zip(sample["pickup_zone"], sample["dropoff_zone"], strict=True))
    generated = list(zip(trips["pickup_zone"], trips["dropoff_zone"], strict=True))
    unseen = np.mean([p not in pairs for p in generated])
    assert 0.02 < unseen < 0.3  # smoothing 0.1 puts ~10% of the mass on the prior


def test_lengths_and_durations_are_consistent_with_the_sample(data_dir, model, zones):
    sample, _ = load_tlc(data_dir / "tlc" / "samples" / SAMPLE_2022, start=None, zones=zones,
                         rng=np.random.default_rng(0))
    trips = model.generate(75_000, 1, WEDNESDAY, np.random.default_rng(11))
    for col in ("trip_distance_mi", "trip_duration_s"):
        assert trips[col].median() == pytest.approx(sample[col].median(), rel=0.15)
        assert (trips[col] > 0).all()
    real, synthetic = fit_correction(sample), fit_correction(trips)
    assert synthetic.correction_factor == pytest.approx(real.correction_factor, rel=0.05)
    assert synthetic.speed_mph == pytest.approx(real.speed_mph, rel=0.1)
    assert synthetic.r2 > 0.8
    lat, lon = trips["pickup_lat"].to_numpy(), trips["pickup_lon"].to_numpy()
    assert (zones.label(lat[:2000], lon[:2000]) == trips["pickup_zone"][:2000]).mean() > 0.99


def test_same_seed_same_trips(model):
    a = model.generate(5_000, 2, WEDNESDAY, np.random.default_rng(3))
    b = model.generate(5_000, 2, WEDNESDAY, np.random.default_rng(3))
    c = model.generate(5_000, 2, WEDNESDAY, np.random.default_rng(4))
    pd.testing.assert_frame_equal(a, b)
    assert len(a) != len(c) or not np.allclose(a["pickup_lat"], c["pickup_lat"])


def test_start_off_the_hour_keeps_the_window(model):
    trips = model.generate(20_000, 1, datetime(2024, 5, 1, 6, 30), np.random.default_rng(5))
    assert trips["request_time_s"].between(0, 86400).all()
    assert abs(len(trips) - 20_000) < 5 * np.sqrt(20_000)


def test_learn_from_a_coordinate_trip_table(data_dir, zones):
    path = data_dir / "tlc" / "samples" / "yellow_tripdata_2015-01_sample1k.csv"
    sample, report = load_tlc(path, start=None, rng=np.random.default_rng(0))
    with pytest.raises(EvsumoError, match="start datetime"):
        learn_demand(sample, zones)
    model = learn_demand(sample, zones, start=report.start, manhattan_only=True)
    trips = model.generate(10_000, 1, WEDNESDAY, np.random.default_rng(6))
    assert set(trips["pickup_zone"]) <= set(zones.borough_ids("Manhattan"))


def test_bad_requests_are_readable_errors(model):
    with pytest.raises(EvsumoError, match="trips per day"):
        model.generate(0, 1, WEDNESDAY, np.random.default_rng(0))


def peak_per_daily_trip(trips: pd.DataFrame, days: int) -> float:
    return peak_concurrent_trips(trips) / (len(trips) / days)


def test_synthetic_days_have_the_samples_peak_to_volume_ratio(data_dir, zones):
    # The fleet of the paper scenarios is the peak of concurrent trips. Three Wednesday-Friday
    # days at the paper's volume, learned from the 2025 sample (the paper scenarios' sample),
    # must peak like the sample's own trips redrawn onto the same days. Before the slow-donor
    # rule and the hourly OD tables the synthetic peak was 15% too high (docs/demand.md).
    sample, report = load_tlc(data_dir / "tlc" / "samples" / SAMPLE_2025, start=None,
                              zones=zones, rng=np.random.default_rng(0))
    model = learn_demand(sample, zones, start=report.start)
    seeds = range(3)
    synthetic = np.mean([peak_per_daily_trip(model.generate(
        PAPER_TRIPS_PER_DAY, 3, WEDNESDAY, np.random.default_rng(s)), 3) for s in seeds])
    real = np.mean([peak_per_daily_trip(resample_days(
        sample, report.start, PAPER_TRIPS_PER_DAY, 3, WEDNESDAY, np.random.default_rng(s)), 3)
        for s in seeds])
    assert synthetic == pytest.approx(real, rel=0.05)


def test_resample_days_keeps_day_types_hours_and_durations():
    start = datetime(2024, 5, 3)  # a Friday: the sample's weekday trips, then its weekend ones
    sample = pd.DataFrame({"request_time_s": [8.5 * 3600, 5 * 86400 + 20.5 * 3600],
                           "trip_duration_s": [600.0, 1200.0]})  # Mon 08:30, Sat 20:30
    days = resample_days(sample, datetime(2024, 4, 29), 1000, 3, start, np.random.default_rng(0))
    day = (days["request_time_s"] // 86400).astype(int)
    hour = (days["request_time_s"] // 3600 % 24).astype(int)
    assert set(zip(day, hour, days["trip_duration_s"], strict=True)) == {
        (0, 8, 600.0), (1, 20, 1200.0), (2, 20, 1200.0)}
    assert days["request_time_s"].is_monotonic_increasing
    assert abs(len(days) - 3000) < 5 * np.sqrt(3000)
    with pytest.raises(EvsumoError, match="trip_duration_s"):
        resample_days(sample.drop(columns="trip_duration_s"), start, 10, 1, start,
                      np.random.default_rng(0))


def test_peak_concurrent_trips_by_hand():
    trips = pd.DataFrame({"request_time_s": [0.0, 5.0, 10.0, 30.0],
                          "trip_duration_s": [10.0, 10.0, 10.0, 1.0]})
    assert peak_concurrent_trips(trips) == 2  # the first ends at 10 as the third starts
    with pytest.raises(EvsumoError, match="trip_duration_s"):
        peak_concurrent_trips(trips.drop(columns="trip_duration_s"))


def test_peak_concurrent_trips_against_brute_force():
    rng = np.random.default_rng(12)
    start = np.sort(rng.uniform(0, 1000, 300))
    duration = rng.exponential(60, 300)
    trips = pd.DataFrame({"request_time_s": start, "trip_duration_s": duration})
    probes = np.concatenate([start, start + duration])
    active = ((start[None, :] <= probes[:, None])
              & (probes[:, None] < start[None, :] + duration[None, :])).sum(axis=1)
    assert peak_concurrent_trips(trips) == active.max()


def test_cli_synth(tmp_path, data_dir, capsys):
    import argparse

    from evsumo.cli import data as cli_data

    parser = argparse.ArgumentParser(prog="evsumo")
    cli_data.register(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "syn.parquet"
    args = parser.parse_args([
        "data", "synth", "--from", str(data_dir / "tlc" / "samples" / SAMPLE_2022),
        "--trips-per-day", "2000", "--days", "2", "--out", str(out),
        "--zones", str(data_dir / "tlc" / "taxi_zones")])
    assert args.func(args) == 0
    trips = pd.read_parquet(out)
    assert abs(len(trips) - 4000) < 5 * np.sqrt(4000)
    assert f"peak concurrent trips {peak_concurrent_trips(trips):,}" in capsys.readouterr().out
