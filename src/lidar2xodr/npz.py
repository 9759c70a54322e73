"""numpy's ``.npz`` (a zip of ``.npy`` members), as the workspace stores arrays.

Written uncompressed with a fixed timestamp (equal arrays, equal bytes), format 1.0
members, no pickles. Read with one pass over the file: a drive's export and reconciliation
read every segment's result (15 small arrays each, a thousand results per 100 km), where
``np.load`` parsed each member's header with :func:`ast.literal_eval` and opened a zip
member object per array (issue 18). The members' CRC-32 is checked as ``zipfile`` does.
"""

from __future__ import annotations

import io
import re
import struct
import zipfile
import zlib
from collections.abc import Mapping
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature ... file name length, extra length
_NPY_MAGIC = b"\x93NUMPY"
#: the header numpy's format 1.0 / 2.0 writer gives (anything else: numpy parses it)
_NPY_HEADER = re.compile(
    r"\{'descr': '([<>|=][A-Za-z][0-9]*)', 'fortran_order': (False|True), "
    r"'shape': \(((?:[0-9]+, )*(?:[0-9]+,?)?)\), \}\s*\Z"
)


def write_npz(handle: IO[bytes], arrays: Mapping[str, NDArray[Any]]) -> None:
    """The arrays as an uncompressed npz into ``handle`` (equal data -> equal bytes)."""
    with zipfile.ZipFile(handle, "w") as archive:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            with archive.open(info, "w", force_zip64=True) as member:
                _write_npy(member, np.ascontiguousarray(array))


def _write_npy(handle: IO[bytes], array: NDArray[Any]) -> None:
    """The bytes of ``np.lib.format.write_array`` (format 1.0, no pickles), the data
    written from the array's own buffer: numpy copies it into bytes first when the
    target is not a real file (a zip member), 0.2 s of the 600 MB a 4 km Horizon drive
    writes (issue 18)."""
    if array.dtype.hasobject:
        raise ValueError("Object arrays cannot be saved (no pickles in a workspace)")
    header = np.lib.format.header_data_from_array_1_0(array)
    np.lib.format.write_array_header_1_0(handle, header)
    handle.write(array.reshape(-1).view(np.uint8).data)


def read_npz(handle: IO[bytes]) -> dict[str, NDArray[Any]]:
    """Every array of the npz in ``handle`` (own, aligned, writeable copies; no pickles).

    Raises ``zipfile.BadZipFile`` or ``ValueError`` for a damaged or foreign file."""
    data = handle.read()
    view = memoryview(data)
    out: dict[str, NDArray[Any]] = {}
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            if info.compress_type != zipfile.ZIP_STORED:
                with archive.open(info) as member:  # another writer's compressed npz
                    out[info.filename[:-4]] = _array(memoryview(member.read()))
                continue
            member_view = view[_member_range(view, info)]
            if zlib.crc32(member_view) != info.CRC:
                raise zipfile.BadZipFile(f"bad CRC-32 for member {info.filename!r}")
            out[info.filename[:-4]] = _array(member_view)
    return out


def _member_range(view: memoryview, info: zipfile.ZipInfo) -> slice:
    """Where the stored data of ``info`` lies in the zip file ``view``."""
    start = info.header_offset
    if len(view) < start + _LOCAL_HEADER.size:
        raise zipfile.BadZipFile(f"truncated member {info.filename!r}")
    signature, name_length, extra_length = _LOCAL_HEADER.unpack_from(view, start)
    if signature != b"PK\x03\x04":
        raise zipfile.BadZipFile(f"bad local header of member {info.filename!r}")
    begin = start + _LOCAL_HEADER.size + name_length + extra_length
    if len(view) < begin + info.file_size:
        raise zipfile.BadZipFile(f"truncated member {info.filename!r}")
    return slice(begin, begin + info.file_size)


def _array(npy: memoryview) -> NDArray[Any]:
    """One ``.npy`` member's array, copied out of the file's bytes."""
    if bytes(npy[:6]) != _NPY_MAGIC or len(npy) < 10:
        raise ValueError("not a .npy member")
    major = npy[6]
    if major == 1:
        (length,), offset = struct.unpack_from("<H", npy, 8), 10
    elif major in (2, 3):
        (length,), offset = struct.unpack_from("<I", npy, 8), 12
    else:
        raise ValueError(f".npy format version {major} unknown")
    header = bytes(npy[offset : offset + length]).decode("latin1")
    dtype, fortran, shape = _parse_header(header, major, npy)
    if dtype.hasobject:
        raise ValueError("Object arrays cannot be loaded (no pickles in a workspace)")
    count = int(np.prod(shape, dtype=np.int64))
    flat = np.frombuffer(npy, dtype=dtype, count=count, offset=offset + length)
    return flat.reshape(shape, order="F" if fortran else "C").copy(order="K")


def _parse_header(
    header: str, major: int, npy: memoryview
) -> tuple[np.dtype[Any], bool, tuple[int, ...]]:
    """dtype, Fortran order and shape of a member's header: numpy's own writer's form read
    directly, any other form by numpy."""
    match = _NPY_HEADER.match(header)
    if match is not None:
        shape = tuple(int(n) for n in match.group(3).replace(",", " ").split())
        return np.dtype(match.group(1)), match.group(2) == "True", shape
    stream = io.BytesIO(bytes(npy))
    np.lib.format.read_magic(stream)
    read = (
        np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
    )
    shape, fortran, dtype = read(stream)
    return dtype, bool(fortran), tuple(shape)
