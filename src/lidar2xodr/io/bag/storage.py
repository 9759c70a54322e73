"""Opening bags with rosbags: what a bag path means, and rosbags' errors as one line (III-A)."""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import struct
import sys
from pathlib import Path
from typing import TYPE_CHECKING, cast

import apsw
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

if sys.version_info >= (3, 14):
    from compression.zstd import ZstdError
else:
    from backports.zstd import ZstdError

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.typestore import DefaultTypes

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

log = logging.getLogger(__name__)

#: what rosbags, sqlite (apsw) and the MCAP / zstd readers raise on unreadable or corrupt bags
#: (rosbags wraps most of its own KeyError / struct.error in its ReaderError). Not KeyError,
#: IndexError, ValueError or AssertionError: from our own code they are bugs, not bad bags.
ROSBAGS_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    TypesysError,
    sqlite3.Error,
    apsw.Error,
    struct.error,
    OSError,
    EOFError,
    ZstdError,
)
#: what rosbags' message deserialisers raise on corrupt message bytes (a short buffer:
#: IndexError, numpy's ValueError; a broken string: UnicodeDecodeError, a ValueError); caught
#: around rosbags' ``deserialize`` alone, never around our decoders.
MESSAGE_ERRORS: tuple[type[BaseException], ...] = (*ROSBAGS_ERRORS, IndexError, ValueError)


def storage_paths(path: Path) -> list[Path]:
    """What rosbags opens for one bag given on the command line.

    A ROS 1 ``.bag`` file, a ROS 2 folder with ``metadata.yaml`` (any compression rosbags
    reads) and a bare ``.db3`` / ``.mcap`` file are opened as they are; for a ROS 2 folder
    without ``metadata.yaml`` its ``.db3`` and ``.mcap`` files are (the storage files carry
    the topics, types and definitions; nothing is written into the folder). A folder of
    zstd-compressed files (``.db3.zstd``) needs its ``metadata.yaml``.
    """
    if not path.exists():
        msg = f"{path}: no such file or folder"
        raise BagError(msg)
    if path.is_file():
        if path.suffix in (".bag", ".db3", ".mcap"):
            return [path]
        msg = (
            f"{path}: not a bag (give a ROS 1 .bag file, a ROS 2 bag folder or its .db3 / "
            ".mcap file)"
        )
        raise BagError(msg)
    if (path / "metadata.yaml").exists():
        return [path]
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix in (".db3", ".mcap"))
    if files:
        log.info("%s: no metadata.yaml; reading %s", path, ", ".join(f.name for f in files))
        return files
    if any(p.suffix == ".zstd" for p in path.iterdir()):
        msg = f"{path}: zstd-compressed bag files without metadata.yaml (it names the compression)"
        raise BagError(msg)
    msg = f"{path}: not a bag (ROS 2 bag folder without metadata.yaml, .db3 or .mcap file)"
    raise BagError(msg)


def open_any_reader(paths: tuple[Path, ...], name: str) -> AnyReader:
    """Open the bags (any order: rosbags merges their messages by time); every failure
    becomes ``BagError("<path>: ...")``."""
    if not paths:
        msg = "no bag given"
        raise BagError(msg)
    storages = [s for path in paths for s in storage_paths(path)]
    ros1 = [p.suffix == ".bag" for p in storages]
    if any(ros1) and not all(ros1):
        msg = f"{name}: cannot mix ROS 1 .bag files and ROS 2 bags"
        raise BagError(msg)
    if len(set(storages)) < len(storages):
        msg = f"{name}: a bag is given twice"
        raise BagError(msg)
    typestore = cast("Typestore", DefaultTypes(ros1=ros1[0]))  # rosbags reads its fielddefs
    try:
        reader = AnyReader(storages, default_typestore=typestore)
        reader.open()
    except BagError:
        raise
    except ROSBAGS_ERRORS as err:
        msg = f"{name}: not a readable bag ({_short(err)})"
        raise BagError(msg) from err
    except KeyError as err:  # rosbags resolving the bag's own message definitions
        msg = f"{name}: not a readable bag (message definition of {err} missing or damaged)"
        raise BagError(msg) from err
    except UnicodeDecodeError as err:  # a damaged topic or type name in the bag's index
        msg = f"{name}: not a readable bag (damaged text: {err.reason} at byte {err.start})"
        raise BagError(msg) from err
    return reader


def bag_time_range(path: Path) -> tuple[int, int]:
    """(first, last) message time (ns, bag time) of one bag; (0, 0) for an empty one."""
    reader = open_any_reader((Path(path),), str(path))
    try:
        if not reader.message_count:
            return 0, 0
        return int(reader.start_time), int(reader.end_time)
    finally:
        with contextlib.suppress(*ROSBAGS_ERRORS):
            reader.close()


def _short(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__
