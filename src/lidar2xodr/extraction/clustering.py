"""Step 4 (paper III-D): DBSCAN of the marking points into single markings.

Clusters longer than ``solid_min_length_m`` (12 m) are solid lines: they are cut into parts
of about ``part_length_m`` (6 m, one dash) along the cluster, marked ``solid`` and returned
as pre-connected chains (their order along the cluster). Clusters wider than
``max_width_m`` are not paint (vegetation, vehicles) and are dropped.

Directions here are principal axes (SVD); step 5 refits them with a RANSAC line.
Every direction is oriented towards +x of the segment frame (the driving direction of the
first timestep): the segment is one OSM edge, which does not turn by 90 degrees.

Speed: the per-cluster work is batched over all clusters (:class:`PointGroups`: points
sorted by cluster, segment-wise sums with ``np.add.reduceat``, principal axes from one
stacked ``np.linalg.eigh`` of the 3x3 covariances, quantiles from one sort); a Python loop
per cluster of small SVDs and percentiles cost more than DBSCAN itself. DBSCAN
(:func:`dbscan`) takes its neighbour pairs from one k-d tree query and its clusters from
the connected components of the core points: the labels of scikit-learn's ``DBSCAN``, at
half its time (issue 18: 0.25 against 0.57 s on the 34 segments of the 4 km Mid-70
benchmark, 0.8 against 2.2 s on the Horizon's).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from lidar2xodr.extraction.markings import voxel_groups
from lidar2xodr.model import FloatArray, IntArray, Marking

log = logging.getLogger(__name__)

# Not tuning (definitions and numerics; the tuning numbers are ExtractionConfig fields):
_QUANTILES = (0.1, 0.5, 0.9)  # the width is measured as the 10-90 % quantile range ...
_INNER_SHARE = 0.8  # ... which for a uniform band is 0.8 of its width (a consequence)
_DEGENERATE = 1e-9  # relative eigenvalue gap below which the axis comes from an SVD


@dataclass(frozen=True, slots=True)
class PointGroups:
    """Non-empty point groups stored back to back: ``points_m[starts[k]:starts[k] + counts[k]]``.

    ``owner``: (N,) group of each point. Built by :meth:`of`.
    """

    points_m: FloatArray
    starts: IntArray
    counts: IntArray
    owner: IntArray
    # :meth:`centred`, once: the directions and the markings of one grouping both need it
    _centred: list[tuple[FloatArray, list[FloatArray]]] = field(
        default_factory=list, init=False, repr=False, compare=False
    )

    @classmethod
    def of(cls, groups: Sequence[FloatArray]) -> PointGroups:
        """The groups (each (n_k, 3), n_k >= 1) concatenated."""
        counts = np.array([g.shape[0] for g in groups], dtype=np.int64)
        points = np.concatenate(groups) if groups else np.zeros((0, 3))
        return cls._from_counts(np.asarray(points, dtype=np.float64), counts)

    @classmethod
    def _from_counts(cls, points_m: FloatArray, counts: IntArray) -> PointGroups:
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        owner = np.repeat(np.arange(counts.shape[0], dtype=np.int64), counts)
        return cls(points_m, starts, counts, owner)

    def parts(self) -> list[FloatArray]:
        """The groups as (n_k, 3) views."""
        ends = (self.starts + self.counts).tolist()
        return [self.points_m[a:b] for a, b in zip(self.starts.tolist(), ends, strict=True)]

    def sums(self, values: FloatArray) -> FloatArray:
        """Per-group sums (K,) of (N,) values."""
        out: FloatArray = np.add.reduceat(values, self.starts)
        return out

    def centred(self) -> tuple[FloatArray, list[FloatArray]]:
        """Group means (K, 3) and the three centred coordinate columns (N,); read-only
        by convention (computed once per instance and shared)."""
        if not self._centred:
            cols = [np.ascontiguousarray(self.points_m[:, j]) for j in range(3)]
            mean = np.stack([self.sums(c) for c in cols], axis=1) / self.counts[:, None]
            centred = [c - mean[:, j].take(self.owner) for j, c in enumerate(cols)]
            self._centred.append((mean, centred))
        return self._centred[0]


def orient_rows(directions: FloatArray) -> FloatArray:
    """:func:`orient` of every row of (K, 3) directions."""
    norm = np.sqrt((directions * directions).sum(axis=1))
    d = directions / np.maximum(norm, 1e-12)[:, None]
    out: FloatArray = np.where(d[:, :1] < 0, -d, d)
    return out


def principal_directions(groups: PointGroups) -> FloatArray:
    """:func:`principal_direction` (K, 3) of every group, batched.

    Principal axis = eigenvector of the largest eigenvalue of the 3x3 scatter matrix (one
    stacked ``eigh``); groups whose two largest eigenvalues (nearly) coincide take the SVD.
    """
    k = groups.counts.shape[0]
    if k == 0:
        return np.zeros((0, 3))
    _, c = groups.centred()
    scatter = np.empty((k, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            scatter[:, i, j] = scatter[:, j, i] = groups.sums(c[i] * c[j])
    values, vectors = np.linalg.eigh(scatter)
    out = orient_rows(vectors[:, :, 2])
    degenerate = values[:, 2] - values[:, 1] <= _DEGENERATE * np.abs(values[:, 2])
    for g in np.flatnonzero(degenerate & (groups.counts >= 2)):
        start = groups.starts[g]
        out[g] = principal_direction(groups.points_m[start : start + groups.counts[g]])
    out[groups.counts < 2] = (1.0, 0.0, 0.0)
    return out


def markings_from_groups(
    groups: PointGroups, directions: FloatArray, solid: Sequence[bool]
) -> list[Marking]:
    """:func:`marking_from_points` of every group (directions (K, 3)), batched."""
    if groups.counts.size == 0:
        return []
    mean, c = groups.centred()
    own = groups.owner
    d = [np.ascontiguousarray(directions[:, j]) for j in range(3)]
    along = c[0] * d[0].take(own) + c[1] * d[1].take(own) + c[2] * d[2].take(own)
    lo = np.minimum.reduceat(along, groups.starts)
    hi = np.maximum.reduceat(along, groups.starts)
    side = np.stack([-d[1], d[0], np.zeros_like(d[0])], axis=1)
    side /= np.maximum(np.sqrt((side * side).sum(axis=1)), 1e-12)[:, None]
    across = c[0] * side[:, 0].take(own) + c[1] * side[:, 1].take(own)
    q_lo, q_mid, q_hi = _group_quantiles(groups, across)
    several = groups.counts > 1
    width = np.where(several, (q_hi - q_lo) / _INNER_SHARE, 0.0)
    q_mid = np.where(several, q_mid, 0.0)
    centre = mean + directions * ((lo + hi) / 2)[:, None] + side * q_mid[:, None]
    rows = zip(
        groups.parts(), centre, directions, (hi - lo).tolist(), width.tolist(), solid, strict=True
    )
    return [Marking(p, c, d, length, w, bool(s)) for p, c, d, length, w, s in rows]


def _group_quantiles(groups: PointGroups, values: FloatArray) -> list[FloatArray]:
    """10/50/90 % quantiles (K,) per group, numpy's default (linear) method.

    The points are ordered by value, then (stably) by group: the same order of values as
    ``np.lexsort((values, owner))``, 7x faster since the group sort is a radix sort.
    """
    by_value = np.argsort(values)
    ordered = values.take(by_value[stable_order(groups.owner.take(by_value))])
    n = groups.counts
    out = []
    for q in _QUANTILES:
        virtual = (n - 1) * q
        prev = np.floor(virtual)
        gamma = virtual - prev
        first = groups.starts + prev.astype(np.int64)
        a = ordered.take(first)
        b = ordered.take(np.minimum(first + 1, groups.starts + n - 1))
        diff = b - a
        out.append(np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma))
    return out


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
    end_m: float,
    end_axis_m: float,
    axis_min_m: float,
    leaf_size: int,
    voxel_m: float = 0.0,
) -> tuple[tuple[Marking, ...], tuple[tuple[int, ...], ...]]:
    """Markings and the chains of solid parts (indices into the markings, in order).

    ``voxel_m``: DBSCAN sees one point per voxel of this size (see :func:`dbscan_labels`);
    ``end_m``, ``end_axis_m``, ``axis_min_m``: the cluster ends of :func:`merge_collinear`.
    """
    if xyz_m.shape[0] < min_samples:
        return (), ()
    labels = dbscan_labels(
        xyz_m, eps_m=eps_m, min_samples=min_samples, voxel_m=voxel_m, leaf_size=leaf_size
    )
    labels = merge_collinear(
        xyz_m=xyz_m,
        labels=labels,
        gap_m=merge_gap_m,
        lateral_m=merge_lateral_m,
        end_m=end_m,
        end_axis_m=end_axis_m,
        axis_min_m=axis_min_m,
    )
    clusters = _grouped(xyz_m, labels)
    directions = principal_directions(clusters)
    wholes = markings_from_groups(clusters, directions, [False] * clusters.counts.shape[0])
    long = [w.length_m > solid_min_length_m for w in wholes]
    part_points: list[list[FloatArray]] = [
        _split(w.points_m, directions[k], part_length_m, min_samples) if long[k] else []
        for k, w in enumerate(wholes)
    ]
    flat = [p for parts in part_points for p in parts]
    groups = PointGroups.of(flat)
    pieces = iter(markings_from_groups(groups, principal_directions(groups), [True] * len(flat)))
    markings: list[Marking] = []
    chains: list[tuple[int, ...]] = []
    for k, whole in enumerate(wholes):
        if long[k]:
            first = len(markings)
            markings.extend(next(pieces) for _ in part_points[k])
            chains.append(tuple(range(first, len(markings))))
        elif whole.width_m <= max_width_m:
            markings.append(whole)
    log.debug("%d markings, %d solid chains", len(markings), len(chains))
    return tuple(markings), tuple(chains)


def dbscan_labels(
    xyz_m: FloatArray, *, eps_m: float, min_samples: int, voxel_m: float, leaf_size: int
) -> NDArray[np.int64]:
    """The DBSCAN label (N,) of every point (:func:`dbscan`); -1 for noise.

    With ``voxel_m`` > 0 DBSCAN runs on one representative per occupied voxel (its first
    point) and every point takes its voxel's label. DBSCAN's cost grows with the number of
    neighbour pairs, i.e. with the square of the density: a Horizon segment's 24 000
    marking points have 42 neighbours each within 0.35 m. Voxels of 0.08 m (a quarter of
    ``eps_m``) keep 14 400 of them; on the benchmark segments the clusters are the same
    (adjusted Rand index 1.000 Horizon, 0.994 Mid-70, where a few sparse far points turn
    to noise), at less than half the time. Sparse points are their own voxel: DBSCAN
    sees them unchanged. ``leaf_size``: of the k-d tree (speed only).
    """
    if voxel_m <= 0.0:
        return dbscan(xyz_m, eps_m=eps_m, min_samples=min_samples, leaf_size=leaf_size)
    voxel, first, _ = voxel_groups(xyz_m, voxel_m)
    labels = dbscan(xyz_m[first], eps_m=eps_m, min_samples=min_samples, leaf_size=leaf_size)
    out: NDArray[np.int64] = labels.take(voxel)
    return out


def dbscan(
    xyz_m: FloatArray, *, eps_m: float, min_samples: int, leaf_size: int
) -> NDArray[np.int64]:
    """DBSCAN (Ester et al., KDD 1996) labels (N,), -1 for noise: exactly those of
    ``sklearn.cluster.DBSCAN(eps_m, min_samples=min_samples).fit_predict(xyz_m)``.

    A core point has at least ``min_samples`` points (itself included) within ``eps_m``;
    a cluster is a connected component of the core points under that distance, numbered in
    the order of its first point; a border point (not core, within ``eps_m`` of a core
    point) joins the lowest-numbered cluster it touches, as scikit-learn's expansion of
    the clusters in that order leaves it. Every decision is a function of the point set
    and its order alone, not of the tree's traversal.
    """
    n = xyz_m.shape[0]
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    tree = cKDTree(xyz_m, leafsize=leaf_size, balanced_tree=False)
    pairs = tree.query_pairs(eps_m, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    core = np.bincount(i, minlength=n) + np.bincount(j, minlength=n) + 1 >= min_samples
    core_i, core_j = core.take(i), core.take(j)
    both = core_i & core_j
    component = _components(n, i[both], j[both])
    cores = np.flatnonzero(core)
    found, first = np.unique(component[cores], return_index=True)
    number = np.empty(int(component.max()) + 1, dtype=np.int64)
    number[found[np.argsort(first)]] = np.arange(found.size)
    labels[cores] = number[component[cores]]
    lowest = np.full(n, n, dtype=np.int64)
    for source, target, touch in ((i, j, core_i & ~core_j), (j, i, core_j & ~core_i)):
        np.minimum.at(lowest, target[touch], labels[source[touch]])
    border = lowest < n
    labels[border] = lowest[border]
    return labels


def _components(n: int, i: IntArray, j: IntArray) -> IntArray:
    """Connected component (n,) of every node of the undirected graph with edges (i, j).

    The CSR rows are filled after one stable radix sort of the sources; the columns within a
    row stay unsorted, which the traversal does not need: building it from (i, j) pairs
    would also sort every row (the graph of DBSCAN's pairs in half the time).
    """
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(i, minlength=n), out=indptr[1:])
    columns = j.take(stable_order(i)).astype(np.int32)
    graph = csr_matrix((np.ones(i.size), columns, indptr), shape=(n, n))
    _, component = connected_components(graph, directed=False)
    out: IntArray = component
    return out


def stable_order(keys: IntArray) -> IntArray:
    """``np.argsort(keys, kind="stable")`` of non-negative integers, as a radix sort.

    numpy sorts integers of 16 bits or less stably by radix (linear); wider ones by timsort.
    """
    small: NDArray[np.integer] = keys
    if keys.size and int(keys.max()) <= np.iinfo(np.int16).max and int(keys.min()) >= 0:
        small = keys.astype(np.int16)
    out: IntArray = np.argsort(small, kind="stable")
    return out


def _grouped(xyz_m: FloatArray, labels: NDArray[np.int64]) -> PointGroups:
    """Points of each cluster (labels >= 0) in label order, each in input order.

    One stable sort instead of a mask per cluster (quadratic in the cluster count).
    """
    valid = np.flatnonzero(labels >= 0)
    order = valid[stable_order(labels[valid])]
    cuts = np.flatnonzero(np.diff(labels[order])) + 1
    counts = np.diff(np.concatenate([[0], cuts, [order.size]])) if order.size else cuts
    return PointGroups._from_counts(xyz_m[order], counts.astype(np.int64))


def _members(xyz_m: FloatArray, labels: NDArray[np.int64]) -> list[FloatArray]:
    """Points of each cluster (labels >= 0) in label order, each in input order."""
    return _grouped(xyz_m, labels).parts()


def merge_collinear(
    *,
    xyz_m: FloatArray,
    labels: NDArray[np.int64],
    gap_m: float,
    lateral_m: float,
    end_m: float,
    end_axis_m: float,
    axis_min_m: float,
) -> NDArray[np.int64]:
    """Labels with collinear fragments of one painted line joined (beyond the paper).

    Sparse Livox scans break a dash or a solid line into pieces of decimetres to metres.
    Each cluster gets two ends (mean of the points within ``end_m`` of its extremes) with a
    local direction (principal axis of the points within ``end_axis_m`` of the end, so
    curved solid lines keep merging; only when they spread over ``axis_min_m``). Two ends
    join their clusters when they are at most ``gap_m`` apart and each lies within
    ``lateral_m`` of the other's local axis (the axis of the longer end alone when the other
    cluster is too short to have a direction). The gap of a dashed line (12 m) is far above
    ``gap_m``: dashes stay apart.
    """
    ids = np.flatnonzero(np.bincount(labels[labels >= 0]))  # np.unique of small labels
    if ids.size < 2:
        return labels
    ends, axes, spans = _cluster_ends(
        _grouped(xyz_m, labels), end_m=end_m, end_axis_m=end_axis_m, axis_min_m=axis_min_m
    )
    owner = np.arange(ends.shape[0]) // 2  # ends 2k (low) and 2k + 1 (high) of cluster k
    pairs = cKDTree(ends).query_pairs(gap_m, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    # an end without a direction of its own (span below axis_min_m) imposes no offset
    off_a = np.where(spans[a] >= axis_min_m, _off_axis(ends[a], axes[a], ends[b]), 0.0)
    off_b = np.where(spans[b] >= axis_min_m, _off_axis(ends[b], axes[b], ends[a]), 0.0)
    join = (
        (owner[a] != owner[b])
        & (_larger(spans[a], spans[b]) >= axis_min_m)
        & (_larger(off_a, off_b) <= lateral_m)
    )
    roots = _lowest_linked(ids.size, owner[a[join]], owner[b[join]])
    lookup = np.full(int(labels.max()) + 1, -1, dtype=np.int64)
    lookup[ids] = ids[roots]
    out: NDArray[np.int64] = np.where(labels >= 0, lookup[np.maximum(labels, 0)], -1)
    return out


def _cluster_ends(
    clusters: PointGroups, *, end_m: float, end_axis_m: float, axis_min_m: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Both ends of every cluster: points (2K, 3), local unit axes (2K, 3), the lengths
    (2K,) those axes rest on; rows 2k and 2k + 1 are the low and high end of cluster k."""
    k = clusters.counts.shape[0]
    direction = principal_directions(clusters)
    _, c = clusters.centred()
    own = clusters.owner
    along = sum(c[j] * np.ascontiguousarray(direction[:, j]).take(own) for j in range(3))
    extremes = (
        np.minimum.reduceat(along, clusters.starts),
        np.maximum.reduceat(along, clusters.starts),
    )
    ends = np.empty((2 * k, 3))
    spans = np.zeros(2 * k)
    near_ends: list[tuple[NDArray[np.bool_], IntArray]] = []
    for e, extreme in enumerate(extremes):
        off = np.abs(along - extreme.take(own))
        ends[e::2] = _tip_means(clusters, off <= end_m)
        near = off <= end_axis_m
        top = np.maximum.reduceat(np.where(near, along, -np.inf), clusters.starts)
        bottom = np.minimum.reduceat(np.where(near, along, np.inf), clusters.starts)
        spans[e::2] = top - bottom
        near_ends.append((near, np.flatnonzero(spans[e::2] >= axis_min_m)))
    return ends, _end_axes(clusters, direction, near_ends), spans


