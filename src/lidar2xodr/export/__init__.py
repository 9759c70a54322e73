"""OpenDRIVE export of the per-segment results (paper III-H).

The recipe (:func:`export_map`):

1. stitch (:mod:`.stitch`): order segments by time and OSM relation into chains of ways,
   list failures, bridge failed segments, append each successor's first point, flag lateral
   offsets above the threshold;
2. find exits / entries of each chain (:mod:`.junctions`) and cut the chain into roads: one
   per OSM way, plus the junction's main connecting road at each ramp node;
3. fit the chain's plan view (:mod:`.fit` on the splines of :mod:`.hermite`, erratic
   stretches bridged by :mod:`.erratic`): paramPoly3 pieces, end-weighted, C1 at every joint
   and across linked roads, piece length by tolerance; elevation and superelevation cubics
   per segment (:mod:`.profile`);
4. lanes (:mod:`.roads`): laneOffset, widths, marks, sections, links;
5. ramps as junctions with roads along the OSM link ways (:mod:`.ramps`); header (:mod:`.header`).

A road with bridged stretches (failed segments, :mod:`.stitch`) says so: one
``<userData code="lidar2xodr:source" value="SOURCE S_START S_END"/>`` per stretch of one
source (``measured``, ``bridged`` between measured neighbours, ``osm`` with an end pose from
OSM; s in metres of the road); a road measured throughout has none. A chain whose plan view
cannot be fitted (too few points) is left out alone: its segments are listed as failed with
the reason (``unfitted``), the other chains are exported.

Every number comes from ``ExportConfig`` (``params``), threaded down as keyword arguments;
the plan-view fit takes its many as one :class:`~.fit.PlanFitSettings`
(:func:`plan_fit_settings`).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from lidar2xodr.config import ExportConfig, Profile
from lidar2xodr.errors import ConfigError, SegmentError
from lidar2xodr.export.aux_lanes import (
    AuxLane,
    AuxLaneSettings,
    at_road_joints,
    clear_of_fades,
    find_aux_lane,
    guessed_aux_lane,
    with_aux_lanes,
)
from lidar2xodr.export.fit import PlanFit, PlanFitSettings, fit_plan_view
from lidar2xodr.export.header import make_header
from lidar2xodr.export.junctions import (
    RampGeometry,
    RampSite,
    find_ramps,
    main_connection,
    numbered,
    osm_node_sigma_m,
    ramp_roads,
)
from lidar2xodr.export.profile import (
    clip_cubics,
    compact_cubics,
    fit_profile,
    profile_knots,
)
from lidar2xodr.export.ramps import RampFitSettings
from lidar2xodr.export.roads import (
    BorderOffsets,
    ChainLayout,
    TaperSettings,
    border_offsets,
    chain_layout,
    lane_count,
    lane_sections_for,
    link_lane_ends,
    project_borders,
    superelevation_of,
)
from lidar2xodr.export.stitch import Chain, stitch_segments
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import FloatArray, OsmNetwork, Segment, SegmentResult
from lidar2xodr.model.opendrive import (
    SOURCE_USER_DATA,
    Cubic,
    Junction,
    MarkedStretch,
    OpenDrive,
    Road,
    RoadLink,
    RoadMark,
    guessed_user_data,
    marked_stretches,
)

__all__ = ["ExportReport", "export_map", "plan_fit_settings"]

log = logging.getLogger(__name__)

_REV_MINOR = {"1.6": 6, "1.7": 7}


@dataclass(frozen=True)
class ExportReport:
    """What the export did. ``flagged``: segment id -> reasons (review); ``failed``: segment
    ids listed for manual work (bridged in the map where a neighbour was measured);
    ``fit_residual_max_m`` / ``fit_residual_rms_m``: input reference points vs the fitted
    plan view; ``geometries``: paramPoly3 pieces written; ``bridged_length_m``: driven
    length of the bridged segments in the map; ``unfitted``: segment id -> reason, for the
    segments of chains whose plan view could not be fitted (also in ``failed``);
    ``marked``: every bridged, OSM-only and guessed stretch of the map's roads (their
    ``<userData>``), ``guessed_length_m`` the guessed ones' total length (lane stretches)."""

    roads: int
    junctions: int
    driven_length_m: float
    converted_length_m: float
    flagged: Mapping[str, tuple[str, ...]]
    failed: tuple[str, ...]
    geometries: int = 0
    fit_residual_max_m: float = 0.0
    fit_residual_rms_m: float = 0.0
    bridged_length_m: float = 0.0
    unfitted: Mapping[str, str] = field(default_factory=dict)
    marked: tuple[MarkedStretch, ...] = ()

    @property
    def guessed_length_m(self) -> float:
        return float(sum(m.length_m for m in self.marked if m.kind == "guessed"))


