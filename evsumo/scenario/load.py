"""Loading, overriding, validating and writing scenarios (TOML)."""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
import typing
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import tomli_w

from evsumo import paths
from evsumo.errors import EvsumoError
from evsumo.paths import find_input, locate
from evsumo.plugins import is_plugin_file, load_plugins
from evsumo.region import Region, check_in_region
from evsumo.scenario.calibration import load_calibration
from evsumo.scenario.model import SECTIONS, Scenario, check_field
from evsumo.scenario.presets import apply_preset
from evsumo.scenario.tlc_month import parse_month

NEW_YORK = ZoneInfo("America/New_York")
#: limits on what a scenario asks for (docs/scenario.md, "Validation")
MAX_TIMESERIES_SAMPLES = 1_000_000
MAX_SUMO_STEPS = 1_000_000
MAX_TRIPS = 50_000_000
#: a ``sumo.net`` value ending so is a file path, anything else a network name
NET_SUFFIXES = (".net.xml", ".net.xml.gz")


def _coerce(where: str, hint, value):
    """Convert a TOML value to the field's annotated type, or raise naming the key."""
    origin = typing.get_origin(hint)
    try:
        if hint is bool:
            if not isinstance(value, bool):
                raise TypeError("expected true or false")
            return value
        if hint is int:
            if not isinstance(value, (int, float)) or isinstance(value, bool) or (
                    isinstance(value, float) and not value.is_integer()):
                raise TypeError("expected an integer")
            return int(value)
        if hint is float:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise TypeError("expected a number")
            if not math.isfinite(value):
                raise ValueError("expected a finite number")
            return float(value)
        if hint is str:
            if not isinstance(value, str):
                raise TypeError("expected a string")
            return value
        if hint is datetime:
            return new_york_local(value if isinstance(value, datetime)
                               else datetime.fromisoformat(str(value)))
        if origin is tuple:
            if not isinstance(value, (list, tuple)):
                raise TypeError("expected a list")
            args = typing.get_args(hint)
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_coerce(where, args[0], v) for v in value)
            if len(value) != len(args):
                raise TypeError(f"expected {len(args)} values")
            return tuple(_coerce(where, a, v) for a, v in zip(args, value, strict=True))
    except (TypeError, ValueError, OverflowError) as exc:
        raise EvsumoError(f"scenario key {where}: {exc} (got {value!r})") from None
    raise EvsumoError(f"scenario key {where}: unsupported type {hint}")


def new_york_local(value: datetime) -> datetime:
    """Naive New York local time; a written UTC offset is converted (America/New_York), not
    dropped."""
    if value.tzinfo is None:
        return value
    return value.astimezone(NEW_YORK).replace(tzinfo=None)


