"""Whole-drive consistency (issue 14): a segment placed a lane off is put back by its chain."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from lidar2xodr.config import load_config
from lidar2xodr.model import SegmentResult
from lidar2xodr.pipeline import _reconcile, build, export_workspace, stages
from lidar2xodr.pipeline.executor import run_segments
from lidar2xodr.pipeline.tasks import neighbour_task
from lidar2xodr.reconcile import neighbours_of
from lidar2xodr.segmentation.workspace import Workspace
from lidar2xodr.simulation.simulate import simulate


@pytest.mark.slow
def test_a_segment_whose_stripes_were_matched_a_lane_off_is_put_back(tmp_path: Path) -> None:
    """The first pass of one segment is replaced by its extraction a lane off (what worn
    dashes and traffic can make a segment decide); the joint assignment finds it from its
    chain and the second pass gives back the very map of the clean build."""
    sim = tmp_path / "sim"
    simulate("worn_busy", sim, length_km=0.6, seed=23)
    clean = tmp_path / "clean.xodr"
    build([sim / "drive"], sim / "map.osm", clean, workspace=tmp_path / "ws", config=load_config(),
          jobs=1)  # fmt: skip
    shutil.copytree(tmp_path / "ws", tmp_path / "ws2")
    ws = Workspace.open(tmp_path / "ws2")
    ids = ws.segment_ids()
    edges = {i: ws.read_segment(i).edge for i in ids}
    # a segment in the middle of the chain whose stripes allow a placement a lane off
    candidates = [
        (s, int(key.removeprefix("lane_shift_cost_")))
        for s in ids[1:-1]
        if len(neighbours_of(s, ids, edges)) >= 2
        for key in (ws.read_result(s) or _none()).quality
        if key.startswith("lane_shift_cost_")
    ]
    assert candidates, "the drive has no segment with a possible lane shift"
    wrong_id, shift = candidates[0]
    wrong = stages.extract(ws.read_segment_data(wrong_id), config=ws.config, border_shift=shift)
    assert wrong.quality["border_shift"] == shift and not wrong.quality["ambiguous"]
    ws.write_result(wrong)  # its first pass, a lane off

    retry = _reconcile(ws)
    assert wrong_id in retry
    assert ws.lane_shifts() == {wrong_id: 0}  # back to its own best assignment
    run_segments(ws, neighbour_task, retry, jobs=1, force=True, second_pass=True)
    repaired = tmp_path / "repaired.xodr"
    export_workspace(ws, repaired)
    assert repaired.read_bytes() == clean.read_bytes()
    record = ws.manifest()[wrong_id]
    assert any("joint assignment" in f for f in record.flags)


def _none() -> SegmentResult:
    raise AssertionError("a finished segment without a result")