@dataclass(frozen=True, slots=True)
class _Span:
    start_m: float
    end_m: float
    first_piece: int
    site: RampSite | None  # set on the junction's main connecting road


@dataclass
class _Ids:
    value: int = 0

    def next(self) -> str:
        self.value += 1
        return str(self.value)


@dataclass(frozen=True, slots=True)
class _ChainOut:
    roads: tuple[Road, ...]
    junctions: tuple[Junction, ...]
    residual_m: FloatArray


def export_map(
    results: Sequence[SegmentResult],
    segments: Sequence[Segment],
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    profile: Profile,
    params: ExportConfig,
    failed: Sequence[str] = (),
    accuracy_m: float | None = None,
) -> tuple[OpenDrive, ExportReport]:
    """The OpenDRIVE map of all segments and what happened on the way (paper III-H)."""
    if params.odr_version not in _REV_MINOR:
        raise ConfigError(
            f"export.odr_version {params.odr_version!r} not supported; use "
            + " or ".join(sorted(_REV_MINOR))
        )
    stitched = stitch_segments(
        results,
        segments,
        network,
        frame=frame,
        lane_width_m=profile.lanes.lane_width_m,
        flag_lateral_offset_m=params.flag_lateral_offset_m,
        bridge_step_m=params.bridge_step_m,
        end_heading_points=params.end_heading_points,
        bridge_heading_m=params.bridge_heading_m,
        cut_feather_m=params.cut_feather_m,
        failed=failed,
    )
    fit = plan_fit_settings(params)
    driven_ways = {s.edge.way_id for s in segments}
    ids = _Ids()
    roads: list[Road] = []
    junctions: list[Junction] = []
    residuals: list[FloatArray] = [np.zeros(0)]
    unfitted: dict[str, str] = {}
    bridged_m = unfitted_m = 0.0
    for chain in stitched.chains:
        try:
            out = _export_chain(
                chain,
                network,
                driven_ways,
                frame=frame,
                profile=profile,
                params=params,
                fit=fit,
                ids=ids,
            )
        except SegmentError as err:
            first, last = chain.pieces[0].segment.id, chain.pieces[-1].segment.id
            log.warning("chain %s..%s left out: %s", first, last, err)
            unfitted |= {p.segment.id: f"export: {err}" for p in chain.pieces if not p.derived}
            unfitted_m += sum(p.segment.length_m for p in chain.pieces if not p.derived)
            continue
        roads.extend(out.roads)
        junctions.extend(out.junctions)
        residuals.append(out.residual_m)
        bridged_m += sum(p.segment.length_m for p in chain.pieces if p.derived)
    header = make_header(
        roads,
        frame=frame,
        date=params.date,
        rev_minor=_REV_MINOR[params.odr_version],
        bounds_step_m=params.bounds_step_m,
        accuracy_m=accuracy_m,
    )
    residual = np.concatenate(residuals)
    report = ExportReport(
        roads=len(roads),
        junctions=len(junctions),
        driven_length_m=stitched.driven_length_m,
        converted_length_m=stitched.converted_length_m - unfitted_m,
        flagged={k: v for k, v in stitched.flagged.items() if k not in unfitted},
        failed=tuple(sorted(set(stitched.failed) | set(unfitted))),
        geometries=sum(len(r.plan_view) for r in roads),
        fit_residual_max_m=float(residual.max(initial=0.0)),
        fit_residual_rms_m=float(np.sqrt(np.mean(residual**2))) if residual.size else 0.0,
        bridged_length_m=float(bridged_m),
        unfitted=unfitted,
        marked=marked_stretches(roads),
    )
    return OpenDrive(header, tuple(roads), tuple(junctions)), report