def _build(cls, data: dict, prefix: str):
    """Instantiate a section dataclass from a dict, rejecting unknown keys and bad values."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        name = f"{prefix}{unknown[0]}"
        raise EvsumoError(f"unknown scenario key {name} (known in this section: "
                          f"{', '.join(sorted(fields))})")
    kwargs = {}
    for key, value in data.items():
        where = f"{prefix}{key}"
        if key in SECTIONS and cls is Scenario:
            if not isinstance(value, dict):
                raise EvsumoError(f"scenario key {where}: expected a [{key}] table")
            kwargs[key] = _build(SECTIONS[key], value, f"{key}.")
            continue
        meta = fields[key].metadata
        value = _coerce(where, hints[key], value)
        if "choices" in meta and value not in meta["choices"]:
            raise EvsumoError(f"scenario key {where}: {value!r} is not one of "
                              f"{', '.join(meta['choices'])}")
        check_field(cls, key, value, f"scenario key {where}")
        kwargs[key] = value
    return cls(**kwargs)


def _cross_checks(s: Scenario) -> None:
    """Checks that involve several fields."""
    if s.fleet.initial_soc_min > s.fleet.initial_soc_max:
        raise EvsumoError("scenario key fleet.initial_soc_min: larger than fleet.initial_soc_max")
    if s.fleet.size == 0 and not s.fleet.size_from_demand:
        raise EvsumoError("scenario key fleet.size: must be >= 1 (or set fleet.size_from_demand)")
    sched = s.charging.schedule
    if not sched or sched[0][0] != 0 or any(b[0] <= a[0] for a, b in itertools.pairwise(sched)):
        raise EvsumoError("scenario key charging.schedule: hours must start at 0 and increase")
    if any(not (0 <= c <= 1) or not (0 <= h < 24) for h, c in sched):
        raise EvsumoError("scenario key charging.schedule: hours in [0, 24), values in [0, 1]")
    _check_policy_names(s)
    _check_sizes(s)
    _check_synthetic_bounds(s)
    if s.travel.trip_legs == "recorded" and s.travel.model != "teleport":
        raise EvsumoError("scenario key travel.trip_legs: 'recorded' needs travel.model = "
                          "'teleport' (SUMO drives the trip leg on the network)")
    if s.fleet.placement == "file" and not s.fleet.placement_file:
        raise EvsumoError("scenario key fleet.placement_file: required when placement = 'file'")
    if s.chargers.placement == "file" and not s.chargers.file:
        raise EvsumoError("scenario key chargers.file: required when placement = 'file'")
    if s.demand.source == "file" and not s.demand.file:
        raise EvsumoError("scenario key demand.file: required when source = 'file'")
    if s.demand.source in ("tlc", "tlc_synth") and not (
            s.demand.file or s.demand.files or s.demand.tlc_month):
        raise EvsumoError(f"scenario key demand.file: required when source = "
                          f"'{s.demand.source}' (or demand.files, demand.tlc_month)")
    if s.demand.tlc_month:
        try:
            parse_month(s.demand.tlc_month)
        except EvsumoError as exc:
            raise EvsumoError(f"scenario key demand.tlc_month: {exc}") from None


def _check_sizes(s: Scenario) -> None:
    """Time steps and demand volumes that would not finish, or not fit in memory."""
    samples = s.duration_s / s.output.timeseries_step_s
    if samples > MAX_TIMESERIES_SAMPLES:
        raise EvsumoError(f"scenario key output.timeseries_step_s: {s.output.timeseries_step_s:g} "
                          f"s over {s.duration_h:g} h is {samples:,.0f} samples, more than "
                          f"{MAX_TIMESERIES_SAMPLES:,}; use a larger step")
    steps = s.duration_s / s.sumo.step_s
    if s.travel.model == "sumo" and steps > MAX_SUMO_STEPS:
        raise EvsumoError(f"scenario key sumo.step_s: {s.sumo.step_s:g} s over {s.duration_h:g} h "
                          f"is {steps:,.0f} SUMO steps, more than {MAX_SUMO_STEPS:,}; use a "
                          "larger step or a shorter duration_h")
    volumes = {"synthetic": ("demand.rate_per_min", s.demand.rate_per_min * 60 * s.duration_h),
               "tlc_synth": ("demand.trips_per_day",
                             s.demand.trips_per_day * math.ceil(s.duration_h / 24))}
    if s.demand.source in volumes:
        key, trips = volumes[s.demand.source]
        if trips > MAX_TRIPS:
            raise EvsumoError(f"scenario key {key}: {trips:,.0f} trips over {s.duration_h:g} h, "
                              f"more than {MAX_TRIPS:,}")


def _check_synthetic_bounds(s: Scenario) -> None:
    """Synthetic demand in a box outside the teleport region."""
    if s.travel.model != "teleport" or s.demand.source != "synthetic":
        return   # SUMO travel checks the points against the network's area
    lat0, lat1, lon0, lon1 = s.demand.bounds
    region = Region(*s.demand.region, "demand.region")
    corners = {"corner": (np.array([lat0, lat0, lat1, lat1]), np.array([lon0, lon1, lon0, lon1]))}
    check_in_region(corners, region, "scenario key demand.bounds")


def _check_policy_names(s: Scenario) -> None:
    """Policy names must be registered (built-ins, or user policies of loaded plugins)."""
    from evsumo.policies import AVAILABLE_SETS, CHARGER_CHOICES, SELECTORS, THRESHOLDS

    for key, registry, name in [("matching.available", AVAILABLE_SETS, s.matching.available),
                                ("matching.policy", SELECTORS, s.matching.policy),
                                ("charging.threshold", THRESHOLDS, s.charging.threshold),
                                ("charging.charger_choice", CHARGER_CHOICES,
                                 s.charging.charger_choice)]:
        if name not in registry.names():
            raise EvsumoError(f"scenario key {key}: unknown {registry.kind} {name!r} (known: "
                              f"{', '.join(registry.names())})")


def _parse_override(text: str) -> tuple[list[str], object]:
    """``section.key=value`` with a TOML value (bare words are taken as strings)."""
    if "=" not in text:
        raise EvsumoError(f"override {text!r}: expected KEY=VALUE, e.g. fleet.size=100")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().split("."), value


def path_keys() -> set[str]:
    """The scenario keys that hold input paths (``path`` in their field metadata)."""
    keys = {f.name for f in dataclasses.fields(Scenario) if f.metadata.get("path")}
    for section, cls in SECTIONS.items():
        keys |= {f"{section}.{f.name}" for f in dataclasses.fields(cls) if f.metadata.get("path")}
    return keys


def _is_path(key: str, text: str) -> bool:
    """Whether ``text`` in the path key ``key`` is a path (not a network or module name)."""
    if key == "sumo.net":
        return text.endswith(NET_SUFFIXES)
    if key == "plugins":
        return is_plugin_file(text)
    return bool(text)


def _command_line_paths(key: str, value, data_dir: Path | None):
    """An override's relative path(s) located from the current folder, then the data folder.

    A path found is made absolute, so the scenario file's folder never applies to it; one
    found nowhere is left as it is (its key is then checked from the current folder).
    """
    if isinstance(value, list):
        return [_command_line_paths(key, v, data_dir) for v in value]
    if not isinstance(value, str) or not _is_path(key, value):
        return value
    if key == "plugins":   # always used: a missing plugin is an error now
        return str(find_input(value, Path.cwd(), data_dir, "plugin").absolute())
    found = locate(value, Path.cwd(), data_dir)
    return str(found.absolute()) if found is not None else value


def _apply_overrides(data: dict, overrides: typing.Iterable[str],
                     data_dir: Path | None) -> set[str]:
    """Apply ``KEY=VALUE`` overrides to ``data`` in place; the path keys they set.

    Paths in overrides come from the command line: they are relative to the current folder.
    An override of ``plugins`` adds to the scenario's list (a loaded plugin stays loaded).
    """
    paths = path_keys()
    from_command_line = set()
    for text in overrides:
        path, value = _parse_override(text)
        key = ".".join(path)
        if key in paths:
            value = _command_line_paths(key, value, data_dir)
            from_command_line.add(key)
        target = data
        for part in path[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise EvsumoError(f"override {text!r}: {part} is not a section")
        if key == "plugins":
            value = list(data.get("plugins", [])) + (value if isinstance(value, list) else [value])
        target[path[-1]] = value
    return from_command_line


def _used_inputs(s: Scenario) -> list[tuple[str, str]]:
    """``(key, path)`` of every input file the scenario's run reads through a path key."""
    used = []
    if s.fleet.placement == "file":
        used.append(("fleet.placement_file", s.fleet.placement_file))
    if s.chargers.placement == "file":
        used.append(("chargers.file", s.chargers.file))
    if s.travel.calibration:
        used.append(("travel.calibration", s.travel.calibration))
    if s.demand.source != "synthetic":
        used += [("demand.file", s.demand.file)] if s.demand.file else []
        used += [("demand.files", name) for name in s.demand.files]
        if s.demand.source != "file" and s.demand.zones:
            used.append(("demand.zones", s.demand.zones))
    if s.travel.model == "sumo":
        if s.sumo.background_file:
            used.append(("sumo.background_file", s.sumo.background_file))
        if s.sumo.net.endswith(NET_SUFFIXES):
            used.append(("sumo.net", s.sumo.net))
    return used