def _tip_means(clusters: PointGroups, tip: NDArray[np.bool_]) -> FloatArray:
    """Per cluster the mean (K, 3) of its points flagged in ``tip`` (N,)."""
    k = clusters.counts.shape[0]
    index = np.flatnonzero(tip)
    who = clusters.owner.take(index)
    columns = [np.bincount(who, clusters.points_m[index, j], k) for j in range(3)]
    out: FloatArray = np.stack(columns, axis=1) / np.bincount(who, minlength=k)[:, None]
    return out


def _end_axes(
    clusters: PointGroups,
    direction: FloatArray,
    near_ends: list[tuple[NDArray[np.bool_], IntArray]],
) -> FloatArray:
    """Local axes (2K, 3) of both ends: the principal axis of the points ``near`` (N,) each
    end of the ``wide`` clusters, the cluster's ``direction`` (K, 3) elsewhere.

    Both ends in one :func:`principal_directions` call (its groups are independent).
    """
    k = clusters.counts.shape[0]
    axes = np.repeat(direction, 2, axis=0)
    points: list[FloatArray] = []
    counts: list[IntArray] = []
    rows: list[IntArray] = []
    for e, (near, wide) in enumerate(near_ends):
        listed = np.zeros(k, dtype=bool)
        listed[wide] = True
        pick = np.flatnonzero(near & listed.take(clusters.owner))
        points.append(clusters.points_m[pick])
        counts.append(np.bincount(clusters.owner.take(pick), minlength=k)[wide])
        rows.append(2 * wide + e)
    row = np.concatenate(rows)
    if row.size:
        sub = PointGroups._from_counts(np.concatenate(points), np.concatenate(counts))
        axes[row] = principal_directions(sub)
    return axes


