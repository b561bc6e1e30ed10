"""Traffic calibration: a speed factor and background rate per hour, so SUMO taxis match the TLC.

The target of hour *h* is the median speed (recorded distance / recorded duration) of the TLC
sample's trips picked up in hour *h* (a ±1-3 h window when the hour has fewer than
:data:`MIN_TRIPS`). SUMO's speed is measured by a **probe run**: a fresh meso co-simulation
through :class:`~evsumo.travel.sumo.SumoTravel` (the same options, routing and insertion a
scenario run uses) with random background trips at the hour's rate, every vehicle's mean
speed factor set to *f* (:mod:`evsumo.travel.sumo_speed`), a warm-up, then probe taxis
driving TLC origin-destination pairs (snapped onto the network); the probe speed is the
median of driven distance / duration (probes still driving at the deadline count with their
speed so far, so gridlock reads as slow).

Two levers per hour, because random background traffic alone cannot slow meso's taxis to
daytime TLC speeds (docs/sumo.md §6: 8,000 trips/h cost 1% of speed and 20× wall time):

* the background rate: ``background_peak`` × the hour's share of TLC pick-ups relative to
  the busiest hour (0 by default: no background);
* the speed factor *f*, searched per hour. Speed follows *f* as a power law (elasticity ~0.65
  on Manhattan), so the search is Newton steps in log space:

1. a speed-versus-factor curve on the pooled OD sample (3 probe runs), fitted as
   ``ln v = a + e ln f``; it predicts every hour's starting factor;
2. per hour to verify (``hours``, within the time budget), probe runs with that hour's OD pairs:
   ``f <- f (target / v) ** (1 / e)`` (the slope from the hour's own last two runs when sane)
   until the speed is within half the tolerance, or ``iterations`` runs.

Hours needing a factor outside :data:`~evsumo.travel.sumo_speed.SPEED_FACTOR_RANGE` keep the
bound and are flagged ``unreachable``. The result is ``networks/NAME/traffic.toml``
(:mod:`evsumo.network.traffic`, with the network file's SHA-256, so a rebuilt network ignores a
stale profile), which ``SumoTravel`` applies when a scenario sets no background traffic of its
own. This module sits above both: it runs ``SumoTravel``, which reads the profile it writes.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import simpy

from evsumo.errors import EvsumoError
from evsumo.network.build import file_sha256, resolve_net
from evsumo.network.traffic import profile_path
from evsumo.travel.base import Leg
from evsumo.travel.sumo import SumoTravel
from evsumo.travel.sumo_background import BackgroundTraffic
from evsumo.travel.sumo_speed import SPEED_FACTOR_RANGE, HourlySpeedFactor
from evsumo.travel.teleport import TeleportTravel

#: fewer trips than this in an hour: the target uses the hours either side as well.
MIN_TRIPS = 30
#: speed factors of the pooled curve.
CURVE_FACTORS = (0.6, 1.0, 1.5)
#: elasticity d ln(speed) / d ln(factor) assumed when the curve gives no usable slope.
DEFAULT_ELASTICITY = 0.65


@dataclass
class ProbeResult:
    """One probe run: the median probe-taxi speed at one background rate and speed factor."""

    rate_per_h: float
    speed_factor: float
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
    probe_runs: int
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """Curve and per-hour table as text."""
        lines = ["speed-versus-factor curve (pooled TLC OD pairs):"]
        for p in self.curve:
            lines.append(f"  factor {p.speed_factor:4.2f}, {p.rate_per_h:6,.0f} veh/h -> "
                         f"{p.median_mph:5.2f} mph ({p.probes} probes, {p.unfinished} "
                         f"unfinished, {p.wall_s:.0f} s)")
        lines.append(self.hours.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        lines += self.notes
        within = int((self.hours["status"] == "within").sum())
        lines.append(f"{within}/24 hours within tolerance; {self.probe_runs} probe runs, "
                     f"calibration wall time {self.wall_s / 60:.1f} min")
        return "\n".join(lines)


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


def hour_window(trips: pd.DataFrame, hour: int) -> tuple[pd.DataFrame, int]:
    """The trips of ``hour``, widened by ±1-3 h while fewer than :data:`MIN_TRIPS`."""
    use, window = trips[trips["hour"] == hour], 0
    while len(use) < MIN_TRIPS and window < 3:
        window += 1
        use = trips[trips["hour"].isin([(hour + k) % 24 for k in range(-window, window + 1)])]
    return use, window


def hourly_targets(trips: pd.DataFrame) -> pd.DataFrame:
    """Per hour: pick-ups in the hour, trips used, window and the median recorded speed."""
    rows = []
    for h in range(24):
        use, window = hour_window(trips, h)
        rows.append({"hour": h, "pickups": int((trips["hour"] == h).sum()),
                     "tlc_trips": int(len(use)), "window_h": window,
                     "target_mph": float(use["mph"].median()) if len(use) else math.nan})
    return pd.DataFrame(rows)


def background_rates(targets: pd.DataFrame, peak_per_h: float) -> list[float]:
    """``peak_per_h`` scaled by each hour's TLC pick-ups relative to the busiest hour."""
    pickups = targets["pickups"].to_numpy(float)
    if peak_per_h <= 0 or pickups.max() <= 0:
        return [0.0] * 24
    return [float(v) for v in peak_per_h * pickups / pickups.max()]


