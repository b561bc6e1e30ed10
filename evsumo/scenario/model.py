"""The frozen scenario: every field with its default, its documentation and its check.

A scenario is a tree of frozen dataclasses. Each field carries ``metadata`` with ``doc`` (shown
by ``evsumo scenario fields`` and in the README) and optionally ``check``, a predicate with a
message, so loading validates everything in one place (:mod:`evsumo.scenario.load`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from evsumo.errors import EvsumoError
from evsumo.paths import locate, places
from evsumo.region import NYC_BOUNDS


def _f(default, doc: str, check=None, choices=None, path: bool = False):
    """A documented dataclass field; ``check`` is ``(predicate, message)``; ``path`` marks an
    input path (or paths), resolved by the rule of :mod:`evsumo.paths`."""
    meta: dict[str, object] = {"doc": doc}
    if path:
        meta["path"] = True
    if check is not None:
        meta["check"] = check
    if choices is not None:
        meta["choices"] = tuple(choices)
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults")
    return field(default=default, metadata=meta)


def check_field(cls, key: str, value, where: str) -> None:
    """Apply the field check of ``cls.key`` to ``value``; the message starts with ``where``."""
    meta = next(f.metadata for f in dataclasses.fields(cls) if f.name == key)
    if "check" in meta:
        predicate, message = meta["check"]
        if not predicate(value):
            raise EvsumoError(f"{where}: {message} (got {value!r})")


POSITIVE = (lambda v: v > 0, "must be > 0")
NON_NEGATIVE = (lambda v: v >= 0, "must be >= 0")
FRACTION = (lambda v: 0 <= v <= 1, "must be in [0, 1]")
AT_LEAST_ONE = (lambda v: v >= 1, "must be >= 1")
HOUR = (lambda v: 0 <= v < 24, "must be an hour in [0, 24)")
PERCENTILES = (lambda v: len(v) == 2 and 0 <= v[0] < v[1] <= 100,
               "must be [low, high] with 0 <= low < high <= 100")
BOUNDS = (lambda v: len(v) == 4 and -90 <= v[0] < v[1] <= 90 and -180 <= v[2] < v[3] <= 180,
          "must be [lat_min, lat_max, lon_min, lon_max] with min < max, latitudes in [-90, 90] "
          "and longitudes in [-180, 180]")


def within(low: float, high: float, low_open: bool = False):
    """A check that a value lies in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    def text(v: float) -> str:
        return f"{int(v):,}" if float(v).is_integer() else f"{v:g}"

    if low_open:
        return (lambda v: low < v <= high, f"must be in ({text(low)}, {text(high)}]")
    return (lambda v: low <= v <= high, f"must be in [{text(low)}, {text(high)}]")


# Generous physical limits: anything outside is a typo or a unit mistake (docs/scenario.md,
# "Validation"). Sizes are capped so that the per-car and per-trip arrays fit in memory.
MAX_FLEET = 1_000_000
MAX_STATIONS = 100_000
MAX_POSTS = 1_000
MAX_DURATION_H = 8784.0  # a leap year
MAX_ETA_CANDIDATES = 1_000   # network ETAs per request or per car sent to charge

MANHATTAN_BOUNDS = (40.70, 40.88, -74.02, -73.91)


@dataclass(frozen=True)
class FleetSection:
    size: int = _f(200, "number of EVs; 0 with `size_from_demand = true`", within(0, MAX_FLEET))
    size_from_demand: bool = _f(False, "fleet = peak number of concurrent trips of the demand")
    battery_kwh: float = _f(51.25, "usable battery pack, kWh (Tesla Model 3 SR after 10% wear)",
                            within(1, 1000))
    consumption_wh_per_mi: float = _f(230.0, "energy use, Wh per mile", within(50, 3000))
    charge_rate_kw: float = _f(20.0, "charging power per post, kW", within(0.5, 1000))
    initial_soc_min: float = _f(0.7, "initial SoC drawn uniformly from [min, max]", FRACTION)
    initial_soc_max: float = _f(0.95, "upper end of the initial SoC draw", FRACTION)
    placement: str = _f("pickups", "initial positions: random pickup points of the demand, "
                        "uniform in the demand bounds, or from `placement_file`",
                        choices=("pickups", "uniform", "file"))
    placement_file: str = _f("", "CSV/Parquet with lat, lon columns (placement = 'file'); "
                             "a `soc` column there sets the initial SoC instead of the draw",
                             path=True)


