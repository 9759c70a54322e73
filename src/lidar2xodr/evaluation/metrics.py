"""Map accuracy against a reference map, as in the paper's Table I (paper IV).

Both maps are taken into one common frame first (:mod:`~lidar2xodr.evaluation.frames`:
geoReference and header offset, through WGS84 where the projections differ).

Figures:
- Every non-junction road's reference line is sampled uniformly every ``step_m`` (midpoints
  of equal pieces); for each sample the distance to the reference's reference-line polyline
  (dense, 0.25 m or finer, the exact distance to the polyline segments, not only to vertices).
- **Rule:** only samples within ``coverage_radius_m`` of the reference count toward RMSE,
  mean, σ and the evaluated length; the rest is "not matched" (other roads, missing parts).
- Coverage: the share of the reference's length within ``coverage_radius_m`` of ours.
- Lane borders (:mod:`~lidar2xodr.evaluation.lane_borders`): at each matched sample, the
  borders of the driving lanes (wider than 0.5 m) of both maps, ordered from the left and
  paired in that order; lateral distance measured along the reference's normal. Lane-count
  agreement: share of matched samples with the same number of driving lanes. RoadMark
  agreement: share of paired borders with the same type.
- Geometry gaps / kinks / length errors from :func:`~lidar2xodr.evaluation.checks`.

All points (issue 14), beside the paper's figures (which stay as above), so that a stretch
placed a lane off cannot hide behind the coverage radius:
- Samples: every ``step_m`` (as above) on the reference line of *every* road of ours with a
  plan view, a length and lane sections, junction roads included; for each, the distance to
  the nearest reference line of *any* road of the reference (junction roads included), with
  no radius. A road of ours the reference lacks (a ramp it does not have, a road duplicated
  beside another, a stretch a lane off) counts with its distance to whatever reference line
  is nearest; only a duplicate lying exactly on a reference road is no distance error (see
  ``all_length_m`` against ``reference_length_m``).
- ``rmse_all_m``, ``p99_m`` (the 99th percentile) and ``max_m`` over these samples;
  ``length_over_0_5_m`` / ``length_over_1_m``: metres of our reference lines farther than
  0.5 m / 1 m from the reference (samples times their spacing; the limits are part of the
  figures' names, so they are fixed, not settings).
- Worst stretch: the longest run of consecutive samples of one road farther than 0.5 m, as
  that road's id and s range (first sample minus half the spacing to last plus half).
- ``lane_border_rmse_all_m``: the lane borders as above, at every such sample against the
  reference road and s of its nearest point (no radius); ``lane_border_rmse_by_border_m``
  (and ``lane_border_pairs_by_border``): the same per paired border, from the left.
- Drivability: :func:`~lidar2xodr.evaluation.drivability.check_drivability` of our map
  (consecutive lane-centre samples more than ``drivability_jump_factor`` steps apart).
- Ramps where OSM is right (``ramp_osm_good_*``, with the OSM file only):
  :mod:`~lidar2xodr.evaluation.osm_ramps` over the all-points samples of the ramp roads.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from lidar2xodr.config import EvaluationConfig
from lidar2xodr.errors import InputError, OpenDriveError
from lidar2xodr.evaluation.checks import GAP, KINK, LENGTH, continuity_problems
from lidar2xodr.evaluation.drivability import DRIVING_LANE_TYPES, check_drivability
from lidar2xodr.evaluation.frames import (
    XYTransform,
    common_frame,
    projected_xy,
    wgs84_into_common_frame,
)
from lidar2xodr.evaluation.lane_borders import (
    MIN_LANE_WIDTH_M,
    LaneFigures,
    Side,
    lane_figures,
)
from lidar2xodr.evaluation.osm_ramps import OsmRampFigures, osm_lines, osm_ramp_figures
from lidar2xodr.geometry import road_xyz
from lidar2xodr.model import FloatArray, IntArray, OsmNetwork
from lidar2xodr.model.opendrive import OpenDrive, Road

log = logging.getLogger(__name__)

NDBool = np.ndarray[Any, np.dtype[np.bool_]]
#: Re-exported: the common frame and the lane figures live in their own modules.
__all__ = [
    "DRIVING_LANE_TYPES",
    "FAR_LIMIT_M",
    "MIN_LANE_WIDTH_M",
    "OFF_LIMIT_M",
    "TAIL_PERCENTILE",
    "Evaluation",
    "EvaluationSamples",
    "common_frame",
    "evaluate_files",
    "evaluate_many",
    "evaluate_maps",
    "evaluation_samples",
    "pool_evaluations",
    "projected_xy",
    "read_map",
]

#: Limits and percentile of the all-points figures (their names say them: not settings).
OFF_LIMIT_M = 0.5
FAR_LIMIT_M = 1.0
TAIL_PERCENTILE = 99.0
_DEFAULTS = EvaluationConfig()
_DENSE_STEP_M = 0.25
_NEIGHBOURS = 8


@dataclass(frozen=True, slots=True)
class Evaluation:
    """Accuracy figures of one candidate map against one reference (paper IV, Table I).

    Distances in metres; ``coverage`` and ``*_agreement`` are shares in [0, 1] (NaN when
    nothing could be compared); lengths in metres. The paper's figures (``rmse_m``,
    ``mean_m``, ``std_m``, ``n_samples``, ``evaluated_length_m``, ``coverage``, the lane
    figures) count the samples within ``coverage_radius_m``, and so does ``max_matched_m``;
    ``max_m`` and the ``*_all_*`` / ``length_over_*`` / ``worst_stretch_*`` figures count
    every sample of every road of ours (module docstring, "All points"); ``drivability_*``
    come from :func:`~lidar2xodr.evaluation.drivability.check_drivability` of our map;
    ``ramp_*`` from :mod:`~lidar2xodr.evaluation.osm_ramps` (NaN / 0 without OSM).
    ``worst_stretch_road`` is None (and the s range empty) when nothing is 0.5 m off.
    """

    rmse_m: float
    mean_m: float
    std_m: float
    max_m: float
    n_samples: int
    evaluated_length_m: float
    candidate_length_m: float
    reference_length_m: float
    coverage: float
    lane_border_rmse_m: float
    lane_border_pairs: int
    lane_count_agreement: float
    road_mark_agreement: float
    gaps: int
    kinks: int
    length_errors: int
    continuity_issues: tuple[str, ...]
    step_m: float
    coverage_radius_m: float
    max_matched_m: float
    rmse_all_m: float
    p99_m: float
    n_samples_all: int
    all_length_m: float
    length_over_0_5_m: float
    length_over_1_m: float
    worst_stretch_road: str | None
    worst_stretch_s_m: tuple[float, ...]  # (start, end) on that road, () when none
    worst_stretch_length_m: float
    lane_border_rmse_all_m: float
    lane_border_pairs_all: int
    lane_border_rmse_by_border_m: tuple[float, ...]
    lane_border_pairs_by_border: tuple[int, ...]
    drivability_problems: int
    drivability_issues: tuple[str, ...]
    drivability_step_m: float
    ramp_osm_good_rmse_m: float
    ramp_osm_good_max_m: float
    ramp_osm_good_over_0_5_m: float
    ramp_osm_good_length_m: float
    ramp_length_m: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN -> None)."""
        out = asdict(self)
        out["continuity_issues"] = list(self.continuity_issues)
        out["drivability_issues"] = list(self.drivability_issues)
        out["worst_stretch_s_m"] = list(self.worst_stretch_s_m)
        out["lane_border_rmse_by_border_m"] = list(self.lane_border_rmse_by_border_m)
        out["lane_border_pairs_by_border"] = list(self.lane_border_pairs_by_border)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


