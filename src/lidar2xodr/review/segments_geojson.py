"""Segments as GeoJSON for review and hand correction in QGIS (paper III-B, III-H).

The paper keeps segments independent so that one of them can be corrected by hand and the map
re-exported without redoing the rest. :func:`export_geojson` writes, per segment, its reference
line and its classified stripes in WGS84 (RFC 7946: longitude, latitude, ellipsoidal height);
:func:`import_geojson` takes back the reference lines a person moved, stores them as the
segment's result with status ``manual`` and leaves everything else alone.

A segment that failed has no reference line; it is exported with a *suggested* line (the
vehicle path of its passes, property ``suggested`` true) so that there is something to edit.
Import compares each line with what export would write now (the stored line, or the same
suggestion), so a file re-imported unchanged changes nothing.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lidar2xodr.errors import InputError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.geojson import Feature, read_geojson, write_geojson
from lidar2xodr.model import FloatArray, SegmentResult, SegmentStatus
from lidar2xodr.review.overview import read_poses
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace

log = logging.getLogger(__name__)

REFERENCE_LINE = "reference_line"
STRIPE = "stripe"
MANUAL_REASON = "reference line edited by hand"
#: A line is taken when some vertex moved more than this (the file keeps ~0.1 mm).
CHANGE_TOLERANCE_M = 1e-3
_MIN_POSITIONS = 2


# --------------------------------------------------------------------------- export
def export_geojson(workspace: Workspace, out: Path) -> int:
    """Write every segment's reference line and stripes to ``out`` (EPSG:4326); feature count.

    Reference lines: ``kind`` "reference_line", ``segment_id``, ``way_id``, ``status``,
    ``reason``, ``flags`` (text, "; "-separated), ``suggested``. Stripes: ``kind`` "stripe",
    ``segment_id``, ``way_id``, ``class`` (solid / dashed / unknown), ``border_index`` (null when
    unmatched), ``width_m``. Stripes are moved from the segment frame into the map frame with
    the segment's origin first.
    """
    features: list[Feature] = []
    for record in workspace.manifest().values():
        result = workspace.read_result(record.id)
        line = current_line(workspace, record.id, result)
        if line is not None:
            features.append(_line_feature(workspace.frame, record, line, result is None))
        if result is not None:
            features.extend(_stripe_features(workspace, record, result))
    write_geojson(Path(out), features)
    log.info("%s: %d features", out, len(features))
    return len(features)


def current_line(
    workspace: Workspace, segment_id: str, result: SegmentResult | None
) -> FloatArray | None:
    """The line export writes for a segment (map frame, (N, 3)): stored or suggested."""
    if result is not None and len(result.reference_m) >= _MIN_POSITIONS:
        return np.asarray(result.reference_m, dtype=np.float64)
    return suggested_line(workspace, segment_id)


def suggested_line(workspace: Workspace, segment_id: str) -> FloatArray | None:
    """The vehicle path over the segment's passes (map frame), None without segment data."""
    poses = read_poses(workspace, segment_id)
    if poses is None:
        return None
    passes = workspace.read_segment(segment_id).passes
    first = passes[0] if passes else None
    inside = (
        (poses.time_ns >= first.start_ns) & (poses.time_ns <= first.end_ns)
        if first is not None
        else np.ones(len(poses), dtype=bool)
    )
    path = poses.position_m[inside] if inside.sum() >= _MIN_POSITIONS else poses.position_m
    if len(path) < _MIN_POSITIONS:
        return None
    return np.asarray(path, dtype=np.float64)


def _positions(frame: LocalFrame, points_m: FloatArray) -> list[list[float]]:
    lat, lon = frame.to_latlon(points_m[:, 0], points_m[:, 1])
    return [
        [float(a), float(b), float(z)] for a, b, z in zip(lon, lat, points_m[:, 2], strict=True)
    ]


def _line_feature(
    frame: LocalFrame, record: SegmentRecord, line_m: FloatArray, suggested: bool
) -> Feature:
    return Feature(
        "LineString",
        _positions(frame, line_m),
        {
            "kind": REFERENCE_LINE,
            "segment_id": record.id,
            "way_id": record.way_id,
            "status": str(record.status),
            "reason": record.reason,
            "flags": "; ".join(record.flags),
            "suggested": suggested,
        },
    )


def _stripe_features(
    workspace: Workspace, record: SegmentRecord, result: SegmentResult
) -> list[Feature]:
    origin = workspace.read_segment(record.id).origin
    features = []
    for n, stripe in enumerate(result.stripes):
        if len(stripe.centres_m) < _MIN_POSITIONS:
            continue
        centres_map = origin.apply(stripe.centres_m)
        properties = {
            "kind": STRIPE,
            "segment_id": record.id,
            "way_id": record.way_id,
            "stripe_index": n,
            "class": stripe.kind,
            "border_index": stripe.border_index,
            "width_m": float(stripe.width_m),
        }
        features.append(Feature("LineString", _positions(workspace.frame, centres_map), properties))
    return features


