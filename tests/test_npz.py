"""The workspace's npz reader and writer against numpy's own (issue 18: a faster reader)."""

from __future__ import annotations

import io
import zipfile
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from lidar2xodr import npz

ARRAYS: dict[str, NDArray[Any]] = {
    "empty": np.zeros((0, 3)),
    "scalar": np.array(3.5),
    "big_endian": np.arange(5, dtype=">i4"),
    "text": np.array(["x", "yz"]),
    "mask": np.ones((2, 3), dtype=bool),
    "records": np.zeros(3, dtype=[("x", "<f4"), ("y", "<i8")]),
    "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
    "stamps": np.array([1, 2], dtype="datetime64[ns]"),
    "cube": np.random.default_rng(0).normal(size=(4, 5, 6)).astype(np.float32),
    "points": np.random.default_rng(1).normal(size=(1000, 3)),
}


def _numpy_load(data: bytes) -> dict[str, NDArray[Any]]:
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _same(a: dict[str, NDArray[Any]], b: dict[str, NDArray[Any]]) -> None:
    assert a.keys() == b.keys()
    for name, mine in a.items():
        assert mine.dtype == b[name].dtype, name
        assert mine.shape == b[name].shape, name
        assert mine.tobytes(order="A") == b[name].tobytes(order="A"), name
        assert mine.flags.f_contiguous == b[name].flags.f_contiguous, name


def test_our_files_read_as_numpy_reads_them() -> None:
    buffer = io.BytesIO()
    npz.write_npz(buffer, ARRAYS)
    ours = npz.read_npz(io.BytesIO(buffer.getvalue()))
    _same(ours, _numpy_load(buffer.getvalue()))
    for array in ours.values():
        assert array.flags.writeable and array.flags.aligned


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_numpys_files_read_as_numpy_reads_them(save: Any) -> None:
    buffer = io.BytesIO()
    save(buffer, **ARRAYS)
    _same(npz.read_npz(io.BytesIO(buffer.getvalue())), _numpy_load(buffer.getvalue()))


def test_equal_arrays_give_equal_bytes() -> None:
    first, second = io.BytesIO(), io.BytesIO()
    npz.write_npz(first, ARRAYS)
    npz.write_npz(second, {k: v.copy() for k, v in ARRAYS.items()})
    assert first.getvalue() == second.getvalue()


def test_a_damaged_or_truncated_file_is_refused() -> None:
    buffer = io.BytesIO()
    npz.write_npz(buffer, {"points": ARRAYS["points"]})
    data = bytearray(buffer.getvalue())
    data[500] ^= 1  # inside the member's data
    with pytest.raises(zipfile.BadZipFile, match="CRC"):
        npz.read_npz(io.BytesIO(bytes(data)))
    with pytest.raises(zipfile.BadZipFile):
        npz.read_npz(io.BytesIO(buffer.getvalue()[:300]))


def test_object_arrays_are_neither_written_nor_read() -> None:
    with pytest.raises(ValueError, match="pickles"):
        npz.write_npz(io.BytesIO(), {"objects": np.array([{}, []], dtype=object)})
    buffer = io.BytesIO()
    np.savez(buffer, objects=np.array([{}, []], dtype=object))
    with pytest.raises(ValueError):
        npz.read_npz(io.BytesIO(buffer.getvalue()))
