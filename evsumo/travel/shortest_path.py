"""Shortest-path searches over a CSR graph as compiled loops (numba), stopping at their targets.

scipy's ``csgraph.dijkstra`` costs about 90 µs a call before it settles a node (its
Python-level checks), and it cannot stop once a target is settled, only at a distance
bound. :func:`search` is Dijkstra's: it settles nodes in order of (time, node index) with a
binary heap and stops as soon as the targets it was asked for are settled, so it settles no
node farther than the last of them. Times are those of any Dijkstra (each node's time is its
predecessor's plus the arc weight, in float64); among paths of exactly equal time the
predecessor is the one settled first: the lowest (time, index) among equals.

:func:`search_to` is A* towards one target with landmark lower bounds (ALT: the triangle
inequality on exact times to and from a few far-apart nodes, :func:`landmark_times`). It
settles a fraction of what Dijkstra's does and gives the same tree for what it settles, bit
for bit: the same float64 sums, and the same predecessor among equal times, chosen by the
rule above rather than by the order of settling. That holds because the bound is scaled a
millionth below what the weights allow, so it stays strictly consistent (a node's bound
exceeds its successor's by less than the arc's weight, float rounding included), and every
predecessor of a node on a shortest path is settled before the node. :func:`path_lengths`
sums another arc attribute (metres) along a tree's paths.
"""

from __future__ import annotations

import numba
import numpy as np

#: the predecessor of the root and of a node left unsettled (scipy's convention)
NO_PRED = -9999


@numba.njit(cache=True, inline="always")
def _before(ta, a, tb, b):  # pragma: no cover - compiled
    """Whether node ``a`` at time ``ta`` comes off the heap before node ``b`` at ``tb``."""
    return ta < tb or (ta == tb and a < b)


@numba.njit(cache=True, inline="always")
def _place(node, key, slot, i, v, tv):  # pragma: no cover - compiled
    """Put node ``v`` (time ``tv``) at heap place ``i``."""
    node[i], key[i] = v, tv
    slot[v] = i


@numba.njit(cache=True, inline="always")
def _sift_down(node, key, slot, size, x, tx):  # pragma: no cover - compiled
    """Put node ``x`` (time ``tx``) at the top of the heap of ``size`` and sift it down."""
    i = 0
    while 2 * i + 1 < size:
        c = 2 * i + 1
        if c + 1 < size and _before(key[c + 1], node[c + 1], key[c], node[c]):
            c += 1
        if not _before(key[c], node[c], tx, x):
            break
        _place(node, key, slot, i, node[c], key[c])
        i = c
    _place(node, key, slot, i, x, tx)


