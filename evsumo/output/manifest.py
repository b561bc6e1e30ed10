"""The files of a run folder: what a run writes, and the manifest that says which files it wrote.

Every run writes ``manifest.json`` listing the files it created (everything that appeared in its
staging folder, SUMO's outputs included). ``--overwrite`` removes exactly those files and the
manifest, so a file evsumo did not write (a user's ``notes.txt`` or ``sumo_notes.txt``) is never
deleted. A folder written by an evsumo from before manifests holds run files but no manifest:
it counts as a run, and ``--overwrite`` removes only the files of :data:`RUN_FILES` in it.

:data:`FILES` is the one list of run files: the writer, ``--overwrite``, ``evsumo run --help``,
the Python API's tables (:func:`read_table`) and the tests read it.
"""

from __future__ import annotations

import json
import textwrap
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

from evsumo.errors import EvsumoError
from evsumo.output.atomic import write_text
from evsumo.travel.factory import travel_files

if TYPE_CHECKING:
    import pandas as pd

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class RunFile:
    """One file a run may write: its name, what it holds, the table it is read back as (None:
    not a table), and when it is written."""

    name: str
    holds: str
    table: str | None = None
    when: str = "always"   # "always" | "plots" | "adaptive_d" | "travel" (its model's)


#: every file a run writes under a fixed name (the writer may write no other), in the order the
#: help names them; a table written twice is read back from its first file.
FILES: tuple[RunFile, ...] = (
    RunFile("scenario.toml", "the resolved scenario"),
    RunFile("events.parquet", "one row per state change of a car, trip or charger", "events"),
    RunFile("legs.parquet", "every driven leg", "legs"),
    RunFile("trips.parquet", "every request and its outcome", "trips"),
    RunFile("charging_sessions.parquet", "every charging session", "charging_sessions"),
    RunFile("timeseries.parquet", "cars per state, average SoC, busy chargers, queue over time",
            "timeseries"),
    RunFile("timeseries.csv", "the same time series as CSV", "timeseries"),
    RunFile("chargers.csv", "the charging stations", "chargers"),
    RunFile("d_trajectory.csv", "adaptive_d's d over time", "d_trajectory", "adaptive_d"),
    RunFile("fleet_states.png", "the demand-curve stack plot", when="plots"),
    RunFile("pickup_times.png", "the pickup-time histogram", when="plots"),
    RunFile("chargers.png", "the charger map", when="plots"),
    # the travel model's own, e.g. SUMO's log and outputs
    *(RunFile(name, holds, when="travel") for name, holds in travel_files().items()),
    RunFile("kpis.json", "the KPIs; written last, with \"partial\" and \"sim_time_s\""),
)

#: file name -> what it holds
RUN_FILES: dict[str, str] = {f.name: f.holds for f in FILES}
#: the files every finished run has
EVERY_RUN: tuple[str, ...] = tuple(f.name for f in FILES if f.when == "always")
#: the plots (``output.plots``)
PLOTS: tuple[str, ...] = tuple(f.name for f in FILES if f.when == "plots")
#: the KPI file; its presence marks a finished run
KPIS = "kpis.json"


def table_files(table: str) -> tuple[str, ...]:
    """The files a table is written to (``timeseries`` -> Parquet and CSV); () if none."""
    return tuple(f.name for f in FILES if f.table == table)


def tables() -> tuple[str, ...]:
    """The names of the tables a run folder may hold, in manifest order."""
    return tuple(dict.fromkeys(f.table for f in FILES if f.table))


def read_table(folder: Path, table: str) -> pd.DataFrame:
    """Table ``table`` of the run folder ``folder``, read from the first of its files there."""
    import pandas as pd  # not at import: the command line reads this module for its help

    names = table_files(table)
    if not names:
        raise EvsumoError(f"no run table named {table!r} (tables: {', '.join(tables())})")
    for name in names:
        path = Path(folder) / name
        if path.is_file():
            return pd.read_csv(path) if name.endswith(".csv") else pd.read_parquet(path)
    raise EvsumoError(f"{folder}: no {' or '.join(names)} (table {table!r} is not in this run)")


def help_text(width: int = 100) -> str:
    """One paragraph naming the files of a run folder, for ``evsumo run --help``."""
    names = [f.name for f in FILES if f.when != "travel"]
    text = (f"Results go to a run folder (--out, or <output.dir>/<name>-<time>): "
            f"{', '.join(names)}, sumo_* files in SUMO mode, and {MANIFEST} listing the files "
            f"the run wrote (--overwrite removes only those).")
    return textwrap.fill(text, width)


def files_in(folder: Path) -> list[str]:
    """Every regular file under ``folder``, as sorted relative POSIX paths."""
    folder = Path(folder)
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def write_manifest(folder: Path, files: list[str]) -> None:
    """Write ``folder/manifest.json`` listing ``files`` (relative paths)."""
    from evsumo.version import __version__

    write_text(folder / MANIFEST, json.dumps({"evsumo": __version__, "files": sorted(files)},
                                             indent=2) + "\n")


def _inside(name: object) -> bool:
    """A manifest entry that names a file inside the folder (no absolute path, no ``..``)."""
    if not isinstance(name, str) or not name or "\\" in name:
        return False
    path = PurePosixPath(name)
    return not path.is_absolute() and ".." not in path.parts and name != MANIFEST


def earlier_run(folder: Path) -> list[str] | None:
    """The files of the run already in ``folder`` (present ones only), or None if it holds none.

    From its manifest; without one (a run of an evsumo from before manifests), the files of
    :data:`RUN_FILES` present. An unreadable manifest is an error: the run is not guessed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return None
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            listed = json.loads(manifest.read_text())["files"]
            if not isinstance(listed, list):
                raise TypeError("files is not a list")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise EvsumoError(f"{manifest}: not a readable evsumo manifest ({exc}); move the "
                              "folder's files away or choose another folder") from exc
        return [n for n in listed if _inside(n) and (folder / n).is_file()]
    present = [n for n in RUN_FILES if (folder / n).is_file()]
    return present or None


def remove_run(folder: Path, files: list[str]) -> None:
    """Remove ``files`` (an earlier run's, see :func:`earlier_run`) and the manifest."""
    folder = Path(folder)
    for name in files:
        path = folder / name
        path.unlink(missing_ok=True)
        for parent in path.parents:  # a sub-folder the run made, once empty
            if parent == folder or any(parent.iterdir()):
                break
            parent.rmdir()
    (folder / MANIFEST).unlink(missing_ok=True)
