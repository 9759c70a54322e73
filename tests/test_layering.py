"""The package's layout follows the method (issue 13): imports go down the flow, never up
or sideways between steps. Every import counts, also those inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "lidar2xodr"

#: Shared by all: types, config, file writing (and the workspace's array files), frames
#: and geometry.
SHARED = frozenset(
    {"lidar2xodr", "errors", "model", "config", "files", "npz", "geo", "geometry", "localize"}
)
STEPS = frozenset({"trajectory", "segmentation", "extraction", "reconcile", "export"})

#: Unit -> the units it may import besides itself and the shared modules.
ALLOWED: dict[str, frozenset[str]] = {
    **{name: frozenset() for name in SHARED},
    "io": frozenset(),
    **{step: frozenset() for step in STEPS},  # a step sees only shared types
    "simulation": frozenset({"io"}),  # writes its drives as bags and OSM files
    "evaluation": frozenset({"io"}),  # the judge reads the maps it judges
    "review": frozenset({"io", "evaluation", "segmentation", "extraction"}),
    "pipeline": frozenset({"io", "evaluation", "review", *STEPS}),
    "demo": frozenset({"io", "evaluation", "simulation", "segmentation", "pipeline"}),
    "cli": frozenset({"io", "evaluation", "review", "simulation", "pipeline", "demo", *STEPS}),
    "__main__": frozenset({"cli"}),  # python -m lidar2xodr
}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, imported lidar2xodr module) of every import in the file."""
    relative = path.relative_to(root.parent).with_suffix("")
    package = list(relative.parts if path.name == "__init__.py" else relative.parts[:-1])
    if path.name == "__init__.py":
        package = package[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            found.append((node.lineno, base))
    return [(line, m) for line, m in found if m.split(".")[0] == "lidar2xodr"]


def _violations(root: Path = PACKAGE) -> list[str]:
    problems = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(path.relative_to(root.parent).with_suffix("").parts)
        unit = _unit(module.removesuffix(".__init__"))
        for line, imported in _imports(path, root):
            target = _unit(imported)
            if target in (unit, *SHARED) or target in ALLOWED.get(unit, frozenset()):
                continue
            problems.append(f"{path.relative_to(root)}:{line}: {unit} imports {imported}")
    return problems


def test_every_module_belongs_to_a_known_unit() -> None:
    units = {_unit(".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts)) for p in
             PACKAGE.rglob("*.py")}  # fmt: skip
    assert units - {"__init__"} <= set(ALLOWED)


def test_imports_follow_the_flow() -> None:
    assert _violations() == []


def test_a_sideways_or_upward_import_is_caught(tmp_path: Path) -> None:
    """The check itself can fail: a step importing another step (also relatively, also
    inside a function) or the conductor is reported; a step importing shared types is not."""
    root = tmp_path / "lidar2xodr"
    (root / "export").mkdir(parents=True)
    (root / "export" / "__init__.py").write_text(
        "from lidar2xodr.model import Segment\nfrom ..extraction import extract_segment\n"
    )
    (root / "export" / "fit.py").write_text("def f():\n    from lidar2xodr.pipeline import build\n")
    assert _violations(root) == [
        "export/__init__.py:2: export imports lidar2xodr.extraction",
        "export/fit.py:2: export imports lidar2xodr.pipeline",
    ]


#: Modules waiting for their split (none: io/rosbag.py became io/bag/ in issue 15).
WAITING: frozenset[str] = frozenset()


@pytest.mark.parametrize("limit", [700])
def test_no_module_over_the_size_limit(limit: int) -> None:
    """Issue 13: modules are split by concern before they reach ~700 lines."""
    big = [
        f"{p.relative_to(PACKAGE)}: {n}"
        for p in sorted(PACKAGE.rglob("*.py"))
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > limit
        and p.relative_to(PACKAGE).as_posix() not in WAITING
    ]
    assert big == []
