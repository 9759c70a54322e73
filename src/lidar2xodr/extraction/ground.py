"""Step 2 (paper III-C): RANSAC ground planes; keep inliers and everything below them.

One plane per *distance window* along the road (default 10 m), not per segment and not per
frame. Measured on the synthetic curved, hilly road of ``benchmarks/bench_extract.py`` (crest
R 2000 m, 2 % grade, 2.5 % crossfall; RMS of the true asphalt points to their plane, noise
0.015 m; ``benchmarks/results/extract.md``):

- one plane per 150 m segment: 0.70 m RMS, 70 % of the asphalt outside the 0.08 m inlier
  band - a crest or a change of grade leaves any single plane;
- one plane per 5 frames (0.5 s): 0.025 m, 0.042 m beyond 20 m range, 0.8 % outside - a
  Livox frame covers the road from ~3 m to 60+ m ahead, so a frame window spans the crest
  too, and its plane is dominated by the dense near points;
- distance windows of 5, 10 or 20 m: 0.015 m (the noise), nothing outside, at every range -
  a short patch of the physical road is planar, and crossfall is just a tilt of it.

Windows with few points (the far end, seen only from afar) or whose plane is tilted more
than 2 degrees against its neighbours (fitted to the verge) take a neighbour's plane.

RANSAC is vectorised: all hypotheses (point triples of a random subsample) are scored at once
as one (hypotheses x subsample) distance matrix; the best plane is refined by a least-squares
fit to its inliers. Planes steeper than ``max_tilt_deg`` are rejected (walls, vehicles).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.extraction.accumulate import dot_rows
from lidar2xodr.model import FloatArray

log = logging.getLogger(__name__)

BoolArray = NDArray[np.bool_]
# not tuning: a rounding bound of the integer division (window_index), the result is exact
_EDGE_MARGIN = 1e-7  # window quotients this close to an integer are checked exactly
_SHORT_CHORD_M = 1.0  # not tuning: a shorter chord has no direction (travel_axis)


@dataclass(frozen=True, slots=True)
class GroundPlanes:
    """Planes of the distance windows; ``n·p = d`` with the upward unit normal ``n``.

    ``edges_m``: (W + 1,) window borders along ``axis`` (unit (3,) horizontal direction,
    segment frame); ``normals``: (W, 3); ``offsets_m``: (W,).
    """

    axis: FloatArray
    edges_m: FloatArray
    normals: FloatArray
    offsets_m: FloatArray

    def window_of(self, xyz_m: FloatArray) -> NDArray[np.int64]:
        """Window index (clipped) of each (N, 3) point."""
        return window_index(dot_rows(xyz_m, self.axis), self.edges_m)

    def normal_at(self, xyz_m: FloatArray) -> FloatArray:
        """Upward road-plane normal (N, 3) at each point."""
        out: FloatArray = self.normals[self.window_of(xyz_m)]
        return out

    def height_above(self, xyz_m: FloatArray) -> FloatArray:
        """Signed distance (N,) of each point above its window's plane."""
        w = self.window_of(xyz_m)
        out: FloatArray = self.offsets_m.take(w)
        np.negative(out, out=out)
        for j in range(3):
            term = np.ascontiguousarray(self.normals[:, j]).take(w)
            term *= xyz_m[:, j]
            out += term
        return out


def window_index(along_m: FloatArray, edges_m: FloatArray) -> NDArray[np.int64]:
    """``searchsorted(edges_m, along_m, side="right") - 1`` clipped to the windows.

    For equally spaced edges: an integer division; the few points whose quotient lies
    within 1e-7 of an integer (rounding could put them on the wrong side of their edge,
    the quotient itself is off by < 1e-12) take the searchsorted result (4x faster).
    """
    count = edges_m.shape[0] - 1
    width = (edges_m[-1] - edges_m[0]) / count
    ratio = along_m - edges_m[0]
    ratio /= width
    # clipped to [0, count - 1] first, the truncation of astype is the floor
    index: NDArray[np.int64] = np.clip(ratio, 0, count - 1).astype(np.int64)
    ratio -= index
    near = np.flatnonzero((ratio < _EDGE_MARGIN) | (ratio > 1.0 - _EDGE_MARGIN))
    exact = np.searchsorted(edges_m, along_m.take(near), side="right") - 1
    index[near] = np.clip(exact, 0, count - 1)
    return index


def travel_axis(position_m: FloatArray) -> FloatArray:
    """Horizontal unit chord (3,) from the first to the last vehicle position (segment frame).

    The windows are laid out along it; +x when the positions are less than 1 m apart.
    """
    chord = (position_m[-1] - position_m[0]) * np.array([1.0, 1.0, 0.0])
    norm = float(np.linalg.norm(chord))
    out: FloatArray = chord / norm if norm > _SHORT_CHORD_M else np.array([1.0, 0.0, 0.0])
    return out


