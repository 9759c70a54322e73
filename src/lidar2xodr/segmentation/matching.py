"""Map matching: every GNSS timestep to one directed OSM edge (paper III-B).

The paper matches each timestep on its own and admits mismatches on overpasses. We keep the
per-timestep score but add what a driver knows, and decode the whole sequence at once:

1. **Candidates**: directed edges of the road classes within ``radius_m`` of the vehicle's
   map-frame position (a shapely ``STRtree`` of the edges as line segments, map frame).
2. **Heading gate**: the edge direction (from node to to node, driving direction) must agree
   with the vehicle yaw within ``heading_tolerance_deg``. This removes the opposite
   carriageway (parallel, a few metres away) and roads crossing on an overpass.
3. **Score** of a candidate at one timestep, in metres:
   ``distance_weight * distance_m + heading_weight_m_per_rad * |heading error|
   + along_weight * outside_m``. ``outside_m`` is how far the vehicle is, along its own
   heading, before the edge's from node or past its to node: a node is *passed* when it is
   abeam, i.e. its projection onto the vehicle's heading is behind the vehicle. The switch
   from one edge to the next therefore happens where the vehicle passes their shared node,
   not where two distance (or heading) scores happen to cross: with OSM nodes traced 1-3 m
   off and a vehicle driving a lane ~5 m beside the mapped centre line, distance and heading
   differences between two consecutive edges stay below a metre for several metres around
   the node, while the vehicle heading is the road's own direction there.
4. **Continuity**: moving from edge *a* at one timestep to edge *b* at the next is free when
   *b* is *a*, a successor of *a* (``b.from_node`` is ``a.to_node`` or the end of one of *a*'s
   successors, so a short edge may be skipped) or a predecessor of *a*
   (``b.to_node == a.from_node``, GNSS noise near a node). Any other change costs
   ``continuity_penalty_m``, plus ``layer_penalty_m`` when the two edges lie on different
   levels: OSM ``layer`` (``bridge`` counts as +1 and ``tunnel`` as -1 where no layer is
   given). A vehicle only changes level along connected roads, so a shallow overpass that
   passes the heading gate is still not taken. A change between two *branches* costs
   ``branch_penalty_m`` instead: unconnected edges that come from one node (the main road
   and an exit link after a diverge) or lead to one node (before a merge), each within
   ``branch_hops`` edges. No vehicle does that, but right after a diverge the link's first
   edge starts on the main road's centre line and can be the nearer line for tens of metres,
   which ``continuity_penalty_m`` (a few timesteps of distance) would let through.
5. **Decoding**: the sum of scores and transition costs is minimised over each run of
   consecutive timesteps with candidates (min-sum dynamic programming). Unlike a greedy
   choice, an early wrong pick at a diverge cannot lock the match onto the wrong branch.
   A run ends where no candidate passes the gate or the time gap exceeds
   ``continuity_gap_s``.

Timesteps without any candidate are reported as unmatched (``edge_index == -1``), counted and
logged; they are never guessed.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import shapely

from lidar2xodr.geo import LocalFrame, yaw_of
from lidar2xodr.geometry import blocks
from lidar2xodr.model import FloatArray, IntArray, OsmEdge, OsmNetwork, PoseSeries

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class MatchResult:
    """The matched edge of every timestep of one pose series.

    ``time_ns``: (N,) int64, the poses' times. ``edge_index``: (N,) int64 index into
    ``network.edges``, -1 = unmatched. ``distance_m``: (N,) float64 horizontal distance to the
    matched edge (NaN when unmatched). ``heading_error_rad``: (N,) float64 signed difference
    edge direction - vehicle yaw, wrapped to (-pi, pi] (NaN when unmatched).
    """

    time_ns: IntArray
    edge_index: IntArray
    distance_m: FloatArray
    heading_error_rad: FloatArray

    def __len__(self) -> int:
        return int(self.edge_index.shape[0])

    @property
    def unmatched_count(self) -> int:
        return int(np.count_nonzero(self.edge_index < 0))

    @property
    def matched_share(self) -> float:
        """Share of timesteps with a match (1.0 for an empty series)."""
        if len(self) == 0:
            return 1.0
        return 1.0 - self.unmatched_count / len(self)


def edge_coordinates(network: OsmNetwork, frame: LocalFrame) -> FloatArray:
    """(E, 4) float64 map-frame ``x0, y0, x1, y1`` (from node, to node) of every edge."""
    if not network.edges:
        return np.zeros((0, 4))
    lat = np.array([[e.from_lat_deg, e.to_lat_deg] for e in network.edges])
    lon = np.array([[e.from_lon_deg, e.to_lon_deg] for e in network.edges])
    x, y = frame.to_xy(lat.ravel(), lon.ravel())
    x, y = x.reshape(-1, 2), y.reshape(-1, 2)
    return np.stack([x[:, 0], y[:, 0], x[:, 1], y[:, 1]], axis=-1)


def edge_level(edge: OsmEdge) -> int:
    """Vertical level of an edge: OSM ``layer``, else +1 for a bridge, -1 for a tunnel."""
    if edge.layer != 0:
        return edge.layer
    if edge.bridge:
        return 1
    if edge.tunnel:
        return -1
    return 0


def match_trajectory(
    poses: PoseSeries,
    network: OsmNetwork,
    frame: LocalFrame,
    *,
    radius_m: float,
    heading_tolerance_deg: float,
    distance_weight: float,
    heading_weight_m_per_rad: float,
    continuity_penalty_m: float,
    layer_penalty_m: float = 10.0,
    continuity_gap_s: float = 1.0,
    along_weight: float = 50.0,
    branch_penalty_m: float = 1000.0,
    branch_hops: int = 3,
    road_classes: Collection[str] | None = None,
) -> MatchResult:
    """Match every pose (map frame, see :mod:`lidar2xodr.geo`) to a directed OSM edge.

    The rule is in the module docstring. ``along_weight``: score in metres per metre the
    vehicle is outside an edge along its heading (rule 3); at 50, 2 cm outside weigh as
    much as the heading term of a 6 degree kink between consecutive edges: the node
    decides.
    ``branch_penalty_m``: cost of a change between two branches of a diverge or merge at
    most ``branch_hops`` edges away (rule 4); 1000 m is ~1 m nearer for 1000 timesteps.
    ``road_classes`` limits the candidates to edges with these ``highway`` values (all
    edges when None).
    """
    n = len(poses)
    candidates = _candidates(
        poses,
        network,
        frame,
        radius_m=radius_m,
        heading_tolerance_rad=math.radians(heading_tolerance_deg),
        distance_weight=distance_weight,
        heading_weight_m_per_rad=heading_weight_m_per_rad,
        along_weight=along_weight,
        road_classes=road_classes,
    )
    transitions = _Transitions(
        network,
        continuity_penalty_m=continuity_penalty_m,
        layer_penalty_m=layer_penalty_m,
        branch_penalty_m=branch_penalty_m,
        branch_hops=branch_hops,
    )
    chosen = np.full(n, -1, dtype=np.int64)
    gap_ns = int(continuity_gap_s * 1e9)
    for run in _runs(candidates, poses.time_ns, gap_ns):
        _decode_run(run, candidates, transitions, chosen)
    result = _result(poses.time_ns, chosen, candidates)
    if result.unmatched_count:
        log.warning(
            "%d of %d timesteps unmatched (no edge within %.1f m and %.0f deg of the heading)",
            result.unmatched_count,
            n,
            radius_m,
            heading_tolerance_deg,
        )
    return result


# --------------------------------------------------------------------------- candidates
@dataclass(frozen=True, slots=True)
class _Candidates:
    """Candidate pairs sorted by timestep: ``offsets[t]:offsets[t+1]`` belong to timestep t."""

    offsets: IntArray
    edge: IntArray
    cost: FloatArray
    distance_m: FloatArray
    heading_error_rad: FloatArray

    def count(self, t: int) -> int:
        return int(self.offsets[t + 1] - self.offsets[t])

    def at(self, t: int) -> slice:
        return slice(int(self.offsets[t]), int(self.offsets[t + 1]))


def _candidates(
    poses: PoseSeries,
    network: OsmNetwork,
    frame: LocalFrame,
    *,
    radius_m: float,
    heading_tolerance_rad: float,
    distance_weight: float,
    heading_weight_m_per_rad: float,
    along_weight: float,
    road_classes: Collection[str] | None,
) -> _Candidates:
    n = len(poses)
    coords = edge_coordinates(network, frame)
    allowed = np.array(
        [road_classes is None or e.highway in road_classes for e in network.edges], dtype=bool
    )
    usable = np.flatnonzero(allowed)
    if n == 0 or usable.size == 0:
        empty_i = np.zeros(0, dtype=np.int64)
        empty_f = np.zeros(0)
        return _Candidates(np.zeros(n + 1, dtype=np.int64), empty_i, empty_f, empty_f, empty_f)
    lines = shapely.linestrings(coords[usable].reshape(-1, 2, 2))
    tree = shapely.STRtree(lines)
    xy = poses.position_m[:, :2]
    yaw_all = yaw_of(poses.rotation_xyzw)
    parts = []
    for block in blocks(n):
        pairs = tree.query(shapely.points(xy[block]), predicate="dwithin", distance=radius_m)
        step = pairs[0].astype(np.int64) + block.start
        edge = usable[pairs[1]].astype(np.int64)
        parts.append(
            _scored(
                step,
                edge,
                xy[step],
                yaw_all[step],
                coords[edge],
                radius_m=radius_m,
                heading_tolerance_rad=heading_tolerance_rad,
                distance_weight=distance_weight,
                heading_weight_m_per_rad=heading_weight_m_per_rad,
                along_weight=along_weight,
            )
        )
    step, edge, cost, distance, heading_error = (
        np.concatenate(c) for c in zip(*parts, strict=True)
    )
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(step, minlength=n), out=offsets[1:])
    return _Candidates(offsets, edge, cost, distance, heading_error)


def _scored(
    step: IntArray,
    edge: IntArray,
    xy: FloatArray,
    yaw: FloatArray,
    segments: FloatArray,
    *,
    radius_m: float,
    heading_tolerance_rad: float,
    distance_weight: float,
    heading_weight_m_per_rad: float,
    along_weight: float,
) -> tuple[IntArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """The pairs (timestep, edge) of one block of timesteps that pass the gate, with their
    scores (rules 1-3), sorted by timestep, then edge."""
    distance = _point_segment_distance(xy, segments)
    edge_heading = np.arctan2(segments[:, 3] - segments[:, 1], segments[:, 2] - segments[:, 0])
    heading_error = _wrap(edge_heading - yaw)
    keep = (np.abs(heading_error) <= heading_tolerance_rad) & (distance <= radius_m)
    outside = _outside_along_m(xy[keep], yaw[keep], segments[keep])
    cost = (
        distance_weight * distance[keep]
        + heading_weight_m_per_rad * np.abs(heading_error[keep])
        + along_weight * outside
    )
    order = np.lexsort((edge[keep], step[keep]))
    return (
        step[keep][order],
        edge[keep][order],
        cost[order],
        distance[keep][order],
        heading_error[keep][order],
    )


def _point_segment_distance(xy: FloatArray, segments: FloatArray) -> FloatArray:
    """Horizontal distance of points (M, 2) to line segments (M, 4) x0, y0, x1, y1."""
    start, end = segments[:, :2], segments[:, 2:]
    along = end - start
    length_sq = np.maximum(np.einsum("ij,ij->i", along, along), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", xy - start, along) / length_sq, 0.0, 1.0)
    nearest = start + t[:, None] * along
    return np.asarray(np.hypot(*(xy - nearest).T), dtype=np.float64)


def _outside_along_m(xy: FloatArray, yaw_rad: FloatArray, segments: FloatArray) -> FloatArray:
    """How far points (M, 2) heading ``yaw_rad`` (M,) are outside segments (M, 4) along-track.

    Each node is projected onto the vehicle's heading: a from node still ahead, or a to node
    already behind, puts the vehicle outside the edge by that projected distance (rule 3).
    """
    heading = np.column_stack([np.cos(yaw_rad), np.sin(yaw_rad)])
    from_ahead_m = np.einsum("ij,ij->i", segments[:, :2] - xy, heading)
    to_ahead_m = np.einsum("ij,ij->i", segments[:, 2:] - xy, heading)
    return np.asarray(np.maximum(from_ahead_m, 0.0) + np.maximum(-to_ahead_m, 0.0))


def _wrap(angle_rad: FloatArray) -> FloatArray:
    return np.asarray(np.pi - np.mod(np.pi - angle_rad, 2 * np.pi), dtype=np.float64)


# --------------------------------------------------------------------------- decoding
class _Transitions:
    """Cost of moving from one edge to another between consecutive timesteps (rule 4)."""

    def __init__(
        self,
        network: OsmNetwork,
        *,
        continuity_penalty_m: float,
        layer_penalty_m: float,
        branch_penalty_m: float,
        branch_hops: int,
    ) -> None:
        self._edges = network.edges
        self._penalty_m = continuity_penalty_m
        self._layer_penalty_m = layer_penalty_m
        self._branch_penalty_m = branch_penalty_m
        self._hops = branch_hops
        outgoing: dict[int, list[int]] = {}
        incoming: dict[int, list[int]] = {}
        for e in network.edges:
            outgoing.setdefault(e.from_node, []).append(e.to_node)
            incoming.setdefault(e.to_node, []).append(e.from_node)
        self._outgoing = outgoing
        self._incoming = incoming
        self._cache: dict[tuple[int, int], float] = {}
        self._rows: dict[
            tuple[tuple[int, ...], tuple[int, ...]], tuple[tuple[float, ...], ...]
        ] = {}

    def cost(self, a: int, b: int) -> float:
        key = (a, b)
        cached = self._cache.get(key)
        if cached is None:
            cached = self._cache[key] = self._compute(a, b)
        return cached

    def _compute(self, a: int, b: int) -> float:
        if a == b:
            return 0.0
        ea, eb = self._edges[a], self._edges[b]
        reachable = {ea.to_node, *self._outgoing.get(ea.to_node, ())}
        if eb.from_node in reachable or eb.to_node == ea.from_node:
            return 0.0
        layer = self._layer_penalty_m if edge_level(ea) != edge_level(eb) else 0.0
        if self._branches(ea, eb):
            return self._branch_penalty_m + layer
        return self._penalty_m + layer

    def _branches(self, ea: OsmEdge, eb: OsmEdge) -> bool:
        """Whether two unconnected edges share a node upstream or downstream (rule 4)."""
        upstream_a = _within(ea.from_node, self._incoming, self._hops - 1)
        if not upstream_a.isdisjoint(_within(eb.from_node, self._incoming, self._hops - 1)):
            return True
        downstream_a = _within(ea.to_node, self._outgoing, self._hops - 1)
        return not downstream_a.isdisjoint(_within(eb.to_node, self._outgoing, self._hops - 1))

    def rows(
        self, previous: tuple[int, ...], current: tuple[int, ...]
    ) -> tuple[tuple[float, ...], ...]:
        """The transition costs from each edge of ``previous`` (rows) to each of ``current``,
        cached per pair of candidate sets."""
        key = (previous, current)
        cached = self._rows.get(key)
        if cached is None:
            cached = tuple(tuple(self.cost(a, b) for b in current) for a in previous)
            self._rows[key] = cached
        return cached


def _within(node: int, neighbours: dict[int, list[int]], hops: int) -> set[int]:
    """``node`` and the nodes at most ``hops`` edges from it in one direction."""
    found, frontier = {node}, [node]
    for _ in range(hops):
        frontier = [n for f in frontier for n in neighbours.get(f, ()) if n not in found]
        found.update(frontier)
    return found


def _runs(candidates: _Candidates, time_ns: IntArray, gap_ns: int) -> list[tuple[int, int]]:
    """Half-open index ranges of consecutive timesteps that all have candidates."""
    has = np.diff(candidates.offsets) > 0
    breaks = ~has.copy()
    runs: list[tuple[int, int]] = []
    start: int | None = None
    for t in range(len(has)):
        if breaks[t]:
            if start is not None:
                runs.append((start, t))
            start = None
            continue
        if start is not None and time_ns[t] - time_ns[t - 1] > gap_ns:
            runs.append((start, t))
            start = t
        elif start is None:
            start = t
    if start is not None:
        runs.append((start, len(has)))
    return runs


def _decode_run(
    run: tuple[int, int],
    candidates: _Candidates,
    transitions: _Transitions,
    chosen: IntArray,
) -> None:
    """Min-sum decoding of one run; writes the chosen candidate position into ``chosen``.

    In Python floats: a timestep has one to a few candidates, and numpy's cost per call was
    most of the decoding (13 000 timesteps per 4 km). The same float64 sums, and the first
    of equal minima wins, as with ``np.argmin`` (the costs are finite: a candidate passed
    the distance and heading gates)."""
    first, stop = run
    offsets = (candidates.offsets[first : stop + 1] - candidates.offsets[first]).tolist()
    base = int(candidates.offsets[first])
    edges = candidates.edge[base : base + offsets[-1]].tolist()
    costs = candidates.cost[base : base + offsets[-1]].tolist()
    back = [0] * offsets[-1]  # the best previous candidate of each candidate of the run
    accumulated = costs[: offsets[1]]
    for t in range(1, stop - first):
        lo, hi = offsets[t], offsets[t + 1]
        rows = transitions.rows(tuple(edges[offsets[t - 1] : lo]), tuple(edges[lo:hi]))
        step: list[float] = []
        for j in range(hi - lo):
            best, total = 0, accumulated[0] + rows[0][j]
            for i in range(1, len(accumulated)):
                if (value := accumulated[i] + rows[i][j]) < total:
                    best, total = i, value
            back[lo + j] = best
            step.append(total + costs[lo + j])
        accumulated = step
    position = accumulated.index(min(accumulated))
    for t in range(stop - first - 1, -1, -1):
        chosen[first + t] = base + offsets[t] + position
        if t > 0:
            position = back[offsets[t] + position]


def _result(time_ns: IntArray, chosen: IntArray, candidates: _Candidates) -> MatchResult:
    matched = chosen >= 0
    pick = chosen[matched]
    edge_index = np.full(chosen.shape, -1, dtype=np.int64)
    distance = np.full(chosen.shape, np.nan)
    heading = np.full(chosen.shape, np.nan)
    edge_index[matched] = candidates.edge[pick]
    distance[matched] = candidates.distance_m[pick]
    heading[matched] = candidates.heading_error_rad[pick]
    return MatchResult(time_ns.copy(), edge_index, distance, heading)
