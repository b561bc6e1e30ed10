"""``evsumo view``: a run's fleet as an animated offline HTML map; trajectories as GeoJSON."""

from __future__ import annotations

import sys
from pathlib import Path

from evsumo.view.backdrop import KINDS

DEFAULT_HTML = "view.html"


def register(sub) -> None:
    """Add ``view`` to the evsumo command line."""
    p = sub.add_parser(
        "view", help="animated map of a run's fleet (one offline HTML file); GeoJSON export",
        description="Write one self-contained HTML file (plotly.js embedded: opens without "
        "internet) that animates the cars of a run, coloured by state, over the taxi-zone or "
        "SUMO-network backdrop, with a time slider. Positions come from the run's event log "
        "(straight lines between recorded positions, in both travel models), and from SUMO's "
        "fcd output (cars on their roads) when the run kept it.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (evsumo run --out ...)")
    p.add_argument("--out", help=f"HTML file to write (default RUN_DIR/{DEFAULT_HTML})")
    p.add_argument("--geojson", metavar="FILE",
                   help="also write the cars' driven spans as kepler.gl-ready GeoJSON "
                   "(LineStrings, [lon, lat, 0, unix time] coordinates); a SUMO run with "
                   "sumo_fcd.xml.gz gives each leg along the roads")
    p.add_argument("--step-min", type=float, default=5.0,
                   help="minutes between animation frames (default 5)")
    p.add_argument("--max-cars", type=int, default=500,
                   help="cars shown at most, evenly chosen over the ids (default 500; the "
                   "GeoJSON takes the same cars)")
    p.add_argument("--backdrop", choices=KINDS, default="auto",
                   help="auto (taxi zones if EVSUMO_DATA has them, else the SUMO network), "
                   "zones, network or none")
    p.add_argument("--no-fcd", action="store_true",
                   help="ignore SUMO's fcd output of the run (sumo_fcd.xml.gz; reading a large "
                   "one takes minutes): positions from the event log only")
    p.set_defaults(func=_cmd_view)


def _cmd_view(args) -> int:
    from evsumo.view.fcd import FCD_FILE
    from evsumo.view.run import open_run, write_map, write_trajectories

    run = open_run(args.run_dir)
    out = Path(args.out) if args.out else run.run_dir / DEFAULT_HTML
    if not args.no_fcd and (run.run_dir / FCD_FILE).is_file():
        print("reading SUMO's fcd output (--no-fcd skips it)", file=sys.stderr)
    shown, backdrop, points = write_map(run, out, args.step_min * 60.0, args.max_cars,
                                        args.backdrop, use_fcd=not args.no_fcd)
    print(f"{len(shown.cars):,} of {len(run.tracks.cars):,} cars, {len(shown.times_s):,} frames "
          f"every {args.step_min:g} min", file=sys.stderr)
    print(f"map: {out}" + (f" (backdrop: {backdrop.source})" if backdrop else " (no backdrop)"))
    if args.geojson:
        count, what = write_trajectories(run, Path(args.geojson), shown.cars, points)
        print(f"trajectories: {args.geojson} ({count:,} {what})")
    return 0
