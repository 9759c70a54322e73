"""A CARLA-style drivability check: every lane followed at a fixed step (paper IV, issue 14).

A simulator does not read a map as a set of curves but as lanes it drives along: CARLA's
``Map.generate_waypoints(step)`` puts waypoints on the lane centres every ``step`` and
``Waypoint.next(step)`` carries a waypoint over the end of a lane into the lane it links to.
Where two consecutive waypoints are far more than a step apart, the simulated car jumps,
swerves or falls off: a lane-wide offset at a joint, an S-bend or loop of a lane border, a
link to the wrong lane. The accuracy figures (:mod:`~lidar2xodr.evaluation.metrics`) need a
reference; this check needs only the map.

What is measured (the map frame of the file, 3-D points from
:func:`lidar2xodr.geometry.road_xyz`, superelevation and elevation included):

- **Lanes**: every lane whose type is in ``lane_types`` (default: the driving types of
  :data:`DRIVING_LANE_TYPES`, as CARLA's default waypoints)
  in every lane section of every road, junction roads included. Its centre is the middle of
  its two borders (:func:`lidar2xodr.geometry.lane_borders_t` evaluated in that section).
- **Along a lane**: samples from the section start every ``step_m`` along s, and one at the
  section end (the last piece shorter). Consecutive samples farther apart than
  ``jump_factor * step_m`` are a ``jump`` (a fold or loop, or a step of laneOffset or width).
- **At a link**: the sample half a step before the lane's end and the one half a step into
  the lane it continues as (each clamped to its lane's length): two consecutive waypoints
  straddling the joint, as ``next(step)`` makes them. Farther apart than the same limit is a
  ``joint`` problem. Links are followed as a simulator does: a lane's successor
  (predecessor) id into the next (previous) lane section; at a road end, the road link and
  its contact point with the lane's successor (predecessor) id; at a junction, the
  connections whose incoming road is this road and their laneLinks from this lane, to the
  connecting road (``default``) or the linked road (``direct``) at the connection's contact
  point. Each joint is measured once, whichever side names it.
- **Broken links**: a lane link to a lane, road or junction that does not exist is reported
  as ``broken link`` (no jump length: a simulator finds no next waypoint there).

Not checked: lanes without a link at an end (a dead end, where a simulator stops), driving
direction against the traffic rule, lanes of other types than ``lane_types`` (they are
measured only where a checked lane links into them).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterator
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from lidar2xodr.config import EvaluationConfig
from lidar2xodr.errors import InputError
from lidar2xodr.geometry import lane_borders_t, road_xyz
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import ContactPoint, Junction, Lane, OpenDrive, Road

#: Lane types a car drives on (also the lanes whose borders the accuracy figures pair).
DRIVING_LANE_TYPES = frozenset(
    {
        "driving",
        "entry",
        "exit",
        "onRamp",
        "offRamp",
        "connectingRamp",
        "mwyEntry",
        "mwyExit",
        "bidirectional",
        "slipLane",
    }
)
ProblemKind = Literal["jump", "joint", "broken link"]
JUMP: ProblemKind = "jump"
JOINT: ProblemKind = "joint"
BROKEN: ProblemKind = "broken link"
_DEFAULTS = EvaluationConfig()


@dataclass(frozen=True, slots=True)
class DrivabilityProblem:
    """One place where a simulated car would jump (module docstring).

    ``road_id`` / ``lane_id`` / ``s_m``: where it starts (s on that road, m: the first of
    the two samples for a jump, the lane's end for a joint or broken link); ``to_road_id`` /
    ``to_lane_id``: the lane it continues as (the same lane for a jump; for a broken link the
    element named, "road 7", "junction 5" or "no road link"); ``jump_m``: distance of the
    two consecutive samples (m, NaN for a broken link).
    """

    kind: ProblemKind
    road_id: str
    lane_id: int
    s_m: float
    jump_m: float
    to_road_id: str
    to_lane_id: int

    def message(self) -> str:
        where = f"road {self.road_id} lane {self.lane_id} s={self.s_m:.1f} m"
        if self.kind == JUMP:
            return f"{where}: consecutive samples {self.jump_m:.2f} m apart"
        if self.kind == JOINT:
            target = f"road {self.to_road_id} lane {self.to_lane_id}"
            return f"{where}: jumps {self.jump_m:.2f} m into {target}"
        return f"{where}: link to lane {self.to_lane_id} of {self.to_road_id} does not resolve"


@dataclass(frozen=True, slots=True)
class Drivability:
    """Outcome of :func:`check_drivability`: the problems in map order, and what was checked
    (lane pieces = lanes per lane section, samples, joints), ``step_m`` and ``limit_m``."""

    problems: tuple[DrivabilityProblem, ...]
    lane_pieces: int
    samples: int
    joints: int
    step_m: float
    limit_m: float

    def messages(self) -> tuple[str, ...]:
        return tuple(p.message() for p in self.problems)


@dataclass(frozen=True, slots=True)
class _End:
    """One end of a lane piece: road, lane section index, lane id, which end."""

    road: Road
    section: int
    lane_id: int
    end: ContactPoint


# --------------------------------------------------------------------------- public API
def check_drivability(
    doc: OpenDrive,
    *,
    step_m: float = _DEFAULTS.drivability_step_m,
    jump_factor: float = _DEFAULTS.drivability_jump_factor,
    lane_types: Collection[str] = DRIVING_LANE_TYPES,
) -> Drivability:
    """Follow every lane of ``doc`` at ``step_m`` through its links; report every place where
    consecutive samples are more than ``jump_factor * step_m`` apart (module docstring)."""
    if not step_m > 0 or not jump_factor > 1:
        raise InputError(
            f"drivability step_m ({step_m}) must be > 0 and jump_factor ({jump_factor}) > 1"
        )
    limit_m = jump_factor * step_m
    roads = {road.id: road for road in doc.roads}
    junctions = {j.id: j for j in doc.junctions}
    problems: list[DrivabilityProblem] = []
    pieces = samples = 0
    joints: set[frozenset[tuple[str, int, int, str]]] = set()
    for road in doc.roads:
        if not road.plan_view or road.length_m <= 0:
            continue
        for k, section in enumerate(road.lane_sections):
            for lane in (*section.left, *section.right):
                if lane.type not in lane_types:
                    continue
                start_m, end_m = _span(road, k)
                if end_m - start_m <= 0:
                    continue
                pieces += 1
                s = _stations(start_m, end_m, step_m)
                samples += len(s)
                problems += _jumps(road, k, lane.id, s, limit_m)
                for link in _links(road, k, lane, roads, junctions):
                    if link.there is None:
                        problems.append(_problem(link, BROKEN, math.nan))
                        continue
                    key = frozenset({_key(link.here), _key(link.there)})
                    if key in joints:
                        continue
                    joints.add(key)
                    jump_m = _joint_distance(link.here, link.there, step_m)
                    if not jump_m <= limit_m:
                        problems.append(_problem(link, JOINT, jump_m))
    return Drivability(tuple(problems), pieces, samples, len(joints), step_m, limit_m)


# --------------------------------------------------------------------------- sampling
def _span(road: Road, k: int) -> tuple[float, float]:
    """[start, end] s (m) of lane section ``k``."""
    sections = road.lane_sections
    end = sections[k + 1].s_m if k + 1 < len(sections) else road.length_m
    return sections[k].s_m, min(end, road.length_m)


def _stations(start_m: float, end_m: float, step_m: float) -> FloatArray:
    """start, start + step, ... and end (the last piece shorter)."""
    n = max(1, math.ceil((end_m - start_m) / step_m - 1e-9))
    return np.append(start_m + step_m * np.arange(n), end_m)


def _centre_xyz(road: Road, k: int, lane_id: int, s_m: FloatArray) -> FloatArray:
    """(N, 3) lane centre in section ``k`` at ``s_m`` (also at its end s, which
    :func:`~lidar2xodr.geometry.lane_section_at` would give to the next section)."""
    single = replace(road, lane_sections=(road.lane_sections[k],))
    borders = lane_borders_t(single, s_m)
    inner = lane_id - 1 if lane_id > 0 else lane_id + 1
    missing = np.full_like(s_m, np.nan)
    t = 0.5 * (borders.get(lane_id, missing) + borders.get(inner, missing))
    return road_xyz(road, s_m, t)


def _jumps(
    road: Road, k: int, lane_id: int, s_m: FloatArray, limit_m: float
) -> list[DrivabilityProblem]:
    xyz = _centre_xyz(road, k, lane_id, s_m)
    step = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    bad = np.flatnonzero(~(step <= limit_m))  # NaN (an inner lane id missing) counts too
    return [
        DrivabilityProblem(JUMP, road.id, lane_id, float(s_m[i]), float(step[i]), road.id, lane_id)
        for i in bad
    ]


def _straddle_xyz(end: _End, step_m: float) -> FloatArray:
    """The sample half a step (at most the lane's length) inside the lane from ``end``."""
    start_m, end_m = _span(end.road, end.section)
    half = min(step_m / 2, end_m - start_m)
    s = end_m - half if end.end == "end" else start_m + half
    return np.asarray(_centre_xyz(end.road, end.section, end.lane_id, np.array([s]))[0])


def _joint_distance(here: _End, there: _End, step_m: float) -> float:
    return float(np.linalg.norm(_straddle_xyz(here, step_m) - _straddle_xyz(there, step_m)))


# --------------------------------------------------------------------------- links
@dataclass(frozen=True, slots=True)
class _Link:
    """A lane end, the road and lane id it links to, that lane's end (None: missing)."""

    here: _End
    to_road: str
    to_lane_id: int
    there: _End | None
    missing: str = ""  # where no road is named: "junction 5" (not found), "no road link"

    @property
    def named(self) -> str:
        """The element linked to: "road 7", "junction 5", "no road link"."""
        return self.missing or f"road {self.to_road}"


def _links(
    road: Road,
    k: int,
    lane: Lane,
    roads: dict[str, Road],
    junctions: dict[str, Junction],
) -> Iterator[_Link]:
    """Where ``lane`` of section ``k`` continues, at both ends (module docstring)."""
    last = len(road.lane_sections) - 1
    ends: tuple[tuple[ContactPoint, int | None], ...] = (
        ("end", lane.successor),
        ("start", lane.predecessor),
    )
    for end, to_id in ends:
        here = _End(road, k, lane.id, end)
        if k < last if end == "end" else k > 0:  # into the next / previous lane section
            if to_id is not None:
                j = k + 1 if end == "end" else k - 1
                other: ContactPoint = "start" if end == "end" else "end"
                yield _Link(here, road.id, to_id, _lane_end(road, j, to_id, other))
            continue
        link = road.successor if end == "end" else road.predecessor
        if link is None:
            if to_id is not None:
                yield _Link(here, "", to_id, None, "no road link")
            continue
        if link.element_type == "road":
            if to_id is not None:
                contact = link.contact_point or ("start" if end == "end" else "end")
                there = _road_end(roads.get(link.element_id), to_id, contact)
                yield _Link(here, link.element_id, to_id, there)
            continue
        junction = junctions.get(link.element_id)
        if junction is None:
            yield _Link(here, "", to_id or 0, None, f"junction {link.element_id}")
            continue
        for conn in junction.connections:
            if conn.incoming_road != road.id:
                continue
            to_road = (
                conn.linked_road if junction.type == "direct" else conn.connecting_road
            ) or ""
            for lane_link in conn.lane_links:
                if lane_link.from_lane == lane.id:
                    there = _road_end(roads.get(to_road), lane_link.to_lane, conn.contact_point)
                    yield _Link(here, to_road, lane_link.to_lane, there)


def _road_end(road: Road | None, lane_id: int, contact: ContactPoint) -> _End | None:
    if road is None or not road.lane_sections or not road.plan_view or road.length_m <= 0:
        return None
    k = 0 if contact == "start" else len(road.lane_sections) - 1
    return _lane_end(road, k, lane_id, contact)


def _lane_end(road: Road, k: int, lane_id: int, end: ContactPoint) -> _End | None:
    section = road.lane_sections[k]
    if lane_id == 0 or lane_id not in {ln.id for ln in (*section.left, *section.right)}:
        return None
    return _End(road, k, lane_id, end)


def _key(end: _End) -> tuple[str, int, int, str]:
    return end.road.id, end.section, end.lane_id, end.end


def _joint_s(end: _End) -> float:
    start_m, end_m = _span(end.road, end.section)
    return end_m if end.end == "end" else start_m


def _problem(link: _Link, kind: ProblemKind, jump_m: float) -> DrivabilityProblem:
    here = link.here
    to = link.named if kind == BROKEN else link.to_road
    return DrivabilityProblem(
        kind, here.road.id, here.lane_id, _joint_s(here), jump_m, to, link.to_lane_id
    )
