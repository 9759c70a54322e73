"""Fig. 4 plot and the ``segment-plot`` command."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.config import load_config
from lidar2xodr.extraction import run_extraction
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import OsmNetwork
from lidar2xodr.review.segment_plot import plot_segment
from tests.extraction.synth import Scenario, make_segment


def test_plot_in_memory(tmp_path: Path) -> None:
    config = load_config()
    data = make_segment(Scenario(length_m=60.0), "p")
    result, trace = run_extraction(data, profile=config.profile, params=config.extraction)
    out = plot_segment(trace=trace, result=result, out_path=tmp_path / "fig" / "seg.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000


def test_segment_plot_command(tmp_path: Path) -> None:
    from lidar2xodr.segmentation.workspace import Workspace

    ws = Workspace.create(
        tmp_path / "ws",
        config=load_config(),
        frame=LocalFrame(48.0, 9.0),
        network=OsmNetwork({}, {}, ()),
    )
    ws.write_segment_data(make_segment(Scenario(length_m=45.0), "1:0:f"))
    out = tmp_path / "seg.png"
    runner = CliRunner()
    ok = runner.invoke(main, ["segment-plot", str(tmp_path / "ws"), "1:0:f", "--out", str(out)])
    assert ok.exit_code == 0, ok.output
    assert out.exists()
    missing = runner.invoke(
        main, ["segment-plot", str(tmp_path / "ws"), "2:0:f", "--out", str(out)]
    )
    assert missing.exit_code == 2
    assert "2:0:f" in missing.output
