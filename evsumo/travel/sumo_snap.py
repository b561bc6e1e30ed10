"""Snap latitude/longitude points onto the drivable lanes of a SUMO network, vectorised.

A KD-tree holds points sampled every few metres along each drivable edge's lane shape; a query
finds the nearest sample, then the point is projected exactly onto that sample's shape segment.
Points farther than ``max_m`` from any road are reported as not ok — never moved far away.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from evsumo.errors import EvsumoError
from evsumo.travel.base import SnapResult


@dataclass(frozen=True)
class SnapReport:
    """How a batch of points snapped: kept, dropped (too far) and the offsets of the kept."""

    points: int
    dropped: int
    max_m: float
    median_offset_m: float
    p95_offset_m: float
    max_offset_m: float

    def summary(self) -> str:
        """One line for logs and reports."""
        return (f"snapped {self.points - self.dropped:,} of {self.points:,} points to roads "
                f"(dropped {self.dropped:,} farther than {self.max_m:g} m; offset median "
                f"{self.median_offset_m:.1f} m, p95 {self.p95_offset_m:.1f} m, "
                f"max {self.max_offset_m:.1f} m)")


@dataclass(frozen=True)
class Snapped:
    """Road positions of snapped points: ``edges[edge[i]]`` at ``pos[i]`` metres (ok points)."""

    result: SnapResult
    edge: np.ndarray  # index into RoadIndex.edge_ids, -1 where not ok
    pos: np.ndarray
    report: SnapReport


class RoadIndex:
    """Spatial index of the lanes a ``vclass`` vehicle may drive on, in network coordinates.

    :meth:`arrays` and :meth:`from_arrays` save and restore it without the network file.
    """

    #: the arrays that make an index (with the network's projection: :meth:`from_arrays`)
    SAVED = ("edge_ids", "edge_length", "offset", "shape_xy", "shape_start", "seg_edge",
             "seg_start", "seg_a", "seg_b", "scale", "sample_seg", "samples", "spacing_m")

    def __init__(self, net, vclass: str = "passenger", spacing_m: float = 5.0):
        """``net`` is a ``sumolib.net.Net`` read with geo-reference (a ``projParameter``)."""
        if not net.hasGeoProj():
            raise EvsumoError("the SUMO network has no geo-reference (projParameter): "
                              "cannot place latitude/longitude points on it")
        ids, lengths, shapes = [], [], []
        for edge in net.getEdges():
            if edge.getFunction() != "" or not edge.allows(vclass):
                continue
            lane = next(la for la in edge.getLanes() if la.allows(vclass))
            ids.append(edge.getID())
            lengths.append(lane.getLength())
            shapes.append(np.asarray(lane.getShape(), float)[:, :2])
        if not ids:
            raise EvsumoError(f"the SUMO network has no edge a {vclass} vehicle may use")
        seg_edge: list[int]
        samples, seg_edge, seg_start, seg_a, seg_b, scale = [], [], [], [], [], []
        seg_of_sample = []
        for i, shape in enumerate(shapes):
            a, b = shape[:-1], shape[1:]
            seglen = np.hypot(*(b - a).T)
            total = max(float(seglen.sum()), 1e-9)
            start = np.concatenate([[0.0], np.cumsum(seglen)[:-1]])
            first = len(seg_edge)
            for j in range(len(a)):
                n = max(1, int(np.ceil(seglen[j] / spacing_m)))
                t = np.linspace(0.0, 1.0, n + 1)[:, None]
                samples.append(a[j] + t * (b[j] - a[j]))
                seg_of_sample.append(np.full(n + 1, first + j))
            seg_edge += [i] * len(a)
            seg_start.append(start)
            seg_a.append(a)
            seg_b.append(b)
            scale.append(lengths[i] / total)
        arrays = {"edge_ids": np.array(ids), "edge_length": np.array(lengths),
                  "offset": np.asarray(net.getLocationOffset(), float),
                  "shape_xy": np.concatenate(shapes),
                  "shape_start": np.cumsum([0] + [len(s) for s in shapes]),
                  "seg_edge": np.asarray(seg_edge), "seg_start": np.concatenate(seg_start),
                  "seg_a": np.concatenate(seg_a), "seg_b": np.concatenate(seg_b),
                  "scale": np.asarray(scale), "sample_seg": np.concatenate(seg_of_sample),
                  "samples": np.concatenate(samples), "spacing_m": np.array(float(spacing_m))}
        self._restore(arrays, net.getGeoProj())

    def _restore(self, arrays: dict[str, np.ndarray], proj) -> None:
        """Take the index's arrays (:attr:`SAVED`) and build what is derived from them."""
        self._arrays = {name: arrays[name] for name in self.SAVED}
        self._proj = proj
        self.edge_ids = np.asarray(arrays["edge_ids"])
        self.edge_length = np.asarray(arrays["edge_length"], float)
        self._offset = np.asarray(arrays["offset"], float)
        self._index = {e: i for i, e in enumerate(self.edge_ids.tolist())}
        xy, start = arrays["shape_xy"], arrays["shape_start"].tolist()
        self._shapes = [xy[a:b] for a, b in zip(start[:-1], start[1:], strict=True)]
        self._seg_edge, self._seg_start = arrays["seg_edge"], arrays["seg_start"]
        self._seg_a, self._seg_b = arrays["seg_a"], arrays["seg_b"]
        self._scale, self._sample_seg = arrays["scale"], arrays["sample_seg"]
        self._spacing = float(arrays["spacing_m"])
        self._tree = _kdtree(arrays["samples"])
        # per edge, once asked: metres along its shape at each shape point, and the points' x, y
        self._along: dict[int, tuple[list[float], list[float], list[float]]] = {}

    def arrays(self) -> dict[str, np.ndarray]:
        """The index as named arrays (:attr:`SAVED`)."""
        return dict(self._arrays)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], proj_params: str) -> RoadIndex:
        """The index :meth:`arrays` described, on the network projection ``proj_params``
        (its ``projParameter``); a KeyError if an array is missing."""
        import pyproj

        index = cls.__new__(cls)
        cls._restore(index, arrays, pyproj.Proj(projparams=proj_params))
        return index

    def edge_index(self, edge_id: str) -> int:
        """Index of ``edge_id`` in :attr:`edge_ids` (KeyError if not drivable)."""
        return self._index[edge_id]

    def to_xy(self, lat, lon) -> np.ndarray:
        """WGS84 → network x/y in metres."""
        x, y = self._proj(np.asarray(lon, float), np.asarray(lat, float))
        return np.column_stack([np.atleast_1d(x), np.atleast_1d(y)]) + self._offset

    def to_latlon(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Network x/y → WGS84 ``(lat, lon)``."""
        xy = np.atleast_2d(xy) - self._offset
        lon, lat = self._proj(xy[:, 0], xy[:, 1], inverse=True)
        return np.asarray(lat), np.asarray(lon)

    def snap(self, lat, lon, max_m: float) -> Snapped:
        """Nearest drivable lane position of each point; points beyond ``max_m`` are not ok."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        shape = np.broadcast(lat, lon).shape
        lat, lon = np.broadcast_to(lat, shape).ravel(), np.broadcast_to(lon, shape).ravel()
        finite = np.isfinite(lat) & np.isfinite(lon)
        xy = self.to_xy(np.where(finite, lat, 0.0), np.where(finite, lon, 0.0))
        # a road within max_m has a sample within max_m + spacing/2; farther points stop early
        dist, nearest = self._tree.query(xy, distance_upper_bound=max_m + self._spacing)
        found = np.isfinite(dist)
        seg = self._sample_seg[np.where(found, nearest, 0)]
        a, b = self._seg_a[seg], self._seg_b[seg]
        ab = b - a
        denom = np.maximum((ab * ab).sum(1), 1e-12)
        t = np.clip(((xy - a) * ab).sum(1) / denom, 0.0, 1.0)
        on_road = a + t[:, None] * ab
        offset = np.hypot(*(xy - on_road).T)
        edge = self._seg_edge[seg]
        along = (self._seg_start[seg] + t * np.sqrt(denom)) * self._scale[edge]
        length = self.edge_length[edge]
        margin = np.minimum(0.1, length / 2)
        pos = np.clip(along, margin, length - margin)
        ok = finite & found & (offset <= max_m)
        snap_lat, snap_lon = self.to_latlon(on_road)
        snap_lat, snap_lon = np.where(ok, snap_lat, lat), np.where(ok, snap_lon, lon)
        kept = offset[ok]
        report = SnapReport(
            points=len(lat), dropped=int((~ok).sum()), max_m=max_m,
            median_offset_m=float(np.median(kept)) if kept.size else 0.0,
            p95_offset_m=float(np.percentile(kept, 95)) if kept.size else 0.0,
            max_offset_m=float(kept.max()) if kept.size else 0.0)
        result = SnapResult(snap_lat.reshape(shape), snap_lon.reshape(shape), ok.reshape(shape),
                            np.where(finite & found, offset, np.inf).reshape(shape))
        return Snapped(result, np.where(ok, edge, -1).reshape(shape), pos.reshape(shape), report)

    def latlon_at(self, edge_id: str, pos: float) -> tuple[float, float]:
        """WGS84 point ``pos`` metres along drivable edge ``edge_id``."""
        lat, lon = self.latlon_many([edge_id], [pos])
        return float(lat[0]), float(lon[0])

    def latlon_many(self, edge_ids: Sequence[str], pos: Sequence[float]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`latlon_at` of each ``(edge_ids[i], pos[i])``, with one projection call for
        all (a call costs more than the points); the same bits point by point."""
        xy = np.empty((len(edge_ids), 2))
        for k, (edge_id, p) in enumerate(zip(edge_ids, pos, strict=True)):
            i = self._index[edge_id]
            along = self._along.get(i)
            if along is None:
                along = self._along[i] = _shape_along(self._shapes[i])
            xy[k] = _point_along(*along, min(max(p / float(self._scale[i]), 0.0), along[0][-1]))
        return self.to_latlon(xy)


def _shape_along(shape: np.ndarray) -> tuple[list[float], list[float], list[float]]:
    """Metres along a polyline at each of its points, and the points' x and y, as lists."""
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*(shape[1:] - shape[:-1]).T))])
    return cum.tolist(), shape[:, 0].tolist(), shape[:, 1].tolist()


def _point_along(cum: list[float], xs: list[float], ys: list[float], m: float
                 ) -> tuple[float, float]:
    """The point ``m`` metres along a polyline (``0 <= m <= cum[-1]``; NaN for NaN):
    ``np.interp``'s formula and bits, without its per-call cost (it ran twice per point)."""
    if m >= cum[-1]:
        return xs[-1], ys[-1]
    j = bisect_right(cum, m) - 1      # cum[j] <= m < cum[j + 1]
    if j == len(cum) - 1:  # only a NaN gets here; np.interp gives NaN too
        return math.nan, math.nan
    dm, t = cum[j + 1] - cum[j], m - cum[j]
    return ((xs[j + 1] - xs[j]) / dm * t + xs[j], (ys[j + 1] - ys[j]) / dm * t + ys[j])


def _kdtree(points: np.ndarray):
    from scipy.spatial import cKDTree  # here: importing the module stays light (CLI help)

    return cKDTree(points)
