"""Network build: recipe, sources, two netconvert passes, largest SCC, speed cap, cache."""

from __future__ import annotations

import argparse
import importlib.util
import shutil
from pathlib import Path

import pytest

from evsumo.cli import net as cli_net
from evsumo.errors import EvsumoError
from evsumo.network.build import (
    build_network,
    grid_network,
    load_recipe,
    net_counts,
    option_args,
    region_recipe,
)

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.sumo


@pytest.fixture
def grid(tmp_path) -> Path:
    """A 5×5 grid plus dead-end stubs (no turnarounds) that are not strongly connected."""
    return grid_network(tmp_path / "src" / "grid.net.xml", 5, 200.0,
                        extra=("--no-turnarounds", "--grid.attach-length", "100"))


def test_manhattan_recipe_is_valid():
    recipe = load_recipe(REPO / "networks" / "manhattan" / "network.toml")
    assert recipe.data_file == "osm/manhattan-drive.osm.gz"
    assert recipe.place == "Manhattan, New York, USA"
    assert recipe.speed_cap_mps == pytest.approx(11.18)
    assert "--keep-edges.by-vclass" in option_args(recipe.options)


def test_option_args():
    assert option_args({"a": True, "b": False, "c": [1, 2], "d": 3}) == [
        "--a", "--b", "false", "--c", "1,2", "--d", "3"]


def test_grid_build_keeps_largest_scc_and_caches(tmp_path, grid):
    root = tmp_path / "networks"
    first = build_network("grid", osm=grid, root=root)
    assert not first.cached
    c = first.counts
    assert c["edges_before_scc"] == 120 and c["edges"] == 80  # the 40 stubs are dropped
    assert c["scc_edges"] == c["edges_vclass"] == c["edges"]
    assert first.net == root / "grid" / "grid.net.xml.gz" and first.net.exists()
    assert (root / "grid" / "network.toml").exists()  # a new region gets a recipe
    again = build_network("grid", osm=grid, root=root)
    assert again.cached and again.counts == first.counts
    forced = build_network("grid", osm=grid, root=root, force=True)
    assert not forced.cached


def test_speed_cap_and_recipe_change_rebuild(tmp_path, grid):
    root = tmp_path / "networks"
    build_network("grid", osm=grid, root=root)
    recipe = root / "grid" / "network.toml"
    recipe.write_text(recipe.read_text().replace("speed_cap_mps = 0.0", "speed_cap_mps = 8.0"))
    capped = build_network("grid", osm=grid, root=root)
    assert not capped.cached and capped.counts["speed_capped_edges"] == 80
    import sumolib

    net = sumolib.net.readNet(str(capped.net))
    assert max(e.getSpeed() for e in net.getEdges()) == pytest.approx(8.0)


def test_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(EvsumoError, match="OSM file not found"):
        build_network("x", osm=tmp_path / "nope.osm.gz", root=tmp_path)
    with pytest.raises(EvsumoError, match="no OSM source"):
        build_network("x", root=tmp_path)  # no recipe, no --osm, no place


def test_download_without_osmnx_names_the_alternatives(tmp_path):
    if importlib.util.find_spec("osmnx") is not None:
        pytest.skip("osmnx is installed; this checks the message when it is missing")
    with pytest.raises(EvsumoError, match="install osmnx"):
        build_network("x", place="Nowhere", root=tmp_path)


def test_bad_region_name(tmp_path):
    with pytest.raises(EvsumoError, match="network name"):
        region_recipe("../evil", tmp_path)


def test_cli_build_and_info(tmp_path, grid, capsys):
    parser = argparse.ArgumentParser()
    cli_net.register(parser.add_subparsers(dest="command"))
    root = tmp_path / "networks"
    args = parser.parse_args(["net", "build", "g", "--osm", str(grid), "--networks", str(root)])
    assert args.func(args) == 0
    assert "80 edges" in capsys.readouterr().out
    args = parser.parse_args(["net", "info", "g", "--networks", str(root)])
    assert args.func(args) == 0
    assert "edges=80" in capsys.readouterr().out


@pytest.mark.data
@pytest.mark.parametrize("extract, edges, lights", [
    ("midtown-2025-01-25.osm.gz", 1540, 481),
])
def test_real_extract(tmp_path, data_dir, extract, edges, lights):
    osm = data_dir / "osm" / extract
    if not osm.exists():
        pytest.skip(f"{osm} not present")
    result = build_network("extract", osm=osm, root=tmp_path, data_dir=data_dir)
    c = result.counts
    assert c["edges"] == edges and c["traffic_lights"] == lights
    assert c["edges"] < c["edges_before_scc"]  # cut at the box: dead ends dropped
    assert net_counts(result.net)["scc_share"] == 1.0


@pytest.mark.data
def test_manhattan_from_data_dir(tmp_path, data_dir):
    if not (data_dir / "osm" / "manhattan-drive.osm.gz").exists():
        pytest.skip("manhattan-drive.osm.gz not present")
    (tmp_path / "manhattan").mkdir()
    shutil.copy(REPO / "networks" / "manhattan" / "network.toml", tmp_path / "manhattan")
    result = build_network("manhattan", root=tmp_path, data_dir=data_dir)
    c = result.counts
    assert result.source.endswith("manhattan-drive.osm.gz")
    assert (c["edges"], c["junctions"], c["traffic_lights"]) == (9281, 4397, 1301)
    assert c["speed_capped_edges"] > 0
    assert result.seconds < 120
