"""The units of work the executors run: one segment's extraction (paper III-C to III-G).

Each task opens the workspace by its location (a folder or an fsspec URL), reads one
segment, runs the extraction step and writes the segment's result; it raises
:class:`~lidar2xodr.errors.SegmentError` when the segment cannot be done (the executor
records it as failed with that reason). Top-level functions, so they pickle to any worker.
"""

from __future__ import annotations

import hashlib
import json
import resource
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

from lidar2xodr.model import SegmentResult, SegmentStatus
from lidar2xodr.pipeline import stages
from lidar2xodr.pipeline.executor import SegmentOutcome
from lidar2xodr.reconcile import all_neighbours, neighbours_of, usable
from lidar2xodr.segmentation.segments import trim_to_part
from lidar2xodr.segmentation.workspace import Workspace


def extract_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """First pass: extract one segment on its own (paper III-C to III-G)."""
    return _extract(workspace_path, segment_id, with_neighbours=False)


def neighbour_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """Second pass (:mod:`lidar2xodr.reconcile`): extract again with the first-pass results
    of the segment's neighbours, whose borders vote for its stripes' border indices, and
    with the lane shift the joint assignment of its chain decided.

    Only first-pass results are read and the result goes beside the segment's first one, so
    the outcome does not depend on which other second-pass tasks have finished (STYLE.md 13).
    """
    return _extract(workspace_path, segment_id, with_neighbours=True)


def _extract(workspace_path: str, segment_id: str, *, with_neighbours: bool) -> SegmentOutcome:
    start_s = time.perf_counter()
    workspace = Workspace.open(workspace_path)
    shifts = workspace.lane_shifts() if with_neighbours else {}
    moved = segment_id in shifts  # its lanes are the chain's decision, not its neighbours'
    neighbours = (
        _neighbour_results(workspace, segment_id, shifts) if with_neighbours and not moved else []
    )
    data = workspace.read_segment_data(segment_id)
    shift = shifts.get(segment_id, 0)
    result = stages.extract(
        data, config=workspace.config, neighbours=neighbours, border_shift=shift
    )
    result = trim_to_part(result, data.segment, workspace.frame)
    workspace.write_result(result, second_pass=with_neighbours)
    outcome = first_pass_outcome(result, time_s=time.perf_counter() - start_s)
    if moved:
        outcome = replace(outcome, flags=(*outcome.flags, shift_flag(shift)))
    return replace(outcome, peak_memory_kb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def shift_flag(shift: int) -> str:
    """The flag of a segment whose lanes the joint assignment of its chain moved."""
    return f"lane index from the joint assignment of its chain (shift {shift:+d})"


def first_pass_outcome(result: SegmentResult, *, time_s: float = 0.0) -> SegmentOutcome:
    """What a task reports for ``result`` (its flag reason, no lane shift)."""
    flags: tuple[str, ...] = (
        (result.reason,) if result.status is SegmentStatus.FLAGGED and result.reason else ()
    )
    return SegmentOutcome(result.status, result.reason, time_s, dict(result.quality), flags)


def second_pass_inputs(workspace: Workspace, segment_ids: Sequence[str]) -> dict[str, str]:
    """Segment id -> digest of what :func:`neighbour_task` reads for it: its first-pass
    result, its lane shift, and its neighbours with their shifts and first-pass results.
    An equal digest gives an equal second-pass result, so a resumed run, or one that added
    a drive elsewhere (issue 16 item 5), keeps it. The segment's own data is not in it: a
    segment segmented again is extracted again, which deletes its second-pass result."""
    if not segment_ids:
        return {}
    ids = workspace.segment_ids()
    edges = {i: workspace.read_segment(i).edge for i in ids}
    shifts = workspace.lane_shifts()
    results: dict[str, str | None] = {}

    def result_of(segment_id: str) -> str | None:
        if segment_id not in results:
            results[segment_id] = workspace.result_digest(segment_id)
        return results[segment_id]

    around = all_neighbours(ids, edges)
    digests = {}
    for segment_id in segment_ids:
        reads = {
            "own": result_of(segment_id),
            "shift": shifts.get(segment_id),
            "neighbours": [
                [other, shifts.get(other), result_of(other)] for other in around[segment_id]
            ],
        }
        text = json.dumps(reads, sort_keys=True)
        digests[segment_id] = hashlib.sha256(text.encode()).hexdigest()
    return digests


def _neighbour_results(
    workspace: Workspace, segment_id: str, shifts: Mapping[str, int]
) -> list[SegmentResult]:
    """The first-pass results of the segment's neighbours, but those the joint assignment
    moves (their first-pass borders would vote for the wrong lane)."""
    ids = workspace.segment_ids()
    edges = {i: workspace.read_segment(i).edge for i in ids}
    return [
        result
        for other in neighbours_of(segment_id, ids, edges)
        if other not in shifts and usable(result := workspace.read_result(other, first_pass=True))
    ]