@dataclass(frozen=True, slots=True)
class EvaluationSamples:
    """What the figures are computed from, in the common frame (x east, y north, m).

    ``candidate_xy`` (N, 2) samples of our reference lines and ``distance_m`` (N,) to the
    reference; ``matched`` (N,) bool, within the coverage radius; ``reference_lines`` /
    ``candidate_lines``: dense polylines per road, for drawing.
    """

    candidate_xy: FloatArray
    distance_m: FloatArray
    matched: NDBool
    reference_lines: tuple[FloatArray, ...]
    candidate_lines: tuple[FloatArray, ...]


# --------------------------------------------------------------------------- public API
def evaluate_maps(
    candidate: OpenDrive,
    reference: OpenDrive,
    *,
    step_m: float = _DEFAULTS.sample_step_m,
    coverage_radius_m: float = _DEFAULTS.coverage_radius_m,
    drivability_step_m: float = _DEFAULTS.drivability_step_m,
    drivability_jump_factor: float = _DEFAULTS.drivability_jump_factor,
    osm: OsmNetwork | None = None,
) -> Evaluation:
    """Reference-line and lane accuracy of ``candidate`` against ``reference`` (paper IV),
    the same over all points, and the drivability of ``candidate`` (module docstring);
    with ``osm`` (the map's OSM input), the ramps where OSM is right."""
    if step_m <= 0 or coverage_radius_m <= 0:
        raise InputError(
            f"step_m ({step_m}) and coverage_radius_m ({coverage_radius_m}) must be > 0"
        )
    drivable = check_drivability(
        candidate, step_m=drivability_step_m, jump_factor=drivability_jump_factor
    )
    cand_tf, ref_tf = common_frame(candidate.header, reference.header, reference.roads)
    cand_roads = _evaluated_roads(candidate)
    ref_roads = _evaluated_roads(reference)
    if not ref_roads:
        raise OpenDriveError("reference map has no road outside junctions to evaluate against")
    dense = min(_DENSE_STEP_M, step_m)
    ref_lines = _Lines.sample(ref_roads, ref_tf, dense)
    cand_lines = _Lines.sample(cand_roads, cand_tf, dense)
    cand = _Lines.sample(cand_roads, cand_tf, step_m, midpoints=True)
    ref = _Lines.sample(ref_roads, ref_tf, step_m, midpoints=True)

    dist, ref_road, ref_s = ref_lines.nearest(cand.xy)
    matched = dist <= coverage_radius_m
    ref_dist, _, _ = cand_lines.nearest(ref.xy)
    covered = ref_dist <= coverage_radius_m
    d = dist[matched]
    lanes = lane_figures(
        Side(cand_roads, cand_tf, cand.road[matched], cand.s[matched]),
        Side(ref_roads, ref_tf, ref_road[matched], ref_s[matched]),
    )
    kinds = list(continuity_problems(candidate, 0.001, math.radians(0.1)))
    to_common = wgs84_into_common_frame(candidate.header, reference.header, reference.roads)
    lines = osm_lines(osm, to_common) if osm is not None and to_common is not None else None
    tail = _all_points(candidate, reference, cand_tf, ref_tf, step_m, osm=lines)
    return Evaluation(
        rmse_m=_nan_if_empty(d, lambda v: float(np.sqrt(np.mean(v**2)))),
        mean_m=_nan_if_empty(d, lambda v: float(np.mean(v))),
        std_m=_nan_if_empty(d, lambda v: float(np.std(v))),
        max_m=tail.max_m,
        n_samples=int(matched.sum()),
        evaluated_length_m=float(cand.weight[matched].sum()),
        candidate_length_m=float(cand.weight.sum()),
        reference_length_m=float(ref.weight.sum()),
        coverage=float(ref.weight[covered].sum() / ref.weight.sum()),
        lane_border_rmse_m=lanes.rmse_m,
        lane_border_pairs=lanes.pairs,
        lane_count_agreement=lanes.count_agreement,
        road_mark_agreement=lanes.mark_agreement,
        gaps=sum(k == GAP for k, _ in kinds),
        kinks=sum(k == KINK for k, _ in kinds),
        length_errors=sum(k == LENGTH for k, _ in kinds),
        continuity_issues=tuple(m for _, m in kinds),
        step_m=step_m,
        coverage_radius_m=coverage_radius_m,
        max_matched_m=_nan_if_empty(d, lambda v: float(np.max(v))),
        rmse_all_m=tail.rmse_m,
        p99_m=tail.p99_m,
        n_samples_all=tail.n_samples,
        all_length_m=tail.length_m,
        length_over_0_5_m=tail.over_off_m,
        length_over_1_m=tail.over_far_m,
        worst_stretch_road=tail.worst_road,
        worst_stretch_s_m=tail.worst_s_m,
        worst_stretch_length_m=tail.worst_length_m,
        lane_border_rmse_all_m=tail.borders.rmse_m,
        lane_border_pairs_all=tail.borders.pairs,
        lane_border_rmse_by_border_m=tail.borders.rmse_by_border_m,
        lane_border_pairs_by_border=tail.borders.pairs_by_border,
        drivability_problems=len(drivable.problems),
        drivability_issues=drivable.messages(),
        drivability_step_m=drivability_step_m,
        ramp_osm_good_rmse_m=tail.ramps.rmse_m,
        ramp_osm_good_max_m=tail.ramps.max_m,
        ramp_osm_good_over_0_5_m=tail.ramps.over_0_5_m,
        ramp_osm_good_length_m=tail.ramps.length_m,
        ramp_length_m=tail.ramps.ramp_length_m,
    )


