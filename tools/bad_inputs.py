"""Feed evsumo bad inputs and count how it answers: clean refusals, tracebacks, hangs, silent runs.

Every case is a command line (``evsumo run ...``, ``evsumo data calibrate ...``) on small files
written into a fresh folder: scenario values, trip tables, charger/fleet site files,
calibration files and SUMO network files. Each should end with exit code 2 and one error line
naming the offending key or file; ``tests/test_bad_inputs.py`` asserts that for every case.
This tool runs the same table in subprocesses, so it can measure any checkout, including one
that crashes or hangs:

    python tools/bad_inputs.py                                  # this checkout
    python tools/bad_inputs.py --pythonpath ../main-before -v   # another checkout, every case

The tool uses only the standard library (the checkout under test may not import). A case's
child process gets ``--timeout`` seconds (then it counts as a hang) and ``--mem-gb`` of address
space (a case that needs more fails with MemoryError, counted as a traceback, instead of
exhausting the machine).
"""

from __future__ import annotations

import argparse
import gzip
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: a scenario that runs in a fraction of a second in teleport mode
TINY = """duration_h = 0.5
[fleet]
size = 5
[chargers]
count = 2
[demand]
rate_per_min = 2.0
[output]
plots = false
progress = false
"""
HEADER = "request_time_s,pickup_lat,pickup_lon,dropoff_lat,dropoff_lon\n"
GOOD_TRIPS = ("60,40.750,-73.980,40.760,-73.970\n300,40.760,-73.970,40.750,-73.990\n"
              "600,40.740,-73.990,40.760,-73.980\n")
BOSTON = "60,42.36,-71.06,42.35,-71.07\n300,42.35,-71.05,42.36,-71.06\n"
CALIBRATION = "r2 = 0.9\ntest_mse = 1.0\nn_train = 8\nn_test = 2\n"

Content = str | bytes | Callable[[Path], str | bytes]


@dataclass(frozen=True)
class Case:
    """One bad input: the command line after ``evsumo`` ("{dir}" is the case folder, "{grid}"
    a small valid SUMO network), the files to write there, and what the error must name."""

    name: str
    argv: tuple[str, ...]
    needles: tuple[str, ...]
    files: tuple[tuple[str, Content], ...] = ()


def run(*extra: str) -> tuple[str, ...]:
    """``evsumo run`` on the tiny scenario, writing into the case folder."""
    return ("run", "{dir}/s.toml", "--no-progress", "--out", "{dir}/run", *extra)


def trip_file(*extra: str) -> tuple[str, ...]:
    """``run`` with ``trips.csv`` as the demand."""
    return run("--set", "demand.source='file'", "--set", "demand.file='trips.csv'", *extra)


def sites(*extra: str) -> tuple[str, ...]:
    """``run`` with ``chargers.csv`` as the charging stations."""
    return run("--set", "chargers.placement='file'", "--set", "chargers.file='chargers.csv'",
               *extra)


def cars(*extra: str) -> tuple[str, ...]:
    """``run`` with ``cars.csv`` as the initial car positions."""
    return run("--set", "fleet.placement='file'", "--set", "fleet.placement_file='cars.csv'",
               *extra)


def calibrated(*extra: str) -> tuple[str, ...]:
    """``run`` with ``cal.toml`` as the travel calibration."""
    return run("--set", "travel.calibration='cal.toml'", *extra)


def calibrate() -> tuple[str, ...]:
    """``evsumo data calibrate`` on ``trips.csv``."""
    return ("data", "calibrate", "{dir}/trips.csv", "--out", "{dir}/cal.toml")


def recorded_trips(distance_mi: str, duration_s: str, n: int = 12) -> str:
    """A trip table with recorded distance and duration columns (for calibrate)."""
    rows = [f"{60 * i},40.75,{-73.99 + 0.002 * i:.3f},40.76,-73.97,{distance_mi},{duration_s}"
            for i in range(n)]
    return HEADER.strip() + ",trip_distance_mi,trip_duration_s\n" + "\n".join(rows) + "\n"


def site_rows(rows: str, header: str = "lat,lon") -> str:
    return f"{header}\n{rows}"


def five_cars(lat: str, lon: str) -> str:
    return "lat,lon\n" + f"{lat},{lon}\n" * 5


