"""A network's calibrated traffic profile: ``networks/NAME/traffic.toml``.

A speed factor and a background rate per local hour of day, fitted by
:mod:`evsumo.calibration.traffic` (``evsumo net calibrate-traffic``) and stored with the network
file's SHA-256, so a rebuilt network ignores a stale profile. ``SumoTravel`` applies it when a
scenario sets no background traffic of its own.
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

from evsumo.errors import EvsumoError
from evsumo.network.build import file_sha256, networks_dir

PROFILE_FILE = "traffic.toml"


@dataclass(frozen=True)
class TrafficProfile:
    """A calibrated background rate and speed factor per local hour of day (24 values each)."""

    path: Path
    rate_per_h: tuple[float, ...]
    speed_factor: tuple[float, ...]
    target_mph: tuple[float, ...] = ()
    measured_mph: tuple[float, ...] = ()
    status: tuple[str, ...] = ()

    def describe(self) -> str:
        """One line: the ranges of both levers."""
        return (f"per local hour: background {min(self.rate_per_h):,.0f}-"
                f"{max(self.rate_per_h):,.0f} veh/h, speed factor "
                f"{min(self.speed_factor):.2f}-{max(self.speed_factor):.2f}")


def profile_path(name: str, root: Path | None = None) -> Path:
    """``networks/NAME/traffic.toml``."""
    return (root or networks_dir()) / name / PROFILE_FILE


def _hourly(hours: dict, key: str, default: float) -> tuple[float, ...]:
    values = tuple(float(v) for v in hours.get(key, [default] * 24))
    if len(values) != 24:
        raise EvsumoError(f"[hours] {key} needs 24 values (hours 0-23), has {len(values)}")
    return values


def load_profile(name: str, net_file: Path, root: Path | None = None) -> TrafficProfile | None:
    """The calibrated profile of network ``name``, or None if absent or made for another build.

    ``[hours]`` holds ``rate_per_h`` (default 0) and ``speed_factor`` (default 1), 24 each.
    """
    path = profile_path(name, root)
    if not path.is_file():
        return None
    try:
        data = tomllib.loads(path.read_text())
        hours = data["hours"]
        rates = _hourly(hours, "rate_per_h", 0.0)
        factors = _hourly(hours, "speed_factor", 1.0)
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError, EvsumoError) as exc:
        raise EvsumoError(f"{path}: not a traffic profile ({exc}); delete it or re-run "
                          f"`evsumo net calibrate-traffic {name}`") from None
    if min(rates) < 0 or min(factors) <= 0:
        raise EvsumoError(f"{path}: rates must be >= 0 and speed factors > 0")
    if data.get("net_sha256") != file_sha256(net_file):
        warnings.warn(f"{path} was calibrated for another build of {net_file.name}; ignored "
                      f"(re-run `evsumo net calibrate-traffic {name}`)", stacklevel=2)
        return None
    return TrafficProfile(path, rates, factors, tuple(hours.get("target_mph", ())),
                          tuple(hours.get("measured_mph", ())), tuple(hours.get("status", ())))
