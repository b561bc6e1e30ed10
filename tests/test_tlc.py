"""TLC loader: both schemas, per-filter drop counts, real samples, malformed input."""

from __future__ import annotations

from datetime import datetime

import numpy as np
import pandas as pd
import pytest
import shapely

from evsumo.demand.tlc import load_tlc
from evsumo.demand.zones import TaxiZones
from evsumo.errors import EvsumoError

START = datetime(2024, 5, 1)
END = datetime(2024, 5, 2)


@pytest.fixture(scope="module")
def fake_zones() -> TaxiZones:
    """Zone 1 (Manhattan) and zone 2 (Brooklyn): small boxes in the right places."""
    box1 = shapely.box(-73.99, 40.74, -73.97, 40.76)
    box2 = shapely.box(-73.96, 40.66, -73.94, 40.68)
    return TaxiZones.from_geometries([1, 2], ["Mid", "Park"], ["Manhattan", "Brooklyn"],
                                     [box1, box2])


@pytest.fixture(scope="module")
def zones(data_dir) -> TaxiZones:
    return TaxiZones.load(data_dir / "tlc" / "taxi_zones")


def row(pickup, minutes, miles, pu=1, do=1):
    """One 2024-schema record: pickup time text, duration in minutes, distance, zones."""
    t0 = pd.Timestamp(pickup)
    return {"VendorID": 2, "tpep_pickup_datetime": t0,
            "tpep_dropoff_datetime": t0 + pd.Timedelta(minutes=minutes),
            "passenger_count": 1.0, "trip_distance": miles, "PULocationID": pu,
            "DOLocationID": do, "fare_amount": 10.0}


#: (rows, the filter that must drop them)
CASES = [
    ([row("2024-05-01 08:00", 10, 2.0), row("2024-05-01 09:30", 20, 3.0),
      row("2024-05-01 23:59:59", 5, 1.0, 1, 2)], None),
    ([row("2024-05-01 10:00", 10, np.nan)], "missing or unparsable values"),
    ([row("2024-04-30 23:59", 10, 2.0), row("2024-04-30 12:00", 10, 2.0)],
     "pickup before start"),
    ([row("2024-05-02 00:00", 10, 2.0)], "pickup at or after end"),
    ([row("2024-05-01 11:00", 10, 2.0, 264, 1), row("2024-05-01 11:00", 10, 2.0, 1, 265),
      row("2024-05-01 11:00", 10, 2.0, 7, 1)], "unknown zone (264/265 or no polygon)"),
    ([row("2024-05-01 12:00", -3, 2.0)], "dropoff before pickup"),
    ([row("2024-05-01 12:00", 0, 2.0)], "zero duration"),
    ([row("2024-05-01 12:00", 200, 2.0)], "duration above 3 h"),
    ([row("2024-05-01 13:00", 10, 0.0), row("2024-05-01 13:00", 10, -1.0)],
     "non-positive distance"),
    ([row("2024-05-01 14:00", 6, 9.0)], "speed above 80 mph"),  # 90 mph
]


def hand_built(tmp_path, fmt: str):
    rows = [r for rows, _ in CASES for r in rows]
    frame = pd.DataFrame(rows).sample(frac=1.0, random_state=3)  # unsorted, like real files
    path = tmp_path / f"yellow.{fmt}"
    if fmt == "parquet":
        frame.astype({"PULocationID": "int32", "DOLocationID": "int32"}).to_parquet(path)
    else:
        frame.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_each_filter_counts_its_rows(tmp_path, fake_zones, fmt):
    path = hand_built(tmp_path, fmt)
    trips, report = load_tlc(path, start=START, end=END, zones=fake_zones,
                             rng=np.random.default_rng(0))
    expected = {name: len(rows) for rows, name in CASES if name}
    assert {k: v for k, v in report.drops.items() if v} == expected
    assert report.rows_read == sum(len(rows) for rows, _ in CASES)
    assert report.rows_kept == len(trips) == 3
    assert trips["request_time_s"].tolist() == [8 * 3600, 9.5 * 3600, 86399]
    assert trips["trip_duration_s"].tolist() == [600, 1200, 300]
    assert trips["trip_distance_mi"].tolist() == [2.0, 3.0, 1.0]
    assert trips["dropoff_zone"].tolist() == [1, 1, 2]
    assert "speed above 80 mph" in report.to_text()


def test_manhattan_only_needs_both_ends(tmp_path, fake_zones):
    trips, report = load_tlc(hand_built(tmp_path, "parquet"), start=START, end=END,
                             zones=fake_zones, rng=np.random.default_rng(0),
                             manhattan_only=True)
    assert report.drops["an end outside Manhattan"] == 1
    assert len(trips) == 2


