"""A small workspace with exactly known results, built directly (no simulator, no extraction).

One two-lane motorway way (id 7) on a gentle left curve of radius ``RADIUS_M`` around
``CENTRE``, cut into ``EDGES`` OSM edges of ``EDGE_M`` each: one segment per edge, driven once
at 25 m/s in the right lane. Each result's reference line is the middle of the left lane
(``REF_OFFSET_M`` left of the OSM centre line) every 0.5 m, its borders and three stripes
(left edge solid, centre dashed, right edge solid) at their exact offsets, heights rising
1 %. Segment poses are in the map frame; stripes in the segment frame (origin = first pose).

Segments listed in ``lidar`` get a synthetic LiDAR drive over the same lane instead
(:mod:`tests.extraction.synth`, so that the extraction runs on them and the paper's Fig. 4 can
be drawn); their stored result is still the exact one.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from lidar2xodr.config import load_config
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import (
    FloatArray,
    IntArray,
    OsmEdge,
    OsmNetwork,
    OsmWay,
    Pass,
    PoseSeries,
    Segment,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Stripe,
    Transform,
)
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace
from tests.extraction import synth

FRAME = LocalFrame(48.5, 9.2)
WAY_ID = 7
EDGES = 4
EDGE_M = 150.0
RADIUS_M = 5000.0
LANE_M = 3.75
REF_OFFSET_M = LANE_M / 2  # left lane middle, left of the two-lane centre line
EGO_OFFSET_M = -LANE_M / 2  # right lane middle
SPEED_MPS = 25.0
START_NS = 1_700_000_000_000_000_000
Z0_M = 300.0
GRADE = 0.01
STEP_M = 0.5
QUALITY = {
    "stripes": 3,
    "threshold_used": 0.25,
    "residual_m": 0.012,
    "ambiguous": 0,
    "classes_from_rules": 1,
}
LIDAR_POINTS_PER_S = 15_000.0
EXTRINSIC = Transform(
    "base_link", "livox_frame", np.array([1.5, 0.0, 1.8]), np.array([0.0, 0.0, 0.0, 1.0])
)


def centre_line(s_m: FloatArray, offset_m: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Points (N, 3) and headings (N,) at arc length s of the way, ``offset_m`` to the left.

    The way starts at the map origin heading east and turns left (centre at (0, R)).
    """
    phi = s_m / RADIUS_M
    r = RADIUS_M - offset_m
    x = r * np.sin(phi)
    y = RADIUS_M - r * np.cos(phi)
    z = Z0_M + GRADE * s_m
    return np.column_stack([x, y, z]), phi


def segment_ids() -> list[str]:
    return [f"w{WAY_ID}-e{k}-f" for k in range(EDGES)]


def network() -> OsmNetwork:
    s = np.arange(EDGES + 1, dtype=np.float64) * EDGE_M
    pts, _ = centre_line(s)
    lat, lon = FRAME.to_latlon(pts[:, 0], pts[:, 1])
    nodes = {100 + k: (float(lat[k]), float(lon[k])) for k in range(EDGES + 1)}
    tags = {"highway": "motorway", "oneway": "yes", "lanes": "2"}
    way = OsmWay(WAY_ID, tuple(nodes), tags)
    edges = tuple(
        OsmEdge(
            way_id=WAY_ID,
            index=k,
            forward=True,
            from_node=100 + k,
            to_node=101 + k,
            from_lat_deg=nodes[100 + k][0],
            from_lon_deg=nodes[100 + k][1],
            to_lat_deg=nodes[101 + k][0],
            to_lon_deg=nodes[101 + k][1],
            highway="motorway",
            lanes=2,
            shoulder_right=False,
            shoulder_left=False,
            country="DE",
        )
        for k in range(EDGES)
    )
    return OsmNetwork({WAY_ID: way}, nodes, edges, {}, "fixture")


def _yaw_quat(yaw_rad: FloatArray) -> FloatArray:
    half = np.asarray(yaw_rad) / 2
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def _time_ns(s_m: FloatArray) -> IntArray:
    return np.asarray(START_NS + np.round(s_m / SPEED_MPS * 1e9).astype(np.int64), dtype=np.int64)


