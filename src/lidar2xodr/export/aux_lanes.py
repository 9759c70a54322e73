"""Deceleration and acceleration lanes at exits and entries, from the stripes (paper III-H).

OSM ``lanes`` often leaves out the auxiliary lane beside the carriageway before an exit
(after an entry), and so does lane matching, which matches OSM's count (III-G): the right
border of the last lane is then the broad broken line between it and the auxiliary lane, and
the auxiliary lane's own edge line stays an unmatched stripe about one lane width further
right. Without that lane the ramp would branch one lane too far left.

Where the stripes show none (the edge line, seen from the far lane, had too few points), the
national profile's expectation is taken instead (``aux_lane_length_m``, 0: none) and said
so: ``<userData code="lidar2xodr:guessed" value="lane ID S_START S_END"/>`` on the roads.

Here, per ramp site of a chain (:mod:`.junctions`), the unmatched stripes of the pieces within
``search_m`` before an exit (after an entry) are projected onto the fitted reference line;
those ``min_width_m``..``max_width_m`` right of the last lane's right border and within
``width_tolerance_m`` of their median (a line a lane width out; other paint and noise lie
anywhere), in a run that reaches the junction with gaps of at most ``max_gap_m``, are the
auxiliary lane's edge. The lane (type ``driving``: traffic drives on it) is added to the
layout right of the last lane, at the median measured width, from the junction up to its
taper of ``taper_m`` (fading in before an exit, out after an entry). The taper is fitted to
the run's outermost points and to the line's points beyond the run, within a taper of it and
nearer the last lane than ``min_width_m`` (down to ``taper_min_width_m``): a line seen into
the taper is nearer the last lane there, and from the far lanes it is often seen there
alone. Seen at full width to its end, the lane runs at full width at least to there and at
least the profile's ``aux_lane_length_m`` (``length_m``) from the junction, its taper
beyond; what lies beyond the outermost point is marked guessed as above. The shoulder moves
one id out. A site with fewer than ``min_points`` such points gets none.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from lidar2xodr.export.fit import PlanFit
from lidar2xodr.export.profile import shift_cubic
from lidar2xodr.export.roads import (
    BorderOffsets,
    ChainLayout,
    ChainSection,
    LaneSpec,
    fade_share,
    outside_offsets,
)
from lidar2xodr.export.stitch import Chain
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Cubic, RoadMark

_MIN_TAPER_M = 1.0  # numerical: a shorter taper is none (the lane starts at full width)


@dataclass(frozen=True, slots=True)
class AuxLaneSettings:
    """``ExportConfig`` aux_lane_*: search length, width range, taper, gap (m), points, how
    far from the lane's width its edge line's points lie (m); ``taper_min_width_m``
    (``ExportConfig.taper_min_width_m``): an edge line point in the taper counts from this
    far right of the last lane; ``length_m``: the profile's ``aux_lane_length_m``, the
    shortest a lane whose taper is not seen is taken to run at full width (0: none)."""

    search_m: float
    min_width_m: float
    max_width_m: float
    taper_m: float
    max_gap_m: float
    min_points: int
    width_tolerance_m: float
    taper_min_width_m: float
    length_m: float = 0.0


@dataclass(frozen=True, slots=True)
class AuxLane:
    """An auxiliary lane over chain s [start_m, end_m]: ``kind`` exit (fades in at the start)
    or entry (fades out at the end), ``width_m`` measured, ``taper_m`` its fading length;
    ``seen_to_m``: chain s up to which, from the junction, the stripes showed it; from there
    to its far end (where it opens before an exit, closes after an entry) the profile placed
    it (from the junction: :func:`guessed_aux_lane`); None: all of it seen.
    """

    kind: Literal["exit", "entry"]
    start_m: float
    end_m: float
    width_m: float
    taper_m: float
    seen_to_m: float | None = None

    def guessed_s_m(self) -> tuple[float, float] | None:
        """Chain s (start, end) of the stretch the profile placed, or None."""
        if self.seen_to_m is None:
            return None
        if self.kind == "exit":
            lo, hi = self.start_m, min(self.seen_to_m, self.end_m)
        else:
            lo, hi = max(self.seen_to_m, self.start_m), self.end_m
        return (lo, hi) if hi > lo else None


def find_aux_lane(
    chain: Chain,
    plan: PlanFit,
    piece_s_m: FloatArray,
    borders: BorderOffsets,
    *,
    kind: Literal["exit", "entry"],
    junction_s_m: float,
    lanes: int,
    settings: AuxLaneSettings,
    step_m: float,
) -> AuxLane | None:
    """The auxiliary lane that ends at ``junction_s_m`` (an exit) or starts there (an entry),
    right of lane ``lanes``, where the stripes show one (module docstring); ``borders``:
    the chain's measured border points (:func:`.roads.border_offsets`)."""
    lo, hi = (
        (junction_s_m - settings.search_m, junction_s_m)
        if kind == "exit"
        else (junction_s_m, junction_s_m + settings.search_m)
    )
    s, d = outside_offsets(
        chain, plan, piece_s_m, borders, lanes=lanes, window=(lo, hi), step_m=step_m
    )
    x = junction_s_m - s if kind == "exit" else s - junction_s_m  # from the junction outwards
    order = np.argsort(x)
    found = _edge_line(x[order], d[order], settings)
    if found is None:
        return None
    x_fit, d_fit, width, taper_seen = found
    taper = settings.taper_m
    full_to = _taper_end(x_fit, d_fit, width=width, taper_m=taper)
    seen_to: float | None = None
    if not taper_seen:  # at least as long as the profile expects; beyond the line: guessed
        reach = float(x_fit.max())
        seen_to = junction_s_m - reach if kind == "exit" else junction_s_m + reach
        full_to = max(full_to, settings.length_m)
    if kind == "exit":
        start = max(junction_s_m - full_to - taper, 0.0)
        taper = min(taper, junction_s_m - full_to)
        return AuxLane(kind, start, junction_s_m, width, taper, seen_to)
    end = min(junction_s_m + full_to + taper, plan.length_m)
    return AuxLane(kind, junction_s_m, end, width, end - junction_s_m - full_to, seen_to)