def probe_speed(net_file: Path, od: pd.DataFrame, *, rate_per_h: float = 0.0,
                speed_factor: float = 1.0, seed: int = 1, warmup_s: float = 1200.0,
                window_s: float = 900.0, drain_s: float = 1200.0, step_s: float = 5.0,
                mode: str = "meso") -> ProbeResult:
    """Median probe-taxi speed (mph) on ``net_file`` at a background rate and speed factor.

    ``od`` has pickup/dropoff lat/lon of the probe trips (snapped here; off-network pairs are
    skipped). Probes depart uniformly in ``[warmup_s, warmup_s + window_s)``; those still
    driving ``drain_s`` after the window count with their speed so far (distance driven /
    time since departure), so gridlock reads as slow and long trips are not lost.
    """
    started = time.perf_counter()
    travel = SumoTravel(net_file, TeleportTravel(), mode=mode, step_s=step_s,
                        background=BackgroundTraffic(None, rate_per_h, seed + 1),
                        speed_factor=HourlySpeedFactor([speed_factor] * 24), seed=seed)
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
        driving: dict[int, Leg] = {}  # car -> its leg while it drives
        pending = {"n": int(ok.size)}
        finished = env.event()

        def probe(car: int, i: int, depart: float):
            yield env.timeout(depart)
            origin, dest = (float(o.lat[i]), float(o.lon[i])), (float(d.lat[i]), float(d.lon[i]))
            travel.place(car, *origin)
            leg = driving[car] = travel.drive(car, "trip", origin, dest)
            r = yield leg.done
            driving.pop(car, None)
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
        unfinished = len(driving)
        for leg in driving.values():  # still driving: speed so far (0 if it has not moved)
            so_far = travel.where(leg)
            speeds.append(so_far.distance_mi / (so_far.duration_s / 3600.0)
                          if so_far.duration_s > 0 else 0.0)
        running = travel.vehicles_in_sumo()
    finally:
        travel.close()
    values = np.array(speeds)
    return ProbeResult(float(rate_per_h), float(speed_factor),
                       float(np.median(values)) if values.size else math.nan,
                       int(ok.size), int(unfinished), running, time.perf_counter() - started)


def fit_curve(curve: Sequence[ProbeResult]) -> tuple[float, float]:
    """``(a, e)`` of ``ln v = a + e ln f`` by least squares (``e`` at least 0.05)."""
    f = np.log([p.speed_factor for p in curve])
    v = np.log([p.median_mph for p in curve])
    if len(curve) < 2 or np.ptp(f) == 0:
        return float(v.mean() - DEFAULT_ELASTICITY * f.mean()), DEFAULT_ELASTICITY
    e, a = np.polyfit(f, v, 1)
    return float(a), float(max(e, 0.05))