def segment_data(k: int, edge: OsmEdge) -> SegmentData:
    """Poses of the right lane over the edge (1 s margin), a few bright points on the stripes."""
    s0, s1 = k * EDGE_M, (k + 1) * EDGE_M
    s = np.arange(s0 - SPEED_MPS, s1 + SPEED_MPS + 1e-9, SPEED_MPS / 10)
    pos, yaw = centre_line(s, EGO_OFFSET_M)
    poses = PoseSeries(_time_ns(s), pos, _yaw_quat(yaw))
    first, first_yaw = centre_line(np.array([s0]), EGO_OFFSET_M)
    origin = Transform("map", "segment", first[0], _yaw_quat(first_yaw)[0])
    passes = (
        Pass("fixture.bag", int(_time_ns(np.array([s0]))[0]), int(_time_ns(np.array([s1]))[0])),
    )
    segment = Segment(segment_ids()[k], edge, passes, EDGE_M, origin, 10.0)
    # bright points straight ahead of the sensor at a few times (sensor frame, on the ground)
    n = 200
    times = np.linspace(passes[0].start_ns, passes[0].end_ns, n).astype(np.int64)
    xyz = np.column_stack([np.full(n, 10.0), np.tile([1.875, -1.875], n // 2), np.full(n, -1.8)])
    return SegmentData(
        segment,
        poses,
        EXTRINSIC,
        xyz.astype(np.float32),
        np.full(n, 120.0, dtype=np.float32),
        times,
    )


def lidar_segment_data(k: int, edge: OsmEdge) -> SegmentData:
    """A synthetic LiDAR drive (3-lane German motorway markings) over edge ``k``: its
    reference (middle of lane 1) on this fixture's reference line, the ego one lane right."""
    s0 = k * EDGE_M
    start, heading = centre_line(np.array([s0]), REF_OFFSET_M)
    road = synth.Road(
        x0_m=float(start[0, 0]),
        y0_m=float(start[0, 1]),
        heading0_rad=float(heading[0]),
        curvature_per_m=1.0 / (RADIUS_M - REF_OFFSET_M),
        z0_m=float(start[0, 2]),
        grade=GRADE,
    )
    scenario = synth.Scenario(road=road, length_m=EDGE_M, points_per_s=LIDAR_POINTS_PER_S)
    data = synth.make_segment(scenario, segment_ids()[k])
    return replace(data, segment=replace(data.segment, edge=edge))


def result(data: SegmentData, status: SegmentStatus = SegmentStatus.DONE) -> SegmentResult:
    k = data.segment.edge.index
    s = np.arange(k * EDGE_M, (k + 1) * EDGE_M - 1e-9, STEP_M)
    reference, _ = centre_line(s, REF_OFFSET_M)
    borders = {b: centre_line(s, LANE_M - b * LANE_M)[0] for b in range(3)}
    to_segment = data.segment.origin.inverse()
    stripes = tuple(
        Stripe(
            to_segment.apply(borders[b][::12]),
            tuple(range(len(borders[b][::12]))),
            "dashed" if b == 1 else "solid",
            b,
            0.15 if b == 1 else 0.30,
        )
        for b in range(3)
    )
    return SegmentResult(
        data.segment.id,
        reference,
        borders,
        np.array([LANE_M, LANE_M]),
        stripes,
        dict(QUALITY),
        status,
        "",
    )


def make_workspace(
    path: Path,
    *,
    failed: tuple[int, ...] = (),
    flagged: tuple[int, ...] = (),
    lidar: tuple[int, ...] = (),
) -> Workspace:
    """The workspace; segments in ``failed`` have no result, ``flagged`` ones are flagged,
    ``lidar`` ones have a synthetic LiDAR drive (:func:`lidar_segment_data`)."""
    net = network()
    workspace = Workspace.create(
        path, config=load_config(profile="de_motorway"), frame=FRAME, network=net
    )
    records = []
    for k, edge in enumerate(net.edges):
        data = lidar_segment_data(k, edge) if k in lidar else segment_data(k, edge)
        workspace.write_segment_data(data)
        status = SegmentStatus.DONE
        reason = ""
        flags: tuple[str, ...] = ()
        if k in failed:
            status, reason = SegmentStatus.FAILED, "no marking found at 25 % or 20 %"
        else:
            if k in flagged:
                status, flags = SegmentStatus.FLAGGED, ("lateral offset +0.30 m to the next",)
            workspace.write_result(result(data, status))
        records.append(
            SegmentRecord(
                data.segment.id,
                WAY_ID,
                edge.id,
                EDGE_M,
                1,
                15,
                len(data.intensity),
                status,
                reason,
                flags,
                0 if k in failed else 3,
                0.0 if k in failed else 1.25,
            )
        )
    workspace.update_manifest(records)
    workspace.mark_segmented()
    return workspace


def turned_left(points_m: FloatArray, offset_m: float) -> FloatArray:
    """A polyline (N, 2+) moved ``offset_m`` to its left (normal of the local direction)."""
    xy = np.asarray(points_m, dtype=np.float64)[:, :2]
    d = np.gradient(xy, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    left = np.column_stack([-d[:, 1], d[:, 0]])
    out = np.array(points_m, dtype=np.float64)
    out[:, :2] = xy + offset_m * left
    return out


def arc_angle(x_m: FloatArray, y_m: FloatArray) -> FloatArray:
    """Arc length along the way's circle of the points' foot (for locating samples)."""
    return np.asarray(np.arctan2(x_m, RADIUS_M - y_m) * RADIUS_M, dtype=np.float64)


def export_xodr(workspace: Workspace, out: Path) -> Path:
    """The map of the workspace, as ``lidar2xodr export`` writes it."""
    from lidar2xodr.pipeline import export_workspace

    export_workspace(workspace, out)
    return out
