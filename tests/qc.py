"""The ASAM checkers in tests: skipped, as README says, where their venv is not installed."""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any

import pytest

from lidar2xodr.evaluation.asam_qc import QcError, run_asam_qc


def qc_issues(path: Path, levels: Collection[str] = ("error", "warning")) -> list[Any]:
    """The checker's issues of ``path`` at ``levels``; the test is skipped without the
    checkers (``$LIDAR2XODR_QC_BIN``)."""
    try:
        issues = run_asam_qc(path)
    except QcError as err:
        if "not found" in str(err):
            pytest.skip(str(err))
        raise
    return [i for i in issues if i.level in levels]
