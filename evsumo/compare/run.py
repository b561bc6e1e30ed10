"""``evsumo compare``: one scenario in SUMO mode and in teleport mode on identical inputs.

Order of work (folder ``out``):

1. ``sumo/`` — the scenario in SUMO mode. Its trip ends and charger sites are snapped onto the
   road network (trips with an end off the network are dropped there).
2. ``inputs/`` — the SUMO run's snapped trip table (``trips.parquet``, the trip-table schema
   with the recorded TLC columns when present) and its charger sites (``chargers.csv``).
   With them ``inputs/fleet.parquet``: the SUMO run's cars as it placed them (before snapping)
   and their initial SoC, as the run reports them (:attr:`RunResult.inputs`).
3. ``teleport/`` — the same scenario in teleport mode with ``demand.source = "file"`` on that
   trip table, ``chargers.placement = "file"``, ``fleet.placement = "file"`` on that fleet, and
   the same seed: the same trips, stations and cars (checked from what both runs report), and
   its ``scenario.toml`` reruns it on its own.
4. the tables (:mod:`evsumo.compare.tables`) as CSV, ``compare.json`` and ``report.html``
   (:mod:`evsumo.compare.report`).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

import evsumo.compare.tables as tables
from evsumo.demand.schema import OPTIONAL, REQUIRED
from evsumo.engine.run import RunResult, run_folder, run_scenario
from evsumo.errors import EvsumoError
from evsumo.output.atomic import atomic_path, write_text
from evsumo.output.manifest import MANIFEST
from evsumo.output.run_folder import check_output_dir, make_dir
from evsumo.scenario import load_scenario
from evsumo.scenario.model import Scenario

#: the SUMO run's cars (lat, lon as placed, initial soc) for the teleport run, in ``inputs/``
FLEET_FILE = "fleet.parquet"

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CompareResult:
    """Where the comparison is, both runs (each with its KPIs and tables) and the comparison
    tables by name."""

    out_dir: Path
    sumo: RunResult
    teleport: RunResult
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    notes: dict = field(default_factory=dict)

    @property
    def dir(self) -> Path:
        """The comparison folder."""
        return self.out_dir

    @property
    def kpis(self) -> dict[str, dict]:
        """Both runs' KPIs: ``{"sumo": {...}, "teleport": {...}}``."""
        return {"sumo": self.sumo.kpis, "teleport": self.teleport.kpis}

    def table(self, name: str) -> pd.DataFrame:
        """The comparison table ``name`` (one of :attr:`tables`)."""
        if name not in self.tables:
            raise EvsumoError(f"no comparison table {name!r} (one of {', '.join(self.tables)})")
        return self.tables[name]


def sumo_overrides(net: str | None) -> list[str]:
    """Overrides that put a scenario in SUMO mode (on ``net`` when given)."""
    out = ["travel.model='sumo'"]
    if net:
        out.append(f"sumo.net={net!r}")
    return out


def teleport_overrides(inputs: Path, fleet_size: int) -> list[str]:
    """Overrides that replay the SUMO run's trips, chargers and fleet in teleport mode."""
    return ["travel.model='teleport'", "demand.source='file'",
            f"demand.file={str(inputs / 'trips.parquet')!r}",
            "chargers.placement='file'", f"chargers.file={str(inputs / 'chargers.csv')!r}",
            "fleet.size_from_demand=false", f"fleet.size={int(fleet_size)}",
            "fleet.placement='file'", f"fleet.placement_file={str(inputs / FLEET_FILE)!r}"]


def write_inputs(sumo: RunResult, inputs: Path) -> pd.DataFrame:
    """The SUMO run's snapped trip table, charger sites and cars, as teleport-run inputs."""
    sumo_dir = sumo.run_dir
    make_dir(inputs)
    cars = sumo.inputs.cars
    if cars is None:
        raise EvsumoError(f"compare: the SUMO run in {sumo_dir} did not report its cars")
    with atomic_path(inputs / FLEET_FILE) as part:
        pd.DataFrame({"lat": cars.lat, "lon": cars.lon, "soc": cars.soc}).to_parquet(
            part, index=False)
    trips = pd.read_parquet(sumo_dir / "trips.parquet")
    keep = [c for c in REQUIRED + OPTIONAL if c in trips.columns]
    with atomic_path(inputs / "trips.parquet") as part:
        trips[keep].to_parquet(part, index=False)
    with atomic_path(inputs / "chargers.csv") as part:
        shutil.copyfile(sumo_dir / "chargers.csv", part)
    return trips[keep]