def fit_plane_ransac(
    points_m: FloatArray,
    *,
    iterations: int,
    inlier_m: float,
    subsample: int,
    max_tilt_deg: float,
    refine_max_deg: float,
    rng: np.random.Generator,
) -> tuple[FloatArray, float] | None:
    """Best plane (upward normal, offset) of (N, 3) points, or None when none is level enough."""
    if points_m.shape[0] < 3:
        return None
    take = min(subsample, points_m.shape[0])
    sub = points_m[rng.choice(points_m.shape[0], size=take, replace=False)]
    return _fit_sample(
        sub,
        iterations=iterations,
        inlier_m=inlier_m,
        max_tilt_deg=max_tilt_deg,
        refine_max_deg=refine_max_deg,
        rng=rng,
    )


def _fit_sample(
    sub: FloatArray,
    *,
    iterations: int,
    inlier_m: float,
    max_tilt_deg: float,
    refine_max_deg: float,
    rng: np.random.Generator,
) -> tuple[FloatArray, float] | None:
    """RANSAC on the drawn subsample ``sub`` (M, 3): all hypotheses scored at once.

    The best plane is refitted by least squares to its inliers, unless that turns it by more
    than ``refine_max_deg``.
    """
    tri = rng.integers(0, sub.shape[0], size=(iterations, 3))
    return _fit_samples(
        [sub], [tri], inlier_m=inlier_m, max_tilt_deg=max_tilt_deg, refine_max_deg=refine_max_deg
    )[0]


def _fit_samples(
    subs: list[FloatArray],
    triples: list[NDArray[np.int64]],
    *,
    inlier_m: float,
    max_tilt_deg: float,
    refine_max_deg: float,
) -> list[tuple[FloatArray, float] | None]:
    """:func:`_fit_sample` of every subsample with its drawn point triples (K, 3).

    The hypotheses of all subsamples are formed at once (the same floats); the scoring and the
    refit run per subsample.
    """
    if not subs:
        return []
    normal, offset, level = _hypotheses(subs, triples, max_tilt_deg=max_tilt_deg)
    return [
        _best_plane(
            sub, normal[w], offset[w], level[w], inlier_m=inlier_m, refine_max_deg=refine_max_deg
        )
        if level[w].any()
        else None
        for w, sub in enumerate(subs)
    ]


