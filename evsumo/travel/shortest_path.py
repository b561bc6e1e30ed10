"""Dijkstra's search over a CSR graph as one compiled loop (numba), stopping at its targets.

scipy's ``csgraph.dijkstra`` costs about 90 µs a call before it settles a node (its
Python-level checks), and it cannot stop once a target is settled, only at a distance
bound. This search settles nodes in order of (time, node index) with a binary heap and stops
as soon as the targets it was asked for are settled, so it settles no node farther than the
last of them. Times are those of any Dijkstra (each node's time is its predecessor's plus the
arc weight, in float64); among paths of exactly equal time the predecessor is the one settled
first, the lowest index among equals. :func:`path_lengths` sums another arc attribute (metres)
along the tree's paths.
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
                for v in node[:size]:  # tentative times are not shortest ones
                    time[v] = np.inf
                    pred[v] = NO_PRED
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
