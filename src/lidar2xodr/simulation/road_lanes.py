"""The lanes and painted lines of a simulated carriageway: the lane and stripe truth types,
the lane intervals (one OpenDRIVE lane section each, cut at every lane-count, taper and
ramp-lane change) with their widths and marks, the s of the spec's events, and the stripes
along the lane borders (dash phase, missing and worn dashes drawn from the RNG).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.config import Profile
from lidar2xodr.model import FloatArray

if TYPE_CHECKING:
    from lidar2xodr.simulation.road import RoadSpec

LaneKind = Literal["driving", "shoulder", "exit", "entry"]
MarkKind = Literal["solid", "broken", "none"]
_Style = tuple[MarkKind, float, float, float]  # mark, width, dash, gap
_SOLID = "solid"


# =========================================================================== truth types
@dataclass(frozen=True, slots=True)
class LaneDef:
    """One lane of a lane section: ``width`` a cubic in ds from the section start;
    ``mark`` the line on its right (outer) border; ``key`` links it across sections."""

    key: str
    kind: LaneKind
    width: tuple[float, float, float, float]
    mark: MarkKind
    mark_width_m: float = 0.0
    dash_m: float = 0.0
    gap_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Interval:
    """A stretch [s0_m, s1_m) of constant lane structure (one OpenDRIVE lane section)."""

    s0_m: float
    s1_m: float
    lanes: tuple[LaneDef, ...]

    @property
    def driving(self) -> int:
        return sum(1 for lane in self.lanes if lane.kind == "driving" and lane.key != "taper")


@dataclass(frozen=True, slots=True)
class StripeTruth:
    """One painted line along a lane border (paper III-D to III-F).

    ``border_index``: 0 = left edge of lane 1, k = right border of lane k (from the left).
    ``dashes_s_m``: (K, 2) [s_from, s_to] of each painted dash (solid: one interval); missing
    dashes are not listed; ``worn_mask``: (K,) True = worn (reflectivity 15-30).
    ``reflectivity``: (K,) base Livox reflectivity of each dash.
    """

    border_index: int
    kind: Literal["solid", "dashed"]
    width_m: float
    s_start_m: float
    s_end_m: float
    dashes_s_m: FloatArray
    worn_mask: NDArray[np.bool_]
    reflectivity: FloatArray


# --------------------------------------------------------------------------- lanes
def _smooth(w0: float, w1: float, length: float) -> tuple[float, float, float, float]:
    """Cubic width from w0 to w1 over length with zero slope at both ends (taper)."""
    dw = w1 - w0
    return (w0, 0.0, 3 * dw / length**2, -2 * dw / length**3)


def event_s_m(spec: RoadSpec) -> dict[str, float]:
    """s (m) of each lane and ramp event the spec places (its fraction times the length)."""
    return {
        name: getattr(spec, f"{name}_at") * spec.length_m
        for name in ("lane_drop", "lane_add", "exit", "entry")
        if getattr(spec, f"{name}_at") is not None
    }


def generate_intervals(spec: RoadSpec, profile: Profile) -> tuple[Interval, ...]:
    """Lane sections: boundaries at every lane-count, taper and ramp-lane change."""
    rules, marks = profile.lanes, profile.markings
    w_lane = spec.lane_width_m or rules.lane_width_m
    w_right = spec.right_lane_width_m or rules.right_lane_width_m
    w_shoulder = rules.shoulder_width_m if spec.shoulder_width_m is None else spec.shoulder_width_m
    w_link = rules.link_lane_width_m
    ev = event_s_m(spec)
    tl, rt, rp = spec.taper_length_m, spec.ramp_taper_m, spec.ramp_parallel_m
    cuts = {0.0, spec.length_m}
    if "lane_drop" in ev:
        cuts |= {ev["lane_drop"], ev["lane_drop"] + tl}
    if "lane_add" in ev:
        cuts |= {ev["lane_add"], ev["lane_add"] + tl}
    if "exit" in ev:
        cuts |= {ev["exit"] - rp - rt, ev["exit"] - rp, ev["exit"]}
    if "entry" in ev:
        cuts |= {ev["entry"], ev["entry"] + rp, ev["entry"] + rp + rt}
    bounds = sorted(c for c in cuts if 0.0 <= c <= spec.length_m)
    edge: _Style = ("solid", marks.edge_width_m, 0.0, 0.0)
    sep: _Style = ("broken", marks.separator_width_m, marks.dash_length_m, marks.gap_length_m)
    ramp_line: _Style = ("broken", spec.ramp_line_width_m, spec.ramp_dash_m, spec.ramp_gap_m)

    def width_of(k: int) -> float:
        return w_right if k >= spec.lanes else w_lane

    out: list[Interval] = []
    for s0, s1 in itertools.pairwise(bounds):
        mid, length = (s0 + s1) / 2, s1 - s0
        n = spec.lanes
        taper: tuple[float, float, float, float] | None = None
        if "lane_drop" in ev and mid > ev["lane_drop"]:
            if mid < ev["lane_drop"] + tl:
                taper = _smooth(width_of(n), 0.0, length)
            n -= 1
        if "lane_add" in ev and mid > ev["lane_add"]:
            if mid < ev["lane_add"] + tl:
                taper = _smooth(0.0, width_of(n + 1), length)
            else:
                n += 1
        special: LaneDef | None = None
        if "exit" in ev and ev["exit"] - rp - rt < mid < ev["exit"]:
            w = _smooth(0.0, w_link, length) if mid < ev["exit"] - rp else (w_link, 0.0, 0.0, 0.0)
            special = LaneDef("exit", "exit", w, *edge)
        if "entry" in ev and ev["entry"] < mid < ev["entry"] + rp + rt:
            w = (w_link, 0.0, 0.0, 0.0) if mid < ev["entry"] + rp else _smooth(w_link, 0.0, length)
            special = LaneDef("entry", "entry", w, *edge)
        lanes: list[LaneDef] = []
        for k in range(1, n + 1):
            last = k == n and taper is None
            style = (edge if special is None else ramp_line) if last else sep
            lanes.append(LaneDef(f"d{k}", "driving", (width_of(k), 0.0, 0.0, 0.0), *style))
        if taper is not None:
            style = edge if special is None else ramp_line
            lanes.append(LaneDef("taper", "driving", taper, *style))
        if special is not None:
            lanes.append(special)
        elif w_shoulder > 0:
            lanes.append(LaneDef("shoulder", "shoulder", (w_shoulder, 0.0, 0.0, 0.0), "none"))
        out.append(Interval(s0, s1, tuple(lanes)))
    return tuple(out)


# --------------------------------------------------------------------------- markings
def generate_stripes(
    spec: RoadSpec, profile: Profile, intervals: Sequence[Interval], rng: np.random.Generator
) -> tuple[StripeTruth, ...]:
    """Painted lines per border, merged across sections with the same style; dashes with a
    random phase, a share missing and a share worn."""
    runs: list[
        tuple[int, str, float, float, float, float, float]
    ] = []  # border, kind, w, dash, gap, s0, s1
    for iv in intervals:
        styles = [(0, _SOLID, profile.markings.edge_width_m, 0.0, 0.0)]
        styles += [
            (j, lane.mark, lane.mark_width_m, lane.dash_m, lane.gap_m)
            for j, lane in enumerate(iv.lanes, start=1)
            if lane.mark != "none"
        ]
        for border, kind, width, dash, gap in styles:
            prev = next((r for r in reversed(runs) if r[0] == border and r[6] == iv.s0_m), None)
            if prev is not None and prev[1:5] == (kind, width, dash, gap):
                runs[runs.index(prev)] = (*prev[:6], iv.s1_m)
            else:
                runs.append((border, kind, width, dash, gap, iv.s0_m, iv.s1_m))
    stripes = []
    for border, kind, width, dash, gap, s0, s1 in sorted(runs, key=lambda r: (r[5], r[0])):
        if kind == _SOLID:
            dashes = np.array([[s0, s1]])
        else:
            period = dash + gap
            first = s0 + float(rng.uniform(0.0, period)) - period
            starts = first + period * np.arange(int((s1 - first) / period) + 2)
            dashes = np.column_stack([np.maximum(starts, s0), np.minimum(starts + dash, s1)])
            dashes = dashes[dashes[:, 1] - dashes[:, 0] >= 0.5]
        if kind != _SOLID and dashes.size:
            keep = rng.random(len(dashes)) >= spec.missing_fraction
            dashes = dashes[keep]
        worn = (
            (rng.random(len(dashes)) < spec.worn_fraction)
            if kind != _SOLID
            else np.zeros(len(dashes), bool)
        )
        refl = np.where(
            worn, rng.uniform(15.0, 30.0, len(dashes)), rng.uniform(35.0, 90.0, len(dashes))
        )
        stripes.append(
            StripeTruth(
                border,
                "solid" if kind == _SOLID else "dashed",
                width,
                s0,
                s1,
                dashes.reshape(-1, 2),
                worn.astype(np.bool_),
                refl,
            )
        )
    return tuple(stripes)
