"""GNSS/INS poses: NavSatFix positions, Imu orientations, nav_msgs/Odometry, NovAtel
INSPVA / INSPVAX (paper III-A).

Each reader takes the (msgtype, bag time ns, message) stream of its topic; ``where`` names
the bag and topic in errors (``"<bag>: IMU topic /imu"``). Orientations are ENU
quaternions (x, y, z, w), REP-103.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import numpy as np

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.packed import IMU_FIELDS, NAVSATFIX_FIELDS, Block, Fields, header_block
from lidar2xodr.io.bag.typestore import IMU, NAVSATFIX
from lidar2xodr.io.bag.typestore import stamp_ns as _stamp_ns
from lidar2xodr.model import FloatArray, ImuSamples, IntArray, Trajectory

BASE_FRAME = "base_link"

log = logging.getLogger(__name__)
_T = TypeVar("_T")

#: (msgtype, bag time ns, message) of one topic, in time order
Messages = Iterable[tuple[str, int, Any]]

_BLOCK_ROWS = 4096  # numerical: rows held as Python objects before they become an array


class Rows:
    """Rows of numbers of one dtype, gathered into numpy blocks of ``_BLOCK_ROWS`` rows.

    A whole drive's rows as Python tuples cost 250-400 bytes each (about 130 MB for the 100 Hz
    fixes and IMU of a 50 km drive), and the interpreter keeps that memory after they are
    freed: the peak of reading the poses grew with the drive (issue 18). As blocks, the
    Python objects of one block at a time are alive.
    """

    def __init__(self, dtype: type, columns: int = 0) -> None:
        self._dtype = dtype
        self._columns = columns  # 0: one value per row, a (N,) array
        self._rows: list[Any] = []
        self._blocks: list[np.ndarray[Any, Any]] = []
        self._count = 0

    def append(self, row: Any) -> None:
        self._rows.append(row)
        self._count += 1
        if len(self._rows) >= _BLOCK_ROWS:
            self._flush()

    def __len__(self) -> int:
        return self._count

    def array(self) -> np.ndarray[Any, Any]:
        """All rows, (N,) or (N, columns), in the order appended."""
        self._flush()
        if not self._blocks:
            shape = (0, self._columns) if self._columns else (0,)
            return np.zeros(shape, dtype=self._dtype)
        return np.concatenate(self._blocks)

    def _flush(self) -> None:
        if self._rows:
            self._blocks.append(np.array(self._rows, dtype=self._dtype))
            self._rows = []


@dataclass(frozen=True, slots=True)
class FixColumns:
    """The NavSatFix fields of a topic's messages, one row each, in their bag order.

    ``time_ns`` is the header stamp (the bag time where it is zero); ``variance_m2`` (N, 2)
    the east and north variances (``position_covariance[0]`` and ``[4]``); ``frame`` (N,)
    indexes ``frame_ids``, the header frame ids.
    """

    time_ns: IntArray
    lla: FloatArray  # (N, 3) lat deg, lon deg, alt m
    variance_m2: FloatArray
    covariance_type: IntArray
    status: IntArray
    frame: IntArray
    frame_ids: tuple[str, ...]

    @staticmethod
    def of(messages: Messages) -> FixColumns:
        """The columns of deserialised NavSatFix ``messages``."""
        times, table, codes = Rows(np.int64), Rows(np.float64, 5), Rows(np.int64, 3)
        names: dict[str, int] = {}
        for _, bag_ns, msg in messages:
            cov = msg.position_covariance
            times.append(_stamp_ns(msg.header.stamp) or bag_ns)
            table.append((msg.latitude, msg.longitude, msg.altitude, cov[0], cov[4]))
            frame = names.setdefault(str(msg.header.frame_id), len(names))
            codes.append((int(msg.position_covariance_type), int(msg.status.status), frame))
        rows, code = table.array(), codes.array()
        return FixColumns(
            times.array(),
            rows[:, :3],
            rows[:, 3:],
            code[:, 0],
            code[:, 1],
            code[:, 2],
            tuple(names),
        )

    @staticmethod
    def of_block(block: Block, bag_ns: IntArray) -> FixColumns:
        """The columns of a :class:`~.packed.Block` of NavSatFix (``bag_ns`` (N,) their bag
        times)."""
        table = block.fields
        lla = np.column_stack([table["latitude"], table["longitude"], table["altitude"]])
        cov = table["position_covariance"]
        return FixColumns(
            np.where(block.stamp_ns != 0, block.stamp_ns, bag_ns),
            lla.astype(np.float64),
            np.column_stack([cov[:, 0], cov[:, 4]]).astype(np.float64),
            table["position_covariance_type"].astype(np.int64),
            table["status"].astype(np.int64),
            np.zeros(len(table), np.int64),
            (block.frame_id,),
        )

    @staticmethod
    def joined(parts: Sequence[FixColumns]) -> FixColumns:
        """The rows of ``parts``, one after the other."""
        names: dict[str, int] = {}
        frames = []
        for part in parts:
            ids = np.array([names.setdefault(n, len(names)) for n in part.frame_ids], np.int64)
            frames.append(ids[part.frame] if ids.size else part.frame)
        arrays = {f: np.concatenate([getattr(p, f) for p in parts]) for f in _FIX_ARRAYS}
        return FixColumns(**arrays, frame=np.concatenate(frames), frame_ids=tuple(names))

    def head(self, count: int) -> FixColumns:
        """The first ``count`` rows."""
        return replace(self, **{f: getattr(self, f)[:count] for f in (*_FIX_ARRAYS, "frame")})


_FIX_ARRAYS = ("time_ns", "lla", "variance_m2", "covariance_type", "status")


def topic_columns(
    kind: type[Columns],
    raw_messages: Iterable[tuple[str, int, bytes]],
    deserialize: Callable[[bytes, str], Any],
    *,
    ros1: bool,
    where: str,
) -> Columns:
    """The columns of a NavSatFix or Imu topic from its (msgtype, bag time ns, serialised
    bytes), a block of ``_BLOCK_ROWS`` messages at a time: decoded in one piece
    (:func:`~.packed.header_block`) where the block's first message agrees with rosbags
    (``deserialize(raw, msgtype)``), else deserialised message by message."""
    msgtype, fields = _PACKED[kind]
    parts = []
    for block in _blocks(raw_messages, _BLOCK_ROWS):
        packed = None
        if all(m == msgtype for m, _, _ in block):
            packed = header_block([raw for _, _, raw in block], fields, ros1=ros1)
        if packed is not None:
            columns = kind.of_block(packed, np.array([t for _, t, _ in block], dtype=np.int64))
            first = [(msgtype, block[0][1], deserialize(block[0][2], msgtype))]
            if same_columns(kind.of(first), columns.head(1)):
                parts.append(columns)
                continue
            log.debug("%s decoded message by message", where)
        parts.append(kind.of((m, t, deserialize(raw, m)) for m, t, raw in block))
    return kind.joined(parts) if parts else kind.of(())


def _blocks(items: Iterable[_T], size: int) -> Iterator[list[_T]]:
    """``items`` in lists of ``size`` (the last one shorter)."""
    block: list[_T] = []
    for item in items:
        block.append(item)
        if len(block) == size:
            yield block
            block = []
    if block:
        yield block


def same_columns(a: FixColumns | ImuColumns, b: FixColumns | ImuColumns) -> bool:
    """Whether two column sets hold the same rows (NaN equal to NaN)."""
    for name in a.__slots__:
        x, y = getattr(a, name), getattr(b, name)
        same = x == y if isinstance(x, tuple) else np.array_equal(x, y, equal_nan=True)
        if not same:
            return False
    return True


def valid_fixes(
    columns: FixColumns, *, where: str
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, str, IntArray]:
    """Valid fixes sorted by header time: time ns, lat deg, lon deg, alt m, sigma m, frame_id
    (of the last valid fix that names one), status (NavSatStatus: 0 single-point fix, 1 SBAS,
    2 GBAS / RTK).

    Fixes with status NO_FIX or non-finite values are dropped. ``sigma`` is the mean of the
    east and north standard deviations of the covariance (NaN if unknown).
    """
    valid = np.flatnonzero((columns.status >= 0) & np.isfinite(columns.lla).all(axis=1))
    if not valid.size:
        msg_ = f"{where} has no valid fix"
        raise BagError(msg_)
    std = np.sqrt(np.maximum(columns.variance_m2[valid], 0.0))
    sigma = std[:, 0] / 2 + std[:, 1] / 2
    sigma[columns.covariance_type[valid] == 0] = math.nan
    named = np.array([bool(n) for n in columns.frame_ids], dtype=bool)
    hits = valid[named[columns.frame[valid]]] if named.size else valid[:0]
    frame_id = columns.frame_ids[columns.frame[hits[-1]]] if hits.size else BASE_FRAME
    stamps = columns.time_ns[valid]
    order = np.argsort(stamps, kind="stable")
    lla = columns.lla[valid[order]]
    lat, lon, alt = (lla[:, i].copy() for i in range(3))
    return stamps[order], lat, lon, alt, sigma[order], frame_id, columns.status[valid[order]]


def _orientation(msg: Any) -> tuple[float, float, float, float] | None:
    """The Imu message's quaternion if it carries one: ``orientation_covariance[0]`` is not
    -1 (REP-145: no orientation estimate) and the quaternion is finite and non-zero."""
    if float(msg.orientation_covariance[0]) == -1.0:
        return None
    q = msg.orientation
    quat = (float(q.x), float(q.y), float(q.z), float(q.w))
    return quat if all(math.isfinite(v) for v in quat) and any(quat) else None


def orientation_problem(messages: Messages, *, sample: int = 20) -> str | None:
    """Why an Imu topic gives no orientation (None: it does), judged on its first
    ``sample`` messages: the Livox built-in IMU sets ``orientation_covariance[0] = -1``."""
    flagged = zero = 0
    for k, (_, _, msg) in enumerate(messages):
        if _orientation(msg) is not None:
            return None
        if float(msg.orientation_covariance[0]) == -1.0:
            flagged += 1
        else:
            zero += 1
        if k + 1 >= sample:
            break
    if flagged >= zero:
        return "no orientation (orientation_covariance[0] = -1)"
    return "no orientation (zero or non-finite quaternion)"


def imu_frame(messages: Messages) -> str:
    """``header.frame_id`` of the first Imu message ("" for none)."""
    for _, _, msg in messages:
        return str(msg.header.frame_id).lstrip("/")
    return ""


@dataclass(frozen=True, slots=True)
class ImuColumns:
    """The Imu fields the poses use, one row per message, in their bag order: ``time_ns``
    the header stamp (the bag time where it is zero), ``orientation_xyzw`` (N, 4),
    ``orientation_variance`` (N,) ``orientation_covariance[0]``, ``accel_mps2`` (N, 3)."""

    time_ns: IntArray
    orientation_xyzw: FloatArray
    orientation_variance: FloatArray
    accel_mps2: FloatArray

    @staticmethod
    def of(messages: Messages) -> ImuColumns:
        """The columns of deserialised Imu ``messages``."""
        times, table = Rows(np.int64), Rows(np.float64, 8)
        for _, bag_ns, msg in messages:
            q, a = msg.orientation, msg.linear_acceleration
            times.append(_stamp_ns(msg.header.stamp) or bag_ns)
            table.append((q.x, q.y, q.z, q.w, msg.orientation_covariance[0], a.x, a.y, a.z))
        rows = table.array()
        return ImuColumns(times.array(), rows[:, :4], rows[:, 4], rows[:, 5:])

    @staticmethod
    def of_block(block: Block, bag_ns: IntArray) -> ImuColumns:
        """The columns of a :class:`~.packed.Block` of Imu (``bag_ns`` (N,) their bag times)."""
        table = block.fields
        return ImuColumns(
            np.where(block.stamp_ns != 0, block.stamp_ns, bag_ns),
            table["orientation"].astype(np.float64),
            table["orientation_covariance"][:, 0].astype(np.float64),
            table["linear_acceleration"].astype(np.float64),
        )

    @staticmethod
    def joined(parts: Sequence[ImuColumns]) -> ImuColumns:
        """The rows of ``parts``, one after the other."""
        arrays = {n: np.concatenate([getattr(p, n) for p in parts]) for n in _IMU_ARRAYS}
        return ImuColumns(**arrays)

    def head(self, count: int) -> ImuColumns:
        """The first ``count`` rows."""
        return ImuColumns(**{n: getattr(self, n)[:count] for n in _IMU_ARRAYS})

    def with_orientation(self) -> np.ndarray[tuple[int], np.dtype[np.intp]]:
        """Rows that carry an orientation (see :func:`_orientation`)."""
        q = self.orientation_xyzw
        usable = (self.orientation_variance != -1.0) & np.isfinite(q).all(axis=1)
        return np.flatnonzero(usable & (q != 0.0).any(axis=1))


_IMU_ARRAYS = ("time_ns", "orientation_xyzw", "orientation_variance", "accel_mps2")


def imu_series(
    columns: ImuColumns,
    at_ns: IntArray,
    *,
    where: str,
    mounting_xyzw: FloatArray | None = None,
    outage_gap_s: float | None = None,
) -> tuple[FloatArray, FloatArray, ImuSamples | None]:
    """Base frame orientation slerped to ``at_ns`` (the fix times; held at the ends), (N, 4)
    xyzw, and linear acceleration (specific force, gravity included, m/s², base frame)
    interpolated linearly, (N, 3), from the rows of ``columns`` that carry an orientation
    (see :func:`orientation_problem`); with ``outage_gap_s``, also the samples at their own
    times strictly inside every gap between consecutive ``at_ns`` longer than that (issue
    17: a GNSS outage, where the fix times hold no sample); None without such a gap.

    ``mounting_xyzw``: R(base <- imu), the IMU's axes in the base frame (issue 15: an IMU
    turned or upside down in ``/tf_static``). The message gives R(enu <- imu), so the base
    frame's orientation is R(enu <- imu) R(base <- imu)^-1 and its acceleration
    R(base <- imu) a_imu (the lever arm's centripetal term is neglected).
    """
    from scipy.spatial.transform import Rotation, Slerp

    rows = columns.with_orientation()
    if not rows.size:
        msg_ = f"{where} has no valid orientation"
        raise BagError(msg_)
    stamps = columns.time_ns[rows]
    order = np.argsort(stamps, kind="stable")
    t_ns = stamps[order]
    t_ns, unique = np.unique(t_ns, return_index=True)
    q_arr = columns.orientation_xyzw[rows][order][unique]
    a_arr = columns.accel_mps2[rows][order][unique]
    if mounting_xyzw is not None:
        mounting = Rotation.from_quat(mounting_xyzw)
        q_arr = (Rotation.from_quat(q_arr) * mounting.inv()).as_quat()
        a_arr = mounting.apply(a_arr)
    gaps = None if outage_gap_s is None else _inside_gaps(t_ns, at_ns, outage_gap_s)
    outage = None
    if gaps is not None and gaps.any():
        unit = q_arr[gaps] / np.linalg.norm(q_arr[gaps], axis=1, keepdims=True)
        outage = ImuSamples(t_ns[gaps], unit, a_arr[gaps])
    if t_ns.size == 1:
        return (
            np.repeat(q_arr / np.linalg.norm(q_arr), at_ns.size, axis=0),
            np.repeat(a_arr, at_ns.size, axis=0),
            outage,
        )
    rel_s = (t_ns - t_ns[0]) / 1e9
    at_s = np.clip((at_ns - t_ns[0]) / 1e9, 0.0, rel_s[-1])
    out: FloatArray = Slerp(rel_s, Rotation.from_quat(q_arr))(at_s).as_quat()
    accel = np.column_stack([np.interp(at_s, rel_s, a_arr[:, k]) for k in range(3)])
    # keep the sign convention of the samples (w >= 0 where the input had it)
    return out, np.asarray(accel, dtype=np.float64), outage


def _inside_gaps(
    t_ns: IntArray, fix_ns: IntArray, gap_s: float
) -> np.ndarray[tuple[int], np.dtype[np.bool_]]:
    """(K,) True where ``t_ns`` lies strictly inside a gap of ``fix_ns`` (sorted) longer
    than ``gap_s``."""
    inside = np.zeros(t_ns.size, dtype=np.bool_)
    if fix_ns.size < 2:
        return inside
    for i in np.flatnonzero(np.diff(fix_ns) > round(gap_s * 1e9)).tolist():
        lo = int(np.searchsorted(t_ns, fix_ns[i], side="right"))
        hi = int(np.searchsorted(t_ns, fix_ns[i + 1], side="left"))
        inside[lo:hi] = True
    return inside


def odometry_trajectory(
    messages: Messages, origin: tuple[float, float, float], *, where: str
) -> Trajectory:
    """Poses of nav_msgs/Odometry in the local tmerc at ``origin`` (lat, lon, alt)."""
    from lidar2xodr.geo import LocalFrame

    rows = []
    for _, bag_ns, msg in messages:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        rows.append((_stamp_ns(msg.header.stamp) or bag_ns, p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    if not rows:
        msg_ = f"{where} has no messages"
        raise BagError(msg_)
    rows.sort(key=lambda r: r[0])
    arr = np.array([r[1:] for r in rows], dtype=np.float64)
    lat0, lon0, alt0 = origin
    lat, lon = LocalFrame(lat0, lon0).to_latlon(arr[:, 0], arr[:, 1])
    quat = arr[:, 3:7] / np.linalg.norm(arr[:, 3:7], axis=1, keepdims=True)
    time_ns = np.array([r[0] for r in rows], dtype=np.int64)
    sigma = np.full(time_ns.size, np.nan)
    return Trajectory(time_ns, lat, lon, alt0 + arr[:, 2], quat, sigma, BASE_FRAME, "odometry")


#: WGS84 semi-major axis (m) and first eccentricity squared
_WGS84_A_M = 6_378_137.0
_WGS84_E2 = 6.694379990141317e-3


def antenna_to_base(
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    alt_m: FloatArray,
    orientation_xyzw: FloatArray,
    lever_arm_m: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS84 positions of base_link from those of a GNSS antenna at ``lever_arm_m`` (3,)
    in base_link: minus the lever arm turned into ENU by ``orientation_xyzw`` (N, 4), moved
    on the ellipsoid surface with its meridian and prime-vertical radii, as the map frame
    (a tmerc of scale 1 on the ellipsoid) measures metres; exact to micrometres for
    metre-long arms."""
    from scipy.spatial.transform import Rotation

    enu_m = Rotation.from_quat(orientation_xyzw).apply(np.asarray(lever_arm_m, np.float64))
    lat_rad = np.radians(lat_deg)
    w = 1.0 - _WGS84_E2 * np.sin(lat_rad) ** 2
    meridian_m = _WGS84_A_M * (1.0 - _WGS84_E2) / w**1.5
    vertical_m = _WGS84_A_M / np.sqrt(w)
    lat = lat_deg - np.degrees(enu_m[:, 1] / meridian_m)
    lon = lon_deg - np.degrees(enu_m[:, 0] / (vertical_m * np.cos(lat_rad)))
    return lat, lon, alt_m - enu_m[:, 2]


def track_orientation(lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
    """Yaw-only ENU quaternions from the GNSS track (used when there is no IMU)."""
    east = (
        np.gradient(np.radians(lon_deg)) * np.cos(np.radians(lat_deg))
        if lat_deg.size > 1
        else np.zeros(1)
    )
    north = np.gradient(np.radians(lat_deg)) if lat_deg.size > 1 else np.zeros(1)
    yaw = np.arctan2(north, east)
    return np.stack(
        [np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1
    )


#: InertialSolutionStatus values with a usable solution: HIGH_VARIANCE, SOLUTION_GOOD,
#: SOLUTION_FREE, ALIGNMENT_COMPLETE (the others: inactive, aligning, waiting, initialising)
INS_USABLE = frozenset({2, 3, 6, 7})


def novatel_orientation(
    roll_deg: FloatArray, pitch_deg: FloatArray, azimuth_deg: FloatArray
) -> FloatArray:
    """ENU quaternions (N, 4) xyzw of base_link (REP-103: x forward, y left, z up) from
    NovAtel attitude.

    NovAtel's vehicle frame is x right, y forward, z up; azimuth turns left-handed about z,
    clockwise from north; pitch right-handed about x (nose up); roll right-handed about y
    (right side down); applied azimuth, pitch, roll. In REP-103 axes that is
    R = Rz(90 deg - azimuth) Ry(-pitch) Rx(roll), as novatel_oem7_driver's REP-105 Imu.
    """
    from scipy.spatial.transform import Rotation

    angles = np.radians(
        np.column_stack([90.0 - np.asarray(azimuth_deg), -np.asarray(pitch_deg), roll_deg])
    )
    quat: FloatArray = Rotation.from_euler("ZYX", angles).as_quat()
    return quat


def read_inspva(
    messages: Messages, *, where: str
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, str]:
    """NovAtel ``INSPVA`` / ``INSPVAX`` (novatel_oem7_msgs) sorted by header time: time ns,
    lat deg, lon deg, height m, orientation (N, 4) ENU xyzw (:func:`novatel_orientation`),
    sigma m, frame_id.

    Solutions whose status is not in :data:`INS_USABLE` or with non-finite values are
    dropped. INSPVAX: height = MSL height + undulation (ellipsoidal), sigma = the mean of the
    latitude and longitude standard deviations; INSPVA has neither: its height is NovAtel's
    mean-sea-level height and sigma is NaN.
    """
    rows: list[tuple[float, ...]] = []
    frame_id = BASE_FRAME
    for _, bag_ns, msg in messages:
        extended = hasattr(msg, "undulation")
        status = msg.ins_status if extended else msg.status
        values = (msg.latitude, msg.longitude, msg.height, msg.roll, msg.pitch, msg.azimuth)
        if int(status.status) not in INS_USABLE or not all(math.isfinite(v) for v in values):
            continue
        height = msg.height + (float(msg.undulation) if extended else 0.0)
        sigma = (msg.latitude_stdev + msg.longitude_stdev) / 2 if extended else math.nan
        time_ns = _stamp_ns(msg.header.stamp) or bag_ns
        rows.append((time_ns, msg.latitude, msg.longitude, height, *values[3:], sigma))
        frame_id = str(msg.header.frame_id) or frame_id
    if not rows:
        msg_ = f"{where} has no usable INS solution (status {sorted(INS_USABLE)})"
        raise BagError(msg_)
    rows.sort(key=lambda r: r[0])
    time_ns_arr = np.array([int(r[0]) for r in rows], dtype=np.int64)
    table = np.array([r[1:] for r in rows], dtype=np.float64)
    orientation = novatel_orientation(table[:, 3], table[:, 4], table[:, 5])
    lat, lon, alt, sigma_m = (table[:, i].copy() for i in (0, 1, 2, 6))
    return time_ns_arr, lat, lon, alt, orientation, sigma_m, frame_id


Columns = TypeVar("Columns", FixColumns, ImuColumns)
#: the message type and the fields after its header of each column set
_PACKED: dict[type[FixColumns | ImuColumns], tuple[str, Fields]] = {
    FixColumns: (NAVSATFIX, NAVSATFIX_FIELDS),
    ImuColumns: (IMU, IMU_FIELDS),
}