def truncated_gz(grid: Path) -> bytes:
    packed = gzip.compress(grid.read_bytes())
    return packed[: len(packed) // 2]


def truncated_xml(grid: Path) -> bytes:
    data = grid.read_bytes()
    return data[: len(data) // 2]


def _set(key: str, value: str, *more: str) -> tuple[str, ...]:
    return run("--set", f"{key}={value}", *more)


CASES: list[Case] = [
    # -- scenario values, through --set (the same path as the scenario file) ------------------
    Case("value/start_year_1_utc", _set("start", "0001-01-01T00:00:00Z"), ("start",)),
    Case("value/start_year_9999", _set("start", "9999-12-31T23:00:00"), ("start",)),
    Case("value/duration_inf", _set("duration_h", "inf"), ("duration_h",)),
    Case("value/duration_nan", _set("duration_h", "nan"), ("duration_h",)),
    Case("value/duration_huge", _set("duration_h", "100000"), ("duration_h",)),
    Case("value/battery_inf", _set("fleet.battery_kwh", "inf"), ("fleet.battery_kwh",)),
    Case("value/battery_huge", _set("fleet.battery_kwh", "5000"), ("fleet.battery_kwh",)),
    Case("value/battery_negative", _set("fleet.battery_kwh", "-5"), ("fleet.battery_kwh",)),
    Case("value/consumption_kwh_units", _set("fleet.consumption_wh_per_mi", "0.23"),
         ("fleet.consumption_wh_per_mi",)),
    Case("value/consumption_nan", _set("fleet.consumption_wh_per_mi", "nan"),
         ("fleet.consumption_wh_per_mi",)),
    Case("value/charge_rate_inf", _set("fleet.charge_rate_kw", "inf"), ("fleet.charge_rate_kw",)),
    Case("value/charge_rate_huge", _set("fleet.charge_rate_kw", "20000"),
         ("fleet.charge_rate_kw",)),
    Case("value/soc_nan", _set("fleet.initial_soc_min", "nan"), ("fleet.initial_soc_min",)),
    Case("value/soc_min_above_max", _set("fleet.initial_soc_min", "0.9", "--set",
                                         "fleet.initial_soc_max=0.5"),
         ("fleet.initial_soc_min",)),
    Case("value/speed_inf", _set("travel.speed_mph", "inf"), ("travel.speed_mph",)),
    Case("value/speed_tiny", _set("travel.speed_mph", "0.01"), ("travel.speed_mph",)),
    Case("value/speed_kmh_typo", _set("travel.speed_mph", "1121"), ("travel.speed_mph",)),
    Case("value/factor_nan", _set("travel.correction_factor", "nan"),
         ("travel.correction_factor",)),
    Case("value/factor_huge", _set("travel.correction_factor", "135"),
         ("travel.correction_factor",)),
    Case("value/d_inf", _set("matching.d", "inf"), ("matching.d",)),
    Case("value/alpha_nan", _set("charging.alpha", "nan"), ("charging.alpha",)),
    Case("value/schedule_nan", _set("charging.schedule", "[[0, nan]]"), ("charging.schedule",)),
    Case("value/timeseries_step_tiny", _set("output.timeseries_step_s", "1e-9"),
         ("output.timeseries_step_s",)),
    Case("value/sumo_step_tiny", _set("sumo.step_s", "1e-5", "--net", "{grid}"), ("sumo.step_s",)),
    Case("value/sumo_steps_too_many", _set("sumo.step_s", "0.001", "--net", "{grid}"),
         ("sumo.step_s",)),
    Case("value/snap_inf", _set("sumo.snap_max_m", "inf"), ("sumo.snap_max_m",)),
    Case("value/fleet_too_big", _set("fleet.size", "10000000"), ("fleet.size",)),
    Case("value/stations_too_many", _set("chargers.count", "1000000"), ("chargers.count",)),
    Case("value/posts_too_many", _set("chargers.posts", "5000"), ("chargers.posts",)),
    Case("value/demand_too_big", _set("demand.rate_per_min", "9000", "--set", "duration_h=8000",
                                      "--set", "output.timeseries_step_s=3600"),
         ("demand.rate_per_min",)),
    Case("value/bounds_swapped", _set("demand.bounds", "[-74.02, -73.91, 40.70, 40.88]"),
         ("demand.bounds", "swapped")),
    Case("value/bounds_boston", _set("demand.bounds", "[42.3, 42.4, -71.1, -71.0]"),
         ("demand.bounds",)),
    Case("value/bounds_latitude_95", _set("demand.bounds", "[40.7, 95, -74.0, -73.9]"),
         ("demand.bounds",)),
    Case("value/region_inverted", _set("demand.region", "[41.2, 40.3, -74.6, -73.3]"),
         ("demand.region",)),
    Case("value/file_nan", ("run", "{dir}/nan.toml", "--no-progress", "--out", "{dir}/run"),
         ("duration_h",), (("nan.toml", "duration_h = nan\n"),)),
    Case("value/file_inf_battery", ("run", "{dir}/inf.toml", "--no-progress", "--out",
                                    "{dir}/run"),
         ("fleet.battery_kwh",), (("inf.toml", "[fleet]\nbattery_kwh = inf\n"),)),
    # -- trip tables (demand.source = "file") -------------------------------------------------
    Case("trips/missing_column", trip_file(), ("trips.csv", "dropoff_lon"),
         (("trips.csv", "request_time_s,pickup_lat,pickup_lon,dropoff_lat\n"
           "1,40.75,-73.98,40.76\n"),)),
    Case("trips/not_numeric", trip_file(), ("trips.csv", "pickup_lat"),
         (("trips.csv", HEADER + GOOD_TRIPS + "900,north,-73.98,40.76,-73.97\n"),)),
    Case("trips/time_inf", trip_file(), ("trips.csv", "request_time_s"),
         (("trips.csv", HEADER + GOOD_TRIPS + "inf,40.75,-73.98,40.76,-73.97\n"),)),
    Case("trips/time_negative", trip_file(), ("trips.csv", "request_time_s"),
         (("trips.csv", HEADER + "-60,40.75,-73.98,40.76,-73.97\n" + GOOD_TRIPS),)),
    Case("trips/all_after_duration", trip_file(), ("trips.csv", "no trips"),
         (("trips.csv", HEADER + "99999,40.75,-73.98,40.76,-73.97\n"),)),
    Case("trips/header_only", trip_file(), ("trips.csv", "no trips"), (("trips.csv", HEADER),)),
    Case("trips/swapped", trip_file(), ("trips.csv", "swapped"),
         (("trips.csv", HEADER + "60,-73.98,40.75,-73.97,40.76\n"
           "300,-73.97,40.76,-73.99,40.75\n"),)),
    Case("trips/boston", trip_file(), ("trips.csv", "demand.region"),
         (("trips.csv", HEADER + BOSTON),)),
    Case("trips/null_island", trip_file(), ("trips.csv", "outside"),
         (("trips.csv", HEADER + GOOD_TRIPS + "900,0,0,0,0\n"),)),
    Case("trips/latitude_140", trip_file(), ("trips.csv", "pickup_lat"),
         (("trips.csv", HEADER + "60,140.75,-73.98,40.76,-73.97\n"),)),
    Case("trips/negative_recorded_duration", trip_file(), ("trips.csv", "trip_duration_s"),
         (("trips.csv", HEADER.strip() + ",trip_duration_s\n"
           "60,40.75,-73.98,40.76,-73.97,-300\n"),)),
    Case("trips/far_from_network", trip_file("--net", "{grid}"), ("trips.csv", "network"),
         (("trips.csv", HEADER + BOSTON),)),
    # -- charger and fleet site files ---------------------------------------------------------
    Case("sites/posts_fraction", sites(), ("chargers.csv", "posts"),
         (("chargers.csv", site_rows("40.75,-73.98,2.5\n40.76,-73.97,4\n", "lat,lon,posts")),)),
    Case("sites/posts_zero", sites(), ("chargers.csv", "posts"),
         (("chargers.csv", site_rows("40.75,-73.98,0\n40.76,-73.97,4\n", "lat,lon,posts")),)),
    Case("sites/posts_negative", sites(), ("chargers.csv", "posts"),
         (("chargers.csv", site_rows("40.75,-73.98,-1\n40.76,-73.97,4\n", "lat,lon,posts")),)),
    Case("sites/posts_missing", sites(), ("chargers.csv", "posts"),
         (("chargers.csv", site_rows("40.75,-73.98,\n40.76,-73.97,4\n", "lat,lon,posts")),)),
    Case("sites/posts_word", sites(), ("chargers.csv", "posts"),
         (("chargers.csv", site_rows("40.75,-73.98,four\n40.76,-73.97,4\n", "lat,lon,posts")),)),
    Case("sites/swapped", sites(), ("chargers.csv", "swapped"),
         (("chargers.csv", site_rows("-73.98,40.75\n-73.97,40.76\n")),)),
    Case("sites/boston", sites(), ("chargers.csv", "demand.region"),
         (("chargers.csv", site_rows("42.36,-71.06\n42.35,-71.05\n")),)),
    Case("sites/latitude_200", sites(), ("chargers.csv", "lat"),
         (("chargers.csv", site_rows("200,-73.98\n40.76,-73.97\n")),)),
    Case("sites/lat_word", sites(), ("chargers.csv", "lat"),
         (("chargers.csv", site_rows("north,-73.98\n40.76,-73.97\n")),)),
    Case("sites/no_lon_column", sites(), ("chargers.csv", "lon"),
         (("chargers.csv", "lat,long\n40.75,-73.98\n"),)),
    Case("cars/swapped", cars(), ("cars.csv", "swapped"),
         (("cars.csv", five_cars("-73.98", "40.75")),)),
    Case("cars/lat_word", cars(), ("cars.csv", "lat"), (("cars.csv", five_cars("x", "-73.98")),)),
    Case("cars/lon_inf", cars(), ("cars.csv", "lon"), (("cars.csv", five_cars("40.75", "inf")),)),
    # -- calibration files (travel.calibration) and `evsumo data calibrate` -------------------
    Case("calibration/factor_inf", calibrated(), ("travel.calibration", "correction_factor"),
         (("cal.toml", "correction_factor = inf\nspeed_mph = 11.0\n" + CALIBRATION),)),
    Case("calibration/factor_nan", calibrated(), ("travel.calibration", "correction_factor"),
         (("cal.toml", "correction_factor = nan\nspeed_mph = 11.0\n" + CALIBRATION),)),
    Case("calibration/factor_bool", calibrated(), ("travel.calibration", "correction_factor"),
         (("cal.toml", "correction_factor = true\nspeed_mph = 11.0\n" + CALIBRATION),)),
    Case("calibration/factor_huge", calibrated(), ("travel.calibration", "correction_factor"),
         (("cal.toml", "correction_factor = 50.0\nspeed_mph = 11.0\n" + CALIBRATION),)),
    Case("calibration/speed_inf", calibrated(), ("travel.calibration", "speed_mph"),
         (("cal.toml", "correction_factor = 1.3\nspeed_mph = inf\n" + CALIBRATION),)),
    Case("calibration/speed_zero", calibrated(), ("travel.calibration", "speed_mph"),
         (("cal.toml", "correction_factor = 1.3\nspeed_mph = 0.0\n" + CALIBRATION),)),
    Case("calibration/other_distance", calibrated(), ("travel.calibration", "manhattan"),
         (("cal.toml", "correction_factor = 1.1\nspeed_mph = 11.0\ndistance = 'manhattan'\n"
           + CALIBRATION),)),
    Case("calibrate/zero_durations", calibrate(), ("trips.csv", "speed_mph"),
         (("trips.csv", recorded_trips("1.5", "0")),)),
    Case("calibrate/zero_distances", calibrate(), ("trips.csv", "correction_factor"),
         (("trips.csv", recorded_trips("0", "600")),)),
    Case("calibrate/negative_distances", calibrate(), ("trips.csv", "trip_distance_mi"),
         (("trips.csv", recorded_trips("-1.5", "600")),)),
    # -- SUMO network files ------------------------------------------------------------------
    Case("network/truncated_gz", run("--net", "{dir}/cut.net.xml.gz"), ("cut.net.xml.gz",),
         (("cut.net.xml.gz", truncated_gz),)),
    Case("network/truncated_xml", run("--net", "{dir}/cut.net.xml"), ("cut.net.xml",),
         (("cut.net.xml", truncated_xml),)),
    Case("network/not_xml", run("--net", "{dir}/text.net.xml"), ("text.net.xml",),
         (("text.net.xml", "this is not a network\n"),)),
    Case("network/empty", run("--net", "{dir}/empty.net.xml"), ("empty.net.xml",),
         (("empty.net.xml", ""),)),
    Case("network/other_xml", run("--net", "{dir}/routes.net.xml"), ("routes.net.xml",),
         (("routes.net.xml", "<routes><vehicle id='a' depart='0'/></routes>\n"),)),
    Case("network/missing", run("--net", "{dir}/gone.net.xml.gz"), ("gone.net.xml.gz",)),
    # -- output paths ------------------------------------------------------------------------
    Case("output/out_is_a_file", ("run", "{dir}/s.toml", "--no-progress", "--out",
                                  "{dir}/taken"), ("taken",), (("taken", "a file\n"),)),
    Case("output/out_under_a_file", ("run", "{dir}/s.toml", "--no-progress", "--out",
                                     "{dir}/taken/run"), ("taken",), (("taken", "a file\n"),)),
    Case("output/dir_is_a_file", ("run", "{dir}/s.toml", "--no-progress", "--set",
                                  "output.dir='{dir}/taken'"), ("taken",),
         (("taken", "a file\n"),)),
    Case("output/cannot_be_created", ("run", "{dir}/s.toml", "--no-progress", "--out",
                                      "/proc/evsumo-run"), ("/proc",)),
    Case("output/calibrate_out_is_a_folder", ("data", "calibrate", "{dir}/trips.csv", "--out",
                                              "{dir}"), ("--out", "is a folder"),
         (("trips.csv", recorded_trips("2.5", "600")),)),
]


def prepare(case: Case, folder: Path, grid: Path) -> list[str]:
    """Write the case's files into ``folder`` and return its command line (after ``evsumo``)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "s.toml").write_text(TINY)
    for name, content in case.files:
        data = content(grid) if callable(content) else content
        target = folder / name
        if isinstance(data, bytes):
            target.write_bytes(data)
        else:
            target.write_text(data)
    return [a.replace("{dir}", str(folder)).replace("{grid}", str(grid)) for a in case.argv]


def build_grid(python: str, env: dict, folder: Path) -> Path:
    """A small valid SUMO network, built by the checkout under test."""
    path = folder / "grid.net.xml"
    code = ("import sys; from pathlib import Path; from evsumo.network.build import grid_network;"
            " grid_network(Path(sys.argv[1]), number=3, length=100.0)")
    done = subprocess.run([python, "-c", code, str(path)], env=env, capture_output=True,
                          text=True)
    if done.returncode != 0:
        sys.exit(f"cannot build the test network with {python}:\n{done.stderr}")
    return path


def classify(code: int | None, stderr: str) -> str:
    """``refused`` (exit 2, no traceback), ``traceback``, ``hang``, ``silent`` (exit 0), or
    ``exit N``."""
    if code is None:
        return "hang"
    if "Traceback (most recent call last)" in stderr:
        return "traceback"
    if code == 2:
        return "refused"
    if code == 0:
        return "silent"
    return f"exit {code}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--python", default=sys.executable, help="interpreter to run evsumo")
    parser.add_argument("--pythonpath", help="checkout to test (put first on PYTHONPATH)")
    parser.add_argument("--cwd", help="folder to run in (default: a temporary one)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case")
    parser.add_argument("--mem-gb", type=float, default=6.0, help="address space per case")
    parser.add_argument("-k", dest="select", default="", help="only cases whose name has this")
    parser.add_argument("-v", "--verbose", action="store_true", help="one line per case")
    args = parser.parse_args(argv)

    env = dict(os.environ, MPLBACKEND="Agg")
    if args.pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(Path(args.pythonpath).resolve())] + ([env["PYTHONPATH"]]
                                                      if env.get("PYTHONPATH") else []))
    limit = int(args.mem_gb * 2**30)

    def cap_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    cases = [c for c in CASES if args.select in c.name]
    counts: Counter[str] = Counter()
    named = 0
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="evsumo-bad-inputs-") as tmp:
        root = Path(tmp)
        grid = build_grid(args.python, env, root)
        for i, case in enumerate(cases):
            folder = root / f"case{i:03d}"
            command = [args.python, "-m", "evsumo", *prepare(case, folder, grid)]
            t0 = time.perf_counter()
            try:
                done = subprocess.run(command, env=env, cwd=args.cwd or folder, text=True,
                                      capture_output=True, timeout=args.timeout,
                                      preexec_fn=cap_memory)
                code, stderr = done.returncode, done.stderr
            except subprocess.TimeoutExpired as exc:
                code = None
                stderr = exc.stderr.decode() if isinstance(exc.stderr, bytes) else ""
            verdict = classify(code, stderr)
            counts[verdict] += 1
            lines = [line for line in stderr.splitlines() if line.strip()]
            names_it = verdict == "refused" and all(n in stderr for n in case.needles)
            named += names_it
            if args.verbose:
                last = lines[-1] if lines else ""
                tag = verdict + ("" if names_it or verdict != "refused" else " (unnamed)")
                print(f"{tag:18} {time.perf_counter() - t0:5.1f}s  {case.name:34} {last[:150]}",
                      flush=True)
    print(f"cases tried      {len(cases)}")
    print(f"clean refusals   {counts['refused']}  (exit 2, no traceback; {named} name the key "
          f"or file)")
    print(f"tracebacks       {counts['traceback']}")
    print(f"hangs            {counts['hang']}  (> {args.timeout:g} s)")
    print(f"silent runs      {counts['silent']}  (exit 0)")
    others = {k: v for k, v in counts.items()
              if k not in ("refused", "traceback", "hang", "silent")}
    if others:
        print("other exits      " + ", ".join(f"{k}: {v}" for k, v in sorted(others.items())))
    print(f"wall             {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