def _find(s: Scenario, key: str, path: str, from_command_line: set[str]) -> Path:
    """An input of the scenario by the rule of :mod:`evsumo.paths`, or an error naming every
    place looked."""
    if key in from_command_line:
        return find_input(path, Path.cwd(), s.data_dir, f"--set {key}")
    return find_input(path, s.base_dir, s.data_dir, f"scenario key {key}")


def scenario_from_dict(data: dict, overrides: typing.Iterable[str] = (),
                       base_dir: Path = Path("."), data_dir: Path | None = None) -> Scenario:
    """Build a validated :class:`Scenario` from a dict plus ``KEY=VALUE`` overrides.

    Relative paths in ``data`` are relative to ``base_dir``, those in ``overrides`` to the
    current folder; either is then looked up in ``data_dir`` (default ``$EVSUMO_DATA``). The
    scenario's plugins are loaded before its policy names are checked.
    """
    if data_dir is None:
        data_dir = paths.data_dir()
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    from_command_line = _apply_overrides(data, overrides, data_dir)
    scenario = _build(Scenario, apply_preset(data), "")
    scenario = dataclasses.replace(scenario, base_dir=Path(base_dir), data_dir=data_dir)
    # command-line plugin files are absolute already: the relative ones are the file's
    load_plugins([str(_find(scenario, "plugins", p, set())) if is_plugin_file(p) else p
                  for p in scenario.plugins])
    _cross_checks(scenario)
    for key, path in _used_inputs(scenario):
        _find(scenario, key, path, from_command_line)
    return _apply_calibration(scenario)


