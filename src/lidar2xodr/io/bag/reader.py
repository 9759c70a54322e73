"""The drive reader: one or more bags opened with rosbags, streamed in time order (paper III-A).

Everything streams through :class:`rosbags.highlevel.AnyReader`; no reader keeps more than
one message (plus the small pose topics) in memory. Times are integer nanoseconds since the
Unix epoch. The message readers live in their own modules: :mod:`.lidar`, :mod:`.ins`,
:mod:`.transforms`, :mod:`.objects`; the topic choice in :mod:`.topics`.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from rosbags.highlevel import AnyReader

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.clocks import ClockRange, ClockSpan, edge_stamps, usable_span
from lidar2xodr.io.bag.ins import (
    BASE_FRAME,
    Columns,
    FixColumns,
    ImuColumns,
    antenna_to_base,
    imu_frame,
    imu_series,
    odometry_trajectory,
    orientation_problem,
    read_inspva,
    topic_columns,
    track_orientation,
    valid_fixes,
)
from lidar2xodr.io.bag.lidar import (
    CUSTOM_POINT_NAMES,
    NoiseLevel,
    Points,
    decode_custom_msg,
    decode_pointcloud2,
    is_custom_msg,
)
from lidar2xodr.io.bag.objects import detected_object
from lidar2xodr.io.bag.storage import (
    MESSAGE_ERRORS,
    ROSBAGS_ERRORS,
    open_any_reader,
)
from lidar2xodr.io.bag.topics import (
    LIDAR_SAMPLE_FRAMES,
    ROLE_TYPES,
    RoleChoice,
    TopicInfo,
    TopicSelection,
    choose_lidar,
    listing,
    pick_topic,
    rate_hz,
    road_share,
)
from lidar2xodr.io.bag.transforms import base_frame_of, chain, constant_edges, static_edges
from lidar2xodr.io.bag.typestore import (
    CUSTOM_MSGS,
    POINTCLOUD2,
    TFMESSAGE,
    stamp_ns,
)
from lidar2xodr.io.calib import read_calib, read_calib_for
from lidar2xodr.model import (
    DetectedObject,
    FloatArray,
    ImuSamples,
    IntArray,
    LidarFrame,
    Trajectory,
    Transform,
)

log = logging.getLogger(__name__)

_NO_LEVER_ARM = "its positions are taken as {}'s (no lever arm)"


class DriveReader:
    """Streaming reader of one drive recorded in one or more bags (paper III-A input).

    ``paths``: the bags of one drive, in any order, their messages merged by time: ROS 1
    ``.bag`` files (e.g. the pieces of a split recording, ``/tf_static`` in the first only)
    or ROS 2 bags: folders with ``metadata.yaml`` (also zstd-compressed, file or message
    mode), folders without it (the ``.db3`` / ``.mcap`` files inside are read) or bare
    ``.db3`` / ``.mcap`` files (see :func:`.storage.storage_paths`). Topics are
    auto-detected by message type (the one with most messages wins; for the IMU the
    highest rate among the topics that carry an orientation; of several LiDARs the one that
    sees the road ahead, see :meth:`_pick_lidar`); ``*_topic`` overrides win and must exist;
    ``choices`` says what was chosen per role and why. ``calib``: YAML of
    :mod:`lidar2xodr.io.calib` (``--extrinsic``), the LiDAR extrinsic when given.
    ``odom_origin``: (lat_deg, lon_deg, alt_m) of the odometry frame origin; only then is
    ``nav_msgs/Odometry`` accepted as pose source (when ``odom_topic`` is given, or the bag
    has no NavSatFix): its frame is taken
    as the local transverse Mercator (scale 1) at that origin, x east, y north, z up —
    the ENU tangent plane to millimetres over a few km. ``lidar_noise``: Livox ``tag``
    noise of this confidence or more is dropped (see :mod:`lidar2xodr.io.bag.lidar`).
    ``lidar_time_offset_s`` is added to every LiDAR stamp (header and per-point times), for
    a LiDAR whose clock runs a constant offset from the GNSS's (see :meth:`clock_span`).
    ``base_frame``: the vehicle frame every sensor frame (GNSS antenna, IMU, LiDAR) is
    resolved to through ``/tf_static`` (issue 15); default the root of the static tree, or
    base_link without one (``base_frame_reason`` says which).

    LiDAR messages: ``sensor_msgs/PointCloud2`` and every type whose definition has the Livox
    CustomMsg fields (livox_ros_driver, livox_ros_driver2, livox_interfaces or another
    package name), the latter decoded straight from the message bytes.

    The bags are opened in ``__init__`` (so ``topics``, ``selection``, ``start_ns``,
    ``end_ns`` are available) and closed by ``close()`` / the ``with`` block.
    """

    def __init__(
        self,
        paths: Sequence[Path],
        *,
        lidar_topic: str | None = None,
        fix_topic: str | None = None,
        imu_topic: str | None = None,
        odom_topic: str | None = None,
        objects_topic: str | None = None,
        calib: Path | None = None,
        require_lidar: bool = True,
        require_pose: bool = True,
        odom_origin: tuple[float, float, float] | None = None,
        lidar_noise: NoiseLevel = "off",
        lidar_time_offset_s: float = 0.0,
        base_frame: str | None = None,
    ) -> None:
        self.paths = tuple(Path(p) for p in paths)
        self.lidar_time_offset_ns = round(lidar_time_offset_s * 1e9)
        self._odom_asked = odom_topic is not None
        self._fix_asked = fix_topic is not None
        self.name = ", ".join(str(p) for p in self.paths) or "<no bag>"
        self.calib = calib
        self.odom_origin = odom_origin
        self.lidar_noise: NoiseLevel = lidar_noise
        self._warned_time = False
        #: the NavSatFix frame_id and base_link <- it, set by read_trajectory (None: no arm)
        self.gnss_frame: str | None = None
        self.lever_arm: Transform | None = None
        #: the Imu frame_id and base frame <- it, set by read_trajectory (None: no rotation)
        self.imu_frame: str | None = None
        self.imu_mounting: Transform | None = None
        self._edges: tuple[dict[str, Transform], dict[str, Transform]] | None = None
        self._base_frame_asked = base_frame
        self._base: tuple[str, str] | None = None
        self._reader: AnyReader | None = open_any_reader(self.paths, self.name)
        try:
            self._setup(
                {
                    "lidar": lidar_topic,
                    "fix": fix_topic,
                    "imu": imu_topic,
                    "odometry": odom_topic,
                    "ins": None,
                    "objects": objects_topic,
                },
                require_lidar=require_lidar,
                require_pose=require_pose,
            )
        except BaseException:
            self.close()
            raise

    def _setup(
        self, overrides: dict[str, str | None], *, require_lidar: bool, require_pose: bool
    ) -> None:
        reader = self._reader
        assert reader is not None
        self.start_ns = int(reader.start_time) if reader.message_count else 0
        self.end_ns = int(reader.end_time) if reader.message_count else 0
        duration_s = max(self.end_ns - self.start_ns, 1) / 1e9
        self.topics = tuple(
            TopicInfo(
                name, info.msgtype or "", int(info.msgcount), rate_hz(info.msgcount, duration_s)
            )
            for name, info in sorted(reader.topics.items())
        )
        fielddefs = reader.typestore.fielddefs
        #: message types read as Livox CustomMsg: by name, or by their definition's fields
        self.custom_types = frozenset(
            t.msgtype
            for t in self.topics
            if t.msgtype in CUSTOM_MSGS or is_custom_msg(fielddefs, t.msgtype)
        )
        if self._base_frame_asked is not None:  # a wrong name stops here, not mid-build
            self._base = self._resolve_base_frame()
        #: role -> the topic chosen for it, why, and why the others were not
        self.choices = {role: self._pick(role, overrides[role]) for role in ROLE_TYPES}
        self.selection = TopicSelection(**{r: c.topic for r, c in self.choices.items()})
        if require_lidar and self.selection.lidar is None:
            kinds = "sensor_msgs/PointCloud2 or Livox CustomMsg"
            msg = f"{self.name}: no LiDAR topic ({kinds}); {listing(self.topics)}"
            raise BagError(msg)
        if require_pose:
            self.pose_source()

    @property
    def base_frame(self) -> str:
        """The vehicle frame every sensor frame is resolved to (see the class docstring);
        ``/tf_static`` is read the first time it is needed."""
        if self._base is None:
            self._base = self._resolve_base_frame()
        return self._base[0]

    @property
    def base_frame_reason(self) -> str:
        """Why :attr:`base_frame` is the base frame."""
        if self._base is None:
            self._base = self._resolve_base_frame()
        return self._base[1]

    def _resolve_base_frame(self) -> tuple[str, str]:
        """(base frame, why): :func:`.transforms.base_frame_of` the ``/tf_static`` tree."""
        return base_frame_of(
            self._static_transforms(tf_too=False),
            self._base_frame_asked,
            default=BASE_FRAME,
            has_calib=self.calib is not None,
            where=self.name,
        )

    def _pick(self, role: str, override: str | None) -> RoleChoice:
        types = ROLE_TYPES[role]
        if role == "lidar":
            types = (POINTCLOUD2, *sorted(self.custom_types))
            usable = [t for t in self.topics if t.msgtype in types and t.count]
            if override is None and len(usable) > 1:
                return self._pick_lidar(usable)
        invalid: dict[str, str] = {}
        if role == "imu" and override is None:  # orientation only from topics that carry it
            for t in self.topics:
                if t.msgtype in types and t.count:
                    problem = orientation_problem(self._messages(t.name))
                    if problem is not None:
                        invalid[t.name] = problem
        choice = pick_topic(
            self.topics,
            role,
            override,
            types=types,
            where=self.name,
            invalid=invalid,
            by_rate=role == "imu",
        )
        if role == "imu" and choice.topic is None and invalid:
            log.warning(
                "%s: no IMU topic with orientation (%s); heading from the GNSS track",
                self.name,
                ", ".join(f"{k}: {v}" for k, v in invalid.items()),
            )
        return choice

    def _pick_lidar(self, usable: Sequence[TopicInfo]) -> RoleChoice:
        """The LiDAR that sees the road ahead among several (:func:`.topics.choose_lidar`)."""

        def to_base(topic: str) -> Transform | None:
            frame_id = next((f for _, f, _ in self._lidar_messages(topic=topic)), "")
            return self._lidar_to_base(frame_id)

        choice = choose_lidar(
            usable, base=self.base_frame, to_base=to_base, road_share_of=self._road_share,
            where=self.name,
        )  # fmt: skip
        self._warned_time = False  # the sampled frames warned of another topic, maybe
        log.info("%s: LiDAR topic %s (%s); not %s", self.name, choice.topic, choice.reason,
                 list(choice.rejected))  # fmt: skip
        return choice

    def _lidar_to_base(self, frame_id: str) -> Transform | None:
        """base frame <- LiDAR ``frame_id``: the ``--extrinsic`` file when it names that
        frame, else ``/tf_static`` (None: unknown)."""
        if self.calib is not None:
            calib = read_calib(self.calib)
            if calib.child == frame_id:
                return calib
        return self.to_base(frame_id)

    def _road_share(self, topic: str, tf: Transform | None) -> float:
        """:func:`road_share` of the first :data:`LIDAR_SAMPLE_FRAMES` frames of ``topic``
        (an unknown extrinsic taken as the identity)."""
        to_base = tf or Transform.identity(self.base_frame, self.base_frame)
        chunks = []
        for k, (_, _, points) in enumerate(self._lidar_messages(topic=topic)):
            chunks.append(points.xyz)
            if k + 1 >= LIDAR_SAMPLE_FRAMES:
                break
        xyz = np.concatenate(chunks).astype(np.float64) if chunks else np.zeros((0, 3))
        return road_share(xyz, to_base)

    def pose_source(self) -> str:
        """``"inspva"``, ``"navsatfix+imu"``, ``"navsatfix"`` (heading from the track) or
        ``"odometry"``: NovAtel INSPVA / INSPVAX when the bag has them (unless ``fix_topic``
        or ``odom_topic`` is given), odometry when its topic was given (``odom_topic``) or the
        bag has no NavSatFix (it needs ``odom_origin``), else NavSatFix."""
        sel = self.selection
        asked = self._odom_asked
        if sel.ins is not None and not asked and not self._fix_asked:
            return "inspva"
        if sel.fix is not None and not asked:
            return "navsatfix+imu" if sel.imu is not None else "navsatfix"
        if sel.odometry is not None and self.odom_origin is not None:
            return "odometry"
        if asked:
            msg = (
                f"{self.name}: odometry {sel.odometry} is in a map frame of unknown geodetic "
                "origin, give it with --odom-origin LAT,LON,ALT"
            )
            raise BagError(msg)
        if sel.odometry is not None:
            msg = (
                f"{self.name}: no GNSS (sensor_msgs/NavSatFix) topic; odometry {sel.odometry} "
                "is in a map frame of unknown geodetic origin, give it with "
                "--odom-origin LAT,LON,ALT"
            )
            raise BagError(msg)
        msg = (
            f"{self.name}: no GNSS (sensor_msgs/NavSatFix), NovAtel INSPVA or odometry topic; "
            f"{listing(self.topics)}"
        )
        raise BagError(msg)

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the bags (idempotent)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            with contextlib.suppress(*ROSBAGS_ERRORS):
                reader.close()

    # ------------------------------------------------------------------ streaming
    def _messages(
        self, topic: str, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """(msgtype, bag time ns, message) of ``topic`` in time order; errors as BagError."""
        for msgtype, time_ns, raw in self._raw_messages(topic, start_ns, end_ns):
            yield msgtype, time_ns, self._deserialize(raw, msgtype, topic)

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        """(msgtype, bag time ns, serialised bytes) of ``topic`` in time order; none for a
        topic the bags do not have (rosbags reads every topic for no connection)."""
        if self._reader is None:
            msg = f"{self.name}: reader is closed"
            raise BagError(msg)
        reader = self._reader
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            return
        try:
            for conn, time_ns, raw in reader.messages(
                connections=conns, start=start_ns, stop=end_ns
            ):
                yield conn.msgtype, int(time_ns), raw
        except ROSBAGS_ERRORS as err:
            msg = f"{self.name}: cannot read {topic}: {err}"
            raise BagError(msg) from err

    def _lidar_messages(
        self, start_ns: int | None = None, end_ns: int | None = None, *, topic: str | None = None
    ) -> Iterator[tuple[int, str, Points]]:
        """(header stamp ns, frame_id, points) of the LiDAR topic (or ``topic``) in time
        order."""
        topic = topic or self.selection.lidar
        if topic is None:
            msg = f"{self.name}: no LiDAR topic; {listing(self.topics)}"
            raise BagError(msg)
        where = f"{self.name} {topic}"
        ros1 = self._reader is not None and not self._reader.is2
        info = next(t for t in self.topics if t.name == topic)
        nominal_ns = round(1e9 / info.rate_hz) if info.rate_hz > 0 else 0
        period_ns = nominal_ns
        pending: Any = None  # a PointCloud2 waits for the next stamp: its frame period
        for msgtype, _, raw in self._raw_messages(topic, start_ns, end_ns):
            if msgtype in self.custom_types:
                frame = decode_custom_msg(raw, ros1=ros1, where=where, noise=self.lidar_noise)
                yield frame.stamp_ns, frame.frame_id, frame.points
                continue
            msg = self._deserialize(raw, msgtype, topic)
            if pending is not None:
                step_ns = stamp_ns(msg.header.stamp) - stamp_ns(pending.header.stamp)
                if 0 < step_ns <= 2 * nominal_ns or (step_ns > 0 and not nominal_ns):
                    period_ns = step_ns  # else a gap in the recording: the last period holds
                yield self._pointcloud2(pending, period_ns, where=where)
            pending = msg
        if pending is not None:
            yield self._pointcloud2(pending, period_ns, where=where)

    def _pointcloud2(self, msg: Any, period_ns: int, *, where: str) -> tuple[int, str, Points]:
        points = decode_pointcloud2(msg, where=where, noise=self.lidar_noise, period_ns=period_ns)
        if not points.has_point_time and not self._warned_time:
            self._warned_time = True
            log.warning(
                "%s: PointCloud2 without per-point time; point times estimated from the "
                "point order over the frame period (%.1f ms)",
                where,
                period_ns / 1e6,
            )
        return stamp_ns(msg.header.stamp), str(msg.header.frame_id), points

    def _deserialize(self, raw: bytes, msgtype: str, topic: str) -> Any:
        assert self._reader is not None
        try:
            return self._reader.deserialize(raw, msgtype)
        except MESSAGE_ERRORS as err:
            msg = f"{self.name}: cannot read {topic}: {err}"
            raise BagError(msg) from err

    def iter_lidar_frames(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[LidarFrame]:
        """LiDAR frames in time order (bag time in [start_ns, end_ns)), one message at a time."""
        where = f"{self.name} {self.selection.lidar}"
        offset_ns = self.lidar_time_offset_ns
        for stamp, frame_id, points in self._lidar_messages(start_ns, end_ns):
            if points.dropped_nonfinite or points.dropped_noise:
                log.debug(
                    "%s: dropped %d non-finite and %d Livox noise points",
                    where,
                    points.dropped_nonfinite,
                    points.dropped_noise,
                )
            yield LidarFrame(
                stamp + offset_ns,
                points.xyz,
                points.intensity,
                points.time_ns + offset_ns if offset_ns else points.time_ns,
                frame_id,
                points.has_point_time,
                points.dropped_nonfinite,
                points.dropped_noise,
            )

    def lidar_frame_id(self) -> str:
        """``header.frame_id`` of the first LiDAR message."""
        topic = self.selection.lidar
        if topic is None:
            msg = f"{self.name}: no LiDAR topic; {listing(self.topics)}"
            raise BagError(msg)
        for _, frame_id, _ in self._lidar_messages():
            return frame_id
        msg = f"{self.name}: LiDAR topic {topic} has no messages"
        raise BagError(msg)

    def lidar_fields(self) -> tuple[str, ...]:
        """Point field names of the first LiDAR message (PointCloud2 fields or CustomPoint)."""
        topic = self.selection.lidar
        if topic is None:
            return ()
        for msgtype, _, raw in self._raw_messages(topic):
            if msgtype in self.custom_types:
                return CUSTOM_POINT_NAMES
            return tuple(str(f.name) for f in self._deserialize(raw, msgtype, topic).fields)
        return ()

    # ------------------------------------------------------------------ clocks
    def clock_ranges(self) -> tuple[ClockRange, ...]:
        """First and last header stamp of the LiDAR (offset applied), GNSS (or odometry)
        and, when the poses use it, IMU topics; a stamp of zero counts as the bag time."""
        ranges: list[ClockRange] = []
        sel = self.selection
        if sel.lidar is not None:
            found = self._edge_stamps(sel.lidar, self._lidar_stamp)
            if found is not None:
                first, last = found
                offset = self.lidar_time_offset_ns
                ranges.append(ClockRange("lidar", sel.lidar, first + offset, last + offset))
        source = self.pose_source()
        pose_topic = {"odometry": sel.odometry, "inspva": sel.ins}.get(source, sel.fix)
        topics = [("gnss", pose_topic), ("imu", sel.imu if source == "navsatfix+imu" else None)]
        for role, topic in topics:
            if topic is not None:
                found = self._edge_stamps(topic, self._header_stamp)
                if found is not None:
                    ranges.append(ClockRange(role, topic, *found))
        return tuple(ranges)

    def clock_span(self, *, tolerance_s: float) -> ClockSpan:
        """The span LiDAR, GNSS and IMU all cover (see :mod:`.clocks`): :class:`BagError`
        with every range when they do not overlap, a warning when they do only in part."""
        return usable_span(self.clock_ranges(), tolerance_s=tolerance_s, where=self.name)

    def _edge_stamps(self, topic: str, stamp: Callable[..., int]) -> tuple[int, int] | None:
        """(first, last) stamp of ``topic`` (:func:`.clocks.edge_stamps`)."""

        def messages(start_ns: int | None = None, stop_ns: int | None = None) -> Iterator[Any]:
            return iter(self._raw_messages(topic, start_ns, stop_ns))

        def stamped(message: Any) -> int:
            return int(stamp(message[0], message[1], raw=message[2], topic=topic))

        return edge_stamps(messages, stamped, start_ns=self.start_ns, end_ns=self.end_ns)

    def _header_stamp(self, msgtype: str, bag_ns: int, *, raw: bytes, topic: str) -> int:
        return stamp_ns(self._deserialize(raw, msgtype, topic).header.stamp) or bag_ns

    def _lidar_stamp(self, msgtype: str, bag_ns: int, *, raw: bytes, topic: str) -> int:
        del bag_ns
        if msgtype in self.custom_types:
            ros1 = self._reader is not None and not self._reader.is2
            where = f"{self.name} {topic}"
            return decode_custom_msg(raw, ros1=ros1, where=where).stamp_ns
        return stamp_ns(self._deserialize(raw, msgtype, topic).header.stamp)

    # ------------------------------------------------------------------ poses
    def read_trajectory(self, *, outage_gap_s: float | None = None) -> Trajectory:
        """GNSS/INS poses of base_link, sorted by time (header stamps).

        NavSatFix gives position (fixes with status NO_FIX or non-finite values are dropped),
        the IMU orientation (ENU, REP-103) is slerped to the fix times (held at the ends);
        NovAtel INSPVA / INSPVAX give both (see :func:`~.ins.read_inspva`);
        without an IMU the heading follows the GNSS track. ``position_sigma_m`` is the mean of
        the east and north standard deviations of the covariance (NaN if unknown). Odometry
        (with ``odom_origin``) is converted as described in the class docstring. With
        ``outage_gap_s`` and an IMU, its samples inside the gaps between fixes longer than
        that are kept at their own times (``outage_imu``, issue 17).
        """
        source = self.pose_source()
        if source == "odometry":
            return self._odometry_trajectory()
        if source == "inspva":
            return self._ins_trajectory()
        return self._fix_trajectory(with_imu=source == "navsatfix+imu", outage_gap_s=outage_gap_s)

    def _ins_trajectory(self) -> Trajectory:
        """Poses of NovAtel INSPVA / INSPVAX (:func:`~.ins.read_inspva`); positions of a
        frame other than base_link moved through ``/tf_static`` as for NavSatFix."""
        topic = self.selection.ins
        assert topic is not None
        time_ns, lat, lon, alt, orientation, sigma_m, frame_id = read_inspva(
            self._messages(topic), where=f"{self.name}: INS topic {topic}"
        )
        lever = self.gnss_lever_arm(frame_id)
        self.gnss_frame, self.lever_arm = frame_id, lever
        if lever is not None:
            lat, lon, alt = antenna_to_base(lat, lon, alt, orientation, lever.translation_m)
            frame_id = self.base_frame
        return Trajectory(time_ns, lat, lon, alt, orientation, sigma_m, frame_id, "inspva")

    def _fix_trajectory(self, *, with_imu: bool, outage_gap_s: float | None) -> Trajectory:
        fix = self.selection.fix
        assert fix is not None
        time_ns, lat, lon, alt, sigma_m, frame_id, status = valid_fixes(
            self._columns(fix, FixColumns), where=f"{self.name}: GNSS topic {fix}"
        )
        orientation, accel, outage = (
            self._imu_samples(time_ns, outage_gap_s)
            if with_imu
            else (track_orientation(lat, lon), None, None)
        )
        source = "navsatfix+imu" if with_imu else "navsatfix"
        lever = self.gnss_lever_arm(frame_id)
        self.gnss_frame, self.lever_arm = frame_id, lever
        if lever is not None:
            lat, lon, alt = antenna_to_base(lat, lon, alt, orientation, lever.translation_m)
            frame_id = self.base_frame
        return Trajectory(
            time_ns, lat, lon, alt, orientation, sigma_m, frame_id, source, status, accel, outage
        )

    def _columns(self, topic: str, kind: type[Columns]) -> Columns:
        """The NavSatFix or Imu columns of ``topic`` (:func:`~.ins.topic_columns`)."""
        assert self._reader is not None
        raws, ros1 = self._raw_messages(topic), not self._reader.is2
        read = partial(self._deserialize, topic=topic)
        return topic_columns(kind, raws, read, ros1=ros1, where=f"{self.name}: {topic}")

    def gnss_lever_arm(self, frame_id: str) -> Transform | None:
        """base frame <- GNSS ``frame_id`` (its translation is where the antenna sits in the
        base frame; :meth:`_sensor_to_base`)."""
        found = self._sensor_to_base(frame_id, "GNSS", _NO_LEVER_ARM)
        if found is not None:
            arm = np.round(found.translation_m, 3).tolist()
            log.info("%s: GNSS antenna %s at %s m in %s", self.name, frame_id, arm, self.base_frame)
        return found

    def _sensor_to_base(self, frame_id: str, sensor: str, fallback: str) -> Transform | None:
        """base frame <- ``frame_id`` through ``/tf_static``; None for the base frame or an
        empty frame, and, with a warning, for a frame the static tree does not connect to
        the base frame (the sensor is then taken as sitting at the base frame)."""
        frame_id = frame_id.lstrip("/")
        base = self.base_frame
        if frame_id in ("", base):
            return None
        found = chain(self._static_transforms(), base, frame_id)
        if found is None:
            log.warning(
                "%s: %s frame %s has no transform to %s on /tf_static; %s",
                *(self.name, sensor, frame_id, base, fallback.format(base)),
            )
        return found

    def _imu_samples(
        self, at_ns: IntArray, outage_gap_s: float | None
    ) -> tuple[FloatArray, FloatArray, ImuSamples | None]:
        """Orientation and acceleration of the base frame from the IMU topic, turned by its
        mounting (:meth:`imu_rotation`), and the samples inside outages (issue 17)."""
        imu = self.selection.imu
        assert imu is not None
        frame_id = imu_frame(self._messages(imu))
        mounting = self.imu_rotation(frame_id)
        self.imu_frame, self.imu_mounting = frame_id, mounting
        return imu_series(
            self._columns(imu, ImuColumns),
            at_ns,
            where=f"{self.name}: IMU topic {imu}",
            mounting_xyzw=None if mounting is None else mounting.rotation_xyzw,
            outage_gap_s=outage_gap_s,
        )

    def imu_rotation(self, frame_id: str) -> Transform | None:
        """base frame <- IMU ``frame_id`` (issue 15: its rotation is how the IMU is mounted;
        :meth:`_sensor_to_base`)."""
        return self._sensor_to_base(frame_id, "IMU", "its orientation is taken as {}'s")

    def _odometry_trajectory(self) -> Trajectory:
        odom = self.selection.odometry
        assert odom is not None and self.odom_origin is not None
        return odometry_trajectory(
            self._messages(odom), self.odom_origin, where=f"{self.name}: odometry topic {odom}"
        )

    # ------------------------------------------------------------------ extrinsic
    def extrinsic(self) -> Transform:
        """base frame <- LiDAR frame: the ``--extrinsic`` YAML if given, else ``/tf_static``.

        Static transforms are chained through intermediate frames (e.g. base_link -> roof ->
        livox_frame), also across branches of the tf tree via their common ancestor.
        """
        lidar_frame = self.lidar_frame_id()
        if self.calib is not None:
            return read_calib_for(self.calib, child=lidar_frame, parent=self.base_frame)
        found = self.to_base(lidar_frame)
        if found is None:
            edges = self._static_transforms()
            known = ", ".join(f"{t.parent}->{t.child}" for t in edges.values()) or "none"
            msg = (
                f"{self.name}: no transform {self.base_frame} <- {lidar_frame} on /tf_static "
                f"(static transforms: {known}) and no --extrinsic file given"
            )
            raise BagError(msg)
        return found

    def to_base(self, frame_id: str) -> Transform | None:
        """base frame <- ``frame_id`` through ``/tf_static`` (identity for the base frame
        itself); None when the static tree does not connect them (issue 15)."""
        frame_id = frame_id.lstrip("/")
        if frame_id == self.base_frame:
            return Transform.identity(self.base_frame, self.base_frame)
        return chain(self._static_transforms(), self.base_frame, frame_id)

    def _static_transforms(self, *, tf_too: bool = True) -> dict[str, Transform]:
        """child -> Transform(parent <- child) of tf_static and, with ``tf_too``, of the /tf
        transforms that never change (:func:`.transforms.constant_edges`), read once."""
        if self._edges is None:
            tf_topics = [t for t in self.topics if t.msgtype == TFMESSAGE and t.count]
            static: dict[str, Transform] = {}
            union: dict[str, Transform] = {}
            for t in tf_topics:
                if "static" in t.name:
                    static.update(static_edges(self._messages(t.name)))
                else:
                    union.update(constant_edges(self._messages(t.name)))
            self._edges = (static, {**union, **static})
        return self._edges[1] if tf_too else self._edges[0]

    # ------------------------------------------------------------------ objects
    def iter_objects(self) -> Iterator[tuple[int, list[DetectedObject]]]:
        """(header time ns, objects in the message frame) of ``vision_msgs/Detection3DArray``.

        Yaw from the box orientation, size = (length, width, height), class from the first
        hypothesis; the message has no velocity, so ``velocity_mps`` is NaN.
        """
        topic = self.selection.objects
        if topic is None:
            return
        for _, bag_ns, msg in self._messages(topic):
            time_ns = stamp_ns(msg.header.stamp) or bag_ns
            yield time_ns, [detected_object(time_ns, det) for det in msg.detections]
