"""A run folder opened for viewing: its scenario, car tracks and chargers, checked once."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError
from evsumo.view.positions import CarTracks, read_tracks


@dataclass(frozen=True)
class ViewedRun:
    """What ``evsumo view`` shows of one run folder."""

    run_dir: Path
    scenario: object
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