def coordinate_file(tmp_path, outlier_lat=40.95):
    """20 coordinate-schema trips (2015 names); one 0/0 and one far-north pickup."""
    n = 20
    t0 = pd.Timestamp("2015-01-10 12:00")
    frame = pd.DataFrame({
        "tpep_pickup_datetime": [str(t0 + pd.Timedelta(minutes=i)) for i in range(n)],
        "tpep_dropoff_datetime": [str(t0 + pd.Timedelta(minutes=i + 10)) for i in range(n)],
        "trip_distance": 1.5,
        "pickup_longitude": -73.98, "pickup_latitude": 40.75,
        "dropoff_longitude": -73.97, "dropoff_latitude": 40.75,
    })
    frame.loc[3, ["pickup_longitude", "pickup_latitude"]] = 0.0
    frame.loc[5, "pickup_latitude"] = outlier_lat
    path = tmp_path / "yellow_2015.csv"
    frame.to_csv(path)  # keeps an unnamed index column like the real sample
    return path


def test_coordinate_schema_and_percentiles(tmp_path):
    trips, report = load_tlc(coordinate_file(tmp_path), start=datetime(2015, 1, 10),
                             rng=np.random.default_rng(0), lat_percentiles=(0, 97.5))
    assert report.schema == "coordinate"
    assert report.drops["coordinates outside the NYC area (e.g. 0/0)"] == 1
    assert report.drops["latitude outside percentiles 0-97.5"] == 1
    assert len(trips) == 18 and "pickup_zone" not in trips
    assert trips["request_time_s"].iloc[0] == 12 * 3600


def test_start_none_is_midnight_of_first_pickup(tmp_path):
    trips, report = load_tlc(coordinate_file(tmp_path), start=None,
                             rng=np.random.default_rng(0))
    assert report.start == datetime(2015, 1, 10)
    assert trips["request_time_s"].min() == 12 * 3600


def test_bigquery_names_and_offset_are_local_time(tmp_path, fake_zones):
    path = tmp_path / "bq.csv"
    pd.DataFrame({"pickup_datetime": ["2024-05-01 08:00:00+00:00"],
                  "dropoff_datetime": ["2024-05-01 08:12:00+00:00"],
                  "trip_distance": ["2.500000000"], "pickup_location_id": [1],
                  "dropoff_location_id": [2]}).to_csv(path, index=False)
    trips, _ = load_tlc(path, start=START, zones=fake_zones, rng=np.random.default_rng(0))
    assert trips["request_time_s"].tolist() == [8 * 3600]
    assert trips["trip_duration_s"].tolist() == [720]


def test_same_seed_same_points(tmp_path, fake_zones):
    path = hand_built(tmp_path, "parquet")
    a, _ = load_tlc(path, start=START, zones=fake_zones, rng=np.random.default_rng(5))
    b, _ = load_tlc(path, start=START, zones=fake_zones, rng=np.random.default_rng(5))
    c, _ = load_tlc(path, start=START, zones=fake_zones, rng=np.random.default_rng(6))
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a["pickup_lat"], c["pickup_lat"])


def malformed(tmp_path, kind: str):
    path = tmp_path / f"{kind}.csv"
    good = {"tpep_pickup_datetime": ["2024-05-01 08:00"], "tpep_dropoff_datetime":
            ["2024-05-01 08:10"], "trip_distance": [1.0], "PULocationID": [1],
            "DOLocationID": [1]}
    if kind == "empty":
        path.write_text("")
    elif kind == "header_only":
        pd.DataFrame({k: [] for k in good}).to_csv(path, index=False)
    elif kind == "missing_column":
        pd.DataFrame({k: v for k, v in good.items() if k != "DOLocationID"}).to_csv(path)
    elif kind == "wrong_type_zone":
        pd.DataFrame(good | {"PULocationID": ["Midtown"]}).to_csv(path, index=False)
    elif kind == "wrong_type_time":
        pd.DataFrame(good | {"tpep_pickup_datetime": ["soon"]}).to_csv(path, index=False)
    elif kind == "unknown_zones_only":
        pd.DataFrame(good | {"PULocationID": [264], "DOLocationID": [265]}).to_csv(path)
    elif kind == "not_a_file":
        return tmp_path / "absent.parquet"
    elif kind == "garbage_parquet":
        path = tmp_path / "garbage.parquet"
        path.write_bytes(b"PAR1 this is not parquet")
    return path


