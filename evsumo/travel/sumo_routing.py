"""Routes and network ETAs for the fleet on SUMO's current edge travel times.

The network is an edge-to-edge graph: one node per drivable edge (internal junction edges
left out), an arc ``e -> f`` for each connection a passenger car may take, weighted with the
time to drive all of ``f``. Edge times are re-read from SUMO (each edge's last-step mean
speed) at most every ``interval_s`` simulated seconds, when a route or an ETA is asked for:
an edge SUMO sees slower than free flow gets its observed time, any other edge its free-flow
time at the vehicles' current mean speed factor. Searches
(:mod:`~evsumo.travel.shortest_path`) stop once their targets are settled: A* for a route to
one edge, with landmark bounds computed on the free-flow times whenever those change (an
hour's speed factors), and Dijkstra's for a forward tree from a car's edge to many points or
a backward tree to a target edge (many cars' times to it). Both give the same routes, bit for
bit. Trees are cached per edge until the weights change, so the drive of the car an ETA chose
reuses the ETA's search. A position is ``(edge, pos)``; the
partial first and last edges count pro rata, and a target behind a car on its own edge is
reached round the block.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix

from evsumo.errors import EvsumoError
from evsumo.travel.shortest_path import NO_PRED, landmark_times, path_lengths, search, search_to

#: an edge SUMO sees at least this much slower (m/s) than free flow gets its observed time
_SLOWER_MPS = 0.1
#: observed speeds are floored here: a stopped queue costs length / this, not infinity
MIN_SPEED_MPS = 0.5
_MIN_WEIGHT_S = 1e-3  # Dijkstra needs positive arc weights
LANDMARKS = 16  # A*'s landmarks: 16 settle ~3/4 of what 8 do, in ~35 ms of searches


@dataclass(eq=False)
class Tree:
    """A shortest-path tree over the edge graph, from (``forward``) or to ``root``.

    ``time[e]``: forward, seconds from the end of ``root`` to the end of ``e``; backward, from
    the end of ``e`` to the end of ``root`` (``inf``: not settled). ``pred[e]``: the node
    before ``e`` on its path (forward) or after it (backward, towards ``root``); ``-9999`` at
    the root and where unsettled. A Dijkstra search (``ball``) stopped at its targets settled
    every node up to ``reach`` s; ``reach = inf``: it was complete, and an unsettled node has
    no path. An A* search (not ``ball``) settled its target and few other nodes.
    """

    root: int
    forward: bool
    time: np.ndarray
    pred: np.ndarray
    reach: float = np.inf
    ball: bool = True
    _known: np.ndarray | None = field(default=None, repr=False)  # metres per node, nan: not yet

    def path(self, node: int) -> list[int]:
        """Nodes from the root to ``node`` (forward) or from ``node`` to the root (backward)."""
        nodes = [node]
        up = self.pred.item  # a Python int, without a numpy scalar per node
        while (node := up(node)) != NO_PRED:
            nodes.append(node)
        return nodes[::-1] if self.forward else nodes

    def metres(self, nodes: np.ndarray, length: np.ndarray) -> np.ndarray:
        """Length (m) of the tree paths of ``nodes``, the root excluded (forward: each node's
        own length included; backward: excluded); ``inf`` where unreached. Paths share their
        ends near the root, so each node's figure is kept for the next call."""
        if self._known is None:
            self._known = np.full(len(self.pred), np.nan)
        out = np.empty(len(nodes))
        path_lengths(self.pred, length, self.forward, self.root,
                     np.asarray(nodes, np.int64), self._known, out)
        return out


@dataclass(frozen=True)
class Path:
    """A route from a road position to another: its edges, time and length."""

    edges: tuple[str, ...]
    seconds: float
    metres: float