def _edge_line(
    x: FloatArray, d: FloatArray, settings: AuxLaneSettings
) -> tuple[FloatArray, FloatArray, float, bool] | None:
    """The auxiliary lane's edge line among the points at ``x`` (sorted, from the junction
    outwards) ``d`` right of the last lane (module docstring): its run and its points in
    the taper beyond, the lane's width, and whether any point beyond the run shows the
    taper (nearer the last lane than the width less the tolerance); None for fewer than
    ``min_points`` in the run."""
    in_range = (d >= settings.min_width_m) & (d <= settings.max_width_m)
    if not in_range.any():
        return None
    line = in_range & (np.abs(d - np.median(d[in_range])) <= settings.width_tolerance_m)
    run = _run_from(0.0, x[line], settings.max_gap_m)
    if run < settings.min_points:
        return None
    x_run, d_run = x[line][:run], d[line][:run]
    reach = float(x_run[-1])
    width = round(float(np.median(d_run)), 3)
    beyond = (x > reach) & (x <= reach + settings.taper_m) & (d >= settings.taper_min_width_m)
    fading = beyond & (d < settings.min_width_m)
    seen = bool((beyond & (d < width - settings.width_tolerance_m)).any())
    return np.concatenate([x_run, x[fading]]), np.concatenate([d_run, d[fading]]), width, seen


