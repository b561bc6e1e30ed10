"""`evsumo view`: car positions from the event log, the offline HTML map (opened in headless
Chromium and checked on a screenshot) and the GeoJSON trajectories, for teleport and SUMO runs."""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from evsumo.cli.main import main
from evsumo.domain.states import CarState
from evsumo.engine.run import run_scenario
from evsumo.network.build import grid_network
from evsumo.network.load import read_net
from evsumo.scenario import load_scenario, scenario_from_dict
from evsumo.view.positions import CarTracks, frames, read_tracks
from evsumo.view.run import open_run, write_map

QUICK = Path(__file__).resolve().parents[1] / "scenarios" / "quick.toml"
GRID_BOUNDS = [40.7505, 40.7620, -73.9885, -73.9740]  # inside the 8×8 grid of 200 m blocks
RED, GREY = (1.0, 0.0, 0.0), (0.8, 0.8, 0.8)  # chargers; the backdrop (matplotlib's "0.8")


@pytest.fixture(scope="module")
def teleport_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("view") / "quick"
    assert main(["run", str(QUICK), "--hours", "1", "--no-progress", "--no-plots",
                 "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def sumo_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("view_sumo")
    grid = grid_network(tmp / "grid.net.xml", 8, 200.0)
    scenario = scenario_from_dict({
        "name": "grid_view", "start": "2024-05-01T08:00:00", "duration_h": 0.5, "seed": 3,
        "fleet": {"size": 12}, "chargers": {"count": 3, "posts": 2},
        "travel": {"model": "sumo"},
        "sumo": {"net": str(grid), "snap_max_m": 100.0, "outputs": ["fcd"]},
        "demand": {"source": "synthetic", "rate_per_min": 1.5, "bounds": GRID_BOUNDS},
        "output": {"plots": False, "progress": False}})
    return run_scenario(scenario, out=tmp / "run").run_dir


def screenshot(html: Path, tmp_path: Path) -> np.ndarray:
    """The page as headless Chromium draws it (RGB floats), with every host name unresolvable."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed: .ci/run installs Debian's chromium package")
        pytest.skip("chromium is not installed (apt-get install chromium): the HTML map is "
                    "not checked in a browser")
    png = tmp_path / f"{html.stem}.png"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={tmp_path / 'c'}",
                    "--virtual-time-budget=20000", "--window-size=1300,900",
                    f"--screenshot={png}", html.resolve().as_uri()],
                   check=True, capture_output=True, timeout=180)
    return matplotlib.image.imread(png)[:, :, :3]


def pixels(image: np.ndarray, colour: tuple[float, float, float], tol: float = 0.03) -> int:
    return int((np.abs(image - np.asarray(colour)).max(axis=2) < tol).sum())


def test_positions_move_along_a_drive_and_stand_still_otherwise():
    idle, pickup, charge = CarState.IDLE, CarState.DRIVING_WITHOUT_PASSENGER, CarState.CHARGING
    tracks = CarTracks(car=np.array([0, 0, 0, 1]), time_s=np.array([10.0, 110.0, 200.0, 50.0]),
                       state=np.array([pickup, idle, charge, charge], np.int8),
                       lat=np.array([40.0, 41.0, 41.0, 40.5]),
                       lon=np.array([-74.0, -73.0, -73.0, -73.5]))
    got = frames(tracks, [0.0, 60.0, 150.0, 300.0])
    np.testing.assert_allclose(got.lat[:, 0], [40.0, 40.5, 41.0, 41.0])
    np.testing.assert_allclose(got.lon[:, 0], [-74.0, -73.5, -73.0, -73.0])
    assert got.state[:, 0].tolist() == [idle, pickup, idle, charge]
    assert got.state[:, 1].tolist() == [idle, charge, charge, charge]
    assert frames(tracks, [0.0], max_cars=1).cars.tolist() == [0]


def test_view_writes_one_offline_html_map_that_chromium_draws(teleport_run, tmp_path, capsys):
    out = tmp_path / "map.html"
    assert main(["view", str(teleport_run), "--out", str(out), "--step-min", "10",
                 "--max-cars", "80"]) == 0
    assert f"map: {out}" in capsys.readouterr().out
    text = out.read_text()
    assert "<script src=" not in text  # plotly.js is inside the file, nothing is fetched
    tracks = read_tracks(teleport_run)
    expected_frames = int(tracks.time_s.max() // 600) + 1
    figure = text.split("<script>")[-1]  # the last script draws the figure
    assert figure.count('"traces":') == expected_frames
    assert "Wed 06:00" in text and "Wed 06:10" in text  # the slider's clock labels
    image = screenshot(out, tmp_path)
    drawn = {"chargers": pixels(image, RED), "backdrop": pixels(image, GREY)}
    assert drawn["chargers"] > 200, drawn  # 20 square markers
    if os.environ.get("EVSUMO_DATA"):
        assert drawn["backdrop"] > 1000, drawn  # the taxi-zone outlines
    # the check can fail: the same page without plotly.js draws no map
    blocks = text.split("<script>")
    library = max(range(1, len(blocks)), key=lambda i: len(blocks[i]))  # plotly.js, ~4 MB
    blocks[library] = blocks[library][blocks[library].index("</script>") + len("</script>"):]
    broken = tmp_path / "broken.html"
    broken.write_text(blocks[0] + "".join(
        ("" if i == library else "<script>") + b for i, b in enumerate(blocks[1:], start=1)))
    assert pixels(screenshot(broken, tmp_path), RED) == 0


def test_geojson_trajectories_of_a_teleport_run(teleport_run, tmp_path):
    out = tmp_path / "trips.geojson"
    assert main(["view", str(teleport_run), "--out", str(tmp_path / "m.html"), "--geojson",
                 str(out), "--max-cars", "30", "--backdrop", "none"]) == 0
    collection = json.loads(out.read_text())
    _check_trajectories(collection, read_tracks(teleport_run), 30)


def _check_trajectories(collection: dict, tracks: CarTracks, max_cars: int) -> None:
    """Each feature is one driven span of one of the chosen cars, with time stamps."""
    features = collection["features"]
    legs = tracks.driving_legs()
    cars = {f["properties"]["car"] for f in features}
    assert 0 < len(cars) <= max_cars
    assert len(features) == int(legs["car"].isin(cars).sum()) > 0
    start = pd.Timestamp(features[0]["properties"]["start"]) - pd.Timedelta(
        seconds=features[0]["properties"]["start_s"])
    epoch = start.tz_localize("America/New_York").timestamp()
    for f in features:
        coords = f["geometry"]["coordinates"]
        assert f["geometry"]["type"] == "LineString" and all(len(c) == 4 for c in coords)
        assert coords[0][3] <= coords[-1][3]
        assert coords[0][3] == pytest.approx(epoch + f["properties"]["start_s"], abs=0.1)
        assert f["properties"]["state"] in ("DRIVING_WITHOUT_PASSENGER",
                                            "DRIVING_WITH_PASSENGER", "DRIVING_TO_CHARGER")


@pytest.mark.sumo
def test_view_of_a_sumo_run_draws_its_network_without_data(sumo_run, tmp_path, monkeypatch):
    monkeypatch.delenv("EVSUMO_DATA", raising=False)  # no taxi zones: the network is drawn
    out, geo = tmp_path / "sumo.html", tmp_path / "sumo.geojson"
    assert main(["view", str(sumo_run), "--out", str(out), "--geojson", str(geo),
                 "--step-min", "2"]) == 0
    assert "SUMO network grid.net.xml" in out.read_text()
    # the run kept SUMO's fcd: one feature per SUMO vehicle (leg), every SUMO step along the roads
    features = json.loads(geo.read_text())["features"]
    fcd = gzip.decompress((sumo_run / "sumo_fcd.xml.gz").read_bytes()).decode()
    vehicles = set(re.findall(r'<vehicle id="(f\d+\.\d+)"[^>]*type="evsumo_fleet"', fcd))
    assert {f["properties"]["vehicle"] for f in features} == vehicles and vehicles
    for f in features:
        times = np.array(f["geometry"]["coordinates"])[:, 3]
        assert (np.diff(times) == 5.0).all()  # one point per SUMO step (sumo.step_s), in order
    lon, lat = np.array([c[:2] for f in features for c in f["geometry"]["coordinates"]]).T
    net = read_net(Path(load_scenario(sumo_run / "scenario.toml").sumo.net))
    x, y = np.array([net.convertLonLat2XY(lo, la) for lo, la in zip(lon, lat, strict=True)]).T
    off_street = np.minimum(np.abs((x + 100) % 200 - 100), np.abs((y + 100) % 200 - 100))
    assert off_street.max() < 12.0  # on a street of the 200 m grid (lane offset, junctions)
    # the map's frames put a driving car where SUMO had it (frames fall on SUMO steps)
    run = open_run(sumo_run)
    shown, _, points = write_map(run, tmp_path / "again.html", step_s=60.0, backdrop="none")
    at = points[np.isin(points["time_s"], shown.times_s)]
    assert len(at) > 0
    frame = np.searchsorted(shown.times_s, at["time_s"])
    column = np.searchsorted(shown.cars, at["car"])
    np.testing.assert_array_equal(shown.lat[frame, column], at["lat"])
    _, _, none = write_map(run, tmp_path / "events.html", step_s=60.0, backdrop="none",
                           use_fcd=False)
    assert none is None
    # the event-log export works for a SUMO run too
    from evsumo.view.geojson import trajectories

    _check_trajectories(trajectories(read_tracks(sumo_run), "2024-05-01T08:00:00"),
                        read_tracks(sumo_run), 500)
    image = screenshot(out, tmp_path)
    assert pixels(image, GREY) > 2000  # the grid's streets
    assert pixels(image, RED) > 50


def test_fcd_names_are_the_sumo_layers():
    from evsumo.travel import sumo
    from evsumo.view import fcd

    assert fcd.FCD_FILE == sumo.OUTPUTS["fcd"][1] and fcd.FLEET_TYPE == sumo.FLEET_TYPE


def test_view_bad_input_is_one_line(tmp_path, teleport_run, capsys, monkeypatch):
    assert main(["view", str(tmp_path / "nowhere")]) == 2
    assert "run folder" in capsys.readouterr().err
    assert main(["view", str(teleport_run), "--max-cars", "0"]) == 2
    assert "--max-cars" in capsys.readouterr().err
    assert main(["view", str(teleport_run), "--out", str(tmp_path / "no" / "x.html")]) == 2
    assert "cannot write" in capsys.readouterr().err
    monkeypatch.delenv("EVSUMO_DATA", raising=False)
    assert main(["view", str(teleport_run), "--backdrop", "zones", "--out",
                 str(tmp_path / "x.html")]) == 2
    assert "taxi-zone" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()
