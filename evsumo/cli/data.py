"""`evsumo data ...`: load TLC trip records, calibrate the travel model, synthesise demand."""

from __future__ import annotations

import argparse
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from evsumo.cli.verbosity import quiet
from evsumo.demand.calibrate import fit_correction, plot_calibration, save_calibration
from evsumo.demand.schema import read_trips
from evsumo.demand.tlc import load_tlc
from evsumo.demand.tlc_download import BASE_URL, BASE_URL_ENV, download_month
from evsumo.demand.tlc_synth import learn_demand, peak_concurrent_trips
from evsumo.demand.zones import TaxiZones
from evsumo.errors import EvsumoError
from evsumo.output.atomic import atomic_path
from evsumo.output.run_folder import check_output_dir, make_dir
from evsumo.paths import command_line_input
from evsumo.scenario.load import new_york_local


def register(subparsers) -> None:
    """Add ``data tlc``, ``data calibrate`` and ``data synth`` to the evsumo command line."""
    data = subparsers.add_parser("data", help="TLC trip data: load, calibrate, synthesise")
    sub = data.add_subparsers(dest="data_command", required=True,
                              metavar="{tlc,calibrate,synth}")

    tlc = sub.add_parser("tlc", help="download a TLC month; clean TLC trip file(s) into a "
                         "trip table",
                         description="Read official TLC yellow-taxi Parquet/CSV files (zone ids or "
                         "coordinates), apply the paper's filters and write the trip table; "
                         "prints each filter's drop count. --download fetches a month from the "
                         "TLC's site into the cache ($EVSUMO_CACHE/tlc, default "
                         "~/.cache/evsumo/tlc) first.")
    tlc.add_argument("files", nargs="*", type=Path, metavar="FILE")
    tlc.add_argument("--download", nargs=2, metavar=("KIND", "YYYY-MM"),
                     help="fetch the month's Parquet (KIND: yellow or green) into the cache, "
                     "checked (size, Parquet, TLC columns, sha256); with --out also clean it")
    tlc.add_argument("--base-url", metavar="URL",
                     help=f"where the monthly files are (default: ${BASE_URL_ENV} or {BASE_URL})")
    tlc.add_argument("--out", type=Path, help="trip table (.parquet or .csv) to write")
    tlc.add_argument("--start", help="scenario start, local time (default: midnight of the first "
                     "pickup)")
    tlc.add_argument("--end", help="end of the window, exclusive (default: none)")
    _add_load_options(tlc)
    tlc.set_defaults(func=_cmd_tlc)

    cal = sub.add_parser("calibrate", help="fit the distance correction factor and the speed",
                         description="Regress recorded trip distance on Haversine (or Manhattan) "
                         "distance through the origin (seeded train/test split); report slope, "
                         "R², test MSE and mean speed, and write them as TOML for a scenario's "
                         "[travel] calibration.")
    cal.add_argument("trips", nargs="+", type=Path, metavar="TRIPS",
                     help="a trip table with recorded distance/duration, or TLC file(s)")
    cal.add_argument("--distance", choices=["haversine", "manhattan"], default="haversine")
    cal.add_argument("--test-share", type=float, default=0.2)
    cal.add_argument("--out", type=Path, default=Path("calibration.toml"),
                     help="calibration TOML to write (default: calibration.toml)")
    cal.add_argument("--plot", type=Path, metavar="PNG", help="also draw the regression figure")
    _add_load_options(cal)
    cal.set_defaults(func=_cmd_calibrate)

    syn = sub.add_parser("synth", help="synthetic demand calibrated on a TLC sample",
                         description="Learn zone-to-zone weights, the hourly weekday/weekend "
                         "profile and trip lengths from a TLC sample; draw a non-homogeneous "
                         "Poisson demand of the given volume.")
    syn.add_argument("--from", dest="sample", nargs="+", type=Path, required=True,
                     metavar="SAMPLE", help="TLC file(s) to learn from")
    syn.add_argument("--trips-per-day", type=float, default=75_000,
                     help="mean trips per day (default 75000, the paper's scale)")
    syn.add_argument("--days", type=int, default=3, help="days to generate (default 3)")
    syn.add_argument("--start", default="2024-05-01", help="first day (default 2024-05-01)")
    syn.add_argument("--smoothing", type=float, default=0.1,
                     help="share of OD mass on the smoothing prior (default 0.1)")
    syn.add_argument("--manhattan-only", action="store_true",
                     help="learn and generate Manhattan trips only")
    syn.add_argument("--zones", type=Path, help="taxi-zone file (default: $EVSUMO_DATA)")
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--out", type=Path, required=True, help="trip table (.parquet or .csv)")
    syn.set_defaults(func=_cmd_synth)


def _add_load_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--zones", type=Path, help="taxi-zone GeoJSON/shapefile or folder "
                        "(default: $EVSUMO_DATA/tlc/taxi_zones)")
    parser.add_argument("--seed", type=int, default=0, help="seed of in-zone points and split")
    parser.add_argument("--lat-percentiles", type=float, nargs=2, metavar=("LO", "HI"),
                        help="keep trips with both latitudes within these percentiles")
    parser.add_argument("--lon-percentiles", type=float, nargs=2, metavar=("LO", "HI"))
    parser.add_argument("--manhattan-only", action="store_true",
                        help="keep trips with both ends in Manhattan")
    parser.add_argument("--max-speed", type=float, default=80.0, help="mph (default 80)")
    parser.add_argument("--max-duration", type=float, default=3.0, help="hours (default 3)")


