"""Step 1 (paper III-C): de-skew every point and accumulate it in the segment frame.

Each point gets the vehicle pose at its own acquisition time (Livox frames last ~100 ms; at
32 m/s a frame spans 3.2 m): position interpolated linearly, rotation by slerp between the
two neighbouring 100 Hz poses. The chain is segment <- map <- base_link <- sensor, with
segment <- map = ``segment.origin.inverse()``.

The poses are moved into the segment frame once (a few hundred poses) and interpolated
there: a constant left factor commutes with slerp, so this equals interpolating in the map
frame and is cheaper and numerically tighter (segment coordinates are small).

Only the points used later are de-skewed (:func:`points_to_accumulate`); the vehicle's own
track in the segment frame (:func:`vehicle_track`) serves the ground axis (step 2) and the
guide and road checks of step 8.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.extraction.markings import select_markings
from lidar2xodr.geo import interpolate_poses as geo_interpolate
from lidar2xodr.geo import quat_multiply
from lidar2xodr.model import FloatArray, IntArray, PoseSeries, Transform, quat_to_matrix

log = logging.getLogger(__name__)


def rotate_points(points_m: FloatArray, rot: FloatArray) -> FloatArray:
    """(N, 3) points times the transpose of one (3, 3) rotation, without BLAS.

    OpenBLAS' threaded gemm is pathologically slow for (N, 3) x (3, 3) on a loaded machine
    (measured 0.33 s against 0.03 s for this einsum on 430 k points).
    """
    out: FloatArray = np.einsum("nj,ij->ni", points_m, rot)
    return out


def dot_rows(points_m: FloatArray, vector: FloatArray) -> FloatArray:
    """(N,) dot products of (N, 3) rows with one (3,) vector, without BLAS."""
    out: FloatArray = (
        points_m[:, 0] * vector[0] + points_m[:, 1] * vector[1] + points_m[:, 2] * vector[2]
    )
    return out


def poses_in_frame(*, poses: PoseSeries, frame: Transform) -> tuple[FloatArray, FloatArray]:
    """Positions (N, 3) and rotations (N, 4) of the poses in ``frame`` (frame <- map)."""
    position = frame.apply(poses.position_m)
    turn = np.broadcast_to(frame.rotation_xyzw, poses.rotation_xyzw.shape)
    rotation = quat_multiply(turn, poses.rotation_xyzw)
    return position, rotation


def interpolate_poses(
    *, time_ns: IntArray, pose_time_ns: IntArray, position_m: FloatArray, rotation_xyzw: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Pose at each ``time_ns``: linear position, slerp rotation; clamped to the pose span.

    Returns positions (N, 3) and unit quaternions (N, 4).
    """
    return geo_interpolate(PoseSeries(pose_time_ns, position_m, rotation_xyzw), time_ns)


def rotate(quat_xyzw: FloatArray, vectors: FloatArray) -> FloatArray:
    """Rotate (N, 3) vectors by (N, 4) unit quaternions: v + 2w(q x v) + 2q x (q x v)."""
    q = quat_xyzw[:, :3]
    w = quat_xyzw[:, 3:4]
    cross = 2.0 * np.cross(q, vectors)
    out: FloatArray = vectors + w * cross + np.cross(q, cross)
    return out