@dataclass(frozen=True, slots=True)
class _Tail:
    """The all-points figures (module docstring), as in :class:`Evaluation`."""

    rmse_m: float
    p99_m: float
    max_m: float
    n_samples: int
    length_m: float
    over_off_m: float
    over_far_m: float
    worst_road: str | None
    worst_s_m: tuple[float, ...]
    worst_length_m: float
    borders: LaneFigures
    ramps: OsmRampFigures


def _all_points(
    candidate: OpenDrive,
    reference: OpenDrive,
    cand_tf: XYTransform,
    ref_tf: XYTransform,
    step_m: float,
    *,
    osm: tuple[tuple[FloatArray, ...], tuple[FloatArray, ...]] | None,
) -> _Tail:
    """Every sample of every road of ours against every reference line, no radius; ``osm``:
    the OSM (link, other) polylines in the common frame, for the ramp figures."""
    cand_roads = _sampled_roads(candidate)
    ref_roads = _sampled_roads(reference)
    ref_lines = _Lines.sample(ref_roads, ref_tf, min(_DENSE_STEP_M, step_m))
    cand = _Lines.sample(cand_roads, cand_tf, step_m, midpoints=True)
    dist, ref_road, ref_s, foot = ref_lines.project(cand.xy)
    borders = lane_figures(
        Side(cand_roads, cand_tf, cand.road, cand.s),
        Side(ref_roads, ref_tf, ref_road, ref_s),
    )
    off = dist > OFF_LIMIT_M
    worst = _longest_run(cand, off)
    return _Tail(
        rmse_m=_nan_if_empty(dist, lambda v: float(np.sqrt(np.mean(v**2)))),
        p99_m=_nan_if_empty(dist, lambda v: float(np.percentile(v, TAIL_PERCENTILE))),
        max_m=_nan_if_empty(dist, lambda v: float(np.max(v))),
        n_samples=len(dist),
        length_m=float(cand.weight.sum()),
        over_off_m=float(cand.weight[off].sum()),
        over_far_m=float(cand.weight[dist > FAR_LIMIT_M].sum()),
        worst_road=cand_roads[worst[0]].id if worst else None,
        worst_s_m=(worst[1], worst[2]) if worst else (),
        worst_length_m=worst[3] if worst else 0.0,
        borders=borders,
        ramps=OsmRampFigures.none()
        if osm is None
        else osm_ramp_figures(
            sample_xy=cand.xy,
            sample_road=cand.road,
            weight_m=cand.weight,
            distance_m=dist,
            foot_xy=foot,
            links=osm[0],
            others=osm[1],
        ),
    )


