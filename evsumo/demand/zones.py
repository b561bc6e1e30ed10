"""NYC TLC taxi zones: lookup by id, name and borough, point sampling and point labelling.

Zones load from the WGS84 GeoJSON or the EPSG:2263 shapefile of the TLC (see the data README).
Zone ids are the shapefile's ``OBJECTID`` (feature *i* of the GeoJSON is id *i* + 1): the
``LocationID`` field repeats 56 and 103 for several polygons, while trip records use 57, 104, 105.
Ids 264 ("Unknown") and 265 ("Outside of NYC") have no polygon.

Points are sampled exactly uniformly in (lon, lat) inside a zone: each polygon is split once into
constrained Delaunay triangles, a triangle is drawn with probability proportional to its area and
a point is drawn uniformly inside it, all vectorised over the requested zone ids.

Reading the zone file and triangulating its polygons takes ~1.2 CPU s, at every run start with
TLC demand; :meth:`TaxiZones.load` keeps the result in ``$EVSUMO_CACHE/zones`` (one ``.npz``
per file content, shapely version and format) and reads it back in a few hundredths of a
second, with the same coordinates and triangles bit for bit. A cache file that cannot be read
is rebuilt; one that cannot be written is skipped.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.errors import ShapelyError

from evsumo import paths
from evsumo.errors import EvsumoError
from evsumo.output.atomic import atomic_path

logger = logging.getLogger(__name__)

ZONE_FILE_NAMES = ("taxi_zones.geojson", "taxi_zones.shp")
#: bump when what is cached of a zone file, or how it is computed, changes
CACHE_FORMAT = 1
_TRIANGLES = ("origin_x", "origin_y", "edge1_x", "edge1_y", "edge2_x", "edge2_y", "cum_area",
              "first")


def find_zones_file(path: str | Path | None = None) -> Path:
    """Return the taxi-zone file to use.

    ``path`` may be a GeoJSON/shapefile or a folder holding one; without it the file is looked
    up in ``$EVSUMO_DATA/tlc/taxi_zones/``. GeoJSON is preferred over the shapefile.
    """
    if path is None:
        root = os.environ.get("EVSUMO_DATA")
        if not root:
            raise EvsumoError("no taxi-zone file given and EVSUMO_DATA is not set")
        path = Path(root) / "tlc" / "taxi_zones"
    path = Path(path)
    if path.is_dir():
        for name in ZONE_FILE_NAMES:
            if (path / name).is_file():
                return path / name
        raise EvsumoError(f"{path}: no {' or '.join(ZONE_FILE_NAMES)} in this folder")
    if not path.is_file():
        raise EvsumoError(f"taxi-zone file not found: {path}")
    return path


@dataclass(frozen=True, eq=False)
class TaxiZones:
    """The taxi-zone polygons (lon/lat) with their ids, names and boroughs.

    ``ids``, ``names``, ``boroughs`` and ``geometries`` are parallel arrays, sorted by id.
    """

    ids: np.ndarray
    names: np.ndarray
    boroughs: np.ndarray
    geometries: np.ndarray
    _triangles: tuple[np.ndarray, ...] = field(repr=False)

    @classmethod
    def from_geometries(cls, ids, names, boroughs, geometries) -> TaxiZones:
        """Build from parallel sequences (geometries in lon/lat); prepares sampling."""
        ids = np.asarray(ids, dtype=np.int64)
        order = np.argsort(ids, kind="stable")
        if len(np.unique(ids)) != len(ids):
            raise EvsumoError("taxi zones: duplicate zone ids")
        geoms = np.asarray(geometries, dtype=object)[order]
        shapely.prepare(geoms)
        return cls(
            ids=ids[order],
            names=np.asarray(names, dtype=object)[order],
            boroughs=np.asarray(boroughs, dtype=object)[order],
            geometries=geoms,
            _triangles=_triangulate(geoms),
        )

    @classmethod
    def load(cls, path: str | Path | None = None) -> TaxiZones:
        """Load from a GeoJSON or shapefile (or a folder / ``$EVSUMO_DATA``, see
        :func:`find_zones_file`)."""
        path = find_zones_file(path)
        cached = cache_file(path)
        try:
            return cls._read_cache(cached)
        except FileNotFoundError:
            pass
        except (OSError, ValueError, KeyError, EOFError, ShapelyError) as exc:
            logger.info("rebuilding the taxi-zone cache %s (%s)", cached, exc)
        zones = cls._read(path)
        try:
            cls._write_cache(zones, cached)
        except (OSError, ValueError) as exc:
            logger.info("taxi-zone cache not written (%s); the next run reads the file again", exc)
        return zones

    @classmethod
    def _read(cls, path: Path) -> TaxiZones:
        try:
            if path.suffix.lower() == ".shp":
                names, boroughs, geoms = _read_shapefile(path)
            else:
                names, boroughs, geoms = _read_geojson(path)
        except (OSError, ValueError, KeyError, TypeError, struct.error, ShapelyError) as exc:
            reason = f"{type(exc).__name__}: {exc}"
            raise EvsumoError(f"{path}: cannot read taxi zones ({reason})") from None
        if not geoms:
            raise EvsumoError(f"{path}: no zones")
        return cls.from_geometries(np.arange(1, len(geoms) + 1), names, boroughs, geoms)

    def _write_cache(self, path: Path) -> None:
        wkb = shapely.to_wkb(self.geometries)
        arrays: dict[str, Any] = dict(zip(_TRIANGLES, self._triangles, strict=True))
        arrays.update(ids=self.ids, names=self.names.astype(str),
                      boroughs=self.boroughs.astype(str),
                      wkb_sizes=np.array([len(w) for w in wkb], np.int64),
                      wkb=np.frombuffer(b"".join(wkb), np.uint8))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as part, open(part, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def _read_cache(cls, path: Path) -> TaxiZones:
        with np.load(path, allow_pickle=False) as saved:
            blob, sizes = saved["wkb"].tobytes(), saved["wkb_sizes"]
            ends = np.cumsum(sizes).tolist()
            wkb = [blob[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
            geoms = shapely.from_wkb(np.array(wkb, dtype=object))
            shapely.prepare(geoms)
            return cls(ids=saved["ids"], names=saved["names"].astype(object),
                       boroughs=saved["boroughs"].astype(object), geometries=geoms,
                       _triangles=tuple(saved[name] for name in _TRIANGLES))

    def __len__(self) -> int:
        return len(self.ids)

    def _index(self, zone_ids) -> np.ndarray:
        """Positions of ``zone_ids`` in :attr:`ids`; -1 where the id has no polygon."""
        zone_ids = np.asarray(zone_ids, dtype=np.int64)
        lookup = np.full(self.ids.max() + 2, -1, dtype=np.int64)
        lookup[self.ids] = np.arange(len(self.ids))
        return lookup[np.where((zone_ids >= 0) & (zone_ids <= self.ids.max()), zone_ids, -1)]

    def known(self, zone_ids) -> np.ndarray:
        """Boolean mask: which ids have a polygon."""
        return self._index(zone_ids) >= 0

    def name(self, zone_id: int) -> str:
        """The zone name of one id."""
        pos = int(self._index([zone_id])[0])
        if pos < 0:
            raise EvsumoError(f"unknown taxi zone id {zone_id}")
        return str(self.names[pos])

    def borough(self, zone_id: int) -> str:
        """The borough of one zone id."""
        pos = int(self._index([zone_id])[0])
        if pos < 0:
            raise EvsumoError(f"unknown taxi zone id {zone_id}")
        return str(self.boroughs[pos])

    def id_of(self, name: str) -> int:
        """The id of a zone by name (case-insensitive); the first one if a name repeats."""
        hits = np.flatnonzero([str(n).casefold() == name.casefold() for n in self.names])
        if len(hits) == 0:
            raise EvsumoError(f"unknown taxi zone name {name!r}")
        return int(self.ids[hits[0]])

    def borough_ids(self, borough: str) -> np.ndarray:
        """Ids of the zones of one borough (case-insensitive, e.g. ``"Manhattan"``)."""
        mask = np.array([str(b).casefold() == borough.casefold() for b in self.boroughs])
        if not mask.any():
            raise EvsumoError(
                f"unknown borough {borough!r} (known: {', '.join(sorted(set(self.boroughs)))})"
            )
        return self.ids[mask]

    def subset(self, zone_ids) -> TaxiZones:
        """A new :class:`TaxiZones` with only the given ids (e.g. one borough)."""
        pos = self._index(zone_ids)
        if (pos < 0).any():
            raise EvsumoError(f"unknown taxi zone id(s) {np.asarray(zone_ids)[pos < 0].tolist()}")
        pos = np.unique(pos)
        return TaxiZones.from_geometries(
            self.ids[pos], self.names[pos], self.boroughs[pos], self.geometries[pos]
        )

    def union(self) -> shapely.Geometry:
        """The union of all zone polygons (prepared), e.g. a borough's outline."""
        geom = shapely.union_all(self.geometries)
        shapely.prepare(geom)
        return geom

    def sample_points(self, zone_ids, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """One uniform random point inside each given zone; returns ``(lat, lon)`` arrays.

        Raises :class:`EvsumoError` if an id has no polygon (filter with :meth:`known` first).
        """
        pos = self._index(zone_ids)
        if (pos < 0).any():
            bad = np.unique(np.asarray(zone_ids)[pos < 0])
            raise EvsumoError(f"cannot sample points in unknown taxi zone(s) {bad[:10].tolist()}")
        origin_x, origin_y, edge1_x, edge1_y, edge2_x, edge2_y, cum_area, first = self._triangles
        zone_area = np.concatenate([[0.0], cum_area])[first]
        lo, hi = zone_area[pos], zone_area[pos + 1]
        target = lo + rng.random(len(pos)) * (hi - lo)
        tri = np.searchsorted(cum_area, target, side="right")
        np.clip(tri, first[pos], first[pos + 1] - 1, out=tri)
        u, v = rng.random(len(pos)), rng.random(len(pos))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        lon = origin_x[tri] + u * edge1_x[tri] + v * edge2_x[tri]
        lat = origin_y[tri] + u * edge1_y[tri] + v * edge2_y[tri]
        return lat, lon

    def label(self, lat, lon) -> np.ndarray:
        """The zone id containing each point; -1 for points outside every zone."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        out = np.full(len(lat), -1, dtype=np.int64)
        finite = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon))
        tree = shapely.STRtree(self.geometries)
        point_idx, zone_idx = tree.query(shapely.points(lon[finite], lat[finite]))
        point_idx = finite[point_idx]
        hit = shapely.contains_xy(self.geometries[zone_idx], lon[point_idx], lat[point_idx])
        point_idx, zone_idx = point_idx[hit], zone_idx[hit]
        # a point exactly on a shared border is in neither zone; overlaps keep the first hit
        first = np.unique(point_idx, return_index=True)[1]
        out[point_idx[first]] = self.ids[zone_idx[first]]
        return out


def cache_file(path: Path) -> Path:
    """The cache file of a zone file's content (a shapefile with its ``.dbf`` and ``.prj``)."""
    digest = hashlib.sha256()
    parts = [path, path.with_suffix(".dbf"), path.with_suffix(".prj")] \
        if path.suffix.lower() == ".shp" else [path]
    for part in parts:
        if part.is_file():
            digest.update(part.read_bytes())
    name = f"{digest.hexdigest()[:24]}-shapely{shapely.__version__}-v{CACHE_FORMAT}.npz"
    return paths.cache_dir("zones") / name


def _triangulate(geoms: np.ndarray) -> tuple[np.ndarray, ...]:
    """Constrained Delaunay triangles of all zones, concatenated in zone order.

    Returns each triangle's first vertex (x, y) and its two edge vectors from it, the
    cumulative triangle area, and each zone's first triangle index (plus the total count).
    """
    collections = shapely.constrained_delaunay_triangles(geoms)
    first = np.concatenate([[0], np.cumsum(shapely.get_num_geometries(collections))])
    triangles = shapely.get_parts(collections)
    coords = shapely.get_coordinates(shapely.get_exterior_ring(triangles)).reshape(-1, 4, 2)
    origin, edge1, edge2 = coords[:, 0], coords[:, 1] - coords[:, 0], coords[:, 2] - coords[:, 0]
    area = 0.5 * np.abs(edge1[:, 0] * edge2[:, 1] - edge2[:, 0] * edge1[:, 1])
    return (origin[:, 0].copy(), origin[:, 1].copy(), edge1[:, 0].copy(), edge1[:, 1].copy(),
            edge2[:, 0].copy(), edge2[:, 1].copy(), np.cumsum(area), first)


def _read_geojson(path: Path) -> tuple[list[str], list[str], list[shapely.Geometry]]:
    with open(path, encoding="utf-8") as fh:
        features = json.load(fh)["features"]
    geoms = list(shapely.from_geojson([json.dumps(f["geometry"]) for f in features]))
    names = [f["properties"].get("zone", "") for f in features]
    boroughs = [f["properties"].get("borough", "") for f in features]
    return names, boroughs, geoms


def _read_shapefile(path: Path) -> tuple[list[str], list[str], list[shapely.Geometry]]:
    """Read polygon records of a .shp and the zone/borough fields of its .dbf; reproject the
    coordinates from the .prj CRS (EPSG:2263 if absent) to WGS84 lon/lat."""
    from pyproj import CRS, Transformer

    prj = path.with_suffix(".prj")
    crs = CRS.from_wkt(prj.read_text()) if prj.is_file() else CRS.from_epsg(2263)
    to_wgs84 = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    data = path.read_bytes()
    geoms, offset = [], 100
    while offset < len(data):
        (length,) = struct.unpack(">i", data[offset + 4:offset + 8])
        content = data[offset + 8:offset + 8 + 2 * length]
        offset += 8 + 2 * length
        (shape_type,) = struct.unpack("<i", content[:4])
        if shape_type != 5:
            raise ValueError(f"shape type {shape_type} is not a polygon")
        n_parts, n_points = struct.unpack("<ii", content[36:44])
        parts = np.frombuffer(content, "<i4", n_parts, 44)
        xy = np.frombuffer(content, "<f8", 2 * n_points, 44 + 4 * n_parts).reshape(-1, 2)
        lon, lat = to_wgs84.transform(xy[:, 0], xy[:, 1])
        lonlat = np.column_stack([lon, lat])
        rings = [shapely.Polygon(r) for r in np.split(lonlat, parts[1:])]
        # shapefile exteriors run clockwise, holes counter-clockwise
        outer = [r for r in rings if not r.exterior.is_ccw]
        holes = [r for r in rings if r.exterior.is_ccw]
        geom = shapely.union_all(outer)
        if holes:
            geom = geom.difference(shapely.union_all(holes))
        geoms.append(geom)
    records = _read_dbf(path.with_suffix(".dbf"))
    if len(records) != len(geoms):
        raise ValueError(f"{len(geoms)} shapes but {len(records)} .dbf records")
    return [r.get("zone", "") for r in records], [r.get("borough", "") for r in records], geoms


def _read_dbf(path: Path) -> list[dict[str, str]]:
    """The text fields of a dBASE III table, one dict per record."""
    data = path.read_bytes()
    n_records, header_len, record_len = struct.unpack("<IHH", data[4:12])
    fields, pos = [], 32
    while data[pos] != 0x0D:
        name = data[pos:pos + 11].split(b"\0")[0].decode("ascii")
        fields.append((name, data[pos + 16]))
        pos += 32
    records = []
    for i in range(n_records):
        rec = data[header_len + i * record_len:header_len + (i + 1) * record_len]
        values, start = {}, 1
        for name, width in fields:
            values[name] = rec[start:start + width].decode("latin-1").strip()
            start += width
        records.append(values)
    return records
