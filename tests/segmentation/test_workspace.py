"""Workspace store: exact round trips, atomic files, manifest, errors (III-B)."""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import load_config
from lidar2xodr.errors import WorkspaceError
from lidar2xodr.model import (
    Pass,
    PoseSeries,
    Segment,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Stripe,
    Transform,
)
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace, write_npz
from tests.segmentation import synthetic
from tests.segmentation.synthetic import FRAME


def make_workspace(path: Path) -> Workspace:
    return Workspace.create(
        path, config=load_config(profile="de_motorway"), frame=FRAME, network=synthetic.network()
    )


def make_segment(net_edge_index: int = 0) -> Segment:
    edge = synthetic.network().edges[net_edge_index]
    origin = Transform(
        "map", "segment", np.array([1.0 / 3, -2.5, 301.25]), np.array([0, 0, 0.6, 0.8])
    )
    passes = (Pass("/data/bag 1", 1_700_000_000_123_456_789, 1_700_000_007_000_000_001),)
    return Segment("w1-e0-f", edge, passes, 200.00000000001, origin, 10.0)


def make_data(rng: np.random.Generator) -> SegmentData:
    n = 50
    poses = PoseSeries(
        np.arange(10, dtype=np.int64) * 10**7, rng.normal(size=(10, 3)), rng.normal(size=(10, 4))
    )
    return SegmentData(
        make_segment(),
        poses,
        synthetic.EXTRINSIC,
        rng.normal(size=(n, 3)).astype(np.float32),
        rng.uniform(0, 255, n).astype(np.float32),
        rng.integers(0, 2**62, n),
    )


def make_result() -> SegmentResult:
    stripe = Stripe(np.array([[0.0, 1.0, 2.0], [np.nan, 3.0, 4.0]]), (0, 3), "dashed", 1, 0.15)
    return SegmentResult(
        "w1-e0-f",
        np.linspace(0, 1, 12).reshape(4, 3),
        {0: np.ones((2, 3)), 2: np.zeros((0, 3))},
        np.array([3.75, np.nan]),
        (stripe, Stripe(np.zeros((1, 3)), (), "unknown", None, float("nan"))),
        {"points": 12, "residual_m": 0.1 + 0.2, "threshold": "0.25"},
        SegmentStatus.FLAGGED,
        "lateral offset 0.3 m",
    )


def test_create_then_open_restores_config_frame_and_network(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path / "ws")
    again = Workspace.open(tmp_path / "ws")
    assert again.config == ws.config
    assert again.frame == FRAME
    assert again.network == synthetic.network()
    assert (tmp_path / "ws" / "config.toml").read_text().startswith("[profile]")
    assert again.segment_ids() == []
    assert not again.segmented
    ws.mark_segmented()
    assert Workspace.open(tmp_path / "ws").segmented


def test_segment_data_round_trip_is_exact(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path)
    data = make_data(np.random.default_rng(0))
    ws.write_segment_data(data)
    back = ws.read_segment_data("w1-e0-f")
    assert back.segment.edge == data.segment.edge
    assert back.segment.passes == data.segment.passes
    assert back.segment.length_m == data.segment.length_m
    assert back.segment.max_road_width_m == data.segment.max_road_width_m
    for a, b in [
        (back.segment.origin.translation_m, data.segment.origin.translation_m),
        (back.poses.time_ns, data.poses.time_ns),
        (back.poses.position_m, data.poses.position_m),
        (back.poses.rotation_xyzw, data.poses.rotation_xyzw),
        (back.extrinsic.translation_m, data.extrinsic.translation_m),
        (back.xyz_sensor_m, data.xyz_sensor_m),
        (back.intensity, data.intensity),
        (back.time_ns, data.time_ns),
    ]:
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert (back.extrinsic.parent, back.extrinsic.child) == ("base_link", "livox_frame")
    assert ws.read_segment("w1-e0-f").origin.parent == "map"


