"""A run folder opened for viewing: its scenario, car tracks and chargers, checked once."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError
from evsumo.scenario.model import Scenario
from evsumo.view.positions import CarTracks, read_tracks


@dataclass(frozen=True)
class ViewedRun:
    """What ``evsumo view`` shows of one run folder."""

    run_dir: Path
    scenario: Scenario
    tracks: CarTracks
    chargers: pd.DataFrame | None
    end_s: float


def open_run(run_dir: str | Path) -> ViewedRun:
    """Read the run in ``run_dir``; an :class:`EvsumoError` names what is missing."""
    from evsumo.scenario import load_scenario

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise EvsumoError(f"run folder {run_dir} not found")
    if not (run_dir / "scenario.toml").is_file():
        raise EvsumoError(f"{run_dir} is not an evsumo run folder: no scenario.toml")
    scenario = load_scenario(run_dir / "scenario.toml")
    tracks = read_tracks(run_dir)
    chargers = None
    if (run_dir / "chargers.csv").is_file():
        chargers = pd.read_csv(run_dir / "chargers.csv")
    end_s = float(np.nanmax(tracks.time_s))
    if not math.isfinite(end_s):
        raise EvsumoError(f"{run_dir}/events.parquet: no finite event time")
    return ViewedRun(run_dir, scenario, tracks, chargers, end_s)


def _written(path: Path, write) -> Path:
    """``write(path)``, with an OS error (a folder that is not there, no permission) readable."""
    try:
        return write(path)
    except OSError as exc:
        raise EvsumoError(f"cannot write {path}: {exc.strerror or exc}") from None


def fcd_points(run: ViewedRun, cars: np.ndarray) -> pd.DataFrame | None:
    """SUMO's recorded positions of ``cars`` (lon/lat), if the run kept SUMO's fcd output."""
    from evsumo.view.backdrop import scenario_net_file
    from evsumo.view.fcd import FCD_FILE, fleet_fcd_lonlat

    path = run.run_dir / FCD_FILE
    if not path.is_file():
        return None
    return fleet_fcd_lonlat(path, scenario_net_file(run.scenario), set(cars.tolist()))


def write_map(run: ViewedRun, out: Path, step_s: float = 300.0, max_cars: int | None = 500,
              backdrop: str = "auto", use_fcd: bool = True):
    """Write the animated HTML map of ``run`` to ``out``; the frames, backdrop and fcd points.

    With ``use_fcd`` and SUMO's fcd in the run, a driving car stands where SUMO had it at a
    frame's time (frames on SUMO steps), not on the straight line between its events.
    """
    from evsumo.view import html
    from evsumo.view.backdrop import backdrop_for, bounds_of
    from evsumo.view.positions import frame_times, frames, with_fcd

    if max_cars is not None and max_cars < 1:
        raise EvsumoError(f"--max-cars must be at least 1 (got {max_cars})")
    shown = frames(run.tracks, frame_times(run.end_s, step_s), max_cars)
    points = fcd_points(run, shown.cars) if use_fcd else None
    if points is not None:
        shown = with_fcd(shown, points)
    drawn = backdrop_for(run.scenario, bounds_of(run.tracks.lat, run.tracks.lon), backdrop)
    fig = html.figure(shown, run.scenario, run.chargers, drawn)
    _written(Path(out), lambda p: html.write_html(fig, p, f"evsumo view: {run.scenario.name}"))
    return shown, drawn, points


def write_trajectories(run: ViewedRun, out: Path, cars: np.ndarray,
                       points: pd.DataFrame | None = None) -> tuple[int, str]:
    """Write the GeoJSON trajectories of ``cars``; (features, what they are).

    With SUMO's fcd ``points`` (:func:`fcd_points`) each leg runs along the roads; without, the
    driven spans of the event log.
    """
    from evsumo.view import geojson

    if points is not None:
        collection = geojson.fcd_trajectories(points, run.tracks, run.scenario.start)
        what = "SUMO legs along the roads, from SUMO's fcd output"
    else:
        collection = geojson.trajectories(run.tracks, run.scenario.start, cars)
        what = "driven spans"
    _written(Path(out), lambda p: geojson.write_geojson(collection, p))
    return len(collection["features"]), what