def _pooled_by_border(
    evaluations: Sequence[Evaluation],
) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """Per border from the left: the RMSE over the comparisons' pairs, and the pairs."""
    width = max((len(e.lane_border_pairs_by_border) for e in evaluations), default=0)
    squares, pairs = np.zeros(width), np.zeros(width, dtype=np.int64)
    for e in evaluations:
        k = len(e.lane_border_pairs_by_border)
        n = np.array(e.lane_border_pairs_by_border, dtype=np.int64)
        squares[:k] += np.array(e.lane_border_rmse_by_border_m) ** 2 * n
        pairs[:k] += n
    rmse = np.sqrt(squares / np.maximum(pairs, 1))
    return tuple(float(v) for v in rmse), tuple(int(v) for v in pairs)


def _longest_run(samples: _Lines, flag: NDBool) -> tuple[int, float, float, float] | None:
    """(road index, s start, s end, length) of the longest run of flagged consecutive
    samples of one road (each sample stands for its spacing around it); None if none."""
    best: tuple[int, float, float, float] | None = None
    for index in np.unique(samples.road):
        rows = np.flatnonzero(samples.road == index)  # in s order
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flag[rows].astype(int), [0]])))
        half = float(samples.weight[rows[0]]) / 2
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            length = float(samples.weight[rows[a:b]].sum())
            if best is None or length > best[3]:
                s0, s1 = float(samples.s[rows[a]]) - half, float(samples.s[rows[b - 1]]) + half
                best = (int(index), s0, s1, length)
    return best


