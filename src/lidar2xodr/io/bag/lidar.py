"""LiDAR decoders: ``sensor_msgs/PointCloud2`` (any layout) and Livox ``CustomMsg``.

Both decode through numpy views of the message bytes (no per-point Python objects) and
return :class:`Points`: xyz (N, 3) float32 in the sensor frame, intensity (N,) float32,
absolute per-point time (N,) int64 ns, whether the message had per-point time, and how many
non-finite and Livox-noise points were dropped.

Livox ``tag`` (Livox SDK point tag; livox_ros_driver, livox_ros_driver2, livox_interfaces):
bits 0-1 noise by spatial position, bits 2-3 noise by intensity, each 00 normal, 01 high,
10 moderate, 11 low confidence that the point is noise (11 is reserved for intensity);
bits 4-5 return number. :data:`NOISE_LEVELS` maps a confidence level onto the codes dropped.
"""

from __future__ import annotations

import logging
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.config import LivoxNoise
from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.typestore import stamp_ns as _stamp_ns
from lidar2xodr.model import IntArray

log = logging.getLogger(__name__)

NoiseLevel = LivoxNoise

#: level -> (spatial codes, intensity codes) dropped: noise of at least that confidence
NOISE_LEVELS: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "off": ((), ()),
    "high": ((1,), (1,)),
    "moderate": ((1, 2), (1, 2)),
    "low": ((1, 2, 3), (1, 2)),
}

# sensor_msgs/PointField datatype -> numpy type code
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: per-point time fields in order of preference: name -> kind (see decode_pointcloud2)
_TIME_FIELDS = ("timestamp", "t", "offset_time", "time")
_INTENSITY_FIELDS = ("intensity", "reflectivity")


class Points(NamedTuple):
    """Decoded points of one LiDAR message (see the module docstring)."""

    xyz: NDArray[np.float32]
    intensity: NDArray[np.float32]
    time_ns: IntArray
    has_point_time: bool
    dropped_nonfinite: int
    dropped_noise: int


