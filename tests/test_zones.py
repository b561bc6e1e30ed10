"""Taxi zones: both file formats, lookups against the TLC table, sampling and labelling."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import shapely

from evsumo.demand.zones import TaxiZones, cache_file, find_zones_file
from evsumo.errors import EvsumoError


@pytest.fixture(scope="module")
def zones(data_dir) -> TaxiZones:
    return TaxiZones.load(data_dir / "tlc" / "taxi_zones" / "taxi_zones.geojson")


def l_shape_zones() -> TaxiZones:
    """Zone 1: an L of three unit squares (lon/lat degrees); zone 2: a square with a hole."""
    ell = shapely.Polygon([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)])
    hole = [(6, 1), (7, 1), (7, 2), (6, 2)]
    ring = shapely.Polygon([(5, 0), (8, 0), (8, 3), (5, 3)], holes=[hole])
    return TaxiZones.from_geometries([1, 2], ["L", "Ring"], ["A", "B"], [ell, ring])


def test_shapefile_and_geojson_agree(data_dir, zones):
    shp = TaxiZones.load(data_dir / "tlc" / "taxi_zones" / "taxi_zones.shp")
    assert len(shp) == len(zones) == 263
    assert (shp.ids == zones.ids).all()
    assert (shp.names == zones.names).all() and (shp.boroughs == zones.boroughs).all()
    differ = shapely.area(shapely.symmetric_difference(shp.geometries, zones.geometries))
    assert differ.max() < 1e-10 * shapely.area(zones.geometries).min()


def test_ids_follow_objectid_like_the_lookup_table(data_dir, zones):
    lookup = pd.read_csv(data_dir / "tlc" / "taxi_zones" / "taxi_zone_lookup.csv")
    lookup = lookup[lookup["LocationID"] <= 263]
    assert [zones.name(i) for i in lookup["LocationID"]] == lookup["Zone"].tolist()
    assert [zones.borough(i) for i in lookup["LocationID"]] == lookup["Borough"].tolist()
    assert zones.name(57) == "Corona" and zones.name(56) == "Corona"
    assert zones.id_of("jfk airport") == 132
    assert len(zones.borough_ids("Manhattan")) == (lookup["Borough"] == "Manhattan").sum()
    assert not zones.known([264, 265, 0, -1]).any()


def test_sampled_points_fall_inside_their_zone(zones):
    rng = np.random.default_rng(1)
    ids = np.repeat(zones.ids, 40)
    lat, lon = zones.sample_points(ids, rng)
    polygons = zones.geometries[np.searchsorted(zones.ids, ids)]
    assert shapely.contains_xy(polygons, lon, lat).all()
    assert (zones.label(lat, lon) == ids).mean() > 0.999  # borders overlap by rounding only


def test_sampling_is_uniform_and_avoids_holes():
    fake = l_shape_zones()
    rng = np.random.default_rng(2)
    lat, lon = fake.sample_points(np.full(30_000, 1), rng)
    upper_arm = (lat > 1).mean()  # one of the L's three unit squares
    assert abs(upper_arm - 1 / 3) < 4 * np.sqrt(2 / 9 / 30_000)
    lat, lon = fake.sample_points(np.full(5_000, 2), rng)
    in_hole = (lon > 6) & (lon < 7) & (lat > 1) & (lat < 2)
    assert not in_hole.any()
    assert ((lon >= 5) & (lon <= 8) & (lat >= 0) & (lat <= 3)).all()


def test_label_marks_points_outside_every_zone():
    fake = l_shape_zones()
    labels = fake.label([0.5, 1.5, 0.5, 1.5, np.nan], [0.5, 0.5, 6.5, 1.5, 0.0])
    assert labels.tolist() == [1, 1, 2, -1, -1]


def test_unknown_ids_are_a_readable_error():
    fake = l_shape_zones()
    with pytest.raises(EvsumoError, match="unknown taxi zone"):
        fake.sample_points([1, 264], np.random.default_rng(0))
    with pytest.raises(EvsumoError, match="unknown borough"):
        fake.borough_ids("Manhattan")


def test_subset_keeps_only_the_borough(zones):
    manhattan = zones.subset(zones.borough_ids("Manhattan"))
    assert set(manhattan.boroughs) == {"Manhattan"}
    assert shapely.contains_xy(manhattan.union(), -73.9855, 40.7580)  # Times Square
    assert not shapely.contains_xy(manhattan.union(), -73.9442, 40.6782)  # Brooklyn


def test_find_zones_file(data_dir, tmp_path, monkeypatch):
    assert find_zones_file(data_dir / "tlc" / "taxi_zones").name == "taxi_zones.geojson"
    monkeypatch.setenv("EVSUMO_DATA", str(data_dir))
    assert find_zones_file().name == "taxi_zones.geojson"
    with pytest.raises(EvsumoError, match="no taxi_zones"):
        find_zones_file(tmp_path)
    monkeypatch.delenv("EVSUMO_DATA")
    with pytest.raises(EvsumoError, match="EVSUMO_DATA"):
        find_zones_file()
    (tmp_path / "bad.geojson").write_text("{not json")
    with pytest.raises(EvsumoError, match="cannot read taxi zones"):
        TaxiZones.load(tmp_path / "bad.geojson")


def test_zones_come_back_from_the_cache_bit_for_bit(data_dir, tmp_path, monkeypatch):
    monkeypatch.setenv("EVSUMO_CACHE", str(tmp_path / "cache"))
    path = data_dir / "tlc" / "taxi_zones" / "taxi_zones.geojson"
    first = TaxiZones.load(path)
    cached = cache_file(path)
    assert cached.is_file() and cached.parent == tmp_path / "cache" / "zones"
    again = TaxiZones.load(path)
    assert again.names.tolist() == first.names.tolist()
    assert again.boroughs.tolist() == first.boroughs.tolist()
    np.testing.assert_array_equal(again.ids, first.ids)
    assert shapely.to_wkb(again.geometries).tolist() == shapely.to_wkb(first.geometries).tolist()
    for ours, theirs in zip(again._triangles, first._triangles, strict=True):
        np.testing.assert_array_equal(ours, theirs)
    zones = np.array([4, 13, 100, 261] * 50)
    for a, b in zip(again.sample_points(zones, np.random.default_rng(3)),
                    first.sample_points(zones, np.random.default_rng(3)), strict=True):
        np.testing.assert_array_equal(a, b)
    cached.write_bytes(b"not an npz")  # damaged: rebuilt from the file
    assert TaxiZones.load(path).names.tolist() == first.names.tolist()
    assert np.load(cached)["ids"].size == len(first)


def test_zones_load_when_the_cache_cannot_be_written(data_dir, tmp_path, monkeypatch):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setenv("EVSUMO_CACHE", str(blocked))  # the cache folder cannot be made
    assert len(TaxiZones.load(data_dir / "tlc" / "taxi_zones" / "taxi_zones.geojson")) == 263
