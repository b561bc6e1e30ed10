"""Background-traffic calibration: a rate per hour of day so SUMO taxis drive at TLC speeds.

The target of hour *h* is the median speed (recorded distance / recorded duration) of the TLC
sample's trips picked up in hour *h* (a ±1 h window when the hour has fewer than
:data:`MIN_TRIPS`). SUMO's speed at a background rate *r* is measured by a **probe run**: a
fresh meso co-simulation through :class:`~evsumo.travel.sumo.SumoTravel` (the same options,
routing and insertion a scenario run uses) with random background trips at *r* per hour, a
warm-up, then probe taxis driving TLC origin-destination pairs (snapped onto the network); the
probe speed is the median of driven distance / duration (probes still driving at the deadline
count with their speed so far, so gridlock reads as slow).

The network does not change with the hour, only the OD mix does, so the search is:

1. a speed-versus-rate curve on the pooled OD sample (a handful of probe runs);
2. per hour, the rate where the curve crosses the hour's target (linear interpolation);
3. per hour to verify (``hours``, within the time budget), probe runs with that hour's OD pairs,
   bisecting inside the curve's bracket until the speed is within ``tolerance``.

Hours whose target is slower than the curve's slowest point are *unreachable* with stable
random background traffic (DESIGN: above ~5 insertions/s meso stops settling); they get the
maximum rate and are flagged. The result is ``networks/NAME/traffic.toml`` (with the network
file's SHA-256, so a rebuilt network ignores a stale profile), which ``SumoTravel`` uses when
a scenario sets no background traffic of its own.
"""

from __future__ import annotations

import math
import time
import tomllib
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd

from evsumo.errors import EvsumoError
from evsumo.network.build import file_sha256, networks_dir, resolve_net

PROFILE_FILE = "traffic.toml"
#: fewer trips than this in an hour: the target uses the hours either side as well.
MIN_TRIPS = 30


@dataclass(frozen=True)
class TrafficProfile:
    """A calibrated background rate per local hour of day (24 values)."""

    path: Path
    rate_per_h: tuple[float, ...]
    target_mph: tuple[float, ...] = ()
    measured_mph: tuple[float, ...] = ()
    status: tuple[str, ...] = ()


@dataclass
class ProbeResult:
    """One probe run: the median probe-taxi speed at one background rate."""

    rate_per_h: float
    median_mph: float
    probes: int
    unfinished: int
    background_running: int
    wall_s: float


