"""What a batch runs: scenario files found under paths, and parameter grids expanded into runs.

A grid file is a TOML file with a ``[batch]`` table::

    [batch]
    base = "../quick.toml"          # the scenario every run starts from (relative to this file)
    name = "quick"                  # optional: prefix of the run names (default: base's stem)
    seeds = [1, 2, 3]               # optional: every grid point once per seed

    [batch.grid]                    # scenario key -> list of values; runs = cartesian product
    "matching.d" = [1, 1.1, 3]
    "charging.alpha" = [0, 0.5, 1]

    [batch.set]                     # optional: fixed overrides for every run
    duration_h = 1.0

Any other ``.toml`` file is one run of that scenario as it is.
"""

from __future__ import annotations

import hashlib
import itertools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from evsumo.errors import EvsumoError
from evsumo.scenario.load import fields_table

BATCH_KEYS = {"base", "name", "seeds", "grid", "set"}


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: a scenario file plus overrides, under a deterministic name."""

    name: str
    scenario: Path
    overrides: tuple[str, ...]
    params: tuple[tuple[str, object], ...] = ()
    seed: int | None = None

    @property
    def group(self) -> str:
        """The run's name without its seed: runs of one group differ only in the seed."""
        return re.sub(r"-seed=\d+$", "", self.name)

    def fingerprint(self) -> dict:
        """What makes the run what it is; a finished run with another fingerprint is rerun.

        The scenario file's path and content hash and the overrides; the files the scenario
        reads (trips, networks) are hashed by :mod:`evsumo.batch.inputs`.
        """
        digest = hashlib.sha256(self.scenario.read_bytes()).hexdigest()[:16]
        return {"scenario": str(self.scenario.resolve()), "sha256": digest,
                "overrides": list(self.overrides)}


