"""Step 7 (paper III-F): solid / dashed / unknown per stripe.

In order:
1. a stripe made of parts of a split long cluster (step 4) is solid;
   beyond the paper, the rules below count *runs* of paint (:func:`paint_groups`), not raw
   clusters, and a run longer than the solid threshold (12 m) is solid;
2. size rule: more than ``dashed_share`` (50 %) of its markings have a length within
   ``±tolerance`` (10 %) of the dash length -> dashed; beyond the paper, only if the runs
   are also spaced by whole dash periods (±15 %): a far solid line seen in 6 m patches every
   25 m (occlusion, scan pattern; seen on the simulator) is not dashed;
3. distance rule, with more than ``min_markings`` (4) markings: the mean distance between
   consecutive centres within ±10 % of the regulatory centre distance -> dashed; shorter
   than one dash length -> solid.
   Beyond the paper (worn and missing dashes): each distance is first divided by the number
   of centre distances it spans (``round(d / centre distance)``, at least 1), so one missing
   dash does not turn a dashed stripe into unknown; the spacing must then also be periodic
   (as in the size rule);
4. beyond the paper (partial scans of a solid line: pieces of 4-10 m with short gaps): paint
   covering more than ``solid_coverage`` of the stripe's span -> solid;
5. otherwise unknown (still used by the border matching, step 8).
"""

from __future__ import annotations

import numpy as np

from lidar2xodr.model import FloatArray, MarkingClass


def paint_groups(
    centres_m: FloatArray, lengths_m: FloatArray, *, max_gap_m: float
) -> tuple[FloatArray, FloatArray]:
    """Centres (G, 3) and lengths (G,) of runs of paint along a chain.

    Beyond the paper: a sparse scan breaks one dash (or a solid line) into fragments;
    consecutive markings whose extents are less than ``max_gap_m`` apart (half the
    regulatory gap) are one run. A dashed line gives one run per dash, a solid line one
    long run, whatever the fragmentation.
    """
    order_dir = centres_m[-1] - centres_m[0]
    norm = float(np.linalg.norm(order_dir))
    axis = order_dir / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
    along = (centres_m - centres_m[0]) @ axis
    start, end = along - lengths_m / 2, along + lengths_m / 2
    runs: list[list[int]] = [[0]]
    reach = float(end[0])
    for k in range(1, centres_m.shape[0]):
        if start[k] - reach > max_gap_m:
            runs.append([k])
        else:
            runs[-1].append(k)
        reach = max(reach, float(end[k]))
    lo = np.array([start[r].min() for r in runs])
    hi = np.array([end[r].max() for r in runs])
    mid = (lo + hi) / 2
    centres = np.array([centres_m[r].mean(axis=0) for r in runs])
    centres += (mid - (centres - centres_m[0]) @ axis)[:, None] * axis
    return centres, hi - lo


def _periodic(centres: FloatArray, period_m: float, tolerance: float, share: float) -> bool:
    """Run spacing compatible with the dash period (a whole number of periods, ±tolerance)."""
    gaps = np.linalg.norm(np.diff(centres, axis=0), axis=1) / period_m
    if gaps.size < 2:
        return True
    k = np.round(gaps)
    ok = (k >= 1) & (np.abs(gaps - k) <= tolerance * np.maximum(k, 1.0))
    return bool(np.count_nonzero(ok) >= share * gaps.size)


def classify_stripe(
    *,
    lengths_m: FloatArray,
    centres_m: FloatArray,
    solid_parts: int,
    dash_length_m: float,
    gap_length_m: float,
    solid_min_length_m: float,
    tolerance: float,
    dashed_share: float,
    min_markings: int,
    solid_coverage: float,
    paint_gap_share: float,
    period_tolerance_factor: float,
    coverage_min_dashes: float,
) -> MarkingClass:
    """Class of one stripe from its markings' lengths and centres (M, 3) in chain order.

    Runs of paint join markings less than ``paint_gap_share`` (0.5) of the regulatory gap
    apart; run spacing is periodic within ``period_tolerance_factor`` (1.5) x ``tolerance``;
    the coverage rule (4.) needs a span of more than ``coverage_min_dashes`` (2) dashes.
    """
    count = lengths_m.shape[0]
    if count == 0:
        return "unknown"
    if solid_parts > count / 2:
        return "solid"
    centres, lengths = paint_groups(centres_m, lengths_m, max_gap_m=paint_gap_share * gap_length_m)
    runs = lengths.shape[0]
    if float(lengths.max()) > solid_min_length_m:
        return "solid"
    near_dash = np.abs(lengths - dash_length_m) <= tolerance * dash_length_m
    centre_distance = dash_length_m + gap_length_m
    period_tolerance = period_tolerance_factor * tolerance
    if (
        runs >= 2
        and np.count_nonzero(near_dash) > dashed_share * runs
        and _periodic(centres, centre_distance, period_tolerance, dashed_share)
    ):
        return "dashed"
    if runs > min_markings:
        gaps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
        spans = np.maximum(np.round(gaps / centre_distance), 1.0)
        mean = float(np.mean(gaps / spans))
        periodic = _periodic(centres, centre_distance, period_tolerance, dashed_share)
        if abs(mean - centre_distance) <= tolerance * centre_distance and periodic:
            return "dashed"
        if float(np.mean(gaps)) < dash_length_m:
            return "solid"
    if runs >= 2:
        span = float(np.linalg.norm(centres[-1] - centres[0])) + float(lengths[0] + lengths[-1]) / 2
        long_enough = span > coverage_min_dashes * dash_length_m
        if long_enough and float(lengths.sum()) > solid_coverage * span:
            return "solid"
    return "unknown"


def resolve_by_rules(
    kind: MarkingClass, border_index: int | None, *, lanes: int, edges_solid: bool
) -> MarkingClass:
    """Class of an ``unknown`` stripe once lane matching gave it a border (paper III-F, III-G).

    The paper keeps unknown stripes for lane matching; once a stripe is matched, the national
    rules say what it is: road edges (border 0 and border ``lanes``) are solid where the
    profile says so, the borders between lanes are broken separators. A measured class is
    never overridden.
    """
    if kind != "unknown" or border_index is None or lanes < 1:
        return kind
    if border_index in (0, lanes):
        return "solid" if edges_solid else "unknown"
    return "dashed" if 0 < border_index < lanes else "unknown"