def _taper_end(s: FloatArray, d: FloatArray, *, width: float, taper_m: float) -> float:
    """Where the lane's full width ends, its fade out (:func:`.roads.fade_share` over ``taper_m``)
    fitted to its edge line's offsets ``d`` at ``s`` (s growing away from the junction):
    at the last point or up to a taper before it, as its points show (the outermost ones
    lie in the fade when the line is seen that far). Least squares over a 1 m grid; a line
    seen at full width to its end ends the full width there."""
    last = float(s.max())
    best_end, best_cost = last, np.inf
    for end in np.arange(last, last - taper_m - 1e-9, -1.0):
        cost = float(((d - width * fade_share((s - end) / taper_m)) ** 2).sum())
        if cost < best_cost - 1e-12:
            best_end, best_cost = float(end), cost
    return best_end


def guessed_aux_lane(
    kind: Literal["exit", "entry"],
    *,
    junction_s_m: float,
    length_m: float,
    width_m: float,
    taper_m: float,
    chain_length_m: float,
) -> AuxLane | None:
    """The auxiliary lane the national profile expects at an exit / entry where the stripes
    showed none (the LiDAR saw its edge line too seldom, e.g. from the far lane): its
    parallel ``length_m`` plus ``taper_m``, cut to the chain; None for ``length_m`` 0."""
    if length_m <= 0.0:
        return None
    if kind == "exit":
        start = max(junction_s_m - length_m - taper_m, 0.0)
        taper = min(taper_m, junction_s_m - start)
        return AuxLane(kind, start, junction_s_m, width_m, taper, junction_s_m)
    end = min(junction_s_m + length_m + taper_m, chain_length_m)
    taper = min(taper_m, end - junction_s_m)
    return AuxLane(kind, junction_s_m, end, width_m, taper, junction_s_m)


def at_road_joints(lane: AuxLane, joints_m: Sequence[float], near_m: float) -> AuxLane:
    """The lane's far end (where it opens before an exit, closes after an entry) moved onto
    a road joint (chain s ``joints_m``) less than ``near_m`` away, keeping where its taper
    meets its full width: a lane section of a few centimetres at a road's end is one no
    tool routes through."""
    far = lane.start_m if lane.kind == "exit" else lane.end_m
    nearest = min(joints_m, key=lambda j: abs(j - far), default=far)
    if abs(nearest - far) >= near_m or abs(nearest - far) < 1e-9:
        return lane
    moved = nearest - far if lane.kind == "entry" else far - nearest  # > 0: longer
    if lane.kind == "exit":
        return replace(lane, start_m=nearest, taper_m=lane.taper_m + moved)
    return replace(lane, end_m=nearest, taper_m=lane.taper_m + moved)


def _run_from(start_m: float, s: FloatArray, max_gap_m: float) -> int:
    """How many of ``s`` (sorted from the junction outwards) form a run that starts within
    ``max_gap_m`` of ``start_m`` with no gap longer than ``max_gap_m``."""
    last = start_m
    for k, value in enumerate(s):
        if abs(float(value) - last) > max_gap_m:
            return k
        last = float(value)
    return len(s)


def with_aux_lanes(
    layout: ChainLayout, aux: Sequence[AuxLane], *, edge: RoadMark, separator: RoadMark
) -> ChainLayout:
    """``layout`` with each auxiliary lane added right of the last driving lane of the
    sections it spans (split at its ends and its taper); ``edge``: its outer mark,
    ``separator``: the mark between it and the last lane (broken: drivers cross it to leave
    or after joining; a stripe classed solid there, a broad broken line seen sparsely, is
    overruled)."""
    sections = list(layout.sections)
    for found in aux:
        lane = _clear_of_fades(sections, found)
        if lane is None:
            continue
        cuts = [lane.start_m, lane.end_m]
        cuts.append(
            lane.start_m + lane.taper_m if lane.kind == "exit" else lane.end_m - lane.taper_m
        )
        for cut in cuts:
            sections = _split(sections, cut)
        sections = [_with_lane(sec, lane, edge, separator) for sec in sections]
    return ChainLayout(layout.lane_offset_m, tuple(sections))


