"""Step 6 (paper III-E): fuse chains through their end points with a longer search.

Only chain ends take part. The markings of each chain are ordered along the chain (the
paper sorts by distance to the segment origin; the projection on the chain's own direction
gives the same order ahead of the origin and stays right next to it), chains are visited by
the distance of their first marking to the origin. From the last two centres of a chain the
search of step 5 runs again up to ``max_distance_m`` (3.5 x the centre distance) for the
*first* marking of another chain; a hit fuses the two chains, and the search goes on from
the new end.

Beyond the paper: over 63 m a straight extrapolation leaves a curve (R = 600 m: 3.3 m off
at 63 m, nearer to the neighbouring stripe than to its own). When a chain spans more than 30 m,
its last centres are fitted by a parabola in the frame of its end direction (kept only when
the fit is tight, curvature clipped to a 300 m radius) and the search follows that parabola.
Candidates further than ``max_lateral_m`` from the predicted line are never fused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.extraction.linking import vector_norm
from lidar2xodr.model import FloatArray, IntArray

_UP = (0.0, 0.0, 1.0)  # not tuning: the segment frame's vertical


def order_chain(chain: list[int], centres_m: FloatArray) -> list[int]:
    """Chain markings sorted along the chain's overall direction."""
    if len(chain) < 2:
        return list(chain)
    pts = centres_m[chain]
    axis = pts[-1] - pts[0]
    if float(np.linalg.norm(axis)) < 1e-9:
        return list(chain)
    if axis[0] < 0:
        axis = -axis
    return [chain[k] for k in np.argsort(pts @ axis, kind="stable")]


