"""Progress as the CLI shows it: a bar on a terminal, log lines otherwise, nothing with -q."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest
from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.cli.output import ProgressReporter


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("quiet", [False, True])
def test_a_terminal_gets_a_bar_unless_quiet(monkeypatch: pytest.MonkeyPatch, quiet: bool) -> None:
    terminal = _Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    with ProgressReporter(quiet=quiet) as progress:
        progress("segments", 3, 10)
    assert ("segments" in terminal.getvalue()) is not quiet
    assert quiet is (terminal.getvalue() == "")


@pytest.mark.parametrize("quiet", [False, True])
def test_a_log_gets_lines_unless_quiet(caplog: pytest.LogCaptureFixture, quiet: bool) -> None:
    with caplog.at_level(logging.INFO, logger="lidar2xodr"), ProgressReporter(quiet=quiet) as p:
        for done in range(11):
            p("segments", done, 10)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ([] if quiet else [f"segments: {10 * k} %" for k in range(11)])


def test_quiet_simulate_writes_nothing_on_stderr(tmp_path: Path) -> None:
    args = ["-q", "simulate", "--scenario", "gentle", "--length-km", "0.3"]
    result = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "sim")])
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    assert "lidar_frames" in result.stdout
