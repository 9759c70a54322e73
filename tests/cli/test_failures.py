"""Failures as a user meets them through the CLI: one line on stderr, exit code 2 (issue 19)."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.io.opendrive import read_opendrive
from tests.segmentation import synthetic


@pytest.fixture(scope="module")
def pointless(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A drive over three segments whose LiDAR topic holds frames without any point."""
    root = tmp_path_factory.mktemp("pointless")
    poses, _ = synthetic.drive([(10.0, 0.0), (450.0, 0.0)], speed_mps=40.0)
    bag = synthetic.write_bag(root / "drive", poses, points_per_frame=0)
    return bag, synthetic.write_map(root / "map.osm")


def _error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("lidar2xodr: error:")]


def test_a_map_without_any_road_is_not_written(
    pointless: tuple[Path, Path], tmp_path: Path
) -> None:
    bag, osm = pointless
    out, ws = tmp_path / "map.xodr", tmp_path / "ws"
    args = ["-q", "build", str(bag), "--osm", str(osm), "--out", str(out)]
    result = CliRunner().invoke(main, [*args, "--workspace", str(ws), "--jobs", "1"])
    assert result.exit_code == 2, result.output
    (line,) = _error_lines(result.output)
    assert line == (
        f"lidar2xodr: error: {out}: not written, the map would hold no road (least "
        "export.min_converted_share 50 %): 0 of 600 m converted; no LiDAR points on 3 of 3 "
        "segments; --allow-partial writes it"
    )
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ws"]  # no temporary file either
    assert (ws / "workspace.json").is_file()  # kept for inspection
    again = CliRunner().invoke(main, ["export", str(ws), "--out", str(out)])
    assert again.exit_code == 2
    assert _error_lines(again.output) == [line]
    partial = CliRunner().invoke(main, ["export", str(ws), "--out", str(out), "--allow-partial"])
    assert partial.exit_code == 0, partial.output
    assert read_opendrive(out).roads == ()


def test_build_allow_partial_writes_what_there_is(
    pointless: tuple[Path, Path], tmp_path: Path
) -> None:
    bag, osm = pointless
    out = tmp_path / "map.xodr"
    args = ["-q", "build", str(bag), "--osm", str(osm), "--out", str(out), "--jobs", "1"]
    result = CliRunner().invoke(main, [*args, "--allow-partial"])
    assert result.exit_code == 0, result.output
    assert "success rate by distance          0.0 %" in result.output
    assert read_opendrive(out).roads == ()
