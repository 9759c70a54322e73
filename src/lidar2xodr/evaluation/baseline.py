"""The OSM-only baseline: the map an SD-map converter makes from OpenStreetMap alone (paper IV).

The paper's figures mean little without the map one gets *without* LiDAR. This module makes
its segment results from the same OSM attributes the method uses;
:func:`lidar2xodr.pipeline.baseline.osm_baseline` sends them through the same export
(stitching, end-weighted paramPoly3 fit, lanes, links, junctions), so the only difference to
our maps is where the reference line comes from.

Recipe, per *run* (directed ways that follow each other through a shared node, carriageway
and link ways apart, so a way of two nodes is smoothed together with its neighbours and the
line stays continuous where ways are split):

1. project the nodes into the map frame; parameter u = chord length along the nodes;
2. a least-squares cubic spline x(u), y(u) with a knot at every ``nodes_per_knot``-th node
   (3): a smooth line that averages the nodes' tracing noise instead of passing through
   each, follows curves (mappers place nodes densely there) without the corner cutting of
   a stiff smoothing spline, and, with more nodes than coefficients, does not swing out
   between nodes as an interpolating spline does;
3. shift every node to the middle of the leftmost lane along the line's left normal, then
   smooth the shifted nodes again (the shift changes where ``lanes`` does, so the result
   is continuous instead of jumping at the way split). A node shared by two ways takes the
   shift of the way that leaves it: the simulator puts a split node on the centre line of
   the way that starts there;
4. sample the line every ``step_m`` and cut it at the nodes: the points between node i and
   i + 1 are the reference line of OSM edge i, handed to the exporter as a
   :class:`~lidar2xodr.model.SegmentResult` with the profile's lane widths and no measured
   borders or stripes.

Where OSM draws the way (the rule of :mod:`lidar2xodr.simulation.osm_map`, which follows how
German motorways are mapped): a oneway carriageway way runs on the middle of its *driving
lanes*, hard shoulder excluded. With n lanes, the left ones ``lane_width_m`` wide and the
rightmost ``right_lane_width_m`` (the profile's rules), the carriageway is
W = (n - 1) w + w_right wide and the middle of the leftmost lane lies
shift = W / 2 - w / 2 to the left of the OSM line (0 for one lane; link lanes are
``link_lane_width_m``). A two-way way runs on the road centre, the inner edge of each
direction's lanes: shift = -w / 2 with right-hand traffic, W - w / 2 with left-hand traffic.
There is no height in OSM: z = 0 everywhere (the evaluation is planar).

A second baseline, when Eclipse SUMO is installed (optional, never a dependency):
:func:`netconvert_opendrive` runs SUMO's ``netconvert`` on the same OSM file. Its map follows
SUMO's own conventions (reference line on the carriageway's left edge, SUMO's default lane
widths, UTM with a header ``<offset>``); the evaluator reads it through its geoReference.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
from collections import defaultdict
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline

from lidar2xodr.config import EvaluationConfig, Profile
from lidar2xodr.errors import InputError, OsmError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.countries import LEFT_HAND_TRAFFIC
from lidar2xodr.model import (
    FloatArray,
    OsmEdge,
    OsmNetwork,
    Pass,
    Segment,
    SegmentResult,
    Transform,
    segment_id,
    successor_runs,
)

__all__ = [
    "NETCONVERT_ENV",
    "baseline_segments",
    "find_netconvert",
    "lane_widths_m",
    "left_lane_shift_m",
    "netconvert_opendrive",
]

log = logging.getLogger(__name__)

#: spline knot spacing in OSM nodes and point spacing (config section ``evaluation``)
NODES_PER_KNOT = EvaluationConfig().baseline_nodes_per_knot
STEP_M = EvaluationConfig().baseline_step_m
_PASS_NS = 1_000_000_000  # dummy time per edge: the exporter orders chains by time
_BAG = "osm-baseline"
NETCONVERT_ENV = "LIDAR2XODR_NETCONVERT"
_NETCONVERT_VENV = Path("/tmp/sumovenv/bin/netconvert")


@dataclass(frozen=True, slots=True)
class _Run:
    """Directed edges in driving order whose nodes chain up (edge k ends where k + 1 starts)."""

    edges: tuple[OsmEdge, ...]


# --------------------------------------------------------------------------- public API
def baseline_segments(
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    profile: Profile,
    way_ids: Collection[int] | None = None,
    nodes_per_knot: int = NODES_PER_KNOT,
    step_m: float = STEP_M,
) -> tuple[list[SegmentResult], list[Segment]]:
    """The baseline's per-edge reference lines and segments, as extraction would give them."""
    if nodes_per_knot < 1 or step_m <= 0:
        raise OsmError(
            f"OSM baseline: nodes_per_knot ({nodes_per_knot}) must be >= 1 and "
            f"step_m ({step_m}) > 0"
        )
    edges = _selected_edges(network, way_ids)
    two_way = _two_way_ways(network.edges)
    results: list[SegmentResult] = []
    segments: list[Segment] = []
    for run in _runs(edges):
        lines = _run_lines(
            run,
            frame=frame,
            profile=profile,
            two_way=two_way,
            nodes_per_knot=nodes_per_knot,
            step_m=step_m,
        )
        for edge, line in zip(run.edges, lines, strict=True):
            t0 = len(segments) * _PASS_NS
            segments.append(_segment(edge, line, t0, profile))
            results.append(_result(segments[-1].id, edge, line, profile))
    return results, segments