@dataclass(frozen=True)
class ChargerSection:
    count: int = _f(20, "number of charging stations", within(1, MAX_STATIONS))
    posts: int = _f(4, "charging posts per station", within(1, MAX_POSTS))
    placement: str = _f("pickups", "sites: random pickup points within `percentile_bounds`, "
                        "uniform in the demand bounds, uniform_near_pickups (uniform over the "
                        "pickups' bounding box, keeping points within `near_pickup_min` of a "
                        "pickup), or from `file`",
                        choices=("pickups", "uniform", "uniform_near_pickups", "file"))
    near_pickup_min: float = _f(2.0, "uniform_near_pickups: a site is kept if some pickup is "
                                "within this many minutes (straight-line Manhattan distance at "
                                "travel.speed_mph)", POSITIVE)
    percentile_bounds: tuple[float, float] = _f(
        (5.0, 95.0), "latitude/longitude percentile window for pickup-based sites", PERCENTILES)
    file: str = _f("", "CSV/Parquet with lat, lon (and optional posts) columns", path=True)


@dataclass(frozen=True)
class MatchingSection:
    policy: str = _f("power_of_d", "selector: closest, closest_available, power_of_d, "
                     "adaptive_d, or a user-registered name")
    available: str = _f("idle_charging_waiting",
                        "available-set filter: idle, idle_charging_waiting, "
                        "idle_charging_waiting_driving, charging_min_time, or a registered name")
    d: float = _f(10.0, "power-of-d: number of closest cars; fractional d = floor(d) + "
                  "Bernoulli(d - floor(d))", AT_LEAST_ONE)
    min_charging_min: float = _f(10.0, "charging_min_time filter: minutes charged before a "
                                 "charging car counts as available", NON_NEGATIVE)
    adaptive_start_d: int = _f(5, "adaptive_d: initial d", AT_LEAST_ONE)
    adaptive_window: int = _f(1000, "adaptive_d: arrivals per adjustment window", AT_LEAST_ONE)
    adaptive_threshold: float = _f(0.05, "adaptive_d: +1 when the window-average share of idle "
                                   "high-SoC cars exceeds this and trips were dropped", FRACTION)
    adaptive_high_soc: float = _f(0.8, "adaptive_d: SoC at or above which an idle car counts "
                                  "as high-SoC", FRACTION)
    adaptive_max_d: int = _f(50, "adaptive_d: upper limit of d", AT_LEAST_ONE)
    reserve: str = _f("nearest_charger", "energy kept after drop-off: enough to reach the "
                      "charger nearest the drop-off, or none", choices=("nearest_charger", "none"))
    reserve_factor: float = _f(1.0, "the reserve is this many times the miles to the charger "
                               "nearest the drop-off", NON_NEGATIVE)
    min_soc: float = _f(0.0, "SoC that must remain after the trip and the reserve", FRACTION)
    max_pickup_min: float = _f(0.0, "a car whose pickup (estimated, or over the network with "
                               "eta = 'network') takes longer than this many minutes is not "
                               "matched (0: no limit)", NON_NEGATIVE)
    eta: str = _f("estimate", "pickup times that rank cars: estimate (the travel model's cheap "
                  "estimate) or network (the nearest candidates re-ranked by their travel time "
                  "over the network now; docs/model.md, Network ETAs)",
                  choices=("estimate", "network"))
    eta_candidates: int = _f(10, "eta = 'network': cars re-ranked per request, the nearest by "
                             "the estimate and the nearest feasible ones (at least 2 ceil(d) "
                             "with power_of_d)", within(1, MAX_ETA_CANDIDATES))


