"""Decode throughput of the LiDAR reader (issue 2 item 4: >= 5 M points/s on this machine).

Writes one bag per storage and LiDAR message into ``benchmarks/work/`` (gitignored):
livox_ros_driver2's PointCloud2 (point_step 26) and Livox CustomMsg (livox_ros_driver2 in
ROS 2, livox_ros_driver in ROS 1; 19 bytes per point in ROS 1, 20 in CDR), then times

- ``read+decode``: :meth:`DriveReader.iter_lidar_frames` end to end (storage read,
  rosbags deserialisation of PointCloud2 / none for CustomMsg, the decoder, LidarFrame);
- ``decode only``: :func:`decode_pointcloud2` on already deserialised messages,
  :func:`decode_custom_msg` on the raw message bytes.

Best of ``--repeat`` runs. Writes ``benchmarks/results/decode.md``.
Run: ``python benchmarks/bench_decode.py [--frames 100] [--points 24000]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from lidar2xodr.io.bag import DriveReader, decode_custom_msg, decode_pointcloud2
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame

HERE = Path(__file__).resolve().parent
T0_NS = 1_700_000_000_000_000_000


def _write(path: Path, storage: str, lidar_format: str, frames: int, points: int) -> None:
    if path.exists():
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-50, 50, (points, 3)).astype(np.float32)
    intensity = rng.uniform(0, 255, points).astype(np.float32)
    package = "livox_ros_driver" if storage == "ros1" else "livox_ros_driver2"
    with BagWriter(path, storage=storage, lidar_format=lidar_format, custom_package=package) as w:  # type: ignore[arg-type]
        for k in range(frames):
            t_ns = T0_NS + k * 100_000_000
            times = t_ns + np.arange(points, dtype=np.int64) * 4096
            w.write_lidar(LidarFrame(t_ns, xyz, intensity, times, "livox_frame", True))
            w.write_fix(t_ns, 48.0, 9.0, 300.0, 0.02)


def _time_read(path: Path, repeat: int) -> tuple[float, int]:
    best = float("inf")
    total = 0
    for _ in range(repeat):
        start = time.perf_counter()
        with DriveReader([path]) as reader:
            total = sum(len(f) for f in reader.iter_lidar_frames())
        best = min(best, time.perf_counter() - start)
    return best, total


def _time_decode(path: Path, repeat: int, *, custom: bool) -> tuple[float, int]:
    with DriveReader([path]) as reader:
        topic = reader.selection.lidar
        assert topic is not None
        ros1 = path.suffix == ".bag"
        if custom:
            raws = [raw for _, _, raw in reader._raw_messages(topic)]
        else:
            msgs = [m for _, _, m in reader._messages(topic)]
    best = float("inf")
    total = 0
    for _ in range(repeat):
        start = time.perf_counter()
        if custom:
            total = sum(
                len(decode_custom_msg(r, ros1=ros1, where="bench").points.xyz) for r in raws
            )
        else:
            total = sum(decode_pointcloud2(m, where="bench").xyz.shape[0] for m in msgs)
        best = min(best, time.perf_counter() - start)
    return best, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--points", type=int, default=24_000, help="points per frame")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    work = HERE / "work"
    work.mkdir(exist_ok=True)
    rows = []
    for lidar_format, label in (("livox_pointcloud2", "PointCloud2"), ("custom_msg", "CustomMsg")):
        for storage in ("sqlite3", "mcap", "ros1"):
            stem = f"decode_{lidar_format}"
            path = work / (f"{stem}.bag" if storage == "ros1" else f"{stem}_{storage}")
            _write(path, storage, lidar_format, args.frames, args.points)
            size_mb = (
                sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir())) / 1e6
            )
            read_s, n = _time_read(path, args.repeat)
            dec_s, _ = _time_decode(path, args.repeat, custom=lidar_format == "custom_msg")
            rows.append(
                (label, storage, n, size_mb, n / read_s / 1e6, size_mb / read_s, n / dec_s / 1e6)
            )
            print(f"{label} {storage}: {n} points, read+decode {n / read_s / 1e6:.1f} M points/s")
    cpu = platform.processor() or platform.machine()
    with Path("/proc/cpuinfo").open() if Path("/proc/cpuinfo").exists() else open(os.devnull) as fh:  # noqa: PTH123
        model = next(
            (line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), cpu
        )
    commit = subprocess.run(
        ["git", "-C", str(HERE), "describe", "--always", "--dirty"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    lines = [
        "# LiDAR decode throughput",
        "",
        f"`python benchmarks/bench_decode.py --frames {args.frames} --points {args.points}` — "
        f"livox_ros_driver2 PointCloud2 layout (point_step 26) and Livox CustomMsg "
        f"(livox_ros_driver2 / livox_ros_driver in ROS 1), best of {args.repeat}; "
        f"commit {commit or 'unknown'}.",
        "",
        f"Machine: {model}, {os.cpu_count()} logical CPUs (shared with other jobs), "
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"rosbags {version('rosbags')}.",
        "",
        "| message | storage | points | bag MB | read+decode M pts/s | read+decode MB/s "
        "| decode only M pts/s |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
        *(
            f"| {m} | {s} | {n} | {mb:.0f} | {r:.1f} | {mbs:.0f} | {d:.1f} |"
            for m, s, n, mb, r, mbs, d in rows
        ),
        "",
        "Target (issue 2): >= 5 M points/s.",
        "",
    ]
    out = HERE / "results" / "decode.md"
    out.parent.mkdir(exist_ok=True)
    out.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