def evaluation_samples(
    candidate: OpenDrive,
    reference: OpenDrive,
    *,
    step_m: float = _DEFAULTS.sample_step_m,
    coverage_radius_m: float = _DEFAULTS.coverage_radius_m,
) -> EvaluationSamples:
    """The per-sample distances behind :func:`evaluate_maps` (for plots)."""
    cand_tf, ref_tf = common_frame(candidate.header, reference.header, reference.roads)
    dense = min(_DENSE_STEP_M, step_m)
    ref_lines = _Lines.sample(_evaluated_roads(reference), ref_tf, dense)
    cand_lines = _Lines.sample(_evaluated_roads(candidate), cand_tf, dense)
    cand = _Lines.sample(_evaluated_roads(candidate), cand_tf, step_m, midpoints=True)
    dist, _, _ = ref_lines.nearest(cand.xy)
    return EvaluationSamples(
        cand.xy, dist, dist <= coverage_radius_m, ref_lines.lines, cand_lines.lines
    )


def evaluate_many(
    maps: Sequence[OpenDrive],
    reference_index: int,
    *,
    step_m: float = _DEFAULTS.sample_step_m,
    coverage_radius_m: float = _DEFAULTS.coverage_radius_m,
    drivability_step_m: float = _DEFAULTS.drivability_step_m,
) -> list[Evaluation]:
    """Reproducibility (paper IV): every map but one against that one, in input order."""
    if not 0 <= reference_index < len(maps):
        raise InputError(f"reference index {reference_index} not in 0..{len(maps) - 1}")
    reference = maps[reference_index]
    return [
        evaluate_maps(
            m,
            reference,
            step_m=step_m,
            coverage_radius_m=coverage_radius_m,
            drivability_step_m=drivability_step_m,
        )
        for i, m in enumerate(maps)
        if i != reference_index
    ]


