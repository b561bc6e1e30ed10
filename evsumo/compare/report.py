"""The comparison's plots and its self-contained HTML report (PNG images embedded as base64).

Every figure's title names the scenario, its matching and charging policies and "SUMO vs
teleport"; hour-of-day axes are local clock hours; legends sit outside the data. Tables show
counts as integers and readable column names, and the report credits OpenStreetMap.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from evsumo.compare.tables import completed  # noqa: E402
from evsumo.output.atomic import atomic_path, write_text  # noqa: E402
from evsumo.view.backdrop import OSM_ATTRIBUTION  # noqa: E402

MODE_COLOURS = {"teleport": "tab:blue", "sumo": "tab:red"}
#: the report's column headings; a column not listed shows its name with spaces for "_"
COLUMN_NAMES = {
    "label": "KPI", "unit": "unit", "teleport": "teleport", "sumo": "SUMO",
    "sumo_minus_teleport": "SUMO − teleport", "legs_of": "legs of", "legs": "legs",
    "sumo_mean_min": "SUMO mean (min)", "teleport_mean_min": "teleport mean (min)",
    "ratio_of_means": "ratio of means", "ratio_median": "median ratio",
    "ratio_p10": "ratio p10", "ratio_p90": "ratio p90",
    "sumo_median_mph": "SUMO median speed (mph)", "hour": "hour (local)",
    "band": "distance band", "mode": "travel model", "served": "served trips",
    "mean_min": "mean (min)", "teleport_requests": "teleport requests",
    "teleport_service_pct": "teleport service (%)", "sumo_requests": "SUMO requests",
    "sumo_service_pct": "SUMO service (%)", "quantity": "quantity", "model": "travel model",
    "n": "trips", "mdape_pct": "median abs. error (%)", "median_bias_pct": "median bias (%)",
    "mean_bias_pct": "mean bias (%)",
}
#: columns that hold counts, shown as integers
COUNT_COLUMNS = {"legs", "served", "n", "teleport_requests", "sumo_requests"}
#: KPIs that are counts (in the KPI table's rows)
COUNT_KPIS = {"requests_in_demand", "trips_dropped_off_network", "requests", "completed",
              "reneged", "failed", "fleet_size", "chargers"}


def _legend_outside(ax, **kwargs) -> None:
    """The legend to the right of the plot, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False, **kwargs)


def compare_title(what: str, scenario) -> str:
    """A figure title naming the scenario, its policies and the two travel models."""
    m, c = scenario.matching, scenario.charging
    matching = m.policy + (f" (d={m.d:g})" if m.policy == "power_of_d" else "")
    return (f"{what}\n{scenario.name} · matching {matching} · charging {c.threshold} · "
            f"SUMO {scenario.sumo.mode} vs teleport")


def _hour_axis(ax) -> None:
    ax.set_xticks(range(0, 24, 3), [f"{h:02d}:00" for h in range(0, 24, 3)])
    ax.set_xlim(-0.5, 23.5)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def leg_scatter(pairs: pd.DataFrame, title: str, max_points: int = 20000) -> bytes:
    """SUMO leg time against the teleport estimate of the same leg, with the y = x line."""
    fig, ax = plt.subplots(figsize=(6, 6))
    shown = pairs.sample(max_points, random_state=0) if len(pairs) > max_points else pairs
    for kind, g in shown.groupby("leg"):
        ax.scatter(g["teleport_s"] / 60.0, g["sumo_s"] / 60.0, s=4, alpha=0.35, label=str(kind))
    top = float(max(shown["teleport_s"].max(), shown["sumo_s"].max()) / 60.0) if len(shown) else 1
    ax.plot([0, top], [0, top], "k--", lw=1, label="y = x")
    ax.set_xlabel("teleport estimate (min)")
    ax.set_ylabel("SUMO (min)")
    ax.set_title(title.replace("\n", f" ({len(pairs):,} legs)\n", 1), fontsize=9)
    _legend_outside(ax, markerscale=3)
    return _png(fig)


