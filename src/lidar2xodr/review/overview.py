"""Pictures for the run report: the overview and the plot of a failed segment (paper III-B, IV).

The overview is a top view in the map frame: the OSM ways (grey), the drive trajectory from the
segments' poses (thin blue), and every segment's reference line coloured by its status; a
segment without a line is drawn along its trajectory in its status colour, so failures stand
out where they happened. Lines of an exported map can be drawn on top (thin black).

Figures are drawn with matplotlib's object API on an Agg canvas (no pyplot state, safe in
threads and workers) and returned as PNG bytes.
"""

from __future__ import annotations

import io
import logging
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lidar2xodr.geo import interpolate_poses
from lidar2xodr.model import (
    FloatArray,
    PoseSeries,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    quat_to_matrix,
)
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace

log = logging.getLogger(__name__)

STATUS_COLOURS: Mapping[SegmentStatus, str] = {
    SegmentStatus.DONE: "#2a9d3a",
    SegmentStatus.FLAGGED: "#f0a000",
    SegmentStatus.FAILED: "#d62728",
    SegmentStatus.MANUAL: "#1f5fd6",
    SegmentStatus.PENDING: "#888888",
}
_DPI = 100
_MAX_PLOT_POINTS = 200_000


def read_poses(workspace: Workspace, segment_id: str) -> PoseSeries | None:
    """Only the poses of a segment's data (``segments/<id>.npz``, the workspace's documented
    layout), without loading its points; None when the segment has no data."""
    path = workspace.path / "segments" / f"{segment_id}.npz"
    try:
        with np.load(path, allow_pickle=False) as archive:
            return PoseSeries(
                archive["pose_time_ns"],
                archive["pose_position_m"],
                archive["pose_rotation_xyzw"],
            )
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as err:
        log.warning("%s: no poses for segment %s: %s", workspace.path, segment_id, err)
        return None


def to_png(fig: Figure, *, title: str) -> bytes:
    """The figure as PNG bytes with ``title`` as the PNG "Title" text entry."""
    buffer = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buffer, format="png", metadata={"Title": title})
    return buffer.getvalue()


def overview_png(
    workspace: Workspace,
    *,
    records: Sequence[SegmentRecord],
    results: Mapping[str, SegmentResult],
    map_lines_m: Sequence[FloatArray] = (),
) -> bytes:
    """Top view of ways, trajectory and reference lines coloured by status (PNG bytes)."""
    fig = Figure(figsize=(10, 8), dpi=_DPI)
    ax = fig.add_subplot()
    _draw_ways(ax, workspace)
    for record in records:
        poses = read_poses(workspace, record.id)
        path = poses.position_m if poses is not None else np.zeros((0, 3))
        if len(path):
            ax.plot(path[:, 0], path[:, 1], color="#6baed6", lw=0.6, zorder=2)
        result = results.get(record.id)
        line = result.reference_m if result is not None else path
        colour = STATUS_COLOURS.get(record.status, "#888888")
        width = 2.0 if result is not None else 3.5
        if len(line):
            ax.plot(line[:, 0], line[:, 1], color=colour, lw=width, zorder=3)
    for line in map_lines_m:
        ax.plot(line[:, 0], line[:, 1], color="black", lw=0.5, zorder=4)
    _legend(ax, bool(map_lines_m))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m, map frame)")
    ax.set_ylabel("y north (m, map frame)")
    ax.set_title(f"{workspace.path.name}: {len(records)} segments")
    fig.tight_layout()
    return to_png(fig, title=f"lidar2xodr overview: {workspace.path.name}")


def _draw_ways(ax: Axes, workspace: Workspace) -> None:
    network = workspace.network
    for way in network.ways.values():
        nodes = [network.nodes[n] for n in way.node_ids if n in network.nodes]
        if len(nodes) < 2:
            continue
        lat, lon = np.array(nodes).T
        x, y = workspace.frame.to_xy(lat, lon)
        ax.plot(x, y, color="#bbbbbb", lw=4, solid_capstyle="round", zorder=1)


def _legend(ax: Axes, with_map: bool) -> None:
    handles: list[Any] = [
        ax.plot([], [], color="#bbbbbb", lw=4, label="OSM ways")[0],
        ax.plot([], [], color="#6baed6", lw=0.6, label="trajectory")[0],
    ]
    handles += [
        ax.plot([], [], color=colour, lw=2, label=str(status))[0]
        for status, colour in STATUS_COLOURS.items()
    ]
    if with_map:
        handles.append(ax.plot([], [], color="black", lw=0.5, label="exported map")[0])
    ax.legend(handles=handles, loc="best", fontsize="small")


def simple_segment_png(
    data: SegmentData, *, min_intensity: float, why: str, png_title: str
) -> bytes:
    """Marking candidates (intensity >= ``min_intensity``) and the trajectory of a segment
    whose extraction stopped before the paper's Fig. 4 could be drawn (paper III-C: a failed
    segment still shows what the LiDAR saw); axes relative to the segment origin (map
    orientation). ``why`` (the extraction error) goes into the axes title, ``png_title`` into
    the PNG "Title" entry.
    """
    origin = data.segment.origin.translation_m
    fig = Figure(figsize=(10, 5), dpi=_DPI)
    ax = fig.add_subplot()
    marks = _marking_points_map(data, min_intensity)
    if len(marks):
        ax.scatter(
            marks[:, 0] - origin[0], marks[:, 1] - origin[1], s=1, c="#444444", label="candidates"
        )
    path = data.poses.position_m
    ax.plot(path[:, 0] - origin[0], path[:, 1] - origin[1], color="#6baed6", label="trajectory")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east from segment origin (m)")
    ax.set_ylabel("y north from segment origin (m)")
    ax.set_title(
        f"segment {data.segment.id}: {len(marks)} points >= {min_intensity:.1f} reflectivity; "
        f"no Fig. 4: {why}",
        fontsize="small",
    )
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return to_png(fig, title=png_title)


def _marking_points_map(data: SegmentData, min_intensity: float) -> FloatArray:
    """Points at or above the reflectivity value, de-skewed into the map frame."""
    keep = np.flatnonzero(data.intensity >= min_intensity)
    if len(keep) > _MAX_PLOT_POINTS:
        keep = keep[:: len(keep) // _MAX_PLOT_POINTS + 1]
    if not len(keep) or not len(data.poses):
        return np.zeros((0, 3))
    base = data.extrinsic.apply(data.xyz_sensor_m[keep].astype(np.float64))
    position, rotation = interpolate_poses(data.poses, data.time_ns[keep])
    rot = quat_to_matrix(rotation)
    return np.asarray(np.einsum("nij,nj->ni", rot, base) + position, dtype=np.float64)
