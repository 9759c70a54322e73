"""Step 4 (paper III-D): DBSCAN of the marking points into single markings.

Clusters longer than ``solid_min_length_m`` (12 m) are solid lines: they are cut into parts
of about ``part_length_m`` (6 m, one dash) along the cluster, marked ``solid`` and returned
as pre-connected chains (their order along the cluster). Clusters wider than
``max_width_m`` are not paint (vegetation, vehicles) and are dropped.

Directions here are principal axes (SVD); step 5 refits them with a RANSAC line.
Every direction is oriented towards +x of the segment frame (the driving direction of the
first timestep): the segment is one OSM edge, which does not turn by 90 degrees.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from sklearn.cluster import DBSCAN

from lidar2xodr.model import FloatArray, Marking

log = logging.getLogger(__name__)

_INNER_SHARE = 0.8  # the 10-90 % quantile range of a uniform band is 0.8 of its width
_UP = np.array([0.0, 0.0, 1.0])
_END_M = 0.5  # points this close to a cluster's extreme form its end
_END_AXIS_M = 4.0  # points this close to the extreme give the end's local direction
_AXIS_MIN_M = 1.0  # a local direction needs points spread over at least this length


def mean_rows(points_m: FloatArray) -> FloatArray:
    """``points_m.mean(axis=0)`` (same sum and division) without its Python overhead."""
    out: FloatArray = np.add.reduce(points_m, axis=0) / points_m.shape[0]
    return out


def principal_direction(points_m: FloatArray) -> FloatArray:
    """Unit principal axis (3,) of (N, 3) points, oriented towards +x."""
    if points_m.shape[0] < 2:
        return np.array([1.0, 0.0, 0.0])
    _, _, vt = np.linalg.svd(points_m - mean_rows(points_m), full_matrices=False)
    return orient(vt[0])


def orient(direction: FloatArray) -> FloatArray:
    """``direction`` flipped to point towards +x of the segment frame, unit length."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / max(float(np.sqrt(d @ d)), 1e-12)
    out: FloatArray = -d if d[0] < 0 else d
    return out


def marking_from_points(points_m: FloatArray, direction: FloatArray, *, solid: bool) -> Marking:
    """A :class:`Marking`: centre = middle of the extent along ``direction``.

    Along the stripe the midpoint of the extent, not the mean: point density falls with
    range, so the mean leans towards the sensor. Across it the median, and the width is the
    10-90 % quantile range / 0.8 (that of a uniformly painted band): both robust to bright
    returns beside the paint (seen on the simulator next to a right edge line without
    shoulder, which moved the mean by 7 cm and doubled a std-based width).
    """
    mean = mean_rows(points_m)
    rel = points_m - mean
    along = rel @ direction
    lo, hi = float(along.min()), float(along.max())
    side = np.array([-direction[1], direction[0], 0.0])  # up x direction
    side /= max(float(np.sqrt(side @ side)), 1e-12)
    across = rel @ side
    if points_m.shape[0] > 1:
        q_lo, q_mid, q_hi = np.percentile(across, [10.0, 50.0, 90.0])
        width = float(q_hi - q_lo) / _INNER_SHARE
    else:
        q_mid, width = 0.0, 0.0
    centre = mean + direction * (lo + hi) / 2 + side * float(q_mid)
    return Marking(points_m, centre, direction, hi - lo, width, solid)


def cluster_markings(
    *,
    xyz_m: FloatArray,
    eps_m: float,
    min_samples: int,
    solid_min_length_m: float,
    part_length_m: float,
    max_width_m: float,
    merge_gap_m: float,
    merge_lateral_m: float,
) -> tuple[tuple[Marking, ...], tuple[tuple[int, ...], ...]]:
    """Markings and the chains of solid parts (indices into the markings, in order)."""
    if xyz_m.shape[0] < min_samples:
        return (), ()
    labels = DBSCAN(eps=eps_m, min_samples=min_samples).fit_predict(xyz_m)
    labels = merge_collinear(
        xyz_m=xyz_m, labels=labels, gap_m=merge_gap_m, lateral_m=merge_lateral_m
    )
    markings: list[Marking] = []
    chains: list[tuple[int, ...]] = []
    for points in _members(xyz_m, labels):
        direction = principal_direction(points)
        whole = marking_from_points(points, direction, solid=False)
        if whole.length_m > solid_min_length_m:
            parts = _split(points, direction, part_length_m, min_samples)
            first = len(markings)
            markings.extend(parts)
            chains.append(tuple(range(first, len(markings))))
        elif whole.width_m <= max_width_m:
            markings.append(whole)
    log.debug("%d markings, %d solid chains", len(markings), len(chains))
    return tuple(markings), tuple(chains)


