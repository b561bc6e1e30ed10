"""The compiled Dijkstra of the fleet router (evsumo/travel/shortest_path.py) against scipy's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse import random as sparse_random
from scipy.sparse.csgraph import dijkstra

from evsumo.travel.shortest_path import NO_PRED, path_lengths, search


@pytest.fixture(scope="module")
def graph():
    """A random directed graph of 400 nodes with random positive weights (no exact ties)."""
    rng = np.random.default_rng(3)
    g = sparse_random(400, 400, density=0.01, format="csr", random_state=rng)
    g.data = rng.uniform(1.0, 50.0, g.nnz)
    return g


def _search(g, root, targets=(), every=True):
    return search(g.indptr, g.indices, g.data, root, np.asarray(targets, np.int64), every)


def test_a_complete_search_is_scipys(graph):
    for root in range(0, 400, 7):
        time, pred, reach = _search(graph, root)
        their_time, their_pred = dijkstra(graph, indices=root, return_predecessors=True)
        assert reach == np.inf
        np.testing.assert_array_equal(time, their_time)  # same float64 sums, bit for bit
        np.testing.assert_array_equal(pred, their_pred)


def test_a_search_stops_once_its_targets_are_settled(graph):
    rng = np.random.default_rng(5)
    for root in range(0, 400, 11):
        full, full_pred = dijkstra(graph, indices=root, return_predecessors=True)
        targets = rng.choice(np.flatnonzero(np.isfinite(full)), 3)
        time, pred, reach = _search(graph, root, targets)
        settled = np.isfinite(time)
        assert settled[targets].all()
        assert reach == full[targets].max()  # it stopped at the farthest target ...
        assert (full[~settled] >= reach).all()  # ... and settled nothing farther
        np.testing.assert_array_equal(time[settled], full[settled])
        np.testing.assert_array_equal(pred[settled], full_pred[settled])
        assert (pred[~settled] == NO_PRED).all()
        one, _, one_reach = _search(graph, root, targets, every=False)
        assert one_reach == full[targets].min() and np.isfinite(one[targets]).sum() >= 1


def test_an_unreachable_target_makes_the_search_complete(graph):
    full = dijkstra(graph, indices=0)
    unreachable = np.flatnonzero(~np.isfinite(full))
    assert unreachable.size  # a sparse random graph has nodes node 0 cannot reach
    time, _, reach = _search(graph, 0, [unreachable[0]])
    assert reach == np.inf
    np.testing.assert_array_equal(time, full)


def test_ties_go_to_the_lowest_node_settled_first():
    # 0 -> 1 and 0 -> 2 cost 1, both reach 3 at cost 2: node 3's predecessor is node 1
    rows, cols, w = [0, 0, 1, 2], [1, 2, 3, 3], [1.0, 1.0, 1.0, 1.0]
    g = csr_matrix((w, (rows, cols)), shape=(4, 4))
    time, pred, _ = _search(g, 0)
    assert time.tolist() == [0.0, 1.0, 1.0, 2.0]
    assert pred.tolist() == [NO_PRED, 0, 0, 1]
    time, pred, reach = _search(g, 0, [0])  # the root itself: settled at once
    assert reach == 0.0 and np.isfinite(time).sum() == 1


def _walk(pred, length, forward, root, node):
    """The path length by a plain walk to the root (the order path_lengths sums in)."""
    chain = []
    while node != root:
        if pred[node] == NO_PRED:
            return np.inf
        chain.append(node)
        node = pred[node]
    total = 0.0
    for v in reversed(chain):
        total += length[v] if forward else length[pred[v]]
    return total


def test_path_lengths_sum_along_the_tree(graph):
    length = np.random.default_rng(9).uniform(5.0, 300.0, graph.shape[0])
    back = graph.T.tocsr()
    for g, forward in ((graph, True), (back, False)):
        for root in (0, 17, 230):
            _, pred, _ = _search(g, root, [5, 77, 301])  # stopped early: some unsettled
            known = np.full(len(pred), np.nan)
            nodes = np.arange(len(pred), dtype=np.int64)
            out = np.empty(len(nodes))
            path_lengths(pred, length, forward, root, nodes, known, out)
            expected = [_walk(pred, length, forward, root, v) for v in nodes]
            np.testing.assert_array_equal(out, expected)
            assert out[root] == 0.0 and np.isinf(out[(pred == NO_PRED) & (nodes != root)]).all()
            again = np.empty(3)  # a second call answers from what the first kept
            path_lengths(pred, length, forward, root, nodes[:3], known, again)
            np.testing.assert_array_equal(again, out[:3])
