"""Who a segment's neighbours are (:mod:`lidar2xodr.reconcile`)."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr.model import OsmEdge
from lidar2xodr.reconcile import all_neighbours, neighbours_of


@pytest.mark.parametrize("seed", range(8))
def test_neighbours_share_an_osm_node_else_are_next_in_time(seed: int) -> None:
    """Issue 18: the neighbours of every segment at once, through an index of the OSM nodes:
    the segments sharing a node with it in ``ids`` order (a node shared by three, loops),
    else those before and after it in ``ids``; one segment alone gives the same list."""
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
    ends = {s: {edges[s].from_node, edges[s].to_node} for s in ids}
    together = all_neighbours(ids, edges)
    for k, segment_id in enumerate(ids):
        linked = [o for o in ids if o != segment_id and ends[o] & ends[segment_id]]
        beside = [ids[i] for i in (k - 1, k + 1) if 0 <= i < count]
        assert together[segment_id] == (linked or beside)
        assert neighbours_of(segment_id, ids, edges) == together[segment_id]
