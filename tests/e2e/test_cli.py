"""The main commands as a user runs them (README Quick start, `--help` commands)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from click.testing import CliRunner
from lxml import etree

from lidar2xodr.cli import main
from lidar2xodr.io.opendrive import read_opendrive

from .conftest import BuiltDrive

Built = Callable[[str], BuiltDrive]


def test_demo_builds_and_evaluates_a_short_drive(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = CliRunner().invoke(
        main, ["-q", "demo", "--out", str(out), "--length-km", "0.4", "--jobs", "1"]
    )
    assert result.exit_code == 0, result.output
    assert "RMSE (m)" in result.output and "0.337" in result.output
    header = read_opendrive(out / "map.xodr").header
    assert float(header.user_data["dataQuality.error.xyAbsolute"]) < 0.3
    assert (out / "drive.xosc").is_file()


def test_build_export_and_scenario_commands(built: Built, tmp_path: Path) -> None:
    drive = built("worn_busy")
    runner = CliRunner()
    out = tmp_path / "map.xodr"
    result = runner.invoke(main, ["export", str(drive.workspace.path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == drive.xodr.read_bytes()
    xosc = tmp_path / "sub" / "drive.xosc"
    result = runner.invoke(
        main, ["scenario", str(drive.sim / "drive"), "--xodr", str(out), "--out", str(xosc)]
    )
    assert result.exit_code == 0, result.output
    logic = etree.parse(str(xosc)).getroot().find("RoadNetwork/LogicFile").get("filepath")
    assert logic == "../map.xodr"
    result = runner.invoke(main, ["export", str(tmp_path / "nowhere"), "--out", str(out)])
    assert result.exit_code == 2


def test_a_us_drive_without_profile_gets_the_us_rules_from_its_osm_country(
    tmp_path: Path,
) -> None:
    """Issue 14 item 4: the profile follows the OSM country; --profile overrides it."""
    import json

    from lidar2xodr.simulation.simulate import simulate

    sim = tmp_path / "sim"
    simulate("us_interstate", sim, length_km=0.4, seed=5)
    runner = CliRunner()
    inspected = runner.invoke(main, ["inspect", str(sim / "drive"), "--osm", str(sim / "map.osm")])
    assert inspected.exit_code == 0, inspected.output
    assert "profile: us_interstate (OSM country US)" in inspected.output
    chosen = {}
    for name, extra in (("auto", []), ("forced", ["--profile", "de_motorway"])):
        out = tmp_path / f"{name}.xodr"
        args = ["-q", "build", str(sim / "drive"), "--osm", str(sim / "map.osm")]
        result = runner.invoke(main, [*args, "--out", str(out), "--jobs", "1", "--json", *extra])
        assert result.exit_code == 0, result.output
        chosen[name] = json.loads(result.output)["profile"]
    assert chosen == {"auto": "us_interstate", "forced": "de_motorway"}
