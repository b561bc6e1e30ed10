"""The Haversine estimate: every vectorised path gives the single-pair formula's bits."""

from __future__ import annotations

import numpy as np
import pytest

from evsumo.geo import haversine_mi, haversine_mi_scalar, manhattan_mi, manhattan_mi_scalar


def _scalar(f, lat0, lon0, lat1, lon1) -> np.ndarray:
    return np.array([f(*p) for p in np.broadcast(lat0, lon0, lat1, lon1)])


@pytest.mark.parametrize("n", [1, 2, 3, 17, 250, 2101])
def test_cars_to_a_point_or_to_as_many_points_give_the_single_pair_bits(n):
    # 1-D cars against one point (a request) or n points (cars to their stations) take the
    # compiled kernels; a drive's miles come from the scalar formula: they must agree exactly
    rng = np.random.default_rng(n)
    lat0, lon0 = rng.uniform(40.5, 40.95, n), rng.uniform(-74.25, -73.7, n)
    lat0[: n // 3] = 40.71           # some cars at the point itself: a distance of zero
    lon0[: n // 3] = -73.99
    for lat1, lon1 in [(np.float64(40.71), np.float64(-73.99)), (40.71, -73.99),
                       (rng.uniform(40.5, 40.95, n), rng.uniform(-74.25, -73.7, n))]:
        fast = haversine_mi(lat0, lon0, lat1, lon1)
        assert fast.shape == (n,) and fast.dtype == np.float64
        assert fast.tobytes() == _scalar(haversine_mi_scalar, lat0, lon0, lat1, lon1).tobytes()


def test_broadcasting_and_odd_layouts_give_the_same_bits():
    rng = np.random.default_rng(2)
    lat, lon = rng.uniform(40.5, 40.95, (2, 40)), rng.uniform(-74.25, -73.7, (2, 40))
    grid = haversine_mi(lat[0][:, None], lon[0][:, None], lat[1][None, :], lon[1][None, :])
    assert grid.shape == (40, 40)
    expected = _scalar(haversine_mi_scalar, lat[0][:, None], lon[0][:, None], lat[1], lon[1])
    assert grid.ravel().tobytes() == expected.tobytes()
    strided = haversine_mi(lat[:, ::2][0], lon[:, ::2][0], lat[1, 0], lon[1, 0])   # a view
    assert strided.tobytes() == grid[::2, 0].copy().tobytes()
    ints = haversine_mi(np.array([40, 41]), np.array([-74, -73]), 40.5, -73.5)   # int input
    assert np.allclose(ints, [haversine_mi_scalar(40, -74, 40.5, -73.5),
                              haversine_mi_scalar(41, -73, 40.5, -73.5)])


def test_manhattan_matches_its_scalar_formula():
    rng = np.random.default_rng(3)
    lat0, lon0 = rng.uniform(40.5, 40.95, 300), rng.uniform(-74.25, -73.7, 300)
    fast = manhattan_mi(lat0, lon0, 40.75, -73.98)
    expected = _scalar(manhattan_mi_scalar, lat0, lon0, 40.75, -73.98)
    assert fast.tobytes() == expected.tobytes()


def test_anywhere_on_earth_too():
    rng = np.random.default_rng(1)
    lat0, lon0 = rng.uniform(-90, 90, 500), rng.uniform(-180, 180, 500)
    lat1, lon1 = rng.uniform(-90, 90, 500), rng.uniform(-180, 180, 500)
    fast = haversine_mi(lat0, lon0, lat1, lon1)
    assert fast.tobytes() == _scalar(haversine_mi_scalar, lat0, lon0, lat1, lon1).tobytes()
    assert 0 <= fast.min() and fast.max() <= np.pi * 3958.7613
    assert haversine_mi(0.0, 0.0, 0.0, 180.0) == pytest.approx(np.pi * 3958.7613)


def test_uniform_points_use_the_c_librarys_arcsine():
    # np.arcsin's AVX-512 kernel gives other last bits than math.asin (the C library's)
    import math

    from evsumo.geo import uniform_on_sphere

    rng, again = np.random.default_rng(3), np.random.default_rng(3)
    lat, lon = uniform_on_sphere(5000, (40.70, 40.80, -74.02, -73.93), rng)
    z = again.uniform(math.sin(math.radians(40.70)), math.sin(math.radians(40.80)), 5000)
    assert lat.tolist() == [math.degrees(math.asin(v)) for v in z.tolist()]
    assert ((lat >= 40.70) & (lat <= 40.80)).all() and ((lon >= -74.02) & (lon <= -73.93)).all()
