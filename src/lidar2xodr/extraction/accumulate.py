"""Step 1 (paper III-C): de-skew every point and accumulate it in the segment frame.

Each point gets the vehicle pose at its own acquisition time (Livox frames last ~100 ms; at
32 m/s a frame spans 3.2 m): position interpolated linearly, rotation by slerp between the
two neighbouring 100 Hz poses. The chain is segment <- map <- base_link <- sensor, with
segment <- map = ``segment.origin.inverse()``.

The poses are moved into the segment frame once (a few hundred poses) and interpolated
there: a constant left factor commutes with slerp, so this equals interpolating in the map
frame and is cheaper and numerically tighter (segment coordinates are small).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.model import FloatArray, IntArray, PoseSeries, Transform, quat_to_matrix

log = logging.getLogger(__name__)

_SLERP_LINEAR_BELOW = 1e-6  # sin(angle) below which slerp falls back to a normalised lerp
_GRID_NS = 1_000_000  # slerp grid of the fast path (1 ms)
_GRID_MIN_POINTS = 10_000  # below this many points the exact per-point slerp is cheap enough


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


def quat_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a * b`` of (..., 4) quaternions in x, y, z, w order."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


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
    if pose_time_ns.shape[0] == 1:
        n = time_ns.shape[0]
        return np.repeat(position_m, n, axis=0), np.repeat(rotation_xyzw, n, axis=0)
    index = np.searchsorted(pose_time_ns, time_ns, side="right") - 1
    index = np.clip(index, 0, pose_time_ns.shape[0] - 2)
    t0 = pose_time_ns[index]
    span = (pose_time_ns[index + 1] - t0).astype(np.float64)
    u = np.clip((time_ns - t0).astype(np.float64) / np.maximum(span, 1.0), 0.0, 1.0)
    p0, p1 = position_m[index], position_m[index + 1]
    position = p0 + u[:, None] * (p1 - p0)
    return position, _slerp(rotation_xyzw[index], rotation_xyzw[index + 1], u)


def _slerp(q0: FloatArray, q1: FloatArray, u: FloatArray) -> FloatArray:
    dot = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    angle = np.arccos(dot)
    sin_angle = np.sin(angle)
    small = sin_angle < _SLERP_LINEAR_BELOW
    safe = np.where(small, 1.0, sin_angle)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * angle) / safe)
    w1 = np.where(small, u, np.sin(u * angle) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    out: FloatArray = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


def rotate(quat_xyzw: FloatArray, vectors: FloatArray) -> FloatArray:
    """Rotate (N, 3) vectors by (N, 4) unit quaternions: v + 2w(q x v) + 2q x (q x v)."""
    q = quat_xyzw[:, :3]
    w = quat_xyzw[:, 3:4]
    cross = 2.0 * np.cross(q, vectors)
    out: FloatArray = vectors + w * cross + np.cross(q, cross)
    return out


def accumulate(
    *,
    xyz_sensor_m: NDArray[np.float32],
    time_ns: IntArray,
    poses: PoseSeries,
    extrinsic: Transform,
    origin: Transform,
) -> FloatArray:
    """All points (N, 3) float64 in the segment frame, each de-skewed at its own time.

    ``poses``: base_link in the map frame; ``extrinsic``: base_link <- sensor;
    ``origin``: map <- segment. Points outside the pose span take the nearest pose.
    """
    ext_rot = quat_to_matrix(extrinsic.rotation_xyzw)
    base = rotate_points(np.asarray(xyz_sensor_m, dtype=np.float64), ext_rot)
    base += extrinsic.translation_m
    position, rotation = poses_in_frame(poses=poses, frame=origin.inverse())
    outside = int(np.count_nonzero((time_ns < poses.time_ns[0]) | (time_ns > poses.time_ns[-1])))
    if outside:
        log.debug("%d points outside the pose span take the nearest pose", outside)
    if time_ns.shape[0] < _GRID_MIN_POINTS or len(poses) < 2:
        pos, quat = interpolate_poses(
            time_ns=time_ns,
            pose_time_ns=poses.time_ns,
            position_m=position,
            rotation_xyzw=rotation,
        )
        return rotate(quat, base) + pos
    return _accumulate_on_grid(base, time_ns, poses.time_ns, position, rotation)


def _accumulate_on_grid(
    base_m: FloatArray,
    time_ns: IntArray,
    pose_time_ns: IntArray,
    position_m: FloatArray,
    rotation_xyzw: FloatArray,
) -> FloatArray:
    """Same result, faster: slerp on a 1 ms grid, rotation matrices lerped between nodes.

    Between two grid nodes the vehicle turns by at most yaw rate x 1 ms (5e-4 rad at a
    ramp's 0.5 rad/s); a linear blend of the two matrices deviates from the slerp by the
    square of that (< 1e-7, 6 micrometres at 60 m). Positions stay exactly linear.
    """
    t_lo = int(max(time_ns.min(), pose_time_ns[0]))
    t_hi = int(min(time_ns.max(), pose_time_ns[-1]))
    grid = np.arange(t_lo, t_hi, _GRID_NS, dtype=np.int64)
    nodes = np.unique(np.append(grid, [t_lo, max(t_hi, t_lo + 1)]))
    _, grid_q = interpolate_poses(
        time_ns=nodes, pose_time_ns=pose_time_ns, position_m=position_m, rotation_xyzw=rotation_xyzw
    )
    grid_r = quat_to_matrix(grid_q).reshape(-1, 9)
    clipped = np.clip(time_ns, nodes[0], nodes[-1])
    k = np.clip(np.searchsorted(nodes, clipped, side="right") - 1, 0, nodes.shape[0] - 2)
    u = (clipped - nodes[k]).astype(np.float64) / (nodes[k + 1] - nodes[k]).astype(np.float64)
    r0 = grid_r[k]
    rot = (r0 + u[:, None] * (grid_r[k + 1] - r0)).reshape(-1, 3, 3)
    pos, _ = _positions(time_ns, pose_time_ns, position_m)
    out: FloatArray = np.einsum("nij,nj->ni", rot, base_m) + pos
    return out


def _positions(
    time_ns: IntArray, pose_time_ns: IntArray, position_m: FloatArray
) -> tuple[FloatArray, FloatArray]:
    index = np.searchsorted(pose_time_ns, time_ns, side="right") - 1
    index = np.clip(index, 0, pose_time_ns.shape[0] - 2)
    t0 = pose_time_ns[index]
    span = (pose_time_ns[index + 1] - t0).astype(np.float64)
    u = np.clip((time_ns - t0).astype(np.float64) / np.maximum(span, 1.0), 0.0, 1.0)
    p0 = position_m[index]
    return p0 + u[:, None] * (position_m[index + 1] - p0), u
