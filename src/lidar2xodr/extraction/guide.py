"""Step 8, first part (paper III-G): the guide, the lateral coordinate of the road.

Lateral coordinates come from a *guide*: a curve integrated from the marking directions
(and the vectors between linked centres), so every stripe has a nearly constant lateral
offset ``t`` (left positive) along it, whichever stripes are visible where. The guide never
uses the ego trajectory's positions (ego lane changes); beyond the paper, the vehicle's
heading is its prior (:func:`build_guide`). Lane matching (:mod:`.lane_matching`) and the
dense reference line (:mod:`.reference_line`) both work in these coordinates ``(s, t)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lidar2xodr.extraction.accumulate import dot_rows
from lidar2xodr.model import FloatArray, Marking

# Not tuning (the tuning numbers are ExtractionConfig fields):
_UP = np.array([0.0, 0.0, 1.0])  # the segment frame's vertical
_EXTRAPOLATE_M = 10_000.0  # "beyond any point": the straight continuation at both ends
_BINOMIAL = (0.25, 0.5, 0.25)  # the heading per bin is smoothed over its two neighbours


@dataclass(frozen=True, slots=True)
class Guide:
    """A road-following curve in the horizontal plane of the segment frame.

    ``axis``/``normal``: (3,) horizontal chord direction and its left normal; ``u_m``: (K,)
    grid along the axis; ``v_m``: (K,) lateral position of the guide; ``psi_rad``: (K,)
    heading relative to the axis; ``s_m``: (K,) arc length.
    """

    origin_m: FloatArray
    axis: FloatArray
    normal: FloatArray
    u_m: FloatArray
    v_m: FloatArray
    psi_rad: FloatArray
    s_m: FloatArray

    def to_st(self, xyz_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Arc length ``s`` and lateral offset ``t`` (left positive) of (N, 3) points."""
        rel = xyz_m - self.origin_m
        u, v = dot_rows(rel, self.axis), dot_rows(rel, self.normal)
        psi = np.interp(u, self.u_m, self.psi_rad)
        t = (v - np.interp(u, self.u_m, self.v_m)) * np.cos(psi)
        return np.interp(u, self.u_m, self.s_m), t

    def frame_at(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Guide points (N, 3) (z = origin z), unit tangents and left normals at arc length s."""
        u = np.interp(s_m, self.s_m, self.u_m)
        v = np.interp(s_m, self.s_m, self.v_m)
        psi = np.interp(s_m, self.s_m, self.psi_rad)
        point = self.origin_m + u[:, None] * self.axis + v[:, None] * self.normal
        tangent = np.cos(psi)[:, None] * self.axis + np.sin(psi)[:, None] * self.normal
        left = -np.sin(psi)[:, None] * self.axis + np.cos(psi)[:, None] * self.normal
        return point, tangent, left


def build_guide(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    bin_m: float,
    max_deviation_rad: float,
    link_min_m: float,
    link_max_m: float,
    weight_max_m: float,
    step_m: float,
    track: tuple[FloatArray, FloatArray] | None = None,
) -> Guide:
    """Guide from marking directions and linked-centre vectors, binned along the chord.

    Each marking's direction weighs by its length up to ``weight_max_m``, each link between
    consecutive centres of a chain (``link_min_m`` to ``link_max_m`` long) by its length.
    The mean heading per ``bin_m`` is smoothed and integrated on a grid of ``step_m``.

    ``track``: the vehicle's positions (P, 3) and forward unit vectors (P, 3) (segment
    frame). Beyond the paper: the vehicle drives along the road, so its mean heading per
    bin (from the INS attitude, smooth where GNSS positions jump) is a prior. Directions
    and links further than ``max_deviation_rad`` from it (a link across lanes, a stray
    marking at the segment start, where few true ones are) are left out of the bin's
    mean, and a bin left with none takes the vehicle's heading. A lane change turns the
    vehicle by < 0.05 rad.
    """
    centres = np.array([m.centre_m for m in markings])
    dirs = np.array([m.direction for m in markings])
    flat = dirs * np.array([1.0, 1.0, 0.0])
    axis = flat.sum(axis=0)
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    normal = np.cross(_UP, axis)
    origin = centres.mean(axis=0) * np.array([0.0, 0.0, 1.0])
    mids, vecs = [centres], [flat]
    weights = [np.minimum([m.length_m for m in markings], weight_max_m)]
    for chain in chains:
        a, b = centres[list(chain[:-1])], centres[list(chain[1:])]
        gap = np.linalg.norm(b - a, axis=1)
        keep = (gap > link_min_m) & (gap < link_max_m)
        mids.append((a[keep] + b[keep]) / 2)
        vecs.append(((b - a) * np.array([1.0, 1.0, 0.0]))[keep])
        weights.append(gap[keep])
    mid, vec, weight = np.concatenate(mids), np.concatenate(vecs), np.concatenate(weights)
    u_s = (mid - origin) @ axis
    psi_s = np.arctan2(vec @ normal, vec @ axis)
    lo, hi = float(u_s.min()) - bin_m, float(u_s.max()) + bin_m
    count = max(1, int(np.ceil((hi - lo) / bin_m)))
    index = np.clip(((u_s - lo) / bin_m).astype(np.int64), 0, count - 1)
    prior = None
    if track is not None:
        prior = _track_heading(track, origin=origin, axis=axis, lo=lo, bin_m=bin_m, count=count)
    if prior is not None:
        known = np.isfinite(prior[index])
        off = known & (np.abs(psi_s - np.where(known, prior[index], 0.0)) > max_deviation_rad)
        weight = np.where(off, 0.0, weight)
    w_sum = np.bincount(index, weights=weight, minlength=count)
    psi_bin = np.bincount(index, weights=weight * psi_s, minlength=count) / np.maximum(w_sum, 1e-12)
    centres_u = lo + bin_m * (np.arange(count) + 0.5)
    filled = w_sum > 0
    if prior is not None:
        from_track = ~filled & np.isfinite(prior)
        psi_bin[from_track] = prior[from_track]
        filled |= from_track
    psi_bin = np.interp(centres_u, centres_u[filled], psi_bin[filled])
    if count >= 3:
        psi_bin = np.convolve(np.pad(psi_bin, 1, mode="edge"), _BINOMIAL, "valid")
    grid = np.arange(lo, hi + step_m, step_m)
    psi = np.interp(grid, centres_u, psi_bin)
    v = _cumtrapz(np.tan(psi), grid)
    s = _cumtrapz(1.0 / np.cos(psi), grid) + lo
    grid, v, psi, s = _extend(grid, v, psi, s)
    return Guide(origin, axis, normal, grid, v, psi, s)


def _track_heading(
    track: tuple[FloatArray, FloatArray],
    *,
    origin: FloatArray,
    axis: FloatArray,
    lo: float,
    bin_m: float,
    count: int,
) -> FloatArray | None:
    """Mean heading (rad, against ``axis``) of the vehicle per bin; NaN where it was not."""
    position, forward = track
    if position.shape[0] == 0:
        return None
    normal = np.cross(_UP, axis)
    index = np.clip(((position - origin) @ axis - lo) / bin_m, 0, count - 1).astype(np.int64)
    psi = np.arctan2(forward @ normal, forward @ axis)
    total = np.bincount(index, minlength=count).astype(np.float64)
    out: FloatArray = np.full(count, np.nan)
    seen = total > 0
    out[seen] = np.bincount(index, weights=psi, minlength=count)[seen] / total[seen]
    return out


def matched_guide(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    fallback: Guide,
    bin_m: float,
    max_deviation_rad: float,
    link_min_m: float,
    link_max_m: float,
    weight_max_m: float,
    step_m: float,
    track: tuple[FloatArray, FloatArray] | None = None,
) -> Guide:
    """The guide again, from the markings of stripes matched to a lane border only.

    The first guide has to use every marking (borders are not known yet); stray ones
    (verge, guardrail, partial scans near the segment start) can bend it where few true
    markings are. Measured on simulated drives: worn_busy 0.064 -> 0.034 m RMSE (a 4 m
    excursion at the drive start gone), gentle unchanged, curvy 0.023 -> 0.049 m (a
    segment start now 0.27 m off). Segment starts were the weak spot until the vehicle's
    heading became the guide's prior (``track``, see :func:`build_guide`, which also
    explains the other arguments).
    """
    keep = [c for c, border in zip(chains, stripe_borders, strict=True) if border is not None]
    ids = sorted({i for chain in keep for i in chain})
    if len(ids) < 2:
        return fallback
    index = {old: new for new, old in enumerate(ids)}
    return build_guide(
        markings=[markings[i] for i in ids],
        chains=[[index[i] for i in chain] for chain in keep],
        bin_m=bin_m,
        max_deviation_rad=max_deviation_rad,
        link_min_m=link_min_m,
        link_max_m=link_max_m,
        weight_max_m=weight_max_m,
        step_m=step_m,
        track=track,
    )


def _cumtrapz(y: FloatArray, x: FloatArray) -> FloatArray:
    out = np.zeros_like(x)
    out[1:] = np.cumsum((y[1:] + y[:-1]) / 2 * np.diff(x))
    return out


def _extend(
    u: FloatArray, v: FloatArray, psi: FloatArray, s: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Straight continuation far beyond both ends (np.interp clamps otherwise)."""
    d = _EXTRAPOLATE_M
    u2 = np.concatenate([[u[0] - d], u, [u[-1] + d]])
    v2 = np.concatenate([[v[0] - d * np.tan(psi[0])], v, [v[-1] + d * np.tan(psi[-1])]])
    psi2 = np.concatenate([[psi[0]], psi, [psi[-1]]])
    s2 = np.concatenate([[s[0] - d / np.cos(psi[0])], s, [s[-1] + d / np.cos(psi[-1])]])
    return u2, v2, psi2, s2