@dataclass
class CalibrationResult:
    """What the calibration measured and wrote."""

    path: Path
    targets: pd.DataFrame
    curve: list[ProbeResult]
    hours: pd.DataFrame
    wall_s: float
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """Curve and per-hour table as text."""
        lines = ["speed-versus-rate curve (pooled TLC OD pairs):"]
        for p in self.curve:
            lines.append(f"  {p.rate_per_h:8,.0f} veh/h -> {p.median_mph:5.2f} mph "
                         f"({p.probes} probes, {p.unfinished} unfinished, "
                         f"{p.background_running:,} background running, {p.wall_s:.0f} s)")
        lines.append(self.hours.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
        lines += self.notes
        lines.append(f"calibration wall time: {self.wall_s / 60:.1f} min")
        return "\n".join(lines)


def profile_path(name: str, root: Path | None = None) -> Path:
    """``networks/NAME/traffic.toml``."""

    return (root or networks_dir()) / name / PROFILE_FILE


def load_profile(name: str, net_file: Path, root: Path | None = None) -> TrafficProfile | None:
    """The calibrated profile of network ``name``, or None if absent or made for another build."""
    path = profile_path(name, root)
    if not path.is_file():
        return None
    try:
        data = tomllib.loads(path.read_text())
        rates = tuple(float(r) for r in data["hours"]["rate_per_h"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise EvsumoError(f"{path}: not a traffic profile ({exc}); delete it or re-run "
                          f"`evsumo net calibrate-traffic {name}`") from None
    if len(rates) != 24:
        raise EvsumoError(f"{path}: needs 24 hourly rates, has {len(rates)}")
    if data.get("net_sha256") != file_sha256(net_file):
        warnings.warn(f"{path} was calibrated for another build of {net_file.name}; ignored "
                      f"(re-run `evsumo net calibrate-traffic {name}`)", stacklevel=2)
        return None
    hours = data["hours"]
    return TrafficProfile(path, rates, tuple(hours.get("target_mph", ())),
                          tuple(hours.get("measured_mph", ())), tuple(hours.get("status", ())))


def parse_hours(text: str) -> list[int]:
    """``all``, ``7-9``, ``7,8,17`` or a mix (``0-5,17``) as a sorted list of hours."""
    if text.strip().lower() in ("all", ""):
        return list(range(24))
    out: set[int] = set()
    try:
        for part in text.split(","):
            a, _, b = part.strip().partition("-")
            lo, hi = int(a), int(b or a)
            out.update(range(lo, hi + 1))
    except ValueError:
        raise EvsumoError(f"hours {text!r}: expected e.g. all, 7-9 or 7,8,17") from None
    if not out or min(out) < 0 or max(out) > 23:
        raise EvsumoError(f"hours {text!r}: hours must be within 0-23")
    return sorted(out)


def tlc_speed_trips(trips_file: Path, data_dir: Path | None = None) -> pd.DataFrame:
    """Manhattan TLC trips with ``hour`` (local, of pickup) and ``mph`` (recorded)."""
    from evsumo.demand.tlc import load_tlc
    from evsumo.demand.zones import TaxiZones

    zones = TaxiZones.load(data_dir / "tlc" / "taxi_zones") if data_dir else None
    trips, _ = load_tlc(trips_file, start=None, zones=zones, rng=np.random.default_rng(0),
                        manhattan_only=True)
    if "trip_duration_s" not in trips or "trip_distance_mi" not in trips:
        raise EvsumoError(f"{trips_file}: no recorded distance/duration to take speeds from")
    ok = (trips["trip_duration_s"] > 60) & (trips["trip_distance_mi"] > 0.1)
    trips = trips[ok].reset_index(drop=True)
    if trips.empty:
        raise EvsumoError(f"{trips_file}: no usable Manhattan trips")
    trips["hour"] = (trips["request_time_s"] // 3600 % 24).astype(int)
    trips["mph"] = trips["trip_distance_mi"] / (trips["trip_duration_s"] / 3600.0)
    return trips


def hourly_targets(trips: pd.DataFrame) -> pd.DataFrame:
    """Per hour: trips used and the median recorded speed (±1 h window when thin)."""
    rows = []
    for h in range(24):
        use = trips[trips["hour"] == h]
        window = 0
        while len(use) < MIN_TRIPS and window < 3:
            window += 1
            near = [(h + k) % 24 for k in range(-window, window + 1)]
            use = trips[trips["hour"].isin(near)]
        rows.append({"hour": h, "tlc_trips": int(len(use)), "window_h": window,
                     "target_mph": float(use["mph"].median()) if len(use) else math.nan})
    return pd.DataFrame(rows)


def probe_speed(net_file: Path, rate_per_h: float, od: pd.DataFrame, *, seed: int = 1,
                warmup_s: float = 1200.0, window_s: float = 900.0, drain_s: float = 1200.0,
                step_s: float = 5.0, mode: str = "meso") -> ProbeResult:
    """Median probe-taxi speed (mph) at background ``rate_per_h`` on ``net_file``.

    ``od`` has pickup/dropoff lat/lon of the probe trips (snapped here; off-network pairs are
    skipped). Probes depart uniformly in ``[warmup_s, warmup_s + window_s)``; those still
    driving ``drain_s`` after the window count with their speed so far (distance driven /
    time since departure), so gridlock reads as slow and long trips are not lost.
    """
    import simpy

    from evsumo.travel.sumo import SumoTravel
    from evsumo.travel.sumo_background import BackgroundTraffic
    from evsumo.travel.teleport import TeleportTravel

    started = time.perf_counter()
    background = BackgroundTraffic(None, rate_per_h, seed + 1)
    travel = SumoTravel(net_file, TeleportTravel(), mode=mode, step_s=step_s,
                        background=background, seed=seed)
    env = simpy.Environment()
    travel.start(env, None)
    try:
        o = travel.snap(od["pickup_lat"].to_numpy(), od["pickup_lon"].to_numpy())
        d = travel.snap(od["dropoff_lat"].to_numpy(), od["dropoff_lon"].to_numpy())
        ok = np.flatnonzero(o.ok & d.ok)
        if ok.size == 0:
            raise EvsumoError(f"probe trips: none has both ends on {net_file}")
        rng = np.random.default_rng(seed)
        departs = warmup_s + rng.uniform(0, window_s, ok.size)
        speeds: list[float] = []
        running: dict[int, object] = {}  # car -> its leg while it drives
        pending = {"n": int(ok.size)}
        finished = env.event()

        def probe(car: int, i: int, depart: float):
            yield env.timeout(depart)
            origin, dest = (float(o.lat[i]), float(o.lon[i])), (float(d.lat[i]), float(d.lon[i]))
            travel.place(car, *origin)
            leg = running[car] = travel.drive(car, "trip", origin, dest)
            r = yield leg.done
            running.pop(car, None)
            if not r.failed and r.duration_s > 0 and r.distance_mi > 0:
                speeds.append(r.distance_mi / (r.duration_s / 3600.0))
            pending["n"] -= 1
            if pending["n"] == 0 and not finished.triggered:
                finished.succeed()

        def deadline():
            yield env.timeout(warmup_s + window_s + drain_s)
            if not finished.triggered:
                finished.succeed()

        for car, (i, t) in enumerate(zip(ok.tolist(), departs.tolist(), strict=True)):
            env.process(probe(car, i, t))
        env.process(deadline())
        env.run(until=finished)
        unfinished = len(running)
        for leg in running.values():  # still driving: speed so far (0 if it has not moved)
            so_far = travel.where(leg)
            speeds.append(so_far.distance_mi / (so_far.duration_s / 3600.0)
                          if so_far.duration_s > 0 else 0.0)
        running = int(travel._sumo.vehicle.getIDCount()) if travel._sumo else 0
    finally:
        travel.close()
    values = np.array(speeds)
    return ProbeResult(float(rate_per_h), float(np.median(values)) if values.size else math.nan,
                       int(ok.size), int(unfinished), running, time.perf_counter() - started)


def rate_for_speed(curve: list[ProbeResult], target: float) -> tuple[float, str]:
    """The rate where the (monotone-hulled) speed curve reaches ``target``, and a status."""
    pts = sorted(curve, key=lambda p: p.rate_per_h)
    rates = np.array([p.rate_per_h for p in pts])
    speeds = np.minimum.accumulate(np.array([p.median_mph for p in pts]))  # non-increasing
    if target >= speeds[0]:
        return 0.0, "free-flow"
    if target < speeds[-1]:
        return float(rates[-1]), "unreachable"
    return float(np.interp(-target, -speeds, rates)), "interpolated"


def _write_profile(path: Path, name: str, net_file: Path, trips_file: Path, tolerance: float,
                   hours: pd.DataFrame, curve: list[ProbeResult]) -> None:
    def arr(values: Iterable, fmt: str) -> str:
        return "[" + ", ".join(fmt.format(v) if not isinstance(v, str) else f'"{v}"'
                               for v in values) + "]"

    measured = [v if math.isfinite(v) else -1.0 for v in hours["measured_mph"]]
    text = (
        "# Background traffic per local hour of day, fitted by `evsumo net calibrate-traffic`.\n"
        "# Used by SUMO runs on this network when a scenario sets no background traffic.\n"
        f'network = "{name}"\n'
        f'net_file = "{net_file.name}"\n'
        f'net_sha256 = "{file_sha256(net_file)}"\n'
        f'trips = "{trips_file}"\n'
        f'created = "{datetime.now().isoformat(timespec="seconds")}"\n'
        f"tolerance = {tolerance}\n\n"
        "[curve]  # pooled-OD probe runs: background rate -> median probe speed\n"
        f"rate_per_h = {arr([p.rate_per_h for p in curve], '{:.0f}')}\n"
        f"median_mph = {arr([p.median_mph for p in curve], '{:.3f}')}\n\n"
        "[hours]  # index = local hour 0-23; measured_mph = -1: not verified\n"
        f"rate_per_h = {arr(hours['rate_per_h'], '{:.0f}')}\n"
        f"target_mph = {arr(hours['target_mph'], '{:.3f}')}\n"
        f"measured_mph = {arr(measured, '{:.3f}')}\n"
        f"status = {arr(list(hours['status']), '{}')}\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def calibrate_traffic(name: str, trips: str | Path, *, hours: Iterable[int] = range(24),
                      tolerance: float = 0.10, probes: int = 300, iterations: int = 5,
                      max_rate: float = 8000.0, curve_rates: Iterable[float] | None = None,
                      budget_s: float = 1200.0, root: Path | None = None, seed: int = 1,
                      data_dir: Path | None = None, net_file: Path | None = None,
                      warmup_s: float = 1200.0, window_s: float = 900.0,
                      log: Callable[[str], None] | None = None) -> CalibrationResult:
    """Fit ``networks/NAME/traffic.toml`` against the TLC sample ``trips`` (see module doc).

    ``hours`` are verified with their own OD pairs (bisection, at most ``iterations`` probe
    runs each) while the ``budget_s`` lasts; the others keep the curve's rate.
    ``net_file`` overrides the network file (tests); ``data_dir`` defaults to EVSUMO_DATA.
    """
    import os


    started = time.perf_counter()
    say = log or (lambda _msg: None)
    if not 0 < tolerance < 1:
        raise EvsumoError(f"tolerance must be in (0, 1), got {tolerance}")
    if probes < 10 or iterations < 1 or max_rate <= 0:
        raise EvsumoError("need probes >= 10, iterations >= 1 and max_rate > 0")
    if data_dir is None and os.environ.get("EVSUMO_DATA"):
        data_dir = Path(os.environ["EVSUMO_DATA"])
    trips_file = Path(trips)
    if not trips_file.is_absolute() and not trips_file.exists() and data_dir is not None:
        trips_file = data_dir / trips_file
    if not trips_file.is_file():
        raise EvsumoError(f"TLC trip sample not found: {trips}")
    net = Path(net_file) if net_file is not None else resolve_net(name, data_dir, root)
    tlc = tlc_speed_trips(trips_file, data_dir)
    targets = hourly_targets(tlc)
    say(f"TLC targets from {len(tlc):,} Manhattan trips: median "
        f"{tlc['mph'].median():.2f} mph, hourly {targets['target_mph'].min():.2f}-"
        f"{targets['target_mph'].max():.2f} mph")
    rng = np.random.default_rng(seed)

    def od_sample(frame: pd.DataFrame) -> pd.DataFrame:
        pick = rng.choice(len(frame), size=probes, replace=len(frame) < probes)
        return frame.iloc[pick]

    def run_probe(rate: float, od: pd.DataFrame, what: str) -> ProbeResult:
        p = probe_speed(net, rate, od, seed=seed, warmup_s=warmup_s, window_s=window_s)
        say(f"  probe {what}: {rate:,.0f} veh/h -> {p.median_mph:.2f} mph "
            f"({p.unfinished} unfinished, {p.background_running:,} running, {p.wall_s:.0f} s)")
        return p

    pooled = od_sample(tlc)
    rates = sorted(set(curve_rates or (0.0, max_rate / 2, max_rate)))
    curve = [run_probe(r, pooled, "curve") for r in rates]
    rows = []
    for h in range(24):
        target = float(targets.loc[h, "target_mph"])
        rate, status = rate_for_speed(curve, target)
        rows.append({"hour": h, "target_mph": target, "rate_per_h": rate, "status": status,
                     "measured_mph": math.nan, "probe_runs": 0})
    table = pd.DataFrame(rows)
    notes = []
    curve_rates_sorted = [p.rate_per_h for p in sorted(curve, key=lambda p: p.rate_per_h)]
    for h in sorted(set(hours)):
        row = table.loc[h]
        if row["status"] == "unreachable":
            continue  # the maximum rate is already too fast: no probe can help
        if time.perf_counter() - started > budget_s:
            notes.append(f"time budget reached: hours from {h} on keep the curve's rate")
            break
        target = float(row["target_mph"])
        lo, hi = 0.0, float(max(curve_rates_sorted))
        rate = float(row["rate_per_h"])
        od = od_sample(tlc[tlc["hour"] == h] if (tlc["hour"] == h).sum() >= MIN_TRIPS else tlc)
        best: tuple[float, float, float] = (math.inf, rate, math.nan)
        for i in range(iterations):
            p = run_probe(rate, od, f"hour {h:02d} #{i + 1} (target {target:.2f})")
            err = (p.median_mph - target) / target
            if abs(err) < best[0]:
                best = (abs(err), rate, p.median_mph)
            if abs(err) <= tolerance or time.perf_counter() - started > budget_s:
                break
            if err > 0:  # too fast: more traffic
                lo = rate
            else:
                hi = rate
            if hi - lo < 50:
                break
            rate = (lo + hi) / 2.0
        table.loc[h, ["rate_per_h", "measured_mph"]] = [best[1], best[2]]
        table.loc[h, "probe_runs"] = i + 1
        table.loc[h, "status"] = "within" if best[0] <= tolerance else "outside"
    path = profile_path(name, root)
    _write_profile(path, name, net, trips_file, tolerance, table, curve)
    return CalibrationResult(path, targets, curve, table, time.perf_counter() - started, notes)
