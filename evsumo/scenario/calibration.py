"""The calibration file a scenario's ``travel.calibration`` names: its fields, reading, writing.

It belongs to the scenario layer because loading a scenario reads it; the fit that writes it
is :func:`evsumo.demand.calibrate.fit_correction`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import tomli_w

from evsumo.errors import EvsumoError
from evsumo.geo import DISTANCES
from evsumo.scenario.model import TravelSection, check_field


@dataclass(frozen=True)
class Calibration:
    """Fitted correction factor (slope) with its fit quality, and the average speed."""

    correction_factor: float
    r2: float
    test_mse: float
    speed_mph: float
    n_train: int
    n_test: int
    distance: str = "haversine"


def check_travel_values(correction_factor: float, speed_mph: float, where: str) -> None:
    """A factor and a speed a scenario accepts: finite, > 0 and within the ranges of
    ``travel.correction_factor`` and ``travel.speed_mph``."""
    for key, value in (("correction_factor", correction_factor), ("speed_mph", speed_mph)):
        if not math.isfinite(value) or value <= 0:
            raise EvsumoError(f"{where}: {key} must be a positive finite number, not "
                              f"{value:g} (check the recorded distances and durations)")
        check_field(TravelSection, key, value, f"{where}: {key}")


def save_calibration(cal: Calibration, path: str | Path) -> None:
    """Write the calibration as TOML (top-level ``correction_factor``, ``speed_mph``...)."""
    Path(path).write_text(tomli_w.dumps(asdict(cal)))


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration TOML written by :func:`save_calibration`."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise EvsumoError(f"calibration file not found: {path}") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise EvsumoError(f"{path}: not a calibration TOML ({exc})") from None
    names = [f.name for f in fields(Calibration)]
    missing = [n for n in names if n not in data and n != "distance"]
    if missing:
        raise EvsumoError(f"{path}: missing key(s) {', '.join(missing)}")
    values = {n: data[n] for n in names if n in data}
    for key in ("correction_factor", "speed_mph"):
        if not isinstance(values[key], int | float) or isinstance(values[key], bool):
            raise EvsumoError(f"{path}: {key} must be a positive number, not {values[key]!r}")
    if values.get("distance", "haversine") not in DISTANCES:
        raise EvsumoError(f"{path}: distance must be one of {', '.join(DISTANCES)}, not "
                          f"{values['distance']!r}")
    check_travel_values(float(values["correction_factor"]), float(values["speed_mph"]), str(path))
    return Calibration(**values)