def points_to_accumulate(
    intensity: NDArray[np.float32], *, sample_points: int, threshold: float, diffuse_scale: float
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Indices of the points worth de-skewing, and which of them form the ground sample.

    Only two kinds of points are ever used after step 1 (paper III-C): marking candidates
    (reflectivity at or above ``threshold``, the lower of the two thresholds, ~5 % of a
    motorway cloud) and the points the ground planes are fitted to. RANSAC draws
    ``ground_subsample`` points per window anyway, so the planes come from an even stride of
    the cloud (``sample_points``, default 40 k; every point when the cloud is smaller). The
    ground test (inlier or below) is then applied to the candidates only: the result for
    them is the paper's, at a fraction of the cost (the Horizon's 1 M points per 5 s).
    """
    count = intensity.shape[0]
    stride = max(1, -(-count // sample_points))
    wanted = select_markings(intensity=intensity, threshold=threshold, diffuse_scale=diffuse_scale)
    wanted[::stride] = True
    keep: IntArray = np.flatnonzero(wanted)
    return keep, keep % stride == 0


def vehicle_track(*, poses: PoseSeries, to_segment: Transform) -> tuple[FloatArray, FloatArray]:
    """Vehicle positions (P, 3) and forward unit vectors (P, 3) in the segment frame.

    ``to_segment``: segment <- map (``segment.origin.inverse()``).
    """
    position = to_segment.apply(poses.position_m)
    forward_map = quat_to_matrix(poses.rotation_xyzw)[:, :, 0]
    forward = to_segment.apply(forward_map) - to_segment.apply(np.zeros((1, 3)))
    return position, forward


def accumulate(
    *,
    xyz_sensor_m: NDArray[np.float32],
    time_ns: IntArray,
    poses: PoseSeries,
    extrinsic: Transform,
    origin: Transform,
    grid_ns: int,
    grid_min_points: int,
) -> FloatArray:
    """All points (N, 3) float64 in the segment frame, each de-skewed at its own time.

    ``poses``: base_link in the map frame; ``extrinsic``: base_link <- sensor;
    ``origin``: map <- segment. Points outside the pose span take the nearest pose.
    From ``grid_min_points`` points on, the transforms are slerped on a grid of
    ``grid_ns`` (1 ms) and blended linearly between its nodes (:func:`_accumulate_on_grid`).
    """
    position, rotation = poses_in_frame(poses=poses, frame=origin.inverse())
    if log.isEnabledFor(logging.DEBUG):
        early, late = time_ns < poses.time_ns[0], time_ns > poses.time_ns[-1]
        outside = int(np.count_nonzero(early | late))
        log.debug("%d points outside the pose span take the nearest pose", outside)
    if time_ns.shape[0] < grid_min_points or len(poses) < 2:
        ext_rot = quat_to_matrix(extrinsic.rotation_xyzw)
        base = rotate_points(np.asarray(xyz_sensor_m, dtype=np.float64), ext_rot)
        base += extrinsic.translation_m
        pos, quat = interpolate_poses(
            time_ns=time_ns,
            pose_time_ns=poses.time_ns,
            position_m=position,
            rotation_xyzw=rotation,
        )
        return rotate(quat, base) + pos
    grid = _grid_transforms(
        time_ns,
        pose_time_ns=poses.time_ns,
        position_m=position,
        rotation_xyzw=rotation,
        extrinsic=extrinsic,
        grid_ns=grid_ns,
    )
    return _accumulate_on_grid(np.asarray(xyz_sensor_m), time_ns, grid)


@dataclass(frozen=True, slots=True)
class _Grid:
    """Segment <- sensor transforms at time nodes: a 1 ms grid plus every pose time.

    ``cell_ns``: the grid step (1 ms); ``nodes_ns``: (K + 1,) sorted node times; ``span_ns``:
    (K,) float node intervals; ``rot``: (9, K + 1) rotation entries (row-major) per node,
    ``rot_step``: (9, K) their change to the next node; ``shift``/``shift_step``: the same
    for the translation ``R(t) · t_ext + p(t)`` (3 rows). ``cell_node``: (C,) node index of
    each 1 ms grid node; ``cell_split_ns``: (C,) time of the one pose node inside each grid
    cell (int64 max when none); both empty when a cell holds more than one pose (then a
    searchsorted is used).
    """

    cell_ns: int
    nodes_ns: IntArray
    cell_node: IntArray
    cell_split_ns: IntArray
    span_ns: FloatArray
    rot: FloatArray
    rot_step: FloatArray
    shift: FloatArray
    shift_step: FloatArray


def _grid_transforms(
    time_ns: IntArray,
    *,
    pose_time_ns: IntArray,
    position_m: FloatArray,
    rotation_xyzw: FloatArray,
    extrinsic: Transform,
    grid_ns: int,
) -> _Grid:
    """Interpolate the poses onto the nodes and fold the extrinsic into each node.

    The pose times are nodes too, so no node interval straddles a pose: positions stay
    exactly piecewise linear (INS positions jitter; a blend across a pose would cut the
    corner by millimetres).
    """
    t_lo = int(max(time_ns.min(), pose_time_ns[0]))
    t_hi = int(min(time_ns.max(), pose_time_ns[-1]))
    grid = np.arange(t_lo, t_hi, grid_ns, dtype=np.int64)
    inner = pose_time_ns[(pose_time_ns > t_lo) & (pose_time_ns < t_hi)]
    nodes = np.sort(np.concatenate([grid, inner, [t_lo, max(t_hi, t_lo + 1)]]))
    nodes = nodes[np.concatenate([[True], nodes[1:] != nodes[:-1]])]  # np.unique, 5x faster
    grid_p, grid_q = interpolate_poses(
        time_ns=nodes, pose_time_ns=pose_time_ns, position_m=position_m, rotation_xyzw=rotation_xyzw
    )
    grid_r = quat_to_matrix(grid_q)  # (K + 1, 3, 3) segment <- base_link
    ext_rot = quat_to_matrix(extrinsic.rotation_xyzw)
    combined = np.einsum("kij,jl->kil", grid_r, ext_rot).reshape(-1, 9).T.copy()
    shift = (np.einsum("kij,j->ki", grid_r, extrinsic.translation_m) + grid_p).T.copy()
    cell_node, cell_split = _cells(grid, nodes)
    return _Grid(
        cell_ns=grid_ns,
        nodes_ns=nodes,
        cell_node=cell_node,
        cell_split_ns=cell_split,
        span_ns=np.diff(nodes).astype(np.float64),
        rot=combined,
        rot_step=np.diff(combined, axis=1),
        shift=shift,
        shift_step=np.diff(shift, axis=1),
    )


def _cells(grid: IntArray, nodes: IntArray) -> tuple[IntArray, IntArray]:
    """Per 1 ms grid cell: its first node and the time of a pose node inside it."""
    empty = np.zeros(0, dtype=np.int64)
    if grid.size == 0:
        return empty, empty
    first = np.searchsorted(nodes, grid)
    inside = np.diff(np.append(first, nodes.shape[0] - 1)) - 1
    if int(inside.max()) > 1:
        return empty, empty
    split = np.full(grid.shape[0], np.iinfo(np.int64).max, dtype=np.int64)
    split[inside == 1] = nodes[first[inside == 1] + 1]
    return first.astype(np.int64), split


def _node_index(clipped_ns: IntArray, grid: _Grid) -> IntArray:
    """``searchsorted(nodes, t, side="right") - 1`` by an integer division into 1 ms cells."""
    if grid.cell_node.size == 0:
        out: IntArray = np.searchsorted(grid.nodes_ns, clipped_ns, side="right") - 1
        return out
    cell = np.minimum((clipped_ns - grid.nodes_ns[0]) // grid.cell_ns, grid.cell_node.shape[0] - 1)
    index: IntArray = grid.cell_node.take(cell) + (clipped_ns >= grid.cell_split_ns.take(cell))
    return index


def _accumulate_on_grid(
    xyz_sensor_m: NDArray[np.floating], time_ns: IntArray, grid: _Grid
) -> FloatArray:
    """Same result as the per-point interpolation, faster: transforms lerped between nodes.

    Between two 1 ms grid nodes the vehicle turns by at most yaw rate x 1 ms (5e-4 rad at a
    ramp's 0.5 rad/s); a linear blend of the two matrices deviates from the slerp by the
    square of that (< 1e-7, 6 micrometres at 60 m). Positions are exact (linear between
    poses, and every pose is a node). Column arithmetic on contiguous (N,) arrays: no
    (N, 3) x (3, 3) products (slow BLAS here) and no (N, 3, 3) temporaries.

    Time-sorted points (the usual case: frames in order) fetch the node entries with
    ``np.repeat`` over the runs of points per node interval (2x faster than a gather);
    other orders take the same values by index.
    """
    nodes = grid.nodes_ns
    count = grid.span_ns.shape[0]
    if bool(np.all(time_ns[1:] >= time_ns[:-1])):
        starts = np.searchsorted(time_ns, nodes[1:count], side="left")
        runs = np.diff(np.concatenate([[0], starts, [time_ns.shape[0]]]))

        def fetch(table: NDArray[Any]) -> NDArray[Any]:
            return np.repeat(table[:count], runs)

        # offsets below one node interval (< 2^24 ns) are exact in float32
        u32 = (time_ns - fetch(nodes)).astype(np.float32)
        u32 /= fetch(grid.span_ns.astype(np.float32))
        np.clip(u32, 0.0, 1.0, out=u32)
    else:
        clipped = np.clip(time_ns, nodes[0], nodes[-1])
        k = np.clip(_node_index(clipped, grid), 0, count - 1)

        def fetch(table: NDArray[Any]) -> NDArray[Any]:
            return table.take(k)

        u = (clipped - nodes.take(k)).astype(np.float32)
        u32 = u / grid.span_ns.astype(np.float32).take(k)
    cols32 = [np.ascontiguousarray(xyz_sensor_m[:, j], dtype=np.float32) for j in range(3)]
    # float32 input: widened once (exactly, as the float64 x float32 products would cast
    # them); contiguous float64 columns make each of the nine products a same-type loop
    exact = xyz_sensor_m.dtype == np.float32
    source = cols32 if exact else [xyz_sensor_m[:, j] for j in range(3)]
    cols = [np.ascontiguousarray(c, dtype=np.float64) for c in source]
    rot_step = grid.rot_step.astype(np.float32)
    shift_step = grid.shift_step.astype(np.float32)
    out = np.empty((time_ns.shape[0], 3))
    for i in range(3):
        # node transform in float64; the change towards the next node (below 0.1 m for
        # 1 ms) in float32: its rounding is below 1e-8 m
        acc = fetch(grid.shift[i])
        step = fetch(shift_step[i])
        for j in range(3):
            e = 3 * i + j
            term = fetch(grid.rot[e])
            term *= cols[j]
            acc += term
            term32 = fetch(rot_step[e])
            term32 *= cols32[j]
            step += term32
        step *= u32
        np.add(acc, step, out=out[:, i])
    return out