def _cmd_tlc(args) -> int:
    t0 = time.perf_counter()
    files = [command_line_input(f, "data tlc FILE") for f in args.files]
    if not files and not args.download:
        raise EvsumoError("data tlc: give TLC FILE(s) or --download KIND YYYY-MM")
    if args.out is None and files:
        raise EvsumoError("data tlc: --out is required to write a trip table")
    if args.out is not None:
        _check_output(args.out)
    if args.download:
        path, fresh = download_month(*args.download, base_url=args.base_url,
                                     progress=not quiet(args))
        print(f"{'downloaded' if fresh else 'in the cache'}: {path} "
              f"({path.stat().st_size:,} bytes, sha256 in {path.name}.sha256)")
        files.append(path)
        if args.out is None:
            return 0
    trips, report = _load(args, files, _parse_time(args.start, "--start"),
                          _parse_time(args.end, "--end"))
    _write_trips(trips, args.out)
    print(report.to_text())
    print(f"wrote {len(trips):,} trips to {args.out} (start {report.start:%Y-%m-%d %H:%M}) "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_calibrate(args) -> int:
    t0 = time.perf_counter()
    _check_output_file(Path(args.out), "--out")
    if args.plot:
        _check_output_file(Path(args.plot), "--plot")
    inputs = [command_line_input(f, "data calibrate TRIPS") for f in args.trips]
    if len(inputs) == 1 and _is_trip_table(inputs[0]):
        trips = read_trips(inputs[0])
    else:
        trips, report = _load(args, inputs, None, None)
        print(report.to_text())
    try:
        cal = fit_correction(trips, distance=args.distance, seed=args.seed,
                             test_share=args.test_share)
    except EvsumoError as exc:
        raise EvsumoError(f"{', '.join(map(str, args.trips))}: {exc}") from None
    save_calibration(cal, args.out)
    print(f"correction factor {cal.correction_factor:.4f} ({cal.distance}), R² {cal.r2:.3f}, "
          f"test MSE {cal.test_mse:.3f} (train {cal.n_train:,}, test {cal.n_test:,}); "
          f"speed {cal.speed_mph:.2f} mph")
    if args.plot:
        plot_calibration(trips, cal, args.plot)
        print(f"plot: {args.plot}")
    print(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_synth(args) -> int:
    t0 = time.perf_counter()
    _check_output(args.out)
    zones = TaxiZones.load(command_line_input(args.zones, "--zones") if args.zones else None)
    rng = np.random.default_rng(args.seed)
    sample = [command_line_input(f, "--from") for f in args.sample]
    model = learn_demand(sample, zones, smoothing=args.smoothing,
                         manhattan_only=args.manhattan_only, rng=rng)
    trips = model.generate(args.trips_per_day, args.days, _parse_time(args.start, "--start"), rng)
    _write_trips(trips, args.out)
    print(f"learned from {model.n_sample:,} sample trips; weekend/weekday volume "
          f"{model.weekend_ratio:.2f}")
    print(f"wrote {len(trips):,} trips over {args.days} day(s) to {args.out}; peak concurrent "
          f"trips {peak_concurrent_trips(trips):,}; {time.perf_counter() - t0:.1f} s")
    return 0


def _load(args, files, start, end):
    zones = TaxiZones.load(command_line_input(args.zones, "--zones")) if args.zones else None
    return load_tlc(files, start=start, end=end, zones=zones,
                    rng=np.random.default_rng(args.seed),
                    lat_percentiles=args.lat_percentiles, lon_percentiles=args.lon_percentiles,
                    manhattan_only=args.manhattan_only, max_speed_mph=args.max_speed,
                    max_duration_h=args.max_duration)


def _parse_time(text: str | None, option: str) -> datetime | None:
    if text is None:
        return None
    try:
        return new_york_local(datetime.fromisoformat(text))
    except ValueError:
        raise EvsumoError(f"{option}: not an ISO date/time: {text!r}") from None


def _is_trip_table(path: Path) -> bool:
    """Whether a file already is a trip table (has ``request_time_s``) rather than TLC data."""
    try:
        if path.suffix.lower() in {".parquet", ".pq"}:
            names = pq.read_schema(path).names
        else:
            names = list(pd.read_csv(path, nrows=0).columns)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return False  # let the TLC reader report the problem
    return "request_time_s" in names


def _check_output(path: Path) -> None:
    """Before the work: a .parquet/.csv name, not a folder, in a folder that can be written."""
    if path.suffix.lower() not in {".parquet", ".pq", ".csv"}:
        raise EvsumoError(f"{path}: output must end in .parquet or .csv")
    _check_output_file(path, "--out")


def _check_output_file(path: Path, option: str) -> None:
    """Before the work: ``path`` names a file (not a folder) in a folder that can be written."""
    if path.is_dir():
        raise EvsumoError(f"{option} {path} is a folder; give a file name")
    check_output_dir(path.parent)


def _write_trips(trips: pd.DataFrame, path: Path) -> None:
    make_dir(path.parent)
    with atomic_path(path) as part:
        if path.suffix.lower() == ".csv":
            trips.to_csv(part, index=False)
        else:
            trips.to_parquet(part, index=False)