def _apply_calibration(scenario: Scenario) -> Scenario:
    """Take the correction factor and speed from ``travel.calibration`` when it names a file."""
    if not scenario.travel.calibration:
        return scenario
    path = scenario.resolve(scenario.travel.calibration)
    try:
        cal = load_calibration(path)
    except EvsumoError as exc:
        raise EvsumoError(f"scenario key travel.calibration: {exc}") from None
    if cal.distance != scenario.travel.distance:
        raise EvsumoError(f"scenario key travel.calibration: {path} was fitted on {cal.distance} "
                          f"distance, but travel.distance = {scenario.travel.distance!r}")
    travel = dataclasses.replace(scenario.travel, correction_factor=cal.correction_factor,
                                 speed_mph=cal.speed_mph)
    return dataclasses.replace(scenario, travel=travel)


def load_scenario(path: str | Path | None = None, overrides: typing.Iterable[str] = (),
                  data_dir: Path | None = None) -> Scenario:
    """Read a scenario TOML file (or the defaults when ``path`` is None) and apply overrides."""
    if path is None:
        return scenario_from_dict({}, overrides, Path("."), data_dir)
    path = Path(path)
    if not path.exists():
        raise EvsumoError(f"scenario file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise EvsumoError(f"{path}: not valid TOML ({exc})") from None
    data.setdefault("name", path.stem)
    return scenario_from_dict(data, overrides, path.parent, data_dir)


def scenario_to_dict(scenario: Scenario) -> dict:
    """The scenario as plain TOML-ready data (internal fields left out)."""
    out = {}
    for f in dataclasses.fields(scenario):
        if f.metadata.get("internal"):
            continue
        value = getattr(scenario, f.name)
        if dataclasses.is_dataclass(value):
            value = {k: (list(map(list, v)) if k == "schedule" else
                         list(v) if isinstance(v, tuple) else v)
                     for k, v in dataclasses.asdict(value).items()}
        out[f.name] = value
    return out


def write_scenario(scenario: Scenario, path: Path) -> None:
    """Write the resolved scenario as TOML (loads back to an equal scenario)."""
    path.write_text(tomli_w.dumps(scenario_to_dict(scenario)))


def _toml_value(value) -> str:
    """A default as it would be written in a scenario file."""
    if isinstance(value, tuple):
        value = [list(v) if isinstance(v, tuple) else v for v in value]
    text = " ".join(tomli_w.dumps({"v": value}).split("=", 1)[1].split())
    return text.replace("[ ", "[").replace(", ]", "]").replace(",]", "]")


def fields_table() -> list[tuple[str, str, str]]:
    """``(key, default, doc)`` for every scenario field, for docs and ``--help``."""
    rows = []
    for f in dataclasses.fields(Scenario):
        if f.metadata.get("internal"):
            continue
        if f.name in SECTIONS:
            for g in dataclasses.fields(SECTIONS[f.name]):
                rows.append((f"{f.name}.{g.name}", _toml_value(g.default), g.metadata["doc"]))
        else:
            rows.append((f.name, _toml_value(f.default), f.metadata["doc"]))
    return rows