def clear_of_fades(layout: ChainLayout, aux: Sequence[AuxLane]) -> list[AuxLane]:
    """The auxiliary lanes as :func:`with_aux_lanes` adds them to ``layout``: kept clear of
    its lane count changes, those left without room dropped."""
    cleared = (_clear_of_fades(layout.sections, lane) for lane in aux)
    return [lane for lane in cleared if lane is not None]


def _clear_of_fades(sections: Sequence[ChainSection], lane: AuxLane) -> AuxLane | None:
    """The auxiliary lane kept clear of the carriageway's own lane count changes (a lane
    drop or add: sections with a fading lane), which are left alone: an acceleration lane
    that runs into a lane drop ends where the drop begins, a deceleration lane starts after
    an add ends (at the junction it is what the ramp branches from); None when what is left
    is shorter than its taper."""
    fades = [
        sec
        for sec in sections
        if sec.start_m < lane.end_m - 1e-6
        and sec.end_m > lane.start_m + 1e-6
        and any(ln.fade for ln in sec.lanes)
    ]
    if not fades:
        return lane
    if lane.kind == "entry":
        lane = replace(lane, end_m=min(sec.start_m for sec in fades))
    else:
        lane = replace(lane, start_m=max(sec.end_m for sec in fades))
    return lane if lane.end_m - lane.start_m > lane.taper_m + _MIN_TAPER_M else None


def _split(sections: list[ChainSection], s_m: float) -> list[ChainSection]:
    out: list[ChainSection] = []
    for sec in sections:
        if sec.start_m + 1e-6 < s_m < sec.end_m - 1e-6:
            out += [replace(sec, end_m=s_m), replace(sec, start_m=s_m)]
        else:
            out.append(sec)
    return out


def _with_lane(sec: ChainSection, lane: AuxLane, edge: RoadMark, sep: RoadMark) -> ChainSection:
    if sec.start_m < lane.start_m - 1e-6 or sec.end_m > lane.end_m + 1e-6:
        return sec
    driving = [ln for ln in sec.lanes if ln.type == "driving"]
    last = min(ln.id for ln in driving)
    width, fade = _aux_width(lane, sec.start_m, sec.end_m)
    aux = LaneSpec(last - 1, "driving", (width,), edge, fade)
    lanes: list[LaneSpec] = []
    for ln in sec.lanes:
        if ln.type == "shoulder":
            lanes.append(replace(ln, id=ln.id - 1))
            continue
        keep = ln.id != last or ln.mark.type == "broken"
        lanes.append(ln if keep else replace(ln, mark=sep))
        if ln.id == last:
            lanes.append(aux)
    return replace(sec, lanes=tuple(sorted(lanes, key=lambda ln: -ln.id)))


def _aux_width(lane: AuxLane, start_m: float, end_m: float) -> tuple[Cubic, str]:
    """The lane's width over the section [start_m, end_m] and its fade flag.

    The taper is one smooth cubic 0 <-> w over ``lane.taper_m`` (zero slope at both ends),
    whatever sections it spans; the section where it is zero is "in" (exit) / "out" (entry)
    and holds it in section s, the others in chain s (:class:`.roads.LaneSpec`)."""
    w, taper = lane.width_m, lane.taper_m
    if taper < _MIN_TAPER_M:  # the lane is already there where the chain begins / ends
        return Cubic(0.0, w), ""
    if lane.kind == "exit" and start_m < lane.start_m + taper - 1e-6:
        ramp = Cubic(lane.start_m, 0.0, 0.0, 3 * w / taper**2, -2 * w / taper**3)
        if start_m <= lane.start_m + 1e-6:
            return replace(ramp, s_m=0.0), "in"
        return ramp, ""
    if lane.kind == "entry" and end_m > lane.end_m - taper + 1e-6:
        ramp = Cubic(lane.end_m - taper, w, 0.0, -3 * w / taper**2, 2 * w / taper**3)
        if end_m >= lane.end_m - 1e-6:
            return replace(shift_cubic(ramp, start_m), s_m=0.0), "out"
        return ramp, ""
    return Cubic(0.0, w), ""