def toml_value(value: object) -> str:
    """``value`` as an inline TOML value, for a ``KEY=VALUE`` override."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def _label(value: object) -> str:
    """A grid value as it appears in run names (made filesystem-safe with the whole name)."""
    if isinstance(value, (list, tuple)):
        return ",".join(_label(v) for v in value)
    return str(value).lower() if isinstance(value, bool) else str(value)


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=,+-]+", "_", text)


def check_run_name(name: str, where: Path) -> str:
    """``name`` if it is one plain folder name inside the batch folder, else an error.

    Refused: empty, ``.``, ``..``, a name starting with ``.`` (hidden, like evsumo's staging
    folders), and anything with a path separator.
    """
    if not name or name.startswith(".") or "/" in name or "\\" in name:
        raise EvsumoError(f"{where}: run name {name!r} is not a plain folder name (no path "
                          "separator, not empty, not starting with '.'); runs must stay inside "
                          "the batch folder")
    return name


def _known_keys() -> set[str]:
    return {key for key, _, _ in fields_table()}


def _check_key(key: str, where: Path, known: set[str]) -> None:
    if key not in known:
        close = sorted(k for k in known if k.split(".")[-1] == key.split(".")[-1])
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise EvsumoError(f"{where}: unknown scenario key {key!r} in [batch]{hint}; "
                          "`evsumo scenario fields` lists them")


def expand_grid(path: Path, batch: dict) -> list[RunSpec]:
    """The runs of the grid file ``path`` (its ``[batch]`` table is ``batch``)."""
    unknown = sorted(set(batch) - BATCH_KEYS)
    if unknown:
        raise EvsumoError(f"{path}: unknown [batch] key {unknown[0]!r} "
                          f"(known: {', '.join(sorted(BATCH_KEYS))})")
    if not isinstance(batch.get("base"), str):
        raise EvsumoError(f"{path}: [batch] needs base = \"scenario.toml\" (relative to the file)")
    base = path.parent / batch["base"]
    if not base.is_file():
        raise EvsumoError(f"{path}: base scenario not found: {base}")
    grid = batch.get("grid", {})
    fixed = batch.get("set", {})
    seeds = batch.get("seeds", [])
    if not isinstance(grid, dict) or not isinstance(fixed, dict):
        raise EvsumoError(f"{path}: [batch.grid] and [batch.set] must be tables of KEY = value")
    if not isinstance(seeds, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise EvsumoError(f"{path}: [batch] seeds must be a list of integers >= 0")
    if len(set(seeds)) != len(seeds):
        raise EvsumoError(f"{path}: [batch] seeds has duplicates")
    known = _known_keys()
    for key, values in grid.items():
        _check_key(key, path, known)
        if not isinstance(values, list) or not values:
            raise EvsumoError(f"{path}: [batch.grid] {key!r} must be a non-empty list of values")
        if len({toml_value(v) for v in values}) != len(values):
            raise EvsumoError(f"{path}: [batch.grid] {key!r} has duplicate values")
    for key in fixed:
        _check_key(key, path, known)
        if key in grid:
            raise EvsumoError(f"{path}: {key!r} is both in [batch.grid] and [batch.set]")
    if "seed" in grid or "seed" in fixed:
        raise EvsumoError(f"{path}: give seeds as [batch] seeds = [...], not as a grid key")
    prefix = batch.get("name", base.stem)
    if not isinstance(prefix, str):
        raise EvsumoError(f"{path}: [batch] name must be a string")
    check_run_name(prefix, path)
    fixed_overrides = tuple(f"{k}={toml_value(v)}" for k, v in fixed.items())
    runs = []
    for point in itertools.product(*grid.values()):
        params = tuple(zip(grid, point, strict=True))
        parts = [prefix] + [f"{k}={_label(v)}" for k, v in params]
        overrides = fixed_overrides + tuple(f"{k}={toml_value(v)}" for k, v in params)
        for seed in seeds or [None]:
            if seed is None:
                runs.append(RunSpec(_safe_name("-".join(parts)), base, overrides, params))
            else:
                runs.append(RunSpec(_safe_name("-".join([*parts, f"seed={seed}"])), base,
                                    (*overrides, f"seed={seed}"), params, seed))
    return runs


def plan_file(path: Path) -> list[RunSpec]:
    """The runs one TOML file stands for: a grid's expansion, or the scenario itself.

    A file that is not valid TOML is one run, which fails with the parse error when it loads.
    """
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError:
        data = {}
    if "batch" in data:
        if set(data) != {"batch"}:
            raise EvsumoError(f"{path}: a grid file holds only the [batch] table (scenario keys "
                              "go in the base scenario or in [batch.set])")
        return expand_grid(path, data["batch"])
    return [RunSpec(_safe_name(path.stem), path, ())]


def plan_batch(paths: list[str | Path], overrides: tuple[str, ...] = ()) -> list[RunSpec]:
    """Every run under ``paths`` (files or folders searched for ``*.toml``), names unique.

    ``overrides`` (``KEY=VALUE``) are applied to every run after its own.
    """
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.rglob("*.toml"))
            if not found:
                raise EvsumoError(f"no scenario files (*.toml) under {p}")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise EvsumoError(f"batch path not found: {p}")
    forced = {text.split("=", 1)[0].strip(): text for text in overrides}
    runs: list[RunSpec] = []
    seen: dict[str, Path] = {}
    for f in dict.fromkeys(files):  # a file named twice runs once
        for run in plan_file(f):
            clash = [forced[key] for key, _ in run.params if key in forced]
            if clash:
                raise EvsumoError(f"--set {clash[0]}: {f} varies that key in [batch.grid]; "
                                  "--set would give every run the same value")
            check_run_name(run.name, f)
            if run.name in seen:
                raise EvsumoError(f"two runs named {run.name!r} (from {seen[run.name]} and {f}); "
                                  "rename a file or give the grid a [batch] name")
            seen[run.name] = f
            runs.append(RunSpec(run.name, run.scenario, run.overrides + tuple(overrides),
                                run.params, run.seed))
    return runs
