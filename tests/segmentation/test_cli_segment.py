"""`lidar2xodr segment`: builds the workspace, prints the table or JSON, errors exit 2."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from lidar2xodr.cli import main
from tests.segmentation import synthetic


def test_segment_prints_the_table_and_json(tmp_path: Path) -> None:
    poses, _ = synthetic.drive([(10.0, 0.0), (450.0, 0.0)], speed_mps=40.0)
    bag = synthetic.write_bag(tmp_path / "drive", poses, points_per_frame=50)
    osm = synthetic.write_map(tmp_path / "map.osm")
    ws = tmp_path / "ws"
    args = ["segment", str(bag), "--osm", str(osm), "--workspace", str(ws)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].split() == [
        "id",
        "way",
        "edge",
        "length_m",
        "passes",
        "frames",
        "points",
        "status",
    ]
    assert [line.split()[0] for line in lines[2:]] == ["w1-e0-f", "w1-e1-f", "w1-e2-f"]
    assert lines[2].split()[1:3] == ["1", "1:0:f"]
    assert abs(float(lines[2].split()[3]) - 200.0) < 0.02  # OSM stores 7 decimals
    assert lines[2].split()[-1] == "pending"
    again = CliRunner().invoke(main, [*args, "--json"])
    assert again.exit_code == 0, again.output
    rows = json.loads(again.output)
    assert [r["id"] for r in rows] == ["w1-e0-f", "w1-e1-f", "w1-e2-f"]
    assert rows[0]["points"] > 0


def test_segment_errors_exit_with_code_2(tmp_path: Path) -> None:
    (tmp_path / "ws").mkdir()
    (tmp_path / "ws" / "workspace.json").write_text("{}")
    osm = synthetic.write_map(tmp_path / "map.osm")
    poses, _ = synthetic.drive([(10.0, 0.0), (100.0, 0.0)], speed_mps=40.0)
    bag = synthetic.write_bag(tmp_path / "drive", poses, points_per_frame=10)
    args = ["segment", str(bag), "--osm", str(osm), "--workspace", str(tmp_path / "ws")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2
    assert "not a lidar2xodr workspace" in result.output
