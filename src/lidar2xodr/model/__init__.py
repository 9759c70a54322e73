"""The typed data every stage shares (STYLE.md 2).

Frozen, slotted dataclasses holding numpy arrays; each field documents shape, frame and unit.
Times are integer nanoseconds since the Unix epoch (``*_ns``), lengths metres (``*_m``),
angles radians (``*_rad``) unless a name says otherwise.

Frames:
- *sensor*: the LiDAR's own frame (x forward, y left, z up for a Livox).
- *base_link*: the vehicle frame, REP-103 (x forward, y left, z up); GNSS/INS poses are of it.
- *map*: the local transverse Mercator of one map (:mod:`lidar2xodr.geo`), x east, y north,
  z ellipsoidal height, metres.
- *segment*: the map frame moved to the vehicle frame of the segment's first timestep
  (paper III-C).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


# --------------------------------------------------------------------------- rigid motion
def quat_to_matrix(quat_xyzw: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in x, y, z, w order."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty((*q.shape[:-1], 3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(rot: FloatArray) -> FloatArray:
    """Unit quaternions (..., 4) x, y, z, w from rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    flat = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    quat: FloatArray = Rotation.from_matrix(flat).as_quat()
    return quat.reshape((*np.shape(rot)[:-2], 4))


@dataclass(frozen=True, slots=True)
class Transform:
    """Rigid transform that maps points given in ``child`` into ``parent``.

    ``translation_m``: (3,) float64, position of the child origin in the parent frame.
    ``rotation_xyzw``: (4,) float64 unit quaternion, child axes in the parent frame.
    """

    parent: str
    child: str
    translation_m: FloatArray
    rotation_xyzw: FloatArray

    @staticmethod
    def identity(parent: str = "base_link", child: str = "base_link") -> Transform:
        return Transform(parent, child, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    def matrix(self) -> FloatArray:
        """Homogeneous (4, 4) matrix parent <- child."""
        m = np.eye(4)
        m[:3, :3] = quat_to_matrix(self.rotation_xyzw)
        m[:3, 3] = self.translation_m
        return m

    def apply(self, points_child_m: FloatArray) -> FloatArray:
        """Points (N, 3) in ``child`` -> (N, 3) in ``parent``."""
        rot = quat_to_matrix(self.rotation_xyzw)
        return np.asarray(points_child_m, dtype=np.float64) @ rot.T + self.translation_m

    def inverse(self) -> Transform:
        rot = quat_to_matrix(self.rotation_xyzw)
        return Transform(
            self.child,
            self.parent,
            -(rot.T @ self.translation_m),
            matrix_to_quat(rot.T),
        )

    def __matmul__(self, other: Transform) -> Transform:
        """``a @ b`` maps b.child -> a.parent (requires a.child == b.parent)."""
        m = self.matrix() @ other.matrix()
        return Transform(self.parent, other.child, m[:3, 3].copy(), matrix_to_quat(m[:3, :3]))


# --------------------------------------------------------------------------- drive data
@dataclass(frozen=True, slots=True)
class ImuSamples:
    """IMU samples at the IMU's own times (issue 17: the INS through a GNSS outage).

    ``time_ns``: (K,) int64, sorted. ``orientation_xyzw``: (K, 4) float64 quaternion of
    base_link (ENU as read, REP-103; the map frame once turned, see
    :func:`lidar2xodr.trajectory.dead_reckoning.imu_in_map`). ``acceleration_mps2``: (K, 3)
    float64 specific force (gravity included) in base_link.
    """

    time_ns: IntArray
    orientation_xyzw: FloatArray
    acceleration_mps2: FloatArray

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])


@dataclass(frozen=True, slots=True)
class Trajectory:
    """GNSS/INS poses of ``frame_id`` (normally base_link), sorted by time.

    ``time_ns``: (N,) int64. ``lat_deg``, ``lon_deg``: (N,) float64 WGS84.
    ``alt_m``: (N,) float64 ellipsoidal height. ``orientation_xyzw``: (N, 4) float64 quaternion
    of the vehicle in ENU at the vehicle (REP-103: yaw 0 = east, counter-clockwise).
    ``position_sigma_m``: (N,) float64 reported horizontal 1-sigma (NaN when unknown).
    ``source``: "navsatfix+imu", "navsatfix", "inspva" or "odometry".
    ``fix_status``: (N,) int64 NavSatStatus of each fix (0 single-point, 1 SBAS, 2 GBAS /
    RTK); None when the source reports none (INSPVA, odometry).
    ``acceleration_mps2``: (N, 3) float64 IMU specific force (gravity included) in
    base_link at each timestep; None without an IMU.
    ``outage_imu``: the IMU samples at their own times strictly inside the gaps between
    fixes longer than the reader's ``outage_gap_s`` (issue 17: dead reckoning through an
    outage); None when not read or without an IMU. :meth:`slice` keeps them whole.
    """

    time_ns: IntArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray
    orientation_xyzw: FloatArray
    position_sigma_m: FloatArray
    frame_id: str = "base_link"
    source: str = "navsatfix+imu"
    fix_status: IntArray | None = None
    acceleration_mps2: FloatArray | None = None
    outage_imu: ImuSamples | None = None

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])

    def slice(self, index: slice | IntArray) -> Trajectory:
        return Trajectory(
            self.time_ns[index],
            self.lat_deg[index],
            self.lon_deg[index],
            self.alt_m[index],
            self.orientation_xyzw[index],
            self.position_sigma_m[index],
            self.frame_id,
            self.source,
            None if self.fix_status is None else self.fix_status[index],
            None if self.acceleration_mps2 is None else self.acceleration_mps2[index],
            self.outage_imu,
        )


