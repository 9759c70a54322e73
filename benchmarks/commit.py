"""The commit a benchmark ran on, for its results file (every ``bench_*.py`` and the sweep)."""

from __future__ import annotations

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def head_commit() -> str:
    """The short hash of HEAD of this repository, wherever the benchmark is started from;
    "unknown" outside a git checkout."""
    done = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    )
    return done.stdout.strip() or "unknown"
