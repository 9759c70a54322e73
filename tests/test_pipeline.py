"""segment_drive on a small written bag, and run_segments on all three executors."""

from __future__ import annotations

import json
import re
import resource
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import Config, load_config
from lidar2xodr.errors import ExportError, InputError, SegmentError, WorkspaceError
from lidar2xodr.model import SegmentResult, SegmentStatus, Trajectory
from lidar2xodr.pipeline import _reconcile, export_workspace, segment_drive
from lidar2xodr.pipeline.executor import (
    SegmentOutcome,
    executor_session,
    make_executor,
    run_segments,
)
from lidar2xodr.pipeline.stats import run_stats
from lidar2xodr.pipeline.tasks import extract_task
from lidar2xodr.reconcile import neighbours_of, off_by_lane
from lidar2xodr.segmentation.reduce import height_mask
from lidar2xodr.segmentation.workspace import Workspace
from tests.segmentation import synthetic
from tests.segmentation.tasks import (
    counted_task,
    first_only_task,
    mixed_task,
    ok_task,
    slow_task,
)

EXIT_PATH = [(0.05, 0.0), (600.0, 0.0), (800.0, -30.0), (1000.0, -80.0)]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("drive")
    poses, _ = synthetic.drive(EXIT_PATH, speed_mps=40.0, noise_m=0.2, seed=4)
    bag = synthetic.write_bag(root / "drive", poses, points_per_frame=200)
    return bag, synthetic.write_map(root / "map.osm")