def plan_fit_settings(params: ExportConfig) -> PlanFitSettings:
    """The settings of the plan-view fit (paper III-H) from the export config."""
    return PlanFitSettings(
        tolerance_m=params.fit_tolerance_m,
        residual_window_m=params.fit_residual_window_m,
        min_piece_m=params.min_piece_length_m,
        max_piece_m=params.max_piece_length_m,
        arc_tolerance_m=params.fit_arc_tolerance_m,
        arc_margin=params.fit_arc_margin,
        bending_weight=params.fit_bending_weight,
        settle_rounds=params.fit_settle_rounds,
        max_split_rounds=params.fit_max_split_rounds,
        max_arc_growth=params.fit_max_arc_growth,
        max_turn_rad=params.fit_max_turn_rad,
        turn_base_m=params.fit_turn_base_m,
        turn_margin_m=params.fit_turn_margin_m,
        spike_base_m=params.fit_spike_base_m,
        spike_m=params.fit_spike_m,
        fill_m=params.fit_fill_m,
    )


# --------------------------------------------------------------------------- one chain
def _chain_points(chain: Chain, end_weight: float) -> tuple[FloatArray, FloatArray, list[int]]:
    """Concatenated points (N, 3), weights (N,) and the point index of each piece start
    (plus the last point): the successor's first point is shared, not repeated."""
    parts = [chain.pieces[0].points_m]
    bounds = [0]
    count = len(parts[0])
    for piece in chain.pieces[1:]:
        bounds.append(count - 1)
        parts.append(piece.points_m[1:])
        count += len(parts[-1])
    points = np.vstack(parts)
    bounds.append(len(points) - 1)
    weights = np.ones(len(points))
    weights[bounds] = end_weight
    return points, weights, bounds


def _cuts(
    chain: Chain, points: FloatArray, bounds: list[int], sites: list[RampSite], length_m: float
) -> tuple[list[int], dict[int, RampSite]]:
    """Point indices of road cuts, and the cut index where each junction road starts: the
    junction's main connecting road begins at an exit's node (the ramp leaves where the
    incoming road ends) and ends at an entry's node (the ramp joins where the outgoing road
    begins)."""
    cuts = {
        bounds[k]
        for k in range(1, len(chain.pieces))
        if (chain.pieces[k].edge.way_id, chain.pieces[k].edge.forward)
        != (chain.pieces[k - 1].edge.way_id, chain.pieces[k - 1].edge.forward)
    }
    cuts |= {bounds[site.boundary] for site in sites}
    q = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points[:, :2], axis=0).T))])
    starts: dict[int, RampSite] = {}
    ordered = sorted(cuts | {len(points) - 1})
    for site in sites:
        a = bounds[site.boundary]
        if site.kind == "exit":
            nxt = next(c for c in ordered if c > a)
            end = int(np.searchsorted(q, q[a] + min(length_m, (q[nxt] - q[a]) / 2)))
            if a < end < nxt:
                cuts.add(end)
                starts[a] = site
        else:
            prv = max((c for c in ordered if c < a), default=0)
            start = int(np.searchsorted(q, q[a] - min(length_m, (q[a] - q[prv]) / 2)))
            if prv < start < a:
                cuts.add(start)
                starts[start] = site
    return sorted(cuts), starts


