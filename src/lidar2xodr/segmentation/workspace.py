"""The workspace: one folder holding the segments of a drive and their results (paper III-B).

Segments are independent units of work: a worker reads one segment's inputs and writes one
result file; only the parent process writes the manifest, so there are no races.

The folder is a local path or any fsspec URL (``memory://ws``, ``file:///data/ws``,
``s3://bucket/ws`` with s3fs installed ...), so workers on other machines can read their
segment and write their result through a shared store (issue 4). Every read and write goes
through the fsspec filesystem of the location. Writes are atomic where the filesystem allows
it: locally a temporary file in the same folder, then ``os.replace``, so a run killed at any
moment leaves only complete files behind; elsewhere the content goes to a temporary key next
to the file, then ``fs.mv``. Object stores make that last-writer-wins, not a rename; that is
enough because each file has one writer (the parent the manifest, a worker its own result).

Layout::

    DIR/workspace.json        format tag, map frame, input fingerprint
    DIR/config.toml           the resolved config (lidar2xodr.config.dump_config)
    DIR/network.json          the OSM network the segments refer to
    DIR/manifest.json         one SegmentRecord per segment, in time order
    DIR/segments/<id>.json    the Segment (OSM edge and attributes, passes, origin)
    DIR/segments/<id>.npz     its poses, extrinsic and reduced points (SegmentData)
    DIR/results/<id>.json     the SegmentResult (scalars, stripes) ...
    DIR/results/<id>.npz      ... and its arrays
    DIR/results/<id>.second.* the segment's second-pass result, where it has one
    DIR/reconcile.json        lane shifts of the joint assignment (reconcile/lanes.py)
    DIR/second_pass.json      per second-pass result, the digest of what it was made from

Arrays go into uncompressed ``.npz`` archives written with a fixed zip timestamp, so equal
data gives byte-equal files (``benchmarks/bench_segment.py`` measured the alternatives).
Floats in JSON are written with ``repr``, so every value round-trips exactly.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
import threading
import uuid
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import IO, Any, Self

import numpy as np
from fsspec.core import split_protocol, url_to_fs  # type: ignore[import-untyped]
from fsspec.implementations.local import LocalFileSystem  # type: ignore[import-untyped]
from numpy.typing import NDArray

from lidar2xodr import npz
from lidar2xodr.config import Config, dump_config, loads_config
from lidar2xodr.errors import ConfigError, WorkspaceError
from lidar2xodr.files import atomic_open
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import (
    OsmNetwork,
    PoseSeries,
    Segment,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Transform,
)
from lidar2xodr.segmentation.records import (
    network_from_json,
    network_to_json,
    result_from_files,
    result_to_files,
    segment_from_json,
    segment_to_json,
)

FORMAT = "lidar2xodr-workspace"
VERSION = 1
#: Bytes a file for a remote store is buffered in memory before spilling to a local temp file.
_SPOOL_BYTES = 64 * 2**20
#: Suffix of second-pass result files (segment ids never hold a dot).
_SECOND_PASS = ".second"


@dataclass(frozen=True, slots=True)
class SegmentRecord:
    """One manifest line: what the segment is, how much data it has, and its state.

    ``passes``/``frames``/``points``: counts kept in the workspace; ``stripes``: stripes found
    by extraction; ``time_s``: processing time of the last run (0 when not run or failed).
    """

    id: str
    way_id: int
    edge_id: str
    length_m: float
    passes: int
    frames: int
    points: int
    status: SegmentStatus = SegmentStatus.PENDING
    reason: str = ""
    flags: tuple[str, ...] = ()
    stripes: int = 0
    time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["status"] = str(self.status)
        data["flags"] = list(self.flags)
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        return cls(
            **{
                **data,
                "status": SegmentStatus(data["status"]),
                "flags": tuple(data.get("flags", ())),
            }
        )


@dataclass(frozen=True, slots=True)
class _Location:
    """Where a workspace lives: the fsspec filesystem, the folder's path on it, how messages
    name it (the local path or the URL as given) and, for a local folder, its Path."""

    fs: Any
    root: str
    shown: str
    local: Path | None

    @classmethod
    def of(cls, location: Path | str) -> _Location:
        text = os.fspath(location)
        try:
            fs, root = url_to_fs(text)
        except (ImportError, ValueError) as err:  # unknown protocol / its package missing
            raise WorkspaceError(f"{text}: cannot open the workspace location: {err}") from err
        if isinstance(fs, LocalFileSystem):
            path = Path(text) if split_protocol(text)[0] is None else Path(root)
            return cls(fs, root, str(path), path)
        shown = text.rstrip("/")  # "memory://ws/" -> "memory://ws", but keep "s3://"
        return cls(fs, root, text if shown.endswith(":") else shown, None)

    def file(self, name: str) -> str:
        """The filesystem path of ``name`` (``manifest.json``, ``segments/<id>.npz``)."""
        return f"{self.root.rstrip('/')}/{name}"

    def show(self, name: str) -> str:
        """``name`` as messages show it (under the path or URL the user gave)."""
        return str(self.local / name) if self.local is not None else f"{self.shown}/{name}"


class Workspace:
    """A workspace folder or URL; create it with :meth:`create`, reopen it with :meth:`open`."""

    def __init__(
        self, path: Path | str, *, config: Config, frame: LocalFrame, info: dict[str, Any]
    ):
        self._at = _Location.of(path)
        self._config = config
        self._frame = frame
        self._info = info
        self._network: OsmNetwork | None = None

    # ----------------------------------------------------------------------- lifecycle
    @classmethod
    def create(
        cls,
        path: Path | str,
        *,
        config: Config,
        frame: LocalFrame,
        network: OsmNetwork,
        inputs: Mapping[str, Any] | None = None,
        overwrite: bool = False,
    ) -> Workspace:
        """A new, empty workspace in ``path`` (a folder or fsspec URL, created if missing).

        An existing workspace there is an error unless ``overwrite``; then its segments,
        results, manifest and lane shifts are removed (nothing else in the folder is touched;
        see :func:`_remove_folder` for how).
        """
        at = _Location.of(path)
        if at.fs.exists(at.file("workspace.json")):
            if not overwrite:
                raise WorkspaceError(f"{at.shown}: already a workspace; use --force to rebuild it")
            for sub in ("segments", "results"):
                _remove_folder(at, sub)
            _remove(at, "manifest.json")
            _remove(at, "reconcile.json")
            _remove(at, "second_pass.json")
        at.fs.makedirs(at.file("segments"), exist_ok=True)
        at.fs.makedirs(at.file("results"), exist_ok=True)
        info: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "frame": {"lat0_deg": frame.lat0_deg, "lon0_deg": frame.lon0_deg},
            "proj": frame.proj_string,
            "inputs": dict(inputs or {}),
        }
        _write_text(at, "config.toml", dump_config(config))
        _write_json(at, "network.json", network_to_json(network))
        _write_json(at, "manifest.json", {"format": FORMAT, "segments": []})
        _write_json(at, "workspace.json", info)
        workspace = cls(at.shown, config=config, frame=frame, info=info)
        workspace._network = network
        return workspace

    @staticmethod
    def exists(path: Path | str) -> bool:
        """Whether ``path`` (a folder or fsspec URL) holds a workspace."""
        at = _Location.of(path)
        return bool(at.fs.exists(at.file("workspace.json")))

    @classmethod
    def open(cls, path: Path | str) -> Workspace:
        """The workspace in ``path`` (a folder or fsspec URL); WorkspaceError when it is not
        one."""
        at = _Location.of(path)
        info = _read_json(at, "workspace.json", what=f"{at.shown}: not a lidar2xodr workspace")
        if info.get("format") != FORMAT:
            raise WorkspaceError(
                f"{at.shown}: not a lidar2xodr workspace (format {info.get('format')!r})"
            )
        try:
            config = _load_config(at)
        except ConfigError as err:
            raise WorkspaceError(f"{at.shown}: config.toml is invalid: {err}") from err
        frame = LocalFrame(info["frame"]["lat0_deg"], info["frame"]["lon0_deg"])
        return cls(at.shown, config=config, frame=frame, info=info)

    # ----------------------------------------------------------------------- properties
    @property
    def path(self) -> Path:
        """The local folder; WorkspaceError for a workspace behind a URL (see location)."""
        if self._at.local is None:
            raise WorkspaceError(f"{self._at.shown}: not a local folder")
        return self._at.local

    @property
    def is_local(self) -> bool:
        """Whether the workspace is a local folder (:attr:`path`), not behind a URL."""
        return self._at.local is not None

    @property
    def location(self) -> str:
        """The folder or URL as a string; what workers get to :meth:`open` the workspace."""
        return self._at.shown

    @property
    def config(self) -> Config:
        return self._config

    @property
    def frame(self) -> LocalFrame:
        return self._frame

    @property
    def inputs(self) -> dict[str, Any]:
        """The input fingerprint given to :meth:`create`."""
        return dict(self._info.get("inputs", {}))

    @property
    def segmented(self) -> bool:
        """True once :meth:`mark_segmented` recorded that every segment was written."""
        return bool(self._info.get("segmented", False))

    def mark_segmented(self) -> None:
        self._info = {**self._info, "segmented": True}
        _write_json(self._at, "workspace.json", self._info)

    def begin_update(self, inputs: Mapping[str, Any]) -> None:
        """Start re-segmenting part of the workspace for new ``inputs`` (a drive added,
        issue 16): the fingerprint is replaced and the workspace is unfinished until
        :meth:`mark_segmented`; spill files of an interrupted segmentation are removed."""
        for name in self._at.fs.glob(self._at.file("segments/.*")):
            _remove_path(self._at, name)
        self._info = {**self._info, "inputs": dict(inputs), "segmented": False}
        _write_json(self._at, "workspace.json", self._info)

    @property
    def network(self) -> OsmNetwork:
        if self._network is None:
            data = _read_json(self._at, "network.json", what=f"{self._at.shown}: no network")
            self._network = network_from_json(data)
        return self._network

    # ----------------------------------------------------------------------- segments
    def segment_ids(self) -> list[str]:
        """Ids of all segments, in time order (the manifest's order)."""
        return list(self.manifest())

    def _segment_file(self, segment_id: str, suffix: str, folder: str = "segments") -> str:
        if not segment_id or "/" in segment_id or segment_id.startswith("."):
            raise WorkspaceError(f"{self._at.shown}: invalid segment id {segment_id!r}")
        return f"{folder}/{segment_id}{suffix}"

    def read_segment(self, segment_id: str) -> Segment:
        name = self._segment_file(segment_id, ".json")
        what = f"{self._at.shown}: no segment {segment_id!r}"
        return segment_from_json(_read_json(self._at, name, what=what))

    def write_segment(self, segment: Segment, *, durable: bool = True) -> None:
        name = self._segment_file(segment.id, ".json")
        _write_json(self._at, name, segment_to_json(segment), durable=durable)

    def write_segment_data(self, data: SegmentData, *, durable: bool = True) -> tuple[Path, ...]:
        """The segment (JSON) and its poses, extrinsic and points (npz). With ``durable``
        False, the local files are not flushed to the disk: they are returned, for the
        caller to flush (:func:`~lidar2xodr.files.fsync_file`) before the manifest names
        the segment (none behind a URL, whose store has no such step)."""
        arrays: dict[str, NDArray[Any]] = {
            "pose_time_ns": data.poses.time_ns,
            "pose_position_m": data.poses.position_m,
            "pose_rotation_xyzw": data.poses.rotation_xyzw,
            "extrinsic_frames": np.array([data.extrinsic.parent, data.extrinsic.child]),
            "extrinsic_translation_m": data.extrinsic.translation_m,
            "extrinsic_rotation_xyzw": data.extrinsic.rotation_xyzw,
            "xyz_sensor_m": data.xyz_sensor_m,
            "intensity": data.intensity,
            "time_ns": data.time_ns,
        }
        if data.point_pass is not None and data.pose_pass is not None:
            arrays["point_pass"] = data.point_pass
            arrays["pose_pass"] = data.pose_pass
            if data.poses.position_sigma_m is not None:  # weighs the passes (issue 16)
                arrays["pose_sigma_m"] = data.poses.position_sigma_m
        name = self._segment_file(data.segment.id, ".npz")
        _write_npz(self._at, name, arrays, durable=durable)
        self.write_segment(data.segment, durable=durable)
        if durable or self._at.local is None:
            return ()
        json_name = self._segment_file(data.segment.id, ".json")
        return Path(self._at.file(name)), Path(self._at.file(json_name))

    def read_segment_data(self, segment_id: str) -> SegmentData:
        segment = self.read_segment(segment_id)
        arrays = _read_npz(self._at, self._segment_file(segment_id, ".npz"))
        try:
            parent, child = (str(v) for v in arrays["extrinsic_frames"])
            return SegmentData(
                segment,
                PoseSeries(
                    arrays["pose_time_ns"],
                    arrays["pose_position_m"],
                    arrays["pose_rotation_xyzw"],
                    arrays.get("pose_sigma_m"),
                ),
                Transform(
                    parent,
                    child,
                    arrays["extrinsic_translation_m"],
                    arrays["extrinsic_rotation_xyzw"],
                ),
                arrays["xyz_sensor_m"],
                arrays["intensity"],
                arrays["time_ns"],
                arrays.get("point_pass"),
                arrays.get("pose_pass"),
            )
        except (KeyError, ValueError) as err:
            raise WorkspaceError(
                f"{self._at.shown}: segment {segment_id!r} data incomplete"
            ) from err

    # ----------------------------------------------------------------------- results
    def write_result(self, result: SegmentResult, *, second_pass: bool = False) -> None:
        """The result of one segment (npz first, then the JSON that marks it complete).

        A second-pass result (:mod:`lidar2xodr.reconcile`) is stored beside the first one,
        which stays as it was: while the second pass runs, every task reads its neighbours'
        first-pass results, whatever the other tasks have finished. A first-pass result
        replaces both (it is the newer one).
        """
        if not second_pass:
            self._delete_result_files(result.segment_id, _SECOND_PASS)
        stem = _SECOND_PASS if second_pass else ""
        arrays, meta = result_to_files(result)
        _write_npz(self._at, self._result_file(result.segment_id, stem + ".npz"), arrays)
        _write_json(self._at, self._result_file(result.segment_id, stem + ".json"), meta)

    def read_result(self, segment_id: str, *, first_pass: bool = False) -> SegmentResult | None:
        """The latest stored result of a segment (the second pass's where there is one, or
        the first pass's with ``first_pass``); None when it has none."""
        stems = ("",) if first_pass else (_SECOND_PASS, "")
        for stem in stems:
            meta_name = self._result_file(segment_id, stem + ".json")
            if self._at.fs.exists(self._at.file(meta_name)):
                what = f"{self._at.shown}: result of {segment_id!r}"
                meta = _read_json(self._at, meta_name, what=what)
                arrays = _read_npz(self._at, self._result_file(segment_id, stem + ".npz"))
                return result_from_files(arrays, meta)
        return None

    def delete_result(self, segment_id: str, *, second_pass_only: bool = False) -> None:
        """Delete the segment's results (only the second pass's with ``second_pass_only``)."""
        self._delete_result_files(segment_id, _SECOND_PASS)
        if not second_pass_only:
            self._delete_result_files(segment_id, "")

    def has_result(self, segment_id: str, *, second_pass: bool = False) -> bool:
        """Whether the segment has a stored (second-pass with ``second_pass``) result."""
        stem = _SECOND_PASS if second_pass else ""
        return bool(
            self._at.fs.exists(self._at.file(self._result_file(segment_id, stem + ".json")))
        )

    def result_digest(self, segment_id: str) -> str | None:
        """SHA-256 of the segment's first-pass result files (None without one): equal
        digests, equal results (the files are byte-reproducible)."""
        if not self.has_result(segment_id):
            return None
        digest = hashlib.sha256()
        for suffix in (".json", ".npz"):
            digest.update(
                self._at.fs.cat_file(self._at.file(self._result_file(segment_id, suffix)))
            )
        return digest.hexdigest()

    def remove_segment(self, segment_id: str) -> None:
        """Delete a segment's data and results; its manifest record stays (see
        :meth:`write_manifest`)."""
        self.delete_result(segment_id)
        for suffix in (".json", ".npz"):
            _remove(self._at, self._segment_file(segment_id, suffix))

    def _result_file(self, segment_id: str, suffix: str) -> str:
        return self._segment_file(segment_id, suffix, "results")

    def _delete_result_files(self, segment_id: str, stem: str) -> None:
        for suffix in (".json", ".npz"):
            _remove(self._at, self._result_file(segment_id, stem + suffix))

    def write_text(self, name: str, text: str) -> None:
        """A file of the run's own (``run_stats.json``) in the workspace, written atomically."""
        _write_text(self._at, name, text)

    def write_lane_shifts(self, shifts: Mapping[str, int]) -> None:
        """The lane shifts the joint assignment decided (``reconcile.json``), read by the
        second pass."""
        _write_json(self._at, "reconcile.json", {"lane_shifts": dict(shifts)})

    def lane_shifts(self) -> dict[str, int]:
        """Segment id -> lane shift of :meth:`write_lane_shifts` (empty before the first)."""
        if not self._at.fs.exists(self._at.file("reconcile.json")):
            return {}
        data = _read_json(self._at, "reconcile.json", what=f"{self._at.shown}: lane shifts")
        try:
            return {str(k): int(v) for k, v in data["lane_shifts"].items()}
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise WorkspaceError(f"{self._at.show('reconcile.json')}: malformed: {err}") from err

    def second_pass_inputs(self) -> dict[str, str]:
        """Segment id -> digest of the inputs of its second-pass result (empty before the
        first second pass; see :meth:`write_second_pass_inputs`)."""
        if not self._at.fs.exists(self._at.file("second_pass.json")):
            return {}
        data = _read_json(self._at, "second_pass.json", what=f"{self._at.shown}: second pass")
        try:
            return {str(k): str(v) for k, v in data["inputs"].items()}
        except (KeyError, TypeError, AttributeError) as err:
            raise WorkspaceError(f"{self._at.show('second_pass.json')}: malformed: {err}") from err

    def write_second_pass_inputs(self, digests: Mapping[str, str]) -> None:
        """Segment id -> digest of what its second-pass result was made from: a later run
        whose digest is equal keeps the result instead of redoing it."""
        _write_json(self._at, "second_pass.json", {"inputs": dict(sorted(digests.items()))})

    # ----------------------------------------------------------------------- manifest
    def manifest(self) -> dict[str, SegmentRecord]:
        """Segment id -> record, in time order."""
        data = _read_json(self._at, "manifest.json", what=f"{self._at.shown}: no manifest")
        try:
            records = [SegmentRecord.from_json(r) for r in data["segments"]]
        except (KeyError, TypeError, ValueError) as err:
            raise WorkspaceError(f"{self._at.show('manifest.json')}: malformed: {err}") from err
        return {r.id: r for r in records}

    def update_manifest(self, records: Iterable[SegmentRecord]) -> None:
        """Replace or append records (new ids go to the end); written atomically."""
        current = self.manifest()
        for record in records:
            current[record.id] = record
        _write_json(
            self._at,
            "manifest.json",
            {"format": FORMAT, "segments": [r.to_json() for r in current.values()]},
        )

    def write_manifest(self, records: Iterable[SegmentRecord]) -> None:
        """The manifest as exactly ``records``, in their order (time order); written
        atomically."""
        _write_json(
            self._at,
            "manifest.json",
            {"format": FORMAT, "segments": [r.to_json() for r in records]},
        )

    def set_status(
        self, segment_id: str, status: SegmentStatus, reason: str = "", **changes: Any
    ) -> SegmentRecord:
        """Change one record's status (and other fields); returns the new record."""
        record = self.manifest().get(segment_id)
        if record is None:
            raise WorkspaceError(f"{self._at.shown}: no segment {segment_id!r} in the manifest")
        new = replace(record, status=status, reason=reason, **changes)
        self.update_manifest([new])
        return new


# --------------------------------------------------------------------------- serialisation
def _write_text(at: _Location, name: str, text: str, *, durable: bool = True) -> None:
    with _atomic_open_at(at, name, durable=durable) as handle:
        handle.write(text.encode("utf-8"))


def _write_json(at: _Location, name: str, data: Any, *, durable: bool = True) -> None:
    _write_text(at, name, json.dumps(data, indent=1) + "\n", durable=durable)


def _read_json(at: _Location, name: str, *, what: str) -> Any:
    try:
        return json.loads(at.fs.cat_file(at.file(name)).decode("utf-8"))
    except FileNotFoundError as err:
        raise WorkspaceError(f"{what} (missing {name.rpartition('/')[2]})") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise WorkspaceError(f"{at.show(name)}: unreadable: {err}") from err


def _load_config(at: _Location) -> Config:
    """The workspace's config.toml (:func:`lidar2xodr.config.loads_config`)."""
    try:
        text = at.fs.cat_file(at.file("config.toml")).decode("utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{at.show('config.toml')}: cannot read config: {err}") from err
    return _config_of(text, at.show("config.toml"))


@functools.lru_cache(maxsize=4)
def _config_of(text: str, where: str) -> Config:
    """A worker opens the workspace for every segment: its config, resolved (the profile
    inline, no file behind it) and frozen, is parsed once per text (4 ms each)."""
    return loads_config(text, where=where)


@contextmanager
def _atomic_open_at(at: _Location, name: str, *, durable: bool = True) -> Iterator[IO[bytes]]:
    """:func:`atomic_open` for a workspace file; on a non-local filesystem the content is
    buffered, written to a temporary key next to the file and moved over it (``fs.mv``)."""
    if at.local is not None:
        with atomic_open(Path(at.file(name)), durable=durable) as handle:
            yield handle
        return
    path = at.file(name)
    parent, _, base = path.rpartition("/")
    tmp = f"{parent}/.{base}.{uuid.uuid4().hex}.tmp"
    try:
        with tempfile.SpooledTemporaryFile(max_size=_SPOOL_BYTES) as buffer:
            yield buffer
            buffer.seek(0)
            with at.fs.open(tmp, "wb") as out:
                shutil.copyfileobj(buffer, out)
        at.fs.mv(tmp, path)
    except BaseException:
        _remove_path(at, tmp)
        raise


def _remove(at: _Location, name: str, *, recursive: bool = False) -> None:
    """Delete a workspace file (or folder); nothing when it is missing."""
    _remove_path(at, at.file(name), recursive=recursive)


def _remove_folder(at: _Location, name: str) -> None:
    """Delete a workspace folder. A local one is moved aside (one rename: the name is free
    at once) and deleted by a thread while the run goes on: deleting the segments of a
    4 km drive (250 MB) took 0.36 s at the start of every rebuild, and a 100 km drive has
    6 GB of them. The interpreter waits for the thread before it exits; a folder left
    aside by a killed run is deleted with the next one's."""
    if at.local is None:
        _remove(at, name, recursive=True)
        return
    leftovers = list(at.local.glob(f".{name}.removed-*"))
    with suppress(FileNotFoundError):
        aside = at.local / f".{name}.removed-{uuid.uuid4().hex}"
        (at.local / name).rename(aside)
        leftovers.append(aside)
    if leftovers:
        threading.Thread(
            target=_delete_all, args=(leftovers,), name=f"remove {name}", daemon=False
        ).start()


def _delete_all(folders: list[Path]) -> None:
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)