@dataclass(frozen=True)
class ChargingSection:
    threshold: str = _f("always", "C(t): always (constant `always_value`), night (day/night "
                        "values), schedule (piecewise by hour), or a registered name")
    always_value: float = _f(0.95, "C(t) for threshold = 'always'", FRACTION)
    day_value: float = _f(0.4, "C(t) by day for threshold = 'night'", FRACTION)
    night_value: float = _f(0.95, "C(t) at night for threshold = 'night'", FRACTION)
    night_start_h: float = _f(23.0, "night starts (hour of day, inclusive)", HOUR)
    night_end_h: float = _f(6.0, "night ends (hour of day, exclusive)", HOUR)
    schedule: tuple[tuple[float, float], ...] = _f(
        ((0.0, 0.95),), "threshold = 'schedule': [[hour, C], ...] piecewise constant from each "
        "hour until the next; the first hour must be 0")
    alpha: float = _f(1.0, "charger availability: free posts > alpha × cars driving there",
                      FRACTION)
    alpha_check: str = _f("per_car", "when the alpha rule is evaluated: per_car (again after "
                          "each car sent to a station) or per_arrival (once per request, before "
                          "any car is sent)", choices=("per_car", "per_arrival"))
    snapshot: bool = _f(False, "matching sees the fleet as it was before this arrival's "
                        "charging decision: a car just sent to a charger is still available")
    charger_choice: str = _f("closest_available", "closest_available, power_of_d, or a "
                             "registered name")
    charger_d: int = _f(3, "power_of_d charger choice: chargers considered", AT_LEAST_ONE)
    interruption: bool = _f(True, "a dispatched car may leave a charger queue, a charge or a "
                            "drive to a charger (off: only idle cars are dispatched)")
    target_soc: float = _f(1.0, "charge up to this SoC unless interrupted", FRACTION)
    eta: str = _f("estimate", "distances that rank stations: estimate (the ranking geometry and "
                  "the travel model's estimate) or network (the nearest stations re-ranked by "
                  "their travel time over the network now; docs/model.md, Network ETAs)",
                  choices=("estimate", "network"))
    eta_candidates: int = _f(5, "eta = 'network': stations re-ranked per car sent, the nearest "
                             "and the nearest available ones (at least 2 charger_d with "
                             "power_of_d)", within(1, MAX_ETA_CANDIDATES))


@dataclass(frozen=True)
class TravelSection:
    model: str = _f("teleport", "teleport (the paper's model) or sumo (libsumo co-simulation)",
                    choices=("teleport", "sumo"))
    distance: str = _f("haversine", "teleport distance: haversine or manhattan",
                       choices=("haversine", "manhattan"))
    correction_factor: float = _f(1.35, "road miles per straight-line mile", within(0.5, 5))
    speed_mph: float = _f(11.21, "average speed (TLC 2024 taxis: 11.21 mph)", within(1, 100))
    calibration: str = _f("", "file from `evsumo data calibrate`; sets correction_factor and "
                          "speed_mph", path=True)
    trip_legs: str = _f("model", "passenger leg: model (the travel model drives it) or "
                        "recorded (the trip table's trip_duration_s truncated to whole minutes "
                        "and trip_distance_mi, where present; teleport only)",
                        choices=("model", "recorded"))


@dataclass(frozen=True)
class SumoSection:
    net: str = _f("manhattan", "network name under networks/ or a .net.xml(.gz) path",
                  path=True)
    mode: str = _f("meso", "SUMO model: meso (mesoscopic) or micro", choices=("meso", "micro"))
    step_s: float = _f(5.0, "SUMO step length, s (micro: use 1)", within(0.001, 60))
    routing: str = _f("current", "how fleet drives are routed: current (evsumo's Dijkstra on "
                      "SUMO's current edge travel times) or astar/dijkstra (SUMO's findRoute "
                      "on free-flow times)", choices=("current", "astar", "dijkstra"))
    reroute_interval_s: float = _f(60.0, "how often (simulated s) the edge travel times of "
                                   "routes and network ETAs are re-read from SUMO",
                                   within(1, 86_400))
    snap_max_m: float = _f(200.0, "points farther than this from a road are dropped",
                           within(0, 10_000, low_open=True))
    gui: bool = _f(False, "run sumo-gui (needs a display)")
    outputs: tuple[str, ...] = _f((), "SUMO outputs to write into the run folder, e.g. "
                                  "[\"tripinfo\", \"fcd\"]")
    background_file: str = _f("", "route/trip file of background (non-fleet) traffic",
                              path=True)
    background_rate_per_h: float = _f(0.0, "random background trips per hour", within(0, 1_000_000))
    traffic_profile: bool = _f(True, "use networks/NAME/traffic.toml (`evsumo net "
                               "calibrate-traffic`: background rate and speed factor per hour) "
                               "when no background traffic is set")
    extra_args: tuple[str, ...] = _f((), "extra sumo command-line arguments")


