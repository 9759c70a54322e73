"""One streaming pass over the LiDAR: every frame reduced and routed to its segments (III-C).

The LiDAR of a bag is read once, in time order (the conductor hands the frames over). A frame
belongs to every segment whose pass covers its stamp, from ``frame_lead_s`` before the pass
start on, since the sensor looks ahead. Points above the sensor and beyond the road's width
are dropped on the way (paper III-C steps 2-3). A segment is written to the workspace as soon
as its last pass has ended, and the buffer of a pass that is not its segment's last goes to a
spill file, so memory does not grow with the drive. The files are written by a thread of
their own, in turn, while the stream goes on; ``on_written`` hears of each segment written
(from that thread), so its extraction can start while the stream goes on.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.config import SegmentationConfig
from lidar2xodr.files import fsync_file
from lidar2xodr.model import IntArray, LidarFrame, Pass, PoseSeries, Segment, SegmentData, Transform
from lidar2xodr.segmentation.reduce import height_mask, lateral_mask
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace, read_npz, write_npz

#: ``progress(done_s, total_s)`` of one bag's LiDAR.
BagProgress = Callable[[float, float], None]
#: ``on_written(workspace location, segment id)``: a segment's data is in the workspace.
SegmentWritten = Callable[[str, str], None]

#: segments (or spilled passes) handed to the writer thread and not yet written, at most:
#: beyond, the stream waits for the oldest (memory stays bounded when the disk is slow)
_PENDING_WRITES = 4


@dataclass(frozen=True, slots=True)
class _Window:
    """Frames with ``start_ns <= stamp < end_ns`` of one bag belong to ``segment``'s pass."""

    start_ns: int
    end_ns: int
    segment: Segment
    one_pass: Pass


@dataclass(slots=True)
class _Buffer:
    """Reduced points gathered for one segment until its last pass has ended."""

    extrinsic: Transform
    remaining_passes: int
    xyz: list[NDArray[np.float32]] = field(default_factory=list)
    intensity: list[NDArray[np.float32]] = field(default_factory=list)
    time_ns: list[IntArray] = field(default_factory=list)
    pass_index: list[IntArray] = field(default_factory=list)
    spilled: list[Path] = field(default_factory=list)
    frames: int = 0