def _export_chain(
    chain: Chain,
    network: OsmNetwork,
    driven_ways: set[int],
    *,
    frame: LocalFrame,
    profile: Profile,
    params: ExportConfig,
    fit: PlanFitSettings,
    ids: _Ids,
) -> _ChainOut:
    points, weights, bounds = _chain_points(chain, params.end_weight)
    sites = find_ramps(chain, network, driven_ways, frame=frame)
    cuts, junction_starts = _cuts(chain, points, bounds, sites, params.junction_length_m)
    plan = fit_plan_view(points, weights=weights, forced_index=cuts, settings=fit)
    cut_s = dict(zip([0, *cuts, len(points) - 1], plan.forced_s_m.tolist(), strict=True))
    piece_s = np.array([cut_s.get(b, float(plan.point_s_m[b])) for b in bounds])
    piece_s[0], piece_s[-1] = 0.0, plan.length_m
    knots = profile_knots(np.concatenate([piece_s, plan.forced_s_m]), params.max_piece_length_m)
    pull = params.profile_pull_scale
    elevation = compact_cubics(
        fit_profile(plan.point_s_m, points[:, 2], knots_s_m=knots, pull_scale=pull)
    )
    projected = project_borders(chain, plan, step_m=params.projection_step_m)
    superelevation = superelevation_of(chain, projected, elevation, knots, pull_scale=pull)
    borders = border_offsets(chain, projected, piece_s)
    layout = chain_layout(
        chain,
        plan,
        piece_s,
        borders,
        profile=profile,
        taper=TaperSettings(
            length_m=params.taper_length_m,
            search_m=params.taper_search_m,
            min_length_m=params.taper_min_length_m,
            min_points=params.taper_min_points,
            min_width_m=params.taper_min_width_m,
            max_width_m=params.aux_lane_max_width_m,
        ),
        projection_step_m=params.projection_step_m,
        width_step_m=params.width_sample_step_m,
        pull_scale=pull,
    )
    spans = _spans(cuts, junction_starts, cut_s, bounds)
    aux = clear_of_fades(
        layout, _aux_lanes(chain, plan, piece_s, spans, borders, params=params, profile=profile)
    )
    layout = with_aux_lanes(
        layout,
        aux,
        edge=RoadMark(0.0, "solid", profile.markings.edge_width_m),
        separator=RoadMark(0.0, "broken", profile.markings.edge_width_m),
    )
    roads = [
        _road(
            ids.next(),
            chain,
            span,
            plan,
            piece_s=piece_s,
            elevation=elevation,
            superelevation=superelevation,
            layout=layout,
        )
        for span in spans
    ]
    roads = [_mark_guessed(r, span, aux, layout) for r, span in zip(roads, spans, strict=True)]
    roads = _link_roads(roads, spans)
    sigma_m = (
        _ramp_node_sigma_m(chain, roads, network, frame=frame, params=params) if sites else 0.0
    )
    roads, junctions = _junctions(roads, spans, params, profile, ids, node_sigma_m=sigma_m)
    return _ChainOut(tuple(roads), tuple(junctions), plan.residual_m)


def _ramp_node_sigma_m(
    chain: Chain,
    roads: Sequence[Road],
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    params: ExportConfig,
) -> float:
    """The OSM node sigma of the chain's ramp fits: measured on its own carriageway
    (:func:`osm_node_sigma_m`) with at least ``ramp_osm_sigma_min_nodes`` nodes, floored at
    ``ramp_osm_sigma_floor_m``; else ``ramp_osm_sigma_m``."""
    sigma_m, nodes = osm_node_sigma_m(
        chain, roads, network, frame=frame, max_offset_m=params.ramp_osm_max_offset_m
    )
    first = chain.pieces[0].segment.id
    if nodes < params.ramp_osm_sigma_min_nodes:
        log.info(
            "chain %s: %d OSM nodes on the measured carriageway: ramps fitted with the "
            "configured node sigma %.2f m",
            first,
            nodes,
            params.ramp_osm_sigma_m,
        )
        return params.ramp_osm_sigma_m
    log.info(
        "chain %s: its %d OSM nodes lie %.2f m (robust sigma) off the measured carriageway: "
        "the ramps' link way nodes are weighed by that",
        first,
        nodes,
        sigma_m,
    )
    return max(sigma_m, params.ramp_osm_sigma_floor_m)


def _mark_guessed(road: Road, span: _Span, aux: Sequence[AuxLane], layout: ChainLayout) -> Road:
    """``<userData code="lidar2xodr:guessed" value="lane ID S_START S_END"/>`` for every
    stretch of a guessed auxiliary lane, and of a lane count change's fade the stripes did
    not show, on the road (road s, m)."""
    marks = []
    for sec in layout.sections:
        lo, hi = max(sec.start_m, span.start_m), min(sec.end_m, span.end_m)
        fading = [ln.id for ln in sec.lanes if ln.fade]
        if sec.guessed and fading and hi - lo > 1e-6:
            marks.append(guessed_user_data(fading[0], lo - span.start_m, hi - span.start_m))
    for lane in aux:
        guessed = lane.guessed_s_m()
        if guessed is None:
            continue
        lo, hi = max(guessed[0], span.start_m), min(guessed[1], span.end_m)
        if hi - lo <= 1e-6:
            continue
        section = road.lane_sections[-1 if lane.kind == "exit" else 0]
        lane_id = min(ln.id for ln in section.right if ln.type == "driving")
        marks.append(guessed_user_data(lane_id, lo - span.start_m, hi - span.start_m))
    return replace(road, user_data=(*road.user_data, *marks)) if marks else road