def _end_model(
    pts: FloatArray,
    fallback_dir: FloatArray,
    *,
    curve_span_m: float,
    curve_fit_m: float,
    curve_fit_rms_m: float,
    min_radius_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """End point, unit direction, horizontal left normal and curvature term of a chain end.

    The curvature term is that of a parabola fitted to the centres within ``curve_fit_m``
    of the end, when they span more than ``curve_span_m`` and fit within ``curve_fit_rms_m``
    (RMS), clipped to the parabola of the radius ``min_radius_m``; else 0.
    """
    end = pts[-1]
    v = pts[-1] - pts[-2] if pts.shape[0] >= 2 else fallback_dir
    v = v / max(vector_norm(v), 1e-12)
    side = _up_cross(v)
    side = side / max(vector_norm(side), 1e-12)
    curv = 0.0
    rel = pts - end
    along = rel @ v
    keep = along > -curve_fit_m
    if pts.shape[0] >= 3 and float(-along[keep].min()) > curve_span_m:
        a, lat = along[keep], rel[keep] @ side
        design = np.stack([a, a**2], axis=1)
        coef, *_ = np.linalg.lstsq(design, lat, rcond=None)
        fit_rms = float(np.sqrt(np.mean((design @ coef - lat) ** 2)))
        if fit_rms <= curve_fit_rms_m:  # a zigzag of fragments says nothing about curvature
            max_term = 1.0 / (2 * min_radius_m)  # the parabola term of that radius
            curv = float(np.clip(coef[1], -max_term, max_term))
    return end, v, side, curv


def _up_cross(v: FloatArray) -> FloatArray:
    """``np.cross(_UP, v)`` by its own arithmetic on floats (a tenth of its time)."""
    ux, uy, uz = _UP
    vx, vy, vz = v.tolist()
    return np.array([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx])


def refine_chains(
    *,
    chains: list[list[int]],
    centres_m: FloatArray,
    directions: FloatArray,
    step_m: float,
    max_distance_m: float,
    radius_m: float,
    absorb_lateral_m: float,
    max_lateral_m: float,
    curve_span_m: float,
    curve_fit_m: float,
    curve_fit_rms_m: float,
    min_radius_m: float,
    min_ahead_m: float,
    absorb_margin: float,
    absorb_beyond_m: float,
) -> list[list[int]]:
    """Fused chains, each ordered along the road, sorted by their start's origin distance.

    ``curve_*``, ``min_radius_m``: the parabola of a chain end (:func:`_end_model`); fused
    starts lie at least ``min_ahead_m`` ahead; ``absorb_*``: see :func:`absorb_overlapping`.
    """
    work = [order_chain(c, centres_m) for c in chains if c]
    work.sort(key=lambda c: float(np.linalg.norm(centres_m[c[0]])))
    alive = [True] * len(work)
    distances = np.arange(step_m, max_distance_m + 1e-9, step_m)
    for k in range(len(work)):
        if not alive[k]:
            continue
        while True:
            j = _find_start(
                k,
                work,
                alive=alive,
                centres_m=centres_m,
                directions=directions,
                distances=distances,
                radius_m=radius_m,
                max_lateral_m=max_lateral_m,
                curve_span_m=curve_span_m,
                curve_fit_m=curve_fit_m,
                curve_fit_rms_m=curve_fit_rms_m,
                min_radius_m=min_radius_m,
                min_ahead_m=min_ahead_m,
            )
            if j < 0:
                break
            work[k] = work[k] + work[j]
            alive[j] = False
    fused = [c for c, a in zip(work, alive, strict=True) if a]
    return absorb_overlapping(
        chains=fused,
        centres_m=centres_m,
        lateral_m=absorb_lateral_m,
        margin=absorb_margin,
        beyond_m=absorb_beyond_m,
    )


def absorb_overlapping(
    *,
    chains: list[list[int]],
    centres_m: FloatArray,
    lateral_m: float,
    margin: float,
    beyond_m: float,
) -> list[list[int]]:
    """Chains lying on another chain's line merged into it (beyond the paper).

    Fragments of one line that the end-to-start search cannot fuse because they overlap
    along the road (interleaved partial scans) become one stripe when the centres of the
    shorter chain that overlap the longer one all lie within ``lateral_m`` of its centre
    polyline. A centre overlaps a polyline piece when it lies at most ``margin`` of the
    piece beyond its ends, or ``beyond_m`` beyond the polyline's first or last centre.
    """
    order = sorted(range(len(chains)), key=lambda k: -len(chains[k]))
    merged: list[list[int]] = []
    lines: list[_Pieces | None] = []  # that of each merged chain, None below two centres
    for k in order:
        chain = chains[k]
        points = centres_m[chain]
        t = _first_holding(points, lines, lateral_m)
        if t >= 0:
            target = merged[t]
            target.extend(chain)
            target[:] = order_chain(target, centres_m)
            lines[t] = _polyline(centres_m[target], margin=margin, beyond_m=beyond_m)
        else:
            merged.append(list(chain))
            lines.append(
                _polyline(points, margin=margin, beyond_m=beyond_m) if len(chain) >= 2 else None
            )
    merged.sort(key=lambda c: float(np.linalg.norm(centres_m[c[0]])))
    return merged


@dataclass(frozen=True, slots=True)
class _Pieces:
    """Pieces of one or more centre polylines, back to back: starts ``a`` (S, 3), vectors
    ``seg`` (S, 3), squared lengths ``seg_len2`` (S,), the overlap range [``lo``, ``hi``]
    (S,) in piece units and the first piece (T,) of each polyline."""

    a: FloatArray
    seg: FloatArray
    seg_len2: FloatArray
    lo: FloatArray
    hi: FloatArray
    first: IntArray


def _polyline(line: FloatArray, *, margin: float, beyond_m: float) -> _Pieces:
    """The pieces of a polyline (P >= 2, 3), each overlapped up to ``margin`` of it beyond
    its ends, the first and last piece up to ``beyond_m`` beyond the polyline's ends."""
    a, b = line[:-1], line[1:]
    seg = b - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    lo = np.full(seg_len2.shape, -margin)
    hi = np.full(seg_len2.shape, 1 + margin)
    lo[0] = -beyond_m / np.sqrt(seg_len2[0])
    hi[-1] = 1 + beyond_m / np.sqrt(seg_len2[-1])
    return _Pieces(a, seg, seg_len2, lo, hi, np.zeros(1, dtype=np.int64))


def _first_holding(points: FloatArray, lines: list[_Pieces | None], lateral_m: float) -> int:
    """Index of the first polyline that holds the points (:func:`_holds`); -1 for none.

    All polylines are tested at once (their pieces back to back).
    """
    held = [t for t, line in enumerate(lines) if line is not None]
    pieces = [line for line in lines if line is not None]
    if not pieces:
        return -1
    counts = [p.seg_len2.shape[0] for p in pieces]
    stacked = _Pieces(
        a=np.concatenate([p.a for p in pieces]),
        seg=np.concatenate([p.seg for p in pieces]),
        seg_len2=np.concatenate([p.seg_len2 for p in pieces]),
        lo=np.concatenate([p.lo for p in pieces]),
        hi=np.concatenate([p.hi for p in pieces]),
        first=np.cumsum([0, *counts[:-1]]),
    )
    hits = np.flatnonzero(_holds(points, stacked, lateral_m))
    return held[int(hits[0])] if hits.size else -1


def _holds(points: FloatArray, pieces: _Pieces, lateral_m: float) -> NDArray[np.bool_]:
    """Per polyline (T,): the points overlap its extent (+ a margin) and all overlapping ones
    are within ``lateral_m`` of it (points beyond its ends continue it and do not count)."""
    a, seg = pieces.a, pieces.seg
    rel = points[:, None, :] - a[None, :, :]
    u = np.einsum("pij,ij->pi", rel, seg) / pieces.seg_len2
    inside = (u >= pieces.lo) & (u <= pieces.hi)
    if not inside.any():
        return np.zeros(pieces.first.shape[0], dtype=bool)
    proj = a[None] + u[..., None] * seg[None]  # extended line: lateral distance only
    dist = np.linalg.norm(points[:, None, :] - proj, axis=2)
    nearest = np.minimum.reduceat(np.where(inside, dist, np.inf), pieces.first, axis=1)
    within = np.isfinite(nearest)
    too_far = within & ~(nearest <= lateral_m)
    out: NDArray[np.bool_] = np.asarray(within.any(axis=0) & ~too_far.any(axis=0))
    return out


def _find_start(
    k: int,
    work: list[list[int]],
    *,
    alive: list[bool],
    centres_m: FloatArray,
    directions: FloatArray,
    distances: FloatArray,
    radius_m: float,
    max_lateral_m: float,
    curve_span_m: float,
    curve_fit_m: float,
    curve_fit_rms_m: float,
    min_radius_m: float,
    min_ahead_m: float,
) -> int:
    chain = work[k]
    others = [j for j in range(len(work)) if alive[j] and j != k]
    if not others:
        return -1
    starts = centres_m[[work[j][0] for j in others]]
    end, v, side, curv = _end_model(
        centres_m[chain],
        directions[chain[-1]],
        curve_span_m=curve_span_m,
        curve_fit_m=curve_fit_m,
        curve_fit_rms_m=curve_fit_rms_m,
        min_radius_m=min_radius_m,
    )
    rel = starts - end
    ahead = rel @ v
    lateral = rel - ahead[:, None] * v - (curv * ahead**2)[:, None] * side
    offset = np.linalg.norm(lateral, axis=1)
    eligible = (ahead > min_ahead_m) & (offset <= max_lateral_m)
    if not eligible.any():
        return -1
    # every search distance at once (D, S); the first one with a hit decides
    d = distances[:, None]
    centres = end + v * d + side * curv * d * d
    hits = (np.linalg.norm(starts - centres[:, None, :], axis=2) <= radius_m) & eligible
    rows = np.flatnonzero(hits.any(axis=1))
    if rows.size == 0:
        return -1
    hit = hits[rows[0]]
    best = np.flatnonzero(hit)[np.argmin(offset[hit])]
    return others[int(best)]