def _off_axis(origin: FloatArray, axis: FloatArray, point: FloatArray) -> FloatArray:
    """Distances (P,) of (P, 3) points from the lines through ``origin`` along unit ``axis``.

    Row-wise sums in the order of a 3-vector dot product, so each equals
    ``np.linalg.norm(rel - (rel @ axis) * axis)`` of its row.
    """
    rel = point - origin
    along = (rel[:, 0] * axis[:, 0] + rel[:, 1] * axis[:, 1]) + rel[:, 2] * axis[:, 2]
    perp = rel - along[:, None] * axis
    out: FloatArray = np.sqrt(
        (perp[:, 0] * perp[:, 0] + perp[:, 1] * perp[:, 1]) + perp[:, 2] * perp[:, 2]
    )
    return out


def _larger(first: FloatArray, second: FloatArray) -> FloatArray:
    """Python's ``max(first, second)`` per element (the first unless the second is larger)."""
    out: FloatArray = np.where(second > first, second, first)
    return out


def _lowest_linked(count: int, a: IntArray, b: IntArray) -> IntArray:
    """For each of ``count`` nodes the lowest node connected to it by the edges (a, b)."""
    component = _components(count, a, b)
    lowest = np.full(count, count, dtype=np.int64)
    np.minimum.at(lowest, component, np.arange(count, dtype=np.int64))
    out: IntArray = lowest.take(component)
    return out


def _split(
    points_m: FloatArray, direction: FloatArray, part_length_m: float, min_points: int
) -> list[FloatArray]:
    """Points of the parts of about ``part_length_m`` along the axis of a long cluster."""
    along = (points_m - mean_rows(points_m)) @ direction
    lo, hi = float(along.min()), float(along.max())
    count = max(2, round((hi - lo) / part_length_m))
    edges = np.linspace(lo, hi, count + 1)
    index = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, count - 1)
    # one stable sort by part instead of a mask per part: each part keeps the points' order
    ordered = points_m[stable_order(index)]
    ends = np.cumsum(np.bincount(index, minlength=count)).tolist()
    parts = [ordered[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
    return [p for p in parts if p.shape[0] >= min_points]