def _remove_path(at: _Location, path: str, *, recursive: bool = False) -> None:
    with suppress(FileNotFoundError):
        at.fs.rm(path, recursive=recursive)


def _write_npz(
    at: _Location, name: str, arrays: Mapping[str, NDArray[Any]], *, durable: bool = True
) -> None:
    with _atomic_open_at(at, name, durable=durable) as handle:
        npz.write_npz(handle, arrays)


def _read_npz(at: _Location, name: str) -> dict[str, NDArray[Any]]:
    try:
        with at.fs.open(at.file(name), "rb") as handle:
            return _load_npz(handle, at.show(name))
    except FileNotFoundError as err:
        raise WorkspaceError(f"{at.show(name)}: missing") from err


def write_npz(path: Path, arrays: Mapping[str, NDArray[Any]], *, durable: bool = True) -> None:
    """An uncompressed npz with a fixed timestamp (equal data -> equal bytes), atomic
    (``durable``: see :func:`~lidar2xodr.files.atomic_open`)."""
    with atomic_open(path, durable=durable) as handle:
        npz.write_npz(handle, arrays)


def read_npz(path: Path) -> dict[str, NDArray[Any]]:
    """All arrays of an npz file, loaded (no pickles)."""
    try:
        return _load_npz(path, str(path))
    except FileNotFoundError as err:
        raise WorkspaceError(f"{path}: missing") from err


def _load_npz(source: Path | IO[bytes], shown: str) -> dict[str, NDArray[Any]]:
    try:
        if isinstance(source, Path):
            with source.open("rb") as handle:
                return npz.read_npz(handle)
        return npz.read_npz(source)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise WorkspaceError(f"{shown}: unreadable: {err}") from err