def factor_for_speed(a: float, e: float, target_mph: float) -> tuple[float, bool]:
    """The factor the fitted curve needs for ``target_mph``, clipped; True if it was clipped."""
    lo, hi = SPEED_FACTOR_RANGE
    f = math.exp((math.log(target_mph) - a) / e)
    return float(min(max(f, lo), hi)), not lo <= f <= hi


def _write_profile(path: Path, name: str, net_file: Path, trips_file: Path, tolerance: float,
                   background_peak: float, hours: pd.DataFrame,
                   curve: list[ProbeResult]) -> None:
    def arr(values: Iterable, fmt: str) -> str:
        return "[" + ", ".join(fmt.format(v) if not isinstance(v, str) else f'"{v}"'
                               for v in values) + "]"

    measured = [v if math.isfinite(v) else -1.0 for v in hours["measured_mph"]]
    text = (
        "# Traffic per local hour of day, fitted by `evsumo net calibrate-traffic`; SUMO runs on\n"
        "# this network apply both levers when a scenario sets no background traffic.\n"
        f'network = "{name}"\n'
        f'net_file = "{net_file.name}"\n'
        f'net_sha256 = "{file_sha256(net_file)}"\n'
        f'trips = "{trips_file}"\n'
        f'created = "{datetime.now().isoformat(timespec="seconds")}"\n'
        f"tolerance = {tolerance}\n"
        f"background_peak_per_h = {background_peak:.0f}\n\n"
        "[curve]  # pooled-OD probe runs: speed factor -> median probe speed\n"
        f"speed_factor = {arr([p.speed_factor for p in curve], '{:.3f}')}\n"
        f"rate_per_h = {arr([p.rate_per_h for p in curve], '{:.0f}')}\n"
        f"median_mph = {arr([p.median_mph for p in curve], '{:.3f}')}\n\n"
        "[hours]  # index = local hour 0-23; measured_mph = -1: not verified\n"
        f"rate_per_h = {arr(hours['rate_per_h'], '{:.0f}')}\n"
        f"speed_factor = {arr(hours['speed_factor'], '{:.4f}')}\n"
        f"target_mph = {arr(hours['target_mph'], '{:.3f}')}\n"
        f"measured_mph = {arr(measured, '{:.3f}')}\n"
        f"status = {arr(list(hours['status']), '{}')}\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def calibrate_traffic(name: str, trips: str | Path, *, hours: Iterable[int] = range(24),
                      tolerance: float = 0.10, probes: int = 300, iterations: int = 4,
                      background_peak: float = 0.0,
                      curve_factors: Sequence[float] = CURVE_FACTORS,
                      budget_s: float = 1800.0, root: Path | None = None, seed: int = 1,
                      data_dir: Path | None = None, net_file: Path | None = None,
                      warmup_s: float = 1200.0, window_s: float = 900.0,
                      log: Callable[[str], None] | None = None) -> CalibrationResult:
    """Fit ``networks/NAME/traffic.toml`` against the TLC sample ``trips`` (see module doc).

    ``hours`` are verified with their own OD pairs (at most ``iterations`` probe runs each)
    while the ``budget_s`` lasts; the others keep the curve's factor (status ``predicted``).
    ``net_file`` overrides the network file (tests); ``data_dir`` defaults to EVSUMO_DATA.
    """
    started = time.perf_counter()
    say = log or (lambda _msg: None)
    if not 0 < tolerance < 1:
        raise EvsumoError(f"tolerance must be in (0, 1), got {tolerance}")
    if probes < 10 or iterations < 1 or background_peak < 0:
        raise EvsumoError("need probes >= 10, iterations >= 1 and background_peak >= 0")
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
    rates = background_rates(targets, background_peak)
    say(f"TLC targets from {len(tlc):,} Manhattan trips: median {tlc['mph'].median():.2f} mph,"
        f" hourly {targets['target_mph'].min():.2f}-{targets['target_mph'].max():.2f} mph; "
        f"background {min(rates):,.0f}-{max(rates):,.0f} veh/h")
    rng = np.random.default_rng(seed)
    runs = {"n": 0}

    def od_sample(frame: pd.DataFrame) -> pd.DataFrame:
        """``probes`` OD pairs: a random subset, or every trip equally often when fewer."""
        n = len(frame)
        if n >= probes:
            return frame.iloc[rng.choice(n, size=probes, replace=False)]
        pick = np.concatenate([np.repeat(np.arange(n), probes // n),
                               rng.choice(n, size=probes % n, replace=False)])
        return frame.iloc[pick]

    def run_probe(rate: float, factor: float, od: pd.DataFrame, what: str) -> ProbeResult:
        p = probe_speed(net, od, rate_per_h=rate, speed_factor=factor, seed=seed,
                        warmup_s=warmup_s, window_s=window_s)
        runs["n"] += 1
        say(f"  [{time.perf_counter() - started:5.0f} s] {what}: factor {factor:.3f}, "
            f"{rate:,.0f} veh/h -> {p.median_mph:.2f} mph ({p.unfinished} unfinished, "
            f"{p.wall_s:.0f} s)")
        return p

    curve_rate = float(np.median(rates))
    pooled = od_sample(tlc)
    curve = [run_probe(curve_rate, f, pooled, "curve") for f in sorted(set(curve_factors))]
    a, e = fit_curve(curve)
    say(f"curve fit: mph = {math.exp(a):.2f} x factor^{e:.3f}")
    rows = []
    for h in range(24):
        target = float(targets.loc[h, "target_mph"])
        factor, clipped = factor_for_speed(a, e, target)
        rows.append({"hour": h, "target_mph": target, "rate_per_h": rates[h],
                     "speed_factor": factor, "measured_mph": math.nan, "rel_error": math.nan,
                     "probe_runs": 0, "status": "unreachable" if clipped else "predicted"})
    table = pd.DataFrame(rows)
    notes = []
    todo = sorted(set(hours))
    for k, h in enumerate(todo, 1):
        if time.perf_counter() - started > budget_s:
            notes.append(f"time budget reached: hours from {h:02d} on keep the curve's factor")
            break
        target, rate = float(table.loc[h, "target_mph"]), rates[h]
        factor = float(table.loc[h, "speed_factor"])
        od = od_sample(hour_window(tlc, h)[0])
        tried: list[tuple[float, float]] = []  # (factor, mph) of this hour's runs
        for _ in range(iterations):
            p = run_probe(rate, factor, od, f"hour {h:02d} ({k}/{len(todo)}, target "
                          f"{target:.2f})")
            tried.append((factor, p.median_mph))
            if abs(p.median_mph - target) <= tolerance / 2 * target:
                break
            slope = e
            if len(tried) >= 2 and tried[-1][0] != tried[-2][0]:
                own = (math.log(tried[-1][1] / tried[-2][1])
                       / math.log(tried[-1][0] / tried[-2][0]))
                slope = own if 0.2 <= own <= 1.5 else e
            lo, hi = SPEED_FACTOR_RANGE
            nxt = min(max(factor * (target / p.median_mph) ** (1.0 / slope), lo), hi)
            if abs(nxt - factor) < 1e-3:  # stuck at a bound
                break
            factor = nxt
        best_f, best_v = min(tried, key=lambda fv: abs(fv[1] - target))
        err = (best_v - target) / target
        at_bound = best_f in SPEED_FACTOR_RANGE
        table.loc[h, ["speed_factor", "measured_mph", "rel_error"]] = [best_f, best_v, err]
        table.loc[h, "probe_runs"] = len(tried)
        table.loc[h, "status"] = ("within" if abs(err) <= tolerance
                                  else "unreachable" if at_bound else "outside")
    path = profile_path(name, root)
    _write_profile(path, name, net, trips_file, tolerance, background_peak, table, curve)
    return CalibrationResult(path, targets, curve, table, time.perf_counter() - started,
                             runs["n"], notes)