def decode_pointcloud2(
    msg: Any, *, where: str, noise: NoiseLevel = "off", period_ns: int = 0
) -> Points:
    """Points of a ``sensor_msgs/PointCloud2`` through one structured numpy view of ``data``.

    The dtype is built from ``fields`` (name, offset, datatype), ``point_step`` and
    ``is_bigendian``, so any layout decodes; rows are cut to ``width * point_step`` when
    ``row_step`` carries padding. Required fields: x, y, z and ``intensity`` (or
    ``reflectivity``). Per-point time, first found of:

    - ``timestamp``: float64 absolute time, ns since the epoch (livox_ros_driver2);
    - ``t`` / ``offset_time``: integer ns after the header stamp (Ouster, Livox drivers);
    - ``time``: float seconds after the header stamp (Velodyne); an integer ``time`` is ns.

    Without a time field, point ``i`` of ``n`` gets ``stamp + i / n * period_ns``: Livox
    drivers write the points of a frame in firing order from the header stamp on (the caller
    warns that the time is estimated); ``period_ns`` 0 gives every point the stamp. A uint8
    ``tag`` field (livox_ros_driver2) drops the Livox noise of ``noise`` or more confidence.
    Non-finite coordinates or intensities are dropped. ``where`` names the bag and topic in
    errors.
    """
    stamp_ns = _stamp_ns(msg.header.stamp)
    fields = {f.name: f for f in msg.fields}
    intensity_name = next((n for n in _INTENSITY_FIELDS if n in fields), None)
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if intensity_name is None:
        missing.append("intensity")
    if missing:
        msg_ = (
            f"{where}: unsupported PointCloud2 layout, missing field(s) {', '.join(missing)} "
            f"(has {', '.join(fields) or 'none'})"
        )
        raise BagError(msg_)
    time_name = next((n for n in _TIME_FIELDS if n in fields), None)
    tag = "tag" in fields and int(fields["tag"].datatype) == 2 and noise != "off"
    wanted = ["x", "y", "z", intensity_name] + ([time_name] if time_name else [])
    wanted += ["tag"] if tag else []
    cloud = _structured_view(msg, [fields[n] for n in wanted], where=where)
    n = cloud.shape[0]
    xyz = np.empty((n, 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = cloud["x"], cloud["y"], cloud["z"]
    intensity = cloud[intensity_name].astype(np.float32)
    time_ns = _point_times_ns(cloud, time_name, fields, stamp_ns, n=n, period_ns=period_ns)
    tags = cloud["tag"] if tag else None
    return _keep_valid(xyz, intensity, time_ns, tags, noise, has_point_time=time_name is not None)


def _structured_view(msg: Any, fields: list[Any], *, where: str) -> NDArray[Any]:
    width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
    endian = ">" if msg.is_bigendian else "<"
    formats = []
    for f in fields:
        code = _POINTFIELD_TYPES.get(int(f.datatype))
        if code is None:
            msg_ = f"{where}: unsupported PointCloud2 datatype {f.datatype} of field {f.name!r}"
            raise BagError(msg_)
        formats.append(endian + code)
    try:
        dtype = np.dtype(
            {
                "names": [f.name for f in fields],
                "formats": formats,
                "offsets": [int(f.offset) for f in fields],
                "itemsize": step,
            }
        )
    except ValueError as err:
        msg_ = f"{where}: PointCloud2 fields do not fit point_step {step} ({err})"
        raise BagError(msg_) from err
    data = np.asarray(msg.data, dtype=np.uint8)
    row_bytes = width * step
    row_step = int(msg.row_step) or row_bytes
    if data.size < (height - 1) * row_step + row_bytes if height else False:
        msg_ = f"{where}: PointCloud2 data has {data.size} bytes, expected {height * row_step}"
        raise BagError(msg_)
    if height > 1 and row_step != row_bytes:
        rows = data[: height * row_step].reshape(height, row_step)[:, :row_bytes]
        data = np.ascontiguousarray(rows).reshape(-1)
    return np.frombuffer(data.data, dtype=dtype, count=width * height)


def _point_times_ns(
    cloud: NDArray[Any],
    name: str | None,
    fields: dict[str, Any],
    stamp_ns: int,
    *,
    n: int,
    period_ns: int,
) -> IntArray:
    if name is None:
        return stamp_ns + (np.arange(n, dtype=np.int64) * int(period_ns)) // max(n, 1)
    raw = cloud[name]
    if name == "timestamp":
        return np.rint(raw.astype(np.float64)).astype(np.int64)
    is_float = int(fields[name].datatype) in (7, 8)
    if name == "time" and is_float:
        return stamp_ns + np.rint(raw.astype(np.float64) * 1e9).astype(np.int64)
    return stamp_ns + raw.astype(np.int64)


def noise_mask(tags: NDArray[np.uint8], noise: NoiseLevel) -> NDArray[np.bool_]:
    """True where the Livox ``tag`` marks noise of confidence ``noise`` or more."""
    return _NOISE_TABLES[noise][tags]


def _noise_table(noise: str) -> NDArray[np.bool_]:
    """Whether each of the 256 tag values is noise of confidence ``noise`` or more (one
    lookup per point instead of four comparisons)."""
    tags = np.arange(256, dtype=np.uint8)
    spatial, by_intensity = NOISE_LEVELS[noise]
    return np.isin(tags & 3, spatial) | np.isin((tags >> 2) & 3, by_intensity)


_NOISE_TABLES = {level: _noise_table(level) for level in NOISE_LEVELS}


def _keep_valid(
    xyz: NDArray[np.float32],
    intensity: NDArray[np.float32],
    time_ns: IntArray,
    tags: NDArray[np.uint8] | None,
    noise: NoiseLevel,
    *,
    has_point_time: bool,
) -> Points:
    keep = None  # the usual frame, all finite: one flat pass instead of a mask per row
    if not (np.isfinite(xyz).all() and np.isfinite(intensity).all()):
        keep = np.isfinite(xyz).all(axis=1) & np.isfinite(intensity)
    dropped = 0 if keep is None else int(keep.size - np.count_nonzero(keep))
    dropped_noise = 0
    if tags is not None and noise != "off":
        noisy = noise_mask(tags, noise)
        if keep is not None:
            noisy &= keep
        dropped_noise = int(np.count_nonzero(noisy))
        keep = ~noisy if keep is None else keep & ~noisy
    if keep is not None and (dropped or dropped_noise):
        rows = np.flatnonzero(keep)  # np.take by index: 4x faster than a mask on (N, 3)
        return Points(
            np.take(xyz, rows, axis=0),
            np.take(intensity, rows),
            np.take(time_ns, rows),
            has_point_time,
            dropped,
            dropped_noise,
        )
    return Points(xyz, intensity, time_ns, has_point_time, 0, 0)


# --------------------------------------------------------------------------- Livox CustomMsg
#: CustomMsg / CustomPoint fields in order (the layout the raw decoder reads)
CUSTOM_MSG_FIELDS = (
    ("header", "std_msgs/msg/Header"),
    ("timebase", "uint64"),
    ("point_num", "uint32"),
    ("lidar_id", "uint8"),
    ("rsvd", "uint8[3]"),
    ("points", "[]"),
)
CUSTOM_POINT_FIELDS = (
    ("offset_time", "uint32"),
    ("x", "float32"),
    ("y", "float32"),
    ("z", "float32"),
    ("reflectivity", "uint8"),
    ("tag", "uint8"),
    ("line", "uint8"),
)
CUSTOM_POINT_NAMES = tuple(name for name, _ in CUSTOM_POINT_FIELDS)


def _point_dtype(endian: str, itemsize: int) -> np.dtype[Any]:
    return np.dtype(
        {
            "names": list(CUSTOM_POINT_NAMES),
            "formats": [endian + c for c in ("u4", "f4", "f4", "f4", "u1", "u1", "u1")],
            "offsets": [0, 4, 8, 12, 16, 17, 18],
            "itemsize": itemsize,
        }
    )


def _field_type(node: Any) -> str:
    """``uint8``, ``uint8[3]``, ``pkg/msg/Name`` or ``[]`` (a sequence) of a rosbags fielddef."""
    kind, detail = int(node[0]), node[1]
    if kind == 1:  # BASE
        return str(detail[0])
    if kind == 2:  # NAME
        return str(detail)
    if kind == 3:  # ARRAY
        return f"{_field_type(detail[0])}[{int(detail[1])}]"
    return "[]"


def is_custom_msg(fielddefs: dict[str, Any], msgtype: str) -> bool:
    """Whether ``msgtype``'s definition has the Livox CustomMsg fields (any package name)."""
    if msgtype not in fielddefs:
        return False
    fields = fielddefs[msgtype][1]
    if tuple((name, _field_type(node)) for name, node in fields) != CUSTOM_MSG_FIELDS:
        return False
    element = fields[-1][1][1][0]
    if int(element[0]) != 2 or element[1] not in fielddefs:
        return False
    point = fielddefs[element[1]][1]
    return tuple((name, _field_type(node)) for name, node in point) == CUSTOM_POINT_FIELDS


class CustomFrame(NamedTuple):
    """A Livox CustomMsg decoded from its bytes: header stamp (ns), frame_id, points."""

    stamp_ns: int
    frame_id: str
    points: Points


def decode_custom_msg(
    raw: bytes | memoryview, *, ros1: bool, where: str, noise: NoiseLevel = "off"
) -> CustomFrame:
    """A Livox ``CustomMsg`` straight from its serialised bytes (ROS 1 or CDR).

    Time = ``timebase`` + ``offset_time`` (ns); ``reflectivity`` becomes intensity; points
    whose ``tag`` marks noise of ``noise`` or more confidence are dropped. The points are one
    structured view of the buffer: 19 bytes each in ROS 1, 20 in CDR (each CustomPoint
    aligned to 4). ``where`` names the bag and topic in errors.
    """
    buf = memoryview(raw).cast("B")
    try:
        if ros1:
            endian, origin, pos = "<", 0, 4  # seq
        else:
            endian, origin, pos = (">" if buf[1] == 0 else "<"), 4, 4
        u4, u8 = np.dtype(endian + "u4"), np.dtype(endian + "u8")
        sec = int(np.frombuffer(buf, u4, 1, pos)[0])
        nanosec = int(np.frombuffer(buf, u4, 1, pos + 4)[0])
        length = int(np.frombuffer(buf, u4, 1, pos + 8)[0])
        name = bytes(buf[pos + 12 : pos + 12 + length])
        frame_id = name.rstrip(b"\0").decode("utf-8", "replace")
        pos += 12 + length
        if not ros1:
            pos += -(pos - origin) % 8  # uint64 alignment
        timebase = int(np.frombuffer(buf, u8, 1, pos)[0])
        pos += 8 + 4 + 1 + 3  # timebase, point_num, lidar_id, rsvd
        if not ros1:
            pos += -(pos - origin) % 4
        n = int(np.frombuffer(buf, u4, 1, pos)[0])
        pos += 4
    except ValueError as err:  # np.frombuffer past the end of the buffer
        msg = f"{where}: truncated CustomMsg ({len(buf)} bytes)"
        raise BagError(msg) from err
    step = 19 if ros1 else 20
    need = pos + (n * step - (step - 19) if n else 0)
    if need > len(buf) or length > len(buf):
        msg = f"{where}: truncated CustomMsg: {n} points need {need} bytes, message has {len(buf)}"
        raise BagError(msg)
    body = buf[pos:need]
    if step != 19 and n:  # the last point has no padding after it
        body = memoryview(bytes(body) + b"\0" * (step - 19))
    cloud = np.frombuffer(body, dtype=_point_dtype(endian, step), count=n)
    xyz = np.empty((n, 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = cloud["x"], cloud["y"], cloud["z"]
    intensity = cloud["reflectivity"].astype(np.float32)
    time_ns = timebase + cloud["offset_time"].astype(np.int64)
    tags = cloud["tag"] if noise != "off" else None
    points = _keep_valid(xyz, intensity, time_ns, tags, noise, has_point_time=True)
    return CustomFrame(sec * 1_000_000_000 + nanosec, frame_id, points)
