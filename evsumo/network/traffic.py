"""A network's calibrated traffic profile: ``networks/NAME/traffic.toml``.

A speed factor and a background rate per local hour of day, fitted by
:mod:`evsumo.calibration.traffic` (``evsumo net calibrate-traffic``) and stored with the network
file's SHA-256, so a rebuilt network ignores a stale profile. ``SumoTravel`` applies it when a
scenario sets no background traffic of its own.

``networks/NAME/traffic_spatial.toml`` (:func:`load_spatial_profile`, fitted by
:mod:`evsumo.calibration.spatial`, ``evsumo net calibrate-spatial``) replaces the profile's speed
factor by one per local hour × one per cell (road class × area) and hour group, applied to the
edges' maximum speeds; it is keyed to the network file the same way.
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

from evsumo.errors import EvsumoError
from evsumo.network.build import file_sha256, networks_dir

PROFILE_FILE = "traffic.toml"
SPATIAL_FILE = "traffic_spatial.toml"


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


@dataclass(frozen=True)
class SpatialProfile:
    """Speed factors per local hour and per cell (road class × area) and hour group."""

    path: Path
    base: tuple[float, ...]                      # 24 factors, local hours 0-23
    hour_group: tuple[int, ...]                  # 24 hour-group indices
    cells: tuple[str, ...]                       # cell names
    cell_factor: tuple[tuple[float, ...], ...]   # [cell][hour group]
    edge_cell: dict[str, int]                    # edge id -> cell index
    sumo_args: tuple[str, ...] = ()              # SUMO options the fit assumed
    curb_s: float = 0.0                          # seconds added to every trip leg

    def describe(self) -> str:
        """One line: hourly and cell factor ranges."""
        flat = [f for row in self.cell_factor for f in row]
        return (f"spatial: {len(self.cells)} cells x {max(self.hour_group) + 1} hour groups "
                f"over {len(self.edge_cell):,} edges, hourly factor {min(self.base):.2f}-"
                f"{max(self.base):.2f}, cell factor {min(flat):.2f}-{max(flat):.2f}"
                + (f", curb time {self.curb_s:.0f} s" if self.curb_s else "")
                + (f", SUMO {' '.join(self.sumo_args)}" if self.sumo_args else ""))


def spatial_path(name: str, root: Path | None = None) -> Path:
    """``networks/NAME/traffic_spatial.toml``."""
    return (root or networks_dir()) / name / SPATIAL_FILE


def _parse_spatial(path: Path, data: dict) -> SpatialProfile:
    base = tuple(float(v) for v in data["base_factor"])
    groups = tuple(int(v) for v in data["hour_group"])
    if len(base) != 24 or len(groups) != 24:
        raise ValueError("base_factor and hour_group need 24 values (local hours 0-23)")
    cells = data["cells"]
    names = tuple(str(v) for v in cells["name"])
    table = tuple(tuple(float(f) for f in row) for row in cells["factor"])
    n_groups = max(groups) + 1
    if min(groups) < 0 or len(table) != len(names) or any(len(r) != n_groups for r in table):
        raise ValueError(f"[cells] factor needs one row of {n_groups} (hour groups) per name")
    if min(base) <= 0 or any(min(r) <= 0 for r in table):
        raise ValueError("factors must be > 0")
    edges = data["edges"]
    ids, index = list(edges["id"]), [int(c) for c in edges["cell"]]
    if len(ids) != len(index) or any(not 0 <= c < len(names) for c in index):
        raise ValueError("[edges] id and cell need the same length and cells within [cells]")
    curb_s = float(data.get("curb_s", 0.0))
    if not 0.0 <= curb_s < 3600.0:
        raise ValueError(f"curb_s must be 0-3600 s, got {curb_s}")
    return SpatialProfile(path, base, groups, names, table,
                          dict(zip(map(str, ids), index, strict=True)),
                          tuple(str(a) for a in data.get("sumo_args", ())), curb_s)


def load_spatial_profile(name: str, net_file: Path,
                         root: Path | None = None) -> SpatialProfile | None:
    """The spatial speed profile of network ``name``, or None if absent or made for another
    build of the network (with a warning)."""
    return read_spatial_profile(spatial_path(name, root), net_file, name)


def read_spatial_profile(path: Path, net_file: Path, name: str = "NAME") -> SpatialProfile | None:
    """The spatial speed profile in ``path``, or None if absent or made for another build of
    ``net_file`` (with a warning)."""
    if not path.is_file():
        return None
    try:
        data = tomllib.loads(path.read_text())
        profile = _parse_spatial(path, data)
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise EvsumoError(f"{path}: not a spatial traffic profile ({exc}); delete it or re-run "
                          f"`evsumo net calibrate-spatial {name}`") from None
    if data.get("net_sha256") != file_sha256(net_file):
        warnings.warn(f"{path} was calibrated for another build of {net_file.name}; ignored "
                      f"(re-run `evsumo net calibrate-spatial {name}`)", stacklevel=2)
        return None
    return profile
