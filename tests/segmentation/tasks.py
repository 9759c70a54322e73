"""Trivial, picklable units of work for the executor tests (importable by workers)."""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import numpy as np

from lidar2xodr.errors import SegmentError
from lidar2xodr.model import SegmentResult, SegmentStatus
from lidar2xodr.pipeline.executor import SegmentOutcome
from lidar2xodr.segmentation.workspace import Workspace


def ok_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """A deterministic 'result': the poses of the segment as reference line."""
    workspace = Workspace.open(workspace_path)
    data = workspace.read_segment_data(segment_id)
    quality = {"points": int(data.time_ns.size), "stripes": len(segment_id) % 3}
    workspace.write_result(
        SegmentResult(
            segment_id,
            data.poses.position_m,
            {0: data.poses.position_m[:2]},
            np.array([3.75]),
            (),
            quality,
        )
    )
    return SegmentOutcome(SegmentStatus.DONE, "", 0.01, quality)


def mixed_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """ok_task, except the exit ramp has no markings and one edge has a bug."""
    if segment_id.startswith("w5-e1"):
        raise SegmentError(f"{segment_id}: no marking cluster at 25 % or 20 %")
    if segment_id.startswith("w1-e1"):
        raise ZeroDivisionError("division by zero")
    return ok_task(workspace_path, segment_id)


def first_only_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """ok_task on the first segment of the drive; every other one has no markings."""
    if segment_id != "w1-e0-f":
        raise SegmentError(f"{segment_id}: no marking cluster at 25 % or 20 %")
    return ok_task(workspace_path, segment_id)


def counted_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """ok_task that leaves a file per run in ``runs/`` of the (local) workspace."""
    runs = Path(workspace_path) / "runs"
    runs.mkdir(exist_ok=True)
    (runs / f"{segment_id}.{uuid.uuid4().hex}").touch()
    return ok_task(workspace_path, segment_id)


def slow_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """counted_task after half a second."""
    time.sleep(0.5)
    return counted_task(workspace_path, segment_id)