def hourly_ratio(by_hour: pd.DataFrame, title: str) -> bytes:
    """Median and ratio-of-means SUMO/teleport by hour of day, with the p10-p90 band."""
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(by_hour):
        h = by_hour["hour"].to_numpy()
        ax.fill_between(h, by_hour["ratio_p10"], by_hour["ratio_p90"], color="tab:red",
                        alpha=0.15, label="p10-p90")
        ax.plot(h, by_hour["ratio_median"], "o-", color="tab:red", label="median")
        ax.plot(h, by_hour["ratio_of_means"], "s--", color="tab:gray", label="ratio of means")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("hour of day (local time, leg start)")
    ax.set_ylabel("SUMO / teleport leg time")
    _hour_axis(ax)
    _legend_outside(ax)
    ax.set_title(title, fontsize=9)
    return _png(fig)


def pickup_histograms(teleport: pd.DataFrame, sumo: pd.DataFrame, title: str) -> bytes:
    """Overlaid pickup-time histograms (served trips) of both modes."""
    fig, ax = plt.subplots(figsize=(7, 4))
    data = {m: t["pickup_s"].to_numpy(float)[completed(t)] / 60.0
            for m, t in (("teleport", teleport), ("sumo", sumo))}
    finite = np.concatenate([v[np.isfinite(v)] for v in data.values()])
    top = float(np.percentile(finite, 99.5)) if finite.size else 1.0
    bins = np.linspace(0, max(top, 1.0), 50).tolist()
    for mode, v in data.items():
        ax.hist(v[np.isfinite(v)], bins=bins, alpha=0.5, color=MODE_COLOURS[mode],
                label=f"{mode} (mean {np.nanmean(v):.2f} min)" if v.size else mode)
    ax.set_xlabel("pickup time (min)")
    ax.set_ylabel("served trips")
    _legend_outside(ax)
    ax.set_title(title, fontsize=9)
    return _png(fig)


def service_by_hour_plot(service: pd.DataFrame, title: str) -> bytes:
    """Service level by hour of day of the request, both modes."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for mode in ("teleport", "sumo"):
        ax.plot(service["hour"], service[f"{mode}_service_pct"], "o-",
                color=MODE_COLOURS[mode], label=mode)
    ax.set_xlabel("hour of day (local time, request)")
    ax.set_ylabel("service level (%)")
    _hour_axis(ax)
    _legend_outside(ax)
    ax.set_title(title, fontsize=9)
    return _png(fig)


def _cell(value, count: bool) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    if count or isinstance(value, (int, np.integer)):
        return f"{int(round(float(value))):,}"
    return f"{float(value):,.3f}"


def _table_html(df: pd.DataFrame) -> str:
    """``df`` as an HTML table: readable headings, counts as integers, 3 decimals otherwise.

    In the KPI table (a ``kpi`` column) the rows of count KPIs are counts, and the key
    itself is left out for its label.
    """
    if df.empty:
        return "<p><em>none</em></p>"
    count_rows = (df["kpi"].isin(COUNT_KPIS).to_numpy() if "kpi" in df
                  else np.zeros(len(df), bool))
    shown = df.drop(columns=["kpi"], errors="ignore")
    text = pd.DataFrame({
        COLUMN_NAMES.get(col, col.replace("_", " ")): [
            f"{int(v):02d}:00" if col == "hour" else _cell(v, col in COUNT_COLUMNS or row)
            for v, row in zip(shown[col].tolist(), count_rows, strict=True)]
        for col in shown.columns})
    return text.to_html(index=False, border=0, classes="t", escape=True)


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _recorded_caveat(source: str) -> str:
    if source == "tlc":
        return "<p>Recorded values are the TLC records of these very trips.</p>"
    return (f"<p><strong>Caveat:</strong> demand source <code>{html.escape(source)}</code>: the "
            "'recorded' columns are not recordings of these trips (tlc_synth: the donor trip's "
            "speed applied to the synthetic distance), so this is a plausibility check only."
            "</p>")


STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table.t{border-collapse:collapse;font-size:90%;margin:0.5em 0 1.5em}
table.t td,table.t th{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}
img{max-width:100%;margin:0.5em 0} code{background:#f4f4f4;padding:1px 3px}
p.credit{font-size:85%;color:#555;margin-top:2em}"""


