"""The ASAM checkers (asam-qc-opendrive, asam-qc-openscenarioxml) run from their own venv.

The checker pins old numpy/lxml, so it lives in a separate venv and runs as a subprocess:
``qc_opendrive -c config.xml``. The config names the input (``InputFile``) and the result file
(``resultFile`` of the ``xodrBundle``); the result is a ``.xqar`` XML report with one
``<Checker>`` per rule and its ``<Issue level="1|2|3">`` (error, warning, information).
"""

from __future__ import annotations

import logging
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from xml.sax.saxutils import quoteattr

from lxml import etree

from lidar2xodr.errors import Lidar2XodrError

log = logging.getLogger(__name__)

QC_BIN_ENV = "LIDAR2XODR_QC_BIN"
DEFAULT_QC_BIN = Path("/tmp/qcvenv/bin")
_BUNDLES = {"qc_opendrive": "xodrBundle", "qc_openscenario": "xoscBundle"}
_CHECKER_BY_SUFFIX = {".xodr": "qc_opendrive", ".xosc": "qc_openscenario"}
_LEVELS: dict[str, Literal["error", "warning", "info"]] = {
    "1": "error",
    "2": "warning",
    "3": "info",
}


class QcError(Lidar2XodrError):
    """The checker is missing or did not produce a report."""


@dataclass(frozen=True, slots=True)
class QcIssue:
    """One finding: ``rule_uid`` e.g. ``asam.net:xodr:1.7.0:road.geometry.parampoly3...``.

    A checker that could not run (status ``error``) is reported as an ``error`` issue, a
    skipped checker as ``info`` (most rules need revMinor >= 7).
    """

    level: Literal["error", "warning", "info"]
    checker_id: str
    rule_uid: str
    message: str


def qc_executable(qc_bin: Path | None = None, *, checker: str = "qc_opendrive") -> Path:
    """``checker`` in ``qc_bin``, else in $LIDAR2XODR_QC_BIN, else in /tmp/qcvenv/bin."""
    folder = qc_bin or Path(os.environ.get(QC_BIN_ENV) or DEFAULT_QC_BIN)
    exe = Path(folder) / checker
    if not exe.is_file():
        raise QcError(
            f"{checker} not found in {folder} (install asam-qc-opendrive and "
            f"asam-qc-openscenarioxml in their own venv and set {QC_BIN_ENV} to its bin folder)"
        )
    return exe


def config_xml(xodr: Path, result_file: Path, *, checker: str = "qc_opendrive") -> str:
    """The checker configuration: one input file, every rule of the checker's bundle."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<Config>\n'
        f'  <Param name="InputFile" value={quoteattr(str(xodr))}/>\n'
        f'  <CheckerBundle application="{_BUNDLES[checker]}">\n'
        f'    <Param name="resultFile" value={quoteattr(str(result_file))}/>\n'
        "  </CheckerBundle>\n</Config>\n"
    )


def run_asam_qc(
    xodr: Path, *, qc_bin: Path | None = None, timeout_s: float = 600.0
) -> list[QcIssue]:
    """Check one OpenDRIVE (.xodr) or OpenSCENARIO (.xosc) file; every issue, in report order."""
    checker = _CHECKER_BY_SUFFIX.get(Path(xodr).suffix, "qc_opendrive")
    exe = qc_executable(qc_bin, checker=checker)
    xodr = Path(xodr).resolve()
    if not xodr.is_file():
        raise QcError(f"{xodr}: no such file")
    with tempfile.TemporaryDirectory(prefix="lidar2xodr-qc-") as tmp:
        result = Path(tmp) / "result.xqar"
        config = Path(tmp) / "config.xml"
        config.write_text(config_xml(xodr, result, checker=checker), encoding="utf-8")
        try:
            proc = subprocess.run(
                [str(exe), "-c", str(config)],
                cwd=tmp,
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired) as err:
            raise QcError(f"{xodr}: {checker} failed to run: {err}") from err
        if not result.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise QcError(
                f"{xodr}: {checker} wrote no report (exit {proc.returncode}): {' | '.join(tail)}"
            )
        return parse_xqar(result)


def parse_xqar(result: Path) -> list[QcIssue]:
    """Issues of a ``.xqar`` report (plus checkers that errored or were skipped)."""
    try:
        root = etree.parse(str(result)).getroot()
    except (OSError, etree.XMLSyntaxError) as err:
        raise QcError(f"{result}: unreadable checker report: {err}") from err
    issues: list[QcIssue] = []
    for checker in root.iter("Checker"):
        checker_id = checker.get("checkerId", "")
        status = checker.get("status", "")
        summary = checker.get("summary", "")
        for issue in checker.iter("Issue"):
            level = _LEVELS.get(issue.get("level", "1"), "error")
            issues.append(
                QcIssue(level, checker_id, issue.get("ruleUID", ""), issue.get("description", ""))
            )
        if status == "error":
            issues.append(QcIssue("error", checker_id, "", f"checker failed: {summary}"))
        elif status == "skipped":
            issues.append(QcIssue("info", checker_id, "", f"skipped: {summary}"))
    return issues
