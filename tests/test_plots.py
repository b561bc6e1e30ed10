"""The run plots and the compare report's tables: clock time, titles, legends, backdrops, counts."""

from __future__ import annotations

import re

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from evsumo.compare import report
from evsumo.compare.tables import kpis_side_by_side
from evsumo.network.build import grid_network
from evsumo.output import plots
from evsumo.output.recorder import SAMPLE_COLUMNS
from evsumo.scenario import scenario_from_dict
from evsumo.view.backdrop import (
    OSM_ATTRIBUTION,
    backdrop_for,
    bounds_of,
    network_backdrop,
    zone_backdrop,
)

MIDTOWN = (40.74, 40.77, -74.0, -73.97)


def _scenario(**extra):
    data = {"name": "clocked", "start": "2024-05-01T08:00:00", "duration_h": 2.0,
            "matching": {"policy": "power_of_d", "d": 3.0}, "charging": {"threshold": "night"}}
    data.update(extra)
    return scenario_from_dict(data)


def _samples(hours: float = 2.0) -> pd.DataFrame:
    t = np.arange(0.0, hours * 3600 + 1, 60.0)
    df = pd.DataFrame({c: np.full(t.size, 5.0) for c in SAMPLE_COLUMNS})
    df["time_s"], df["avg_soc"] = t, 0.8
    return df


def _trips(n: int = 50) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    return pd.DataFrame({"request_time_s": np.sort(rng.uniform(0, 7200, n)),
                         "requested_s": rng.uniform(300, 900, n),
                         "pickup_lat": rng.uniform(40.745, 40.765, n),
                         "pickup_lon": rng.uniform(-73.995, -73.975, n)})


def _outside(legend, ax) -> bool:
    box, area = legend.get_window_extent(), ax.get_window_extent()
    return box.x0 >= area.x1 or box.y1 <= area.y0 or box.x1 <= area.x0 or box.y0 >= area.y1


def test_stack_plot_has_local_clock_time_a_naming_title_and_the_legend_outside():
    fig = plots.stack_figure(_samples(), _trips(), _scenario())
    fig.canvas.draw()
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert labels and all(re.fullmatch(r"Wed \d\d:\d\d", text) for text in labels), labels
    assert "Wed 08:00" in labels and "Wed 10:00" in labels  # 2024-05-01 was a Wednesday
    title = ax.get_title()
    for part in ("clocked", "power_of_d (d=3)", "night", "teleport travel"):
        assert part in title, title
    assert _outside(ax.get_legend(), ax)
    plt.close(fig)


def test_titles_name_the_sumo_model_and_network(tmp_path):
    net = tmp_path / "grid.net.xml"
    net.write_text("<net/>")  # scenario loading checks the input exists; the title only names it
    scenario = _scenario(travel={"model": "sumo"}, sumo={"net": str(net), "mode": "micro"})
    assert "SUMO micro on grid.net.xml travel" in plots.run_title(scenario)


def test_charger_map_without_any_backdrop_still_draws(tmp_path):
    trips = _trips()
    fig = plots.charger_figure(trips, np.array([40.75]), np.array([-73.98]), _scenario(), None)
    fig.canvas.draw()
    ax = fig.axes[0]
    assert _outside(ax.get_legend(), ax)
    assert not ax.lines  # nothing drawn under the points
    plt.close(fig)
    plots.charger_scatter(trips, np.array([40.75]), np.array([-73.98]), tmp_path / "c.png",
                          _scenario(), None)
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_network_backdrop_is_every_edge_of_the_grid(tmp_path):
    net = grid_network(tmp_path / "grid.net.xml", 3, 200.0)
    backdrop = network_backdrop(net)
    lines = int(np.isnan(backdrop.lon).sum())
    assert lines == 24  # a 3×3 grid: 12 streets, both directions
    assert backdrop.attribution == OSM_ATTRIBUTION
    lat, lon = backdrop.lat[np.isfinite(backdrop.lat)], backdrop.lon[np.isfinite(backdrop.lon)]
    assert 40.74 < lat.min() < lat.max() < 40.77 and -74.0 < lon.min() < lon.max() < -73.97
    scenario = _scenario(travel={"model": "sumo"}, sumo={"net": str(net)})
    fig = plots.charger_figure(_trips(), np.array([40.75]), np.array([-73.98]), scenario,
                               backdrop_for(scenario, MIDTOWN, "network"))
    assert any(line.get_label() == f"SUMO network {net.name}" for line in fig.axes[0].lines)
    assert OSM_ATTRIBUTION in [t.get_text() for t in fig.axes[0].texts]
    plt.close(fig)


@pytest.mark.data
def test_zone_backdrop_outlines_the_zones_in_view(data_dir):
    backdrop = zone_backdrop(MIDTOWN, data_dir / "tlc" / "taxi_zones")
    assert np.isnan(backdrop.lon).sum() >= 15  # Midtown is cut into many zones
    finite = np.isfinite(backdrop.lon)
    assert MIDTOWN[2] - 1e-9 <= backdrop.lon[finite].min()
    assert backdrop.lon[finite].max() <= MIDTOWN[3] + 1e-9
    shp = zone_backdrop(MIDTOWN, data_dir / "tlc" / "taxi_zones" / "taxi_zones.shp")
    assert abs(np.nanmean(shp.lat) - np.nanmean(backdrop.lat)) < 1e-3  # EPSG:2263, reprojected
    fig = plots.charger_figure(_trips(), np.array([40.75]), np.array([-73.98]), _scenario(),
                               backdrop)
    assert any(line.get_label() == "taxi-zone outlines" for line in fig.axes[0].lines)
    plt.close(fig)


def test_bounds_of_widens_and_refuses_nothing_finite():
    assert bounds_of([40.75, 40.76], [-73.99, -73.98], margin=0.01) == pytest.approx(
        (40.74, 40.77, -74.0, -73.97))
    with pytest.raises(Exception, match="no finite coordinates"):
        bounds_of([np.nan], [np.nan])


def test_report_tables_show_counts_as_integers_and_readable_headings():
    teleport = {"requests": 1234, "completed": 1000, "service_level": 81.04, "fleet_size": 50}
    sumo = {"requests": 1234, "completed": 990, "service_level": 80.22, "fleet_size": 50}
    text = report._table_html(kpis_side_by_side(teleport, sumo))
    assert "1,234" in text and "1,234.000" not in text and "-10" in text
    assert "81.040" in text
    assert "SUMO − teleport" in text and "sumo_minus_teleport" not in text
    assert ">KPI<" in text and "Requests simulated" in text
    by_hour = pd.DataFrame({"hour": [7, 8], "legs": [90.0, 47.0], "ratio_median": [0.5, 0.6]})
    text = report._table_html(by_hour)
    assert "07:00" in text and ">90<" in text and "median ratio" in text
