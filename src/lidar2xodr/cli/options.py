"""The command line's shared option groups and parameter types (:mod:`lidar2xodr.cli`)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from lidar2xodr.errors import InputError


class OutPath(click.Path):
    """A file or folder to write: its parent folder is created (``--out newdir/map.xodr``)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        path = super().convert(value, param, ctx)
        Path(os.fsdecode(path)).parent.mkdir(parents=True, exist_ok=True)
        return path


class WorkspaceLocation(OutPath):
    """A workspace to write: a folder (its parent created) or an fsspec URL
    (``s3://bucket/ws``, ``memory://ws``), which is left to the workspace to open."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and "://" in value and not value.startswith("file://"):
            return value
        return super().convert(value, param, ctx)


existing_path = click.Path(exists=True, path_type=Path)
out_path = OutPath(dir_okay=True, path_type=Path)
workspace_location = WorkspaceLocation(dir_okay=True, path_type=Path)


#: A click option (or a group of them) applied to a command function.
Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


def options_group(*options: Decorator) -> Decorator:
    """One decorator for a group of options shared by several commands (in this order)."""

    def apply(func: Callable[..., Any]) -> Callable[..., Any]:
        for option in reversed(options):
            func = option(func)
        return func

    return apply


class Origin(click.ParamType[tuple[float, float, float]]):
    """``LAT,LON,ALT`` (degrees, degrees, metres); a bad value is one error line."""

    name = "LAT,LON,ALT"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, float, float]:
        del param, ctx
        if isinstance(value, tuple):
            return value
        try:
            lat, lon, alt = (float(v) for v in str(value).split(","))
        except ValueError:
            lat = lon = alt = float("nan")
        if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
            raise InputError(
                f"--odom-origin {value}: expected LAT,LON,ALT (degrees, degrees, metres), "
                "e.g. 48.137,11.575,520.0"
            )
        return lat, lon, alt


#: --gnss-topic / --imu-topic / --odom-topic / --odom-origin: the pose topics of a bag.
pose_topic_options = options_group(
    click.option("--gnss-topic", help="NavSatFix topic (default: auto-detect)."),
    click.option("--imu-topic", help="Imu topic (default: auto-detect)."),
    click.option(
        "--odom-topic",
        help="nav_msgs/Odometry topic to take the poses from (needs --odom-origin).",
    ),
    click.option(
        "--odom-origin",
        type=Origin(),
        help="WGS84 origin of the odometry frame (x east, y north, z up); odometry is used "
        "with it when --odom-topic is given or the bag has no NavSatFix.",
    ),
)
#: --base-frame: the vehicle frame the sensor frames are resolved to (issue 15).
base_frame_option = click.option(
    "--base-frame",
    metavar="NAME",
    help="Vehicle frame every sensor frame is resolved to (default: the root of the "
    "/tf_static tree, else base_link).",
)


#: The topics and the extrinsic of a bag: what `inspect`, `segment` and `build` read.
bag_options = options_group(
    click.option("--lidar-topic", help="LiDAR topic (default: auto-detect by type)."),
    pose_topic_options,
    click.option(
        "--extrinsic",
        "--calib",
        "calib",
        type=existing_path,
        metavar="FILE",
        help="LiDAR extrinsic YAML (io/calib.py), over the bag's /tf_static; --calib: alias.",
    ),
    base_frame_option,
    click.option(
        "--lidar-time-offset",
        "lidar_time_offset_s",
        type=float,
        default=0.0,
        metavar="S",
        help="Seconds added to every LiDAR stamp (a LiDAR clock off the GNSS time by S).",
    ),
)
#: --allow-partial: write a map that holds little or none of the drive (build, export).
allow_partial_option = click.option(
    "--allow-partial",
    is_flag=True,
    help="Write the map even with no road or less than export.min_converted_share converted.",
)
lanelet2_option = click.option(
    "--lanelet2",
    type=out_path,
    help="Also write the same lanes as a Lanelet2 map (OSM XML, for Autoware) here.",
)
#: The configuration of a run.
config_options = options_group(
    click.option(
        "--profile", help="Profile name or TOML path (default: the OSM country's profile)."
    ),
    click.option("--config", "config_path", type=existing_path, help="Config TOML."),
    click.option(  # trajectory.poses (issue 17)
        "--poses",
        type=click.Choice(["corrected", "raw"]),
        help="Poses to segment: fused over degraded GNSS (default, corrected) or as read (raw).",
    ),
)
#: Where the per-segment work runs (pipeline/executor.py).
executor_options = options_group(
    click.option("--jobs", type=int, help="Worker processes (default: all cores)."),
    click.option("--scheduler", help="Dask scheduler address tcp://HOST:PORT."),
    click.option("--dask-workers", type=int, help="Start a local Dask cluster."),
)
