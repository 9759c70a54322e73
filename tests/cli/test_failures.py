"""Failures as a user meets them through the CLI: one line on stderr, exit code 2 (issue 19)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
from click.testing import CliRunner
from lxml import etree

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
    assert "length bridged (m)                0.000" in result.output
    assert read_opendrive(out).roads == ()


@pytest.fixture(scope="module")
def workspace(pointless: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag, osm = pointless
    root = tmp_path_factory.mktemp("partial")
    args = ["-q", "build", str(bag), "--osm", str(osm), "--out", str(root / "map.xodr")]
    result = CliRunner().invoke(
        main, [*args, "--workspace", str(root / "ws"), "--jobs", "1", "--allow-partial"]
    )
    assert result.exit_code == 0, result.output
    return root / "ws"


def _export(workspace: Path, out: Path) -> tuple[int, list[str]]:
    args = ["export", str(workspace), "--out", str(out), "--allow-partial"]
    result = CliRunner().invoke(main, args)
    return result.exit_code, _error_lines(result.output)


def test_the_folder_of_an_output_is_created(workspace: Path, tmp_path: Path) -> None:
    out = tmp_path / "new" / "sub" / "map.xodr"
    assert _export(workspace, out) == (0, [])
    assert out.is_file()


def test_an_output_folder_that_cannot_be_made_is_one_line(workspace: Path, tmp_path: Path) -> None:
    (tmp_path / "file.txt").write_text("not a folder")
    code, lines = _export(workspace, tmp_path / "file.txt" / "map.xodr")
    assert (code, lines) == (2, [f"lidar2xodr: error: {tmp_path / 'file.txt'}: File exists"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_one_line(workspace: Path, tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o555)
    code, lines = _export(workspace, folder / "map.xodr")
    assert (code, lines) == (2, [f"lidar2xodr: error: {folder / 'map.xodr'}: Permission denied"])


def test_no_permission_names_the_target_not_the_temporary_file(
    workspace: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What a read-only folder does to a user who is not root (mkstemp's own error)."""

    def refused(*, prefix: str, suffix: str, dir: Path) -> tuple[int, str]:
        raise PermissionError(errno.EACCES, "Permission denied", f"{dir}/{prefix}x{suffix}")

    monkeypatch.setattr("lidar2xodr.files.tempfile.mkstemp", refused)
    code, lines = _export(workspace, tmp_path / "map.xodr")
    assert (code, lines) == (2, [f"lidar2xodr: error: {tmp_path / 'map.xodr'}: Permission denied"])


def test_a_full_disk_is_one_line_and_leaves_no_file(
    workspace: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("lidar2xodr.files.os.fsync", full)
    code, lines = _export(workspace, tmp_path / "map.xodr")
    assert (code, lines) == (
        2,
        [f"lidar2xodr: error: {tmp_path / 'map.xodr'}: No space left on device"],
    )
    assert list(tmp_path.iterdir()) == []


def test_a_drive_without_an_object_list_gives_the_ego_alone(
    pointless: tuple[Path, Path], workspace: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bag, _ = pointless
    xodr, xosc = workspace.parent / "map.xodr", tmp_path / "drive.xosc"
    args = ["scenario", str(bag), "--xodr", str(xodr), "--out", str(xosc)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert f"wrote {xosc}: 1 entities" in result.output
    assert f"{bag}: no object list topic: the scenario holds the ego alone" in caplog.text
    names = [o.get("name") for o in etree.parse(str(xosc)).getroot().iter("ScenarioObject")]
    assert names == ["ego"]


@pytest.mark.parametrize(("args", "code"), [(["--version"], 0), (["export", "/nowhere"], 2)])
def test_the_command_exits_with_its_code_its_objects_frozen(
    monkeypatch: pytest.MonkeyPatch, args: list[str], code: int
) -> None:
    """Issue 18: the console command (``run``) exits as ``main`` does, with the process's
    objects frozen out of the garbage collector's last walk over them (``gc.freeze``)."""
    import gc

    from lidar2xodr.cli import run

    monkeypatch.setattr("sys.argv", ["lidar2xodr", *args])
    try:
        with pytest.raises(SystemExit) as done:
            run()
        assert done.value.code == code
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
