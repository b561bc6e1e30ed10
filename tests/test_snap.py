"""Snapping latitude/longitude onto drivable lanes: exact on roads, far points dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sumolib

from evsumo.errors import EvsumoError
from evsumo.network.build import build_network
from evsumo.travel.sumo_snap import RoadIndex

pytestmark = pytest.mark.sumo


@pytest.fixture(scope="module")
def grid_index(grid) -> tuple[RoadIndex, object]:
    net = sumolib.net.readNet(str(grid))
    return RoadIndex(net), net


def test_point_on_an_edge_snaps_onto_it(grid_index):
    index, net = grid_index
    edge = net.getEdge("A0A1")
    lane = edge.getLanes()[0]
    x, y = sumolib.geomhelper.positionAtShapeOffset(lane.getShape(), 80.0)
    lon, lat = net.convertXY2LonLat(x, y)
    snapped = index.snap([lat], [lon], 50.0)
    assert snapped.result.ok[0] and snapped.result.offset_m[0] < 0.01
    assert index.edge_ids[snapped.edge[0]] == "A0A1"
    assert snapped.pos[0] == pytest.approx(80.0, abs=0.5)
    assert (snapped.result.lat[0], snapped.result.lon[0]) == pytest.approx((lat, lon), abs=1e-6)


def test_offset_point_moves_the_right_distance(grid_index):
    index, net = grid_index
    lane = net.getEdge("A0A1").getLanes()[0]  # vertical edge (x constant)
    x, y = sumolib.geomhelper.positionAtShapeOffset(lane.getShape(), 100.0)
    lon, lat = net.convertXY2LonLat(x + 30.0, y)  # east of the northbound lane
    snapped = index.snap(lat, lon, 50.0)
    assert snapped.result.ok and snapped.result.offset_m == pytest.approx(30.0, abs=0.5)
    assert index.edge_ids[snapped.edge] == "A0A1"


def test_far_and_invalid_points_are_dropped_and_reported(grid_index):
    index, net = grid_index
    lon0, lat0 = net.convertXY2LonLat(300.0, 300.0)
    lat = np.array([lat0, lat0 + 0.05, np.nan, lat0])
    lon = np.array([lon0, lon0, lon0, lon0 - 0.05])
    snapped = index.snap(lat, lon, 200.0)
    assert snapped.result.ok.tolist() == [True, False, False, False]
    assert snapped.report.dropped == 3 and snapped.report.points == 4
    assert "dropped 3" in snapped.report.summary()
    # dropped points are not moved
    assert snapped.result.lat[1] == lat[1] and snapped.result.lon[3] == lon[3]
    assert (snapped.edge[1:] == -1).all()


def test_vectorised_shapes_and_roundtrip(grid_index):
    index, _ = grid_index
    rng = np.random.default_rng(0)
    edges = rng.integers(0, len(index.edge_ids), 50)
    pos = rng.uniform(0.2, 0.8, 50) * index.edge_length[edges]
    pts = np.array([index.latlon_at(index.edge_ids[e], p) for e, p in zip(edges, pos, strict=True)])
    snapped = index.snap(pts[:, 0].reshape(5, 10), pts[:, 1].reshape(5, 10), 10.0)
    assert snapped.result.ok.shape == (5, 10) and snapped.result.ok.all()
    assert np.abs(snapped.pos.ravel() - pos).max() < 0.5
    assert (snapped.edge.ravel() == edges).all()


def test_network_without_georeference_is_an_error(tmp_path):
    from evsumo.network.build import run_sumo_tool, sumo_binary

    out = tmp_path / "plain.net.xml"
    run_sumo_tool([sumo_binary("netgenerate"), "--grid", "--grid.number", "3",
                   "--output-file", str(out)], tmp_path / "log")
    with pytest.raises(EvsumoError, match="geo-reference"):
        RoadIndex(sumolib.net.readNet(str(out)))


@pytest.mark.data
def test_real_extract_snaps_trips(tmp_path, data_dir):
    osm = data_dir / "osm" / "midtown-2025-01-25.osm.gz"
    if not osm.exists():
        pytest.skip(f"{osm} not present")
    net = sumolib.net.readNet(str(build_network("midtown", osm=osm, root=tmp_path).net))
    index = RoadIndex(net)
    rng = np.random.default_rng(1)
    lat, lon = rng.uniform(40.740, 40.755, 2000), rng.uniform(-74.00, -73.975, 2000)
    inside = index.snap(lat, lon, 200.0)
    assert inside.report.dropped == 0 and inside.report.p95_offset_m < 100
    outside = index.snap([40.80, 40.60], [-73.95, -74.10], 200.0)  # Harlem, the bay
    assert outside.report.dropped == 2


def test_many_points_along_edges_have_each_points_bits(grid_index):
    # latlon_many projects all points in one call; each must equal the one-point formula
    index, _ = grid_index
    rng = np.random.default_rng(4)
    edges = rng.integers(0, len(index.edge_ids), 200)
    pos = rng.uniform(-5.0, 1.1, 200) * index.edge_length[edges]   # some before, some past it
    lat, lon = index.latlon_many([index.edge_ids[e] for e in edges], pos.tolist())
    for k, (e, p) in enumerate(zip(edges.tolist(), pos.tolist(), strict=True)):
        shape = index._shapes[e]
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*(shape[1:] - shape[:-1]).T))])
        along = float(np.clip(p / index._scale[e], 0.0, cum[-1]))
        one = np.array([np.interp(along, cum, shape[:, 0]), np.interp(along, cum, shape[:, 1])])
        one_lat, one_lon = index.to_latlon(one)
        assert (lat[k], lon[k]) == (one_lat[0], one_lon[0])
        assert index.latlon_at(index.edge_ids[e], p) == (lat[k], lon[k])


def test_a_point_along_a_polyline_has_np_interps_bits():
    # latlon_many walks shapes in Python; curved edges (many points, repeated points) included
    from evsumo.travel.sumo_snap import _point_along, _shape_along

    rng = np.random.default_rng(11)
    for n in (2, 3, 7, 13):
        for _ in range(50):
            shape = np.cumsum(rng.normal(0.0, 40.0, (n, 2)), axis=0)  # near 0: every bit shows
            if n > 2:
                shape[n // 2] = shape[n // 2 - 1]     # a zero-length segment
            cum, xs, ys = _shape_along(shape)
            ms = [*rng.uniform(0.0, cum[-1], 20).tolist(), *cum, 0.0, cum[-1]]
            for m in ms:
                want = (np.interp(m, cum, shape[:, 0]), np.interp(m, cum, shape[:, 1]))
                assert _point_along(cum, xs, ys, m) == want
            nan = _point_along(cum, xs, ys, math.nan)   # np.interp's NaN, not an IndexError
            assert np.isnan(nan).all() and np.isnan(np.interp(math.nan, cum, shape[:, 0]))