@dataclass(frozen=True)
class DemandSection:
    source: str = _f("synthetic", "synthetic (paper §4.1.1 Poisson), file (trip table), "
                     "tlc (TLC trip records), tlc_synth (TLC-calibrated synthetic)",
                     choices=("synthetic", "file", "tlc", "tlc_synth"))
    rate_per_min: float = _f(10.0, "synthetic: Poisson arrivals per minute",
                             within(0, 10_000, low_open=True))
    bounds: tuple[float, float, float, float] = _f(
        MANHATTAN_BOUNDS, "synthetic: [lat_min, lat_max, lon_min, lon_max]", BOUNDS)
    region: tuple[float, float, float, float] = _f(
        NYC_BOUNDS, "teleport travel: [lat_min, lat_max, lon_min, lon_max] every trip end, "
        "station and car must lie in (SUMO travel: the network's area widened by 50 km)",
        BOUNDS)
    file: str = _f("", "file: trip table path (CSV/Parquet); tlc/tlc_synth: TLC file",
                   path=True)
    files: tuple[str, ...] = _f((), "tlc: several TLC files", path=True)
    tlc_month: str = _f("", "tlc/tlc_synth: a month of the TLC's trip records, KIND:YYYY-MM "
                        "(e.g. yellow:2024-05), downloaded into the cache when missing "
                        "(`evsumo data tlc --download`)")
    trips_per_day: float = _f(75000.0, "tlc_synth: target daily volume",
                              within(0, 10_000_000, low_open=True))
    manhattan_only: bool = _f(False, "tlc/tlc_synth: keep trips with both ends in Manhattan")
    lat_percentiles: tuple[float, float] = _f((0.0, 100.0), "tlc: latitude percentile window",
                                              PERCENTILES)
    lon_percentiles: tuple[float, float] = _f((0.0, 100.0), "tlc: longitude percentile window",
                                              PERCENTILES)
    zones: str = _f("", "taxi-zone GeoJSON/shapefile (default: the data folder's)", path=True)


@dataclass(frozen=True)
class OutputSection:
    dir: str = _f("runs", "parent folder of run folders")
    timeseries_step_s: float = _f(60.0, "fleet time-series resolution, s",
                                  within(0, 86_400, low_open=True))
    plots: bool = _f(True, "write PNG plots")
    progress: bool = _f(True, "show a progress bar over simulated time")


@dataclass(frozen=True)
class Scenario:
    name: str = _f("scenario", "scenario name (used for the run folder)")
    preset: str = _f("", "a named set of defaults for the keys below: \"\" (evsumo's) or "
                     "paper (the paper authors' code; docs/model.md, Paper mode)",
                     choices=("", "paper"))
    start: datetime = _f(datetime(2024, 5, 1), "start, local New York time (ISO 8601); a "
                         "written UTC offset is converted to New York time",
                         (lambda v: 1900 <= v.year <= 2200, "must be a time in the years "
                          "1900 to 2200"))
    duration_h: float = _f(4.0, "simulated hours of arrivals",
                           within(0, MAX_DURATION_H, low_open=True))
    seed: int = _f(1, "seed of every random draw (demand, placement, fractional d, SUMO)",
                   NON_NEGATIVE)
    plugins: tuple[str, ...] = _f((), "Python files (.py) or module names that register user "
                                  "policies, imported before the policy names are checked",
                                  path=True)
    fleet: FleetSection = field(default_factory=FleetSection)
    chargers: ChargerSection = field(default_factory=ChargerSection)
    matching: MatchingSection = field(default_factory=MatchingSection)
    charging: ChargingSection = field(default_factory=ChargingSection)
    travel: TravelSection = field(default_factory=TravelSection)
    sumo: SumoSection = field(default_factory=SumoSection)
    demand: DemandSection = field(default_factory=DemandSection)
    output: OutputSection = field(default_factory=OutputSection)
    base_dir: Path = field(default=Path("."), metadata={"doc": "folder relative paths are "
                           "resolved against (the scenario file's folder)", "internal": True})
    data_dir: Path | None = field(default=None, metadata={"doc": "the real-data folder "
                                  "(EVSUMO_DATA)", "internal": True})

    @property
    def duration_s(self) -> float:
        """Simulated seconds of arrivals."""
        return self.duration_h * 3600.0

    def resolve(self, path: str) -> Path:
        """A path from the scenario by the rule of :mod:`evsumo.paths`: relative to the
        scenario file's folder, else the data folder; where it would be if found nowhere."""
        return locate(path, self.base_dir, self.data_dir) or places(path, self.base_dir,
                                                                    self.data_dir)[0]


SECTIONS = {
    "fleet": FleetSection, "chargers": ChargerSection, "matching": MatchingSection,
    "charging": ChargingSection, "travel": TravelSection, "sumo": SumoSection,
    "demand": DemandSection, "output": OutputSection,
}