@dataclass(frozen=True, slots=True)
class PoseEpisode:
    """A stretch of one recording where the GNSS poses are not to be trusted (issue 17).

    ``kind``: "degraded" (fix status below the drive's usual one, or reported sigma above the
    threshold) or "outage" (no fix). ``start_ns`` / ``end_ns``: first and last affected
    timestep. ``length_m``: driven length. ``max_sigma_m``: largest reported horizontal
    1-sigma (NaN unknown); ``min_status``: lowest NavSatStatus (-1 unknown).
    ``corrected``: the poses were replaced by the smoother's; ``max_shift_m``: largest
    horizontal correction; ``estimated_sigma_m``: largest estimated horizontal 1-sigma after
    it; ``flagged``: that estimate stays above the threshold; ``lidar_shifts``: how many
    alignments of the road markings between LiDAR windows refined it.
    """

    bag: str
    kind: Literal["degraded", "outage"]
    start_ns: int
    end_ns: int
    length_m: float
    max_sigma_m: float
    min_status: int
    corrected: bool = False
    max_shift_m: float = 0.0
    estimated_sigma_m: float = float("nan")
    flagged: bool = False
    lidar_shifts: int = 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True, slots=True)
class LidarFrame:
    """One LiDAR message (a Livox frame, ~100 ms).

    ``stamp_ns``: header stamp (frame start). ``xyz_sensor_m``: (N, 3) float32, sensor frame.
    ``intensity``: (N,) float32 reflectivity in the Livox 0-255 convention (0-150 diffuse
    0-100 %, 151-255 retro-reflective). ``time_ns``: (N,) int64 absolute time of each point
    (estimated from the point order when the message carries no per-point time; see
    ``has_point_time``). ``dropped_nonfinite``: NaN/inf points removed while decoding;
    ``dropped_noise``: points the Livox ``tag`` marked as noise, removed while decoding.
    """

    stamp_ns: int
    xyz_sensor_m: NDArray[np.float32]
    intensity: NDArray[np.float32]
    time_ns: IntArray
    frame_id: str
    has_point_time: bool
    dropped_nonfinite: int = 0
    dropped_noise: int = 0

    def __len__(self) -> int:
        return int(self.xyz_sensor_m.shape[0])


@dataclass(frozen=True, slots=True)
class DetectedObject:
    """One tracked object of a series sensor, in base_link at ``time_ns``.

    ``position_m``: (3,) box centre; ``yaw_rad`` heading in base_link; ``size_m``: (3,)
    length, width, height; ``velocity_mps``: (3,) in base_link (NaN when unknown).
    """

    time_ns: int
    track_id: str
    position_m: FloatArray
    yaw_rad: float
    size_m: FloatArray
    velocity_mps: FloatArray
    class_name: str = "car"


# --------------------------------------------------------------------------- OSM
@dataclass(frozen=True, slots=True)
class OsmWay:
    """An OSM way with the tags we read. ``node_ids`` in way order."""

    id: int
    node_ids: tuple[int, ...]
    tags: Mapping[str, str]


@dataclass(frozen=True, slots=True)
class OsmEdge:
    """A directed OSM edge: two consecutive nodes of a way, in driving direction (paper III-B).

    ``index`` is the edge's position along the way (0 = first pair of nodes in way order);
    ``forward`` is False when the edge is driven against the way's node order (oneway=-1 or
    the backward direction of a two-way road). Coordinates WGS84 degrees.
    ``part`` / ``parts``: an edge longer than ``segmentation.max_segment_length_m`` is cut
    into ``parts`` equal pieces (issue 18), piece ``part`` counted in driving direction;
    a piece's ends at the cuts are points of the edge with ids of their own
    (:func:`lidar2xodr.segmentation.segments.cut_node_id`). 0 / 1: the whole edge.
    """

    way_id: int
    index: int
    forward: bool
    from_node: int
    to_node: int
    from_lat_deg: float
    from_lon_deg: float
    to_lat_deg: float
    to_lon_deg: float
    highway: str
    lanes: int | None
    shoulder_right: bool
    shoulder_left: bool
    country: str
    ref: str = ""
    maxspeed_kmh: float | None = None
    layer: int = 0
    bridge: bool = False
    tunnel: bool = False
    connects_entry: bool = False
    connects_exit: bool = False
    part: int = 0
    parts: int = 1

    @property
    def id(self) -> str:
        """Stable text id ``"<way>:<index>:<f|b>"``."""
        return f"{self.way_id}:{self.index}:{'f' if self.forward else 'b'}"

    @property
    def is_link(self) -> bool:
        return self.highway.endswith("_link")


