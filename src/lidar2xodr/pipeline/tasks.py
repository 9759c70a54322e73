"""The units of work the executors run: one segment's extraction (paper III-C to III-G).

Each task opens the workspace by its location (a folder or an fsspec URL), reads one
segment, runs the extraction step and writes the segment's result; it raises
:class:`~lidar2xodr.errors.SegmentError` when the segment cannot be done (the executor
records it as failed with that reason). Top-level functions, so they pickle to any worker.
"""

from __future__ import annotations

import time

from lidar2xodr.model import SegmentResult, SegmentStatus
from lidar2xodr.pipeline import stages
from lidar2xodr.pipeline.executor import SegmentOutcome
from lidar2xodr.reconcile import neighbours_of, usable
from lidar2xodr.segmentation.workspace import Workspace


def extract_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """First pass: extract one segment on its own (paper III-C to III-G)."""
    return _extract(workspace_path, segment_id, with_neighbours=False)


def neighbour_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """Second pass (:mod:`lidar2xodr.reconcile`): extract again with the first-pass results
    of the segment's neighbours, whose borders vote for its stripes' border indices.

    Only first-pass results are read and the result goes beside the segment's first one, so
    the outcome does not depend on which other second-pass tasks have finished (STYLE.md 13).
    """
    return _extract(workspace_path, segment_id, with_neighbours=True)


def _extract(workspace_path: str, segment_id: str, *, with_neighbours: bool) -> SegmentOutcome:
    start_s = time.perf_counter()
    workspace = Workspace.open(workspace_path)
    neighbours = _neighbour_results(workspace, segment_id) if with_neighbours else []
    data = workspace.read_segment_data(segment_id)
    result = stages.extract(data, config=workspace.config, neighbours=neighbours)
    workspace.write_result(result, second_pass=with_neighbours)
    flags = (result.reason,) if result.status is SegmentStatus.FLAGGED and result.reason else ()
    return SegmentOutcome(
        result.status, result.reason, time.perf_counter() - start_s, dict(result.quality), flags
    )


def _neighbour_results(workspace: Workspace, segment_id: str) -> list[SegmentResult]:
    ids = workspace.segment_ids()
    edges = {i: workspace.read_segment(i).edge for i in ids}
    return [
        result
        for other in neighbours_of(segment_id, ids, edges)
        if usable(result := workspace.read_result(other, first_pass=True))
    ]