class EdgeGraph:
    """The drivable edges of a SUMO network and the connections between them
    (:meth:`arrays` and :meth:`from_arrays` save and restore it without the network file)."""

    def __init__(self, net, edge_ids: Sequence[str] | np.ndarray, edge_length: np.ndarray,
                 vclass: str = "passenger"):
        """``net``: a ``sumolib.net.Net``; ``edge_ids``/``edge_length``: the drivable edges
        and their lengths (m), the order of :class:`~evsumo.travel.sumo_snap.RoadIndex`."""
        ids = np.asarray(edge_ids).tolist()
        index = {e: i for i, e in enumerate(ids)}
        rows, cols = [], []
        for i, e in enumerate(ids):
            for to, conns in net.getEdge(e).getOutgoing().items():
                j = index.get(to.getID())
                if j is not None and any(c.getFromLane().allows(vclass)
                                         and c.getToLane().allows(vclass) for c in conns):
                    rows.append(i)
                    cols.append(j)
        self._restore(edge_ids, edge_length, {
            "speed": np.array([net.getEdge(e).getSpeed() for e in ids], float),
            "rows": np.asarray(rows, np.intp), "cols": np.asarray(cols, np.intp)})

    @classmethod
    def from_arrays(cls, edge_ids: Sequence[str] | np.ndarray, edge_length: np.ndarray,
                    arrays: dict[str, np.ndarray]) -> EdgeGraph:
        """The graph :meth:`arrays` described, on the same drivable edges."""
        graph = cls.__new__(cls)
        cls._restore(graph, edge_ids, edge_length, arrays)
        return graph

    def arrays(self) -> dict[str, np.ndarray]:
        """The graph beyond its edges and lengths: edge speeds and connections."""
        return {"speed": self.speed, "rows": self._rows, "cols": self._cols}

    def _restore(self, edge_ids: Sequence[str] | np.ndarray, edge_length: np.ndarray,
                 arrays: dict[str, np.ndarray]) -> None:
        self.ids = np.asarray(edge_ids)
        self.id_list: list[str] = self.ids.tolist()
        self.index = {e: i for i, e in enumerate(self.id_list)}
        self.length = np.asarray(edge_length, float)
        self.speed = np.asarray(arrays["speed"], float)
        self._rows, self._cols = arrays["rows"], arrays["cols"]
        rows, cols = self._rows, self._cols
        n = len(self.ids)
        ones = np.ones(len(rows))
        self._fw = csr_matrix((ones, (rows, cols)), shape=(n, n))
        self._bw = self._fw.T.tocsr()
        self._bw_heads = np.repeat(np.arange(n), np.diff(self._bw.indptr))
        self.successors = np.split(self._fw.indices.copy(), self._fw.indptr[1:-1])
        self.predecessors = np.split(self._bw.indices.copy(), self._bw.indptr[1:-1])
        self._landmarks: np.ndarray | None = None  # A*'s table, on self._landmark_w
        self._landmark_w: np.ndarray | None = None
        self._scale = 0.0  # the bounds' scale for the current weights
        self.set_weights(self.length / np.maximum(self.speed, MIN_SPEED_MPS))

    def __len__(self) -> int:
        return len(self.ids)

    def set_weights(self, seconds: np.ndarray) -> None:
        """Edge travel times, s (the time to drive each whole edge)."""
        w = np.maximum(np.asarray(seconds, float), _MIN_WEIGHT_S)
        self.weights = w
        self._fw.data = w[self._fw.indices]        # arc e -> f costs f
        self._bw.data = w[self._bw_heads]          # reversed arc f -> e costs f
        self._scale = 0.0 if self._landmark_w is None else self._bound_scale(self._landmark_w)

    def set_landmarks(self, seconds: np.ndarray) -> None:
        """Compute A*'s landmark times on these edge times (s), which should be the fastest
        the weights will be (free flow): the bounds are scaled by the least ratio of the
        weights to them, so slower weights keep the routes exact but settle more nodes."""
        w = np.maximum(np.asarray(seconds, float), _MIN_WEIGHT_S)
        fw = (self._fw.indptr, self._fw.indices, w[self._fw.indices])
        bw = (self._bw.indptr, self._bw.indices, w[self._bw_heads])
        self._landmarks, self._landmark_w = landmark_times(fw, bw, LANDMARKS), w
        self._scale = self._bound_scale(w)

    def _bound_scale(self, landmark_w: np.ndarray) -> float:
        """The least ratio of the weights to the landmarks' (0 if not finite: Dijkstra)."""
        scale = float(np.min(self.weights / landmark_w))
        return scale if np.isfinite(scale) else 0.0

    def search(self, root: int, forward: bool, targets: np.ndarray, every: bool = True) -> Tree:
        """The shortest-path tree from (``forward``) or to ``root``, stopped once every one
        of ``targets`` (``every``) or one of them is settled; complete without targets."""
        csr = self._fw if forward else self._bw
        time, pred, reach = search(csr.indptr, csr.indices, csr.data, root, targets, every)
        return Tree(root, forward, time, pred, reach)

    def search_to(self, root: int, target: int) -> Tree:
        """The forward tree of A* from ``root`` to ``target``: the same path and times as
        :meth:`search` gives for it, with few other nodes settled (landmarks on the current
        weights unless :meth:`set_landmarks` gave them)."""
        if self._landmarks is None:
            self.set_landmarks(self.weights)
        landmarks = self._landmarks
        if landmarks is None or not self._scale > 0:  # an edge open now was closed in them
            return self.search(root, True, np.array([target]))
        fw = self._fw
        time, pred = search_to(fw.indptr, fw.indices, fw.data, root, target, landmarks,
                               self._scale)
        return Tree(root, True, time, pred, float(time[target]), ball=False)


