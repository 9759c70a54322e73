"""Who a segment's neighbours are (:mod:`lidar2xodr.reconcile`)."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr.model import OsmEdge
from lidar2xodr.reconcile import all_neighbours, neighbours_of


@pytest.mark.parametrize("seed", range(8))
def test_all_neighbours_equal_one_segment_at_a_time(seed: int) -> None:
    """Issue 18: the neighbours of every segment through an index of the OSM nodes, the
    same lists in the same order as :func:`neighbours_of` scanning all segments (shared
    nodes, a node shared by three, loops, segments with no neighbour on the graph)."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(1, 40))
    nodes = rng.integers(0, count, size=(count, 2))  # few nodes: many shared, some loops
    edges = {
        f"s{k}": OsmEdge(
            1, k, True, int(a), int(b), 0.0, 0.0, 0.0, 0.0, "motorway", 3, True, False, "DE"
        )
        for k, (a, b) in enumerate(nodes)
    }
    ids = [f"s{k}" for k in rng.permutation(count)]
    together = all_neighbours(ids, edges)
    assert together == {s: neighbours_of(s, ids, edges) for s in ids}
