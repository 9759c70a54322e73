"""Reconciliation across segments: the step between extraction and export (beyond the paper).

The paper processes every segment alone (III-C to III-G) and stitches the results (III-H).
A segment whose lane assignment was a guess, or that disagrees with both neighbours by a
lane, is extracted again with its neighbours' results (their borders vote for the border
index of every stripe that continues theirs). This module decides which segments get that
second pass and who their neighbours are, from the segments' OSM edges and first results
alone (no files: the conductor reads the workspace and hands the values over).

:mod:`.lanes` decides the lane index of every segment of a chain jointly; a segment it
moves gets the second pass too, with the shift.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeGuard

import numpy as np

from lidar2xodr.model import OsmEdge, SegmentResult, SegmentStatus

__all__ = ["all_neighbours", "neighbours_of", "off_by_lane", "second_pass", "usable"]


def neighbours_of(segment_id: str, ids: Sequence[str], edges: Mapping[str, OsmEdge]) -> list[str]:
    """Segments sharing an OSM node with this one (the graph neighbours, in ``ids`` order),
    else the segments before and after it in ``ids`` (time order); see
    :func:`all_neighbours` for every segment at once."""
    return all_neighbours(ids, edges)[segment_id]


def all_neighbours(ids: Sequence[str], edges: Mapping[str, OsmEdge]) -> dict[str, list[str]]:
    """The neighbours of every segment (:func:`neighbours_of`), through the segments at each
    OSM node: linear in the segments (a scan of all segments per segment took 0.3 s for the
    932 segments of 100 km, quadratic in the drive)."""
    position = {segment_id: k for k, segment_id in enumerate(ids)}
    at_node: dict[int, list[str]] = {}
    for segment_id in ids:
        for node in {edges[segment_id].from_node, edges[segment_id].to_node}:
            at_node.setdefault(node, []).append(segment_id)
    out: dict[str, list[str]] = {}
    for k, segment_id in enumerate(ids):
        ends = {edges[segment_id].from_node, edges[segment_id].to_node}
        linked = {other for node in ends for other in at_node[node] if other != segment_id}
        out[segment_id] = (
            sorted(linked, key=position.__getitem__)
            if linked
            else [ids[i] for i in (k - 1, k + 1) if 0 <= i < len(ids)]
        )
    return out


def usable(result: SegmentResult | None) -> TypeGuard[SegmentResult]:
    """A stored result that did not fail (a neighbour's borders can vote)."""
    return result is not None and result.status is not SegmentStatus.FAILED


def second_pass(
    statuses: Mapping[str, SegmentStatus],
    edges: Mapping[str, OsmEdge],
    results: Mapping[str, SegmentResult | None],
    *,
    min_offset_m: float,
) -> list[str]:
    """Segments to extract again with their neighbours, in the order of ``statuses`` (time
    order): failed ones, done ones whose lane assignment was a guess (``ambiguous``), and
    done ones off by ``min_offset_m`` from every neighbour (:func:`off_by_lane`)."""
    around = all_neighbours(list(edges), edges)
    retry = []
    for segment_id, status in statuses.items():
        result = results.get(segment_id)
        if status is SegmentStatus.FAILED:
            retry.append(segment_id)
        elif status is SegmentStatus.DONE and result is not None:
            neighbours = [r for o in around[segment_id] if usable(r := results[o])]
            if int(result.quality.get("ambiguous", 0) or 0) or off_by_lane(
                result, neighbours, min_offset_m=min_offset_m
            ):
                retry.append(segment_id)
    return retry


def off_by_lane(
    result: SegmentResult, neighbours: Sequence[SegmentResult], *, min_offset_m: float
) -> bool:
    """True when the segment's reference line misses both neighbours' by ``min_offset_m``.

    Consecutive segments meet at their shared OSM node, so their reference lines join to
    centimetres; a gap of half a lane width or more to both neighbours means this
    segment's stripes were most likely matched to the wrong borders (else both neighbours
    would be wrong). With one neighbour only it is unknown which side is wrong: False.
    """
    if result.reference_m.shape[0] == 0:
        return False
    ends = result.reference_m[[0, -1], :2]
    gaps = [
        float(np.hypot(*(n.reference_m[:, None, :2] - ends[None]).transpose(2, 0, 1)).min())
        for n in neighbours
    ]
    return len(gaps) >= 2 and min(gaps) >= min_offset_m