def _hypotheses(
    subs: list[FloatArray], triples: list[NDArray[np.int64]], *, max_tilt_deg: float
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Planes (W, K) through the K point triples of each of the W subsamples: upward unit
    normals (W, K, 3), offsets (W, K) and which are level within ``max_tilt_deg``."""
    starts = np.cumsum([0] + [sub.shape[0] for sub in subs[:-1]])
    pick = np.stack(triples) + starts[:, None, None]
    points = np.concatenate(subs)
    a, b, c = points[pick[..., 0]], points[pick[..., 1]], points[pick[..., 2]]
    normal = _cross(b - a, c - a)
    norm = np.linalg.norm(normal, axis=-1)
    normal = normal / np.maximum(norm, 1e-12)[..., None]
    normal *= np.where(normal[..., 2:3] < 0, -1.0, 1.0)
    level = (norm > 1e-9) & (normal[..., 2] >= np.cos(np.radians(max_tilt_deg)))
    rows = normal.shape[0] * normal.shape[1]
    offset = np.einsum("ij,ij->i", normal.reshape(rows, 3), a.reshape(rows, 3))
    return normal, offset.reshape(level.shape), level


def _best_plane(
    sub: FloatArray,
    normal: FloatArray,
    offset: FloatArray,
    level: BoolArray,
    *,
    inlier_m: float,
    refine_max_deg: float,
) -> tuple[FloatArray, float]:
    """The level hypothesis (K, 3) with most inliers among ``sub`` (M, 3), refitted."""
    # (hypotheses x points) with the points' coordinates as rows: 4x faster than pj,kj->pk;
    # scored in float32 (rounding 2e-5 m at 100 m against the 0.08 m band), refined in float64
    rows = np.ascontiguousarray(sub.T, dtype=np.float32)
    dist = np.einsum("kj,jp->kp", normal.astype(np.float32), rows)
    dist -= offset.astype(np.float32)[:, None]
    np.abs(dist, out=dist)
    # inliers per row counted on packed bits (3x faster than a boolean sum along rows)
    inside = np.packbits(dist < np.float32(inlier_m), axis=1)
    score = np.bitwise_count(inside).sum(axis=1, dtype=np.int64)
    score[~level] = -1
    best = int(np.argmax(score))
    inliers = sub[np.abs(dot_rows(sub, normal[best]) - offset[best]) < inlier_m]
    return _least_squares_plane(inliers, normal[best], float(offset[best]), refine_max_deg)


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """Cross product along the last axis of (..., 3) arrays: ``np.cross``'s arithmetic, less
    overhead."""
    out = np.empty_like(u)
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _least_squares_plane(
    points_m: FloatArray, normal: FloatArray, offset: float, max_turn_deg: float
) -> tuple[FloatArray, float]:
    if points_m.shape[0] < 3:
        return normal, offset
    centre = np.add.reduce(points_m, axis=0) / points_m.shape[0]  # points_m.mean(axis=0)
    _, _, vt = np.linalg.svd(points_m - centre, full_matrices=False)
    refined = vt[2] * (1.0 if vt[2, 2] >= 0 else -1.0)
    if float(refined @ normal) < np.cos(np.radians(max_turn_deg)):
        return normal, offset
    return refined, float(refined @ centre)


def fit_ground(
    *,
    xyz_m: FloatArray,
    axis: FloatArray,
    window_m: float,
    iterations: int,
    inlier_m: float,
    subsample: int,
    max_tilt_deg: float,
    refine_max_deg: float,
    min_window_points: int,
    sparse_share: float,
    kink_deg: float,
    kink_neighbours: int,
    seed: int,
) -> GroundPlanes:
    """One RANSAC plane per ``window_m`` of ``xyz_m · axis``; sparse windows borrow a neighbour.

    A window with fewer than ``sparse_share`` (10 %) of the median window's points, or fewer
    than ``min_window_points`` (the far end of the segment, seen only from afar), takes the
    plane of the nearest fitted window: measured, its own fit is metres off. So does a
    window whose plane is a kink (:func:`_drop_kinks`).

    Raises ValueError when no window holds a level plane (the caller names the segment).
    """
    rng = np.random.default_rng(seed)
    along = _along(xyz_m, axis)
    lo, hi = float(along.min()), float(along.max())
    count = max(1, int(np.ceil((hi - lo) / window_m)))
    edges = lo + window_m * np.arange(count + 1, dtype=np.float64)
    index = window_index(along, edges)
    # a stable sort of small integers is a radix sort (linear) in numpy; one byte: one pass
    small = index
    for narrow in (np.uint8, np.int16):
        if count <= np.iinfo(narrow).max:
            small = index.astype(narrow)
            break
    order = np.argsort(small, kind="stable")
    sizes = np.bincount(index, minlength=count)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    normals = np.full((count, 3), np.nan)
    offsets = np.full(count, np.nan)
    min_points = max(min_window_points, int(sparse_share * np.median(sizes[sizes > 0])))
    fitted, subs, triples = [], [], []
    for w in range(count):
        if sizes[w] < min_points:
            continue
        # the members of window w are order[bounds[w]:bounds[w + 1]]; only the drawn
        # subsample is gathered (same draws, in the same order, as fit_plane_ransac on the
        # members window by window)
        drawn = rng.choice(int(sizes[w]), size=min(subsample, int(sizes[w])), replace=False)
        subs.append(xyz_m[order[bounds[w] + drawn]])
        triples.append(rng.integers(0, drawn.shape[0], size=(iterations, 3)))
        fitted.append(w)
    fits = _fit_samples(
        subs, triples, inlier_m=inlier_m, max_tilt_deg=max_tilt_deg, refine_max_deg=refine_max_deg
    )
    for w, fit in zip(fitted, fits, strict=True):
        if fit is not None:
            normals[w], offsets[w] = fit
    _drop_kinks(normals, offsets, max_deg=kink_deg, neighbours=kink_neighbours)
    good = np.flatnonzero(np.isfinite(offsets))
    if good.size == 0:
        raise ValueError("no level ground plane in any window")
    nearest = good[np.abs(np.arange(count)[:, None] - good[None, :]).argmin(axis=1)]
    return GroundPlanes(axis, edges, normals[nearest], offsets[nearest])


def _along(xyz_m: FloatArray, axis: FloatArray) -> FloatArray:
    """``xyz_m · axis``; the z term is skipped for a horizontal axis (adding z x 0 is exact)."""
    if float(axis[2]) != 0.0:
        return dot_rows(xyz_m, axis)
    out: FloatArray = xyz_m[:, 0] * axis[0]
    out += xyz_m[:, 1] * axis[1]
    return out


def _drop_kinks(
    normals: FloatArray, offsets: FloatArray, *, max_deg: float, neighbours: int
) -> None:
    """Invalidate (in place) planes tilted against their neighbourhood by > ``max_deg``.

    A real road turns its plane by tenths of a degree per window (crest R 2000 m: 0.3
    degrees per 10 m); a window far off the median of its +-``neighbours`` (2) neighbours
    was fitted to the verge or a vehicle and takes a neighbour's plane instead.
    """
    fitted = np.isfinite(offsets).tolist()
    min_cos = np.cos(np.radians(max_deg))
    bad = []
    for w in np.flatnonzero(fitted).tolist():
        window = range(w - neighbours, w + neighbours + 1)
        near = [k for k in window if 0 <= k < offsets.size and fitted[k] and k != w]
        if len(near) < 2:  # one neighbour is no neighbourhood to compare with
            continue
        median = np.median(normals[near], axis=0)
        median /= np.linalg.norm(median)
        if float(normals[w] @ median) < min_cos:
            bad.append(w)
    offsets[bad] = np.nan


def ground_mask(*, xyz_m: FloatArray, planes: GroundPlanes, inlier_m: float) -> BoolArray:
    """Plane inliers and points below the plane (sloped roadsides, paper III-C)."""
    mask: BoolArray = planes.height_above(xyz_m) <= inlier_m
    return mask
