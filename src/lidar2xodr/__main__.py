"""``python -m lidar2xodr``: the command line (:mod:`lidar2xodr.cli`)."""

from lidar2xodr.cli import run

run()