def pool_evaluations(evaluations: Sequence[Evaluation]) -> Evaluation:
    """One set of figures over several comparisons, weighted by their sample counts.

    Lengths and counts add up, maxima are the largest; ``p99_m`` is the largest of the
    comparisons' (an upper bound of the pooled percentile); the worst stretch is the longest
    of theirs."""
    if not evaluations:
        raise InputError("no evaluations to pool")
    n = np.array([e.n_samples for e in evaluations], dtype=np.float64)
    total = n.sum()

    def weighted(values: list[float], weights: FloatArray) -> float:
        v = np.array(values, dtype=np.float64)
        ok = ~np.isnan(v) & (weights > 0)
        return float((v[ok] * weights[ok]).sum() / weights[ok].sum()) if ok.any() else math.nan

    mean = weighted([e.mean_m for e in evaluations], n)
    rmse = math.sqrt(weighted([e.rmse_m**2 for e in evaluations], n)) if total else math.nan
    pairs = np.array([e.lane_border_pairs for e in evaluations], dtype=np.float64)
    ref_len = np.array([e.reference_length_m for e in evaluations])
    border = weighted([e.lane_border_rmse_m**2 for e in evaluations], pairs)
    n_all = np.array([e.n_samples_all for e in evaluations], dtype=np.float64)
    rmse_all = weighted([e.rmse_all_m**2 for e in evaluations], n_all)
    pairs_all = np.array([e.lane_border_pairs_all for e in evaluations], dtype=np.float64)
    border_all = weighted([e.lane_border_rmse_all_m**2 for e in evaluations], pairs_all)
    by_border = _pooled_by_border(evaluations)
    worst = max(evaluations, key=lambda e: e.worst_stretch_length_m)
    ramp_len = np.array([e.ramp_osm_good_length_m for e in evaluations], dtype=np.float64)
    ramp_good = weighted([e.ramp_osm_good_rmse_m**2 for e in evaluations], ramp_len)

    def largest(values: Iterable[float]) -> float:
        return max((v for v in values if not math.isnan(v)), default=math.nan)

    return Evaluation(
        rmse_m=rmse,
        mean_m=mean,
        std_m=math.sqrt(max(rmse**2 - mean**2, 0.0)) if total else math.nan,
        max_m=largest(e.max_m for e in evaluations),
        n_samples=int(total),
        evaluated_length_m=sum(e.evaluated_length_m for e in evaluations),
        candidate_length_m=sum(e.candidate_length_m for e in evaluations),
        reference_length_m=float(ref_len.sum()),
        coverage=weighted([e.coverage for e in evaluations], ref_len),
        lane_border_rmse_m=math.sqrt(border) if not math.isnan(border) else math.nan,
        lane_border_pairs=int(pairs.sum()),
        lane_count_agreement=weighted([e.lane_count_agreement for e in evaluations], n),
        road_mark_agreement=weighted([e.road_mark_agreement for e in evaluations], pairs),
        gaps=sum(e.gaps for e in evaluations),
        kinks=sum(e.kinks for e in evaluations),
        length_errors=sum(e.length_errors for e in evaluations),
        continuity_issues=tuple(i for e in evaluations for i in e.continuity_issues),
        step_m=evaluations[0].step_m,
        coverage_radius_m=evaluations[0].coverage_radius_m,
        max_matched_m=largest(e.max_matched_m for e in evaluations),
        rmse_all_m=math.sqrt(rmse_all) if not math.isnan(rmse_all) else math.nan,
        p99_m=largest(e.p99_m for e in evaluations),
        n_samples_all=int(n_all.sum()),
        all_length_m=sum(e.all_length_m for e in evaluations),
        length_over_0_5_m=sum(e.length_over_0_5_m for e in evaluations),
        length_over_1_m=sum(e.length_over_1_m for e in evaluations),
        worst_stretch_road=worst.worst_stretch_road,
        worst_stretch_s_m=worst.worst_stretch_s_m,
        worst_stretch_length_m=worst.worst_stretch_length_m,
        lane_border_rmse_all_m=math.sqrt(border_all) if not math.isnan(border_all) else math.nan,
        lane_border_pairs_all=int(pairs_all.sum()),
        lane_border_rmse_by_border_m=by_border[0],
        lane_border_pairs_by_border=by_border[1],
        drivability_problems=sum(e.drivability_problems for e in evaluations),
        drivability_issues=tuple(i for e in evaluations for i in e.drivability_issues),
        drivability_step_m=evaluations[0].drivability_step_m,
        ramp_osm_good_rmse_m=math.sqrt(ramp_good) if not math.isnan(ramp_good) else math.nan,
        ramp_osm_good_max_m=largest(e.ramp_osm_good_max_m for e in evaluations),
        ramp_osm_good_over_0_5_m=sum(e.ramp_osm_good_over_0_5_m for e in evaluations),
        ramp_osm_good_length_m=float(ramp_len.sum()),
        ramp_length_m=sum(e.ramp_length_m for e in evaluations),
    )


