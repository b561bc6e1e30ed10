"""The files a run reads, and the SHA-256 of their content: the part of a batch run's fingerprint
that changes when a trip table, a calibration, a network or its traffic profile is edited.

Paths are resolved the way the run resolves them (:meth:`Scenario.resolve`, the network and
profile of :meth:`SumoTravel.from_scenario`); a file the run would use if it were there (a
traffic profile not written yet, a TLC month not downloaded yet) is listed as absent, so writing
it changes the fingerprint too.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from evsumo.network.build import file_sha256 as content_sha256
from evsumo.scenario.model import Scenario

#: (resolved path, size, mtime_ns) -> sha256, so a batch hashes a file shared by its runs once
HashCache = dict[tuple[str, int, int], str]


def _sumo_inputs(scenario: Scenario) -> dict[str, Path]:
    from evsumo.network.build import net_path
    from evsumo.network.traffic import profile_path

    s = scenario.sumo
    files: dict[str, Path] = {}
    background = scenario.resolve(s.background_file) if s.background_file else None
    if background is not None:
        files["sumo.background_file"] = background
    if s.net.endswith((".net.xml", ".net.xml.gz")):
        files["sumo.net"] = scenario.resolve(s.net)
        return files
    files["sumo.net"] = net_path(s.net)
    if s.traffic_profile and background is None and s.background_rate_per_h == 0:
        files["traffic profile"] = profile_path(s.net)
    return files


def _demand_inputs(scenario: Scenario) -> dict[str, Path]:
    d = scenario.demand
    files: dict[str, Path] = {}
    if d.source == "synthetic":
        return files
    if d.file:
        files["demand.file"] = scenario.resolve(d.file)
    for i, name in enumerate(d.files):
        files[f"demand.files[{i}]"] = scenario.resolve(name)
    if d.source == "file":
        return files
    if d.tlc_month:
        from evsumo.demand.tlc_download import cached_month

        files["demand.tlc_month"] = cached_month(d.tlc_month)
    if d.zones:
        files["demand.zones"] = scenario.resolve(d.zones)
    elif scenario.data_dir is not None:
        files["demand.zones"] = scenario.data_dir / "tlc" / "taxi_zones"
    return files


def run_inputs(scenario: Scenario) -> dict[str, Path]:
    """Every file (or folder) a run of ``scenario`` reads, by the scenario key that names it."""
    files: dict[str, Path] = {}
    if scenario.travel.calibration:
        files["travel.calibration"] = scenario.resolve(scenario.travel.calibration)
    if scenario.fleet.placement == "file":
        files["fleet.placement_file"] = scenario.resolve(scenario.fleet.placement_file)
    if scenario.chargers.placement == "file":
        files["chargers.file"] = scenario.resolve(scenario.chargers.file)
    files.update(_demand_inputs(scenario))
    if scenario.travel.model == "sumo":
        files.update(_sumo_inputs(scenario))
    return files


def file_sha256(path: Path, cache: HashCache | None = None) -> str | None:
    """SHA-256 of a file's content, of a folder's files (names and contents), None if absent."""
    if path.is_dir():
        folder = hashlib.sha256()
        for member in sorted(p for p in path.rglob("*") if p.is_file()):
            folder.update(f"{member.relative_to(path).as_posix()}\0".encode())
            folder.update(bytes.fromhex(file_sha256(member, cache) or ""))
        return folder.hexdigest()
    try:
        stat = path.stat()
    except OSError:
        return None
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if cache is not None and key in cache:
        return cache[key]
    digest = content_sha256(path)
    if cache is not None:
        cache[key] = digest
    return digest


def input_hashes(scenario: Scenario, cache: HashCache | None = None) -> dict[str, dict]:
    """``{key: {"path", "sha256"}}`` for :func:`run_inputs` (``sha256`` None: absent)."""
    return {key: {"path": str(path.resolve()), "sha256": file_sha256(path, cache)}
            for key, path in run_inputs(scenario).items()}


def with_created(hashes: dict[str, dict]) -> dict[str, dict]:
    """``hashes`` with the inputs that were absent and exist now (the run made them) hashed."""
    return {key: value if value["sha256"] is not None else
            {**value, "sha256": file_sha256(Path(value["path"]))}
            for key, value in hashes.items()}