def run_compare(path: str | Path | None, overrides: Sequence[str] = (), net: str | None = None,
                out: str | Path | None = None, progress: bool = False) -> CompareResult:
    """Run ``path`` (a scenario TOML; None = defaults) in both modes and write the report.

    ``overrides`` are ``section.key=VALUE`` like ``evsumo run --set``; ``net`` sets
    ``sumo.net``. The SUMO run decides the trips, chargers and fleet; the teleport run
    replays them (see the module docstring).
    """
    started = time.perf_counter()
    base = load_scenario(path, list(overrides))
    sumo_scn = load_scenario(path, [*overrides, *sumo_overrides(net)])
    # absolute: SUMO resolves output paths in additional files against their own folder
    out_dir = run_folder(base, out, prefix="compare-").resolve()
    check_output_dir(out_dir)
    if any(out_dir.glob("*/kpis.json")) or any(out_dir.glob(f"*/{MANIFEST}")):
        raise EvsumoError(f"{out_dir} already holds runs; give a new --out folder")
    make_dir(out_dir)

    logger.info("compare 1/3: the SUMO run, into %s", out_dir / "sumo")
    sumo = run_scenario(sumo_scn, out=out_dir / "sumo", progress=progress)
    write_inputs(sumo, out_dir / "inputs")
    size = int(sumo.kpis["fleet_size"])
    tele_scn = load_scenario(path, [*overrides, *teleport_overrides(out_dir / "inputs", size)])
    logger.info("compare 2/3: the teleport run on the same inputs, into %s", out_dir / "teleport")
    teleport = run_scenario(tele_scn, out=out_dir / "teleport", progress=progress)

    notes = same_inputs_check(tele_scn, sumo, teleport, size)
    notes.update(traffic=sumo.kpis.get("traffic_profile", ""),
                 net=sumo_scn.sumo.net, scenario=base.name, seed=base.seed,
                 demand_source=sumo_scn.demand.source,
                 fleet_placement=sumo_scn.fleet.placement,
                 sumo_wall_s=sumo.wall_s, teleport_wall_s=teleport.wall_s)
    logger.info("compare 3/3: tables and report")
    result_tables = build_tables(sumo, teleport, sumo_scn.start)
    for name, df in result_tables.items():
        if name == "leg_pairs":  # one row per leg: large, so Parquet
            with atomic_path(out_dir / "leg_pairs.parquet") as part:
                df.to_parquet(part, index=False)
        else:
            with atomic_path(out_dir / f"{name}.csv") as part:
                df.to_csv(part, index=False)
    notes["wall_s"] = time.perf_counter() - started
    write_text(out_dir / "compare.json", json.dumps(
        {"notes": _plain(notes), "kpis": {"sumo": sumo.kpis, "teleport": teleport.kpis}},
        indent=2, default=_plain_value) + "\n")
    result = CompareResult(out_dir, sumo, teleport, result_tables, notes)
    if base.output.plots:
        from evsumo.compare.report import write_report

        write_report(result, sumo_scn)
    return result


def build_tables(sumo: RunResult, teleport: RunResult, start) -> dict[str, pd.DataFrame]:
    """Every comparison table from the two run folders, by CSV name."""
    legs = pd.read_parquet(sumo.run_dir / "legs.parquet")
    s_trips = pd.read_parquet(sumo.run_dir / "trips.parquet")
    t_trips = pd.read_parquet(teleport.run_dir / "trips.parquet")
    pairs = tables.leg_pairs(legs, start)
    return {
        "kpis_side_by_side": tables.kpis_side_by_side(teleport.kpis, sumo.kpis),
        "ratio_overall": tables.ratio_overall(pairs),
        "ratio_by_hour": tables.ratio_by_hour(pairs),
        "ratio_by_distance": tables.ratio_by_distance(pairs),
        "pickup_distribution": tables.pickup_distribution(t_trips, s_trips),
        "service_by_hour": tables.service_by_hour(t_trips, s_trips, start),
        "error_vs_recorded": tables.error_vs_recorded(s_trips),
        "leg_pairs": pairs,
    }


def same_inputs_check(tele_scn: Scenario, sumo: RunResult, teleport: RunResult,
                      size: int) -> dict:
    """Check that both runs had the same trips, chargers, cars and initial energy.

    Raises :class:`EvsumoError` when they did not (a comparison on different inputs would be
    meaningless); returns what was checked.
    """
    s_trips = pd.read_parquet(sumo.run_dir / "trips.parquet")
    t_trips = pd.read_parquet(teleport.run_dir / "trips.parquet")
    cols = REQUIRED
    same_trips = (len(s_trips) == len(t_trips)
                  and np.allclose(s_trips[cols].to_numpy(float), t_trips[cols].to_numpy(float)))
    s_ch = pd.read_csv(sumo.run_dir / "chargers.csv")
    t_ch = pd.read_csv(teleport.run_dir / "chargers.csv")
    same_chargers = s_ch.shape == t_ch.shape and np.allclose(s_ch.to_numpy(float),
                                                             t_ch.to_numpy(float))
    a, b = sumo.inputs.cars, teleport.inputs.cars
    same_cars = a is not None and b is not None and all(
        np.array_equal(x, y)  # type: ignore[arg-type]  # soc may be None: array_equal takes it
        for x, y in zip(a, b, strict=True))
    e_s, e_t = sumo.kpis.get("energy_initial_kwh"), teleport.kpis.get("energy_initial_kwh")
    same_soc = e_s is not None and e_t is not None and abs(e_s - e_t) < 1e-6 * max(1.0, e_s)
    checks = {"same_trips": bool(same_trips), "same_chargers": bool(same_chargers),
              "same_fleet_positions": bool(same_cars), "same_initial_energy": bool(same_soc),
              "trips": int(len(s_trips)),
              "trips_dropped_off_network": int(sumo.kpis.get("trips_dropped_off_network", 0)),
              "fleet_size": int(size)}
    failed = [k for k in ("same_trips", "same_chargers", "same_fleet_positions",
                          "same_initial_energy") if not checks[k]]
    if failed:
        raise EvsumoError(f"compare: the teleport run did not get the SUMO run's inputs "
                          f"({', '.join(failed)} failed); see {sumo.run_dir.parent}")
    return checks


def _plain_value(v):
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON serialisable: {type(v)}")


def _plain(d: dict) -> dict:
    return {k: (_plain_value(v) if isinstance(v, (np.generic, Path)) else v)
            for k, v in d.items()}
