"""What the benchmarks share: the commit a benchmark ran on, for its results file (every
``bench_*.py`` and the sweep), and the environment of the builds they time."""

from __future__ import annotations

import compileall
import os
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


def build_env(src: Path | None = None) -> dict[str, str]:
    """The environment of a timed ``lidar2xodr`` process: the code of ``src`` (default this
    checkout's), its modules compiled to bytecode as an installed package's are (``pip
    install`` compiles them). A sandbox that sets PYTHONDONTWRITEBYTECODE made every build
    compile all our modules again, 0.2 s per process, the fork server's included."""
    folder = src if src is not None else REPO / "src"
    compileall.compile_dir(str(folder), quiet=1)
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    return env