@pytest.mark.parametrize("kind, message", [
    ("empty", "empty file"),
    ("header_only", "no trips left"),
    ("missing_column", "missing column.*DOLocationID"),
    ("wrong_type_zone", "PULocationID is not numeric"),
    ("wrong_type_time", "tpep_pickup_datetime is not a date/time"),
    ("unknown_zones_only", "no trips left.*unknown zone"),
    ("not_a_file", "not found"),
    ("garbage_parquet", "cannot read"),
])
def test_malformed_input_is_one_readable_error(tmp_path, fake_zones, kind, message):
    with pytest.raises(EvsumoError, match=f"(?s){message}") as info:
        load_tlc(malformed(tmp_path, kind), start=START, zones=fake_zones,
                 rng=np.random.default_rng(0))
    assert str(info.value).splitlines()[0]


SAMPLES = {  # file -> (schema, rows with an end in zone 264/265 per the data README)
    "yellow_tripdata_2025-02_sample5k.parquet": ("zone", 29),
    "yellow_tripdata_2022_sample10k.csv": ("zone", 189),
    "yellow_tripdata_2015-01_sample1k.csv": ("coordinate", None),
    "yellow_tripdata_2013-05-08_sample137.csv": ("coordinate", None),
}


@pytest.mark.parametrize("name", SAMPLES)
def test_real_samples_load(data_dir, zones, name):
    schema, unknown = SAMPLES[name]
    trips, report = load_tlc(data_dir / "tlc" / "samples" / name, start=None, zones=zones,
                             rng=np.random.default_rng(0))
    assert report.schema == schema
    assert report.rows_read == len(trips) + sum(report.drops.values())
    if unknown is not None:
        assert report.drops["unknown zone (264/265 or no polygon)"] == unknown
    else:
        assert report.drops["coordinates outside the NYC area (e.g. 0/0)"] == (
            20 if "2015" in name else 0)  # the README: 20 rows with a 0/0 end in 2015
    # every end lies inside the zone it is labelled with
    for end in ("pickup", "dropoff"):
        ids = trips[f"{end}_zone"].to_numpy()
        has = ids > 0
        polygons = zones.geometries[np.searchsorted(zones.ids, ids[has])]
        lon, lat = trips[f"{end}_lon"][has], trips[f"{end}_lat"][has]
        assert shapely.contains_xy(polygons, lon, lat).all()
    speed = trips["trip_distance_mi"] / (trips["trip_duration_s"] / 3600)
    assert (speed <= 80).all() and (trips["trip_distance_mi"] > 0).all()


def test_real_2022_sample_manhattan_share(data_dir, zones):
    path = data_dir / "tlc" / "samples" / "yellow_tripdata_2022_sample10k.csv"
    trips, report = load_tlc(path, start=None, zones=zones, rng=np.random.default_rng(0),
                             manhattan_only=True)
    manhattan = zones.borough_ids("Manhattan")
    assert trips["pickup_zone"].isin(manhattan).all()
    assert trips["dropoff_zone"].isin(manhattan).all()
    # the README: 82.5% of the 10,000 trips start and end in Manhattan zones (before cleaning)
    assert 0.75 < len(trips) / report.rows_read < 0.825


def run_data_cli(argv: list[str]) -> int:
    import argparse

    from evsumo.cli import data as cli_data

    parser = argparse.ArgumentParser(prog="evsumo")
    cli_data.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["data", *argv])
    return args.func(args)


def test_cli_tlc_then_calibrate(tmp_path, data_dir, capsys):
    sample = data_dir / "tlc" / "samples" / "yellow_tripdata_2025-02_sample5k.parquet"
    out = tmp_path / "trips.parquet"
    assert run_data_cli(["tlc", str(sample), "--out", str(out), "--start", "2025-02-03",
                         "--end", "2025-02-10", "--zones", str(data_dir / "tlc" / "taxi_zones")]
                        ) == 0
    text = capsys.readouterr().out
    assert "unknown zone" in text and f"wrote {len(pd.read_parquet(out)):,} trips" in text
    assert run_data_cli(["calibrate", str(out), "--out", str(tmp_path / "cal.toml"),
                         "--plot", str(tmp_path / "fit.png")]) == 0
    assert "correction factor" in capsys.readouterr().out
    assert (tmp_path / "cal.toml").exists() and (tmp_path / "fit.png").exists()
    with pytest.raises(EvsumoError, match="ISO date"):
        run_data_cli(["tlc", str(sample), "--out", str(out), "--start", "May 1st"])
    with pytest.raises(EvsumoError, match="must end in"):
        run_data_cli(["tlc", str(sample), "--out", str(tmp_path / "trips.txt")])