def test_result_round_trip_is_exact_and_missing_is_none(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path)
    assert ws.read_result("w1-e0-f") is None
    result = make_result()
    ws.write_result(result)
    back = ws.read_result("w1-e0-f")
    assert back is not None
    assert (back.segment_id, back.status, back.reason) == (
        result.segment_id,
        result.status,
        result.reason,
    )
    assert dict(back.quality) == dict(result.quality)
    assert isinstance(back.quality["points"], int)
    np.testing.assert_array_equal(back.reference_m, result.reference_m)
    np.testing.assert_array_equal(back.lane_widths_m, result.lane_widths_m)
    assert sorted(back.borders_m) == [0, 2]
    np.testing.assert_array_equal(back.borders_m[2], result.borders_m[2])
    for a, b in zip(back.stripes, result.stripes, strict=True):
        np.testing.assert_array_equal(a.centres_m, b.centres_m)
        assert (a.marking_ids, a.kind, a.border_index) == (b.marking_ids, b.kind, b.border_index)
        np.testing.assert_equal(a.width_m, b.width_m)
    ws.delete_result("w1-e0-f")
    assert ws.read_result("w1-e0-f") is None


def test_a_second_pass_result_goes_beside_the_first_and_is_read_as_the_latest(
    tmp_path: Path,
) -> None:
    from dataclasses import replace

    ws = make_workspace(tmp_path)
    first = make_result()
    second = replace(first, reason="second pass", status=SegmentStatus.DONE)
    ws.write_result(first)
    ws.write_result(second, second_pass=True)
    latest, kept = ws.read_result("w1-e0-f"), ws.read_result("w1-e0-f", first_pass=True)
    assert latest is not None and kept is not None
    assert (latest.reason, kept.reason) == ("second pass", first.reason)
    ws.delete_result("w1-e0-f", second_pass_only=True)  # a failed second pass
    assert (again := ws.read_result("w1-e0-f")) is not None and again.reason == first.reason
    ws.write_result(second, second_pass=True)
    ws.write_result(replace(first, reason="redone"))  # a new first pass replaces both
    assert (newest := ws.read_result("w1-e0-f")) is not None and newest.reason == "redone"
    ws.delete_result("w1-e0-f")
    assert ws.read_result("w1-e0-f") is None
    assert not list((tmp_path / "results").iterdir())


def test_manifest_updates_in_place_and_leaves_no_temporary_files(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path)
    a = SegmentRecord("a", 1, "1:0:f", 200.0, 1, 10, 1000)
    b = SegmentRecord("b", 1, "1:1:f", 200.0, 2, 20, 2000, flags=("x",))
    ws.update_manifest([a, b])
    ws.set_status("a", SegmentStatus.FAILED, "no markings", time_s=1.5)
    manifest = Workspace.open(tmp_path).manifest()
    assert list(manifest) == ["a", "b"]
    assert manifest["a"].status is SegmentStatus.FAILED
    assert manifest["a"].reason == "no markings"
    assert manifest["a"].time_s == 1.5
    assert manifest["b"] == b
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


def test_npz_files_are_byte_reproducible(tmp_path: Path) -> None:
    arrays = {"a": np.arange(5), "b": np.eye(3, dtype=np.float32)}
    write_npz(tmp_path / "one.npz", arrays)
    write_npz(tmp_path / "two.npz", arrays)
    assert (tmp_path / "one.npz").read_bytes() == (tmp_path / "two.npz").read_bytes()


def test_a_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    write_npz(tmp_path / "x.npz", {"a": np.arange(3)})
    before = (tmp_path / "x.npz").read_bytes()
    with pytest.raises(ValueError, match="Object arrays"):
        write_npz(tmp_path / "x.npz", {"a": np.array([object()])})
    assert (tmp_path / "x.npz").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]