def left_lane_shift_m(edge: OsmEdge, profile: Profile, *, two_way: bool = False) -> float:
    """Lateral offset (m, left positive) from the OSM line to the middle of the leftmost lane.

    The rule of the module docstring: oneway ways are drawn on the middle of the driving
    lanes (shoulder excluded), two-way ways on the road centre.
    """
    widths = lane_widths_m(edge, profile)
    total, left = float(widths.sum()), float(widths[0])
    if not two_way:
        return total / 2 - left / 2
    if edge.country in LEFT_HAND_TRAFFIC:
        return total - left / 2
    return -left / 2


def lane_widths_m(edge: OsmEdge, profile: Profile) -> FloatArray:
    """Widths (n,) of the edge's lanes from the left, by the profile's rules."""
    rules = profile.lanes
    if edge.is_link:
        return np.full(edge.lanes or 1, rules.link_lane_width_m)
    widths = np.full(edge.lanes or 2, rules.lane_width_m)
    if len(widths) > 1:
        widths[-1] = rules.right_lane_width_m
    return widths


# --------------------------------------------------------------------------- runs
def _selected_edges(network: OsmNetwork, way_ids: Collection[int] | None) -> list[OsmEdge]:
    if way_ids is None:
        edges = list(network.edges)
    else:
        missing = sorted(set(way_ids) - set(network.ways))
        if missing:
            raise OsmError(f"{network.source or 'OSM network'}: ways {missing} not in the network")
        wanted = set(way_ids)
        edges = [e for e in network.edges if e.way_id in wanted]
    if not edges:
        raise OsmError(f"{network.source or 'OSM network'}: no edge to build a baseline from")
    return edges


def _two_way_ways(edges: Sequence[OsmEdge]) -> set[int]:
    directions: dict[int, set[bool]] = defaultdict(set)
    for edge in edges:
        directions[edge.way_id].add(edge.forward)
    return {way for way, dirs in directions.items() if len(dirs) == 2}


def _runs(edges: Sequence[OsmEdge]) -> list[_Run]:
    """Chain directed ways through shared nodes (carriageway to carriageway, link to link)."""
    parts = _way_parts(edges)
    starts: dict[tuple[int, bool], list[int]] = defaultdict(list)
    for k, part in enumerate(parts):
        starts[(part[0].from_node, part[0].is_link)].append(k)
    successor: dict[int, int] = {}
    taken: set[int] = set()
    for k, part in enumerate(parts):
        cands = [j for j in starts.get((part[-1].to_node, part[-1].is_link), []) if j != k]
        if len(cands) == 1 and cands[0] not in taken:
            successor[k] = cands[0]
            taken.add(cands[0])
    return [
        _Run(tuple(edge for j in run for edge in parts[j]))
        for run in successor_runs(len(parts), successor)
    ]


def _way_parts(edges: Sequence[OsmEdge]) -> list[list[OsmEdge]]:
    """Edges per directed way in driving order, split where consecutive edges do not touch."""
    groups: dict[tuple[int, bool], list[OsmEdge]] = defaultdict(list)
    for edge in edges:
        groups[(edge.way_id, edge.forward)].append(edge)
    parts: list[list[OsmEdge]] = []
    for (_, forward), group in groups.items():
        group.sort(key=lambda e: e.index if forward else -e.index)
        part = [group[0]]
        for edge in group[1:]:
            if edge.from_node == part[-1].to_node:
                part.append(edge)
            else:
                parts.append(part)
                part = [edge]
        parts.append(part)
    return parts


# --------------------------------------------------------------------------- geometry
def _run_lines(
    run: _Run,
    *,
    frame: LocalFrame,
    profile: Profile,
    two_way: set[int],
    nodes_per_knot: int,
    step_m: float,
) -> list[FloatArray]:
    """Reference points (N, 3) of every edge of the run: the shifted, smoothed OSM line."""
    lat = [run.edges[0].from_lat_deg, *(e.to_lat_deg for e in run.edges)]
    lon = [run.edges[0].from_lon_deg, *(e.to_lon_deg for e in run.edges)]
    x, y = frame.to_xy(lat, lon)
    nodes = np.column_stack([x, y])
    u = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(nodes, axis=0).T))])
    shift = np.array(
        [left_lane_shift_m(e, profile, two_way=e.way_id in two_way) for e in run.edges]
    )
    node_shift = np.append(shift, shift[-1])  # a node takes the shift of the edge leaving it
    curve = _Curve.fit(nodes, u, nodes_per_knot)
    tangent = curve.tangent(u) if curve is not None else _chord_tangents(nodes)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    shifted = nodes + normal * node_shift[:, None]
    curve = _Curve.fit(shifted, u, nodes_per_knot)
    lines: list[FloatArray] = []
    for k in range(len(run.edges)):
        count = max(int(np.ceil((u[k + 1] - u[k]) / step_m)), 1)
        last = k == len(run.edges) - 1
        q = np.linspace(u[k], u[k + 1], count + 1)
        q = q if last else q[:-1]
        if len(q) < 2:
            q = np.array([u[k], (u[k] + u[k + 1]) / 2])
        xy = curve.at(q) if curve is not None else _linear(shifted, u, q)
        lines.append(np.column_stack([xy, np.zeros(len(q))]))
    return lines