class SegmentRouter:
    """Routes reduced LiDAR frames to segment buffers and writes each finished segment.

    ``poses`` and ``extrinsics`` are per bag name (map-frame poses, base_link -> sensor);
    ``on_written`` is called with each segment once its data is written.
    """

    def __init__(
        self,
        store: Workspace,
        segments: Sequence[Segment],
        *,
        poses: Mapping[str, PoseSeries],
        extrinsics: Mapping[str, Transform],
        params: SegmentationConfig,
        on_written: SegmentWritten | None = None,
    ) -> None:
        self._store = store
        self._on_written = on_written
        self._poses = poses
        self._params = params
        lead_ns = int(params.frame_lead_s * 1e9)
        self._windows: dict[str, list[_Window]] = {}
        for segment in segments:
            for p in segment.passes:
                window = _Window(p.start_ns - lead_ns, p.end_ns, segment, p)
                self._windows.setdefault(p.bag, []).append(window)
        for windows in self._windows.values():
            windows.sort(key=lambda w: (w.start_ns, w.segment.id))
        self._buffers = {
            s.id: _Buffer(extrinsics[s.passes[0].bag], len(s.passes)) for s in segments
        }
        self._segments = {s.id: s for s in segments}
        self._records: list[SegmentRecord] = []
        # segment files are written by a thread of their own, in turn (joining a segment's
        # frames, its CRC and the copy to the page cache release the GIL: 0.5 s of a 4 km
        # Horizon drive off the stream), and reach the disk on another (fsync waits for the
        # disk, 0.2-0.3 s of a 4 km build); finish waits for both
        self._writing = ThreadPoolExecutor(1, thread_name_prefix="lidar2xodr-write")
        self._writes: list[Future[None]] = []
        self._flushing = ThreadPoolExecutor(1, thread_name_prefix="lidar2xodr-fsync")
        self._flushed: list[Future[None]] = []
        self._spill_dir: Path | None = None

    def needs(self, bag: str) -> bool:
        """Whether any pass of any segment lies in the bag (else its LiDAR need not be read)."""
        return bool(self._windows.get(bag))

    def stream(
        self,
        bag: str,
        frames: Iterable[LidarFrame],
        extrinsic: Transform,
        progress: BagProgress | None = None,
    ) -> None:
        """Route every frame of ``bag`` (in time order) to the segments whose pass covers it."""
        windows = self._windows.get(bag, [])
        if not windows:
            return
        first_ns, last_ns = windows[0].start_ns, max(w.end_ns for w in windows)
        active: list[_Window] = []
        upcoming = iter(windows)
        pending = next(upcoming, None)
        for frame in frames:
            stamp = frame.stamp_ns
            while pending is not None and pending.start_ns <= stamp:
                active.append(pending)
                pending = next(upcoming, None)
            for window in [w for w in active if w.end_ns <= stamp]:
                active.remove(window)
                self._close(window)
            if active:
                self._route(frame, active, extrinsic)
            if progress is not None:
                done_s = (min(stamp, last_ns) - first_ns) / 1e9
                progress(max(done_s, 0.0), (last_ns - first_ns) / 1e9)
        for window in active:
            self._close(window)
        while pending is not None:
            self._close(pending)
            pending = next(upcoming, None)

    def finish(self) -> None:
        """Write the manifest (time order) once every segment is on disk."""
        for written in self._writes:
            written.result()  # an OSError of the disk ends the segmentation here
        for flushed in self._flushed:
            flushed.result()  # an OSError of the disk ends the segmentation here
        order = {s: i for i, s in enumerate(self._segments)}
        self._records.sort(key=lambda r: order[r.id])
        self._store.update_manifest(self._records)

    def close(self) -> None:
        """Remove the local temporary folder of a workspace behind a URL (finished or
        not); a local workspace's spill files are its own (a resumed run overwrites them)."""
        self._writing.shutdown(wait=True, cancel_futures=True)
        self._flushing.shutdown(wait=True, cancel_futures=True)
        if self._spill_dir is not None and not self._store.is_local:
            shutil.rmtree(self._spill_dir, ignore_errors=True)
            self._spill_dir = None

    def _route(self, frame: LidarFrame, active: Sequence[_Window], extrinsic: Transform) -> None:
        keep_height, y_base = height_mask(
            frame.xyz_sensor_m,
            extrinsic=extrinsic,
            drop_above_sensor_m=self._params.drop_above_sensor_m,
        )
        for window in active:
            keep = keep_height & lateral_mask(
                y_base,
                max_road_width_m=window.segment.max_road_width_m,
                lateral_margin_m=self._params.lateral_margin_m,
            )
            buffer = self._buffers[window.segment.id]
            kept = np.flatnonzero(keep)  # indices, not the mask: 2-3x faster to take rows
            xyz = np.take(frame.xyz_sensor_m, kept, axis=0)  # 4x faster than [kept] on (N, 3)
            if buffer.extrinsic is not extrinsic:
                xyz = to_sensor(xyz, extrinsic, buffer.extrinsic)
            buffer.xyz.append(xyz)
            buffer.intensity.append(np.take(frame.intensity, kept))
            buffer.time_ns.append(np.take(frame.time_ns, kept))
            if len(window.segment.passes) > 1:  # one pass (most segments): no index needed
                index = window.segment.passes.index(window.one_pass)
                buffer.pass_index.append(np.full(kept.shape, index, dtype=np.int64))
            buffer.frames += 1

    def _close(self, window: _Window) -> None:
        """A pass ended: write the segment if it was its last pass, else spill to disk."""
        buffer = self._buffers[window.segment.id]
        buffer.remaining_passes -= 1
        if buffer.remaining_passes > 0:
            self._spill(window.segment.id, buffer)
        else:
            del self._buffers[window.segment.id]
            self._in_turn(self._write, window.segment, buffer)

    def _spill(self, segment_id: str, buffer: _Buffer) -> None:
        path = self._spill_folder() / f".{segment_id}.part{len(buffer.spilled)}.npz"
        done = replace(buffer, spilled=[])  # this pass's frames; the buffer takes the next
        buffer.xyz, buffer.intensity, buffer.time_ns, buffer.pass_index = [], [], [], []
        buffer.spilled.append(path)
        # read again in this run only, by the segment's last write (after it, in turn)
        self._in_turn(lambda: write_npz(path, _concatenated(done), durable=False))

    def _in_turn(self, work: Callable[..., None], *args: Any) -> None:
        """``work(*args)`` on the writer thread, after the writes handed over before it; a
        write that failed is raised here, and the stream waits while too many are pending."""
        pending = []
        for written in self._writes:
            if written.done():
                written.result()
            else:
                pending.append(written)
        while len(pending) >= _PENDING_WRITES:
            pending.pop(0).result()
        self._writes = [*pending, self._writing.submit(work, *args)]

    def _spill_folder(self) -> Path:
        """Where passes wait for the segment's last one: the workspace's segments folder, or
        a local temporary folder for a workspace behind a URL (removed when finished)."""
        if self._spill_dir is None:
            if self._store.is_local:
                self._spill_dir = self._store.path / "segments"
            else:
                self._spill_dir = Path(tempfile.mkdtemp(prefix="lidar2xodr-spill-"))
        return self._spill_dir

    def _write(self, segment: Segment, buffer: _Buffer) -> None:
        arrays = _concatenated(buffer)
        if buffer.spilled:  # a segment of one pass (most) is not copied again
            parts = [*(read_npz(p) for p in buffer.spilled), arrays]
            arrays = {k: np.concatenate([p[k] for p in parts]) for k in arrays}
        poses, pose_pass = self._poses_of(segment)
        several = len(segment.passes) > 1
        data = SegmentData(
            segment,
            poses,
            buffer.extrinsic,
            arrays["xyz_sensor_m"],
            arrays["intensity"],
            arrays["time_ns"],
            arrays["pass_index"] if several else None,
            pose_pass if several else None,
        )
        written = self._store.write_segment_data(data, durable=False)
        self._flushed += [self._flushing.submit(fsync_file, p) for p in written]
        for path in buffer.spilled:
            path.unlink(missing_ok=True)
        self._records.append(
            SegmentRecord(
                segment.id,
                segment.edge.way_id,
                segment.edge.id,
                segment.length_m,
                len(segment.passes),
                buffer.frames,
                int(arrays["time_ns"].size),
            )
        )
        if self._on_written is not None:
            self._on_written(self._store.location, segment.id)

    def _poses_of(self, segment: Segment) -> tuple[PoseSeries, IntArray]:
        """The poses of every pass plus the margins (lead before, margin on both sides),
        and the index of the pass of each."""
        before_ns = int((self._params.frame_lead_s + self._params.pose_margin_s) * 1e9)
        after_ns = int(self._params.pose_margin_s * 1e9)
        pieces = []
        for p in segment.passes:
            poses = self._poses[p.bag]
            lo, hi = np.searchsorted(poses.time_ns, [p.start_ns - before_ns, p.end_ns + after_ns])
            pieces.append((poses, slice(int(lo), int(hi) + 1)))
        owner = [np.full(s.time_ns[i].shape, k, dtype=np.int64) for k, (s, i) in enumerate(pieces)]
        sigma = None
        if all(s.position_sigma_m is not None for s, _ in pieces):
            sigma = np.concatenate([np.asarray(s.position_sigma_m)[i] for s, i in pieces])
        series = PoseSeries(
            np.concatenate([s.time_ns[i] for s, i in pieces]),
            np.concatenate([s.position_m[i] for s, i in pieces]),
            np.concatenate([s.rotation_xyzw[i] for s, i in pieces]),
            sigma,
        )
        return series, np.concatenate(owner)


def _concatenated(buffer: _Buffer) -> dict[str, NDArray[Any]]:
    return {
        "xyz_sensor_m": np.concatenate(buffer.xyz or [np.zeros((0, 3), np.float32)]),
        "intensity": np.concatenate(buffer.intensity or [np.zeros(0, np.float32)]),
        "time_ns": np.concatenate(buffer.time_ns or [np.zeros(0, np.int64)]),
        "pass_index": np.concatenate(buffer.pass_index or [np.zeros(0, np.int64)]),
    }


def to_sensor(
    xyz: NDArray[np.float32], source: Transform, target: Transform
) -> NDArray[np.float32]:
    """Points of one bag's sensor frame in another bag's sensor frame (same base_link)."""
    if np.array_equal(source.translation_m, target.translation_m) and np.array_equal(
        source.rotation_xyzw, target.rotation_xyzw
    ):
        return xyz
    moved = (target.inverse() @ source).apply(xyz.astype(np.float64))
    return moved.astype(np.float32)