# --------------------------------------------------------------------------- sampling
def _evaluated_roads(doc: OpenDrive) -> tuple[Road, ...]:
    return tuple(r for r in doc.roads if r.junction == "-1" and r.length_m > 0)


def _sampled_roads(doc: OpenDrive) -> tuple[Road, ...]:
    """Every road, junction roads too, that has a reference line and lanes (all points)."""
    return tuple(r for r in doc.roads if r.length_m > 0 and r.plan_view and r.lane_sections)


@dataclass(frozen=True, slots=True)
class _Lines:
    """Samples of several roads' reference lines in the common frame."""

    xy: FloatArray  # (N, 2)
    road: IntArray  # (N,) index into the road tuple
    s: FloatArray  # (N,) road s (m)
    weight: FloatArray  # (N,) length each sample stands for (m)
    lines: tuple[FloatArray, ...]  # per road (M_i, 2)

    @staticmethod
    def sample(
        roads: Sequence[Road], transform: XYTransform, step_m: float, *, midpoints: bool = False
    ) -> _Lines:
        xy, road, s_all, weight, lines = [], [], [], [], []
        for index, r in enumerate(roads):
            n = max(1, math.ceil(r.length_m / step_m))
            piece = r.length_m / n
            s = (np.arange(n) + 0.5) * piece if midpoints else np.linspace(0, r.length_m, n + 1)
            p = road_xyz(r, s, np.zeros_like(s))
            x, y = transform(p[:, 0], p[:, 1])
            pts = np.stack([x, y], axis=-1)
            xy.append(pts)
            lines.append(pts)
            road.append(np.full(len(s), index, dtype=np.int64))
            s_all.append(s)
            weight.append(np.full(len(s), piece if midpoints else math.nan))
        if not xy:
            empty = np.zeros((0, 2))
            return _Lines(empty, np.zeros(0, np.int64), np.zeros(0), np.zeros(0), ())
        return _Lines(
            np.concatenate(xy),
            np.concatenate(road),
            np.concatenate(s_all),
            np.concatenate(weight),
            tuple(lines),
        )

    def nearest(self, points: FloatArray) -> tuple[FloatArray, IntArray, FloatArray]:
        """Distance of each point to these polylines, and the road index and s of the foot."""
        dist, road, s, _ = self.project(points)
        return dist, road, s

    def project(self, points: FloatArray) -> tuple[FloatArray, IntArray, FloatArray, FloatArray]:
        """As :meth:`nearest`, and the foot (N, 2) itself."""
        n_points = len(points)
        if len(self.xy) < 2 or n_points == 0:
            return (
                np.full(n_points, np.inf),
                np.zeros(n_points, np.int64),
                np.zeros(n_points),
                np.full((n_points, 2), np.nan),
            )
        k = min(_NEIGHBOURS, len(self.xy))
        _, idx = cKDTree(self.xy).query(points, k=k)
        idx = np.asarray(idx).reshape(n_points, k)
        seg = np.concatenate([idx, idx - 1], axis=1)  # segments [i, i+1] touching a neighbour
        nxt = np.clip(seg + 1, 0, len(self.xy) - 1)
        valid = (seg >= 0) & (seg + 1 < len(self.xy))
        valid &= self.road[np.clip(seg, 0, None)] == self.road[nxt]
        a = self.xy[np.clip(seg, 0, None)]
        b = self.xy[nxt]
        ab = b - a
        ap = points[:, None, :] - a
        length2 = np.maximum((ab**2).sum(-1), 1e-18)
        frac = np.clip((ap * ab).sum(-1) / length2, 0.0, 1.0)
        dist = np.hypot(*np.moveaxis(ap - frac[..., None] * ab, -1, 0))
        dist = np.where(valid, dist, np.inf)
        best = np.argmin(dist, axis=1)
        rows = np.arange(n_points)
        seg_best = np.clip(seg[rows, best], 0, None)
        f = frac[rows, best]
        s = self.s[seg_best] + f * (self.s[nxt[rows, best]] - self.s[seg_best])
        foot = a[rows, best] + f[:, None] * ab[rows, best]
        return dist[rows, best], self.road[seg_best], s, foot


