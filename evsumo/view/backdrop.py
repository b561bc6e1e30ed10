"""The grey backdrop of every map: the TLC taxi-zone outlines, or the SUMO network's roads.

Either shows where the land, the rivers and the parks are. Lines are lon/lat polylines joined
into two arrays with NaN between them (the form matplotlib and plotly draw as one line set).
Zones come from the data folder (``$EVSUMO_DATA/tlc/taxi_zones/``, WGS84 GeoJSON or the
EPSG:2263 shapefile, both read by :mod:`evsumo.demand.zones`); the network is the run's
``.net.xml(.gz)``. Without either a map is drawn without backdrop.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from evsumo.errors import EvsumoError

#: a map shows the points it is about with this margin around them (degrees)
MARGIN_DEG = 0.01
#: zone outlines are simplified to this tolerance (degrees, about 10 m)
SIMPLIFY_DEG = 1e-4
OSM_ATTRIBUTION = "© OpenStreetMap contributors"
ZONES_ATTRIBUTION = "taxi zones: NYC TLC"
KINDS = ("auto", "zones", "network", "none")


@dataclass(frozen=True)
class Backdrop:
    """Polylines in lon/lat (NaN-separated) with what they show and whom to credit."""

    lon: np.ndarray
    lat: np.ndarray
    source: str
    attribution: str


def bounds_of(lat, lon, margin: float = MARGIN_DEG) -> tuple[float, float, float, float]:
    """``(lat_min, lat_max, lon_min, lon_max)`` of the finite points, widened by ``margin``."""
    lat, lon = np.asarray(lat, float), np.asarray(lon, float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        raise EvsumoError("no finite coordinates to draw")
    return (float(lat[ok].min()) - margin, float(lat[ok].max()) + margin,
            float(lon[ok].min()) - margin, float(lon[ok].max()) + margin)


def _joined(lines) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of line geometries as (lon, lat) arrays with a NaN after every line."""
    coords, index = shapely.get_coordinates(lines, return_index=True)
    if not len(coords):
        return np.empty(0), np.empty(0)
    breaks = np.flatnonzero(np.diff(index)) + 1
    parts = np.split(coords, breaks)
    gap = np.full((1, 2), np.nan)
    joined = np.concatenate([p for part in parts for p in (part, gap)])
    return joined[:, 0], joined[:, 1]


def _zone_polygons(path: Path | None) -> np.ndarray:
    """The zone polygons (lon/lat) of the zone file :func:`find_zones_file` finds."""
    from evsumo.demand.zones import TaxiZones, find_zones_file

    path = find_zones_file(path)
    if path.suffix.lower() == ".shp":
        return TaxiZones.load(path).geometries  # reprojected from EPSG:2263 there
    try:  # the WGS84 GeoJSON in one call, without TaxiZones' triangulation for sampling
        collection = shapely.from_geojson(path.read_text())
    except (OSError, shapely.errors.GEOSException) as exc:
        raise EvsumoError(f"{path}: cannot read taxi zones ({exc})") from None
    return shapely.get_parts(collection)


def zone_backdrop(bounds, zones_path: Path | None = None) -> Backdrop:
    """The taxi-zone outlines inside ``bounds`` (:func:`bounds_of`'s order)."""
    lat0, lat1, lon0, lon1 = bounds
    clipped = shapely.clip_by_rect(_zone_polygons(zones_path), lon0, lat0, lon1, lat1)
    outlines = shapely.simplify(shapely.boundary(clipped[~shapely.is_empty(clipped)]),
                                SIMPLIFY_DEG)
    lon, lat = _joined(shapely.get_parts(outlines))
    return Backdrop(lon, lat, "taxi-zone outlines", ZONES_ATTRIBUTION)


def network_backdrop(net_file: Path, bounds=None) -> Backdrop:
    """The drivable edges of a geo-referenced SUMO network (inside ``bounds`` if given)."""
    from evsumo.network.load import read_net

    net = read_net(Path(net_file))
    if not net.hasGeoProj():
        raise EvsumoError(f"SUMO network {net_file} has no geo-reference: cannot draw it")
    shapes = [np.asarray(e.getShape(), float)[:, :2] for e in net.getEdges()
              if e.getFunction() == ""]
    lengths = [len(s) for s in shapes]
    xy = np.concatenate(shapes) - np.asarray(net.getLocationOffset(), float)
    lon, lat = net.getGeoProj()(xy[:, 0], xy[:, 1], inverse=True)
    lines = shapely.linestrings(np.column_stack([lon, lat]),
                                indices=np.repeat(np.arange(len(shapes)), lengths))
    if bounds is not None:
        lat0, lat1, lon0, lon1 = bounds
        lines = lines[shapely.intersects(lines, shapely.box(lon0, lat0, lon1, lat1))]
    lon, lat = _joined(lines)
    return Backdrop(lon, lat, f"SUMO network {Path(net_file).name}", OSM_ATTRIBUTION)


def scenario_net_file(scenario) -> Path | None:
    """The built network file a SUMO scenario drives on, if it is there (nothing is built)."""
    from evsumo.network.build import net_path

    if scenario.travel.model != "sumo":
        return None
    net = scenario.sumo.net
    path = (scenario.resolve(net) if net.endswith((".net.xml", ".net.xml.gz"))
            else net_path(net))
    return path if path.is_file() else None


def backdrop_for(scenario, bounds, kind: str = "auto") -> Backdrop | None:
    """The backdrop of a map of ``scenario`` inside ``bounds``, or None when there is none.

    ``auto``: the taxi zones when the data folder has them, else the scenario's SUMO network
    when it is built; ``zones``/``network``: that one (an :class:`EvsumoError` if missing);
    ``none``: no backdrop.
    """
    if kind not in KINDS:
        raise EvsumoError(f"unknown backdrop {kind!r}; choose from {', '.join(KINDS)}")
    if kind in ("auto", "zones"):
        zones = None if scenario.data_dir is None else scenario.data_dir / "tlc" / "taxi_zones"
        try:
            return zone_backdrop(bounds, zones)
        except EvsumoError:
            if kind == "zones":
                raise
    if kind in ("auto", "network"):
        net = scenario_net_file(scenario)
        if net is not None:
            return network_backdrop(net, bounds)
        if kind == "network":
            raise EvsumoError(f"scenario {scenario.name!r} has no built SUMO network to draw "
                              "(a teleport run, or the network is not built)")
    return None
