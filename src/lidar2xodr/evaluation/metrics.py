"""Map accuracy against a reference map, as in the paper's Table I (paper IV).

Both maps are georeferenced through their ``geoReference`` (PROJ string) and header
``<offset>`` (projected = rotate(map, offset.hdg) + offset.xy) into WGS84 and then into one
local transverse Mercator frame (:class:`lidar2xodr.geo.LocalFrame`) around the reference, so
maps in different projections (our tmerc, UTM, ...) compare correctly. Maps without a
geoReference are compared in their file frames (both must lack it).

Figures:
- Every non-junction road's reference line is sampled uniformly every ``step_m`` (midpoints
  of equal pieces); for each sample the distance to the reference's reference-line polyline
  (dense, 0.25 m or finer, the exact distance to the polyline segments, not only to vertices).
- **Rule:** only samples within ``coverage_radius_m`` of the reference count toward RMSE,
  mean, σ and the evaluated length; the rest is "not matched" (other roads, missing parts).
- Coverage: the share of the reference's length within ``coverage_radius_m`` of ours.
- Lane borders: at each matched sample, the borders of the driving lanes (wider than 0.5 m)
  of both maps, ordered from the left and paired in that order; lateral distance measured
  along the reference's normal. Lane-count agreement: share of matched samples with the same
  number of driving lanes. RoadMark agreement: share of paired borders with the same type.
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
  reference road and s of its nearest point (no radius).
- Drivability: :func:`~lidar2xodr.evaluation.drivability.check_drivability` of our map
  (consecutive lane-centre samples more than ``drivability_jump_factor`` steps apart).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError
from scipy.spatial import cKDTree

from lidar2xodr.config import EvaluationConfig
from lidar2xodr.errors import InputError, OpenDriveError
from lidar2xodr.evaluation.checks import GAP, KINK, LENGTH, continuity_problems
from lidar2xodr.evaluation.drivability import DRIVING_LANE_TYPES, check_drivability
from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import lane_borders_t, lane_section_at, road_xyz
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import Header, OpenDrive, Road

log = logging.getLogger(__name__)

NDBool = np.ndarray[Any, np.dtype[np.bool_]]
XYTransform = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]

MIN_LANE_WIDTH_M = 0.5
#: Limits and percentile of the all-points figures (their names say them: not settings).
OFF_LIMIT_M = 0.5
FAR_LIMIT_M = 1.0
TAIL_PERCENTILE = 99.0
_DEFAULTS = EvaluationConfig()
_SAME_BORDER_M = 0.01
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
    come from :func:`~lidar2xodr.evaluation.drivability.check_drivability` of our map.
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
    drivability_problems: int
    drivability_issues: tuple[str, ...]
    drivability_step_m: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN -> None)."""
        out = asdict(self)
        out["continuity_issues"] = list(self.continuity_issues)
        out["drivability_issues"] = list(self.drivability_issues)
        out["worst_stretch_s_m"] = list(self.worst_stretch_s_m)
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
) -> Evaluation:
    """Reference-line and lane accuracy of ``candidate`` against ``reference`` (paper IV),
    the same over all points, and the drivability of ``candidate`` (module docstring)."""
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
    lanes = _lane_figures(
        _Side(cand_roads, cand_tf, cand.road[matched], cand.s[matched]),
        _Side(ref_roads, ref_tf, ref_road[matched], ref_s[matched]),
    )
    kinds = list(continuity_problems(candidate, 0.001, math.radians(0.1)))
    tail = _all_points(candidate, reference, cand_tf, ref_tf, step_m)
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
        lane_border_rmse_m=lanes[0],
        lane_border_pairs=lanes[1],
        lane_count_agreement=lanes[2],
        road_mark_agreement=lanes[3],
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
        lane_border_rmse_all_m=tail.border_rmse_m,
        lane_border_pairs_all=tail.border_pairs,
        drivability_problems=len(drivable.problems),
        drivability_issues=drivable.messages(),
        drivability_step_m=drivability_step_m,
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
    border_rmse_m: float
    border_pairs: int