def _nan_if_empty(values: FloatArray, fn: Callable[[FloatArray], float]) -> float:
    return fn(values) if len(values) else math.nan


# --------------------------------------------------------------------------- files (CLI)
def evaluate_files(
    maps: Sequence[Path],
    *,
    reference: Path | None = None,
    reference_index: int | None = None,
    step_m: float = _DEFAULTS.sample_step_m,
    coverage_radius_m: float = _DEFAULTS.coverage_radius_m,
    drivability_step_m: float = _DEFAULTS.drivability_step_m,
    plot: Path | None = None,
    osm: Path | None = None,
) -> list[tuple[str, Evaluation]]:
    """``lidar2xodr evaluate``: each map against ``reference`` (a file, or one of ``maps``
    by index; OpenDRIVE or Lanelet2 ``.osm`` files, :func:`read_map`); several comparisons
    add a pooled row named "all" (paper IV, reproducibility). Every row also carries the
    all-points figures and the drivability of its map. With ``plot``, the first comparison
    is drawn there (further ones as ``<stem>-<k>.png``). With ``osm`` (the maps' OSM input),
    the ramp figures where OSM is right too (:mod:`~lidar2xodr.evaluation.osm_ramps`).
    """
    if (reference is None) == (reference_index is None):
        raise InputError("give either a reference file or a reference index")
    docs = [read_map(p) for p in maps]
    if reference is not None:
        ref_doc, ref_name = read_map(reference), str(reference)
        pairs = [(str(p), d) for p, d in zip(maps, docs, strict=True)]
    else:
        assert reference_index is not None
        if not 0 <= reference_index < len(docs):
            raise InputError(f"reference index {reference_index} not in 0..{len(docs) - 1}")
        ref_doc, ref_name = docs[reference_index], str(maps[reference_index])
        pairs = [
            (str(p), d)
            for i, (p, d) in enumerate(zip(maps, docs, strict=True))
            if i != reference_index
        ]
    if not pairs:
        raise InputError(f"nothing to compare with the reference {ref_name}")
    network = None
    if osm is not None:
        from lidar2xodr.io.osm import read_osm

        network = read_osm(osm)
    rows = [
        (
            name,
            evaluate_maps(
                doc,
                ref_doc,
                step_m=step_m,
                coverage_radius_m=coverage_radius_m,
                drivability_step_m=drivability_step_m,
                osm=network,
            ),
        )
        for name, doc in pairs
    ]
    if plot is not None:
        from lidar2xodr.evaluation.plot import plot_evaluation

        for k, (name, doc) in enumerate(pairs):
            out = plot if k == 0 else plot.with_name(f"{plot.stem}-{k}{plot.suffix}")
            samples = evaluation_samples(
                doc, ref_doc, step_m=step_m, coverage_radius_m=coverage_radius_m
            )
            plot_evaluation(samples, out, title=f"{Path(name).name} vs {Path(ref_name).name}")
    if len(rows) > 1:
        rows.append(("all", pool_evaluations([e for _, e in rows])))
    return rows


def read_map(path: Path) -> OpenDrive:
    """An OpenDRIVE map, or a Lanelet2 map (``.osm``) as the roads the evaluator compares
    (:func:`lidar2xodr.evaluation.lanelet2.lanelet2_as_opendrive`)."""
    if Path(path).suffix.lower() == ".osm":
        from lidar2xodr.evaluation.lanelet2 import lanelet2_as_opendrive
        from lidar2xodr.io.lanelet2 import read_lanelet2

        return lanelet2_as_opendrive(read_lanelet2(path), name=str(path))
    from lidar2xodr.io.opendrive import read_opendrive

    return read_opendrive(path)
