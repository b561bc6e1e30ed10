"""The Haversine estimate: its fused path for a request's few cars gives the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from evsumo.geo import haversine_mi


@pytest.mark.parametrize("n", [1, 2, 3, 17, 250, 2101])
def test_cars_to_a_point_or_to_as_many_points_give_the_broadcast_formulas_bits(n):
    # 1-D cars against one point (a request) or n points (cars to their stations) take the
    # fused path; the same cars as a column take the broadcasting formula, the reference
    rng = np.random.default_rng(n)
    lat0, lon0 = rng.uniform(40.5, 40.95, n), rng.uniform(-74.25, -73.7, n)
    lat0[: n // 3] = 40.71           # some cars at the point itself: a distance of zero
    lon0[: n // 3] = -73.99
    for lat1, lon1 in [(np.float64(40.71), np.float64(-73.99)), (40.71, -73.99),
                       (rng.uniform(40.5, 40.95, n), rng.uniform(-74.25, -73.7, n))]:
        fused = haversine_mi(lat0, lon0, lat1, lon1)
        column = lat1 if np.ndim(lat1) == 0 else np.asarray(lat1)[:, None]
        column_lon = lon1 if np.ndim(lon1) == 0 else np.asarray(lon1)[:, None]
        reference = haversine_mi(lat0[:, None], lon0[:, None], column, column_lon)
        reference = reference[:, 0].copy()
        assert fused.shape == (n,) and fused.dtype == np.float64
        assert fused.tobytes() == reference.tobytes()


def test_anywhere_on_earth_too():
    rng = np.random.default_rng(1)
    lat0, lon0 = rng.uniform(-90, 90, 500), rng.uniform(-180, 180, 500)
    lat1, lon1 = rng.uniform(-90, 90, 500), rng.uniform(-180, 180, 500)
    fused = haversine_mi(lat0, lon0, lat1, lon1)
    reference = haversine_mi(lat0[:, None], lon0[:, None], lat1[:, None], lon1[:, None])[:, 0]
    reference = reference.copy()
    assert fused.tobytes() == reference.tobytes()
    assert 0 <= fused.min() and fused.max() <= np.pi * 3958.7613 * 1.000001