@numba.njit(cache=True, inline="always")
def _sift_up(node, key, slot, i, v, tv):  # pragma: no cover - compiled
    """Put node ``v`` (time ``tv``) at heap place ``i`` and sift it up."""
    while i > 0 and _before(tv, v, key[(i - 1) // 2], node[(i - 1) // 2]):
        p = (i - 1) // 2
        _place(node, key, slot, i, node[p], key[p])
        i = p
    _place(node, key, slot, i, v, tv)


@numba.njit(cache=True, inline="always")
def _unsettle_heap(node, size, time, pred):  # pragma: no cover - compiled
    """Forget the times of the nodes left in the heap: tentative, not shortest ones."""
    for v in node[:size]:
        time[v] = np.inf
        pred[v] = NO_PRED


@numba.njit(cache=True)
def _search(indptr, indices, weights, root, targets, every, time, pred):  # pragma: no cover
    """Settle nodes from ``root`` until every one of ``targets`` (``every``) or one is
    settled, or every reachable node is; fills ``time`` (inf: unsettled) and ``pred``.
    Returns the time of the last node settled when it stopped early, inf when the search was
    complete."""
    n = indptr.size - 1
    time[:] = np.inf
    pred[:] = NO_PRED
    state = np.zeros(n, np.uint8)  # 0: unseen, 1: in the heap, 2: settled, +4: a target
    left = 0
    for t in targets:
        if state[t] == 0:
            state[t] = 4
            left += 1
    if not every:
        left = min(left, 1)
    slot = np.empty(n, np.int64)  # a node's place in the heap
    node = np.empty(n, np.int64)  # the heap: nodes and their times, side by side
    key = np.empty(n)
    size = 1
    node[0], key[0], slot[root], time[root] = root, 0.0, 0, 0.0
    state[root] |= 1
    while size:
        u, tu = node[0], key[0]
        size -= 1
        if size:  # the last leaf to the top
            _sift_down(node, key, slot, size, node[size], key[size])
        state[u] = (state[u] & 4) | 2
        if state[u] & 4:
            left -= 1
            if left == 0:
                _unsettle_heap(node, size, time, pred)
                return tu
        for k in range(indptr[u], indptr[u + 1]):
            v = indices[k]
            s = state[v] & 3
            if s == 2:
                continue
            tv = tu + weights[k]
            if s == 0:
                state[v] |= 1
                i = size
                size += 1
            elif tv < time[v]:
                i = slot[v]
            else:
                continue
            time[v], pred[v] = tv, u
            _sift_up(node, key, slot, i, v, tv)
    return np.inf


#: the landmark bound is scaled this much below what the weights allow: a strict margin
#: (about 1e-9 s on the shortest arc) over float64 rounding (about 1e-12 s)
_BOUND_MARGIN = 1e-6


@numba.njit(cache=True, inline="always")
def _bound(lm, v, goal, k):  # pragma: no cover - compiled
    """ALT lower bound of the time from ``v`` to the goal (``goal``: the goal's row of
    ``lm``; ``lm[v, :k]``: times from ``v`` to each landmark, ``lm[v, k:]``: from each)."""
    best = 0.0
    for j in range(k):
        a = lm[v, j] - goal[j]  # t(v, L) - t(goal, L)
        if a > best:
            best = a
        b = goal[k + j] - lm[v, k + j]  # t(L, goal) - t(L, v)
        if b > best:
            best = b
    return best


@numba.njit(cache=True)
def _search_to(indptr, indices, weights, root, target, lm, scale, time, pred):  # pragma: no cover
    """A* from ``root`` until ``target`` is settled (or every node that can lead to it is);
    fills ``time`` (inf: unsettled) and ``pred``. Returns how many nodes it settled."""
    n = indptr.size - 1
    k = lm.shape[1] // 2
    time[:] = np.inf
    pred[:] = NO_PRED
    goal = lm[target].copy()
    state = np.zeros(n, np.uint8)  # 0: unseen, 1: in the heap, 2: settled or no way to goal
    bound = np.empty(n)
    slot = np.empty(n, np.int64)
    node = np.empty(n, np.int64)
    key = np.empty(n)  # time + bound
    bound[root] = scale * _bound(lm, root, goal, k)
    size = 1
    node[0], key[0], slot[root], time[root] = root, bound[root], 0, 0.0
    state[root] = 1
    settled = 0
    while size:
        u = node[0]
        size -= 1
        if size:
            _sift_down(node, key, slot, size, node[size], key[size])
        state[u] = 2
        settled += 1
        tu = time[u]
        if u == target:
            _unsettle_heap(node, size, time, pred)
            return settled
        for a in range(indptr[u], indptr[u + 1]):
            v = indices[a]
            s = state[v]
            if s == 2:
                continue
            tv = tu + weights[a]
            if s == 0:
                b = _bound(lm, v, goal, k)
                if b == np.inf:  # it cannot reach the goal: never on its path
                    state[v] = 2
                    continue
                bound[v] = scale * b
                state[v] = 1
                i = size
                size += 1
            elif tv < time[v]:
                i = slot[v]
            else:
                p = pred[v]  # an equal time: Dijkstra's predecessor is the lowest (time, index)
                if tv == time[v] and (tu < time[p] or (tu == time[p] and u < p)):
                    pred[v] = u
                continue
            time[v], pred[v] = tv, u
            _sift_up(node, key, slot, i, v, tv + bound[v])
    return settled


@numba.njit(cache=True)
def path_lengths(pred, length, forward, root, nodes, known, out):  # pragma: no cover
    """Into ``out``: the length of the tree path of each of ``nodes`` (``pred`` from
    :func:`search`), the root excluded, each node's own ``length`` counted on a forward tree
    and its successor's on a backward one; ``inf`` where unsettled. ``known`` (nan: not yet)
    keeps every node's figure for the next call, since paths share their ends near the root."""
    stack = np.empty(pred.size, np.int64)
    for i in range(nodes.size):
        node = nodes[i]
        m = 0
        while np.isnan(known[node]):
            up = pred[node]
            if up == NO_PRED:  # the root, or unsettled
                known[node] = 0.0 if node == root else np.inf
                break
            stack[m] = node
            m += 1
            node = up
        total = known[node]
        for j in range(m - 1, -1, -1):
            v = stack[j]
            total += length[v] if forward else length[pred[v]]
            known[v] = total
        out[i] = known[nodes[i]]


def search(indptr: np.ndarray, indices: np.ndarray, weights: np.ndarray, root: int,
           targets: np.ndarray, every: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Shortest-path tree from ``root`` over the CSR arrays (``weights[k]``: the cost of arc
    ``k``, > 0), stopped once every one of ``targets`` (``every``) or one of them is settled.

    Returns ``(time, pred, reach)``: each settled node's time and predecessor (``inf`` and
    :data:`NO_PRED` where unsettled; :data:`NO_PRED` at the root), and ``reach``, the time
    up to which the tree is complete (``inf``: every reachable node was settled, so an
    unsettled node has no path). With no targets the search is complete.
    """
    n = indptr.size - 1
    time = np.empty(n)
    pred = np.empty(n, np.int32)
    reach = _search(indptr, indices, weights, int(root), np.asarray(targets, np.int64),
                    bool(every), time, pred)
    return time, pred, float(reach)


def search_to(indptr: np.ndarray, indices: np.ndarray, weights: np.ndarray, root: int,
              target: int, landmarks: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Shortest path from ``root`` to ``target`` by A* over the CSR arrays, with the bounds
    of ``landmarks`` (:func:`landmark_times` on weights that are nowhere more than
    ``weights / scale``, so ``scale`` <= 1) scaled by ``scale``.

    Returns ``(time, pred)`` as :func:`search` does for the nodes it settled (the target, if
    any path reaches it, and the nodes on its path among them); every other node is unsettled
    (``inf``, :data:`NO_PRED`), even one nearer than the target.
    """
    n = indptr.size - 1
    time = np.empty(n)
    pred = np.empty(n, np.int32)
    _search_to(indptr, indices, weights, int(root), int(target), landmarks,
               float(scale) * (1.0 - _BOUND_MARGIN), time, pred)
    return time, pred


def landmark_times(forward: tuple[np.ndarray, np.ndarray, np.ndarray],
                   backward: tuple[np.ndarray, np.ndarray, np.ndarray], count: int) -> np.ndarray:
    """Exact times to and from ``count`` far-apart landmark nodes, for :func:`search_to`:
    row ``v`` holds the times from ``v`` to each landmark, then from each landmark to ``v``
    (``inf``: no path). ``forward``/``backward``: the graph's and its reverse's ``(indptr,
    indices, weights)``. Landmarks are chosen farthest first: each is the node with the
    longest round trip to the nearest of those chosen before it, starting from the node
    farthest from node 0."""
    n = forward[0].size - 1
    none = np.empty(0, np.int64)
    table = np.empty((n, 2 * count))
    nearest = np.full(n, np.inf)  # round trip to the nearest landmark so far
    first, _, _ = search(*forward, 0, none)
    landmark = int(np.argmax(np.where(np.isfinite(first), first, -1.0)))
    for j in range(count):
        table[:, count + j] = search(*forward, landmark, none)[0]   # from the landmark
        table[:, j] = search(*backward, landmark, none)[0]          # to it
        round_trip = table[:, j] + table[:, count + j]
        nearest = np.minimum(nearest, np.where(np.isfinite(round_trip), round_trip, -1.0))
        nearest[landmark] = -1.0
        landmark = int(np.argmax(nearest))
    return table