def test_errors_name_the_folder_and_the_segment(tmp_path: Path) -> None:
    with pytest.raises(WorkspaceError, match=re.escape(f"{tmp_path}: not a lidar2xodr workspace")):
        Workspace.open(tmp_path)
    (tmp_path / "workspace.json").write_text('{"format": "other"}')
    with pytest.raises(WorkspaceError, match="not a lidar2xodr workspace \\(format 'other'\\)"):
        Workspace.open(tmp_path)
    ws = make_workspace(tmp_path / "ws")
    with pytest.raises(WorkspaceError, match="already a workspace; use --force"):
        make_workspace(tmp_path / "ws")
    with pytest.raises(WorkspaceError, match="no segment 'nope'"):
        ws.read_segment("nope")
    with pytest.raises(WorkspaceError, match="no segment 'nope' in the manifest"):
        ws.set_status("nope", SegmentStatus.DONE)
    with pytest.raises(WorkspaceError, match=re.escape("invalid segment id '../x'")):
        ws.read_segment("../x")
    ws.write_segment(make_segment())
    with pytest.raises(WorkspaceError, match=re.escape("w1-e0-f.npz: missing")):
        ws.read_segment_data("w1-e0-f")
    write_npz(ws.path / "segments" / "w1-e0-f.npz", {"xyz_sensor_m": np.zeros((1, 3))})
    with pytest.raises(WorkspaceError, match="segment 'w1-e0-f' data incomplete"):
        ws.read_segment_data("w1-e0-f")
    (ws.path / "segments" / "w1-e0-f.npz").write_bytes(b"not a zip")
    with pytest.raises(WorkspaceError, match=re.escape("w1-e0-f.npz: unreadable")):
        ws.read_segment_data("w1-e0-f")
    (ws.path / "segments" / "w1-e0-f.json").write_text('{"id": "w1-e0-f", "edge": {}}')
    with pytest.raises(WorkspaceError, match="segment 'w1-e0-f': malformed JSON"):
        ws.read_segment("w1-e0-f")
    (tmp_path / "ws" / "manifest.json").write_text("{broken")
    with pytest.raises(WorkspaceError, match=re.escape("manifest.json: unreadable")):
        ws.manifest()
    (tmp_path / "ws" / "manifest.json").write_text('{"segments": [{"id": "a"}]}')
    with pytest.raises(WorkspaceError, match=re.escape("manifest.json: malformed")):
        ws.manifest()
    (tmp_path / "ws" / "config.toml").write_text("[segmentation]\nmatch_radius_m = 'x'\n")
    with pytest.raises(WorkspaceError, match=re.escape("config.toml is invalid")):
        Workspace.open(tmp_path / "ws")


def test_overwrite_clears_segments_results_and_manifest(tmp_path: Path) -> None:
    ws = make_workspace(tmp_path)
    ws.write_result(make_result())
    ws.update_manifest([SegmentRecord("a", 1, "1:0:f", 1.0, 1, 1, 1)])
    (tmp_path / "notes.txt").write_text("mine")
    fresh = Workspace.create(
        tmp_path, config=ws.config, frame=FRAME, network=synthetic.network(), overwrite=True
    )
    assert fresh.segment_ids() == []
    assert fresh.read_result("w1-e0-f") is None
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_overwrite_deletes_the_old_folders_beside_the_run(tmp_path: Path) -> None:
    """Issue 18: the old segments are moved aside at once and deleted by a thread; a folder
    a killed run left aside goes with the next overwrite."""
    ws = make_workspace(tmp_path)
    ws.write_result(make_result())
    left = tmp_path / ".results.removed-killed"
    (left / "sub").mkdir(parents=True)
    (left / "sub" / "old.npz").write_bytes(b"x")
    Workspace.create(
        tmp_path, config=ws.config, frame=FRAME, network=synthetic.network(), overwrite=True
    )
    assert (tmp_path / "segments").is_dir() and not any((tmp_path / "results").iterdir())
    for thread in threading.enumerate():
        if thread.name.startswith("remove "):
            thread.join()
    assert not list(tmp_path.glob(".*.removed-*"))