class FleetRouter:
    """Routes and ETAs between road positions on edge times refreshed every ``interval_s``."""

    def __init__(self, graph: EdgeGraph, interval_s: float, cache_trees: int = 128):
        """``cache_trees``: how many search trees are kept until the weights change."""
        if not interval_s > 0:
            raise EvsumoError(f"routing: the weight update interval must be > 0 s, got "
                              f"{interval_s!r}")
        self.graph = graph
        self.interval_s = float(interval_s)
        self.cache_trees = int(cache_trees)
        self._trees: dict[tuple[int, bool], Tree] = {}
        self._updated_s = -np.inf
        self._free: np.ndarray | None = None  # free-flow speeds the landmarks are on
        self.counters = {"route_searches": 0, "route_tree_reuses": 0, "weight_updates": 0,
                         "landmark_updates": 0}

    # ------------------------------------------------------------------ weights

    def due(self, now_s: float) -> bool:
        """Whether the edge times are to be re-read at ``now_s``."""
        return now_s >= self._updated_s + self.interval_s

    def refresh(self, now_s: float, mean_speed: Callable[[], np.ndarray],
                speed_factor: float | np.ndarray) -> bool:
        """Re-read the edge times if ``interval_s`` has passed since the last read (or there
        was none): ``mean_speed()`` gives SUMO's last-step mean speed per edge (m/s; free
        flow on an empty edge); ``speed_factor``: one for all edges or one per edge (a spatial
        profile). Returns whether the weights changed; the cache is then emptied."""
        if not self.due(now_s):
            return False
        g = self.graph
        free = g.speed * speed_factor
        if self._free is None or not np.array_equal(free, self._free):
            g.set_landmarks(g.length / free)
            self._free = free
            self.counters["landmark_updates"] += 1
        seen = np.asarray(mean_speed(), float)
        slowed = seen < g.speed * np.minimum(speed_factor, 1.0) - _SLOWER_MPS
        speed = np.where(slowed, np.maximum(seen, MIN_SPEED_MPS), free)
        g.set_weights(g.length / speed)
        self._trees.clear()
        self._updated_s = float(now_s)
        self.counters["weight_updates"] += 1
        return True

    # ------------------------------------------------------------------ searches

    def tree(self, edge: int, forward: bool, targets: np.ndarray, every: bool = True) -> Tree:
        """A tree from (``forward``) or to ``edge`` that reaches ``targets`` (``every``) or
        one of them if any path does: the cached one, or a new search stopped there (A*
        forward to a single target)."""
        key = (edge, forward)
        found = self._trees.get(key)
        if found is not None and _reaches(found, targets, every):
            self.counters["route_tree_reuses"] += 1
            return found
        self._trees.pop(key, None)
        if len(self._trees) >= self.cache_trees:
            del self._trees[next(iter(self._trees))]  # the oldest
        self.counters["route_searches"] += 1
        if forward and len(targets) == 1:
            found = self.graph.search_to(edge, int(targets[0]))
        else:
            found = self.graph.search(edge, forward, targets, every)
        self._trees[key] = found
        return found

    def _partial(self, edge: int, pos: float) -> float:
        """Seconds to drive the first ``pos`` metres of ``edge``."""
        g = self.graph
        return float(g.weights[edge] * min(max(pos, 0.0), g.length[edge]) / g.length[edge])

    def route(self, o_edge: str, o_pos: float, d_edge: str, d_pos: float) -> Path | None:
        """The fastest route from ``(o_edge, o_pos)`` to ``(d_edge, d_pos)`` now (None: there
        is none). A tree to the target already searched (an ETA's) is used as it is."""
        g = self.graph
        o, d = g.index[o_edge], g.index[d_edge]
        if o == d and d_pos >= o_pos:
            return Path((o_edge,), self._partial(o, d_pos) - self._partial(o, o_pos),
                        d_pos - o_pos)
        nodes = self._nodes(o, d)
        if nodes is None:
            return None
        seconds, metres = self._along(nodes, o_pos, d_pos)
        return Path(tuple(map(g.id_list.__getitem__, nodes)), seconds, metres)

    def route_edges(self, o_edge: str, o_pos: float, d_edge: str, d_pos: float
                    ) -> tuple[str, ...]:
        """The edges of :meth:`route` (empty: no route), without its time and length."""
        g = self.graph
        o, d = g.index[o_edge], g.index[d_edge]
        if o == d and d_pos >= o_pos:
            return (o_edge,)
        nodes = self._nodes(o, d)
        return () if nodes is None else tuple(map(g.id_list.__getitem__, nodes))

    def _nodes(self, o: int, d: int) -> list[int] | None:
        """Nodes of the fastest path from edge ``o`` to edge ``d`` (round the block when they
        are the same), on the backward tree of ``d`` if one reaches ``o``, else on the forward
        tree of ``o``; None: there is none."""
        g = self.graph
        back = self._trees.get((d, False))
        if back is not None and _reaches(back, g.successors[o] if o == d else np.array([o]),
                                         True):
            self.counters["route_tree_reuses"] += 1
            return self._path_to(back, o, d)
        ends = g.predecessors[o] if o == d else np.array([d])
        return self._path_from(self.tree(o, True, ends, every=False), o, d)

    def _path_from(self, tree: Tree, o: int, d: int) -> list[int] | None:
        """Nodes o ... d on the forward tree of o (round the block when d == o)."""
        if d != o:
            return tree.path(d) if tree.time[d] < np.inf else None
        preds = self.graph.predecessors[o]
        if preds.size == 0 or not np.isfinite(tree.time[preds]).any():
            return None
        p = int(preds[np.argmin(tree.time[preds])])
        return [*tree.path(p), o]

    def _path_to(self, tree: Tree, o: int, d: int) -> list[int] | None:
        """Nodes o ... d on the backward tree of d (round the block when o == d)."""
        if d != o:
            return tree.path(o) if np.isfinite(tree.time[o]) else None
        succ = self.graph.successors[o]
        cost = self.graph.weights[succ] + tree.time[succ]
        if succ.size == 0 or not np.isfinite(cost).any():
            return None
        return [o, *tree.path(int(succ[np.argmin(cost)]))]

    # ------------------------------------------------------------------ ETAs

    def times_to(self, edges: np.ndarray, pos: np.ndarray, d_edge: str, d_pos: float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``(metres, seconds)`` now from each of several positions ``(edges[i], pos[i])``
        (edge indices) to one target; ``inf`` where there is no route. One backward search."""
        g = self.graph
        d = g.index[d_edge]
        loops = g.successors[d] if (edges == d).any() else ()  # round the block from d
        tree = self.tree(d, False, np.append(edges, loops).astype(np.intp))
        w, length = g.weights[edges], g.length[edges]
        pos = np.clip(pos, 0.0, length)
        seconds = w * (1.0 - pos / length) + tree.time[edges] - self._tail(d, d_pos)
        metres = length - pos + tree.metres(edges, g.length) - (g.length[d] - d_pos)
        for i in np.flatnonzero(edges == d).tolist():  # on the target's own edge
            if pos[i] <= d_pos:
                seconds[i] = self._partial(d, d_pos) - self._partial(d, pos[i])
                metres[i] = d_pos - pos[i]
            else:
                nodes = self._path_to(tree, d, d)
                seconds[i], metres[i] = self._along(nodes, pos[i], d_pos)
        metres[~np.isfinite(seconds)] = np.inf
        return metres, seconds

    def times_from(self, o_edge: str, o_pos: float, edges: np.ndarray, pos: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``(metres, seconds)`` now from one position to each of several targets
        ``(edges[i], pos[i])``; ``inf`` where there is no route. One forward search."""
        g = self.graph
        o = g.index[o_edge]
        loops = g.predecessors[o] if (edges == o).any() else ()
        tree = self.tree(o, True, np.append(edges, loops).astype(np.intp))
        pos = np.clip(pos, 0.0, g.length[edges])
        head = g.weights[o] - self._partial(o, o_pos)
        tail = g.weights[edges] * (1.0 - pos / g.length[edges])
        seconds = head + tree.time[edges] - tail
        metres = g.length[o] - o_pos + tree.metres(edges, g.length) - (g.length[edges] - pos)
        for i in np.flatnonzero(edges == o).tolist():
            if pos[i] >= o_pos:
                seconds[i] = self._partial(o, pos[i]) - self._partial(o, o_pos)
                metres[i] = pos[i] - o_pos
            else:
                seconds[i], metres[i] = self._along(self._path_from(tree, o, o), o_pos, pos[i])
        metres[~np.isfinite(seconds)] = np.inf
        return metres, seconds

    def _tail(self, edge: int, pos: float) -> float:
        """Seconds from ``pos`` to the end of ``edge``."""
        return float(self.graph.weights[edge]) - self._partial(edge, pos)

    def _along(self, nodes: list[int] | None, o_pos: float, d_pos: float
               ) -> tuple[float, float]:
        """(seconds, metres) along a node path from ``o_pos`` on its first edge to ``d_pos``
        on its last; ``inf`` for no path."""
        if nodes is None:
            return np.inf, np.inf
        g = self.graph
        o, d, inner = nodes[0], nodes[-1], nodes[1:-1]
        seconds = (g.weights[o] - self._partial(o, o_pos) + float(g.weights[inner].sum())
                   + self._partial(d, d_pos))
        return seconds, float(g.length[o] - o_pos + g.length[inner].sum() + d_pos)


def _reaches(tree: Tree, targets: np.ndarray, every: bool) -> bool:
    """Whether ``tree`` settles ``targets`` (every one, or the nearest): always true of a
    complete search, whose unsettled nodes have no path. Only a Dijkstra tree (``ball``)
    tells which target is the nearest."""
    if tree.ball and (tree.reach == np.inf or targets.size == 0):
        return True
    if targets.size == 1:  # a route's target: one comparison, not three numpy calls
        return bool(tree.time[targets[0]] < np.inf)
    if targets.size == 0 or not (every or tree.ball):
        return False
    reached = np.isfinite(tree.time[targets])
    return bool(reached.all() if every else reached.any())
