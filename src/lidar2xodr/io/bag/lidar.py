"""LiDAR decoders: ``sensor_msgs/PointCloud2`` (any layout) and Livox ``CustomMsg``.

Each decoder returns xyz (N, 3) float32 in the sensor frame, intensity (N,) float32,
absolute per-point time (N,) int64 ns, whether the message had per-point time, and how many
non-finite points were dropped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.typestore import stamp_ns as _stamp_ns
from lidar2xodr.model import IntArray

# sensor_msgs/PointField datatype -> numpy type code
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: per-point time fields in order of preference: name -> kind (see decode_pointcloud2)
_TIME_FIELDS = ("timestamp", "t", "offset_time", "time")
_INTENSITY_FIELDS = ("intensity", "reflectivity")


def decode_pointcloud2(
    msg: Any, *, where: str
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    """Points of a ``sensor_msgs/PointCloud2`` through one structured numpy view of ``data``.

    The dtype is built from ``fields`` (name, offset, datatype), ``point_step`` and
    ``is_bigendian``, so any layout decodes; rows are cut to ``width * point_step`` when
    ``row_step`` carries padding. Required fields: x, y, z and ``intensity`` (or
    ``reflectivity``). Per-point time, first found of:

    - ``timestamp``: float64 absolute time, ns since the epoch (livox_ros_driver2);
    - ``t`` / ``offset_time``: integer ns after the header stamp (Ouster, Livox drivers);
    - ``time``: float seconds after the header stamp (Velodyne); an integer ``time`` is ns.

    Returns xyz (N, 3) float32 sensor frame, intensity (N,) float32, absolute time (N,) int64
    ns (the header stamp when no time field), whether a time field exists, and how many
    points with NaN/inf coordinates or intensity were dropped. ``where`` names the bag and
    topic in errors.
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
    wanted = ["x", "y", "z", intensity_name] + ([time_name] if time_name else [])
    cloud = _structured_view(msg, [fields[n] for n in wanted], where=where)
    n = cloud.shape[0]
    xyz = np.empty((n, 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = cloud["x"], cloud["y"], cloud["z"]
    intensity = cloud[intensity_name].astype(np.float32)
    time_ns = _point_times_ns(cloud, time_name, fields, stamp_ns, n)
    return _drop_nonfinite(xyz, intensity, time_ns, has_point_time=time_name is not None)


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
    cloud: NDArray[Any], name: str | None, fields: dict[str, Any], stamp_ns: int, n: int
) -> IntArray:
    if name is None:
        return np.full(n, stamp_ns, dtype=np.int64)
    raw = cloud[name]
    if name == "timestamp":
        return np.rint(raw.astype(np.float64)).astype(np.int64)
    is_float = int(fields[name].datatype) in (7, 8)
    if name == "time" and is_float:
        return stamp_ns + np.rint(raw.astype(np.float64) * 1e9).astype(np.int64)
    return stamp_ns + raw.astype(np.int64)


def _drop_nonfinite(
    xyz: NDArray[np.float32],
    intensity: NDArray[np.float32],
    time_ns: IntArray,
    *,
    has_point_time: bool,
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    finite = np.isfinite(xyz).all(axis=1) & np.isfinite(intensity)
    dropped = int(finite.size - np.count_nonzero(finite))
    if dropped:
        return xyz[finite], intensity[finite], time_ns[finite], has_point_time, dropped
    return xyz, intensity, time_ns, has_point_time, 0


def decode_custom_msg(
    msg: Any,
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    """Points of a Livox ``CustomMsg``: time = ``timebase`` + ``offset_time`` (ns).

    Same return values as :func:`decode_pointcloud2`; ``reflectivity`` becomes intensity.
    """
    points = msg.points
    n = len(points)
    xyz = np.array([(p.x, p.y, p.z) for p in points], dtype=np.float32).reshape(n, 3)
    intensity = np.array([p.reflectivity for p in points], dtype=np.float32)
    offsets = np.array([p.offset_time for p in points], dtype=np.int64)
    return _drop_nonfinite(xyz, intensity, int(msg.timebase) + offsets, has_point_time=True)