def _members(xyz_m: FloatArray, labels: NDArray[np.int64]) -> list[FloatArray]:
    """Points of each cluster (labels >= 0) in label order, each in input order.

    One stable sort instead of a mask per cluster (quadratic in the cluster count).
    """
    valid = np.flatnonzero(labels >= 0)
    order = valid[np.argsort(labels[valid], kind="stable")]
    sorted_labels = labels[order]
    cuts = np.flatnonzero(np.diff(sorted_labels)) + 1
    return np.split(xyz_m[order], cuts) if order.size else []


def merge_collinear(
    *, xyz_m: FloatArray, labels: NDArray[np.int64], gap_m: float, lateral_m: float
) -> NDArray[np.int64]:
    """Labels with collinear fragments of one painted line joined (beyond the paper).

    Sparse Livox scans break a dash or a solid line into pieces of decimetres to metres.
    Each cluster gets two ends (mean of the points within ``_END_M`` of its extremes) with a
    local direction (principal axis of the points within ``_END_AXIS_M`` of the end, so
    curved solid lines keep merging). Two ends join their clusters when they are at most
    ``gap_m`` apart and each lies within ``lateral_m`` of the other's local axis (the axis of
    the longer end alone when the other cluster is too short to have a direction). The gap
    of a dashed line (12 m) is far above ``gap_m``: dashes stay apart.
    """
    ids = np.unique(labels[labels >= 0])
    if ids.size < 2:
        return labels
    ends, axes, spans, owner = [], [], [], []
    for k, members in enumerate(_members(xyz_m, labels)):
        for end, axis, span in _cluster_ends(members):
            ends.append(end)
            axes.append(axis)
            spans.append(span)
            owner.append(k)
    end_arr, axis_arr = np.array(ends), np.array(axes)
    parent = np.arange(ids.size)
    for a, b in cKDTree(end_arr).query_pairs(gap_m):
        if owner[a] == owner[b]:
            continue
        offsets = [
            _off_axis(end_arr[a], axis_arr[a], end_arr[b]) if spans[a] >= _AXIS_MIN_M else 0.0,
            _off_axis(end_arr[b], axis_arr[b], end_arr[a]) if spans[b] >= _AXIS_MIN_M else 0.0,
        ]
        if max(spans[a], spans[b]) >= _AXIS_MIN_M and max(offsets) <= lateral_m:
            ra, rb = _root(parent, owner[a]), _root(parent, owner[b])
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([_root(parent, k) for k in range(ids.size)])
    lookup = np.full(int(labels.max()) + 1, -1, dtype=np.int64)
    lookup[ids] = ids[roots]
    out: NDArray[np.int64] = np.where(labels >= 0, lookup[np.maximum(labels, 0)], -1)
    return out


def _cluster_ends(points_m: FloatArray) -> list[tuple[FloatArray, FloatArray, float]]:
    """Both ends of a cluster: point, local unit axis and the length that axis rests on."""
    direction = principal_direction(points_m)
    along = (points_m - mean_rows(points_m)) @ direction
    lo, hi = float(along.min()), float(along.max())
    out = []
    for extreme in (lo, hi):
        tip = points_m[np.abs(along - extreme) <= _END_M]
        near = points_m[np.abs(along - extreme) <= _END_AXIS_M]
        near_along = (near - mean_rows(near)) @ direction
        span = float(near_along.max() - near_along.min()) if near.shape[0] > 1 else 0.0
        axis = principal_direction(near) if span >= _AXIS_MIN_M else direction
        out.append((mean_rows(tip), axis, span))
    return out


def _off_axis(origin: FloatArray, axis: FloatArray, point: FloatArray) -> float:
    rel = point - origin
    return float(np.linalg.norm(rel - (rel @ axis) * axis))


def _root(parent: NDArray[np.int64], k: int) -> int:
    while parent[k] != k:
        parent[k] = parent[parent[k]]
        k = int(parent[k])
    return k


def _split(
    points_m: FloatArray, direction: FloatArray, part_length_m: float, min_points: int
) -> list[Marking]:
    """Cut a long cluster into parts of about ``part_length_m`` along its axis."""
    along = (points_m - mean_rows(points_m)) @ direction
    lo, hi = float(along.min()), float(along.max())
    count = max(2, round((hi - lo) / part_length_m))
    edges = np.linspace(lo, hi, count + 1)
    index = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, count - 1)
    parts: list[Marking] = []
    for k in range(count):
        members = points_m[index == k]
        if members.shape[0] >= min_points:
            parts.append(marking_from_points(members, principal_direction(members), solid=True))
    return parts