def _all_points(
    candidate: OpenDrive,
    reference: OpenDrive,
    cand_tf: XYTransform,
    ref_tf: XYTransform,
    step_m: float,
) -> _Tail:
    """Every sample of every road of ours against every reference line, no radius."""
    cand_roads = _sampled_roads(candidate)
    ref_roads = _sampled_roads(reference)
    ref_lines = _Lines.sample(ref_roads, ref_tf, min(_DENSE_STEP_M, step_m))
    cand = _Lines.sample(cand_roads, cand_tf, step_m, midpoints=True)
    dist, ref_road, ref_s = ref_lines.nearest(cand.xy)
    border_rmse, border_pairs, _, _ = _lane_figures(
        _Side(cand_roads, cand_tf, cand.road, cand.s),
        _Side(ref_roads, ref_tf, ref_road, ref_s),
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
        border_rmse_m=border_rmse,
        border_pairs=border_pairs,
    )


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
    worst = max(evaluations, key=lambda e: e.worst_stretch_length_m)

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
        drivability_problems=sum(e.drivability_problems for e in evaluations),
        drivability_issues=tuple(i for e in evaluations for i in e.drivability_issues),
        drivability_step_m=evaluations[0].drivability_step_m,
    )


# --------------------------------------------------------------------------- frames
def projected_xy(header: Header, x_m: FloatArray, y_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """File (map) frame -> the geoReference's projected frame: rotate by offset hdg, add xy."""
    cos, sin = math.cos(header.offset_hdg_rad), math.sin(header.offset_hdg_rad)
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    return cos * x - sin * y + header.offset_x_m, sin * x + cos * y + header.offset_y_m


def common_frame(
    candidate: Header, reference: Header, reference_roads: Sequence[Road]
) -> tuple[XYTransform, XYTransform]:
    """Transforms of both maps' file coordinates into one frame.

    Same geoReference: its projected frame (offsets applied, no reprojection). Different:
    a local tmerc around the reference map's first geometry, through WGS84.
    """
    if candidate.geo_reference.strip() == reference.geo_reference.strip():
        if not reference.geo_reference:
            log.warning("neither map has a geoReference: comparing them in their file frames")
        return _offset_only(candidate), _offset_only(reference)
    for name, header in (("candidate", candidate), ("reference", reference)):
        if not header.geo_reference:
            raise OpenDriveError(
                f"{name} map has no geoReference, the other has one: cannot compare them"
            )
    first = reference_roads[0].plan_view[0] if reference_roads else None
    x0, y0 = (first.x_m, first.y_m) if first else (0.0, 0.0)
    to_wgs_ref = _to_wgs84(reference)
    lat0, lon0 = to_wgs_ref(np.array([x0]), np.array([y0]))
    frame = LocalFrame(round(float(lat0[0]), 4), round(float(lon0[0]), 4))
    return _through_wgs84(candidate, frame), _through_wgs84(reference, frame)


def _offset_only(header: Header) -> XYTransform:
    def transform(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return projected_xy(header, x, y)

    return transform


def _to_wgs84(header: Header) -> XYTransform:
    """File frame -> (lat, lon) degrees."""
    try:
        crs = CRS.from_user_input(header.geo_reference)
    except CRSError as err:
        raise OpenDriveError(f"geoReference {header.geo_reference!r} is not a CRS: {err}") from err
    to_geo = Transformer.from_crs(crs, CRS.from_epsg(4326), always_xy=True)

    def transform(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        px, py = projected_xy(header, x, y)
        lon, lat = to_geo.transform(px, py)
        return np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64)

    return transform


def _through_wgs84(header: Header, frame: LocalFrame) -> XYTransform:
    to_wgs = _to_wgs84(header)

    def transform(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        lat, lon = to_wgs(x, y)
        return frame.to_xy(lat, lon)

    return transform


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
        n_points = len(points)
        if len(self.xy) < 2 or n_points == 0:
            return (
                np.full(n_points, np.inf),
                np.zeros(n_points, np.int64),
                np.zeros(n_points),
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
        return dist[rows, best], self.road[seg_best], s


def _nan_if_empty(values: FloatArray, fn: Callable[[FloatArray], float]) -> float:
    return fn(values) if len(values) else math.nan


# --------------------------------------------------------------------------- lanes
@dataclass(frozen=True, slots=True)
class _CrossSections:
    """Per sample: driving-lane borders from the left (NaN-padded), their marks, lane count."""

    xy: FloatArray  # (N, K, 2) border points in the common frame
    marks: IntArray  # (N, K) mark type codes
    count: IntArray  # (N,) driving lanes
    normal: FloatArray  # (N, 2) unit left normal of the reference line
    tangent: FloatArray  # (N, 2)


@dataclass(frozen=True, slots=True)
class _Side:
    """One map's matched samples: roads, transform, road index and s per sample."""

    roads: Sequence[Road]
    transform: XYTransform
    road: IntArray
    s: FloatArray


def _lane_figures(cand_side: _Side, ref_side: _Side) -> tuple[float, int, float, float]:
    """(border RMSE, pairs, lane-count agreement, roadMark agreement) over matched samples."""
    if len(cand_side.s) == 0:
        return math.nan, 0, math.nan, math.nan
    vocab: dict[str, int] = {"none": 0}
    cand = _cross_sections(cand_side, vocab)
    ref = _cross_sections(ref_side, vocab)
    opposite = (cand.tangent * ref.tangent).sum(-1) < 0
    cand_xy, cand_marks = cand.xy.copy(), cand.marks.copy()
    for i in np.flatnonzero(opposite):  # our left is their right: reverse the order
        k = int(np.sum(~np.isnan(cand.xy[i, :, 0])))
        cand_xy[i, :k] = cand.xy[i, :k][::-1]
        cand_marks[i, :k] = cand.marks[i, :k][::-1]
    width = min(cand_xy.shape[1], ref.xy.shape[1])
    diff = cand_xy[:, :width] - ref.xy[:, :width]
    lateral = np.abs((diff * ref.normal[:, None, :]).sum(-1))
    paired = ~np.isnan(lateral)
    pairs = int(paired.sum())
    rmse = float(np.sqrt(np.mean(lateral[paired] ** 2))) if pairs else math.nan
    same_mark = cand_marks[:, :width] == ref.marks[:, :width]
    mark_agreement = float(same_mark[paired].mean()) if pairs else math.nan
    count_agreement = float(np.mean(cand.count == ref.count))
    return rmse, pairs, count_agreement, mark_agreement


def _cross_sections(side: _Side, vocab: dict[str, int]) -> _CrossSections:
    roads, transform, road_index, s_m = side.roads, side.transform, side.road, side.s
    n = len(s_m)
    per_road: list[tuple[IntArray, FloatArray, IntArray]] = []
    count = np.zeros(n, dtype=np.int64)
    width = 1
    for index in np.unique(road_index):
        rows = np.flatnonzero(road_index == index)
        t, marks, lanes = _border_t(roads[int(index)], s_m[rows], vocab)
        per_road.append((rows, t, marks))
        count[rows] = lanes
        width = max(width, t.shape[1])
    border_t = np.full((n, width), np.nan)
    mark = np.zeros((n, width), dtype=np.int64)
    for rows, t, marks in per_road:
        border_t[rows, : t.shape[1]] = t
        mark[rows, : t.shape[1]] = marks
    xy = np.full((n, width, 2), np.nan)
    normal = np.zeros((n, 2))
    tangent = np.zeros((n, 2))
    for index in np.unique(road_index):
        rows = np.flatnonzero(road_index == index)
        road = roads[int(index)]
        s = s_m[rows]
        base = _xy(road, s, np.zeros_like(s), transform)
        normal[rows] = _unit(_xy(road, s, np.ones_like(s), transform) - base)
        ahead = _xy(road, s + 0.1, np.zeros_like(s), transform)
        tangent[rows] = _unit(ahead - base)
        t = border_t[rows]
        ok = ~np.isnan(t)
        s_rep = np.broadcast_to(s[:, None], t.shape)
        pts = _xy(road, s_rep[ok], t[ok], transform)
        block = np.full((len(rows), width, 2), np.nan)
        block[ok] = pts
        xy[rows] = block
    return _CrossSections(xy, mark, count, normal, tangent)


def _xy(road: Road, s: FloatArray, t: FloatArray, transform: XYTransform) -> FloatArray:
    p = road_xyz(road, s, t)
    x, y = transform(p[:, 0], p[:, 1])
    return np.stack([x, y], axis=-1)


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12))


def _border_t(
    road: Road, s: FloatArray, vocab: dict[str, int]
) -> tuple[FloatArray, IntArray, IntArray]:
    """Borders (t, descending, NaN-padded) of the driving lanes at s, the mark on each, and
    the number of driving lanes."""
    borders = lane_borders_t(road, s)
    section = lane_section_at(road, s)
    ids = sorted(borders)
    outer = np.stack([borders[i] for i in ids], axis=1)  # (N, L)
    missing = np.full_like(s, np.nan)
    inner = np.stack([borders.get(_inner_id(i), missing) for i in ids], axis=1)
    driving = np.zeros_like(outer, dtype=bool)
    mark = np.zeros_like(outer, dtype=np.int64)
    for k, sec in enumerate(road.lane_sections):
        rows = section == k
        local = s[rows] - sec.s_m
        for lane in (*sec.left, sec.center, *sec.right):
            col = ids.index(lane.id)
            if lane.id != 0:
                driving[rows, col] = lane.type in DRIVING_LANE_TYPES
            mark[rows, col] = _mark_codes(lane.road_marks, local, vocab)
    wide = np.abs(outer - inner) > MIN_LANE_WIDTH_M
    use = driving & wide & (np.array(ids) != 0)
    candidates = np.concatenate([np.where(use, outer, np.nan), np.where(use, inner, np.nan)], 1)
    t = -np.sort(-candidates, axis=1)  # descending, NaN last
    dup = np.zeros_like(t, dtype=bool)
    dup[:, 1:] = np.abs(np.diff(t, axis=1)) < _SAME_BORDER_M
    t = np.where(dup, np.nan, t)
    t = -np.sort(-t, axis=1)
    keep = max(1, int(np.sum(~np.isnan(t), axis=1).max(initial=0)))
    t = t[:, :keep]
    match = np.abs(t[:, :, None] - outer[:, None, :]) < _SAME_BORDER_M
    has = match.any(-1)
    first = np.argmax(match, axis=-1)
    marks = np.where(has, np.take_along_axis(mark, first, axis=1), 0)
    return t, marks.astype(np.int64), use.sum(axis=1).astype(np.int64)


def _inner_id(lane_id: int) -> int:
    if lane_id == 0:
        return 0
    return lane_id - 1 if lane_id > 0 else lane_id + 1


def _mark_codes(marks: Sequence[Any], local_s: FloatArray, vocab: dict[str, int]) -> IntArray:
    if not marks:
        return np.zeros(len(local_s), dtype=np.int64)
    ordered = sorted(marks, key=lambda m: m.s_offset_m)
    codes = np.array([vocab.setdefault(m.type, len(vocab)) for m in ordered], dtype=np.int64)
    starts = np.array([m.s_offset_m for m in ordered])
    index = np.searchsorted(starts, local_s, side="right") - 1
    return np.where(index >= 0, codes[np.clip(index, 0, None)], 0).astype(np.int64)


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
) -> list[tuple[str, Evaluation]]:
    """``lidar2xodr evaluate``: each map against ``reference`` (a file, or one of ``maps``
    by index); several comparisons add a pooled row named "all" (paper IV, reproducibility).
    Every row also carries the all-points figures and the drivability of its map.
    With ``plot``, the first comparison is drawn there (further ones as ``<stem>-<k>.png``).
    """
    from lidar2xodr.io.opendrive import read_opendrive

    if (reference is None) == (reference_index is None):
        raise InputError("give either a reference file or a reference index")
    docs = [read_opendrive(p) for p in maps]
    if reference is not None:
        ref_doc, ref_name = read_opendrive(reference), str(reference)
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
    rows = [
        (
            name,
            evaluate_maps(
                doc,
                ref_doc,
                step_m=step_m,
                coverage_radius_m=coverage_radius_m,
                drivability_step_m=drivability_step_m,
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