def write_report(result, scenario) -> Path:
    """Write ``report.html`` (tables + embedded PNGs) and the PNGs into the compare folder."""
    out: Path = result.out_dir
    t = result.tables
    s_trips = pd.read_parquet(result.sumo.run_dir / "trips.parquet")
    t_trips = pd.read_parquet(result.teleport.run_dir / "trips.parquet")
    def title(what: str) -> str:
        return compare_title(what, scenario)

    images = {
        "compare_leg_times.png": ("SUMO vs teleport leg times",
                                  leg_scatter(t["leg_pairs"], title("Leg times"))),
        "compare_hourly_ratio.png": ("SUMO/teleport ratio by hour",
                                     hourly_ratio(t["ratio_by_hour"],
                                                  title("SUMO / teleport leg time by hour"))),
        "compare_pickup_hist.png": ("Pickup-time histograms",
                                    pickup_histograms(t_trips, s_trips, title("Pickup times"))),
        "compare_service_by_hour.png": ("Service level by hour",
                                        service_by_hour_plot(t["service_by_hour"],
                                                             title("Service level by hour"))),
    }
    for name, (_, png) in images.items():
        with atomic_path(out / name) as part:
            part.write_bytes(png)
    n = result.notes
    traffic = n.get("traffic") or "no calibrated profile"
    bg = result.sumo.kpis.get("background_inserted", 0)
    head = (f"<h1>evsumo compare: {html.escape(str(n.get('scenario')))}</h1>"
            f"<p>Network <code>{html.escape(str(n.get('net')))}</code>, SUMO "
            f"{html.escape(scenario.sumo.mode)} (step {scenario.sumo.step_s:g} s), seed "
            f"{n.get('seed')}, {scenario.duration_h:g} h from {scenario.start:%Y-%m-%d %H:%M}; "
            f"traffic: {html.escape(str(traffic))}; {bg:,} background vehicles inserted.</p>"
            f"<p>Identical inputs: {n.get('trips'):,} trips "
            f"({n.get('trips_dropped_off_network')} dropped off the network in both), "
            f"{n.get('fleet_size'):,} cars (placement {n.get('fleet_placement')}; same "
            f"positions: {n.get('same_fleet_positions')}, same initial energy: "
            f"{n.get('same_initial_energy')}), same chargers: {n.get('same_chargers')}. "
            f"Wall: SUMO {n.get('sumo_wall_s', 0):.1f} s, teleport "
            f"{n.get('teleport_wall_s', 0):.1f} s.</p>"
            "<p>Leg ratios use the SUMO run's legs: SUMO's driven time over the teleport "
            "estimate of the same leg (arrived legs only). Distance bands are teleport-"
            "estimated road miles.</p>")
    def fig(name: str) -> str:
        alt, png = images[name]
        return _img(png, alt)

    err = t["error_vs_recorded"]
    sections = [
        ("KPIs", _table_html(t["kpis_side_by_side"])),
        ("Leg-time ratio SUMO / teleport", _table_html(t["ratio_overall"])
         + fig("compare_leg_times.png")),
        ("By hour of day", _table_html(t["ratio_by_hour"])
         + fig("compare_hourly_ratio.png")),
        ("By trip-distance band", _table_html(t["ratio_by_distance"])),
        ("Pickup times", _table_html(t["pickup_distribution"])
         + fig("compare_pickup_hist.png")),
        ("Service level by hour", fig("compare_service_by_hour.png")
         + _table_html(t["service_by_hour"])),
        ("Error against recorded TLC trips",
         (_recorded_caveat(n.get("demand_source", "")) + _table_html(err)) if len(err)
         else "<p>The demand carries no recorded TLC durations "
         "(use <code>demand.source = \"tlc\"</code>).</p>"),
    ]
    credit = (f"<p class='credit'>Road network data {html.escape(OSM_ATTRIBUTION)} "
              "(ODbL); TLC trip records and taxi zones: NYC TLC public data.</p>")
    body = head + "".join(f"<h2>{html.escape(h)}</h2>{c}" for h, c in sections) + credit
    path = out / "report.html"
    write_text(path, f"<!doctype html><html><head><meta charset='utf-8'><title>evsumo compare"
               f"</title><style>{STYLE}</style></head><body>{body}</body></html>\n")
    return path