@dataclass(frozen=True, slots=True)
class OsmNetwork:
    """Highway ways, their nodes and directed edges of one OSM file.

    ``nodes``: node id -> (lat_deg, lon_deg). ``junction_nodes``: ids of
    ``highway=motorway_junction`` nodes -> their tags. ``edges`` in file order of ways, then
    along each way in driving direction.
    """

    ways: Mapping[int, OsmWay]
    nodes: Mapping[int, tuple[float, float]]
    edges: tuple[OsmEdge, ...]
    junction_nodes: Mapping[int, Mapping[str, str]] = field(default_factory=dict)
    source: str = ""


def successor_runs(count: int, successor: Mapping[int, int]) -> list[list[int]]:
    """Parts 0..count-1 chained through ``successor`` (each part has at most one
    predecessor): runs from every part without a predecessor in index order, then the
    cycles. Used to join directed OSM ways (or segments along them) through shared nodes.
    """
    has_predecessor = set(successor.values())
    runs: list[list[int]] = []
    seen: set[int] = set()
    for k in [*(j for j in range(count) if j not in has_predecessor), *range(count)]:
        run: list[int] = []
        j: int | None = k
        while j is not None and j not in seen:
            seen.add(j)
            run.append(j)
            j = successor.get(j)
        if run:
            runs.append(run)
    return runs


# --------------------------------------------------------------------------- segments
class SegmentStatus(StrEnum):
    PENDING = "pending"
    DONE = "done"
    FAILED = "failed"
    FLAGGED = "flagged"
    MANUAL = "manual"


@dataclass(frozen=True, slots=True)
class Pass:
    """One traversal of an edge: the time span and the bag it came from."""

    bag: str
    start_ns: int
    end_ns: int


def observations(passes: Sequence[Pass], *, window_h: float) -> list[tuple[Pass, ...]]:
    """Passes grouped in time order into observations of the road (paper III-B): a pass
    joins the current group when it starts less than ``window_h`` after the group's first
    pass started (the paper's 8 h), else it opens the next one."""
    window_ns = int(window_h * 3_600_000_000_000)
    groups: list[list[Pass]] = []
    for one in sorted(passes, key=lambda p: (p.start_ns, p.bag)):
        if groups and one.start_ns - groups[-1][0].start_ns < window_ns:
            groups[-1].append(one)
        else:
            groups.append([one])
    return [tuple(g) for g in groups]


def segment_id(edge: OsmEdge, group: int) -> str:
    """File-name safe id of the ``group``-th pass group (0 = first) of ``edge``; a piece of
    a cut edge (issue 18) ends in ``-s<part>``."""
    base = f"w{edge.way_id}-e{edge.index}-{'f' if edge.forward else 'b'}"
    if edge.parts > 1:
        base += f"-s{edge.part}"
    return base if group == 0 else f"{base}-p{group}"


@dataclass(frozen=True, slots=True)
class Segment:
    """One OSM edge driven, the unit of work (paper III-B).

    ``origin``: map <- segment transform (vehicle frame at the first timestep).
    ``max_road_width_m``: lateral crop used on each side of the ego (paper III-C).
    """

    id: str
    edge: OsmEdge
    passes: tuple[Pass, ...]
    length_m: float
    origin: Transform
    max_road_width_m: float


@dataclass(frozen=True, slots=True)
class PoseSeries:
    """Vehicle (base_link) poses in the map frame, sorted by time.

    ``time_ns``: (N,) int64. ``position_m``: (N, 3) float64 map frame.
    ``rotation_xyzw``: (N, 4) float64, map <- base_link (ENU yaw corrected by the meridian
    convergence, see :func:`lidar2xodr.geo.trajectory_to_map`).
    ``position_sigma_m``: (N,) float64 reported horizontal 1-sigma of the nearest fix (NaN
    unknown); None where not carried (it weighs the passes of a fused segment, issue 16).
    """

    time_ns: IntArray
    position_m: FloatArray
    rotation_xyzw: FloatArray
    position_sigma_m: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])