def _aux_lanes(
    chain: Chain,
    plan: PlanFit,
    piece_s: FloatArray,
    spans: list[_Span],
    borders: BorderOffsets,
    *,
    params: ExportConfig,
    profile: Profile,
) -> list[AuxLane]:
    """The deceleration lane before each exit, the acceleration lane after each entry, where
    the stripes show one, else as the profile expects (:mod:`.aux_lanes`): it ends where the
    junction's main connecting road starts (an exit), or starts where it ends (an entry).
    ``borders``: the chain's measured border points (:func:`.roads.border_offsets`)."""
    settings = AuxLaneSettings(
        params.aux_lane_search_m,
        params.aux_lane_min_width_m,
        params.aux_lane_max_width_m,
        params.aux_lane_taper_m,
        params.aux_lane_max_gap_m,
        params.aux_lane_min_points,
        params.aux_lane_width_tolerance_m,
        params.taper_min_width_m,
        profile.lanes.aux_lane_length_m,
    )
    out: list[AuxLane] = []
    for span in spans:
        if span.site is None:
            continue
        exit_ = span.site.kind == "exit"
        piece = chain.pieces[span.site.boundary - 1 if exit_ else span.site.boundary]
        lane = find_aux_lane(
            chain,
            plan,
            piece_s,
            borders,
            kind=span.site.kind,
            junction_s_m=span.start_m if exit_ else span.end_m,
            lanes=lane_count(piece),
            settings=settings,
            step_m=params.projection_step_m,
        )
        if lane is None:
            lane = guessed_aux_lane(
                span.site.kind,
                junction_s_m=span.start_m if exit_ else span.end_m,
                length_m=profile.lanes.aux_lane_length_m,
                width_m=profile.lanes.link_lane_width_m,
                taper_m=params.aux_lane_taper_m,
                chain_length_m=plan.length_m,
            )
            if lane is not None:
                log.info(
                    "%s at node %d: no exit / entry lane in the stripes, the profile's %.0f m "
                    "assumed",
                    span.site.kind,
                    span.site.node,
                    profile.lanes.aux_lane_length_m,
                )
        if lane is not None:
            joints = [s.start_m for s in spans] + [spans[-1].end_m]
            out.append(at_road_joints(lane, joints, params.min_piece_length_m))
    return out


def _spans(
    cuts: list[int], starts: Mapping[int, RampSite], cut_s: Mapping[int, float], bounds: list[int]
) -> list[_Span]:
    edges = [0, *cuts, max(cut_s)]
    spans = []
    for a, b in itertools.pairwise(edges):
        first_piece = int(np.searchsorted(bounds, a, side="right")) - 1
        spans.append(_Span(cut_s[a], cut_s[b], first_piece, starts.get(a)))
    return spans


def _road(
    road_id: str,
    chain: Chain,
    span: _Span,
    plan: PlanFit,
    *,
    piece_s: FloatArray,
    elevation: tuple[Cubic, ...],
    superelevation: tuple[Cubic, ...],
    layout: ChainLayout,
) -> Road:
    first, stop = np.searchsorted(plan.knot_s_m[:-1], [span.start_m - 1e-6, span.end_m - 1e-6])
    geoms = plan.geometries[int(first) : int(stop)]
    plan_view = []
    s = 0.0
    for g in geoms:
        plan_view.append(replace(g, s_m=s))
        s += g.length_m
    start, end = geoms[0].s_m, geoms[0].s_m + s
    edge = chain.pieces[span.first_piece].edge
    name = f"way {edge.way_id}" + ("" if edge.forward else " backward")
    return Road(
        road_id,
        s,
        tuple(plan_view),
        lane_sections_for(layout, start, end),
        name=name if span.site is None else f"{name} at {span.site.kind} node {span.site.node}",
        elevation=clip_cubics(elevation, start, end),
        superelevation=clip_cubics(superelevation, start, end),
        lane_offset=(Cubic(0.0, layout.lane_offset_m),),
        road_type="motorway",
        speed_kmh=edge.maxspeed_kmh,
        user_data=_sources(chain, piece_s, start, end),
    )