@dataclass(frozen=True, slots=True)
class _Curve:
    """A plane curve x(u), y(u) of two B-splines over the chord-length parameter u (m)."""

    x: BSpline
    y: BSpline

    @staticmethod
    def fit(xy: FloatArray, u: FloatArray, nodes_per_knot: int) -> _Curve | None:
        """Least-squares cubic spline, a knot every ``nodes_per_knot`` nodes (None: 2 nodes)."""
        if len(xy) < 3 or np.any(np.diff(u) <= 0):
            return None
        degree = min(3, len(xy) - 1)
        n = nodes_per_knot
        inner = u[n:-n:n] if len(u) > 2 * n else np.zeros(0)
        while len(inner) + degree + 1 > len(u):  # more coefficients than nodes: thin out
            inner = inner[1::2]
        knots = np.concatenate([np.full(degree + 1, u[0]), inner, np.full(degree + 1, u[-1])])
        return _Curve(
            make_lsq_spline(u, xy[:, 0], knots, k=degree),
            make_lsq_spline(u, xy[:, 1], knots, k=degree),
        )

    def at(self, q: FloatArray) -> FloatArray:
        return np.column_stack([self.x(q), self.y(q)])

    def tangent(self, q: FloatArray) -> FloatArray:
        return np.column_stack([self.x.derivative()(q), self.y.derivative()(q)])


def _linear(xy: FloatArray, u: FloatArray, q: FloatArray) -> FloatArray:
    return np.column_stack([np.interp(q, u, xy[:, 0]), np.interp(q, u, xy[:, 1])])


def _chord_tangents(nodes: FloatArray) -> FloatArray:
    d = np.diff(nodes, axis=0)
    return np.vstack([d, d[-1:]])


# --------------------------------------------------------------------------- segments
def _segment(edge: OsmEdge, line: FloatArray, t0_ns: int, profile: Profile) -> Segment:
    """The edge as a segment: origin at its first point, heading along the line."""
    d = line[min(1, len(line) - 1), :2] - line[0, :2]
    yaw = float(np.arctan2(d[1], d[0]))
    origin = Transform(
        "map", "segment", line[0].copy(), np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    )
    length = float(np.hypot(*np.diff(line[:, :2], axis=0).T).sum())
    return Segment(
        id=segment_id(edge, 0),
        edge=edge,
        passes=(Pass(_BAG, t0_ns, t0_ns + _PASS_NS - 1),),
        length_m=length,
        origin=origin,
        max_road_width_m=float(lane_widths_m(edge, profile).sum()),
    )


def _result(seg_id: str, edge: OsmEdge, line: FloatArray, profile: Profile) -> SegmentResult:
    return SegmentResult(
        segment_id=seg_id,
        reference_m=line,
        borders_m={},
        lane_widths_m=lane_widths_m(edge, profile),
        stripes=(),
        quality={"source": "osm", "points": len(line)},
    )


# --------------------------------------------------------------------------- SUMO netconvert
def find_netconvert() -> Path | None:
    """SUMO's ``netconvert``: env ``LIDAR2XODR_NETCONVERT``, else on PATH, else the venv
    ``/tmp/sumovenv`` the benchmarks install it into; None when there is none."""
    given = os.environ.get(NETCONVERT_ENV)
    if given:
        return Path(given) if Path(given).is_file() else None
    found = shutil.which("netconvert")
    if found:
        return Path(found)
    return _NETCONVERT_VENV if _NETCONVERT_VENV.is_file() else None


def netconvert_opendrive(
    osm_path: Path,
    out_path: Path,
    *,
    netconvert: Path,
    proj: str | None = None,
    timeout_s: float = 600.0,
) -> None:
    """Convert ``osm_path`` with SUMO netconvert into the OpenDRIVE file ``out_path``.

    ``proj``: a PROJ string for netconvert's ``--proj`` (default: netconvert's UTM).
    Raises :class:`~lidar2xodr.errors.InputError` naming the file when netconvert fails.
    """
    cmd = [
        str(netconvert),
        "--osm-files",
        str(osm_path),
        "--opendrive-output",
        str(out_path),
        "--no-warnings",
    ]
    if proj is not None:
        cmd += ["--proj", proj]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise InputError(f"{osm_path}: netconvert {netconvert} did not run: {err}") from err
    if done.returncode != 0 or not Path(out_path).is_file():
        lines = done.stderr.strip().splitlines() or ["no message"]
        first = next((ln for ln in lines if ln.startswith("Error")), lines[-1])
        raise InputError(f"{osm_path}: netconvert failed (exit {done.returncode}): {first}")
