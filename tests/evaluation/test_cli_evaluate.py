"""``lidar2xodr evaluate``: the table, JSON, plot and errors."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.io.opendrive import write_opendrive
from tests.evaluation.crafted import chain_doc, lane_off_doc
from tests.evaluation.test_metrics import curve_doc


def _maps(tmp_path: Path) -> list[Path]:
    paths = []
    for k, shift in enumerate((0.0, 0.3, -0.1)):
        path = tmp_path / f"m{k}.xodr"
        write_opendrive(curve_doc(shift_t_m=shift), path)
        paths.append(path)
    return paths


def test_table_and_plot(tmp_path: Path) -> None:
    a, b, c = _maps(tmp_path)
    plot = tmp_path / "plot.png"
    args = ["evaluate", str(b), str(c), "--reference", str(a), "--plot", str(plot)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].split()[:4] == ["map", "RMSE", "m", "mean"]
    assert lines[2].split()[:2] == [str(b), "0.300"]
    assert lines[3].split()[:2] == [str(c), "0.100"]
    assert lines[4].split()[0] == "all"
    assert "only samples within 1.0 m of the reference count" in result.output
    assert plot.read_bytes().startswith(b"\x89PNG")
    assert (tmp_path / "plot-1.png").is_file()


def test_reference_index_json(tmp_path: Path) -> None:
    a, b, _ = _maps(tmp_path)
    result = CliRunner().invoke(
        main, ["evaluate", str(a), str(b), "--reference-index", "0", "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert list(data) == [str(b)]
    assert abs(data[str(b)]["rmse_m"] - 0.3) < 1e-4


def test_errors(tmp_path: Path) -> None:
    a, b, _ = _maps(tmp_path)
    runner = CliRunner()
    result = runner.invoke(main, ["evaluate", str(a)])
    assert result.exit_code == 2
    assert "give either a reference file or a reference index" in result.output
    result = runner.invoke(main, ["evaluate", str(a), "--reference-index", "4"])
    assert "reference index 4 not in 0..0" in result.output
    result = runner.invoke(main, ["evaluate", str(a), "--reference-index", "0"])
    assert "nothing to compare with the reference" in result.output
    bad = tmp_path / "bad.xodr"
    bad.write_text("<OpenDRIVE>")
    result = runner.invoke(main, ["evaluate", str(bad), "--reference", str(b)])
    assert result.exit_code == 2
    assert "bad.xodr: cannot read as XML" in result.output


def test_all_points_and_drivability(tmp_path: Path) -> None:
    truth, ours = tmp_path / "truth.xodr", tmp_path / "ours.xodr"
    write_opendrive(chain_doc([(300.0, 0.0)]), truth)
    write_opendrive(lane_off_doc(70.0), ours)
    result = CliRunner().invoke(main, ["evaluate", str(ours), "--reference", str(truth)])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[2].split()[:2] == [str(ours), "0.000"]  # the paper's RMSE hides it
    table = lines[lines.index("") + 1 :]
    assert table[0].split()[:4] == ["map", "RMSE", "all", "m"]
    row = table[2].split()
    assert row[:1] + row[2:6] == [str(ours), "3.750", "3.750", "70.000", "70.000"]
    assert "road 2 s 0.0-70.0 (70.0 m)" in table[2]
    assert row[-1] == "4"
    assert (
        f"{ours}: drivability (step 2 m): road 1 lane -1 s=115.0 m: jumps 4.25 m into road 2 "
        "lane -1" in result.output
    )
    result = CliRunner().invoke(
        main,
        ["evaluate", str(ours), "--reference", str(truth), "--json", "--drivability-step-m", "4"],
    )
    data = json.loads(result.output)[str(ours)]
    assert abs(data["length_over_0_5_m"] - 70.0) < 0.5
    assert data["worst_stretch_road"] == "2"
    assert data["drivability_problems"] == 0  # hypot(4, 3.75) < 1.5 x 4 m
    assert data["drivability_step_m"] == 4.0
