"""The ASAM checker (own venv) accepts what our writer produces (issue 6 item 7)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from lidar2xodr.evaluation.asam_qc import (
    QcError,
    config_xml,
    parse_xqar,
    qc_executable,
    run_asam_qc,
)
from lidar2xodr.io.opendrive import write_opendrive
from lidar2xodr.model.opendrive import ParamPoly3
from tests.io.test_opendrive import two_road_doc


def _qc_available() -> bool:
    try:
        qc_executable()
    except QcError:
        return False
    return True


needs_qc = pytest.mark.skipif(not _qc_available(), reason="asam-qc-opendrive venv not installed")


@needs_qc
def test_our_file_has_no_errors_or_warnings(tmp_path: Path) -> None:
    path = tmp_path / "two roads.xodr"  # a space in the path on purpose
    write_opendrive(two_road_doc(), path)
    issues = run_asam_qc(path)
    assert [i for i in issues if i.level != "info"] == []


@needs_qc
def test_checker_reports_a_wrong_param_poly3_length(tmp_path: Path) -> None:
    doc = two_road_doc()
    spiral, pp = doc.roads[1].plan_view
    assert isinstance(pp, ParamPoly3)
    wrong = replace(pp, u=(0.0, pp.u[1] * 1.01, 0.0, 0.0))
    doc = replace(doc, roads=(doc.roads[0], replace(doc.roads[1], plan_view=(spiral, wrong))))
    path = tmp_path / "bad.xodr"
    write_opendrive(doc, path)
    errors = [i for i in run_asam_qc(path) if i.level == "error"]
    assert any("parampoly3" in i.rule_uid for i in errors)


def test_missing_checker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LIDAR2XODR_QC_BIN", str(tmp_path))
    with pytest.raises(QcError, match=r"qc_opendrive not found in .*LIDAR2XODR_QC_BIN"):
        run_asam_qc(tmp_path / "x.xodr")


@needs_qc
def test_missing_input(tmp_path: Path) -> None:
    with pytest.raises(QcError, match=r"nope\.xodr: no such file"):
        run_asam_qc(tmp_path / "nope.xodr")


def test_checker_without_report(tmp_path: Path) -> None:
    fake = tmp_path / "qc_opendrive"
    fake.write_text("#!/bin/sh\necho broken >&2\nexit 3\n")
    fake.chmod(0o755)
    xodr = tmp_path / "m.xodr"
    xodr.write_text("<OpenDRIVE/>")
    with pytest.raises(QcError, match=r"m\.xodr: qc_opendrive wrote no report \(exit 3\): broken"):
        run_asam_qc(xodr, qc_bin=tmp_path)


def test_parse_report(tmp_path: Path) -> None:
    report = tmp_path / "r.xqar"
    report.write_text(
        '<CheckerResults version="1"><CheckerBundle name="xodrBundle">'
        '<Checker checkerId="a" status="completed" summary="">'
        '<Issue issueId="0" level="2" ruleUID="asam.net:xodr:1.7.0:x.y" description="w"/>'
        "</Checker>"
        '<Checker checkerId="b" status="error" summary="boom"/>'
        '<Checker checkerId="c" status="skipped" summary="old"/>'
        "</CheckerBundle></CheckerResults>"
    )
    issues = parse_xqar(report)
    assert [(i.level, i.checker_id, i.message) for i in issues] == [
        ("warning", "a", "w"),
        ("error", "b", "checker failed: boom"),
        ("info", "c", "skipped: old"),
    ]
    report.write_text("not xml <")
    with pytest.raises(QcError, match=r"r\.xqar: unreadable checker report"):
        parse_xqar(report)


def test_config_names_input_and_result() -> None:
    text = config_xml(Path('/a/"b".xodr'), Path("/r.xqar"))
    assert "value='/a/\"b\".xodr'" in text
    assert '<CheckerBundle application="xodrBundle">' in text
