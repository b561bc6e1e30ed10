"""The compiled searches of the fleet router (evsumo/travel/shortest_path.py): Dijkstra's against
scipy's, and A* against Dijkstra's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse import random as sparse_random
from scipy.sparse.csgraph import dijkstra

from evsumo.travel.shortest_path import (
    NO_PRED,
    landmark_times,
    path_lengths,
    search,
    search_to,
)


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


def _grid(side, rng, integer):
    """A two-way grid of ``side`` x ``side`` nodes; integer weights make many exact ties."""
    rows, cols = [], []
    for r in range(side):
        for c in range(side):
            v = r * side + c
            for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                if 0 <= r + dr < side and 0 <= c + dc < side:
                    rows.append(v)
                    cols.append((r + dr) * side + c + dc)
    w = rng.integers(1, 4, len(rows)).astype(float) if integer else rng.uniform(1, 9, len(rows))
    return csr_matrix((w, (rows, cols)), shape=(side * side, side * side))


def _landmarks(g, count=4):
    back = g.T.tocsr()
    return landmark_times((g.indptr, g.indices, g.data), (back.indptr, back.indices, back.data),
                          count)


def _astar_is_dijkstra(g, lm, scale, pairs):
    """A*'s time and path to each target are Dijkstra's, bit for bit; returns the share of
    the nodes Dijkstra's settled that A* settled."""
    settled = []
    for root, target in pairs:
        time, pred = search_to(g.indptr, g.indices, g.data, root, target, lm, scale)
        their_time, their_pred, _ = _search(g, root, [target])
        assert time[target] == their_time[target]
        node = target
        while node != NO_PRED and np.isfinite(their_time[target]):
            assert pred[node] == their_pred[node]
            node = pred[node]
        on = np.isfinite(time)
        np.testing.assert_array_equal(time[on], their_time[on])  # what it settled is exact
        settled.append(on.sum() / np.isfinite(their_time).sum())
    return float(np.mean(settled))


@pytest.mark.parametrize("integer", [False, True])
def test_astar_gives_dijkstras_routes_on_a_grid(integer):
    rng = np.random.default_rng(11)
    g = _grid(30, rng, integer)
    pairs = rng.integers(0, 900, (150, 2))
    share = _astar_is_dijkstra(g, _landmarks(g), 1.0, pairs)
    assert share < 0.5  # the bounds direct the search: it settles a fraction of Dijkstra's


def test_astar_stays_exact_on_slower_weights_with_the_landmarks_of_faster_ones():
    rng = np.random.default_rng(12)
    g = _grid(30, rng, integer=True)
    lm = _landmarks(g)  # on the free-flow weights
    slow = g.copy()
    slow.data = g.data * rng.choice([1.0, 1.0, 2.0, 3.5], g.nnz)  # congestion, ties kept
    _astar_is_dijkstra(slow, lm, 1.0, rng.integers(0, 900, (150, 2)))
    fast = g.copy()  # weights faster than the landmarks' only with the bounds scaled down
    fast.data = g.data / 2.0
    _astar_is_dijkstra(fast, lm, 0.5, rng.integers(0, 900, (150, 2)))


def test_astar_on_a_random_graph_and_to_unreachable_targets(graph):
    lm = _landmarks(graph, 3)
    rng = np.random.default_rng(13)
    _astar_is_dijkstra(graph, lm, 1.0, rng.integers(0, 400, (200, 2)))
    full = dijkstra(graph, indices=0)
    target = int(np.flatnonzero(~np.isfinite(full))[0])
    time, pred = search_to(graph.indptr, graph.indices, graph.data, 0, target, lm, 1.0)
    assert np.isinf(time[target]) and pred[target] == NO_PRED


def test_landmark_times_are_exact_times_to_and_from_far_apart_nodes():
    g = _grid(12, np.random.default_rng(14), integer=False)
    lm = _landmarks(g, 4)
    chosen = [int(np.flatnonzero(lm[:, 4 + j] == 0.0)[0]) for j in range(4)]
    assert len(set(chosen)) == 4
    for j, landmark in enumerate(chosen):
        np.testing.assert_array_equal(lm[:, 4 + j], dijkstra(g, indices=landmark))  # from it
        np.testing.assert_array_equal(lm[:, j], dijkstra(g.T.tocsr(), indices=landmark))  # to it
    assert chosen[0] == np.argmax(dijkstra(g, indices=0))  # the farthest from node 0 first
    assert chosen[1] == np.argmax(lm[:, 0] + lm[:, 4])  # then the longest round trip to it
