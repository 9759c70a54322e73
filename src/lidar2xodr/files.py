"""Local files we write: atomically, with ordinary permissions; TOML text.

Every output (map, scenario, OSM, GeoJSON, workspace file, simulator output) goes through
:func:`atomic_open`: the content goes to a temporary file in the target's folder, is flushed
to disk (``fsync``) and renamed over the target (``os.replace``, atomic on POSIX), so a run
killed at any moment leaves either the old file or the complete new one, never half a file.
The file gets the mode an ordinary ``open`` would give (``0o666`` less the umask), not the
private ``0o600`` of :func:`tempfile.mkstemp`: a map is for colleagues and web servers too.
"""

from __future__ import annotations

import numbers
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO


@cache
def _umask() -> int:
    """The process umask, read once (setting and restoring it is the only portable way)."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text(encoding="ascii", errors="replace").splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode of a new regular file: ``0o666`` less the umask."""
    return 0o666 & ~_umask()


@contextmanager
def atomic_open(path: Path, *, durable: bool = True) -> Iterator[BinaryIO]:
    """A binary handle whose content replaces ``path`` only when the block succeeds.

    An :class:`OSError` of the writing (no permission, disk full, no such folder) names
    ``path``, not the temporary file (``filename``), whatever the system said. With
    ``durable`` False the content is not flushed to the disk before the rename: the caller
    does it (:func:`fsync_file`) before anything names the file.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise _naming(err, path) from err
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fchmod(handle.fileno(), file_mode())
            if durable:
                os.fsync(handle.fileno())
        Path(tmp).replace(path)
    except BaseException as err:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError) and err.filename in (None, tmp):
            raise _naming(err, path) from err
        raise


def fsync_file(path: Path) -> None:
    """Flush a file written with ``atomic_open(durable=False)`` to the disk."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as err:
        raise _naming(err, path) from err
    try:
        os.fsync(fd)
    except OSError as err:
        raise _naming(err, path) from err
    finally:
        os.close(fd)


def _naming(err: OSError, path: Path) -> OSError:
    """The same error (same errno, so the same subclass) about ``path``."""
    if err.errno is None:
        return err
    return OSError(err.errno, err.strerror, str(path))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_open`)."""
    with atomic_open(path) as handle:
        handle.write(data)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` as UTF-8 with ``\\n`` line ends to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


# --------------------------------------------------------------------------- TOML
def toml_text(table: Mapping[str, Any]) -> str:
    """A nested mapping as TOML: a table's scalars, then its sub-tables (``[a.b]``), in the
    mapping's order; ``None`` values are left out (TOML has no null)."""
    lines: list[str] = []
    _toml_table(table, [], lines)
    return "\n".join(lines).strip() + "\n"


def _toml_table(table: Mapping[str, Any], path: list[str], lines: list[str]) -> None:
    if path:
        lines.append(f"\n[{'.'.join(path)}]")
    lines.extend(
        f"{key} = {toml_value(value)}"
        for key, value in table.items()
        if value is not None and not isinstance(value, Mapping)
    )
    for key, value in table.items():
        if isinstance(value, Mapping):
            _toml_table(value, [*path, key], lines)


def toml_value(value: Any) -> str:
    """One TOML value: booleans, strings (escaped), arrays, and numbers exactly (``repr``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    raise TypeError(f"no TOML form for {type(value).__name__}: {value!r}")
