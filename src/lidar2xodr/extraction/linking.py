"""Step 5 (paper III-D): marking directions by a RANSAC 3D line, then the directed search.

From each marking centre ``c`` with search direction ``v``, candidate centres are looked up
in a ball of radius ``radius_m`` (half the regulatory lane width) around
``p_c = c + v·d`` for d = 3, 6, ... m up to ``max_distance_m`` (1.5 x the regulatory centre
distance, dash + gap). The first d with a candidate ends the search.

Choice among several candidates (documented deviation): half a lane width (1.875 m) is
close to the distance of the neighbouring stripe once ``v`` is a few degrees off, so the
candidate with the *smallest lateral offset to the search line* ``c + t·v`` wins, not the
nearest to ``p_c``. Candidates must lie ahead (t > 0), must not have a predecessor yet and
must not close a cycle. Among the candidates within ``lateral_m`` of the search line the
nearest ahead is taken (so fragments of one line are not skipped into parallel chains).
Candidates further than ``max_lateral_m`` from the search line are never taken (seen on the
simulator: a sparse right edge line 3.5 m beside a dashed line's end).

Stabilisation (paper eq. 1): once a marking was reached from a predecessor, its search
direction is ``v = γ·v*(i) + (1 - γ)·v*(i-1)`` (normalised), v* the RANSAC directions of
the marking and its predecessor. Everything is 3D. The ego trajectory is not used, so ego
lane changes do not create wrong links.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.extraction.clustering import (
    PointGroups,
    markings_from_groups,
    mean_rows,
    orient,
    orient_rows,
    principal_directions,
)
from lidar2xodr.model import FloatArray, IntArray, Marking

log = logging.getLogger(__name__)


def fit_line_ransac(
    points_m: FloatArray,
    *,
    iterations: int,
    inlier_m: float,
    score_points: int,
    rng: np.random.Generator,
) -> FloatArray:
    """Unit direction (3,) of the best RANSAC line through (N, 3) points, oriented to +x.

    All point-pair hypotheses are scored at once on an even stride of at most
    ``score_points`` (96) of the points (a Horizon dash has ~300: scoring them all cost more
    than DBSCAN, and 96 points rank 40 lines as well); the winner is refined by the
    principal axis of its inliers in that sample (direction noise ~ 0.015 m / 6 m / sqrt 96
    = 3e-4 rad for a dash).
    """
    n = points_m.shape[0]
    if n < 3:
        return orient(points_m[-1] - points_m[0]) if n == 2 else np.array([1.0, 0.0, 0.0])
    pairs = rng.integers(0, n, size=(iterations, 2))
    a, b = points_m[pairs[:, 0]], points_m[pairs[:, 1]]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    d = d / np.maximum(length, 1e-12)[:, None]
    sample = points_m[:: _score_stride(n, score_points)]
    inside = _line_distances2(sample, a, d) < inlier_m**2
    score = inside.sum(axis=0)
    score[length < 1e-6] = -1
    best = int(np.argmax(score))
    inliers = sample[inside[:, best]]
    if inliers.shape[0] < 3:
        return orient(d[best])
    _, _, vt = np.linalg.svd(inliers - mean_rows(inliers), full_matrices=False)
    return orient(vt[0])


def _line_distances2(points_m: FloatArray, origins: FloatArray, dirs: FloatArray) -> FloatArray:
    """(P, K) squared distances of P points to K lines (origin, unit direction).

    Expanded as |c - a|^2 - ((c - a)·d)^2 on centred coordinates with (P, K) column
    arithmetic: no (P, K, 3) temporaries (several times faster for a marking's points).
    """
    mean = mean_rows(points_m)
    c = points_m - mean
    a = origins - mean
    along = np.broadcast_to(-(a * dirs).sum(axis=1), (c.shape[0], a.shape[0]))
    sq = (c * c).sum(axis=1)[:, None] + (a * a).sum(axis=1)
    for j in range(3):
        cj = c[:, j : j + 1]
        along = along + cj * dirs[:, j]
        sq = sq - 2.0 * cj * a[:, j]
    out: FloatArray = sq - along * along
    return out


def with_ransac_directions(
    markings: tuple[Marking, ...],
    *,
    iterations: int,
    inlier_m: float,
    score_points: int,
    seed: int,
) -> tuple[Marking, ...]:
    """The markings with their RANSAC line direction (centre, length, width recomputed)."""
    rng = np.random.default_rng(seed)
    dirs = ransac_directions(
        [m.points_m for m in markings],
        iterations=iterations,
        inlier_m=inlier_m,
        score_points=score_points,
        rng=rng,
    )
    return rebuilt(markings, dirs)


def ransac_directions(
    points: list[FloatArray],
    *,
    iterations: int,
    inlier_m: float,
    score_points: int,
    rng: np.random.Generator,
) -> FloatArray:
    """:func:`fit_line_ransac` (M, 3) of every point set, batched over the sets.

    Same draws and scoring sample as one call per set in order; the scoring of all sets is
    one (hypotheses x sampled points) array, the inlier refinement one stacked
    eigen-decomposition.
    """
    out = np.zeros((len(points), 3))
    big, draws = [], []
    for k, p in enumerate(points):
        if p.shape[0] < 3:
            out[k] = fit_line_ransac(
                p, iterations=iterations, inlier_m=inlier_m, score_points=score_points, rng=rng
            )
        else:
            big.append(k)
            draws.append(rng.integers(0, p.shape[0], size=(iterations, 2)))
    if not big:
        return out
    groups = PointGroups.of([points[k] for k in big])
    pairs = np.stack(draws) + groups.starts[:, None, None]  # (B, K, 2) global indices
    a, b = groups.points_m[pairs[..., 0]], groups.points_m[pairs[..., 1]]
    d = b - a
    length = np.sqrt((d * d).sum(axis=2))
    d = d / np.maximum(length, 1e-12)[..., None]
    stride = [_score_stride(points[k].shape[0], score_points) for k in big]
    sample = PointGroups.of([points[k][::step] for k, step in zip(big, stride, strict=True)])
    inside = _grouped_line_distances2(sample, a, d) < inlier_m**2  # (K, N)
    score = np.add.reduceat(inside.astype(np.int64), sample.starts, axis=1).T
    score[length < 1e-6] = -1
    best = np.argmax(score, axis=1)
    rows = np.arange(len(big))
    keep = inside[best.take(sample.owner), np.arange(inside.shape[1])]
    counts = np.bincount(sample.owner[keep], minlength=len(big))
    chosen = orient_rows(d[rows, best])
    refine = np.flatnonzero(counts >= 3)
    if refine.size:
        pick = keep & (counts.take(sample.owner) >= 3)
        sub = PointGroups._from_counts(sample.points_m[pick], counts[refine])
        chosen[refine] = principal_directions(sub)
    out[big] = chosen
    return out


def _score_stride(count: int, score_points: int) -> int:
    """Stride of the even scoring sample of ``count`` points (:func:`fit_line_ransac`)."""
    return max(1, -(-count // score_points))


def _grouped_line_distances2(groups: PointGroups, a: FloatArray, d: FloatArray) -> FloatArray:
    """(K, N) squared distances of every point to the K lines (B, K, 3) of its own set.

    Hypotheses as rows (the points' long axis innermost) and each term formed in place: the
    same products and sums in the same order, a fifth faster than (N, K).
    """
    mean, c = groups.centred()
    n = groups.counts
    a = a - mean[:, None, :]
    along = np.repeat(-(a * d).sum(axis=2).T, n, axis=1)
    sq = np.repeat((a * a).sum(axis=2).T, n, axis=1)
    sq += c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    for j in range(3):
        term = np.repeat(d[:, :, j].T, n, axis=1)
        term *= c[j]
        along += term
        term = np.repeat(a[:, :, j].T, n, axis=1)
        term *= 2.0 * c[j]
        sq -= term
    along *= along
    sq -= along
    out: FloatArray = sq
    return out


def rebuilt(markings: tuple[Marking, ...], directions: FloatArray) -> tuple[Marking, ...]:
    """The markings with new directions (M, 3); centre, length and width recomputed at once."""
    groups = PointGroups.of([m.points_m for m in markings])
    return tuple(markings_from_groups(groups, directions, [m.solid for m in markings]))


def consensus_directions(
    *,
    centres_m: FloatArray,
    directions: FloatArray,
    lengths_m: FloatArray,
    min_length_m: float,
    radius_m: float,
    nearest: int,
    weight_max_m: float,
) -> FloatArray:
    """Directions of short markings replaced by the length-weighted mean of their neighbours.

    Beyond the paper: on sparse Livox data many clusters are partial scans well below a
    metre, whose RANSAC line points anywhere and would send the search to the neighbouring
    stripe. Markings shorter than ``min_length_m`` take the mean direction of the markings
    at least that long within ``radius_m`` (3D), each weighted by its length up to
    ``weight_max_m``; without such neighbours, that of the ``nearest`` long ones.
    """
    long = lengths_m >= min_length_m
    out = directions.copy()
    if not long.any() or long.all():
        return out
    tree = cKDTree(centres_m[long])
    long_dirs = directions[long] * np.minimum(lengths_m[long], weight_max_m)[:, None]
    nearest = min(nearest, int(long.sum()))
    short = np.flatnonzero(~long)
    # one query for all; unsorted, each list is that of a single-point query
    found = tree.query_ball_point(centres_m[short], radius_m, return_sorted=False)
    for i, around in zip(short.tolist(), found, strict=True):
        # no long marking around: the few nearest ones, however far
        near = around or np.atleast_1d(tree.query(centres_m[i], k=nearest)[1]).tolist()
        out[i] = orient(long_dirs[near].sum(axis=0))
    return out


def lateral_offset(origin_m: FloatArray, direction: FloatArray, points_m: FloatArray) -> FloatArray:
    """Distance (N,) of points from the line ``origin + t·direction`` (3D)."""
    rel = points_m - origin_m
    along = rel @ direction
    off = rel - along[:, None] * direction
    # np.linalg.norm(off, axis=1) by its own arithmetic, without its per-call overhead
    out: FloatArray = np.sqrt(np.add.reduce(off * off, axis=1))
    return out


def head_of(index: int, predecessor: IntArray | list[int]) -> int:
    """First marking of the chain holding ``index``."""
    while predecessor[index] >= 0:
        index = int(predecessor[index])
    return index


def link_markings(
    *,
    centres_m: FloatArray,
    directions: FloatArray,
    successor: IntArray,
    step_m: float,
    max_distance_m: float,
    radius_m: float,
    gamma: float,
    lateral_m: float,
    max_lateral_m: float,
    min_ahead_m: float,
    min_step_m: float,
    reliable: NDArray[np.bool_] | None = None,
) -> IntArray:
    """Successor index (M,) of every marking (-1 = none); ``successor`` pre-links solid parts.

    Markings are visited by increasing distance to the segment origin. ``reliable``: markings
    long enough for their own direction; for the others, once reached, the vector from
    their predecessor (when at least ``min_step_m`` long) stands in for v*(i) in the
    stabilisation. Candidates lie at least ``min_ahead_m`` ahead.
    """
    if reliable is None:
        reliable = np.ones(centres_m.shape[0], dtype=bool)
    succ = successor.copy()
    pred_array = np.full(succ.shape[0], -1, dtype=np.int64)
    pred_array[succ[succ >= 0]] = np.flatnonzero(succ >= 0)
    if centres_m.shape[0] < 2:
        return succ
    pred = pred_array.tolist()  # read per candidate: list items are cheaper than array items
    tree = cKDTree(centres_m)
    distances = np.arange(step_m, max_distance_m + 1e-9, step_m)
    for i in np.argsort(np.linalg.norm(centres_m, axis=1)).tolist():
        if succ[i] >= 0:
            continue
        v = directions[i]
        if pred[i] >= 0:
            own = directions[i]
            link = centres_m[i] - centres_m[pred[i]]
            link_m = vector_norm(link)
            if not reliable[i] and link_m >= min_step_m:
                own = link / link_m  # a partial scan: trust the chain
            v = gamma * own + (1 - gamma) * directions[pred[i]]
            v = v / max(vector_norm(v), 1e-12)
        j = _search(
            i,
            v,
            centres_m=centres_m,
            tree=tree,
            distances=distances,
            radius_m=radius_m,
            lateral_m=lateral_m,
            max_lateral_m=max_lateral_m,
            min_ahead_m=min_ahead_m,
            pred=pred,
        )
        if j >= 0:
            succ[i], pred[j] = j, i
    return succ


def vector_norm(vector: FloatArray) -> float:
    """``np.linalg.norm`` of a 1-D vector by its own arithmetic (root of the dot product,
    same float), without its per-call overhead."""
    flat = vector.ravel(order="K")
    return math.sqrt(float(flat.dot(flat)))


def _search(
    i: int,
    v: FloatArray,
    *,
    centres_m: FloatArray,
    tree: cKDTree,
    distances: FloatArray,
    radius_m: float,
    lateral_m: float,
    max_lateral_m: float,
    min_ahead_m: float,
    pred: list[int],
) -> int:
    head = head_of(i, pred)
    # all probes in one query; unsorted, each list is that of a single-point query
    probes = centres_m[i] + v * distances[:, None]
    for hits in tree.query_ball_point(probes, radius_m, return_sorted=False):
        free = [j for j in hits if j != i and pred[j] < 0 and j != head]
        if not free:
            continue
        found = np.array(free, dtype=np.int64)
        ahead = (centres_m[found] - centres_m[i]) @ v
        forward = ahead > min_ahead_m
        if not forward.any():
            continue
        found, ahead = found[forward], ahead[forward]
        offsets = lateral_offset(centres_m[i], v, centres_m[found])
        near = offsets <= max_lateral_m
        if not near.any():
            continue
        found, ahead, offsets = found[near], ahead[near], offsets[near]
        close = offsets <= lateral_m
        if close.any():
            return int(found[close][np.argmin(ahead[close])])
        return int(found[np.argmin(offsets)])
    return -1


def chains_from_successors(successor: IntArray) -> list[list[int]]:
    """Chains (marking indices in link order) from a successor array; singletons included."""
    has_pred = np.zeros(successor.shape[0], dtype=bool)
    has_pred[successor[successor >= 0]] = True
    chains: list[list[int]] = []
    for start in np.flatnonzero(~has_pred):
        chain = [int(start)]
        while successor[chain[-1]] >= 0:
            chain.append(int(successor[chain[-1]]))
        chains.append(chain)
    return chains


def solid_successors(count: int, solid_chains: tuple[tuple[int, ...], ...]) -> IntArray:
    """Successor array with the parts of each split solid cluster already connected."""
    succ = np.full(count, -1, dtype=np.int64)
    for chain in solid_chains:
        for a, b in itertools.pairwise(chain):
            succ[a] = b
    return succ


def markings_centres(markings: Sequence[Marking], chain: Sequence[int]) -> FloatArray:
    """(M, 3) centres of the chain's markings in chain order."""
    return np.array([markings[i].centre_m for i in chain], dtype=np.float64).reshape(-1, 3)


def paint_width(markings: Sequence[Marking], chain: Sequence[int]) -> float:
    """Paint width (m) of a chain: its markings' widths weighted by their point counts."""
    widths = np.array([markings[i].width_m for i in chain])
    weights = np.array([markings[i].points_m.shape[0] for i in chain], dtype=np.float64)
    return float(np.average(widths, weights=weights))