@pytest.fixture(scope="module")
def built(inputs: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag, osm = inputs
    path = tmp_path_factory.mktemp("built") / "ws"
    segment_drive([bag], osm, path, config=load_config(profile="de_motorway"))
    return path


def copy_of(built: Path, tmp_path: Path, name: str = "ws") -> Workspace:
    shutil.copytree(built, tmp_path / name)
    return Workspace.open(tmp_path / name)


def test_segment_drive_writes_reduced_segments_in_time_order(built: Path) -> None:
    ws = Workspace.open(built)
    ids = ws.segment_ids()
    assert ids[:3] == ["w1-e0-f", "w1-e1-f", "w1-e2-f"]
    assert ids[-2:] == ["w5-e0-f", "w5-e1-f"]
    manifest = ws.manifest()
    assert all(r.status is SegmentStatus.PENDING for r in manifest.values())
    params = ws.config.segmentation
    lead_ns = int(1e9 * params.frame_lead_s)
    bag_start_ns = ws.read_segment(ids[0]).passes[0].start_ns
    for segment_id in ids:
        data = ws.read_segment_data(segment_id)
        record = manifest[segment_id]
        assert record.points == data.time_ns.size > 0
        assert record.frames > 0
        keep, y_base = height_mask(
            data.xyz_sensor_m, extrinsic=data.extrinsic, drop_above_sensor_m=0.0
        )
        assert keep.all()  # nothing above the sensor survived
        assert np.abs(y_base).max() <= data.segment.max_road_width_m + params.lateral_margin_m
        p = data.segment.passes[0]
        assert data.poses.time_ns[0] <= max(p.start_ns - lead_ns, bag_start_ns)
        assert data.poses.time_ns[-1] >= p.end_ns
        assert data.time_ns.min() >= p.start_ns - lead_ns
    ramp = ws.read_segment("w5-e0-f")
    assert ramp.max_road_width_m == pytest.approx(3.5)  # one link lane, no shoulder tag
    assert not list((built / "segments").glob(".*"))  # no spill or temporary file left


def test_unchanged_inputs_reuse_the_workspace_changed_ones_need_force(
    inputs: tuple[Path, Path], built: Path, tmp_path: Path
) -> None:
    bag, osm = inputs
    ws = copy_of(built, tmp_path)
    config = load_config(profile="de_motorway")
    stamp = (ws.path / "manifest.json").stat().st_mtime_ns
    again = segment_drive([bag], osm, ws.path, config=config)
    assert (again.path / "manifest.json").stat().st_mtime_ns == stamp
    other = Config(
        profile=config.profile,
        segmentation=config.segmentation.model_copy(update={"lateral_margin_m": 0.0}),
    )
    with pytest.raises(WorkspaceError, match="built from other inputs; use --force"):
        segment_drive([bag], osm, ws.path, config=other)
    rebuilt = segment_drive([bag], osm, ws.path, config=other, force=True)
    assert rebuilt.config.segmentation.lateral_margin_m == 0.0
    assert rebuilt.segment_ids() == ws.segment_ids()


@pytest.mark.parametrize("gap_h", [2.0, 10.0])
def test_two_bags_share_one_segment_per_edge_in_the_first_bags_sensor_frame(
    tmp_path: Path, gap_h: float
) -> None:
    """Issue 16: 2 h apart (one observation) or 10 h (two), every pass of an edge is in its
    one segment; each point and pose carries the index of its pass."""
    path = [(10.0, 0.0), (380.0, 0.0)]
    first, _ = synthetic.drive(path, speed_mps=40.0)
    start_ns = int(first.time_ns[0] + gap_h * 3600e9)
    second, _ = synthetic.drive(path, speed_mps=40.0, start_ns=start_ns)
    higher = replace(synthetic.EXTRINSIC, translation_m=np.array([1.5, 0.0, 1.9]))
    bags = [
        synthetic.write_bag(tmp_path / "b", second, points_per_frame=40, extrinsic=higher),
        synthetic.write_bag(tmp_path / "a", first, points_per_frame=40),
    ]
    osm = synthetic.write_map(tmp_path / "map.osm")
    ws = segment_drive(bags, osm, tmp_path / "ws", config=load_config(profile="de_motorway"))
    assert ws.segment_ids() == ["w1-e0-f", "w1-e1-f"]
    data = ws.read_segment_data("w1-e0-f")
    assert [p.bag for p in data.segment.passes] == [str(bags[1]), str(bags[0])]
    later = data.time_ns >= start_ns - 10**9
    assert later.any() and (~later).any()
    assert data.point_pass is not None and data.pose_pass is not None
    np.testing.assert_array_equal(data.point_pass, later.astype(np.int64))
    np.testing.assert_array_equal(data.pose_pass, (data.poses.time_ns >= start_ns - 10**9) * 1)
    # ground is 1.8 m below each sensor; bag b's sensor sits 0.1 m higher
    np.testing.assert_allclose(data.xyz_sensor_m[~later, 2], -1.8, atol=1e-5)
    np.testing.assert_allclose(data.xyz_sensor_m[later, 2], -1.7, atol=1e-5)
    assert ws.manifest()["w1-e0-f"].passes == 2
    assert not list((ws.path / "segments").glob(".*"))


def test_every_segment_file_is_on_disk_before_the_manifest_names_it(
    inputs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The segment files are flushed to the disk on a thread beside the stream (issue 18);
    the manifest is written only once each of them is, and a flush that fails (a disk
    error) fails the segmentation before the manifest names the segment."""
    import os

    from lidar2xodr.segmentation import router

    bag, osm = inputs
    synced: list[str] = []
    manifests: list[set[str]] = []
    real_fsync, real_update = router.fsync_file, Workspace.update_manifest

    def fsync(path: Path) -> None:
        time.sleep(0.02)  # a slow disk: the stream is done long before the last flush
        real_fsync(path)
        synced.append(Path(path).name)

    def update(self: Workspace, records: object) -> None:
        manifests.append(set(synced))
        real_update(self, records)  # type: ignore[arg-type]

    monkeypatch.setattr(router, "fsync_file", fsync)
    monkeypatch.setattr(Workspace, "update_manifest", update)
    ws = segment_drive([bag], osm, tmp_path / "ws", config=load_config(profile="de_motorway"))
    files = {f"{s}{ext}" for s in ws.segment_ids() for ext in (".npz", ".json")}
    assert len(manifests) == 1
    assert files <= manifests[0]

    def broken(path: Path) -> None:
        raise OSError(28, os.strerror(28), str(path))

    monkeypatch.setattr(router, "fsync_file", broken)
    manifests.clear()
    with pytest.raises(OSError, match="No space left"):
        segment_drive([bag], osm, tmp_path / "other", config=load_config(profile="de_motorway"))
    assert manifests == []


def test_segments_are_written_beside_the_stream_and_a_failed_write_stops_it(
    inputs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The segment files are written by a thread of their own while the stream goes on
    (issue 18); a write that fails there (a full disk) fails the segmentation, and the
    manifest never names a segment."""
    import os
    import threading

    bag, osm = inputs
    writers: set[str] = set()
    manifests: list[object] = []
    real_write = Workspace.write_segment_data

    def write(self: Workspace, data: object, **kwargs: bool) -> object:
        writers.add(threading.current_thread().name)
        return real_write(self, data, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Workspace, "write_segment_data", write)
    segment_drive([bag], osm, tmp_path / "ws", config=load_config(profile="de_motorway"))
    assert writers and all(name.startswith("lidar2xodr-write") for name in writers)

    def full(self: Workspace, data: object, **kwargs: bool) -> object:
        raise OSError(28, os.strerror(28), "segments")

    def update(self: Workspace, records: object) -> None:
        manifests.append(records)

    monkeypatch.setattr(Workspace, "write_segment_data", full)
    monkeypatch.setattr(Workspace, "update_manifest", update)
    with pytest.raises(OSError, match="No space left"):
        segment_drive([bag], osm, tmp_path / "other", config=load_config(profile="de_motorway"))
    assert manifests == []


def test_input_errors_name_the_problem(
    inputs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bag, osm = inputs
    config = load_config(profile="de_motorway")
    with pytest.raises(InputError, match="no bag given"):
        segment_drive([], osm, tmp_path / "ws", config=config)
    with pytest.raises(InputError, match=re.escape("missing.osm: no such file")):
        segment_drive([bag], tmp_path / "missing.osm", tmp_path / "ws", config=config)
    far = tmp_path / "far.osm"
    far.write_text(osm.read_text().replace('lon="9.', 'lon="11.'))
    with pytest.raises(InputError, match=re.escape(f"{far}: none of its 5 highway ways")):
        segment_drive([bag], far, tmp_path / "ws", config=config)
    near = tmp_path / "near.osm"  # 550 m north: read in (corridor), but no edge within 25 m
    near.write_text(
        osm.read_text().replace('lat="48.', 'lat="48.005').replace('lat="47.', 'lat="48.004')
    )
    with pytest.raises(InputError, match=re.escape(f"no timestep matched an OSM edge of {near}")):
        segment_drive([bag], near, tmp_path / "ws", config=config)
    from lidar2xodr.io.bag import DriveReader

    def no_fix(self: DriveReader, **_: object) -> Trajectory:
        return empty_trajectory

    real = DriveReader([bag])  # an empty trajectory, as when every fix of a bag has status NO_FIX
    empty_trajectory = real.read_trajectory().slice(slice(0, 0))
    real.close()
    monkeypatch.setattr(DriveReader, "read_trajectory", no_fix)
    with pytest.raises(InputError, match=re.escape(f"{bag}: no usable GNSS pose")):
        segment_drive([bag], osm, tmp_path / "ws", config=config)
    with pytest.raises(InputError, match="--jobs must be at least 1, got 0"):
        make_executor(jobs=0)
    with pytest.raises(InputError, match="--dask-workers must be at least 1, got 0"):
        make_executor(dask_workers=0)


def state(ws: Workspace) -> tuple[dict[str, dict[str, object]], dict[str, bytes]]:
    """Manifest without run times, and every result file's bytes."""
    manifest = {k: {**r.to_json(), "time_s": None} for k, r in ws.manifest().items()}
    files = {p.name: p.read_bytes() for p in sorted((ws.path / "results").iterdir())}
    return manifest, files


def test_failures_are_recorded_and_the_run_goes_on(built: Path, tmp_path: Path) -> None:
    ws = copy_of(built, tmp_path)
    outcomes = run_segments(ws, mixed_task, jobs=1)
    manifest = ws.manifest()
    assert set(outcomes) == set(manifest)
    assert manifest["w5-e1-f"].status is SegmentStatus.FAILED
    assert manifest["w5-e1-f"].reason == "w5-e1-f: no marking cluster at 25 % or 20 %"
    assert manifest["w1-e1-f"].reason == "ZeroDivisionError: division by zero"
    done = [k for k, r in manifest.items() if r.status is SegmentStatus.DONE]
    assert len(done) == len(manifest) - 2
    assert ws.read_result("w5-e1-f") is None
    assert ws.read_result(done[0]) is not None
    assert manifest["w1-e0-f"].stripes == len("w1-e0-f") % 3
    # resume: only the failed ones run again; force runs all
    assert set(run_segments(ws, ok_task, jobs=1)) == {"w5-e1-f", "w1-e1-f"}
    assert run_segments(ws, ok_task, jobs=1) == {}
    assert len(run_segments(ws, ok_task, ["w1-e0-f"], jobs=1, force=True)) == 1
    with pytest.raises(WorkspaceError, match="unknown segments: nope"):
        run_segments(ws, ok_task, ["nope"], jobs=1)


def test_a_map_of_too_little_of_the_drive_is_not_written(built: Path, tmp_path: Path) -> None:
    ws = copy_of(built, tmp_path)
    run_segments(ws, first_only_task, jobs=1)
    failed = len(ws.manifest()) - 1
    out = tmp_path / "map.xodr"
    message = (
        rf"^{re.escape(str(out))}: not written, the map would hold \d+ % of the driven "
        r"length \(least export.min_converted_share 50 %\): \d+ of \d+ m converted; no "
        rf"marking cluster at 25 % or 20 % on {failed} of {failed + 1} segments; "
        r"--allow-partial writes it$"
    )
    with pytest.raises(ExportError, match=message):
        export_workspace(ws, out)
    assert not out.exists()
    report = export_workspace(ws, out, allow_partial=True)
    assert report.roads > 0
    assert 0 < report.converted_length_m < report.driven_length_m / 2
    assert report.bridged_length_m > 0  # the failed segments after the first, from OSM
    assert out.is_file()
    # a worker's peak memory counts though the worker is no child of this process
    own_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert run_stats(ws, report, {}).peak_memory_mb >= own_kb / 1024
    assert run_stats(ws, report, {}, workers_peak_memory_kb=2**40).peak_memory_mb == 2**30


class Killed(BaseException):
    """Stands for the process being killed (not an Exception: not recorded as failed)."""


def killer_after(count: int) -> Callable[[str, str], SegmentOutcome]:
    calls = [0]

    def task(workspace_path: str, segment_id: str) -> SegmentOutcome:
        calls[0] += 1
        if calls[0] > count:
            raise Killed
        return ok_task(workspace_path, segment_id)

    return task


def test_killed_and_restarted_run_ends_like_an_uninterrupted_one(
    built: Path, tmp_path: Path
) -> None:
    straight = copy_of(built, tmp_path, "straight")
    run_segments(straight, ok_task, jobs=1)
    killed = copy_of(built, tmp_path, "killed")
    with pytest.raises(Killed):
        run_segments(killed, killer_after(2), jobs=1)
    assert sum(r.status is SegmentStatus.DONE for r in killed.manifest().values()) == 2
    rest = run_segments(killed, ok_task, jobs=1)
    assert len(rest) == len(killed.segment_ids()) - 2
    assert state(killed) == state(straight)


def test_process_pool_and_dask_give_the_same_workspace_as_in_process(
    built: Path, tmp_path: Path
) -> None:
    local = copy_of(built, tmp_path, "local")
    run_segments(local, mixed_task, jobs=1)
    pool = copy_of(built, tmp_path, "pool")
    seen: list[tuple[str, float, float]] = []
    run_segments(pool, mixed_task, jobs=2, progress=lambda *a: seen.append(a))
    assert seen[-1] == ("segments", len(pool.segment_ids()), len(pool.segment_ids()))
    dask = copy_of(built, tmp_path, "dask")
    run_segments(dask, mixed_task, dask_workers=2)
    assert state(pool) == state(local)
    assert state(dask) == state(local)


def runs_of(ws: Workspace) -> list[str]:
    """The segment of every run of :func:`counted_task`, sorted."""
    runs = ws.path / "runs"
    return sorted(p.name.split(".")[0] for p in runs.iterdir()) if runs.exists() else []


def test_a_pool_runs_each_segment_from_the_moment_it_is_written_once(
    inputs: tuple[Path, Path], built: Path, tmp_path: Path
) -> None:
    """Issue 18 item 1: the segmentation hands every segment it writes to the pool, which
    runs it beside the LiDAR stream; the run after takes those outcomes instead of running
    the segments again, and the workspace is the one of an in-process run."""
    bag, osm = inputs
    local = copy_of(built, tmp_path, "local")
    run_segments(local, counted_task, jobs=1)
    written: list[str] = []
    with executor_session(jobs=2) as executor:

        def hand_over(location: str, segment_id: str) -> None:
            written.append(segment_id)
            executor.start(counted_task, location, segment_id)

        config = load_config(profile="de_motorway")
        ws = segment_drive([bag], osm, tmp_path / "early", config=config, on_segment=hand_over)
        deadline = time.monotonic() + 60.0
        while len(runs_of(ws)) < len(written) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert runs_of(ws) == sorted(written)  # all ran before the run below was asked
        outcomes = run_segments(ws, counted_task, executor=executor)
    assert sorted(written) == sorted(ws.segment_ids()) == sorted(outcomes)
    assert runs_of(ws) == sorted(ws.segment_ids())  # once each
    assert state(ws) == state(local)


def test_segments_started_and_never_run_are_cancelled_with_the_session(
    built: Path, tmp_path: Path
) -> None:
    ws = copy_of(built, tmp_path)
    ids = ws.segment_ids() * 4  # more than two workers start before the session ends
    with executor_session(jobs=2) as executor:
        for segment_id in ids:
            executor.start(slow_task, ws.location, segment_id)
        deadline = time.monotonic() + 60.0
        while not runs_of(ws) and time.monotonic() < deadline:  # the workers have begun
            time.sleep(0.05)
    assert 1 <= len(runs_of(ws)) < len(ids)
    make_executor(jobs=1).start(slow_task, ws.location, ids[0])  # in-process: nothing starts
    make_executor(jobs=2).start(slow_task, ws.location, ids[0])  # no session: nothing either
    assert len(runs_of(ws)) < len(ids)


def test_extract_task_runs_extraction_and_writes_the_result(
    built: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from lidar2xodr import extraction

    ws = copy_of(built, tmp_path)

    def fake(
        data: object,
        *,
        profile: object,
        params: object,
        neighbours: object = (),
        border_shift: int = 0,
        merge_window_h: float = 8.0,
    ) -> SegmentResult:
        segment_id = data.segment.id  # type: ignore[attr-defined]
        if segment_id.startswith("w5"):
            raise SegmentError(f"{segment_id}: too few points")
        return SegmentResult(segment_id, np.zeros((2, 3)), {}, np.array([3.75]), (), {"stripes": 3})

    monkeypatch.setattr(extraction, "extract_segment", fake)  # stages imports it per call
    outcome = extract_task(str(ws.path), "w1-e0-f")
    assert outcome.status is SegmentStatus.DONE
    assert 0 < outcome.peak_memory_kb <= resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert outcome.quality == {"stripes": 3}
    assert ws.read_result("w1-e0-f") is not None
    with pytest.raises(SegmentError, match="w5-e0-f: too few points"):
        extract_task(str(ws.path), "w5-e0-f")
    run_segments(ws, extract_task, ["w5-e0-f"], jobs=1)
    record = ws.manifest()["w5-e0-f"]
    assert (record.status, record.reason) == (SegmentStatus.FAILED, "w5-e0-f: too few points")
    assert json.loads((ws.path / "manifest.json").read_text())["format"] == "lidar2xodr-workspace"


def test_a_segment_a_lane_off_both_neighbours_gets_a_second_chance(
    built: Path, tmp_path: Path
) -> None:
    ws = copy_of(built, tmp_path)
    ids = ws.segment_ids()
    edges = {i: ws.read_segment(i).edge for i in ids}
    middle = next(s for s in ids if len(neighbours_of(s, ids, edges)) >= 2)
    line = np.stack([np.arange(-100.0, 1100.0, 0.5), np.zeros(2400), np.zeros(2400)], axis=1)

    def result(segment_id: str, shift_m: float) -> SegmentResult:
        moved = line + np.array([0.0, shift_m, 0.0])
        return SegmentResult(segment_id, moved, {}, np.array([3.75]), (), {})

    neighbours = [result(other, 0.0) for other in neighbours_of(middle, ids, edges)]
    for shift_m, expected in ((0.0, False), (0.3, False), (3.75, True), (-3.75, True)):
        assert off_by_lane(result(middle, shift_m), neighbours, min_offset_m=1.875) is expected
    # with one neighbour only, who is wrong is unknown: no retry
    assert not off_by_lane(result(middle, 3.75), neighbours[:1], min_offset_m=1.875)
    # the build's second pass picks it up from the stored results
    for r in [*neighbours, result(middle, 3.75)]:
        ws.write_result(r)
    records = ws.manifest()
    done = [*(r.segment_id for r in neighbours), middle]
    ws.update_manifest(replace(records[i], status=SegmentStatus.DONE) for i in done)
    assert middle in _reconcile(ws)
    ws.write_result(result(middle, 0.0))
    assert middle not in _reconcile(ws)


def test_a_second_pass_task_sees_its_neighbours_first_pass_results_only(
    built: Path, tmp_path: Path
) -> None:
    """Issue 18 item 6: while the second pass runs, a neighbour's second-pass result may or
    may not be written yet; the task must not depend on which (it reads the first pass)."""
    from lidar2xodr.pipeline.tasks import _neighbour_results

    ws = copy_of(built, tmp_path)
    ids = ws.segment_ids()
    edges = {i: ws.read_segment(i).edge for i in ids}
    middle = next(s for s in ids if len(neighbours_of(s, ids, edges)) >= 2)
    first, later = neighbours_of(middle, ids, edges)[:2]
    line = np.zeros((4, 3))
    for other in (first, later):
        ws.write_result(SegmentResult(other, line, {}, np.array([3.75]), (), {}))
    before = [r.reference_m.copy() for r in _neighbour_results(ws, middle, {})]
    moved = SegmentResult(first, line + 3.75, {}, np.array([3.75]), (), {})
    ws.write_result(moved, second_pass=True)  # the neighbour's second pass finished first
    after = [r.reference_m for r in _neighbour_results(ws, middle, {})]
    assert len(before) == len(after) == 2
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    latest = ws.read_result(first)
    assert latest is not None
    np.testing.assert_array_equal(latest.reference_m, line + 3.75)  # the export takes it


def test_a_second_pass_is_kept_while_its_segment_and_neighbours_are_unchanged(
    built: Path, tmp_path: Path
) -> None:
    """Issue 16 item 5: the digest of what a second pass reads changes with the segment's
    first-pass result, its lane shift and its neighbours', not with other segments."""
    from lidar2xodr.pipeline.tasks import second_pass_inputs

    ws = copy_of(built, tmp_path)
    run_segments(ws, ok_task, jobs=1)
    ids = ws.segment_ids()
    edges = {i: ws.read_segment(i).edge for i in ids}
    middle = next(s for s in ids if len(neighbours_of(s, ids, edges)) >= 2)
    near = neighbours_of(middle, ids, edges)[0]
    far = next(s for s in ids if s != middle and s not in neighbours_of(middle, ids, edges))
    before = second_pass_inputs(ws, [middle])
    assert second_pass_inputs(ws, [middle]) == before

    def changed(segment_id: str) -> None:
        result = ws.read_result(segment_id)
        assert result is not None
        ws.write_result(replace(result, lane_widths_m=result.lane_widths_m + 0.1))

    changed(far)
    assert second_pass_inputs(ws, [middle]) == before
    changed(near)
    after = second_pass_inputs(ws, [middle])
    assert after != before
    ws.write_lane_shifts({middle: 1})
    assert second_pass_inputs(ws, [middle]) not in (before, after)


def test_the_fork_server_the_cli_starts_early_imports_what_the_pools_would() -> None:
    """Issue 18: ``build`` starts the workers' fork server before it imports the pipeline;
    the pool then uses that server, so it must preload what the pool asks for."""
    from lidar2xodr.cli import FORK_SERVER_PRELOAD
    from lidar2xodr.pipeline import WORKER_MODULES, executor

    assert (executor.__name__, *WORKER_MODULES, executor.FREEZE_MODULE) == FORK_SERVER_PRELOAD


def test_workers_are_forked_with_the_servers_imports_frozen() -> None:
    """Issue 18: the fork server freezes what it imported out of the garbage collector
    before it forks a worker (``gc.freeze``), so the worker's collections skip it."""
    import gc
    from concurrent.futures import ProcessPoolExecutor

    from lidar2xodr.pipeline import WORKER_MODULES, executor

    context = executor._workers_context(WORKER_MODULES)
    if context.get_start_method() != "forkserver":
        pytest.skip("no fork server on this platform")
    with ProcessPoolExecutor(1, mp_context=context) as pool:
        assert pool.submit(gc.get_freeze_count).result() > 10_000