@dataclass(frozen=True, slots=True)
class SegmentData:
    """Everything one worker needs for one segment (read from the workspace).

    Points are reduced as in paper III-C (above the sensor dropped, lateral crop) but still in
    the sensor frame with their own times, so extraction can de-skew them.
    ``poses`` cover the segment's passes plus a margin for interpolation.
    ``extrinsic``: base_link <- sensor. ``xyz_sensor_m``: (N, 3) float32.
    ``intensity``: (N,) float32 Livox 0-255. ``time_ns``: (N,) int64 absolute point times.
    ``point_pass`` (N,) / ``pose_pass`` (P,) int64: index into ``segment.passes`` of each
    point and pose (None: tell the passes apart by time; two cars at once need them).
    """

    segment: Segment
    poses: PoseSeries
    extrinsic: Transform
    xyz_sensor_m: NDArray[np.float32]
    intensity: NDArray[np.float32]
    time_ns: IntArray
    point_pass: IntArray | None = None
    pose_pass: IntArray | None = None


# --------------------------------------------------------------------------- extraction
MarkingClass = Literal["solid", "dashed", "unknown"]


@dataclass(frozen=True, slots=True)
class Marking:
    """One painted marking (a DBSCAN cluster or a 6 m part of a solid one), segment frame.

    ``points_m``: (N, 3) float64; ``centre_m``: (3,); ``direction``: (3,) unit vector from the
    RANSAC line fit, oriented in driving direction; ``length_m`` along ``direction``;
    ``solid``: part of a cluster longer than the solid threshold (paper III-D).
    """

    points_m: FloatArray
    centre_m: FloatArray
    direction: FloatArray
    length_m: float
    width_m: float
    solid: bool


@dataclass(frozen=True, slots=True)
class Stripe:
    """A chain of linked markings: one painted line along the road (paper III-D to III-G).

    ``centres_m``: (M, 3) marking centres in driving order, segment frame.
    ``marking_ids``: indices into the segment's marking list.
    ``kind``: solid / dashed / unknown (III-F). ``border_index``: lane border it was matched to
    (0 = left edge of the leftmost lane, k = right border of lane k counted from the left;
    None = unmatched). ``width_m``: measured paint width.
    """

    centres_m: FloatArray
    marking_ids: tuple[int, ...]
    kind: MarkingClass
    border_index: int | None
    width_m: float


@dataclass(frozen=True, slots=True)
class SegmentResult:
    """What extraction yields for one segment, in the map frame (paper III-G).

    ``reference_m``: (N, 3) dense reference line (middle of the leftmost lane), sorted along
    the road. ``borders_m``: border index -> (M, 3) points of that lane border.
    ``lane_widths_m``: measured width of each lane from the left (NaN where unknown).
    ``stripes``: in the segment frame, as classified and matched.
    ``quality``: figures for the run table (points used, stripes, residual_m, threshold, ...).
    """

    segment_id: str
    reference_m: FloatArray
    borders_m: Mapping[int, FloatArray]
    lane_widths_m: FloatArray
    stripes: tuple[Stripe, ...]
    quality: Mapping[str, float | int | str]
    status: SegmentStatus = SegmentStatus.DONE
    reason: str = ""


# --------------------------------------------------------------------------- chains
def _way_order(segments: Sequence[Segment]) -> dict[tuple[int, bool], list[Segment]]:
    """Segments per directed way, along the way in driving direction."""
    groups: dict[tuple[int, bool], list[Segment]] = defaultdict(list)
    for seg in segments:
        groups[(seg.edge.way_id, seg.edge.forward)].append(seg)
    for (_, forward), group in groups.items():
        group.sort(key=lambda s: (s.edge.index if forward else -s.edge.index, s.edge.part, s.id))
    return groups


def segment_runs(segments: Sequence[Segment]) -> list[list[Segment]]:
    """Maximal runs of segments whose edges follow each other through shared nodes: per
    directed way along the way, then ways joined where exactly one continues another
    (a carriageway is not continued by a link). The chains of paper III-H."""
    parts: list[list[Segment]] = []
    for group in _way_order(segments).values():
        part = [group[0]]
        for seg in group[1:]:
            if seg.edge.from_node == part[-1].edge.to_node:
                part.append(seg)
            else:
                parts.append(part)
                part = [seg]
        parts.append(part)
    starts: dict[int, list[int]] = defaultdict(list)
    for k, part in enumerate(parts):
        starts[part[0].edge.from_node].append(k)
    has_pred = set()
    nxt: dict[int, int] = {}
    for k, part in enumerate(parts):
        cands = [j for j in starts.get(part[-1].edge.to_node, []) if j != k]
        cands = [j for j in cands if not parts[j][0].edge.is_link or part[-1].edge.is_link]
        if len(cands) == 1 and cands[0] not in has_pred:
            nxt[k] = cands[0]
            has_pred.add(cands[0])
    return [[seg for j in run for seg in parts[j]] for run in successor_runs(len(parts), nxt)]