# --------------------------------------------------------------------------- import
def import_geojson(workspace: Workspace, path: Path) -> list[str]:
    """Take back hand-edited reference lines; ids of the segments changed, in file order.

    Only features with ``kind`` "reference_line" are read; each must be a LineString of at
    least two WGS84 positions and name a segment of the workspace, else one InputError lists
    every problem (file, feature index, segment). A line is taken when it differs from the
    current one (:func:`current_line`) by more than 1 mm; it becomes the segment's result
    (map frame; heights missing in the file are interpolated along the old line), with the old
    borders, lane widths and stripes kept, status ``manual``, and the manifest says "manual".
    """
    path = Path(path)
    manifest = workspace.manifest()
    lines = _edited_lines(path, read_geojson(path), manifest)
    changed: list[str] = []
    for segment_id, positions in lines.items():
        result = workspace.read_result(segment_id)
        old = current_line(workspace, segment_id, result)
        new = _to_map(workspace.frame, positions, old)
        if old is not None and line_distance_m(new, old) <= CHANGE_TOLERANCE_M:
            continue
        workspace.write_result(manual_result(segment_id, new, result))
        workspace.set_status(segment_id, SegmentStatus.MANUAL, MANUAL_REASON)
        changed.append(segment_id)
        log.info("%s: reference line of %s taken from %s", workspace.path, segment_id, path)
    return changed


def _edited_lines(
    path: Path, features: Sequence[Feature], manifest: Mapping[str, SegmentRecord]
) -> dict[str, list[list[float]]]:
    """Segment id -> positions of every reference-line feature; one error for all problems."""
    problems: list[str] = []
    lines: dict[str, list[list[float]]] = {}
    for n, feature in enumerate(features):
        if feature.properties.get("kind") != REFERENCE_LINE:
            continue
        segment_id = feature.properties.get("segment_id")
        where = f"feature {n} (segment {segment_id!r})"
        problem = _line_problem(feature, segment_id, manifest, lines)
        if problem:
            problems.append(f"{where}: {problem}")
            continue
        lines[str(segment_id)] = feature.coordinates
    if problems:
        raise InputError(f"{path}: " + "; ".join(problems))
    return lines


def _line_problem(
    feature: Feature,
    segment_id: Any,
    manifest: Mapping[str, SegmentRecord],
    seen: Mapping[str, Any],
) -> str:
    if feature.geometry_type != "LineString":
        return f"geometry is {feature.geometry_type}, a reference line must be a LineString"
    if len(feature.coordinates) < _MIN_POSITIONS or not all(
        isinstance(p, list) for p in feature.coordinates
    ):
        return "a reference line needs at least 2 positions"
    if not isinstance(segment_id, str) or not segment_id:
        return "no segment_id property"
    if segment_id not in manifest:
        return "no such segment in the workspace"
    if segment_id in seen:
        return "a second reference line for the same segment"
    return ""


def _to_map(
    frame: LocalFrame, positions: Sequence[Sequence[float]], old_m: FloatArray | None
) -> FloatArray:
    """WGS84 positions -> (N, 3) map frame; missing heights from the old line."""
    lon = np.array([p[0] for p in positions], dtype=np.float64)
    lat = np.array([p[1] for p in positions], dtype=np.float64)
    z = np.array([p[2] if len(p) > 2 else np.nan for p in positions], dtype=np.float64)
    x, y = frame.to_xy(lat, lon)
    xy = np.stack([x, y], axis=-1)
    missing = np.isnan(z)
    if missing.any():
        z[missing] = _heights_along(old_m, xy[missing]) if old_m is not None else 0.0
    return np.column_stack([xy, z])


def _heights_along(line_m: FloatArray, xy: FloatArray) -> FloatArray:
    """Height of the nearest point of ``line_m``'s polyline under each (x, y) (linear)."""
    a, b = line_m[:-1], line_m[1:]
    ab = b[:, :2] - a[:, :2]
    length2 = np.maximum(np.sum(ab**2, axis=1), 1e-12)
    t = np.clip(np.einsum("nkd,kd->nk", xy[:, None, :] - a[None, :, :2], ab) / length2, 0, 1)
    foot = a[None, :, :2] + t[..., None] * ab[None]
    nearest = np.argmin(np.sum((foot - xy[:, None, :]) ** 2, axis=-1), axis=1)
    rows = np.arange(len(xy))
    w = t[rows, nearest]
    return np.asarray(a[nearest, 2] * (1 - w) + b[nearest, 2] * w, dtype=np.float64)


def line_distance_m(a_m: FloatArray, b_m: FloatArray) -> float:
    """How far two lines are apart: the largest vertex move when they have the same vertices,
    else the symmetric largest distance (x, y) of a vertex to the other polyline."""
    if a_m.shape == b_m.shape:
        return float(np.max(np.linalg.norm(a_m - b_m, axis=1)))
    return max(_farthest_m(a_m, b_m), _farthest_m(b_m, a_m))


def _farthest_m(points_m: FloatArray, line_m: FloatArray) -> float:
    a, b = line_m[:-1, :2], line_m[1:, :2]
    ab = b - a
    length2 = np.maximum(np.sum(ab**2, axis=1), 1e-12)
    xy = points_m[:, None, :2]
    t = np.clip(np.einsum("nkd,kd->nk", xy - a[None], ab) / length2, 0, 1)
    gap = np.linalg.norm(a[None] + t[..., None] * ab[None] - xy, axis=-1)
    return float(np.max(np.min(gap, axis=1)))


def manual_result(
    segment_id: str, reference_m: FloatArray, old: SegmentResult | None
) -> SegmentResult:
    """The result of a hand-edited segment: the new line, the old measurements if any."""
    if old is None:
        return SegmentResult(
            segment_id,
            reference_m,
            {},
            np.zeros(0),
            (),
            {"manual": 1},
            SegmentStatus.MANUAL,
            MANUAL_REASON,
        )
    return SegmentResult(
        segment_id,
        reference_m,
        old.borders_m,
        old.lane_widths_m,
        old.stripes,
        {**old.quality, "manual": 1},
        SegmentStatus.MANUAL,
        MANUAL_REASON,
    )