def _sources(
    chain: Chain, piece_s: FloatArray, start_m: float, end_m: float
) -> tuple[tuple[str, str], ...]:
    """The road's ``lidar2xodr:source`` userData (module docstring): one per stretch of one
    source within chain s [start_m, end_m] (``piece_s``: chain s of each piece start, and
    the end); none when measured throughout."""
    stretches: list[tuple[str, float, float]] = []
    for piece, a, b in zip(chain.pieces, piece_s[:-1], piece_s[1:], strict=True):
        lo, hi = max(float(a), start_m), min(float(b), end_m)
        if hi - lo <= 1e-6:
            continue
        if stretches and stretches[-1][0] == piece.source:
            stretches[-1] = (piece.source, stretches[-1][1], hi)
        else:
            stretches.append((piece.source, lo, hi))
    if all(source == "measured" for source, _, _ in stretches):
        return ()
    return tuple(
        (SOURCE_USER_DATA, f"{source} {lo - start_m:.3f} {hi - start_m:.3f}")
        for source, lo, hi in stretches
    )


def _link_roads(roads: list[Road], spans: list[_Span]) -> list[Road]:
    """Road and lane links between consecutive roads of a chain (both directions)."""
    out = list(roads)
    for k in range(len(out) - 1):
        a, b = out[k], out[k + 1]
        out[k] = replace(a, successor=RoadLink("road", b.id, "start"))
        out[k + 1] = replace(b, predecessor=RoadLink("road", a.id, "end"))
    for k, road in enumerate(out):
        pred = roads[k - 1].lane_sections[-1] if k > 0 else None
        succ = roads[k + 1].lane_sections[0] if k + 1 < len(roads) else None
        out[k] = replace(
            road,
            lane_sections=link_lane_ends(road.lane_sections, predecessor=pred, successor=succ),
        )
    del spans
    return out


def _junctions(
    roads: list[Road],
    spans: list[_Span],
    params: ExportConfig,
    profile: Profile,
    ids: _Ids,
    *,
    node_sigma_m: float,
) -> tuple[list[Road], list[Junction]]:
    """Turn the connecting road of every ramp site into a junction with its ramp, fitted
    with ``node_sigma_m`` for the link way's nodes (:func:`_ramp_node_sigma_m`)."""
    out = list(roads)
    extra: list[Road] = []
    junctions: list[Junction] = []
    geometry = RampGeometry(
        params.ramp_length_m,
        profile.lanes.link_lane_width_m,
        profile.markings.edge_width_m,
        params.ramp_open_width_m,
        RampFitSettings(
            params.ramp_knot_spacing_m,
            node_sigma_m,
            params.ramp_curvature_change_sigma_per_m,
        ),
    )
    for k, span in enumerate(spans):
        if span.site is None or k == 0 or k + 1 >= len(out):
            continue
        jid = ids.next()
        a, m, b = out[k - 1], out[k], out[k + 1]
        ramp_id, tail_id = ids.next(), ids.next()
        ramp, tail, ramp_conn = ramp_roads(
            span.site,
            a if span.site.kind == "exit" else b,
            ramp_id=ramp_id,
            tail_id=tail_id,
            junction_id=jid,
            geometry=geometry,
        )
        out[k - 1] = replace(a, successor=RoadLink("junction", jid))
        out[k + 1] = replace(b, predecessor=RoadLink("junction", jid))
        out[k] = replace(m, junction=jid)
        out[k - 1] = replace(out[k - 1], lane_sections=_unlink(out[k - 1], "succ"))
        out[k + 1] = replace(out[k + 1], lane_sections=_unlink(out[k + 1], "pred"))
        connections = {0: main_connection(a, m), 1: ramp_conn}
        junctions.append(
            Junction(jid, numbered(connections), name=f"{span.site.kind} at node {span.site.node}")
        )
        extra.extend([ramp, tail])
    return out + extra, junctions


def _unlink(road: Road, side: str) -> tuple:  # type: ignore[type-arg]
    """Lane links towards a junction live in its connections, not in the lanes."""
    sections = list(road.lane_sections)
    k = -1 if side == "succ" else 0
    sec = sections[k]
    lanes = tuple(
        replace(ln, successor=None) if side == "succ" else replace(ln, predecessor=None)
        for ln in sec.right
    )
    sections[k] = replace(sec, right=lanes)
    return tuple(sections)
