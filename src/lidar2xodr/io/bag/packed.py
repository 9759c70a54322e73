"""Column-wise decoding of fixed-layout messages: NavSatFix and Imu (paper III-A).

A drive holds a NavSatFix and one or two Imu messages for every 10 ms: a 4 km drive 39 000
messages, which rosbags deserialises one Python object at a time (0.4 s, a sixth of the
work before the LiDAR stream can start; issue 18). These two types are a header and fixed
fields: messages of one topic with the same ``frame_id`` are byte-for-byte the same layout,
so a block of them is one numpy structured array over the joined bytes.

:func:`header_block` reads a block of raw messages (ROS 1 or CDR of either byte order) in
one layout, or says it cannot (sizes or frame ids differ within the block, a truncated
message): the caller then deserialises that block with rosbags. Field offsets follow each
format's rules: ROS 1 packs fields without padding, CDR aligns each primitive to its size
(counted from the end of the 4-byte encapsulation header).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: (name, numpy kind, count) of the fields after the header
Fields = Sequence[tuple[str, str, int]]

NAVSATFIX_FIELDS: Fields = (
    ("status", "i1", 1),
    ("service", "u2", 1),
    ("latitude", "f8", 1),
    ("longitude", "f8", 1),
    ("altitude", "f8", 1),
    ("position_covariance", "f8", 9),
    ("position_covariance_type", "u1", 1),
)
IMU_FIELDS: Fields = (
    ("orientation", "f8", 4),
    ("orientation_covariance", "f8", 9),
    ("angular_velocity", "f8", 3),
    ("angular_velocity_covariance", "f8", 9),
    ("linear_acceleration", "f8", 3),
    ("linear_acceleration_covariance", "f8", 9),
)


@dataclass(frozen=True, slots=True)
class Block:
    """Messages of one layout: ``fields`` (structured, one row each, their bag order),
    ``stamp_ns`` (N,) header stamps, ``frame_id`` their common header frame id."""

    fields: np.ndarray[Any, Any]
    stamp_ns: np.ndarray[tuple[int], np.dtype[np.int64]]
    frame_id: str


def header_block(raws: Sequence[bytes], fields: Fields, *, ros1: bool) -> Block | None:
    """``raws`` (serialised messages of one type: a std_msgs/Header, then ``fields``) as one
    :class:`Block`; None when they are not all of one size, byte order and ``frame_id``, or
    shorter than their layout."""
    if not raws:
        return None
    size = len(raws[0])
    if size < 16 or any(len(r) != size for r in raws):  # 16: up to the frame id's length
        return None
    joined = b"".join(raws)
    rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(raws), size)
    if not ros1 and (rows[0, 0] != 0 or rows[0, 1] > 1):
        return None  # not plain CDR (XCDR2, parameter lists): other alignment rules
    endian, origin, pos = _start(rows[0], ros1=ros1)
    length = int(np.frombuffer(joined, endian + "u4", 1, pos + 8)[0])
    end = pos + 12 + length
    if end > size:
        return None
    same = rows[:, pos + 8 : end] == rows[0, pos + 8 : end]  # frame_id
    if not ros1:
        same = np.concatenate([same, rows[:, :origin] == rows[0, :origin]], axis=1)
    if not same.all():
        return None
    dtype = _layout(fields, endian, ros1=ros1, origin=origin, start=end, itemsize=size)
    if dtype is None:
        return None
    table = np.frombuffer(joined, dtype=dtype)
    sec = rows[:, pos : pos + 4].copy().view(endian + ("u4" if ros1 else "i4"))[:, 0]
    nanosec = rows[:, pos + 4 : pos + 8].copy().view(endian + "u4")[:, 0]
    stamp = sec.astype(np.int64) * 1_000_000_000 + nanosec.astype(np.int64)
    name = rows[0, pos + 12 : end].tobytes().rstrip(b"\0").decode("utf-8", "replace")
    return Block(table, stamp, name)


def _start(first: np.ndarray[Any, Any], *, ros1: bool) -> tuple[str, int, int]:
    """(byte order, where alignment counts from, offset of header.stamp)."""
    if ros1:
        return "<", 0, 4  # after header.seq
    return (">" if int(first[1]) == 0 else "<"), 4, 4


def _layout(
    fields: Fields, endian: str, *, ros1: bool, origin: int, start: int, itemsize: int
) -> np.dtype[Any] | None:
    """The structured dtype of ``fields`` from byte ``start`` on; None past ``itemsize``."""
    names, formats, offsets = [], [], []
    pos = start
    for name, kind, count in fields:
        width = np.dtype(kind).itemsize
        if not ros1:
            pos += -(pos - origin) % width
        names.append(name)
        formats.append((endian + kind, (count,)) if count > 1 else endian + kind)
        offsets.append(pos)
        pos += width * count
    if pos > itemsize:
        return None
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": itemsize})
